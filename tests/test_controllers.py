"""The four joint-angle controllers: convergence, limits, unreachable and invalid targets."""

from __future__ import annotations

import gc
import math
import weakref
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hs_robot.arm import ArmDescription, ArmModel
from hs_robot.controllers import HandTarget, StepResult, controller_names, make_controller
from hs_robot.controllers.arm_facts import arm_facts, joint_order
from hs_robot.controllers.base import Controller
from hs_robot.controllers.frame import begin
from hs_robot.controllers.sweep import sweep
from hs_robot.errors import ConfigError

ARM = ArmModel.default()
NAMES = ["jt", "ccd", "fuzzy", "dls"]
DT = 1.0 / 60.0
# Joint angles spanning the space in front of the arm where the handshake happens.
WORK_LO = np.array([-0.8, 0.2, 0.4, -1.0, -1.0])
WORK_HI = np.array([0.8, 1.5, 2.0, 1.0, 1.0])


def work_configs(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(WORK_LO, WORK_HI, size=(n, ARM.n))


def run(ctl: Controller, target: HandTarget | np.ndarray, frames: int, q0: np.ndarray | None = None,
        dt: float = DT, arm: ArmModel = ARM) -> tuple[np.ndarray, StepResult]:
    """Run ``frames`` steps from ``q0`` (home), checking limits and speed on every one."""
    q = np.array(arm.home if q0 is None else q0)
    res = None
    for _ in range(frames):
        res = ctl.solve(q, target, dt)
        assert_admissible(arm, q, res.q, dt)
        q = res.q
    assert res is not None
    return q, res


def assert_admissible(arm: ArmModel, q_in: np.ndarray, q_out: np.ndarray, dt: float) -> None:
    assert q_out.shape == (arm.n,)
    assert np.isfinite(q_out).all()
    assert (q_out >= arm.limits[:, 0] - 1e-12).all() and (q_out <= arm.limits[:, 1] + 1e-12).all()
    base = np.clip(q_in, arm.limits[:, 0], arm.limits[:, 1])
    assert (np.abs(q_out - base) <= arm.max_speed * dt + 1e-12).all()


def directions_error(q: np.ndarray, normal: np.ndarray, finger: np.ndarray) -> float:
    pose = ARM.fk(q)
    return float(max(np.linalg.norm(pose.palm_normal - normal),
                     np.linalg.norm(pose.finger - finger)))


def test_registry_names() -> None:
    """The registry offers exactly the four controllers, each building its own class."""
    assert controller_names() == sorted(NAMES)
    for name in NAMES:
        assert make_controller(name, ARM).name == name


# --- convergence --------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("index", range(6))
def test_converges_to_reachable_position(name: str, index: int) -> None:
    """From home, the hand reaches a reachable static target within 1 mm and says reachable."""
    target = ARM.fk(work_configs(6, seed=11)[index]).hand
    _, res = run(make_controller(name, ARM), target, frames=300)
    assert res.position_error_m < 1e-3
    assert res.reachable
    assert res.position_error_m == pytest.approx(
        float(np.linalg.norm(ARM.fk(res.q).hand - target)), abs=1e-12)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("index", range(4))
def test_converges_to_position_and_orientation(name: str, index: int) -> None:
    """A reachable pose (position, palm normal, finger) is reached within 1 mm and 1 degree."""
    pose = ARM.fk(work_configs(4, seed=5)[index])
    target = HandTarget(pose.hand, normal=pose.palm_normal, finger=pose.finger)
    # Coordinate descent creeps along the valley where position and orientation trade off.
    q, res = run(make_controller(name, ARM), target, frames=720)
    assert res.position_error_m < 1e-3
    assert directions_error(q, pose.palm_normal, pose.finger) < math.radians(1.0)


@pytest.mark.parametrize("name", NAMES)
def test_handshake_orientation(name: str) -> None:
    """Palm vertical facing left, fingers horizontal and forward: reached at a point in front."""
    target_q = np.array([0.3, 0.9, 1.2, 0.3, 0.0])  # finger pitch 0.9 - 1.2 - 0.3 = 0 (horizontal)
    pose = ARM.fk(target_q)
    finger = np.array([pose.hand[0], pose.hand[1], 0.0])
    finger /= np.linalg.norm(finger)
    normal = np.cross([0.0, 0.0, 1.0], finger)
    target = HandTarget(pose.hand, normal=normal, finger=finger)
    q, res = run(make_controller(name, ARM), target, frames=400)
    assert res.position_error_m < 1e-3
    assert directions_error(q, normal, finger) < math.radians(1.0)


@pytest.mark.parametrize("name", ["jt", "dls"])
@pytest.mark.parametrize("index", range(4))
def test_position_has_priority_over_impossible_orientation(name: str, index: int) -> None:
    """JT and DLS turn the hand in the position's null space: any orientation, exact position."""
    qs = work_configs(8, seed=23)
    position = ARM.fk(qs[index]).hand
    other = ARM.fk(qs[index + 4])  # a hand orientation from elsewhere in the workspace
    target = HandTarget(position, normal=other.palm_normal, finger=other.finger)
    _, res = run(make_controller(name, ARM), target, frames=400)
    assert res.position_error_m < 1e-3


@pytest.mark.parametrize("name", NAMES)
def test_position_kept_when_fingers_cannot_point_as_asked(name: str) -> None:
    """Fingers asked to point 10 degrees off the arm's plane (impossible): position still exact.

    The best the arm can do is keep the fingers in its plane, 10 degrees from the request.
    """
    pose = ARM.fk(np.array([0.3, 0.9, 1.2, 0.3, 0.0]))
    yaw = math.atan2(pose.hand[1], pose.hand[0]) + math.radians(10.0)
    finger = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    normal = np.cross([0.0, 0.0, 1.0], finger)
    q, res = run(make_controller(name, ARM), HandTarget(pose.hand, normal, finger), frames=400)
    assert res.position_error_m < 1e-3
    got = ARM.fk(q).finger
    assert math.degrees(math.acos(min(1.0, float(got @ finger)))) == pytest.approx(10.0, abs=0.5)


@pytest.mark.parametrize("name", NAMES)
def test_follows_a_slow_oscillation(name: str) -> None:
    """A target moving +-35 mm at 0.5 Hz is followed within 2 mm on average."""
    centre = ARM.shoulder + 0.20 * ARM.forward_dir()
    ctl = make_controller(name, ARM)
    q, _ = run(ctl, centre, frames=240)
    errors = []
    for k in range(240):
        p = centre + np.array([0.0, 0.0, 0.035 * math.sin(math.pi * k * DT)])
        res = ctl.solve(q, p, DT)
        assert_admissible(ARM, q, res.q, DT)
        q = res.q
        errors.append(res.position_error_m)
    assert float(np.mean(errors)) < 2e-3


@pytest.mark.parametrize("name", NAMES)
def test_at_target_does_not_move(name: str) -> None:
    """When the hand is already on the target the joints stay where they are."""
    q0 = work_configs(1, seed=3)[0]
    res = make_controller(name, ARM).solve(q0, ARM.fk(q0).hand, DT)
    np.testing.assert_allclose(res.q, q0, atol=1e-9)
    assert res.position_error_m < 1e-9


@pytest.mark.parametrize("name", NAMES)
def test_position_target_leaves_roll_alone(name: str) -> None:
    """A position-only target never turns the wrist roll, which cannot move the grip anchor."""
    q0 = np.array(ARM.home)
    q0[4] = 0.3
    q, _ = run(make_controller(name, ARM), ARM.fk(work_configs(1, seed=4)[0]).hand, 120, q0)
    assert q[4] == pytest.approx(0.3, abs=1e-12)


def test_step_returns_solve_q() -> None:
    """step() is solve().q."""
    for name in NAMES:
        a, b = make_controller(name, ARM), make_controller(name, ARM)
        target = ARM.fk(work_configs(1, seed=8)[0]).hand
        np.testing.assert_array_equal(a.step(ARM.home, target, DT), b.solve(ARM.home, target, DT).q)


# --- limits (property test) -----------------------------------------------------------------
unit_vectors = st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(
    lambda v: sum(c * c for c in v) > 1e-2)
joint_vectors = st.tuples(*[st.floats(float(lo), float(hi)) for lo, hi in ARM.limits])
targets = st.tuples(*[st.floats(-1.0, 1.0)] * 3)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(q=joint_vectors, points=st.lists(targets, min_size=1, max_size=4),
       dt=st.floats(1e-3, 0.2), normal=st.none() | unit_vectors,
       finger=st.none() | unit_vectors)
def test_never_leaves_limits(name: str, q: tuple[float, ...], points: list[tuple[float, ...]],
                             dt: float, normal: tuple[float, ...] | None,
                             finger: tuple[float, ...] | None) -> None:
    """For any targets, reachable or not, every output is finite, in limits and speed limits."""
    ctl = make_controller(name, ARM)
    qa = np.array(q)
    for p in points:
        res = ctl.solve(qa, HandTarget(np.array(p), normal=normal, finger=finger), dt)
        assert_admissible(ARM, qa, res.q, dt)
        assert math.isfinite(res.position_error_m) and res.position_error_m >= 0.0
        assert isinstance(res.reachable, bool)
        qa = res.q


# --- unreachable and invalid targets ------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_far_target_stretches_toward_it(name: str) -> None:
    """A target twice the reach away: the arm stretches toward it and flags it unreachable."""
    d = np.array([1.0, 0.5, 0.5]) / math.sqrt(1.5)
    shoulder = ARM.shoulder
    target = shoulder + 2.0 * ARM.reach * d
    q, res = run(make_controller(name, ARM), target, frames=360)
    assert not res.reachable
    # As close as the reach allows (DLS stops 0.5 % of the reach short, off the singularity).
    assert ARM.reach <= res.position_error_m < ARM.reach + 2e-3
    v = ARM.fk(q).hand - shoulder
    assert float(v @ d) / float(np.linalg.norm(v)) > math.cos(math.radians(0.5))


@pytest.mark.parametrize("name", NAMES)
def test_target_behind_joint_limits_is_flagged(name: str) -> None:
    """With the pan limited to +-0.2 rad a point to the side is out of reach: flagged, in limits."""
    d = ArmDescription.default()
    joints = list(d.joints)
    joints[0] = replace(joints[0], lower=-0.2, upper=0.2)
    arm = ArmModel(replace(d, joints=tuple(joints), home=(0.0, *d.home[1:])))
    target = arm.shoulder + np.array([0.0, 0.2, 0.0])  # 90 degrees to the left, in reach
    q, res = run(make_controller(name, arm), target, frames=360, arm=arm)
    assert not res.reachable
    assert res.position_error_m > 0.05
    assert q[0] == pytest.approx(0.2, abs=1e-6)  # turned as far as allowed toward it


@pytest.mark.parametrize("name", NAMES)
def test_a_vanishing_position_jacobian_is_no_error(name: str) -> None:
    """A start where the free joints' position Jacobian is ~1e-151 (found by hypothesis: home at
    zero, a target on the pan axis side, a finger direction) gives an admissible step, not a
    ZeroDivisionError."""
    q = np.array([0.0, 0.0, 0.0, 5.247868673667596e-75, 0.0])
    target = HandTarget(np.array([0.0, 1.0, 0.0]), finger=np.array([0.0, 0.0, 1.0]))
    res = make_controller(name, ARM).solve(q, target, 0.001)
    assert_admissible(ARM, q, res.q, 0.001)


@pytest.mark.parametrize("name", NAMES)
def test_arms_are_freed_after_use(name: str) -> None:
    """A controller keeps no arm alive: once the caller drops arm and controller (after reachable,
    oriented and unreachable targets), the ArmModel is garbage-collected."""
    arm = ArmModel.default()
    ctl = make_controller(name, arm)
    hand = arm.neutral_hand()
    q = arm.home
    for target in (HandTarget(hand + 0.01), HandTarget(hand, np.array([0.0, 1.0, 0.0])),
                   HandTarget(arm.shoulder + np.array([2.0 * arm.reach, 0.0, 0.0]))):
        for _ in range(30):
            q = ctl.step(q, target, DT)
    gone = weakref.ref(arm)
    del arm, ctl
    gc.collect()
    assert gone() is None


BAD_TARGETS = [
    np.array([math.nan, 0.0, 0.2]),
    np.array([0.1, math.inf, 0.2]),
    [0.1, 0.0, -math.inf],
    np.array([0.1, 0.2]),
]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("bad", range(len(BAD_TARGETS)))
def test_bad_target_raises_before_any_state_changes(name: str, bad: int) -> None:
    """A non-finite or malformed target raises ValueError and leaves the controller as it was."""
    a, b = make_controller(name, ARM), make_controller(name, ARM)
    centre = ARM.shoulder + 0.2 * ARM.forward_dir()
    qa = qb = np.array(ARM.home)
    for k in range(5):  # a moving target, so stateful controllers have state
        p = centre + np.array([0.0, 0.0, 0.01 * k])
        qa, qb = a.step(qa, p, DT), b.step(qb, p, DT)
    with pytest.raises(ValueError):
        a.solve(qa, BAD_TARGETS[bad], DT)
    p = centre + np.array([0.0, 0.0, 0.05])
    np.testing.assert_array_equal(a.step(qa, p, DT), b.step(qb, p, DT))


@pytest.mark.parametrize("name", NAMES)
def test_bad_joints_and_dt_raise(name: str) -> None:
    """Non-finite or misshapen joint angles and a bad frame period raise ValueError."""
    ctl = make_controller(name, ARM)
    t = ARM.shoulder + 0.2 * ARM.forward_dir()
    q = np.array(ARM.home)
    with pytest.raises(ValueError):
        ctl.solve(np.array([math.nan, *q[1:]]), t, DT)
    with pytest.raises(ValueError):
        ctl.solve(q[:4], t, DT)
    for dt in (0.0, -DT, math.nan, math.inf):
        with pytest.raises(ValueError):
            ctl.solve(q, t, dt)


# --- parameters ---------------------------------------------------------------------------------
@pytest.mark.parametrize(("name", "field", "value"), [
    ("jt", "iterations", 0), ("jt", "tolerance_m", -1.0), ("ccd", "sweeps", 1.5),
    ("fuzzy", "input_range_rad", 0.0), ("fuzzy", "speed_scale", 2.0),
    ("dls", "max_damping_reach", math.nan), ("dls", "predict", "yes"),
])
def test_bad_parameter_names_field(name: str, field: str, value: object) -> None:
    """An out-of-range parameter is a ConfigError naming the field."""
    with pytest.raises(ConfigError, match=field):
        make_controller(name, ARM, **{field: value})


@pytest.mark.parametrize(("name", "field", "value", "message"), [
    ("jt", "iterations", 0, r"JTConfig: iterations: must be in \[1, 1000\], got 0"),
    ("dls", "iterations", 2.0, r"DLSConfig: iterations: must be an integer in \[1, 1000\]"),
    ("jt", "conjugate_steps", 101, r"JTConfig: conjugate_steps: must be in \[1, 100\], got 101"),
    ("ccd", "sweeps", 1.5, r"CCDConfig: sweeps: must be an integer in \[1, 1000\], got 1.5"),
    ("ccd", "oriented_sweeps", 1001, r"oriented_sweeps: must be in \[1, 1000\], got 1001"),
    ("fuzzy", "substeps", True, r"FuzzyConfig: substeps: must be an integer in \[1, 1000\]"),
    ("fuzzy", "oriented_substeps", 0, r"oriented_substeps: must be in \[1, 1000\], got 0"),
])
def test_bad_integer_parameter_names_config_field_and_range(
        name: str, field: str, value: object, message: str) -> None:
    """An integer parameter out of range or not an integer names its config, field and range."""
    with pytest.raises(ConfigError, match=message):
        make_controller(name, ARM, **{field: value})


@pytest.mark.parametrize("name", NAMES)
def test_unknown_parameter_rejected(name: str) -> None:
    """A parameter the controller does not have is rejected, listing the valid ones."""
    with pytest.raises(ConfigError, match="tolerance_m"):
        make_controller(name, ARM, no_such_parameter=1)


def test_iterations_parameter_is_used() -> None:
    """More iterations per frame bring the hand closer after one frame (JT, DLS, CCD)."""
    qt = work_configs(1, seed=2)[0]
    target = ARM.fk(qt).hand
    q0 = qt + np.array([0.04, -0.04, 0.04, 0.04, 0.0])
    for name, key in (("jt", "iterations"), ("dls", "iterations"), ("ccd", "sweeps")):
        one = make_controller(name, ARM, **{key: 1}).solve(q0, target, DT)
        many = make_controller(name, ARM, **{key: 8}).solve(q0, target, DT)
        assert many.iterations > one.iterations == 1
        assert many.position_error_m < one.position_error_m


def test_predictor_does_not_change_static_approach() -> None:
    """The JT warm start only acts on moving targets: a static approach is the same without it."""
    target = ARM.fk(work_configs(1, seed=6)[0]).hand
    qa, _ = run(make_controller("jt", ARM, predict=True), target, 60)
    qb, _ = run(make_controller("jt", ARM, predict=False), target, 60)
    np.testing.assert_array_equal(qa, qb)


# --- pieces ---------------------------------------------------------------------------------------
def test_dls_damping_schedule() -> None:
    """DLS damping is the floor above the singular threshold and grows to its maximum at zero."""
    ctl = make_controller("dls", ARM)
    cfg = ctl.config  # type: ignore[attr-defined]
    eps2 = (cfg.singular_threshold_reach * ARM.reach) ** 2
    floor = (cfg.damping_floor_reach * ARM.reach) ** 2
    top = (cfg.max_damping_reach * ARM.reach) ** 2
    assert ctl.damping(2.0 * eps2) == pytest.approx(floor)  # type: ignore[attr-defined]
    assert ctl.damping(0.0) == pytest.approx(floor + top)  # type: ignore[attr-defined]
    assert ctl.damping(0.5 * eps2) == pytest.approx(floor + 0.5 * top)  # type: ignore[attr-defined]


def test_arm_facts_describe_the_default_arm() -> None:
    """The per-arm solver facts: limits and speeds as floats, the roll about the forearm left out
    of the position joints, the wrist after the elbow, the shoulder on the pan axis."""
    facts = arm_facts(ARM)
    assert facts is arm_facts(ARM)  # computed once per arm
    assert list(facts.lower) == ARM.limits[:, 0].tolist()
    assert list(facts.upper) == ARM.limits[:, 1].tolist()
    assert [list(pair) for pair in facts.limits] == ARM.limits.tolist()
    assert list(facts.max_speed) == ARM.max_speed.tolist()
    assert joint_order(ARM, True) == (4, 3, 2, 1, 0)
    assert joint_order(ARM, False) == (3, 2, 1, 0)
    elbow = ARM.joint_names.index(ARM.description.elbow_joint)
    assert facts.wrist == frozenset(range(elbow + 1, ARM.n))
    assert facts.fixed_shoulder is not None
    np.testing.assert_allclose(facts.fixed_shoulder, ARM.shoulder, atol=1e-15)


def test_sweep_angle_turns_one_joint_exactly() -> None:
    """The closed-form CCD angle about one joint lands the hand on a target that joint can reach."""
    q0 = np.array([0.0, 0.9, 1.2, 0.3, 0.0])
    for joint, delta in ((0, 0.05), (1, -0.04), (3, 0.1)):
        q1 = q0.copy()
        q1[joint] += delta
        frame = begin(ARM, q0, ARM.fk(q1).hand, DT)
        q = list(frame.q)
        hand, moved = sweep(ARM, frame, q, (joint,), frozenset(), 0.0, 1e-15)
        np.testing.assert_allclose(q, q1, atol=1e-12)
        np.testing.assert_allclose(hand, ARM.fk(q1).hand, atol=1e-12)
        assert moved == pytest.approx(abs(delta))


def _track(name: str, oriented: bool, **params: object) -> float:
    """Mean position error [mm] following a 2 Hz, +-35 mm vertical oscillation for 3 s, after
    settling on its centre."""
    arm = ArmModel.default()
    centre = arm.shoulder + 0.2 * arm.forward_dir()
    normal = np.cross([0.0, 0.0, 1.0], arm.forward_dir())
    ctl = make_controller(name, arm, **params)
    q = arm.home.copy()
    hold = HandTarget(centre, normal) if oriented else HandTarget(centre)
    for _ in range(600):  # settle on the centre first
        q = ctl.step(q, hold, 1 / 60)
    ctl.reset()
    errs = []
    for k in range(240):
        t = k / 60
        p = centre + np.array([0.0, 0.0, 0.035 * math.sin(2 * math.pi * 2.0 * t)])
        target = HandTarget(p, normal) if oriented else HandTarget(p)
        res = ctl.solve(q, target, 1 / 60)
        q = res.q
        if k >= 60:
            errs.append(res.position_error_m)
    return 1e3 * float(np.mean(errs))


@pytest.mark.parametrize("name", ["ccd", "fuzzy", "jt", "dls"])
@pytest.mark.parametrize("oriented", [False, True])
def test_warm_start_improves_tracking(name: str, oriented: bool) -> None:
    """The warm start from the last joint increments (second order, leaky for CCD and fuzzy)
    brings the hand closer to a moving target, with and without a palm normal."""
    off = {"ccd": {"predict": False}, "fuzzy": {"feedforward": 0.0},
           "jt": {"predict": False}, "dls": {"predict": False}}[name]
    assert _track(name, oriented) < _track(name, oriented, **off)


@pytest.mark.parametrize(("name", "goal_mm"), [("jt", 0.0086), ("dls", 0.0086), ("ccd", 0.5),
                                                ("fuzzy", 1.0)])
def test_tracking_accuracy_meets_issue_13(name: str, goal_mm: float) -> None:
    """Following the benchmark's 2 Hz oscillation (position only) the mean error is within
    issue 13's goal: at most mink's 0.0086 mm for jt and dls, 0.5 mm for CCD, 1 mm for fuzzy."""
    assert _track(name, False) <= goal_mm


def test_curvature_extrapolates_a_quadratic_joint_path() -> None:
    """With curvature 1 the warm start is the quadratic through the last three inputs: exact on
    a joint path quadratic in time; the first-order guess misses by the second difference."""
    from hs_robot.controllers.predictor import Predictor

    ctl_q = [np.array([0.1 + 0.02 * k + 0.003 * k * k, 0.9, 1.2, 0.2, 0.0]) for k in range(4)]
    for curvature, expected_miss in ((1.0, 0.0), (0.0, 2 * 0.003)):
        pred = Predictor(gain=1.0, curvature=curvature)
        for k in range(3):
            frame = begin(ARM, ctl_q[k], ARM.shoulder + np.array([0.2, 0.0, 0.01 * k]), DT)
            pred.update(frame)
        frame = begin(ARM, ctl_q[3], ARM.shoulder + np.array([0.2, 0.0, 0.03]), DT)
        guess = pred.guess(frame)
        truth = 0.1 + 0.02 * 4 + 0.003 * 16
        assert truth - guess[0] == pytest.approx(expected_miss, abs=1e-12)


def test_stalled_flag_marks_a_local_minimum() -> None:
    """A hand resting against the pan limit short of a target to the side says stalled; a hand
    on its target or still moving does not."""
    d = ArmDescription.default()
    joints = list(d.joints)
    joints[0] = replace(joints[0], lower=-0.2, upper=0.2)
    arm = ArmModel(replace(d, joints=tuple(joints), home=(0.0, *d.home[1:])))
    target = arm.shoulder + np.array([0.0, 0.2, 0.0])
    ctl = make_controller("dls", arm)
    q = arm.home.copy()
    first = ctl.solve(q, target, DT)
    assert not first.stalled  # moving toward it
    _, res = run(ctl, target, frames=360, arm=arm)
    assert res.stalled and not res.reachable
    reached = ctl.solve(res.q, arm.chain(res.q.tolist()).hand, DT)
    assert not reached.stalled and reached.reachable


@pytest.mark.parametrize("name", ["jt", "dls"])
def test_skipped_secondary_step_changes_no_result(name: str,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Skipping the task-priority secondary step while the direction error is below
    SECONDARY_SKIP of the tolerance changes no frame's joint angles by more than 1e-6 rad (on
    the handshake's shake path and on a target whose palm normal has to turn)."""
    from hs_robot.bench.controllers import shake_case
    from hs_robot.controllers import task_priority

    case = shake_case(ARM)
    c = ARM.chain(case.q0)
    normal, _ = ARM.hand_rotation_axes(c.rotation)
    turned = HandTarget(np.array(c.hand), np.array(normal) + np.array([0.0, 0.0, 0.3]))

    def frames(skip: float) -> list[np.ndarray]:
        monkeypatch.setattr(task_priority, "SECONDARY_SKIP", skip)
        out = []
        for targets in (case.targets[:90], [turned] * 60):
            ctl = make_controller(name, ARM)
            q = np.array(case.q0)
            for t in targets:
                q = ctl.solve(q, t, DT).q
                out.append(q)
        return out

    for a, b in zip(frames(task_priority.SECONDARY_SKIP), frames(0.0)):
        np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-6)


@pytest.mark.parametrize("name", controller_names())
def test_controllers_pickle_and_step_alike_after(name: str) -> None:
    """A controller pickles (it keeps no generated function) and steps as the original does."""
    import pickle

    ctl = make_controller(name, ARM)
    c = ARM.chain(ARM.home)
    n, f = ARM.hand_rotation_axes(c.rotation)
    target = HandTarget(np.array(c.hand) + 0.01, np.array(n), np.array(f))
    back = pickle.loads(pickle.dumps(ctl))
    assert back.solve(ARM.home, target, DT).q.tolist() == ctl.solve(ARM.home, target, DT).q.tolist()
