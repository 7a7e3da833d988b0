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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel, Chain
from hs_robot.config import check_float
from hs_robot.controllers import _common as cm
from hs_robot.controllers.base import Controller, HandTarget, StepResult

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class DLSConfig(cm.SolverConfig):
    """Damped-least-squares parameters (lengths as fractions of the arm's reach).

    Attributes:
        iterations: maximum Gauss-Newton steps per frame.
        singular_threshold_reach: eps, the sigma_min [m/rad] below which damping starts.
        max_damping_reach: lambda_max [m/rad], the damping at a singularity.
        damping_floor_reach: damping always present [m/rad].
        error_clamp_reach: largest error followed in one step.
        orientation_damping: damping of the secondary (orientation) task [1/rad].
        orientation_clamp: largest hand-direction error followed in one step (unit vectors'
            difference, 0.5 is about 29 degrees).
        predict: warm-start each frame from the last joint increment while the target moves.
        reach_margin: a target beyond the reach sphere is replaced by the sphere's nearest
            point pulled this fraction of the reach inside (the arm then stops just short of
            stretched, away from the singularity).
    """

    iterations: int = 1
    singular_threshold_reach: float = 0.1
    max_damping_reach: float = 0.05
    damping_floor_reach: float = 1e-3
    error_clamp_reach: float = 0.2
    orientation_damping: float = 0.1
    orientation_clamp: float = 0.5
    predict: bool = False
    reach_margin: float = 0.005

    def __post_init__(self) -> None:
        super().__post_init__()
        src = "DLSConfig"
        cm.check_int(self.iterations, src, "iterations", 1, 1000)
        for name in ("singular_threshold_reach", "max_damping_reach", "damping_floor_reach"):
            check_float(getattr(self, name), src, name, lo=0.0, hi=1.0, lo_open=True)
        check_float(self.error_clamp_reach, src, "error_clamp_reach", lo=0.0, hi=10.0,
                    lo_open=True)
        check_float(self.orientation_damping, src, "orientation_damping", lo=0.0, hi=10.0,
                    lo_open=True)
        check_float(self.orientation_clamp, src, "orientation_clamp", lo=0.0, hi=2.0,
                    lo_open=True)
        check_float(self.reach_margin, src, "reach_margin", lo=0.0, hi=0.5)
        if not isinstance(self.predict, bool):
            raise cm.ConfigError(src, "predict", f"must be true or false, got {self.predict!r}")


class DampedLeastSquaresController(Controller):
    """Damped-least-squares IK controller (``"dls"``); parameters: see :class:`DLSConfig`."""

    name = "dls"

    def __init__(self, arm: ArmModel, config: DLSConfig | None = None, **params: Any) -> None:
        super().__init__(arm)
        self.config = cm.build_config(DLSConfig, config, params, "dls controller")
        r = arm.reach
        self._eps2 = (self.config.singular_threshold_reach * r) ** 2
        self._lmax2 = (self.config.max_damping_reach * r) ** 2
        self._lmin2 = (self.config.damping_floor_reach * r) ** 2
        self._sigma_tol = 1e-6 * r
        self._predictor = cm.Predictor()

    def reset(self) -> None:
        self._predictor.reset()

    def damping(self, sigma_min2: float) -> float:
        """lambda^2 [m^2/rad^2] for a squared smallest singular value [m^2/rad^2]."""
        lam2 = self._lmin2
        if sigma_min2 < self._eps2:
            lam2 += self._lmax2 * (1.0 - sigma_min2 / self._eps2)
        return lam2

    def solve(
        self, q: Sequence[float] | FloatArray, target: HandTarget | npt.ArrayLike, dt: float
    ) -> StepResult:
        frame = cm.begin(self.arm, q, target, dt)
        start = self._predictor.guess(frame) if self.config.predict else list(frame.q)
        if frame.normal is None and frame.finger is None:
            qs, chain, its = self._solve_position(frame, start)
            result = cm.finish(self.arm, frame, qs, its, self.config.reach_tolerance_m,
                               chain=chain)
        else:
            qs, its = self._solve_oriented(frame, start)
            result = cm.finish(self.arm, frame, qs, its, self.config.reach_tolerance_m)
        self._predictor.update(frame)
        return result

    # --- position only: plain floats -------------------------------------------------------------
    def _solve_position(self, frame: cm.Frame, q: list[float]) -> tuple[list[float], Chain, int]:
        """Float-only iterations; returns (q, forward kinematics at q, iterations)."""
        cfg = self.config
        chain_of = self.arm.chain
        # Aim just inside the reach sphere: Gauss-Newton steps toward a point beyond the
        # stretched-arm singularity overshoot it back and forth.
        tx, ty, tz = cm.inside_reach(self.arm, frame.position, cfg.reach_margin)
        lo, hi = frame.lo, frame.hi
        tol2 = cfg.tolerance_m * cfg.tolerance_m
        dmax = cfg.error_clamp_reach * self.arm.reach
        n = len(q)
        joints = cm.joint_order(self.arm, False)  # the joints that can move the hand
        moving = frozenset(joints)
        its = 0
        while True:
            c = chain_of(q)
            hx, hy, hz = c.hand
            ex, ey, ez = tx - hx, ty - hy, tz - hz
            e2 = ex * ex + ey * ey + ez * ez
            if e2 <= tol2 or its >= cfg.iterations:
                return q, c, its
            if e2 > dmax * dmax:
                k = dmax / math.sqrt(e2)
                ex, ey, ez = ex * k, ey * k, ez * k
            cols: list[cm.Vec3] = [(0.0, 0.0, 0.0)] * n
            for i in joints:
                px, py, pz = c.positions[i]
                wx, wy, wz = c.axes[i]
                rx, ry, rz = hx - px, hy - py, hz - pz
                cols[i] = (wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx)
            free = [i in moving for i in range(n)]
            dq = [0.0] * n
            rx, ry, rz = ex, ey, ez  # error left for the free joints
            # Clamping loop: at most one pass per joint that can hit its bound.
            for _ in range(n):
                y = self._damped_solve(cols, free, rx, ry, rz)
                if y is None:
                    break
                hit = False
                for i in range(n):
                    if not free[i]:
                        continue
                    j = cols[i]
                    d = j[0] * y[0] + j[1] * y[1] + j[2] * y[2]
                    x = q[i] + d
                    if x > hi[i] or x < lo[i]:
                        # Fix the joint on the bound; its motion is no longer free.
                        d = (hi[i] if x > hi[i] else lo[i]) - q[i]
                        free[i] = False
                        rx -= j[0] * d
                        ry -= j[1] * d
                        rz -= j[2] * d
                        dq[i] = d
                        hit = True
                    else:
                        dq[i] = d
                if not hit:
                    break
            q = [cm.clamp(x + d, a, b) for x, d, a, b in zip(q, dq, lo, hi)]
            its += 1

    def _damped_solve(self, cols: list[cm.Vec3], free: list[bool], ex: float, ey: float,
                      ez: float) -> cm.Vec3 | None:
        """y = (J J^T + lambda^2 I)^-1 e over the free columns; None if nothing is free."""
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        anyfree = False
        for (jx, jy, jz), f in zip(cols, free):
            if f:
                anyfree = True
                a00 += jx * jx
                a01 += jx * jy
                a02 += jx * jz
                a11 += jy * jy
                a12 += jy * jz
                a22 += jz * jz
        if not anyfree:
            return None
        # sigma_min^2 >= det / (trace / 2)^2 for a PSD 3x3 (the other two eigenvalues multiply to
        # at most that): when the bound clears the threshold, skip the eigenvalue.
        det0 = (a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02)
                + a02 * (a01 * a12 - a11 * a02))
        half_tr = 0.5 * (a00 + a11 + a22)
        if det0 >= self._eps2 * half_tr * half_tr:
            lam2 = self._lmin2
        else:
            lam2 = self.damping(max(cm.min_eigenvalue(a00, a01, a02, a11, a12, a22), 0.0))
        a00 += lam2
        a11 += lam2
        a22 += lam2
        # Symmetric 3x3 inverse by cofactors (positive definite: lam2 > 0).
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        det = a00 * c00 + a01 * c01 + a02 * c02
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        inv = 1.0 / det
        return (
            (c00 * ex + c01 * ey + c02 * ez) * inv,
            (c01 * ex + c11 * ey + c12 * ez) * inv,
            (c02 * ex + c12 * ey + c22 * ez) * inv,
        )

    # --- with orientation: numpy, task priority --------------------------------------------------
    def _solve_oriented(self, frame: cm.Frame, q0: list[float]) -> tuple[list[float], int]:
        """Position task first, orientation in its null space (numpy)."""
        cfg = self.config
        arm = self.arm
        q = np.array(q0)
        lo = np.array(frame.lo)
        hi = np.array(frame.hi)
        dmax = cfg.error_clamp_reach * arm.reach
        mu2 = cfg.orientation_damping ** 2
        aim = cm.inside_reach(arm, frame.position, cfg.reach_margin)
        its = 0
        while its < cfg.iterations:
            c = arm.chain(q.tolist())
            j1, e1 = cm.position_task(c, aim)
            j2, e2 = cm.orientation_task(arm, c, frame.normal, frame.finger)
            if max(float(np.linalg.norm(e1)), float(np.linalg.norm(e2)) * arm.reach
                   ) <= cfg.tolerance_m:
                break
            dq1, free = self._primary_step(j1, cm.clamp_norm(e1, dmax), q, lo, hi)
            q1 = np.minimum(np.maximum(q + dq1, lo), hi)
            e2r = cm.clamp_norm(e2, cfg.orientation_clamp) - j2 @ dq1
            dq2 = cm.null_space_step(j1, j2, e2r, free, q1, lo, hi, self._sigma_tol, mu2)
            q = np.minimum(np.maximum(q1 + dq2, lo), hi)
            its += 1
        return q.tolist(), its

    def _primary_step(self, j1: FloatArray, e1: FloatArray, q: FloatArray, lo: FloatArray,
                      hi: FloatArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """Damped position step with the clamping loop; returns (dq, joints left free)."""
        n = q.size
        free = np.ones(n, dtype=bool)
        fixed = np.zeros(n)  # steps of the joints fixed on a bound
        dq = fixed
        for _ in range(n):
            jf = j1 * free
            a = jf @ jf.T
            lam2 = self.damping(max(float(np.linalg.eigvalsh(a)[0]), 0.0))
            dq = fixed + jf.T @ np.linalg.solve(a + lam2 * np.eye(3), e1 - j1 @ fixed)
            x = q + dq
            out = free & ((x > hi) | (x < lo))
            if not out.any():
                break
            # Fix the offending joints on their bound; re-solve for the others.
            fixed = np.where(out, np.where(x > hi, hi, lo) - q, fixed)
            free &= ~out
            dq = fixed
            if not free.any():
                break
        return dq, free
