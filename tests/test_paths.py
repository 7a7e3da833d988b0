"""Motion paths: B-splines from start to end that start and stop at rest."""

from __future__ import annotations

import numpy as np
import pytest

from hs_robot.paths import SplinePath, StaticTarget, min_jerk


def test_min_jerk_endpoints_and_symmetry() -> None:
    """s(0)=0, s(1)=1, s(0.5)=0.5, clamped outside [0, 1]."""
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == pytest.approx(1.0)
    assert min_jerk(0.5) == pytest.approx(0.5)
    assert min_jerk(-1.0) == 0.0 and min_jerk(2.0) == pytest.approx(1.0)


def test_spline_hits_start_end_and_via_points() -> None:
    """The path passes its start, via points and end."""
    start, via, end = np.zeros(3), np.array([0.1, 0.05, 0.0]), np.array([0.2, 0.0, 0.1])
    p = SplinePath(start, end, 2.0, via=[via])
    np.testing.assert_allclose(p.sample(0.0), start, atol=1e-12)
    np.testing.assert_allclose(p.sample(2.0), end, atol=1e-12)
    dists = [np.linalg.norm(p.sample(t) - via) for t in np.linspace(0, 2, 2001)]
    assert min(dists) < 1e-3


def test_spline_starts_and_ends_at_rest() -> None:
    """Velocity at both ends is ~0 (finite differences), non-zero in the middle."""
    p = SplinePath([0, 0, 0], [0.3, 0, 0], 1.0)
    h = 1e-4
    v0 = np.linalg.norm(p.sample(h) - p.sample(0.0)) / h
    v1 = np.linalg.norm(p.sample(1.0) - p.sample(1.0 - h)) / h
    vm = np.linalg.norm(p.sample(0.5 + h) - p.sample(0.5)) / h
    assert v0 < 1e-3 and v1 < 1e-3 and vm > 0.4


def test_straight_path_is_straight() -> None:
    """With no via points the path is the shortest one: every sample lies on the segment."""
    a, b = np.array([0.1, 0.2, 0.3]), np.array([-0.1, 0.0, 0.5])
    p = SplinePath(a, b, 1.0)
    for t in np.linspace(0, 1, 11):
        x = p.sample(t)
        d = b - a
        off = (x - a) - ((x - a) @ d) / (d @ d) * d
        assert np.linalg.norm(off) < 1e-12


def test_bad_paths_raise() -> None:
    """Non-finite points and non-positive durations are refused."""
    with pytest.raises(ValueError):
        SplinePath([0, 0, np.nan], [1, 0, 0], 1.0)
    with pytest.raises(ValueError):
        SplinePath([0, 0, 0], [1, 0, 0], 0.0)
    with pytest.raises(ValueError):
        StaticTarget([np.inf, 0, 0])


def test_static_target_holds() -> None:
    """A static target is the same point at every time."""
    s = StaticTarget([0.1, 0.2, 0.3])
    np.testing.assert_array_equal(s.sample(0.0), s.sample(99.0))
