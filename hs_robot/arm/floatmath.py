"""Plain-float 3-vectors and small symmetric matrices for the solvers' and batch IK's loops.

On 3-vectors and 3x3 matrices numpy's per-call overhead costs more than the arithmetic, so the
solvers iterate in Python floats. This module holds that arithmetic once; each function is
checked against numpy in ``tests/test_floatmath.py``.

A symmetric 3x3 matrix is a :data:`Sym3`: its upper triangle ``(a00, a01, a02, a11, a12, a22)``.
The typical one is A = J J^T of a position Jacobian J (3, n), built by :func:`gram3`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

Vec3 = tuple[float, float, float]
#: Upper triangle (a00, a01, a02, a11, a12, a22) of a symmetric 3x3 matrix.
Sym3 = tuple[float, float, float, float, float, float]
#: A scalar or a batch of them, for the routines written once for both (:func:`cholesky_solve`).
S = TypeVar("S", float, "npt.NDArray[np.float64]")


# --- 3-vectors -----------------------------------------------------------------------------------
def cross(a: Vec3, b: Vec3) -> Vec3:
    """The cross product a x b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a: Vec3, b: Vec3) -> float:
    """The dot product a . b."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def rotate(v: Vec3, w: Vec3, c: float, s: float) -> Vec3:
    """``v`` rotated about the unit axis ``w`` by the angle with cosine ``c`` and sine ``s``.

    Rodrigues: v cos + (w x v) sin + w (w . v)(1 - cos).
    """
    k = (w[0] * v[0] + w[1] * v[1] + w[2] * v[2]) * (1.0 - c)
    return (
        v[0] * c + (w[1] * v[2] - w[2] * v[1]) * s + w[0] * k,
        v[1] * c + (w[2] * v[0] - w[0] * v[2]) * s + w[1] * k,
        v[2] * c + (w[0] * v[1] - w[1] * v[0]) * s + w[2] * k,
    )


def clamp(x: float, lo: float, hi: float) -> float:
    """``x`` limited to [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


# --- symmetric 3x3 matrices ----------------------------------------------------------------------
def gram3(cols: Sequence[Vec3], mask: Sequence[bool]) -> Sym3:
    """A = sum of c c^T over the columns ``c`` of J whose ``mask`` entry is true.

    That is J J^T with the unmasked columns left out.
    """
    a00 = a01 = a02 = a11 = a12 = a22 = 0.0
    for (x, y, z), keep in zip(cols, mask):
        if keep:
            a00 += x * x
            a01 += x * y
            a02 += x * z
            a11 += y * y
            a12 += y * z
            a22 += z * z
    return a00, a01, a02, a11, a12, a22


def det3_sym(a: Sym3) -> float:
    """The determinant of A (cofactor expansion along the first row)."""
    a00, a01, a02, a11, a12, a22 = a
    return (a00 * (a11 * a22 - a12 * a12) + a01 * (a02 * a12 - a01 * a22)
            + a02 * (a01 * a12 - a02 * a11))


def inverse3_sym(a: Sym3) -> Sym3:
    """A^-1 by cofactors (A well conditioned, e.g. once :func:`full_rank3` holds)."""
    a00, a01, a02, a11, a12, a22 = a
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    inv = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    return (c00 * inv, c01 * inv, c02 * inv, (a00 * a22 - a02 * a02) * inv,
            (a01 * a02 - a00 * a12) * inv, (a00 * a11 - a01 * a01) * inv)


def mul3_sym(a: Sym3, y: Vec3) -> Vec3:
    """The product A y."""
    a00, a01, a02, a11, a12, a22 = a
    y0, y1, y2 = y
    return (a00 * y0 + a01 * y1 + a02 * y2,
            a01 * y0 + a11 * y1 + a12 * y2,
            a02 * y0 + a12 * y1 + a22 * y2)


def solve3_sym(a: Sym3, y: Vec3) -> Vec3:
    """Solve A z = y by cofactors (A well conditioned: positive definite with a margin)."""
    a00, a01, a02, a11, a12, a22 = a
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    inv = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    y0, y1, y2 = y
    return ((c00 * y0 + c01 * y1 + c02 * y2) * inv,
            (c01 * y0 + c11 * y1 + c12 * y2) * inv,
            (c02 * y0 + c12 * y1 + c22 * y2) * inv)


def min_eigenvalue(a: Sym3) -> float:
    """The smallest eigenvalue of A (closed form, Smith 1961)."""
    big = max(map(abs, a))
    if big == 0.0:
        return 0.0
    if big < 1e-100 or big > 1e100:
        # The cube of the spread below would under- or overflow: solve the scaled matrix.
        inv = 1.0 / big
        return big * min_eigenvalue((a[0] * inv, a[1] * inv, a[2] * inv, a[3] * inv, a[4] * inv,
                                     a[5] * inv))
    a00, a01, a02, a11, a12, a22 = a
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    m = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - m, a11 - m, a22 - m
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
    if p2 <= 1e-30 * (m * m + 1e-300):
        return m
    p = math.sqrt(p2 / 6.0)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
           + a02 * (a01 * a12 - b11 * a02))
    r = det / (2.0 * p * p * p)
    r = -1.0 if r < -1.0 else 1.0 if r > 1.0 else r
    return m + 2.0 * p * math.cos(math.acos(r) / 3.0 + 2.0 * math.pi / 3.0)


def full_rank3(a: Sym3, tol2: float) -> bool:
    """True if the positive semi-definite A has its smallest eigenvalue above ``tol2``.

    The eigenvalue is needed only near the threshold: lambda_min >= 4 det / trace^2 (the other
    two eigenvalues multiply to at most (trace / 2)^2), so when that bound clears twice the
    threshold -- a margin far above the determinant's round-off -- the answer is already known.
    """
    tr = a[0] + a[3] + a[5]
    if 2.0 * det3_sym(a) > tol2 * tr * tr:
        return True
    return min_eigenvalue(a) > tol2


# --- small positive definite systems -------------------------------------------------------------
def solve_spd(m: Sequence[Sequence[float]], e: Sequence[float]) -> list[float]:
    """Solve M y = e by Cholesky for a symmetric positive definite M.

    M is given by its lower triangle: row a holds M[a][0..a]. For the k <= 6 of the orientation
    tasks plain floats beat a LAPACK call.
    """
    return cholesky_solve(m, e, math.sqrt)


def cholesky_solve(m: Sequence[Sequence[S]], e: Sequence[S], sqrt: Callable[[S], S]) -> list[S]:
    """Solve M y = e by Cholesky (M symmetric positive definite; its lower triangle is read).

    For plain floats (``sqrt`` = math.sqrt, :func:`solve_spd`) or for a batch of systems whose
    entries are (m,) arrays (``sqrt`` = np.sqrt, the batch IK): one sequence of operations, so
    both give a row the same floats.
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


def solve_gram(rows: Sequence[Sequence[float]], e: Sequence[float], damping2: float
               ) -> list[float]:
    """Solve (R R^T + damping2 I) y = e for the k rows R (k, n), damping2 > 0.

    k = 2 (one hand direction on its tangent rows) in closed form, any other k by
    :func:`solve_spd`.
    """
    k = len(rows)
    if k == 2:
        r0, r1 = rows
        g00 = g01 = g11 = 0.0
        for a, b in zip(r0, r1):
            g00 += a * a
            g01 += a * b
            g11 += b * b
        g00 += damping2
        g11 += damping2
        inv = 1.0 / (g00 * g11 - g01 * g01)
        e0, e1 = e
        return [(g11 * e0 - g01 * e1) * inv, (g00 * e1 - g01 * e0) * inv]
    gram: list[list[float]] = []
    for r, ra in enumerate(rows):
        line: list[float] = []
        for c in range(r + 1):
            acc = damping2 if c == r else 0.0
            for a, b in zip(ra, rows[c]):
                acc += a * b
            line.append(acc)
        gram.append(line)
    return solve_spd(gram, e)

# --- conjugate residuals on a symmetric 3x3 system ------------------------------------------------
def conjugate_residual3(a: Sym3, e: Vec3, steps: int, min_gain2: float = 0.0) -> Vec3:
    """Approximately solve A y = e for y by ``steps`` conjugate-residual steps from y = 0.

    The conjugate residual method (Stiefel 1955) minimises |e - A y| over the Krylov space of
    (A, e) one dimension per step; for a 3x3 A three steps solve the system (up to round-off).
    With A = J J^T the joint step J^T y of the first is the transpose step along J^T e with
    Buss's step size <e, J J^T e> / |J J^T e|^2, and every later one adds J^T of a task-space
    direction made conjugate to the ones before: the Jacobian-transpose method with conjugate
    directions, which never inverts or factors anything.

    Args:
        a: the symmetric positive semi-definite matrix A.
        e: the right-hand side.
        steps: at most this many steps (1: Buss's transpose step).
        min_gain2: a direction p whose joint motion J^T p moves the task less than this,
            |A p|^2 < min_gain2 p^T A p (near a singularity, where it would ask for a large
            joint motion), ends the iteration before it is taken.
    """
    a00, a01, a02, a11, a12, a22 = a
    y0 = y1 = y2 = 0.0
    r0, r1, r2 = e
    p0, p1, p2 = r0, r1, r2
    ar0 = ap0 = a00 * r0 + a01 * r1 + a02 * r2  # A r, = A p for the first direction
    ar1 = ap1 = a01 * r0 + a11 * r1 + a12 * r2
    ar2 = ap2 = a02 * r0 + a12 * r1 + a22 * r2
    rar = pap = r0 * ar0 + r1 * ar1 + r2 * ar2  # <r, A r>
    k = 0
    while True:
        apap = ap0 * ap0 + ap1 * ap1 + ap2 * ap2
        if apap <= 0.0 or apap < min_gain2 * pap:
            break
        alpha = rar / apap
        y0 += alpha * p0
        y1 += alpha * p1
        y2 += alpha * p2
        k += 1
        if k == steps:
            break
        r0 -= alpha * ap0
        r1 -= alpha * ap1
        r2 -= alpha * ap2
        ar0 = a00 * r0 + a01 * r1 + a02 * r2
        ar1 = a01 * r0 + a11 * r1 + a12 * r2
        ar2 = a02 * r0 + a12 * r1 + a22 * r2
        rar_new = r0 * ar0 + r1 * ar1 + r2 * ar2
        if rar_new <= 1e-30 * rar:
            break
        beta = rar_new / rar
        rar = rar_new
        p0, p1, p2 = r0 + beta * p0, r1 + beta * p1, r2 + beta * p2
        ap0, ap1, ap2 = ar0 + beta * ap0, ar1 + beta * ap1, ar2 + beta * ap2
        pap = p0 * ap0 + p1 * ap1 + p2 * ap2
    return y0, y1, y2
