"""The solvers' plain-float algebra agrees with numpy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hs_robot.arm.floatmath import (
    Sym3,
    clamp,
    conjugate_residual3,
    cross,
    det3_sym,
    dot,
    full_rank3,
    gram3,
    inverse3_sym,
    min_eigenvalue,
    mul3_sym,
    rotate,
    solve3_sym,
    solve_gram,
    solve_spd,
)


def _sym(a: np.ndarray) -> Sym3:
    return (float(a[0, 0]), float(a[0, 1]), float(a[0, 2]), float(a[1, 1]), float(a[1, 2]),
            float(a[2, 2]))


def _spd(rng: np.random.Generator) -> np.ndarray:
    j = rng.normal(size=(3, 5)) * rng.uniform(0.05, 1.0, size=(3, 1))
    out: np.ndarray = j @ j.T
    return out


def _v(rng: np.random.Generator) -> tuple[float, float, float]:
    x, y, z = rng.normal(size=3).tolist()
    return x, y, z


def test_vector_products_match_numpy() -> None:
    """cross and dot equal numpy's."""
    rng = np.random.default_rng(0)
    for _ in range(100):
        a, b = _v(rng), _v(rng)
        np.testing.assert_allclose(cross(a, b), np.cross(a, b), atol=1e-15)
        assert dot(a, b) == pytest.approx(float(np.dot(a, b)), abs=1e-14)


def test_rotate_matches_the_rotation_matrix() -> None:
    """rotate turns a vector about a unit axis like the axis-angle rotation matrix."""
    rng = np.random.default_rng(1)
    for _ in range(100):
        w = np.array(_v(rng))
        w /= np.linalg.norm(w)
        v = _v(rng)
        t = float(rng.uniform(-math.pi, math.pi))
        k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        r = np.eye(3) + math.sin(t) * k + (1.0 - math.cos(t)) * (k @ k)
        wt = (float(w[0]), float(w[1]), float(w[2]))
        np.testing.assert_allclose(rotate(v, wt, math.cos(t), math.sin(t)), r @ v, atol=1e-14)


def test_clamp_limits_to_the_interval() -> None:
    """clamp returns the bound a value passes and the value itself inside."""
    assert clamp(-2.0, -1.0, 1.0) == -1.0
    assert clamp(2.0, -1.0, 1.0) == 1.0
    assert clamp(0.25, -1.0, 1.0) == 0.25


def test_gram3_is_j_jt_of_the_kept_columns() -> None:
    """gram3 sums c c^T over the masked columns: J J^T with the others left out."""
    rng = np.random.default_rng(2)
    for _ in range(50):
        j = rng.normal(size=(3, 6))
        mask = (rng.uniform(size=6) > 0.3).tolist()
        cols = [(float(x), float(y), float(z)) for x, y, z in j.T]
        jm = j[:, np.array(mask, dtype=bool)]
        np.testing.assert_allclose(gram3(cols, mask), _sym(jm @ jm.T), atol=1e-13)
    assert gram3([(1.0, 2.0, 3.0)], [False]) == (0.0,) * 6


def test_determinant_inverse_product_and_solve_match_numpy() -> None:
    """det3_sym, inverse3_sym, mul3_sym and solve3_sym equal numpy's det, inv, @ and solve."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        a = _spd(rng)
        s = _sym(a)
        y = _v(rng)
        assert det3_sym(s) == pytest.approx(float(np.linalg.det(a)), rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(inverse3_sym(s), _sym(np.linalg.inv(a)), rtol=1e-8,
                                   atol=1e-10)
        np.testing.assert_allclose(mul3_sym(s, y), a @ y, atol=1e-13)
        np.testing.assert_allclose(solve3_sym(s, y), np.linalg.solve(a, y), rtol=1e-8,
                                   atol=1e-10)


def test_min_eigenvalue_matches_numpy() -> None:
    """The closed-form smallest eigenvalue of a symmetric 3x3 matrix agrees with LAPACK."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        j = rng.normal(size=(3, 5)) * rng.uniform(0.0, 1.0, size=(3, 1))
        a = j @ j.T
        got = min_eigenvalue(_sym(a))
        assert got == pytest.approx(float(np.linalg.eigvalsh(a)[0]), abs=1e-12)
    assert min_eigenvalue((2.0, 0.0, 0.0, 2.0, 0.0, 2.0)) == pytest.approx(2.0)
    assert min_eigenvalue((0.0,) * 6) == 0.0


@pytest.mark.parametrize("scale", [1e-160, 1e-120, 1e120, 1e150])
def test_min_eigenvalue_of_tiny_and_huge_matrices(scale: float) -> None:
    """Far below or above unit scale the eigenvalue scales with the matrix (no division by an
    underflowed zero, no overflow)."""
    rng = np.random.default_rng(9)
    for _ in range(20):
        a = _spd(rng)
        want = float(np.linalg.eigvalsh(a)[0])
        got = min_eigenvalue(_sym(a * scale))
        assert got / scale == pytest.approx(want, abs=1e-12)
    # A repeated eigenvalue costs the closed form ~sqrt(eps) of the scale.
    assert abs(min_eigenvalue((0.0, 0.0, 0.0, 1.76e-151, 0.0, 0.0))) <= 1e-7 * 1.76e-151


def test_full_rank3_agrees_with_the_smallest_eigenvalue() -> None:
    """The determinant shortcut never changes the answer of lambda_min > tol^2."""
    rng = np.random.default_rng(4)
    for _ in range(2000):
        j = rng.normal(size=(3, 5)) * rng.uniform(0.0, 0.4, size=(3, 1))
        j[2] *= rng.choice([1.0, 1e-3, 1e-6, 0.0])
        a = _sym(j @ j.T)
        tol2 = float(rng.choice([1e-14, 1e-8, 1e-4]))
        assert full_rank3(a, tol2) == (min_eigenvalue(a) > tol2)


@pytest.mark.parametrize("k", [1, 2, 3, 6])
def test_solve_spd_matches_numpy(k: int) -> None:
    """The Cholesky solve from a lower triangle equals numpy's solve of the full matrix."""
    rng = np.random.default_rng(5 + k)
    for _ in range(50):
        b = rng.normal(size=(k, k + 2))
        m = b @ b.T + 0.01 * np.eye(k)
        e = rng.normal(size=k)
        lower = [m[r, : r + 1].tolist() for r in range(k)]
        np.testing.assert_allclose(solve_spd(lower, e.tolist()), np.linalg.solve(m, e),
                                   rtol=1e-8, atol=1e-10)


def test_conjugate_residual3_solves_in_three_steps_and_starts_with_buss() -> None:
    """Three conjugate-residual steps solve A y = e like numpy; the first step is Buss's
    transpose step (step size <e, A e> / |A e|^2 along e); fewer steps leave a larger residual;
    a direction below the gain floor stops the iteration."""
    rng = np.random.default_rng(12)
    for _ in range(200):
        j = rng.normal(size=(3, 5)) * rng.uniform(0.05, 0.5, size=(3, 1))
        a = j @ j.T + 1e-6 * np.eye(3)
        e = rng.normal(size=3) * 0.01
        y3 = conjugate_residual3(_sym(a), (float(e[0]), float(e[1]), float(e[2])), 3)
        np.testing.assert_allclose(y3, np.linalg.solve(a, e), rtol=1e-6, atol=1e-12)
        y1 = conjugate_residual3(_sym(a), (float(e[0]), float(e[1]), float(e[2])), 1)
        ae = a @ e
        np.testing.assert_allclose(y1, (e @ ae) / (ae @ ae) * e, rtol=1e-12, atol=1e-18)
        y2 = np.array(conjugate_residual3(_sym(a), (float(e[0]), float(e[1]), float(e[2])), 2))
        assert np.linalg.norm(e - a @ y2) <= np.linalg.norm(e - a @ np.array(y1)) + 1e-15
    a = np.diag([1.0, 1.0, 1e-8])
    stopped = conjugate_residual3(_sym(a), (0.0, 0.0, 1.0), 3, min_gain2=1e-4)
    assert stopped == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("k", [2, 4])
def test_solve_gram_matches_numpy(k: int) -> None:
    """(R R^T + d I) y = e in closed form (k = 2) or by Cholesky equals numpy's solve."""
    rng = np.random.default_rng(20 + k)
    for _ in range(50):
        r = rng.normal(size=(k, 5))
        e = rng.normal(size=k)
        y = solve_gram(r.tolist(), e.tolist(), 0.01)
        np.testing.assert_allclose(y, np.linalg.solve(r @ r.T + 0.01 * np.eye(k), e),
                                   rtol=1e-9, atol=1e-12)
