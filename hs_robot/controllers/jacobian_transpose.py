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
priority. Both paths run in plain floats (numpy's per-call overhead dominates on 3-vectors); numpy
only serves the SVD projector where the position Jacobian is rank deficient.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel, Chain
from hs_robot.controllers import _common as cm

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class JTConfig(cm.JacobianSolverConfig):
    """Jacobian-transpose parameters (see :class:`~hs_robot.controllers._common.
    JacobianSolverConfig`): 3 gradient steps per frame, Buss's error clamp at 0.2 of the reach,
    warm-started while the target moves."""

    iterations: int = 3
    predict: bool = True


class JacobianTransposeController(cm.TaskPrioritySolver):
    """Jacobian-transpose IK controller (``"jt"``); parameters: see :class:`JTConfig`."""

    name = "jt"
    config: JTConfig

    def __init__(self, arm: ArmModel, config: JTConfig | None = None, **params: Any) -> None:
        super().__init__(arm)
        self.config = cm.build_config(JTConfig, config, params, "jt controller")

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

    def _solve_oriented(self, frame: cm.Frame, q: list[float]) -> tuple[list[float], Chain, int]:
        """Position task with an orientation task in its null space, in plain floats (numpy
        only for the null-space projector where the position Jacobian is rank deficient).

        Returns (q, forward kinematics at q, iterations): the loop ends on a fresh forward
        kinematics pass, which :func:`cm.finish` then reuses.
        """
        cfg = self.config
        arm = self.arm
        chain_of = arm.chain
        lo, hi = frame.lo, frame.hi
        tx, ty, tz = frame.position
        # (wanted world direction, the hand-frame axis that should point there), normal first.
        hand = arm.description.hand
        wants = [(w, a) for w, a in ((frame.normal, hand.palm_normal),
                                     (frame.finger, hand.finger_axis)) if w is not None]
        reach = arm.reach
        dmax = cfg.error_clamp_reach * reach
        oclamp = cfg.orientation_clamp
        sigma_tol = 1e-6 * reach
        its = 0
        while True:
            c = chain_of(q)
            if its >= cfg.iterations:
                return q, c, its
            hx, hy, hz = c.hand
            ex, ey, ez = tx - hx, ty - hy, tz - hz
            e1n = math.sqrt(ex * ex + ey * ey + ez * ez)
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = c.rotation
            # The wanted hand directions (hand-frame axes in the world) with their errors.
            dirs: list[cm.Vec3] = []
            e2: list[cm.Vec3] = []
            e2sq = 0.0
            for (wx, wy, wz), (lx, ly, lz) in wants:
                now = (r0 * lx + r1 * ly + r2 * lz, r3 * lx + r4 * ly + r5 * lz,
                       r6 * lx + r7 * ly + r8 * lz)
                ax, ay, az = wx - now[0], wy - now[1], wz - now[2]
                dirs.append(now)
                e2.append((ax, ay, az))
                e2sq += ax * ax
                e2sq += ay * ay
                e2sq += az * az
            e2n = math.sqrt(e2sq)
            # Converged when the direction error, as an arc at the arm's reach, is tiny too.
            if max(e1n, e2n * reach) <= cfg.tolerance_m:
                return q, c, its
            if e1n > dmax:
                k = dmax / e1n
                ex, ey, ez = ex * k, ey * k, ez * k
            axes = c.axes
            # Primary task: position Jacobian columns, the gradient J1^T e with joints against
            # the box in its direction removed, and Buss's step along it. A = J1 J1^T over the
            # free joints is gathered on the way for the null-space step.
            j1: list[cm.Vec3] = []
            g1: list[float] = []
            free: list[bool] = []
            vx = vy = vz = 0.0
            a00 = a01 = a02 = a11 = a12 = a22 = 0.0
            nfree = 0
            for (px, py, pz), (wx, wy, wz), x, a, b in zip(c.positions, axes, q, lo, hi):
                rx, ry, rz = hx - px, hy - py, hz - pz
                jx, jy, jz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
                j1.append((jx, jy, jz))
                g = jx * ex + jy * ey + jz * ez
                if (g > 0.0 and x >= b) or (g < 0.0 and x <= a):
                    free.append(False)
                    g1.append(0.0)
                else:
                    free.append(True)
                    g1.append(g)
                    vx += g * jx
                    vy += g * jy
                    vz += g * jz
                    nfree += 1
                    a00 += jx * jx
                    a01 += jx * jy
                    a02 += jx * jz
                    a11 += jy * jy
                    a12 += jy * jz
                    a22 += jz * jz
            vv = vx * vx + vy * vy + vz * vz
            alpha = (ex * vx + ey * vy + ez * vz) / vv if vv > 1e-300 else 0.0
            # Secondary task: each direction d should move by its error, less what the position
            # step already turned it by (w1 x d, w1 = sum dq1_i axis_i).
            q1: list[float] = []
            w1x = w1y = w1z = 0.0
            for (wx, wy, wz), qi, g, a, b in zip(axes, q, g1, lo, hi):
                x = qi + alpha * g
                x = a if x < a else b if x > b else x
                q1.append(x)
                d = x - qi
                w1x += d * wx
                w1y += d * wy
                w1z += d * wz
            k = oclamp / e2n if e2n > oclamp else 1.0
            errs: list[cm.Vec3] = []
            ux = uy = uz = 0.0  # J2^T e = [axis_i . u], u = sum_k d_k x e_k
            for (dx, dy, dz), (ax, ay, az) in zip(dirs, e2):
                ax = k * ax - (w1y * dz - w1z * dy)
                ay = k * ay - (w1z * dx - w1x * dz)
                az = k * az - (w1x * dy - w1y * dx)
                errs.append((ax, ay, az))
                ux += dy * az - dz * ay
                uy += dz * ax - dx * az
                uz += dx * ay - dy * ax
            qn = self._free_null_step(j1, axes, dirs, free, nfree, q1, lo, hi, ux, uy, uz,
                                      (a00, a01, a02, a11, a12, a22), sigma_tol)
            if qn is None:  # a joint blocked by the box, or J1 (nearly) singular
                step = cm.null_space_direction_step(j1, axes, dirs, errs, free, q1, lo, hi,
                                                    sigma_tol)
                if step is None:  # rank-deficient position Jacobian: the SVD projector
                    j2 = [[(w[1] * d[2] - w[2] * d[1], w[2] * d[0] - w[0] * d[2],
                            w[0] * d[1] - w[1] * d[0])[r] for w in axes]
                          for d in dirs for r in range(3)]
                    step = cm.null_space_step(
                        np.array(j1).T, np.array(j2), np.array([x for e in errs for x in e]),
                        np.array(free), np.array(q1), np.array(lo), np.array(hi), sigma_tol,
                        None).tolist()
                qn = []
                for x, d, a, b in zip(q1, step, lo, hi):
                    x += d
                    qn.append(a if x < a else b if x > b else x)
            q = qn
            its += 1

    @staticmethod
    def _free_null_step(j1: list[cm.Vec3], axes: list[cm.Vec3], dirs: list[cm.Vec3],
                        free: list[bool], nfree: int, q: list[float], lo: list[float],
                        hi: list[float], ux: float, uy: float, uz: float,
                        a: tuple[float, float, float, float, float, float], tol: float
                        ) -> list[float] | None:
        """The next iterate ``q`` + the null-space step, clipped into the box, for the common
        case of :func:`cm.null_space_direction_step` (A = J1 J1^T over the free joints already
        summed by the caller): the same arithmetic in one pass, or None when a joint would push
        against the box or J1 is not clearly of rank 3 (the caller then takes the general path,
        whose first pass is this one)."""
        if nfree == 0:
            return None
        a00, a01, a02, a11, a12, a22 = a
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        det = a00 * c00 + a01 * c01 + a02 * c02
        if not cm.full_rank3(a00, a01, a02, a11, a12, a22, det, tol * tol):
            return None
        h_all: list[float] = []
        y0 = y1 = y2 = 0.0
        for (jx, jy, jz), (wx, wy, wz), f in zip(j1, axes, free):
            h = wx * ux + wy * uy + wz * uz
            h_all.append(h)
            if f:
                y0 += jx * h
                y1 += jy * h
                y2 += jz * h
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        inv = 1.0 / det
        z0 = (c00 * y0 + c01 * y1 + c02 * y2) * inv
        z1 = (c01 * y0 + c11 * y1 + c12 * y2) * inv
        z2 = (c02 * y0 + c12 * y1 + c22 * y2) * inv
        gs: list[float] = []
        ox = oy = oz = 0.0
        for (jx, jy, jz), (wx, wy, wz), h, f in zip(j1, axes, h_all, free):
            if f:
                g = h - (jx * z0 + jy * z1 + jz * z2)
                ox += g * wx
                oy += g * wy
                oz += g * wz
                gs.append(g)
            else:
                gs.append(0.0)
        vv = 0.0
        for dx, dy, dz in dirs:
            vx, vy, vz = oy * dz - oz * dy, oz * dx - ox * dz, ox * dy - oy * dx
            vv += vx * vx + vy * vy + vz * vz
        alpha = (ox * ux + oy * uy + oz * uz) / vv if vv > 1e-300 else 0.0
        # Buss's step, checked against the box and scaled to fit it (scaling keeps it in the
        # null space, clipping joint by joint would not); q + step clipped on the way.
        step: list[float] = []
        out: list[float] = []
        scale = 1.0
        for g, x, lb, ub in zip(gs, q, lo, hi):
            d = alpha * g
            if d > 0.0:
                if x >= ub:
                    return None
                if x + d > ub:
                    scale = min(scale, max(ub - x, 0.0) / d)
            elif d < 0.0:
                if x <= lb:
                    return None
                if x + d < lb:
                    scale = min(scale, max(x - lb, 0.0) / -d)
            step.append(d)
            y = x + d
            out.append(lb if y < lb else ub if y > ub else y)
        if scale == 1.0:
            return out
        out = []
        for d, x, lb, ub in zip(step, q, lo, hi):
            y = x + scale * d
            out.append(lb if y < lb else ub if y > ub else y)
        return out
