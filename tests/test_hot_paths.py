"""The per-frame fast paths agree with the general code they stand in for."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hs_robot.arm import ArmModel
from hs_robot.arm.floatmath import Vec3, cross, full_rank3, gram3, inverse3_sym
from hs_robot.controllers import HandTarget
from hs_robot.controllers.task_priority import (
    FLOAT_SIGMA_REACH,
    _basis_step,
    _projected_rows_step,
    fit_scale,
    float_null_step,
    null_basis,
    null_space_step,
    numpy_null_step,
    tangent_rows,
)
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


def test_unit_read_only_directions_are_shared_and_others_normalised() -> None:
    """A target built from another's (read-only, unit) directions shares them; a read-only array
    that is not unit, or a writable one, is normalised into a new read-only array; a read-only
    non-finite vector is refused."""
    t = HandTarget(np.zeros(3), normal=np.array([0.0, 3.0, 4.0]), finger=np.array([1.0, 0, 0]))
    again = HandTarget(np.ones(3), t.normal, t.finger)
    assert again.normal is t.normal and again.finger is t.finger
    long = np.array([0.0, 0.0, 2.0])
    long.setflags(write=False)
    unit = np.array([0.0, 1.0, 0.0])
    other = HandTarget(np.zeros(3), normal=long, finger=unit)
    assert other.normal is not None and other.normal.tolist() == [0.0, 0.0, 1.0]
    assert other.finger is not None and other.finger is not unit
    assert not other.finger.flags.writeable
    bad = np.array([0.0, math.nan, 0.0])
    bad.setflags(write=False)
    with pytest.raises(ValueError, match="finite"):
        HandTarget(bad)
    with pytest.raises(ValueError, match="finite"):
        HandTarget(np.zeros(3), normal=bad)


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


# --- task-priority steps -----------------------------------------------------------------------
def _random_step_case(rng: np.random.Generator, k_dirs: int) -> tuple:  # type: ignore[type-arg]
    q = rng.uniform(WORK_LO, WORK_HI)
    c = ARM.chain(q.tolist())
    h = c.hand
    cols = [cross(w, (h[0] - p[0], h[1] - p[1], h[2] - p[2])) for p, w in zip(c.positions,
                                                                             c.axes)]
    normal, finger = ARM.hand_rotation_axes(c.rotation)
    dirs = [normal, finger][:k_dirs]
    errs = [tuple(rng.normal(scale=0.2, size=3).tolist()) for _ in dirs]
    free = [bool(x) for x in rng.uniform(size=ARM.n) > 0.15]
    half = rng.uniform(0.001, 0.05, size=ARM.n)
    qq = q.tolist()
    lo = (q - half * rng.uniform(0.0, 1.0, size=ARM.n) ** 4).tolist()
    hi = (q + half * rng.uniform(0.0, 1.0, size=ARM.n) ** 4).tolist()
    for i, u in enumerate(rng.uniform(size=ARM.n).tolist()):  # some joints on a bound
        if u < 0.1:
            lo[i] = qq[i]
        elif u < 0.2:
            hi[i] = qq[i]
    return cols, c.axes, dirs, errs, free, qq, lo, hi


def _j2(axes: list[Vec3], dirs: list[Vec3]) -> np.ndarray:
    return np.array([[cross(w, d)[r] for w in axes] for d in dirs for r in range(3)])


@pytest.mark.parametrize("damping2", [None, 0.1 ** 2])
def test_float_null_step_matches_the_svd_reference(damping2: float | None) -> None:
    """The float secondary step (JT's transpose step, DLS's damped step with its default
    damping) equals numpy's SVD-projector step, blocked joints included, wherever it does not
    hand over to it."""
    rng = np.random.default_rng(5 if damping2 is None else 6)
    tol = 1e-6 * ARM.reach
    sigma2 = (FLOAT_SIGMA_REACH * ARM.reach) ** 2
    compared = blocked = 0
    for i in range(300):
        cols, axes, dirs, errs, free, q, lo, hi = _random_step_case(rng, 1 + i % 2)
        fast = float_null_step(cols, axes, dirs, errs, free, q, lo, hi, damping2, sigma2)
        if fast is None:
            continue
        ref = null_space_step(np.array(cols).T, _j2(axes, dirs),
                              np.array([x for e in errs for x in e]), np.array(free),
                              np.array(q), np.array(lo), np.array(hi), tol, damping2)
        if np.count_nonzero(ref) <= 3:
            continue  # three moving joints: no null space, the reference is round-off
        np.testing.assert_allclose(fast, ref, atol=1e-9)
        compared += 1
        blocked += int(np.count_nonzero(ref) < sum(free))
    assert compared > 100 and blocked > 10


def _svd_basis_step(rows: list[tuple[Vec3, float]], axes: list[Vec3], cols: list[Vec3],
                    free: list[bool], damping2: float) -> np.ndarray:
    """The damped null-space step in numpy: SVD null basis Z, (M^T M + damping2 I) y = M^T e."""
    idx = [i for i, f in enumerate(free) if f]
    _, _, vt = np.linalg.svd(np.array(cols).T[:, idx])
    z = vt[3:].T
    m = np.array([[float(np.dot(a, u)) for a in axes] for u, _ in rows])[:, idx] @ z
    e = np.array([e for _, e in rows])
    out = np.zeros(len(free))
    out[idx] = z @ np.linalg.solve(m.T @ m + damping2 * np.eye(z.shape[1]), m.T @ e)
    return out


@pytest.mark.parametrize("k_dirs", [1, 2])
def test_null_basis_step_equals_the_projected_rows_step(k_dirs: int) -> None:
    """The damped step solved in a basis of the 1- or 2-dimensional null space (an m x m
    system) equals numpy's SVD solution within 1e-12 (relative to the step) and the step on the
    projected tangent rows (the 2k x 2k Cholesky it replaces) within 1e-9."""
    rng = np.random.default_rng(11 + k_dirs)
    compared = {1: 0, 2: 0}
    for _ in range(300):
        cols, axes, dirs, errs, free, _q, _lo, _hi = _random_step_case(rng, k_dirs)
        if free.count(True) < 4:
            continue
        a = gram3(cols, free)
        if not full_rank3(a, (FLOAT_SIGMA_REACH * ARM.reach) ** 2):
            continue
        a_inv = inverse3_sym(a)
        rows = tangent_rows(dirs, errs)
        basis = null_basis(cols, free, a_inv)
        assert basis is not None and len(basis) == free.count(True) - 3
        z = np.array(basis)
        np.testing.assert_allclose(z @ z.T, np.eye(len(basis)), atol=1e-12)  # orthonormal
        np.testing.assert_allclose(np.array(cols).T @ z.T, 0.0, atol=1e-12)  # in the null space
        assert all(v == 0.0 for b in basis for v, f in zip(b, free) if not f)
        for damping2 in (1e-4, 0.01, 0.3):
            step = _basis_step(rows, axes, basis, damping2)
            exact = _svd_basis_step(rows, axes, cols, free, damping2)
            scale = max(1.0, float(np.abs(exact).max()))
            np.testing.assert_allclose(step, exact, atol=1e-12 * scale)
            old = _projected_rows_step(rows, axes, cols, free, a_inv, damping2)
            np.testing.assert_allclose(step, old, atol=1e-9)
        compared[len(basis)] += 1
    assert compared[1] > 20 and compared[2] > 20


def test_null_basis_leaves_larger_null_spaces_to_the_rows() -> None:
    """Six active joints (a 3-dimensional null space) or three (none) give no basis."""
    cols = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 1.0, 0.0),
            (0.0, 1.0, 1.0), (1.0, 0.0, 1.0)]
    a_inv = inverse3_sym(gram3(cols, [True] * 6))
    assert null_basis(cols, [True] * 6, a_inv) is None
    assert null_basis(cols, [True] * 3 + [False] * 3, a_inv) is None


@pytest.mark.parametrize("damping2", [None, 0.01])
def test_null_space_steps_fit_the_box_and_spare_the_primary_task(damping2: float | None) -> None:
    """Every secondary step (float or numpy) keeps q + step inside the box and moves no joint
    that is not free; where more than three joints move it leaves the position unchanged to
    first order (|J1 step| within the singular-value cut-off times |step|)."""
    rng = np.random.default_rng(7)
    tol = 1e-6 * ARM.reach
    for i in range(200):
        cols, axes, dirs, errs, free, q, lo, hi = _random_step_case(rng, 1 + i % 2)
        steps = [numpy_null_step(cols, axes, dirs, errs, free, q, lo, hi, tol, damping2)]
        fast = float_null_step(cols, axes, dirs, errs, free, q, lo, hi, damping2, tol * tol)
        if fast is not None:
            steps.append(fast)
        for step in steps:
            x = np.array(q) + np.array(step)
            assert np.all(x >= np.array(lo) - 1e-12) and np.all(x <= np.array(hi) + 1e-12)
            assert all(d == 0.0 for d, f in zip(step, free) if not f)
            if np.count_nonzero(step) > 3:  # else no null space: the step is round-off
                moved = float(np.linalg.norm(np.array(cols).T @ np.array(step)))
                assert moved <= tol * float(np.linalg.norm(step)) + 1e-12


def test_fit_scale_is_the_largest_step_inside_the_box() -> None:
    """fit_scale gives the largest s in [0, 1] keeping q + s step in the box."""
    q, lo, hi = [0.0, 0.5, -0.2], [-1.0, 0.0, -0.2], [1.0, 0.6, 0.3]
    assert fit_scale(q, [0.5, 0.05, 0.1], lo, hi) == 1.0
    assert fit_scale(q, [2.0, 0.05, 0.1], lo, hi) == pytest.approx(0.5)
    assert fit_scale(q, [0.1, 0.4, 0.0], lo, hi) == pytest.approx(0.25)
    assert fit_scale(q, [0.1, 0.0, -0.1], lo, hi) == 0.0  # a joint on its bound, pushed out


# --- the written-out JT iteration ---------------------------------------------------------------
def _jt_iteration_cases(arm: ArmModel, count: int, seed: int) -> list[tuple[list[float], ...]]:
    """Iterates, boxes and oriented targets near them; some boxes pinch the position step."""
    rng = np.random.default_rng(seed)
    lo, hi = arm.limits[:, 0], arm.limits[:, 1]
    cases = []
    for k in range(count):
        q = rng.uniform(lo + 0.2, hi - 0.2)
        c = arm.chain(q)
        n, f = arm.hand_rotation_axes(c.rotation)
        target = np.array(c.hand) + rng.normal(0.0, 0.01, 3)
        normal = np.array(n) + rng.normal(0.0, 0.05, 3)
        finger = np.array(f) + rng.normal(0.0, 0.05, 3)
        step = 0.002 if k % 3 == 0 else 0.5  # a tight box makes the clamping loop decide
        cases.append((q.tolist(), np.maximum(q - step, lo).tolist(),
                      np.minimum(q + step, hi).tolist(), target, normal, finger))
    return cases


def _tilted_arm() -> ArmModel:
    """The default arm with a wrist axis off the coordinate axes, mounted and scaled."""
    from dataclasses import replace

    from hs_robot.arm import ArmDescription

    d = ArmDescription.default()
    joints = list(d.joints)
    joints[3] = replace(joints[3], axis=(0.0, 0.6, 0.8))
    d = replace(d, joints=tuple(joints))
    return ArmModel(d.with_mounting((0.3, -0.2, 0.05), 0.7).with_scale(1.3))


@pytest.mark.parametrize("arm", [ARM, _tilted_arm()], ids=["default", "tilted"])
def test_jt_written_out_iteration_matches_the_general_one(
        monkeypatch: pytest.MonkeyPatch, arm: ArmModel) -> None:
    """JT's oriented iteration generated for the arm's joints (columns, Gram, conjugate steps,
    residual, null-space step written out) returns exactly the floats of the general
    task-priority iteration, for palm and finger, palm only, and boxes that pinch the position
    step (where it hands over to the general iteration)."""
    from hs_robot.controllers.frame import begin
    from hs_robot.controllers.jacobian_transpose import JacobianTransposeController
    from hs_robot.controllers.task_priority import (
        TaskPrioritySolver,
        direction_errors,
        wanted_directions,
    )

    reference = TaskPrioritySolver._oriented_step
    handed_over = []

    def counted(self: TaskPrioritySolver, *args: object) -> list[float]:
        handed_over.append(1)
        return reference(self, *args)  # type: ignore[arg-type]

    ctl = JacobianTransposeController(arm)
    cases = _jt_iteration_cases(arm, 300, 4)
    for q, lo, hi, target, normal, finger in cases:
        for fng in (finger, None):
            frame = begin(arm, np.array(q), HandTarget(target, normal, fng), 1.0 / 60, None)
            c = arm.chain(q)
            dirs, errs, norm = direction_errors(c.rotation, wanted_directions(arm, frame))
            e = (frame.position[0] - c.hand[0], frame.position[1] - c.hand[1],
                 frame.position[2] - c.hand[2])
            args = (c, list(q), lo, hi, e, dirs, errs, min(1.0, 0.5 / norm), 1e-14)
            ref = reference(ctl, *args)
            monkeypatch.setattr(TaskPrioritySolver, "_oriented_step", counted)
            fast = ctl._oriented_step(*args)
            monkeypatch.setattr(TaskPrioritySolver, "_oriented_step", reference)
            assert fast == ref
    assert 0 < len(handed_over) < len(cases)  # both the written-out and the general case ran
    assert len(handed_over) > len(cases) // 3


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6, 7])
def test_jt_step_is_generated_for_any_joint_count(n: int) -> None:
    """The generated JT step compiles for other joint counts; with three joints or fewer (no
    null space) it hands an iteration that needs the direction step to the general one."""
    from hs_robot.arm.model import Chain
    from hs_robot.controllers.unrolled_jt import jt_step

    step = jt_step(n)
    rng = np.random.default_rng(n)
    pos = [tuple(rng.normal(size=3).tolist()) for _ in range(n)]
    axes = [(0.0, 0.0, 1.0) if i % 2 else (0.0, 1.0, 0.0) for i in range(n)]
    chain = Chain(pos, axes, (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), (0.3, 0.1, 0.2))
    args = (chain, [0.0] * n, [-1.0] * n, [1.0] * n, (1e-4, 0.0, 0.0), [(0.0, 1.0, 0.0)],
            [(0.0, 0.0, 0.0)], 1.0)
    assert step(*args, 1.0, 1e-6, 3, 0.0, 0.0) is not None  # no direction error left
    out = step(*args[:-2], [(0.0, 0.0, 0.05)], 1.0, 0.0, 1e-6, 3, 0.0, 0.0)
    assert (out is None) == (n <= 3)


def test_all_close_is_numpys_allclose() -> None:
    """The animations' float allclose decides as np.allclose, near its tolerance and with
    infinities and NaN."""
    from hs_robot.handshake.animation import _all_close

    rng = np.random.default_rng(2)
    for _ in range(3000):
        a = rng.normal(size=3)
        b = a + rng.normal(size=3) * 10.0 ** rng.uniform(-12.0, -3.0)
        assert _all_close(a, b) == bool(np.allclose(a, b))
    inf = np.array([np.inf, 0.0, 1.0])
    nan = np.array([np.nan, 0.0, 1.0])
    for a, b in ((inf, inf), (inf, -inf), (nan, nan), (inf, np.zeros(3))):
        assert _all_close(a, b) == bool(np.allclose(a, b))
