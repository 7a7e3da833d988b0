"""The per-frame fast paths agree with the general code they stand in for."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hs_robot.arm import ArmModel
from hs_robot.controllers import HandTarget, make_controller
from hs_robot.controllers import _common as cm
from hs_robot.handshake.animation import PartialAnimation, ShakePath
from hs_robot.paths import SplinePath, StaticTarget
from hs_robot.safety import limit_command

ARM = ArmModel.default()
WORK_LO = np.array([-0.8, 0.2, 0.4, -1.0, -1.0])
WORK_HI = np.array([0.8, 1.5, 2.0, 1.0, 1.0])


def _same_target(a: HandTarget, b: HandTarget) -> bool:
    for f in ("position", "normal", "finger"):
        u, v = getattr(a, f), getattr(b, f)
        if (u is None) != (v is None) or (u is not None and u.tolist() != v.tolist()):
            return False
    return True


# --- targets ------------------------------------------------------------------------------------
def test_from_floats_matches_the_constructor_and_is_read_only() -> None:
    """HandTarget.from_floats gives exactly the constructor's (normalised) read-only vectors."""
    rng = np.random.default_rng(1)
    for _ in range(50):
        p, n, f = rng.normal(size=(3, 3))
        fast = HandTarget.from_floats(p.tolist(), n.tolist(), f.tolist())
        assert _same_target(fast, HandTarget(p, n, f))
        assert _same_target(HandTarget.from_floats(p.tolist()), HandTarget(p))
        for v in (fast.position, fast.normal, fast.finger):
            assert v is not None and v.dtype == np.float64 and v.shape == (3,)
            assert not v.flags.writeable


@pytest.mark.parametrize("bad", [
    {"position": (math.nan, 0.0, 0.0)},
    {"position": (0.0, 0.0)},
    {"position": (0.0, 0.0, 0.0), "normal": (0.0, 0.0, 0.0)},
    {"position": (0.0, 0.0, 0.0), "finger": (math.inf, 0.0, 1.0)},
])
def test_from_floats_checks_like_the_constructor(bad: dict[str, tuple[float, ...]]) -> None:
    """Non-finite, short or zero vectors raise ValueError on the fast path too."""
    with pytest.raises(ValueError):
        HandTarget.from_floats(**bad)


def test_with_position_keeps_the_directions_and_checks_the_position() -> None:
    """with_position moves a target and shares its read-only directions; NaN is refused."""
    t = HandTarget(np.zeros(3), normal=np.array([0.0, 2.0, 0.0]), finger=np.array([1.0, 0, 0]))
    moved = t.with_position((0.1, 0.2, 0.3))
    assert moved.position.tolist() == [0.1, 0.2, 0.3]
    assert moved.normal is t.normal and moved.finger is t.finger
    with pytest.raises(ValueError, match="finite"):
        t.with_position((0.0, math.nan, 0.0))


# --- paths and animations -----------------------------------------------------------------------
def test_sample_xyz_equals_sample_for_every_path() -> None:
    """sample_xyz returns the same floats as sample for lines, splines, points and the shake."""
    paths = [
        SplinePath([0, 0, 0], [0.1, 0.2, -0.05], 0.9),
        SplinePath([0, 0, 0], [0.1, 0.2, -0.05], 0.9, via=[[0.05, 0.0, 0.1]]),
        SplinePath([0.1, 0.1, 0.1], [0.1, 0.1, 0.1], 0.5),
        StaticTarget([0.2, -0.1, 0.3]),
        ShakePath([0.2, 0.0, 0.2], [0.0, 0.01, 0.03], 3, 2.0, 0.3, 0.35),
    ]
    for path in paths:
        for t in np.linspace(-0.1, 2.6, 97).tolist():
            assert path.sample_xyz(t) == tuple(path.sample(t).tolist())


def test_shake_levels_follow_the_segments() -> None:
    """The shake holds, goes up first, reaches both extremes and ends on the contact."""
    p = ShakePath([0, 0, 0], [0, 0, 0.04], 3, 2.0, hold_before=0.3, hold_after=0.35)
    assert p.level(0.0) == 0.0 and p.level(0.3) == 0.0
    assert p.level(0.3 + 0.125) == pytest.approx(0.5)  # quarter period: top
    assert p.level(0.3 + 0.375) == pytest.approx(-0.5)  # half a period later: bottom
    assert p.level(p.duration - 0.2) == 0.0 and p.level(p.duration + 1.0) == 0.0
    t = np.linspace(0.0, p.duration, 2001)
    levels = np.array([p.level(x) for x in t.tolist()])
    assert np.max(np.abs(np.diff(levels))) < 0.02  # continuous


@pytest.mark.parametrize("free_finger", [False, True])
def test_animation_targets_are_the_sampled_pose(free_finger: bool) -> None:
    """A blended or fixed animation's target is its path point plus offset and its orientation,
    normalised as the HandTarget constructor does."""
    n0, f0 = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    n1, f1 = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    path = SplinePath([0, 0, 0], [0.1, 0.0, 0.05], 1.0)
    for end in (None, (n1, f1)):
        anim = PartialAnimation(path, (n0, f0), end, offset=[0.0, 0.01, 0.0],
                                free_finger=free_finger)
        for t in (0.0, 0.3, 0.7, 1.0, 1.5):
            n, f = anim.orientation(t)
            want = HandTarget(path.sample(t) + np.array([0.0, 0.01, 0.0]), n,
                              None if free_finger else f)
            assert _same_target(anim.target(t), want)
            assert anim.position(t).tolist() == want.position.tolist()


# --- the shared clamp ---------------------------------------------------------------------------
def test_limit_command_list_and_array_inputs_agree() -> None:
    """A float list, an int list and an array give the same command and flags."""
    lim = ARM.limits
    spd = ARM.max_speed
    rng = np.random.default_rng(3)
    for _ in range(100):
        prev = rng.uniform(lim[:, 0], lim[:, 1])
        cmd = prev + rng.normal(scale=0.2, size=ARM.n)
        a = limit_command(cmd, prev, lim, spd, 1 / 60)
        b = limit_command(cmd.tolist(), prev.tolist(), lim.tolist(), spd.tolist(), 1 / 60)
        assert a.q.tolist() == b.q.tolist()
        assert a.position_clamped.tolist() == b.position_clamped.tolist()
        assert a.speed_clamped.tolist() == b.speed_clamped.tolist()
        assert not a.position_clamped.flags.writeable and not a.speed_clamped.flags.writeable
    ints = limit_command([0, 0, 1, 0, 0], [0, 0, 1, 0, 0], lim, spd, 1 / 60)
    assert ints.q.dtype == np.float64 and not ints.any_position_clamped


# --- task-priority helpers ----------------------------------------------------------------------
def test_full_rank3_agrees_with_the_smallest_eigenvalue() -> None:
    """The determinant shortcut never changes the answer of lambda_min > tol^2."""
    rng = np.random.default_rng(4)
    for _ in range(2000):
        j = rng.normal(size=(3, 5)) * rng.uniform(0.0, 0.4, size=(3, 1))
        j[2] *= rng.choice([1.0, 1e-3, 1e-6, 0.0])
        a = j @ j.T
        a00, a01, a02, a11, a12, a22 = a[0, 0], a[0, 1], a[0, 2], a[1, 1], a[1, 2], a[2, 2]
        det = a00 * (a11 * a22 - a12 * a12) + a01 * (a02 * a12 - a01 * a22) \
            + a02 * (a01 * a12 - a02 * a11)
        tol2 = float(rng.choice([1e-14, 1e-8, 1e-4]))
        want = cm.min_eigenvalue(a00, a01, a02, a11, a12, a22) > tol2
        assert cm.full_rank3(a00, a01, a02, a11, a12, a22, det, tol2) == want


def _random_step_case(rng: np.random.Generator, k_dirs: int) -> tuple:  # type: ignore[type-arg]
    q = rng.uniform(WORK_LO, WORK_HI)
    c = ARM.chain(q.tolist())
    h = c.hand
    cols = [cm.cross(w, (h[0] - p[0], h[1] - p[1], h[2] - p[2])) for p, w in zip(c.positions,
                                                                                c.axes)]
    normal, finger = ARM.hand_rotation_axes(c.rotation)
    dirs = [normal, finger][:k_dirs]
    errs = [tuple(rng.normal(scale=0.2, size=3).tolist()) for _ in dirs]
    free = [bool(x) for x in rng.uniform(size=ARM.n) > 0.15]
    half = rng.uniform(0.001, 0.05, size=ARM.n)
    qq = q.tolist()
    lo = (q - half * rng.uniform(0.0, 1.0, size=ARM.n) ** 4).tolist()
    hi = (q + half * rng.uniform(0.0, 1.0, size=ARM.n) ** 4).tolist()
    return cols, c.axes, dirs, errs, free, qq, lo, hi


def _j2(axes: list[cm.Vec3], dirs: list[cm.Vec3]) -> np.ndarray:
    return np.array([[cm.cross(w, d)[r] for w in axes] for d in dirs for r in range(3)])


def test_float_null_space_step_matches_the_svd_projector() -> None:
    """The float transpose step in the position task's null space equals numpy's SVD path,
    blocked joints included, wherever it does not hand over to it."""
    rng = np.random.default_rng(5)
    tol = 1e-6 * ARM.reach
    compared = 0
    for i in range(300):
        cols, axes, dirs, errs, free, q, lo, hi = _random_step_case(rng, 1 + i % 2)
        fast = cm.null_space_direction_step(cols, axes, dirs, errs, free, q, lo, hi, tol)
        if fast is None:
            continue
        ref = cm.null_space_step(np.array(cols).T, _j2(axes, dirs),
                                 np.array([x for e in errs for x in e]), np.array(free),
                                 np.array(q), np.array(lo), np.array(hi), tol, None)
        if np.count_nonzero(ref) <= 3:
            continue  # three moving joints: no null space, both steps are round-off
        np.testing.assert_allclose(fast, ref, atol=1e-9)
        compared += 1
    assert compared > 150


def test_dls_float_null_step_matches_numpy() -> None:
    """The DLS damped secondary step in floats equals numpy's null_space_step where it runs."""
    rng = np.random.default_rng(6)
    ctl = make_controller("dls", ARM)
    mu2 = ctl.config.orientation_damping ** 2  # type: ignore[attr-defined]
    compared = 0
    for i in range(300):
        cols, axes, dirs, errs, free, q, lo, hi = _random_step_case(rng, 1 + i % 2)
        flat = [x for e in errs for x in e]
        fast = ctl._null_step(cols, axes, dirs, flat, free, q, lo, hi, mu2)  # type: ignore[attr-defined]
        if fast is None:
            continue
        step = cm.null_space_step(np.array(cols).T, _j2(axes, dirs), np.array(flat),
                                  np.array(free), np.array(q), np.array(lo), np.array(hi),
                                  1e-6 * ARM.reach, mu2)
        if np.count_nonzero(step) <= 3:
            continue  # three moving joints: no null space, both steps are round-off
        np.testing.assert_allclose(fast, np.clip(np.array(q) + step, lo, hi), atol=1e-9)
        compared += 1
    assert compared > 100
