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
        """Position task with an orientation task in its null space, in plain floats (numpy
        only for the null-space projector where the position Jacobian is rank deficient)."""
        cfg = self.config
        arm = self.arm
        q = list(q0)
        lo, hi = frame.lo, frame.hi
        tx, ty, tz = frame.position
        wants = [w for w in (frame.normal, frame.finger) if w is not None]
        dmax = cfg.error_clamp_reach * arm.reach
        oclamp = cfg.orientation_clamp
        sigma_tol = 1e-6 * arm.reach
        its = 0
        while its < cfg.iterations:
            c = arm.chain(q)
            hx, hy, hz = c.hand
            ex, ey, ez = tx - hx, ty - hy, tz - hz
            e1n = math.sqrt(ex * ex + ey * ey + ez * ez)
            nows = [d for d, w in zip(arm.hand_rotation_axes(c.rotation),
                                      (frame.normal, frame.finger)) if w is not None]
            e2 = [a - b for want, now in zip(wants, nows) for a, b in zip(want, now)]
            e2n = math.sqrt(sum(x * x for x in e2))
            # Converged when the direction error, as an arc at the arm's reach, is tiny too.
            if max(e1n, e2n * arm.reach) <= cfg.tolerance_m:
                break
            if e1n > dmax:
                k = dmax / e1n
                ex, ey, ez = ex * k, ey * k, ez * k
            j1: list[cm.Vec3] = []
            for (px, py, pz), (wx, wy, wz) in zip(c.positions, c.axes):
                rx, ry, rz = hx - px, hy - py, hz - pz
                j1.append((wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx))
            q1 = list(q)
            vx = vy = vz = 0.0
            free: list[bool] = []
            g1: list[float] = []
            for i, (jx, jy, jz) in enumerate(j1):
                g = jx * ex + jy * ey + jz * ez
                f = not ((g > 0.0 and q[i] >= hi[i]) or (g < 0.0 and q[i] <= lo[i]))
                free.append(f)
                if not f:
                    g = 0.0
                g1.append(g)
                vx += g * jx
                vy += g * jy
                vz += g * jz
            vv = vx * vx + vy * vy + vz * vz
            alpha = (ex * vx + ey * vy + ez * vz) / vv if vv > 1e-300 else 0.0
            # Secondary task: each direction d should move by its error, less what the position
            # step already turned it by (w1 x d, w1 = sum dq1_i axis_i).
            w1x = w1y = w1z = 0.0
            for i, ((wx, wy, wz), g) in enumerate(zip(c.axes, g1)):
                x = q[i] + alpha * g
                x = lo[i] if x < lo[i] else hi[i] if x > hi[i] else x
                d = x - q[i]
                q1[i] = x
                w1x += d * wx
                w1y += d * wy
                w1z += d * wz
            k = oclamp / e2n if e2n > oclamp else 1.0
            errs: list[cm.Vec3] = []
            for j, (dx, dy, dz) in enumerate(nows):
                errs.append((k * e2[3 * j] - (w1y * dz - w1z * dy),
                             k * e2[3 * j + 1] - (w1z * dx - w1x * dz),
                             k * e2[3 * j + 2] - (w1x * dy - w1y * dx)))
            dq2 = cm.null_space_direction_step(j1, c.axes, nows, errs, free, q1, lo, hi,
                                               sigma_tol)
            if dq2 is None:  # rank-deficient position Jacobian: the SVD projector
                j2 = [[(w[1] * d[2] - w[2] * d[1], w[2] * d[0] - w[0] * d[2],
                        w[0] * d[1] - w[1] * d[0])[r] for w in c.axes]
                      for d in nows for r in range(3)]
                dq2 = cm.null_space_step(
                    np.array(j1).T, np.array(j2), np.array([x for e in errs for x in e]),
                    np.array(free), np.array(q1), np.array(lo), np.array(hi), sigma_tol,
                    None).tolist()
            q = [cm.clamp(x + d, a, b) for x, d, a, b in zip(q1, dq2, lo, hi)]
            its += 1
        return q, its
