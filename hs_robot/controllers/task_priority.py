"""Task priority: hand position first, hand orientation in what redundancy is left.

The Jacobian solvers (JT, DLS) share the frame of :class:`TaskPrioritySolver`: a position-only
path, and an oriented path where each iteration takes a *primary* (position) step and then a
*secondary* (hand-direction) step in the null space of the position Jacobian restricted to the
joints still free (Siciliano & Slotine 1991). The secondary step is computed in plain floats
(:func:`float_null_step`: Buss's transpose step for JT, a damped step for DLS); where the
position Jacobian is near singular the numpy reference :func:`null_space_step` with its exact
SVD projector takes over (:func:`numpy_null_step`).

Notation: J1 (3, n) is the position Jacobian, its columns ``cols`` (axis_i x (hand - joint_i));
the secondary task is "hand direction d_k should move by e_k" for the current palm normal and/or
finger direction ``dirs``, whose Jacobian J2 has the columns axis_i x d_k.
"""

from __future__ import annotations

import abc
import functools
import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel, Chain
from hs_robot.arm.floatmath import (
    Sym3,
    Vec3,
    cross,
    full_rank3,
    gram3,
    inverse3_sym,
    solve_gram,
)
from hs_robot.arm.model import Mat3
from hs_robot.controllers.config import JacobianSolverConfig
from hs_robot.controllers.frame import Frame, clip_step
from hs_robot.controllers.reach import inside_reach
from hs_robot.controllers.solver import Iterate, IterativeController

FloatArray = npt.NDArray[np.float64]
#: The secondary step runs in floats while the position Jacobian's smallest singular value is
#: above this fraction of the reach (condition number of J1 J1^T below ~1e4, round-off ~1e-12);
#: closer to a singularity it takes numpy's SVD projector.
FLOAT_SIGMA_REACH = 1e-2
#: The secondary step is skipped while the direction error left after the primary step, as an
#: arc at the arm's reach, is below this fraction of ``tolerance_m``: the step would be as small
#: (both steps are linear in the error), and on a shake path that keeps the hand's turn the
#: error is round-off.
SECONDARY_SKIP = 1e-2
#: (wanted world direction, the hand-frame axis that should point there).
Want = tuple[Vec3, Vec3]


class TaskPrioritySolver(IterativeController):
    """Shared frame of the Jacobian solvers (JT, DLS).

    A position-only path, and a path with an orientation task (:meth:`_solve_oriented`, the
    same for both solvers around their own primary and secondary steps), both warm-started by a
    :class:`~hs_robot.controllers.predictor.Predictor` when ``config.predict``.
    """

    config: JacobianSolverConfig
    #: (columns, free joints, A) of the last primary solve, for the secondary step to reuse.
    _last_gram: tuple[list[Vec3], list[bool], Sym3] | None = None

    def _warm_start(self, frame: Frame) -> bool:
        return self.config.predict

    def _iterate(self, frame: Frame, q: list[float]) -> Iterate:
        if frame.normal is not None or frame.finger is not None:  # frame.oriented
            return self._solve_oriented(frame, q)
        return self._solve_position(frame, q)

    @functools.cached_property
    def _oriented_constants(self) -> tuple[float, float, Vec3, Vec3]:
        """This solver's per-step constants of the oriented path, worked out once.

        (largest position error per step [m], the secondary step's skip threshold (squared, as
        a direction error), palm normal and finger axis in the hand frame).
        """
        reach = self.arm.reach
        hand = self.arm.description.hand
        return (self.config.error_clamp_reach * reach,
                (SECONDARY_SKIP * self.config.tolerance_m / reach) ** 2,
                hand.palm_normal, hand.finger_axis)

    def _gram(self, cols: list[Vec3], free: list[bool]) -> Sym3:
        """A = J J^T over the free columns; the secondary step of the same iteration reuses it."""
        a = gram3(cols, free)
        self._last_gram = (cols, list(free), a)
        return a

    def _gram_for(self, cols: list[Vec3], free: list[bool]) -> Sym3 | None:
        """The primary step's A if it was taken over these columns and free joints, else None."""
        last = self._last_gram
        if last is not None and last[0] is cols and last[1] == free:
            return last[2]
        return None

    def _aim(self, frame: Frame) -> Vec3:
        """The point the position task aims at [m].

        That is the target, pulled just inside the reach sphere when it lies beyond
        (``config.reach_margin``).
        """
        return inside_reach(self.arm, frame.position, self.config.reach_margin, self._facts)

    @abc.abstractmethod
    def _primary_solve(self, cols: list[Vec3], free: list[bool], e: Vec3) -> list[float]:
        """The solver's position step [rad] toward the error ``e`` [m], over the ``free`` joints.

        Limits are not its concern: :func:`clamped_step` fixes joints that would leave the box
        and asks again for the others.
        """

    def _solve_position(self, frame: Frame, q: list[float]) -> Iterate:
        """Iterations toward a position-only target, in plain floats.

        Returns where they ended: with forward kinematics at q if they stopped on a tolerance,
        or only the hand there once the iterations ran out (the last pass needs no more).
        """
        cfg = self.config
        chain_of = self.arm.chain
        target = self._aim(frame)
        lo, hi = frame.lo, frame.hi
        tol_sq = cfg.tolerance_m * cfg.tolerance_m
        max_err = cfg.error_clamp_reach * self.arm.reach
        # Joints that cannot move the hand (a roll about it) are left out: their column is
        # round-off.
        mask = self._facts.hand_mask
        solve = self._primary_solve
        its = 0
        c = chain_of(q)
        while True:
            e, dist_sq = clamped_error(target, c.hand, max_err)
            if dist_sq <= tol_sq:
                return Iterate(q, its, c)
            q = clamped_step(position_columns(c), list(mask), q, lo, hi, e, solve)
            its += 1
            if its >= cfg.iterations:  # (config: at least one iteration)
                return Iterate(q, its, hand=self.arm.hand_at(q))
            c = chain_of(q)

    def _primary_step(self, cols: list[Vec3], q: list[float], lo: list[float], hi: list[float],
                      e: Vec3) -> tuple[list[float], list[float], list[bool]]:
        """The position step toward the (clamped) error ``e`` [m], with the clamping loop.

        Returns:
            (the new iterate inside the box, the joint increments the secondary task sees as
            already done, which joints are left free for the secondary step: those the loop did
            not fix on a bound).
        """
        n = len(q)
        free = [True] * n
        # The common case first: the unconstrained step stays in the box, where the clamping
        # loop would stop after this very solve (the same floats, without its bookkeeping).
        q1 = [x + d for x, d in zip(q, self._primary_solve(cols, free, e))]
        for y, a, b in zip(q1, lo, hi):
            if not a <= y <= b:  # False for NaN too: the loop decides
                free = [True] * n
                q1 = clamped_step(cols, free, q, lo, hi, e, self._primary_solve)
                break
        return q1, [a - b for a, b in zip(q1, q)], free

    @abc.abstractmethod
    def _secondary_step(self, cols: list[Vec3], axes: list[Vec3], dirs: list[Vec3],
                        errs: list[Vec3], free: list[bool], q: list[float], lo: list[float],
                        hi: list[float]) -> list[float]:
        """The hand-direction step [rad] from ``q``, fitted into the box.

        It lies in the null space of the free joints' position Jacobian.
        """

    def _solve_oriented(self, frame: Frame, q: list[float]) -> Iterate:
        """Position task with an orientation task in its null space, in plain floats.

        Returns where the iterations ended, with the forward kinematics at q (converged) or
        the hand there (iterations ran out), which :func:`~hs_robot.controllers.frame.finish`
        then reuses.
        """
        cfg = self.config
        arm = self.arm
        chain_of = arm.chain
        lo, hi = frame.lo, frame.hi
        tx, ty, tz = self._aim(frame)
        max_err, skip_sq, palm, finger = self._oriented_constants
        # wanted_directions, with the hand axes looked up once.
        wants: list[Want] = []
        if frame.normal is not None:
            wants.append((frame.normal, palm))
        if frame.finger is not None:
            wants.append((frame.finger, finger))
        reach = arm.reach
        its = 0
        c = chain_of(q)
        while True:
            hx, hy, hz = c.hand
            ex, ey, ez = tx - hx, ty - hy, tz - hz
            pos_norm = math.sqrt(ex * ex + ey * ey + ez * ez)
            dirs, dir_errs, dir_norm = direction_errors(c.rotation, wants)
            # Converged when the direction error, as an arc at the arm's reach, is tiny too.
            if max(pos_norm, dir_norm * reach) <= cfg.tolerance_m:
                return Iterate(q, its, c)
            if pos_norm > max_err:
                k = max_err / pos_norm
                ex, ey, ez = ex * k, ey * k, ez * k
            scale = cfg.orientation_clamp / dir_norm if dir_norm > cfg.orientation_clamp else 1.0
            q = self._oriented_step(c, q, lo, hi, (ex, ey, ez), dirs, dir_errs, scale, skip_sq)
            its += 1
            if its >= cfg.iterations:  # (config: at least one iteration)
                return Iterate(q, its, hand=self.arm.hand_at(q))
            c = chain_of(q)

    def _oriented_step(self, c: Chain, q: list[float], lo: list[float], hi: list[float],
                       e: Vec3, dirs: list[Vec3], dir_errs: list[Vec3], scale: float,
                       skip_sq: float) -> list[float]:
        """One iteration of :meth:`_solve_oriented` from its forward kinematics ``c`` at ``q``.

        The position step toward the (clamped) error ``e`` [m], then, unless what it leaves of
        the direction errors (``dir_errs`` of the current directions ``dirs``, scaled by
        ``scale``) is below ``skip_sq``, the direction step in its null space. Returns the new
        iterate, inside the box [lo, hi].
        """
        cols = position_columns(c)
        q1, done, free = self._primary_step(cols, q, lo, hi, e)
        errs = residual_direction_errors(done, c.axes, dirs, dir_errs, scale)
        left_sq = 0.0
        for ax, ay, az in errs:
            left_sq += ax * ax + ay * ay + az * az
        if left_sq > skip_sq:
            step = self._secondary_step(cols, c.axes, dirs, errs, free, q1, lo, hi)
            return clip_step(q1, step, lo, hi)
        return q1


# --- the two tasks' quantities -------------------------------------------------------------------
def clamped_error(target: Vec3, hand: Vec3, max_err: float) -> tuple[Vec3, float]:
    """The position error target - hand [m] shortened to at most ``max_err``, and |error|^2.

    Buss & Kim's clamp: far targets are approached along a straight line. The squared distance
    [m^2] is the one before clamping.
    """
    ex, ey, ez = target[0] - hand[0], target[1] - hand[1], target[2] - hand[2]
    dist_sq = ex * ex + ey * ey + ez * ez
    if dist_sq > max_err * max_err:
        k = max_err / math.sqrt(dist_sq)
        ex, ey, ez = ex * k, ey * k, ez * k
    return (ex, ey, ez), dist_sq


def position_columns(chain: Chain) -> list[Vec3]:
    """The position Jacobian's columns axis_i x (hand - joint_i) [m/rad]."""
    hx, hy, hz = chain.hand
    return [(wy * (hz - pz) - wz * (hy - py), wz * (hx - px) - wx * (hz - pz),
             wx * (hy - py) - wy * (hx - px))
            for (px, py, pz), (wx, wy, wz) in zip(chain.positions, chain.axes)]


def wanted_directions(arm: ArmModel, frame: Frame) -> list[Want]:
    """The target's hand directions, each with the hand-frame axis that should point there.

    Palm normal first, then finger.
    """
    hand = arm.description.hand
    return [(w, a) for w, a in ((frame.normal, hand.palm_normal),
                                (frame.finger, hand.finger_axis)) if w is not None]


def direction_errors(rotation: Mat3, wants: Sequence[Want]
                     ) -> tuple[list[Vec3], list[Vec3], float]:
    """The hand's current directions for ``wants``, their errors and the errors' joint norm.

    An error is the wanted direction minus the current one.
    """
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = rotation
    dirs: list[Vec3] = []
    errs: list[Vec3] = []
    norm_sq = 0.0
    for (wx, wy, wz), (lx, ly, lz) in wants:
        now = (r0 * lx + r1 * ly + r2 * lz, r3 * lx + r4 * ly + r5 * lz,
               r6 * lx + r7 * ly + r8 * lz)
        ax, ay, az = wx - now[0], wy - now[1], wz - now[2]
        dirs.append(now)
        errs.append((ax, ay, az))
        norm_sq += ax * ax
        norm_sq += ay * ay
        norm_sq += az * az
    return dirs, errs, math.sqrt(norm_sq)


def residual_direction_errors(done: Sequence[float], axes: Sequence[Vec3],
                              dirs: Sequence[Vec3], errs: Sequence[Vec3], scale: float
                              ) -> list[Vec3]:
    """The direction errors, scaled by ``scale``, less what the increments ``done`` turn them.

    That turn is J2 dq = w x d_k with w = sum dq_i axis_i.
    """
    w1x = w1y = w1z = 0.0
    for d, (wx, wy, wz) in zip(done, axes):
        w1x += d * wx
        w1y += d * wy
        w1z += d * wz
    out: list[Vec3] = []
    for (dx, dy, dz), (ax, ay, az) in zip(dirs, errs):
        out.append((scale * ax - (w1y * dz - w1z * dy),
                    scale * ay - (w1z * dx - w1x * dz),
                    scale * az - (w1x * dy - w1y * dx)))
    return out


def clamped_step(cols: list[Vec3], free: list[bool], q: Sequence[float], lo: Sequence[float],
                 hi: Sequence[float], e: Vec3,
                 solve: Callable[[list[Vec3], list[bool], Vec3], list[float]]) -> list[float]:
    """The iterate after the step ``solve`` takes toward ``e`` [m], joints kept in the box.

    Baerlocher & Boulic's clamping loop: a joint whose step would cross its bound of the box is
    fixed on that bound, its share of the motion is taken from the error, and the remaining
    joints are solved again; at most one pass per joint. ``free`` is updated in place to the
    joints left free.

    Args:
        cols: the position Jacobian's columns [m/rad].
        free: the joints that may move (updated).
        q: the iterate [rad], inside the box [lo, hi].
        lo: the box's lower bounds [rad].
        hi: the box's upper bounds [rad].
        e: the position error to remove [m].
        solve: (cols, free, error) -> the unconstrained step [rad] (0 on joints not free).

    Returns:
        The new iterate [rad], inside the box.
    """
    n = len(q)
    rx, ry, rz = e  # error left for the free joints
    out = list(q)  # joints not free stay; joints fixed on a bound take it
    for _ in range(n):
        d = solve(cols, free, (rx, ry, rz))
        hit = False
        for i, (di, x, a, b, on) in enumerate(zip(d, q, lo, hi, free)):
            if on:
                y = x + di
                if a <= y <= b:
                    out[i] = y
                    continue
                # Fix the joint on the bound; its motion is no longer free.
                y = b if y > b else a
                out[i] = y
                free[i] = False
                di = y - x
                jx, jy, jz = cols[i]
                rx -= jx * di
                ry -= jy * di
                rz -= jz * di
                hit = True
        if not hit or not any(free):
            break
    return out


def fit_scale(q: Sequence[float], step: Sequence[float], lo: Sequence[float],
              hi: Sequence[float]) -> float:
    """Largest s in [0, 1] with lo <= q + s * step <= hi (``q`` itself inside).

    Scaling the whole step keeps it in the null space; clipping joint by joint would not.
    """
    s = 1.0
    for x, d, a, b in zip(q, step, lo, hi):
        if d > 0.0 and x + d > b:
            s = min(s, max(b - x, 0.0) / d)
        elif d < 0.0 and x + d < a:
            s = min(s, max(x - a, 0.0) / -d)
    return s


# --- the secondary step in floats ----------------------------------------------------------------
def tangent_rows(dirs: Sequence[Vec3], errs: Sequence[Vec3]) -> list[tuple[Vec3, float]]:
    """The direction task in the tangent planes of its current directions: (u, e) per row.

    A direction d moves by w x d for a joint rotation w, so its Jacobian J2 (rows t . (axis_i x d)
    for the world axes t) has rank 2 and its range is the plane perpendicular to d. In an
    orthonormal basis t1, t2 = d x t1 of that plane the two rows are axis_i . t2 and
    -axis_i . t1, i.e. axis_i . u for u = t2 and u = -t1, with the errors e . t1 and e . t2. The
    least-squares problems on these rows and on the three world rows have the same solutions
    (the error along d is out of reach to first order), on two thirds of the rows.
    """
    out: list[tuple[Vec3, float]] = []
    for (dx, dy, dz), (ex, ey, ez) in zip(dirs, errs):
        # t1 = d x (the world axis along d's smallest component), normalised.
        ax, ay, az = abs(dx), abs(dy), abs(dz)
        if ax <= ay and ax <= az:
            t1x, t1y, t1z = 0.0, dz, -dy
        elif ay <= az:
            t1x, t1y, t1z = -dz, 0.0, dx
        else:
            t1x, t1y, t1z = dy, -dx, 0.0
        k = 1.0 / math.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
        t1x, t1y, t1z = t1x * k, t1y * k, t1z * k
        t2x, t2y, t2z = dy * t1z - dz * t1y, dz * t1x - dx * t1z, dx * t1y - dy * t1x
        out.append(((t2x, t2y, t2z), ex * t1x + ey * t1y + ez * t1z))
        out.append(((-t1x, -t1y, -t1z), ex * t2x + ey * t2y + ez * t2z))
    return out


def float_null_step(cols: Sequence[Vec3], axes: Sequence[Vec3], dirs: Sequence[Vec3],
                    errs: Sequence[Vec3], free: Sequence[bool], q: Sequence[float],
                    lo: Sequence[float], hi: Sequence[float], damping2: float | None,
                    sigma2: float, gram: Sym3 | None = None) -> list[float] | None:
    """:func:`null_space_step` in plain floats: JT's transpose step or DLS's damped step.

    With J1 the active joints' position Jacobian and A = J1 J1^T, the null-space projector is
    N = I - J1^T A^-1 J1 (the SVD projector of :func:`null_space_projector` when J1 has full rank
    3); the direction task is taken on its tangent rows (:func:`tangent_rows`), so J2 N has two
    rows per direction. The step is Buss's transpose step along (J2 N)^T e (``damping2`` None) or
    the damped least-squares step (J2 N)^T (J2 N (J2 N)^T + damping2 I)^-1 e. Joints resting on a
    bound the step pushes outward are dropped and the step is computed again; with three joints
    left (and J1 of full rank) there is no null space and the step is zero (a ratio of round-off
    quantities otherwise). Then the whole step is scaled into the box (as :func:`fit_scale`
    does). ``gram`` is A over the ``free`` joints if the caller has it (the primary step's).
    DLS's damped step takes a 2x2 system on one direction's two tangent rows; with more
    directions (the palm normal and the finger: four rows) it is solved in an orthonormal basis
    of the null space, an m x m system for its m = 1 or 2 dimensions (:func:`null_basis`), and
    on the projected rows (a Cholesky of the rows' Gram) only for a larger null space.

    Returns:
        The step [rad], or None where the SVD path is needed: J1 near singular (smallest
        eigenvalue of A at most ``sigma2``; the normal equations square J1's condition number).
    """
    if damping2 is None:
        return _transpose_null_step(cols, axes, dirs, errs, free, q, lo, hi, sigma2, gram)
    one = len(dirs) == 1
    rows_u = tangent_rows(dirs, errs)

    def damped(a_inv: Sym3, active: list[bool]) -> list[float]:
        a00, a01, a02, a11, a12, a22 = a_inv
        if one:
            # One direction: its two tangent rows r, s projected by N = I - J1^T A^-1 J1, the
            # 2x2 damped system on N's Gram (|N r|^2 = r.r - B.A^-1 B with B = J1 r), the step
            # N (y0 r + y1 s).
            ((ux, uy, uz), e0), ((sx, sy, sz), e1) = rows_u
            xs: list[float] = []
            ys: list[float] = []
            b0 = b1 = b2 = c0 = c1 = c2 = xx = xy = yy = 0.0
            for (wx, wy, wz), (jx, jy, jz), on in zip(axes, cols, active):
                if on:
                    x = wx * ux + wy * uy + wz * uz
                    y = wx * sx + wy * sy + wz * sz
                    b0 += jx * x
                    b1 += jy * x
                    b2 += jz * x
                    c0 += jx * y
                    c1 += jy * y
                    c2 += jz * y
                    xx += x * x
                    xy += x * y
                    yy += y * y
                else:
                    x = y = 0.0
                xs.append(x)
                ys.append(y)
            z0 = a00 * b0 + a01 * b1 + a02 * b2  # A^-1 B
            z1 = a01 * b0 + a11 * b1 + a12 * b2
            z2 = a02 * b0 + a12 * b1 + a22 * b2
            y0 = a00 * c0 + a01 * c1 + a02 * c2  # A^-1 C
            y1 = a01 * c0 + a11 * c1 + a12 * c2
            y2 = a02 * c0 + a12 * c1 + a22 * c2
            g00 = xx - (b0 * z0 + b1 * z1 + b2 * z2) + damping2
            g01 = xy - (b0 * y0 + b1 * y1 + b2 * y2)
            g11 = yy - (c0 * y0 + c1 * y1 + c2 * y2) + damping2
            inv = 1.0 / (g00 * g11 - g01 * g01)
            w0 = (g11 * e0 - g01 * e1) * inv
            w1 = (g00 * e1 - g01 * e0) * inv
            k0, k1, k2 = w0 * z0 + w1 * y0, w0 * z1 + w1 * y1, w0 * z2 + w1 * y2
            return [(w0 * x + w1 * y - (jx * k0 + jy * k1 + jz * k2)) if on else 0.0
                    for x, y, (jx, jy, jz), on in zip(xs, ys, cols, active)]
        basis = null_basis(cols, active, a_inv)
        return (_projected_rows_step(rows_u, axes, cols, active, a_inv, damping2)
                if basis is None else _basis_step(rows_u, axes, basis, damping2))

    return _drop_blocked(damped, cols, free, q, lo, hi, sigma2, gram)


def _drop_blocked(step_of: Callable[[Sym3, list[bool]], list[float]], cols: Sequence[Vec3],
                  free: Sequence[bool], q: Sequence[float], lo: Sequence[float],
                  hi: Sequence[float], sigma2: float, gram: Sym3 | None) -> list[float] | None:
    """The null-space step of ``step_of(A^-1, active)``, with blocked joints dropped.

    The loop :func:`float_null_step` describes, for both its steps: A = J1 J1^T over the active
    joints (``gram`` if the caller has it over ``free``), None where J1 is near singular, a zero
    step once three joints are left, the joints a step pushes outward off a bound dropped and
    the step computed again, then the whole step scaled into the box.
    """
    n = len(q)
    active = list(free)
    step = [0.0] * n
    scale = 1.0
    for _ in range(n):
        a = gram if gram is not None else gram3(cols, active)
        gram = None  # it was A over ``free``; a joint blocked below changes the set
        if not full_rank3(a, sigma2):
            return None
        if active.count(True) <= 3:
            return [0.0] * n
        step = step_of(inverse3_sym(a), active)
        scale, blocked = _fit_or_block(step, q, lo, hi, active)
        if not blocked:
            break
    return step if scale == 1.0 else [scale * d for d in step]


def _fit_or_block(step: Sequence[float], q: Sequence[float], lo: Sequence[float],
                  hi: Sequence[float], active: list[bool]) -> tuple[float, bool]:
    """The null-space step's fit into the box: (scale, whether a joint was blocked).

    Joints on a bound the step pushes outward are dropped from ``active`` (the caller computes
    the step again without them); otherwise the scale is the largest in [0, 1] keeping the whole
    step in the box, found in one pass (as :func:`fit_scale`).
    """
    blocked = False
    scale = 1.0
    for i, (d, x, lb, ub) in enumerate(zip(step, q, lo, hi)):
        if d > 0.0:
            if x >= ub:
                if active[i]:
                    active[i] = False
                    blocked = True
                scale = 0.0
            elif x + d > ub:
                scale = min(scale, (ub - x) / d)
        elif d < 0.0:
            if x <= lb:
                if active[i]:
                    active[i] = False
                    blocked = True
                scale = 0.0
            elif x + d < lb:
                scale = min(scale, (x - lb) / -d)
    return scale, blocked


def _transpose_null_step(cols: Sequence[Vec3], axes: Sequence[Vec3], dirs: Sequence[Vec3],
                         errs: Sequence[Vec3], free: Sequence[bool], q: Sequence[float],
                         lo: Sequence[float], hi: Sequence[float], sigma2: float,
                         gram: Sym3 | None) -> list[float] | None:
    """:func:`float_null_step` for JT (no damping): Buss's transpose step in the null space.

    J2^T e = axis_i . m with m = sum_k d_k x e_k (the tangent rows give the same vector), and
    the step is Buss's along g = N J2^T e: one projection, no rows, inside the loop both steps
    share (:func:`_drop_blocked`). The projection's arithmetic (:func:`_null_projected`) is
    written out, in the same order: it runs on every oriented JT iteration, where the calls
    cost as much as the sums.
    """
    mx = my = mz = 0.0
    for (dx, dy, dz), (ex, ey, ez) in zip(dirs, errs):
        mx += dy * ez - dz * ey
        my += dz * ex - dx * ez
        mz += dx * ey - dy * ex

    def transpose(a_inv: Sym3, active: list[bool]) -> list[float]:
        a00, a01, a02, a11, a12, a22 = a_inv
        # g = N r for r_i = axis_i . m over the active joints (:func:`_null_projected`).
        r: list[float] = []
        b0 = b1 = b2 = 0.0
        for (wx, wy, wz), (jx, jy, jz), on in zip(axes, cols, active):
            x = wx * mx + wy * my + wz * mz if on else 0.0
            r.append(x)
            b0 += jx * x
            b1 += jy * x
            b2 += jz * x
        z0 = a00 * b0 + a01 * b1 + a02 * b2  # A^-1 J1 r
        z1 = a01 * b0 + a11 * b1 + a12 * b2
        z2 = a02 * b0 + a12 * b1 + a22 * b2
        g: list[float] = []
        vx = vy = vz = 0.0  # w = sum g_i axis_i: the direction task moves by w x d_k
        for x, (jx, jy, jz), (wx, wy, wz), on in zip(r, cols, axes, active):
            gi = (x - (jx * z0 + jy * z1 + jz * z2)) if on else 0.0
            g.append(gi)
            vx += gi * wx
            vy += gi * wy
            vz += gi * wz
        vv = ev = 0.0
        for (dx, dy, dz), (ex, ey, ez) in zip(dirs, errs):
            px, py, pz = vy * dz - vz * dy, vz * dx - vx * dz, vx * dy - vy * dx
            vv += px * px + py * py + pz * pz
            ev += ex * px + ey * py + ez * pz
        alpha = ev / vv if vv > 1e-300 else 0.0
        return [alpha * gi for gi in g]

    return _drop_blocked(transpose, cols, free, q, lo, hi, sigma2, gram)


def null_basis(cols: Sequence[Vec3], active: Sequence[bool], a_inv: Sym3
               ) -> list[list[float]] | None:
    """An orthonormal basis of the null space of the active joints' J1, if it has 1 or 2 vectors.

    The projector onto it is N = I - J1^T A^-1 J1 (on the active joints, J1 of full rank 3),
    whose column i is e_i - J1^T (A^-1 c_i); Gram-Schmidt on the column with the largest
    diagonal entry N_ii, then on the one with the most left once that is removed (N_jj - z_j^2:
    N z = z for z in its range). The diagonal sums to the dimension, so each pivot is at least
    1/n: no cancellation.

    Returns:
        The basis vectors (each n long, 0 on inactive joints), or None for a null space of
        more than 2 dimensions (more than 5 active joints), which the caller solves by rows.
    """
    m = active.count(True) - 3
    if m < 1 or m > 2:
        return None
    a00, a01, a02, a11, a12, a22 = a_inv
    ds: list[Vec3] = []  # A^-1 c_i
    diag: list[float] = []  # N_ii
    for (jx, jy, jz), on in zip(cols, active):
        d0 = a00 * jx + a01 * jy + a02 * jz
        d1 = a01 * jx + a11 * jy + a12 * jz
        d2 = a02 * jx + a12 * jy + a22 * jz
        ds.append((d0, d1, d2))
        diag.append(1.0 - (jx * d0 + jy * d1 + jz * d2) if on else -1.0)

    def column(i: int) -> list[float]:
        d0, d1, d2 = ds[i]
        return [((1.0 if j == i else 0.0) - (jx * d0 + jy * d1 + jz * d2)) if on else 0.0
                for j, ((jx, jy, jz), on) in enumerate(zip(cols, active))]

    i = diag.index(max(diag))
    k = 1.0 / math.sqrt(diag[i])
    z1 = [k * x for x in column(i)]
    if m == 1:
        return [z1]
    rest = [(d - z * z) if on else -1.0 for d, z, on in zip(diag, z1, active)]
    j = rest.index(max(rest))
    zj = z1[j]
    k = 1.0 / math.sqrt(rest[j])
    z2 = [k * (x - zj * z) for x, z in zip(column(j), z1)]
    return [z1, z2]


def _basis_step(rows_u: Sequence[tuple[Vec3, float]], axes: Sequence[Vec3],
                basis: Sequence[Sequence[float]], damping2: float) -> list[float]:
    """The damped step on the tangent rows, solved in a basis Z of the null space.

    With the projected rows R = J2 N = M Z^T (M = J2 Z, k x m) the damped step
    R^T (R R^T + damping2 I)^-1 e equals Z (M^T M + damping2 I)^-1 M^T e: an m x m system
    (m <= 2) whatever the number of rows k. The row of J2 for a tangent vector u is
    axis_i . u, so M's entries are u . w_b with w_b = sum_i Z_ib axis_i.
    """
    ws: list[Vec3] = []
    for z in basis:
        wx = wy = wz = 0.0
        for zi, (ax, ay, az) in zip(z, axes):
            wx += zi * ax
            wy += zi * ay
            wz += zi * az
        ws.append((wx, wy, wz))
    if len(basis) == 1:
        (wx, wy, wz), = ws
        g = damping2
        b = 0.0
        for (ux, uy, uz), e in rows_u:
            x = ux * wx + uy * wy + uz * wz
            g += x * x
            b += x * e
        y = b / g
        return [y * zi for zi in basis[0]]
    (vx, vy, vz), (wx, wy, wz) = ws
    g00 = g11 = damping2
    g01 = b0 = b1 = 0.0
    for (ux, uy, uz), e in rows_u:
        x = ux * vx + uy * vy + uz * vz
        y = ux * wx + uy * wy + uz * wz
        g00 += x * x
        g01 += x * y
        g11 += y * y
        b0 += x * e
        b1 += y * e
    inv = 1.0 / (g00 * g11 - g01 * g01)
    y0 = (g11 * b0 - g01 * b1) * inv
    y1 = (g00 * b1 - g01 * b0) * inv
    return [y0 * p + y1 * r for p, r in zip(basis[0], basis[1])]


def _null_projected(u: Vec3, axes: Sequence[Vec3], cols: Sequence[Vec3],
                    active: Sequence[bool], a_inv: Sym3) -> list[float]:
    """N r for the row r_i = axis_i . u over the active joints, N = I - J1^T A^-1 J1.

    ``a_inv`` is A^-1 (A = J1 J1^T over the active joints); inactive joints are 0.
    """
    a00, a01, a02, a11, a12, a22 = a_inv
    ux, uy, uz = u
    r: list[float] = []
    b0 = b1 = b2 = 0.0
    for (wx, wy, wz), (jx, jy, jz), on in zip(axes, cols, active):
        x = wx * ux + wy * uy + wz * uz if on else 0.0
        r.append(x)
        b0 += jx * x
        b1 += jy * x
        b2 += jz * x
    z0 = a00 * b0 + a01 * b1 + a02 * b2  # A^-1 J1 r
    z1 = a01 * b0 + a11 * b1 + a12 * b2
    z2 = a02 * b0 + a12 * b1 + a22 * b2
    return [(x - (jx * z0 + jy * z1 + jz * z2)) if on else 0.0
            for x, (jx, jy, jz), on in zip(r, cols, active)]


def _projected_rows_step(rows_u: Sequence[tuple[Vec3, float]], axes: Sequence[Vec3],
                         cols: Sequence[Vec3], active: Sequence[bool], a_inv: Sym3,
                         damping2: float) -> list[float]:
    """The damped step on the tangent rows of several directions, each row projected by N."""
    es = [e for _, e in rows_u]
    rows = [_null_projected(u, axes, cols, active, a_inv) for u, _ in rows_u]
    step = [0.0] * len(active)
    for row, wk in zip(rows, solve_gram(rows, es, damping2)):
        step = [si + wk * ri for si, ri in zip(step, row)]
    return step


# --- the numpy reference -------------------------------------------------------------------------
def numpy_null_step(cols: Sequence[Vec3], axes: Sequence[Vec3], dirs: Sequence[Vec3],
                    errs: Sequence[Vec3], free: Sequence[bool], q: Sequence[float],
                    lo: Sequence[float], hi: Sequence[float], tol: float,
                    damping2: float | None) -> list[float]:
    """:func:`null_space_step` for the float solvers' inputs (the fallback of the float steps)."""
    j2 = [[cross(w, d)[r] for w in axes] for d in dirs for r in range(3)]
    step: list[float] = null_space_step(
        np.array(cols).T, np.array(j2), np.array([x for e in errs for x in e]),
        np.array(free), np.array(q), np.array(lo), np.array(hi), tol, damping2).tolist()
    return step


def null_space_projector(jac: FloatArray, tol: float) -> FloatArray:
    """(n, n) orthogonal projector onto the null space of ``jac`` (k, n).

    Exact (I - V_r V_r^T over the singular values above ``tol``), not the damped
    I - J^T (J J^T + lambda^2)^-1 J: a damped projector leaks the secondary task into the primary
    one, which then settles with a residual error wherever the two disagree.
    """
    _, sv, vt = np.linalg.svd(jac)
    vr = vt[: int(np.count_nonzero(sv > tol))]
    out: FloatArray = np.eye(jac.shape[1]) - vr.T @ vr
    return out


def null_space_step(j1: FloatArray, j2: FloatArray, sec_err: FloatArray,
                    free: npt.NDArray[np.bool_], q: FloatArray, lo: FloatArray, hi: FloatArray,
                    tol: float, damping2: float | None) -> FloatArray:
    """Step of a secondary task that leaves the primary task alone, fitted into the box.

    The step moves only ``free`` joints, lies in the null space of the primary Jacobian ``j1``
    (k1, n) restricted to them, and reduces the secondary error ``sec_err`` (k2,) with Jacobian
    ``j2`` (k2, n): a damped least-squares step (damping ``damping2``) or, with ``damping2``
    None, a transpose step with Buss's step size. Joints resting on a bound that the step pushes
    outward are dropped and the step recomputed; then the whole step is scaled down to fit the
    box from ``q`` (:func:`fit_scale`).
    """
    n = q.size
    active = free.copy()
    step = np.zeros(n)
    for _ in range(n):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            return np.zeros(n)
        j2n = j2[:, idx] @ null_space_projector(j1[:, idx], tol)
        if damping2 is None:
            g = j2n.T @ sec_err
            v = j2n @ g
            vv = float(v @ v)
            d = (float(sec_err @ v) / vv) * g if vv > 1e-300 else np.zeros(idx.size)
        else:
            d = j2n.T @ np.linalg.solve(j2n @ j2n.T + damping2 * np.eye(j2n.shape[0]), sec_err)
        step = np.zeros(n)
        step[idx] = d
        blocked = active & (((step > 0.0) & (q >= hi)) | ((step < 0.0) & (q <= lo)))
        if not blocked.any():
            break
        active &= ~blocked
    out: FloatArray = fit_scale(q.tolist(), step.tolist(), lo.tolist(), hi.tolist()) * step
    return out
