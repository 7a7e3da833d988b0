"""Damped least squares IK (beyond the paper: the modern baseline).

Each iteration solves the damped normal equations of the position task (Wampler 1986,
Nakamura & Hanafusa 1986):

    dq = J^T (J J^T + lambda^2 I)^-1 e.

The damping is singularity-aware (Maciejewski & Klein 1988, Chiaverini 1997): zero while the
smallest singular value sigma_min of J is above a threshold eps, and rising smoothly to
lambda_max as sigma_min goes to zero,

    lambda^2 = lambda_max^2 (1 - (sigma_min / eps)^2)   for sigma_min < eps,

so the solver is exact Gauss-Newton away from singularities and bounded near them. A small floor
``damping_floor_reach`` keeps the 3x3 system well posed. The error is clamped per step (Buss &
Kim 2005) so far targets are approached along a straight line.

Joint limits (and the per-frame speed limit, the same box) are handled by clamping: a joint
whose step would leave the box is fixed on the bound and the step is re-solved for the others
with what remains of the error (Baerlocher & Boulic's clamping loop).

Orientation is a secondary task solved in the null space of the position task (Siciliano &
Slotine 1991): position keeps priority; the hand turns as asked with what redundancy is left.
Both tasks run in plain floats; numpy's SVD projector takes over near a singularity.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hs_robot.arm import ArmModel
from hs_robot.arm.floatmath import Vec3, det3_sym, min_eigenvalue, solve3_sym
from hs_robot.config import check_float
from hs_robot.controllers.config import JacobianSolverConfig, build_config
from hs_robot.controllers.task_priority import (
    FLOAT_SIGMA_REACH,
    TaskPrioritySolver,
    float_null_step,
    numpy_null_step,
)


@dataclass(frozen=True)
class DLSConfig(JacobianSolverConfig):
    """Damped-least-squares parameters (lengths as fractions of the arm's reach).

    Attributes:
        iterations: maximum Gauss-Newton steps per frame (error_clamp_reach, orientation_clamp,
            predict, predict_curvature, reach_margin: see :class:`~hs_robot.controllers.config.
            JacobianSolverConfig`; the second-order warm start is on by default).
        singular_threshold_reach: eps, the sigma_min [m/rad] below which damping starts.
        max_damping_reach: lambda_max [m/rad], the damping at a singularity.
        damping_floor_reach: damping always present [m/rad].
        orientation_damping: damping of the secondary (orientation) task [1/rad].
    """

    iterations: int = 1
    predict: bool = True
    predict_curvature: float = 0.7
    singular_threshold_reach: float = 0.1
    max_damping_reach: float = 0.05
    damping_floor_reach: float = 1e-3
    orientation_damping: float = 0.1

    def __post_init__(self) -> None:
        """Validate the fields; ConfigError names the field and its valid range."""
        super().__post_init__()
        src = "DLSConfig"
        for name in ("singular_threshold_reach", "max_damping_reach", "damping_floor_reach"):
            check_float(getattr(self, name), src, name, lo=0.0, hi=1.0, lo_open=True)
        check_float(self.orientation_damping, src, "orientation_damping", lo=0.0, hi=10.0,
                    lo_open=True)


class DampedLeastSquaresController(TaskPrioritySolver):
    """Damped-least-squares IK controller (``"dls"``); parameters: see :class:`DLSConfig`."""

    name = "dls"
    config: DLSConfig

    def __init__(self, arm: ArmModel, config: DLSConfig | None = None, **params: Any) -> None:
        """A DLS controller for ``arm``: ``config`` (or the defaults), ``params`` overriding."""
        cfg = build_config(DLSConfig, config, params, "dls controller")
        super().__init__(arm, warm_start_curvature=cfg.predict_curvature)
        self.config = cfg
        r = arm.reach
        self._eps2 = (self.config.singular_threshold_reach * r) ** 2
        self._lmax2 = (self.config.max_damping_reach * r) ** 2
        self._lmin2 = (self.config.damping_floor_reach * r) ** 2
        self._mu2 = self.config.orientation_damping ** 2
        self._sigma_tol = 1e-6 * r
        self._float_sigma2 = (FLOAT_SIGMA_REACH * r) ** 2

    def damping(self, sigma_min2: float) -> float:
        """lambda^2 [m^2/rad^2] for a squared smallest singular value [m^2/rad^2]."""
        lam2 = self._lmin2
        if sigma_min2 < self._eps2:
            lam2 += self._lmax2 * (1.0 - sigma_min2 / self._eps2)
        return lam2

    # --- the position step (both paths) -------------------------------------------------------
    def _primary_solve(self, cols: list[Vec3], free: list[bool], e: Vec3) -> list[float]:
        """The damped step J^T (J J^T + lambda^2 I)^-1 e over the free columns."""
        y0, y1, y2 = self._damped_solve(cols, free, e)
        return [(c[0] * y0 + c[1] * y1 + c[2] * y2) if f else 0.0 for c, f in zip(cols, free)]

    def _damped_solve(self, cols: list[Vec3], free: list[bool], e: Vec3) -> Vec3:
        """The solution y of (J J^T + lambda^2 I) y = e over the free columns.

        lambda comes from the damping schedule (:meth:`damping`).
        """
        a = self._gram(cols, free)
        a00, a01, a02, a11, a12, a22 = a
        # sigma_min^2 >= det / (trace / 2)^2 for a PSD 3x3 (the other two eigenvalues multiply to
        # at most that): when the bound clears the threshold, skip the eigenvalue.
        half_tr = 0.5 * (a00 + a11 + a22)
        if det3_sym(a) >= self._eps2 * half_tr * half_tr:
            lam2 = self._lmin2
        else:
            lam2 = self.damping(max(min_eigenvalue(a), 0.0))
        return solve3_sym((a00 + lam2, a01, a02, a11 + lam2, a12, a22 + lam2), e)

    # --- with orientation: the task-priority loop of TaskPrioritySolver ---------------------------
    def _secondary_step(self, cols: list[Vec3], axes: list[Vec3], dirs: list[Vec3],
                        errs: list[Vec3], free: list[bool], q: list[float], lo: list[float],
                        hi: list[float]) -> list[float]:
        """The damped step in the null space.

        In floats where J1 is well conditioned; numpy's SVD path otherwise.
        """
        step = float_null_step(cols, axes, dirs, errs, free, q, lo, hi, self._mu2,
                               self._float_sigma2, self._gram_for(cols, free))
        if step is None:
            step = numpy_null_step(cols, axes, dirs, errs, free, q, lo, hi, self._sigma_tol,
                                   self._mu2)
        return step
