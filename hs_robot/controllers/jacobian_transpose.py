"""Jacobian-transpose IK with Buss's step size (paper section 6.1, configuration 1).

Each iteration moves the joints along the gradient g = J^T e of the squared position error and
scales it by the step that minimises the linearised error along that direction (Buss 2004,
"Introduction to inverse kinematics with Jacobian transpose, pseudoinverse and damped least
squares methods", eq. 7):

    alpha = <e, J J^T e> / <J J^T e, J J^T e>,   dq = alpha J^T e.

Joints pressed against this frame's feasible box (joint limits and per-frame speed) are taken
out of the gradient first, so alpha is computed for the motion that can actually happen.

Orientation (palm normal / finger direction) is a secondary task: its gradient is projected onto
the null space of the position Jacobian and gets its own Buss step, so the position keeps
priority. Position-only targets run in plain floats (the hot path); orientation targets use numpy.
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
class JTConfig(cm.SolverConfig):
    """Jacobian-transpose parameters.

    Attributes:
        iterations: maximum gradient steps per frame.
        error_clamp_reach: the error followed in one step is clamped to this fraction of the
            arm's reach, keeping each step where the linearisation holds (Buss's clamping).
        predict: warm-start each frame from the last joint increment while the target moves.
        orientation_clamp: largest hand-direction error followed in one step (unit vectors'
            difference, 0.5 is about 29 degrees).
    """

    iterations: int = 3
    error_clamp_reach: float = 0.2
    predict: bool = True
    orientation_clamp: float = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        src = "JTConfig"
        cm.check_int(self.iterations, src, "iterations", 1, 1000)
        check_float(self.error_clamp_reach, src, "error_clamp_reach", lo=0.0, hi=10.0,
                    lo_open=True)
        check_float(self.orientation_clamp, src, "orientation_clamp", lo=0.0, hi=2.0,
                    lo_open=True)
        if not isinstance(self.predict, bool):
            raise cm.ConfigError(src, "predict", f"must be true or false, got {self.predict!r}")


class JacobianTransposeController(Controller):
    """Jacobian-transpose IK controller (``"jt"``); parameters: see :class:`JTConfig`."""

    name = "jt"

    def __init__(self, arm: ArmModel, config: JTConfig | None = None, **params: Any) -> None:
        super().__init__(arm)
        self.config = cm.build_config(JTConfig, config, params, "jt controller")
        self._predictor = cm.Predictor()

    def reset(self) -> None:
        self._predictor.reset()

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

    def _solve_position(self, frame: cm.Frame, q: list[float]
                        ) -> tuple[list[float], Chain, int]:
        """Float-only iterations; returns (q, forward kinematics at q, iterations)."""
        cfg = self.config
        chain_of = self.arm.chain
        tx, ty, tz = frame.position
        lo, hi = frame.lo, frame.hi
        tol2 = cfg.tolerance_m * cfg.tolerance_m
        dmax = cfg.error_clamp_reach * self.arm.reach
        n = len(q)
        # Joints that cannot move the hand (a roll about it) are left out: their gradient is
        # round-off, which Buss's step would amplify at a stall.
        joints = cm.joint_order(self.arm, False)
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
            g = [0.0] * n
            vx = vy = vz = 0.0
            for i in joints:
                px, py, pz = c.positions[i]
                wx, wy, wz = c.axes[i]
                rx, ry, rz = hx - px, hy - py, hz - pz
                jx, jy, jz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
                gi = jx * ex + jy * ey + jz * ez
                # A joint against its bound in the direction of the gradient cannot move.
                if (gi > 0.0 and q[i] >= hi[i]) or (gi < 0.0 and q[i] <= lo[i]):
                    continue
                g[i] = gi
                vx += gi * jx
                vy += gi * jy
                vz += gi * jz
            vv = vx * vx + vy * vy + vz * vz
            if vv <= 1e-300:
                return q, c, its
            alpha = (ex * vx + ey * vy + ez * vz) / vv
            q = [cm.clamp(x + alpha * gi, a, b) for x, gi, a, b in zip(q, g, lo, hi)]
            its += 1

    def _solve_oriented(self, frame: cm.Frame, q0: list[float]) -> tuple[list[float], int]:
        """Position task with an orientation task in its null space (numpy)."""
        cfg = self.config
        arm = self.arm
        q = np.array(q0)
        lo = np.array(frame.lo)
        hi = np.array(frame.hi)
        dmax = cfg.error_clamp_reach * arm.reach
        sigma_tol = 1e-6 * arm.reach
        its = 0
        while its < cfg.iterations:
            c = arm.chain(q.tolist())
            j1, e1 = cm.position_task(c, frame.position)
            j2, e2 = cm.orientation_task(arm, c, frame.normal, frame.finger)
            # Converged when the direction error, as an arc at the arm's reach, is tiny too.
            if max(float(np.linalg.norm(e1)), float(np.linalg.norm(e2)) * arm.reach
                   ) <= cfg.tolerance_m:
                break
            e1 = cm.clamp_norm(e1, dmax)
            g1 = j1.T @ e1
            free = ~(((g1 > 0.0) & (q >= hi)) | ((g1 < 0.0) & (q <= lo)))
            g1 = np.where(free, g1, 0.0)
            v1 = j1 @ g1
            vv1 = float(v1 @ v1)
            dq1 = (float(e1 @ v1) / vv1) * g1 if vv1 > 1e-300 else np.zeros(arm.n)
            q1 = np.minimum(np.maximum(q + dq1, lo), hi)
            e2r = cm.clamp_norm(e2, cfg.orientation_clamp) - j2 @ (q1 - q)
            dq2 = cm.null_space_step(j1, j2, e2r, free, q1, lo, hi, sigma_tol, None)
            q = np.minimum(np.maximum(q1 + dq2, lo), hi)
            its += 1
        return q.tolist(), its
