"""Inverse kinematics for many targets at once: the planner's reach check, vectorised.

Planning asks one question many times: can this arm put its hand on this target (within its
joint limits), and with which joint angles? :func:`solve_reach_batch` answers it for B targets
of one arm in numpy, B rows per array operation, so a map of thousands of configurations costs
seconds rather than minutes. It is a planning solver, not a controller: no per-frame speed limit,
every row iterates until its hand is within ``tolerance_m`` of its target, stalls, or runs out of
iterations.

Each iteration is a task-priority damped-least-squares step, the method of the ``dls``
controller written for arrays:

1. Position (primary): dq1 = J^T (J J^T + lambda^2 I)^-1 e, the error clamped to a fraction of
   the reach, singularity-aware damping (lambda rises as the smallest singular value of J
   falls below a threshold), and a clamping loop that fixes a joint on the limit it would cross
   and re-solves the others with the error that is left.
2. Orientation (secondary, optional): the palm normal and finger direction, in the null space
   of the free joints' position Jacobian, damped, scaled to stay inside the limits.

Rows are independent: a row's result does not depend on the other rows of the batch.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple, TypeVar

import numpy as np
import numpy.typing as npt

from hs_robot.arm.model import ArmModel, Chain, trig_agrees
from hs_robot.arm.unrolled_ik import damped_solve
from hs_robot.config import check_float
from hs_robot.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
#: Batches of at most this many rows are solved row by row in plain floats (:func:`_solve_rows`):
#: numpy's cost is per call, about 1 us an operation whatever the rows, and the planner of one
#: pair asks for 2-14 rows at a time (14: the levels along the shake, faster in floats than numpy
#: since the damped solve is written out). Both paths give a row the same floats, so which one ran
#: never shows (a row's result does not depend on its batch).
FLOAT_ROWS = 16


@dataclass(frozen=True)
class BatchIKConfig:
    """Parameters of :func:`solve_reach_batch` (lengths as fractions of the arm's reach).

    Attributes:
        iterations: most iterations a row may take.
        tolerance_m: a row is done once its hand is this close to its target [m] (a scalar; pass
            per-row tolerances to the function).
        error_clamp_reach: position error followed in one step, as a fraction of the reach.
        orientation_clamp: largest direction error followed in one step (unit vectors'
            difference).
        singular_threshold_reach: smallest singular value of J [m/rad, x reach] below which
            damping starts.
        max_damping_reach: damping at a singularity [m/rad, x reach].
        damping_floor_reach: damping always present [m/rad, x reach].
        orientation_damping: damping of the orientation task [1/rad].
        stall_iterations: a row whose error has not fallen by ``stall_ratio`` within this many
            iterations stops (it is pressed against its limits or stretched out).
        stall_ratio: relative improvement that counts as progress.
        direction_tolerance: with palm directions asked for, a row is done only once each of
            them is also within this of its target (unit vectors' difference, about the angle
            in radians); 0 stops on the position alone. Progress then counts position and
            direction together (the direction error weighed by the reach).
    """

    iterations: int = 300
    tolerance_m: float = 1e-4
    error_clamp_reach: float = 0.2
    orientation_clamp: float = 0.5
    singular_threshold_reach: float = 0.1
    max_damping_reach: float = 0.05
    damping_floor_reach: float = 1e-3
    orientation_damping: float = 0.1
    stall_iterations: int = 10
    stall_ratio: float = 1e-3
    direction_tolerance: float = 0.0

    def __post_init__(self) -> None:
        src = "BatchIKConfig"
        for name in ("iterations", "stall_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 100_000:
                raise ConfigError(src, name, f"must be an integer in [1, 100000], got {v!r}")
        check_float(self.tolerance_m, src, "tolerance_m", lo=0.0, hi=0.1, lo_open=True)
        for name in ("error_clamp_reach", "orientation_clamp"):
            check_float(getattr(self, name), src, name, lo=0.0, hi=10.0, lo_open=True)
        for name in ("singular_threshold_reach", "max_damping_reach", "damping_floor_reach",
                     "stall_ratio"):
            check_float(getattr(self, name), src, name, lo=0.0, hi=1.0, lo_open=True)
        check_float(self.orientation_damping, src, "orientation_damping", lo=0.0, hi=10.0,
                    lo_open=True)
        check_float(self.direction_tolerance, src, "direction_tolerance", lo=0.0, hi=2.0)


class BatchReach(NamedTuple):
    """Result of :func:`solve_reach_batch`.

    Attributes:
        q: (B, n) joint angles [rad], inside the joint limits.
        error_m: (B,) distance from each hand to its target at ``q`` [m].
        iterations: (B,) iterations each row took.
        direction_error: (B,) the largest difference between an asked-for palm direction and
            the hand's at ``q`` (unit vectors; about the angle in radians; 0 when none asked).
    """

    q: FloatArray
    error_m: FloatArray
    iterations: npt.NDArray[np.int64]
    direction_error: FloatArray


def solve_reach_batch(
    arm: ArmModel,
    positions: npt.ArrayLike,
    normals: npt.ArrayLike | None = None,
    fingers: npt.ArrayLike | None = None,
    q0: npt.ArrayLike | None = None,
    *,
    tolerance_m: npt.ArrayLike | None = None,
    config: BatchIKConfig | None = None,
) -> BatchReach:
    """Joint angles that bring ``arm``'s hand to each of B targets.

    Args:
        arm: the arm (its mounting and scale apply: targets are in the world frame).
        positions: (B, 3) hand targets [m].
        normals: (B, 3) wanted palm normals (unit vectors), or None for no palm constraint.
        fingers: (B, 3) wanted finger directions (unit vectors), or None for no finger
            constraint.
        q0: (B, n) or (n,) start angles [rad] (the home pose when None).
        tolerance_m: per-row tolerance (B,) or scalar [m] (``config.tolerance_m`` when None).
        config: solver parameters.

    Raises:
        ValueError: shapes that do not match, or non-finite inputs.
    """
    cfg = config or BatchIKConfig()
    t = _rows(positions, "positions")
    b = t.shape[0]
    n_want = None if normals is None else _rows(normals, "normals", b)
    f_want = None if fingers is None else _rows(fingers, "fingers", b)
    if q0 is None:
        q = np.tile(arm.home, (b, 1))
    else:
        q = np.array(np.broadcast_to(np.asarray(q0, dtype=np.float64), (b, arm.n)))
    if not np.all(np.isfinite(q)):
        raise ValueError("solve_reach_batch: q0 must be finite")
    lo, hi = arm.limits[:, 0], arm.limits[:, 1]
    q = np.clip(q, lo, hi)
    tol = np.broadcast_to(np.asarray(cfg.tolerance_m if tolerance_m is None else tolerance_m,
                                     dtype=np.float64), (b,))
    hand_axes = arm.description.hand
    local_dirs = [(float(a[0]), float(a[1]), float(a[2]))
                  for w, a in ((n_want, hand_axes.palm_normal), (f_want, hand_axes.finger_axis))
                  if w is not None]
    wants = [w for w in (n_want, f_want) if w is not None]
    reach = arm.reach
    solver = _Solver(arm, cfg, lo, hi)
    if b <= FLOAT_ROWS and float_path_exact(arm):
        return _solve_rows(arm, solver, cfg, t, wants, local_dirs, q, tol)
    err = np.full(b, np.inf)
    derr = np.zeros(b)
    its = np.zeros(b, dtype=np.int64)
    dtol = cfg.direction_tolerance if wants else 0.0
    # The active rows' state, compacted as rows finish (written back to q/err/its then).
    active = np.arange(b)
    qa, ta, tola = q, t, tol
    wa = wants
    best = np.full(b, np.inf)
    best_at = np.zeros(b, dtype=np.int64)
    dmax = cfg.error_clamp_reach * reach
    for k in range(cfg.iterations + 1):
        pose = arm.fk_batch(qa)
        e = ta - pose.hand
        en = np.sqrt(_norm2(e))
        rot = pose.rotation
        now = [rot[:, :, 0] * dx + rot[:, :, 1] * dy + rot[:, :, 2] * dz
               for dx, dy, dz in local_dirs]
        e2 = [w - d for w, d in zip(wa, now)]
        de = (np.max([np.sqrt(_norm2(x)) for x in e2], axis=0) if e2
              else np.zeros(len(en)))
        # Stop rows that converged, stalled (no real progress for a while) or ran out.
        progress = en + de * reach if dtol > 0.0 else en
        improved = progress < best * (1.0 - cfg.stall_ratio)
        best = np.where(improved, progress, np.minimum(best, progress))
        best_at = np.where(improved, k, best_at)
        done = ((en <= tola) & (de <= dtol)) | (k - best_at >= cfg.stall_iterations)
        if dtol == 0.0:
            done |= en <= tola
        if k == cfg.iterations:
            done[:] = True
        if done.any():
            rows = active[done]
            q[rows], err[rows], derr[rows], its[rows] = qa[done], en[done], de[done], k
            keep = ~done
            if not keep.any():
                break
            active, qa, ta, tola = active[keep], qa[keep], ta[keep], tola[keep]
            best, best_at, e, en = best[keep], best_at[keep], e[keep], en[keep]
            wa = [w[keep] for w in wa]
            now = [x[keep] for x in now]
            e2 = [x[keep] for x in e2]
            pose = type(pose)(*(x[keep] for x in pose))
        e = e * np.minimum(1.0, dmax / np.maximum(en, 1e-300))[:, None]
        qa = solver.step(qa, pose.joint_positions, pose.joint_axes, pose.hand, e, now, e2)
    return BatchReach(q, err, its, derr)


class _Sym3(NamedTuple):
    """B symmetric 3x3 matrices by their six distinct entries, each (m,)."""

    a00: FloatArray
    a01: FloatArray
    a02: FloatArray
    a11: FloatArray
    a12: FloatArray
    a22: FloatArray

    @classmethod
    def gram(cls, jx: FloatArray, jy: FloatArray, jz: FloatArray) -> _Sym3:
        """J J^T from J's rows (m, n) each (sums over the joints in order, as the floats)."""
        return cls(_dot_rows(jx, jx), _dot_rows(jx, jy), _dot_rows(jx, jz), _dot_rows(jy, jy),
                   _dot_rows(jy, jz), _dot_rows(jz, jz))

    def plus_diagonal(self, lam2: FloatArray) -> _Sym3:
        return _Sym3(self.a00 + lam2, self.a01, self.a02, self.a11 + lam2, self.a12,
                     self.a22 + lam2)

    def eigenvalues(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Eigenvalues in ascending order, closed form (trigonometric solution of the cubic)."""
        a00, a01, a02, a11, a12, a22 = self
        p1 = a01 * a01 + a02 * a02 + a12 * a12
        q = (a00 + a11 + a22) / 3.0
        b00, b11, b22 = a00 - q, a11 - q, a22 - q
        p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
        safe = np.where(p > 0.0, p, 1.0)
        det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
               + a02 * (a01 * a12 - b11 * a02)) / (safe * safe * safe)
        phi = np.arccos(np.clip(0.5 * det, -1.0, 1.0)) / 3.0
        lo = np.where(p > 0.0, q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0), q)
        hi = np.where(p > 0.0, q + 2.0 * p * np.cos(phi), q)
        return lo, 3.0 * q - lo - hi, hi

    def min_eigenvector(self, lam: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Unit eigenvector of the (simple) eigenvalue ``lam``, per batch row.

        It is the longest of the cross products of two rows of A - lam I (the best conditioned
        one).
        """
        a00, a01, a02, a11, a12, a22 = self
        r0 = (a00 - lam, a01, a02)
        r1 = (a01, a11 - lam, a12)
        r2 = (a02, a12, a22 - lam)
        best = None
        best_n = None
        for u, v in ((r0, r1), (r0, r2), (r1, r2)):
            c = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
            n = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
            if best is None or best_n is None:
                best, best_n = c, n
            else:
                take = n > best_n
                best = tuple(np.where(take, x, y) for x, y in zip(c, best))  # type: ignore[assignment]
                best_n = np.where(take, n, best_n)
        assert best is not None and best_n is not None
        k = 1.0 / np.sqrt(np.maximum(best_n, 1e-300))
        return best[0] * k, best[1] * k, best[2] * k

    def inverse(self) -> _Sym3:
        """The inverse by cofactors (the matrices are positive definite where it is used)."""
        a00, a01, a02, a11, a12, a22 = self
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        inv = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
        return _Sym3(c00 * inv, c01 * inv, c02 * inv, (a00 * a22 - a02 * a02) * inv,
                     (a01 * a02 - a00 * a12) * inv, (a00 * a11 - a01 * a01) * inv)

    def apply(self, x: FloatArray, y: FloatArray, z: FloatArray
              ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """M v for vectors given by components (broadcast against (m,) or (m, n))."""
        a00, a01, a02, a11, a12, a22 = (a if x.ndim == 1 else a[:, None] for a in self)
        return (a00 * x + a01 * y + a02 * z, a01 * x + a11 * y + a12 * z,
                a02 * x + a12 * y + a22 * z)


class _Solver:
    """One task-priority DLS iteration over the active rows, computed in components.

    J's rows are (m, n) arrays, so every operation is elementwise over the batch (no per-row
    LAPACK calls on the primary task).
    """

    def __init__(self, arm: ArmModel, cfg: BatchIKConfig, lo: FloatArray, hi: FloatArray
                 ) -> None:
        r = arm.reach
        self.n = arm.n
        self.lo, self.hi = lo, hi
        self.eps2 = (cfg.singular_threshold_reach * r) ** 2
        self.lmax2 = (cfg.max_damping_reach * r) ** 2
        self.lmin2 = (cfg.damping_floor_reach * r) ** 2
        self.mu2 = cfg.orientation_damping ** 2
        self.oclamp = cfg.orientation_clamp
        self.sigma_tol = 1e-6 * r
        # The exact projector by normal equations where J J^T is this well conditioned, else
        # by SVD (the normal equations square J's condition number).
        self.well2 = (1e-2 * r) ** 2
        self.lo_f: list[float] = lo.tolist()
        self.hi_f: list[float] = hi.tolist()

    def step(self, q: FloatArray, pos: FloatArray, axes: FloatArray, hand: FloatArray,
             e: FloatArray, dirs: list[FloatArray], e2: list[FloatArray]) -> FloatArray:
        """Joint angles q (m, n) [rad] after one iteration; e (m, 3) is the clamped error [m]."""
        lo, hi = self.lo, self.hi
        ax, ay, az = axes[:, :, 0], axes[:, :, 1], axes[:, :, 2]
        rx = hand[:, 0:1] - pos[:, :, 0]
        ry = hand[:, 1:2] - pos[:, :, 1]
        rz = hand[:, 2:3] - pos[:, :, 2]
        jac = (ay * rz - az * ry, az * rx - ax * rz, ax * ry - ay * rx)  # J's rows, (m, n)
        free = np.ones(q.shape, dtype=bool)
        dq1 = np.zeros_like(q)
        ex, ey, ez = e[:, 0], e[:, 1], e[:, 2]
        # Clamping loop: a joint whose step crosses a limit is fixed on it, the rest re-solved.
        for _ in range(self.n):
            jx, jy, jz = (j * free for j in jac)
            a = _Sym3.gram(jx, jy, jz)
            y0, y1, y2 = a.plus_diagonal(self._damping(a)).inverse().apply(ex, ey, ez)
            d = jx * y0[:, None] + jy * y1[:, None] + jz * y2[:, None]
            x = q + d
            over = free & ((x > hi) | (x < lo))
            dq1 = np.where(free, d, dq1)
            if not over.any():
                break
            fixed = np.where(over, np.clip(x, lo, hi) - q, 0.0)
            dq1 = np.where(over, fixed, dq1)
            ex = ex - _dot_rows(jac[0], fixed)
            ey = ey - _dot_rows(jac[1], fixed)
            ez = ez - _dot_rows(jac[2], fixed)
            free &= ~over
        q1 = np.clip(q + dq1, lo, hi)
        if not dirs:
            return q1
        return self._secondary(q1, jac, (ax, ay, az), free, dq1, dirs, e2)

    # --- one row in plain floats (the numpy operations above, in their order) ---------------
    def step_row(self, q: list[float], chain: Chain, e: Vec3, dirs: list[Vec3],
                 e2: list[Vec3]) -> list[float]:
        """:meth:`step` for one row in plain floats: the same floats as the batch gives it.

        ``chain`` is the arm's forward kinematics at ``q``; a step near a singularity (a
        null-space projector the normal equations do not give exactly) is :meth:`step` on
        this row alone.
        """
        lo, hi = self.lo_f, self.hi_f
        n = self.n
        hx, hy, hz = chain.hand
        j0: list[float] = []
        j1: list[float] = []
        j2: list[float] = []
        for (px, py, pz), (ax, ay, az) in zip(chain.positions, chain.axes):
            rx, ry, rz = hx - px, hy - py, hz - pz
            j0.append(ay * rz - az * ry)
            j1.append(az * rx - ax * rz)
            j2.append(ax * ry - ay * rx)
        free = [1.0] * n  # numpy's bool mask, as the factor it is in a product
        dq1 = [0.0] * n
        ex, ey, ez = e
        for _ in range(n):
            jx = [j * f for j, f in zip(j0, free)]
            jy = [j * f for j, f in zip(j1, free)]
            jz = [j * f for j, f in zip(j2, free)]
            a = _gram_floats(jx, jy, jz)
            lam2 = self.lmin2 + self._damping_term(a)
            a00, a01, a02, a11, a12, a22 = a
            b00, b01, b02, b11, b12, b22 = _inverse_floats(
                (a00 + lam2, a01, a02, a11 + lam2, a12, a22 + lam2))
            y0 = b00 * ex + b01 * ey + b02 * ez
            y1 = b01 * ex + b11 * ey + b12 * ez
            y2 = b02 * ex + b12 * ey + b22 * ez
            over: list[bool] = []
            for i in range(n):
                d = jx[i] * y0 + jy[i] * y1 + jz[i] * y2
                x = q[i] + d
                on = free[i] != 0.0
                over.append(on and (x > hi[i] or x < lo[i]))
                if on:
                    dq1[i] = d
            if not any(over):
                break
            fixed = [0.0] * n
            for i in range(n):
                if over[i]:
                    x = q[i] + (jx[i] * y0 + jy[i] * y1 + jz[i] * y2)
                    fixed[i] = (hi[i] if x > hi[i] else lo[i]) - q[i]
                    dq1[i] = fixed[i]
                    free[i] = 0.0
            ex = ex - _dot_floats(j0, fixed)
            ey = ey - _dot_floats(j1, fixed)
            ez = ez - _dot_floats(j2, fixed)
        q1 = [_clip(x + d, a, b) for x, d, a, b in zip(q, dq1, lo, hi)]
        if not dirs:
            return q1
        out = self._secondary_row(q1, (j0, j1, j2), chain.axes, free, dq1, dirs, e2)
        if out is None:  # near a singularity: the numpy step, on this row alone
            alone: list[float] = self.step(
                np.array([q]), np.array([chain.positions]), np.array([chain.axes]),
                np.array([chain.hand]), np.array([e]), [np.array([d]) for d in dirs],
                [np.array([x]) for x in e2])[0].tolist()
            return alone
        return out

    def _damping_term(self, a: Sym3) -> float:
        """:meth:`_damping` less its floor for one row: 0 unless sigma_min^2 < eps^2."""
        if _clearly_above(a, self.eps2):
            return 0.0
        s2 = max(_min_eigenvalue_floats(a), 0.0)
        return self.lmax2 * (1.0 - s2 / self.eps2) if s2 < self.eps2 else 0.0

    def _secondary_row(self, q1: list[float], jac: tuple[list[float], list[float], list[float]],
                       axes: Sequence[Vec3], free: list[float], dq1: list[float],
                       dirs: list[Vec3], e2: list[Vec3]) -> list[float] | None:
        """:meth:`_secondary` for one row; None where its projector is not the plain one.

        The sums run first term to last, as :func:`_contract` adds them (written out: they
        are most of the planner's arithmetic).
        """
        lo, hi = self.lo_f, self.hi_f
        n = self.n
        err = [x for v in e2 for x in v]
        f = min(1.0, self.oclamp / max(math.sqrt(_dot_floats(err, err)), 1e-300))
        err = [x * f for x in err]
        rows: list[list[float]] = []
        for dx, dy, dz in dirs:
            rows.append([ay * dz - az * dy for _, ay, az in axes])
            rows.append([az * dx - ax * dz for ax, _, az in axes])
            rows.append([ax * dy - ay * dx for ax, ay, _ in axes])
        err = [x - _dot_floats(r, dq1) for x, r in zip(err, rows)]
        mu2 = self.mu2
        free = list(free)
        dq2: list[float] = []
        for _ in range(n):
            nul = self._null_projector_row(jac, free)
            if nul is None:
                return None
            dq2 = damped_solve(n, len(rows))(rows, nul, err, mu2)
            blocked = False
            for i in range(n):
                d = dq2[i]
                if free[i] != 0.0 and ((q1[i] >= hi[i] and d > 0.0)
                                       or (q1[i] <= lo[i] and d < 0.0)):
                    free[i] = 0.0
                    blocked = True
            if not blocked:
                break
        scale = math.inf
        for x, d, a, b, on in zip(q1, dq2, lo, hi, free):
            if on != 0.0:
                scale = min(scale, (b - x) / d if d > 0.0 else (a - x) / d if d < 0.0
                            else math.inf)
        scale = _clip(scale, 0.0, 1.0)
        return [_clip(x + scale * d, a, b) for x, d, a, b in zip(q1, dq2, lo, hi)]

    def _null_projector_row(self, jac: tuple[list[float], list[float], list[float]],
                            free: list[float]) -> list[list[float]] | None:
        """:meth:`_null_projector` for one row where A is well conditioned, else None."""
        jx = [j * f for j, f in zip(jac[0], free)]
        jy = [j * f for j, f in zip(jac[1], free)]
        jz = [j * f for j, f in zip(jac[2], free)]
        a = _gram_floats(jx, jy, jz)
        if not _clearly_above(a, self.well2) and not _min_eigenvalue_floats(a) > self.well2:
            return None
        b00, b01, b02, b11, b12, b22 = _inverse_floats(a)
        zs = [(b00 * x + b01 * y + b02 * z, b01 * x + b11 * y + b12 * z,
               b02 * x + b12 * y + b22 * z) for x, y, z in zip(jx, jy, jz)]
        # free * eye - (jx_i z_j + ...): the product is f on the diagonal and 0.0 off it.
        return [[(f if i == j else 0.0) - (x * zx + y * zy + z * zz)
                 for j, (zx, zy, zz) in enumerate(zs)]
                for i, (f, x, y, z) in enumerate(zip(free, jx, jy, jz))]

    def _damping(self, a: _Sym3) -> FloatArray:
        """lambda^2 per row: the floor, plus more as sigma_min^2 falls below eps^2."""
        s2 = np.maximum(a.eigenvalues()[0], 0.0)
        out: FloatArray = self.lmin2 + np.where(s2 < self.eps2,
                                                self.lmax2 * (1.0 - s2 / self.eps2), 0.0)
        return out

    def _null_projector(self, jac: tuple[FloatArray, FloatArray, FloatArray],
                        free: BoolArray) -> FloatArray:
        """(m, n, n) projector onto the null space of the free joints' position Jacobian.

        Exact, never damped: where the free joints leave J near rank deficient (two limbs on
        their limits, a joint that does not move the hand) a damped inverse leaks a few per
        cent of the secondary step into the position task, enough to undo it. N = diag(free) -
        J^T A^+ J with A = J J^T; A^+ by cofactors where A is well conditioned, by splitting off
        its smallest eigenpair where only that one is small (directions with singular values
        under ``sigma_tol`` count as null, as in an SVD), and by SVD where two are small.
        """
        jx, jy, jz = (j * free for j in jac)
        a = _Sym3.gram(jx, jy, jz)
        lam1, lam2, _ = a.eigenvalues()
        well = lam1 > self.well2
        eye = np.eye(self.n)
        if well.all():  # the common case: plain cofactors
            zx, zy, zz = a.inverse().apply(jx, jy, jz)
            out: FloatArray = free[:, :, None] * eye - (jx[:, :, None] * zx[:, None, :]
                                                        + jy[:, :, None] * zy[:, None, :]
                                                        + jz[:, :, None] * zz[:, None, :])
            return out
        # A = A2 + lam1 v v^T with A2 of rank 2 (for these rows); pinv(A2) =
        # (A2 + v v^T)^-1 - v v^T, and lam1's direction is kept where it is not negligible.
        v = a.min_eigenvector(lam1)
        keep1 = np.where(well, 0.0, np.where(lam1 > self.sigma_tol ** 2,
                                              1.0 / np.maximum(lam1, 1e-300), 0.0))
        c = np.where(well, 0.0, 1.0 - lam1)
        outer = (v[0] * v[0], v[0] * v[1], v[0] * v[2], v[1] * v[1], v[1] * v[2], v[2] * v[2])
        bad = ~well & (lam2 <= self.well2)  # two small eigenvalues: the SVD below
        with np.errstate(divide="ignore", invalid="ignore"):
            shifted = _Sym3(*(x + c * o for x, o in zip(a, outer))).inverse()
        ainv = _Sym3(*(np.where(bad, 0.0, x + np.where(well, 0.0, keep1 - 1.0) * o)
                       for x, o in zip(shifted, outer)))
        zx, zy, zz = ainv.apply(jx, jy, jz)
        nul: FloatArray = free[:, :, None] * eye - (jx[:, :, None] * zx[:, None, :]
                                                    + jy[:, :, None] * zy[:, None, :]
                                                    + jz[:, :, None] * zz[:, None, :])
        rows = np.flatnonzero(bad)
        if rows.size:
            jm = np.stack([jx[rows], jy[rows], jz[rows]], axis=1)  # (k, 3, n)
            _, sv, vt = np.linalg.svd(jm, full_matrices=False)
            kept = (sv > self.sigma_tol).astype(np.float64)
            proj = vt[:, 0, :, None] * (kept[:, 0, None, None] * vt[:, 0, None, :])
            for r in range(1, vt.shape[1]):
                proj = proj + vt[:, r, :, None] * (kept[:, r, None, None] * vt[:, r, None, :])
            nul[rows] = free[rows][:, :, None] * eye - proj
        return nul

    def _secondary(self, q1: FloatArray, jac: tuple[FloatArray, FloatArray, FloatArray],
                   axes: tuple[FloatArray, FloatArray, FloatArray], free: BoolArray,
                   dq1: FloatArray, dirs: list[FloatArray], e2: list[FloatArray]) -> FloatArray:
        """The orientation step in the null space of the free joints' position Jacobian."""
        lo, hi = self.lo, self.hi
        ax, ay, az = axes
        err = np.concatenate(e2, axis=1)  # (m, 3k)
        en = np.sqrt(_dot_rows(err, err))
        err = err * np.minimum(1.0, self.oclamp / np.maximum(en, 1e-300))[:, None]
        # J2's rows for direction d are the components of axis_i x d, (m, n) each.
        rows: list[FloatArray] = []
        for d in dirs:
            dx, dy, dz = d[:, 0:1], d[:, 1:2], d[:, 2:3]
            rows += [ay * dz - az * dy, az * dx - ax * dz, ax * dy - ay * dx]
        j2 = np.stack(rows, axis=1)  # (m, 3k, n)
        # The primary step already turned each direction by (sum dq1_i axis_i) x d.
        err = err - _contract(j2, dq1[:, None, :], 2)
        # Joints at a limit that the step would push further are dropped and the step solved
        # again (at most once per joint). The damped step in its n x n form (push-through),
        # by Cholesky (the system is positive definite: mu2 > 0).
        mu = self.mu2 * np.eye(self.n)
        n = self.n
        for _ in range(self.n):
            nul = self._null_projector(jac, free)
            j2n = _contract(j2[:, :, :, None], nul[:, None, :, :], 2)  # (m, 3k, n): J2 N
            g = _contract(j2n[:, :, :, None], j2n[:, :, None, :], 1) + mu  # (m, n, n)
            rhs = _contract(j2n, err[:, :, None], 1)  # (m, n): (J2 N)^T err
            dq2 = np.stack(spd_solve([[g[:, i, j] for j in range(n)] for i in range(n)],
                                     [rhs[:, i] for i in range(n)], np.sqrt), axis=1)
            blocked = free & (((q1 >= hi) & (dq2 > 0.0)) | ((q1 <= lo) & (dq2 < 0.0)))
            if not blocked.any():
                break
            free = free & ~blocked
        # Scale the secondary step to stay inside the limits.
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(dq2 > 0.0, (hi - q1) / dq2, np.where(dq2 < 0.0, (lo - q1) / dq2,
                                                                  np.inf))
        s = np.clip(np.min(np.where(free, room, np.inf), axis=1), 0.0, 1.0)
        out: FloatArray = np.clip(q1 + s[:, None] * dq2, lo, hi)
        return out


# --- row helpers in plain floats (each mirrors the numpy operation it names) ----------------------
Vec3 = tuple[float, float, float]
Sym3 = tuple[float, float, float, float, float, float]


def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip of one float."""
    return lo if x < lo else hi if x > hi else x


def _dot_floats(a: Sequence[float], b: Sequence[float]) -> float:
    """The sum of a_i b_i, i in order (as :func:`_dot_rows`)."""
    pairs = zip(a, b)
    x, y = next(pairs)
    out = x * y
    for x, y in pairs:
        out += x * y
    return out


def _gram_floats(jx: Sequence[float], jy: Sequence[float], jz: Sequence[float]) -> Sym3:
    """:meth:`_Sym3.gram` of one row."""
    return (_dot_floats(jx, jx), _dot_floats(jx, jy), _dot_floats(jx, jz), _dot_floats(jy, jy),
            _dot_floats(jy, jz), _dot_floats(jz, jz))


def _inverse_floats(a: Sym3) -> Sym3:
    """:meth:`_Sym3.inverse` of one row."""
    a00, a01, a02, a11, a12, a22 = a
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    inv = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    return (c00 * inv, c01 * inv, c02 * inv, (a00 * a22 - a02 * a02) * inv,
            (a01 * a02 - a00 * a12) * inv, (a00 * a11 - a01 * a01) * inv)


def _clearly_above(a: Sym3, tol2: float) -> bool:
    """True if the PSD A's smallest eigenvalue is surely above ``tol2``, however computed.

    lambda_min >= 4 det / trace^2 (the other two eigenvalues multiply to at most (trace/2)^2);
    the bound clearing twice the threshold leaves a margin far above the round-off of any
    eigenvalue formula, so :meth:`_Sym3.eigenvalues` then finds it above ``tol2`` too.
    """
    a00, a01, a02, a11, a12, a22 = a
    tr = a00 + a11 + a22
    det = (a00 * (a11 * a22 - a12 * a12) + a01 * (a02 * a12 - a01 * a22)
           + a02 * (a01 * a12 - a02 * a11))
    return 2.0 * det > tol2 * tr * tr


def _min_eigenvalue_floats(a: Sym3) -> float:
    """The smallest of :meth:`_Sym3.eigenvalues` of one row, in its operations.

    The arc cosine is numpy's (its float64 acos is not always libm's); the cosine is math's,
    which :func:`float_path_exact` requires to equal numpy's.
    """
    a00, a01, a02, a11, a12, a22 = a
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = math.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    if not p > 0.0:
        return q
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
           + a02 * (a01 * a12 - b11 * a02)) / (p * p * p)
    phi = float(np.arccos(_clip(0.5 * det, -1.0, 1.0))) / 3.0
    return q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)


# --- the plain-float path -------------------------------------------------------------------------
def float_path_exact(arm: ArmModel) -> bool:
    """True if the float path gives ``arm``'s rows the numpy path's floats.

    That needs the generated chain to do fk_batch's operations: every joint about a coordinate
    axis and every link along one (as the default arm's), and numpy's cos and sin to be math's.
    """
    return arm.coordinate_chain and trig_agrees()


def _solve_rows(arm: ArmModel, solver: _Solver, cfg: BatchIKConfig, t: FloatArray,
                wants: list[FloatArray], local_dirs: list[tuple[float, float, float]],
                q: FloatArray, tol: FloatArray) -> BatchReach:
    """:func:`solve_reach_batch`'s iterations row by row in plain floats.

    Each row runs the numpy loop's operations in its order (forward kinematics by the arm's
    generated chain, which computes fk_batch's floats for a :attr:`ArmModel.coordinate_chain`
    arm), and stops where that loop would stop it. A step the floats do not cover (damping or
    the null-space projector near a singularity) is the numpy step on that row alone.
    """
    b = len(t)
    reach = arm.reach
    dtol = cfg.direction_tolerance if wants else 0.0
    dmax = cfg.error_clamp_reach * reach
    keep = 1.0 - cfg.stall_ratio
    chain_of = arm.chain
    q_out = np.empty_like(q)
    err = np.empty(b)
    derr = np.zeros(b)
    its = np.zeros(b, dtype=np.int64)
    targets = t.tolist()
    want_rows = [w.tolist() for w in wants]
    for row in range(b):
        qr: list[float] = q[row].tolist()
        tx, ty, tz = targets[row]
        wr = [w[row] for w in want_rows]
        tol_r = float(tol[row])
        best = math.inf
        best_at = 0
        for k in range(cfg.iterations + 1):
            c = chain_of(qr)
            hx, hy, hz = c.hand
            ex, ey, ez = tx - hx, ty - hy, tz - hz
            en = math.sqrt(ex * ex + ey * ey + ez * ez)
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = c.rotation
            now: list[tuple[float, float, float]] = []
            e2: list[tuple[float, float, float]] = []
            de = 0.0
            for (dx, dy, dz), (wx, wy, wz) in zip(local_dirs, wr):
                nx = r0 * dx + r1 * dy + r2 * dz
                ny = r3 * dx + r4 * dy + r5 * dz
                nz = r6 * dx + r7 * dy + r8 * dz
                vx, vy, vz = wx - nx, wy - ny, wz - nz
                now.append((nx, ny, nz))
                e2.append((vx, vy, vz))
                de = max(de, math.sqrt(vx * vx + vy * vy + vz * vz))
            progress = en + de * reach if dtol > 0.0 else en
            if progress < best * keep:
                best, best_at = progress, k
            else:
                best = min(best, progress)
            done = (en <= tol_r and de <= dtol) or k - best_at >= cfg.stall_iterations
            if done or (dtol == 0.0 and en <= tol_r) or k == cfg.iterations:
                q_out[row] = qr
                err[row], derr[row], its[row] = en, de, k
                break
            f = min(1.0, dmax / max(en, 1e-300))
            qr = solver.step_row(qr, c, (ex * f, ey * f, ez * f), now, e2)
    return BatchReach(q_out, err, its, derr)


# --- sums in a fixed order --------------------------------------------------------------------
# numpy's reductions (sum, einsum, matmul, LAPACK) choose their own order of additions, which
# may depend on the shapes; these add term by term, first to last, as the plain-float path does,
# so both paths give a row the same floats.
def _dot_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row by row sum_i a[:, i] * b[:, i] of (m, n) arrays, i in order."""
    out: FloatArray = a[:, 0] * b[:, 0]
    for i in range(1, a.shape[1]):
        out = out + a[:, i] * b[:, i]
    return out


def _norm2(v: FloatArray) -> FloatArray:
    """|v|^2 per row of (m, 3) vectors: x*x + y*y + z*z."""
    out: FloatArray = v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2]
    return out


def _contract(a: FloatArray, b: FloatArray, axis: int) -> FloatArray:
    """Sum over ``axis`` of a * b (broadcast), the terms added in order."""
    ia: list[slice | int] = [slice(None)] * a.ndim
    ib: list[slice | int] = [slice(None)] * b.ndim
    ia[axis] = ib[axis] = 0
    out: FloatArray = a[tuple(ia)] * b[tuple(ib)]
    for i in range(1, max(a.shape[axis], b.shape[axis])):
        ia[axis] = ib[axis] = i
        out = out + a[tuple(ia)] * b[tuple(ib)]
    return out


S = TypeVar("S", float, FloatArray)


def spd_solve(m: Sequence[Sequence[S]], e: Sequence[S], sqrt: Callable[[S], S]) -> list[S]:
    """Solve M y = e by Cholesky (M symmetric positive definite; its lower triangle is read).

    For plain floats (``sqrt`` = math.sqrt) or for a batch of systems whose entries are (m,)
    arrays (``sqrt`` = np.sqrt): one sequence of operations, so both give a row the same floats.
    """
    k = len(m)
    low: list[list[S]] = []
    for a in range(k):
        la: list[S] = []
        for b in range(a + 1):
            lb = low[b] if b < a else la
            s = m[a][b]
            for p in range(b):
                s = s - la[p] * lb[p]
            la.append(sqrt(s) if a == b else s / lb[b])
        low.append(la)
    z: list[S] = []
    for a in range(k):
        s = e[a]
        la = low[a]
        for p in range(a):
            s = s - la[p] * z[p]
        z.append(s / la[a])
    y: list[S] = list(z)
    for a in range(k - 1, -1, -1):
        s = z[a]
        for p in range(a + 1, k):
            s = s - low[p][a] * y[p]
        y[a] = s / low[a][a]
    return y


def _rows(a: npt.ArrayLike, what: str, b: int | None = None) -> FloatArray:
    x = np.asarray(a, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or (b is not None and x.shape[0] != b):
        want = "(B, 3)" if b is None else f"({b}, 3)"
        raise ValueError(f"solve_reach_batch: {what} must have shape {want}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"solve_reach_batch: {what} must be finite")
    return x
