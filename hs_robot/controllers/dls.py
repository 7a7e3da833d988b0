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

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel, Chain
from hs_robot.config import check_float
from hs_robot.controllers import _common as cm

FloatArray = npt.NDArray[np.float64]
#: The orientation step runs in floats while the position Jacobian's smallest singular value
#: is above this fraction of the reach (condition number of J1 J1^T below ~1e4, round-off
#: ~1e-12); closer to a singularity it takes numpy's SVD projector.
_FLOAT_SIGMA_REACH = 1e-2


@dataclass(frozen=True)
class DLSConfig(cm.JacobianSolverConfig):
    """Damped-least-squares parameters (lengths as fractions of the arm's reach).

    Attributes:
        iterations: maximum Gauss-Newton steps per frame (error_clamp_reach, orientation_clamp
            and predict: see :class:`~hs_robot.controllers._common.JacobianSolverConfig`).
        singular_threshold_reach: eps, the sigma_min [m/rad] below which damping starts.
        max_damping_reach: lambda_max [m/rad], the damping at a singularity.
        damping_floor_reach: damping always present [m/rad].
        orientation_damping: damping of the secondary (orientation) task [1/rad].
        reach_margin: a target beyond the reach sphere is replaced by the sphere's nearest
            point pulled this fraction of the reach inside (the arm then stops just short of
            stretched, away from the singularity).
    """

    iterations: int = 1
    singular_threshold_reach: float = 0.1
    max_damping_reach: float = 0.05
    damping_floor_reach: float = 1e-3
    orientation_damping: float = 0.1
    reach_margin: float = 0.005

    def __post_init__(self) -> None:
        super().__post_init__()
        src = "DLSConfig"
        for name in ("singular_threshold_reach", "max_damping_reach", "damping_floor_reach"):
            check_float(getattr(self, name), src, name, lo=0.0, hi=1.0, lo_open=True)
        check_float(self.orientation_damping, src, "orientation_damping", lo=0.0, hi=10.0,
                    lo_open=True)
        check_float(self.reach_margin, src, "reach_margin", lo=0.0, hi=0.5)


class DampedLeastSquaresController(cm.TaskPrioritySolver):
    """Damped-least-squares IK controller (``"dls"``); parameters: see :class:`DLSConfig`."""

    name = "dls"
    config: DLSConfig

    def __init__(self, arm: ArmModel, config: DLSConfig | None = None, **params: Any) -> None:
        super().__init__(arm)
        self.config = cm.build_config(DLSConfig, config, params, "dls controller")
        r = arm.reach
        self._eps2 = (self.config.singular_threshold_reach * r) ** 2
        self._lmax2 = (self.config.max_damping_reach * r) ** 2
        self._lmin2 = (self.config.damping_floor_reach * r) ** 2
        self._sigma_tol = 1e-6 * r
        self._float_sigma2 = (_FLOAT_SIGMA_REACH * r) ** 2

    def damping(self, sigma_min2: float) -> float:
        """lambda^2 [m^2/rad^2] for a squared smallest singular value [m^2/rad^2]."""
        lam2 = self._lmin2
        if sigma_min2 < self._eps2:
            lam2 += self._lmax2 * (1.0 - sigma_min2 / self._eps2)
        return lam2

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
            dq = self._clamped_step(cols, free, q, lo, hi, ex, ey, ez)
            q = [cm.clamp(x + d, a, b) for x, d, a, b in zip(q, dq, lo, hi)]
            its += 1

    def _clamped_step(self, cols: list[cm.Vec3], free: list[bool], q: list[float],
                      lo: list[float], hi: list[float], ex: float, ey: float, ez: float
                      ) -> list[float]:
        """Damped position step with the clamping loop; ``free`` is updated in place to the
        joints left free (the others are fixed on a bound of the box)."""
        n = len(q)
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
        return dq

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

    # --- with orientation: task priority, plain floats -------------------------------------------
    def _solve_oriented(self, frame: cm.Frame, q: list[float]) -> tuple[list[float], Chain, int]:
        """Position task first, orientation in its null space; returns (q, forward kinematics
        at q, iterations). Plain floats; numpy only where the position Jacobian is near
        singular or a joint blocks the secondary step (:func:`cm.null_space_step`)."""
        cfg = self.config
        arm = self.arm
        chain_of = arm.chain
        lo, hi = frame.lo, frame.hi
        tx, ty, tz = cm.inside_reach(arm, frame.position, cfg.reach_margin)
        # (wanted world direction, the hand-frame axis that should point there), normal first.
        hand = arm.description.hand
        wants = [(w, a) for w, a in ((frame.normal, hand.palm_normal),
                                     (frame.finger, hand.finger_axis)) if w is not None]
        reach = arm.reach
        dmax = cfg.error_clamp_reach * reach
        oclamp = cfg.orientation_clamp
        mu2 = cfg.orientation_damping ** 2
        n = len(q)
        its = 0
        while True:
            c = chain_of(q)
            if its >= cfg.iterations:
                return q, c, its
            hx, hy, hz = c.hand
            ex, ey, ez = tx - hx, ty - hy, tz - hz
            e1n = math.sqrt(ex * ex + ey * ey + ez * ez)
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = c.rotation
            dirs: list[cm.Vec3] = []
            e2: list[float] = []
            for (wx, wy, wz), (lx, ly, lz) in wants:
                now = (r0 * lx + r1 * ly + r2 * lz, r3 * lx + r4 * ly + r5 * lz,
                       r6 * lx + r7 * ly + r8 * lz)
                dirs.append(now)
                e2 += (wx - now[0], wy - now[1], wz - now[2])
            e2n = math.sqrt(sum(x * x for x in e2))
            if max(e1n, e2n * reach) <= cfg.tolerance_m:
                return q, c, its
            if e1n > dmax:
                k = dmax / e1n
                ex, ey, ez = ex * k, ey * k, ez * k
            axes = c.axes
            cols = [(wy * (hz - pz) - wz * (hy - py), wz * (hx - px) - wx * (hz - pz),
                     wx * (hy - py) - wy * (hx - px))
                    for (px, py, pz), (wx, wy, wz) in zip(c.positions, axes)]
            free = [True] * n
            dq1 = self._clamped_step(cols, free, q, lo, hi, ex, ey, ez)
            q1 = [a if x < a else b if x > b else x
                  for x, a, b in zip(map(float.__add__, q, dq1), lo, hi)]
            # The orientation error left after the primary step: J2 dq1 = w1 x d_k with
            # w1 = sum dq1_i axis_i.
            w1x = w1y = w1z = 0.0
            for d, (wx, wy, wz) in zip(dq1, axes):
                w1x += d * wx
                w1y += d * wy
                w1z += d * wz
            k = oclamp / e2n if e2n > oclamp else 1.0
            errs: list[float] = []
            for j, (dx, dy, dz) in enumerate(dirs):
                errs += (k * e2[3 * j] - (w1y * dz - w1z * dy),
                         k * e2[3 * j + 1] - (w1z * dx - w1x * dz),
                         k * e2[3 * j + 2] - (w1x * dy - w1y * dx))
            qn = self._null_step(cols, axes, dirs, errs, free, q1, lo, hi, mu2)
            if qn is None:
                j2 = [[(w[1] * d[2] - w[2] * d[1], w[2] * d[0] - w[0] * d[2],
                        w[0] * d[1] - w[1] * d[0])[r] for w in axes]
                      for d in dirs for r in range(3)]
                dq2 = cm.null_space_step(np.array(cols).T, np.array(j2), np.array(errs),
                                         np.array(free), np.array(q1), np.array(lo),
                                         np.array(hi), self._sigma_tol, mu2).tolist()
                qn = [a if x < a else b if x > b else x
                      for x, a, b in zip(map(float.__add__, q1, dq2), lo, hi)]
            q = qn
            its += 1

    def _null_step(self, cols: list[cm.Vec3], axes: list[cm.Vec3], dirs: list[cm.Vec3],
                   errs: list[float], free: list[bool], q: list[float], lo: list[float],
                   hi: list[float], mu2: float) -> list[float] | None:
        """``q`` plus the damped secondary step in the null space of the position Jacobian,
        fitted into the box: :func:`cm.null_space_step` (damping ``mu2``) in floats.

        With J1 the free joints' position Jacobian (full rank, A = J1 J1^T), the projector is
        N = I - J1^T A^-1 J1, J2N = J2 N row by row (J2's columns are axis_i x d_k), and the step
        J2N^T (J2N J2N^T + mu2 I)^-1 e by Cholesky. Returns None where the general path is
        needed: no free joint, J1 near singular (``_FLOAT_SIGMA_REACH``), or a joint the step
        pushes against the box (that path drops it and solves again).
        """
        idx = [i for i, f in enumerate(free) if f]
        if not idx:
            return None
        j1 = [cols[i] for i in idx]
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        for x, y, z in j1:
            a00 += x * x
            a01 += x * y
            a02 += x * z
            a11 += y * y
            a12 += y * z
            a22 += z * z
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        det = a00 * c00 + a01 * c01 + a02 * c02
        # Only where J1 is well conditioned: the normal equations square its condition number,
        # which the SVD projector of the general path does not.
        if not cm.full_rank3(a00, a01, a02, a11, a12, a22, det, self._float_sigma2):
            return None
        inv = 1.0 / det
        c00 *= inv
        c01 *= inv
        c02 *= inv
        c11 = (a00 * a22 - a02 * a02) * inv
        c12 = (a01 * a02 - a00 * a12) * inv
        c22 = (a00 * a11 - a01 * a01) * inv
        # Rows of J2N = J2 - (J2 J1^T) A^-1 J1, one per direction component.
        rows: list[list[float]] = []
        for dx, dy, dz in dirs:
            for comp in range(3):
                if comp == 0:
                    r = [axes[i][1] * dz - axes[i][2] * dy for i in idx]
                elif comp == 1:
                    r = [axes[i][2] * dx - axes[i][0] * dz for i in idx]
                else:
                    r = [axes[i][0] * dy - axes[i][1] * dx for i in idx]
                b0 = b1 = b2 = 0.0
                for v, (x, y, z) in zip(r, j1):
                    b0 += v * x
                    b1 += v * y
                    b2 += v * z
                z0 = c00 * b0 + c01 * b1 + c02 * b2
                z1 = c01 * b0 + c11 * b1 + c12 * b2
                z2 = c02 * b0 + c12 * b1 + c22 * b2
                rows.append([v - (x * z0 + y * z1 + z * z2) for v, (x, y, z) in zip(r, j1)])
        sol = _spd_solve([[sum(u * v for u, v in zip(ra, rb)) + (mu2 if a == b else 0.0)
                           for b, rb in enumerate(rows[: a + 1])]
                          for a, ra in enumerate(rows)], errs)
        step = [0.0] * len(q)
        for col, i in enumerate(idx):
            d = 0.0
            for row, yr in zip(rows, sol):
                d += row[col] * yr
            if (d > 0.0 and q[i] >= hi[i]) or (d < 0.0 and q[i] <= lo[i]):
                return None
            step[i] = d
        s = 1.0
        for x, d, a, b in zip(q, step, lo, hi):
            if d > 0.0 and x + d > b:
                s = min(s, max(b - x, 0.0) / d)
            elif d < 0.0 and x + d < a:
                s = min(s, max(x - a, 0.0) / -d)
        out: list[float] = []
        for x, d, a, b in zip(q, step, lo, hi):
            x += s * d
            out.append(a if x < a else b if x > b else x)
        return out


def _spd_solve(m: list[list[float]], e: Sequence[float]) -> list[float]:
    """Solve M y = e for a symmetric positive definite M given by its lower triangle (row a
    holds M[a][0..a]), by Cholesky; k <= 6 here, so plain floats beat a LAPACK call."""
    k = len(m)
    low: list[list[float]] = []
    for a in range(k):
        row = m[a]
        la: list[float] = []
        for b in range(a + 1):
            lb = low[b] if b < a else la
            s = row[b]
            for p in range(b):
                s -= la[p] * lb[p]
            la.append(math.sqrt(s) if a == b else s / lb[b])
        low.append(la)
    z: list[float] = []
    for a in range(k):
        s = e[a]
        la = low[a]
        for p in range(a):
            s -= la[p] * z[p]
        z.append(s / la[a])
    y = [0.0] * k
    for a in range(k - 1, -1, -1):
        s = z[a]
        for p in range(a + 1, k):
            s -= low[p][a] * y[p]
        y[a] = s / low[a][a]
    return y
