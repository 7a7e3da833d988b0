"""Jacobian-transpose IK (paper section 6.1, configuration 1), with conjugate directions.

The transpose method steps along the gradient of the squared position error, J^T e, with Buss's
step size alpha = |J^T e|^2 / |J J^T e|^2 (the exact line search on the linearised task; Buss
2004). Repeated from the same Jacobian such steps zig-zag: each removes the error along one
direction and leaves most of the rest. Here the steps inside one iteration are conjugate
(CGLS, Hestenes & Stiefel 1952; :func:`~hs_robot.arm.floatmath.cgls3`): the first is
Buss's transpose step, each following one is J^T of the remaining error made conjugate to the
ones before. The method still only multiplies by J and J^T -- nothing is inverted or factored --
and on the 3-row position task ``conjugate_steps = 3`` reaches the linearised optimum, so one
forward-kinematics pass buys what three plain transpose iterations could not.
``conjugate_steps = 1`` is the classic method.

Joint limits and the frame's speed limit (one box) are handled by the clamping loop
(:func:`~hs_robot.controllers.task_priority.clamped_step`). With a hand orientation the
direction task takes Buss's transpose step in the null space of the position task (task
priority, :class:`~hs_robot.controllers.task_priority.TaskPrioritySolver`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hs_robot.arm import ArmModel, Chain
from hs_robot.arm.floatmath import Vec3, conjugate_residual3
from hs_robot.config import check_float, check_int
from hs_robot.controllers.config import JacobianSolverConfig, build_config
from hs_robot.controllers.task_priority import (
    FLOAT_SIGMA_REACH,
    TaskPrioritySolver,
    float_null_step,
    numpy_null_step,
)
from hs_robot.controllers.unrolled_jt import jt_step


@dataclass(frozen=True)
class JTConfig(JacobianSolverConfig):
    """Jacobian-transpose parameters (lengths as fractions of the arm's reach).

    The fields of :class:`~hs_robot.controllers.config.JacobianSolverConfig` (one iteration per
    frame, the second-order warm start on by default: docs/controllers.md), and:

    Attributes:
        conjugate_steps: transpose steps per iteration, each conjugate to the ones before (1:
            the plain transpose method).
        min_gain_reach: a step direction that moves the hand less than this [m per rad of joint
            motion, as a fraction of the reach] ends the iteration's steps before it is taken:
            near a singularity it would ask for a large joint motion.
        damping_reach: Tikhonov damping of the steps [m/rad, fraction of the reach].
    """

    iterations: int = 1
    predict: bool = True
    predict_curvature: float = 0.7
    conjugate_steps: int = 3
    min_gain_reach: float = 0.01
    damping_reach: float = 1e-3

    def __post_init__(self) -> None:
        """Validate the fields; ConfigError names the field and its valid range."""
        super().__post_init__()
        src = "JTConfig"
        check_int(self.conjugate_steps, src, "conjugate_steps", lo=1, hi=100)
        check_float(self.min_gain_reach, src, "min_gain_reach", lo=0.0, hi=1.0)
        check_float(self.damping_reach, src, "damping_reach", lo=0.0, hi=1.0)


class JacobianTransposeController(TaskPrioritySolver):
    """Jacobian-transpose IK controller (``"jt"``); parameters: see :class:`JTConfig`."""

    name = "jt"
    config: JTConfig

    def __init__(self, arm: ArmModel, config: JTConfig | None = None, **params: Any) -> None:
        """A JT controller for ``arm``: ``config`` (or the defaults), ``params`` overriding."""
        cfg = build_config(JTConfig, config, params, "jt controller")
        super().__init__(arm, warm_start_curvature=cfg.predict_curvature)
        self.config = cfg
        r = arm.reach
        self._sigma_tol = 1e-6 * r
        self._float_sigma2 = (FLOAT_SIGMA_REACH * r) ** 2
        self._damping2 = (self.config.damping_reach * r) ** 2
        self._min_gain2 = (self.config.min_gain_reach * r) ** 2

    def _primary_solve(self, cols: list[Vec3], free: list[bool], e: Vec3) -> list[float]:
        """Conjugate transpose steps toward ``e`` over the free joints: J^T y."""
        a00, a01, a02, a11, a12, a22 = self._gram(cols, free)
        lam2 = self._damping2
        y0, y1, y2 = conjugate_residual3((a00 + lam2, a01, a02, a11 + lam2, a12, a22 + lam2), e,
                                         self.config.conjugate_steps, self._min_gain2)
        return [(c[0] * y0 + c[1] * y1 + c[2] * y2) if f else 0.0 for c, f in zip(cols, free)]

    def _oriented_step(self, c: Chain, q: list[float], lo: list[float], hi: list[float],
                       e: Vec3, dirs: list[Vec3], dir_errs: list[Vec3], scale: float,
                       skip_sq: float) -> list[float]:
        """:meth:`TaskPrioritySolver._oriented_step` with JT's steps written out for this arm.

        The common iteration (the position step stays in the box, the direction step blocks
        no joint) by the code generated for the arm's joint count
        (:mod:`~hs_robot.controllers.unrolled_jt`: the same floats); the general iteration
        where that says it cannot. Oriented JT runs this on every frame.
        """
        # Looked up, not kept: a controller holds no generated function, so it still pickles.
        out = jt_step(len(q))(c, q, lo, hi, e, dirs, dir_errs, scale, skip_sq, self._damping2,
                              self.config.conjugate_steps, self._min_gain2, self._float_sigma2)
        if out is not None:
            return out
        return super()._oriented_step(c, q, lo, hi, e, dirs, dir_errs, scale, skip_sq)

    def _secondary_step(self, cols: list[Vec3], axes: list[Vec3], dirs: list[Vec3],
                        errs: list[Vec3], free: list[bool], q: list[float], lo: list[float],
                        hi: list[float]) -> list[float]:
        """Buss's transpose step in the null space; the SVD path where J1 is rank deficient."""
        step = float_null_step(cols, axes, dirs, errs, free, q, lo, hi, None,
                               self._float_sigma2, self._gram_for(cols, free))
        if step is None:
            step = numpy_null_step(cols, axes, dirs, errs, free, q, lo, hi, self._sigma_tol,
                                   None)
        return step
