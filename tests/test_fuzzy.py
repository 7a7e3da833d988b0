"""The fuzzy rule base (section 6.2) and the fuzzy joint controller built on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hs_robot.arm import ArmModel
from hs_robot.controllers import HandTarget, make_controller
from hs_robot.controllers.fuzzy import FuzzyController
from hs_robot.controllers.fuzzy_logic import (
    INPUT_SETS,
    OUTPUT_SETS,
    RULES,
    FuzzySets,
    SpeedCurve,
    centroid,
    input_memberships,
    mamdani,
    output_memberships,
    output_universe,
)
from hs_robot.errors import ConfigError

ARM = ArmModel.default()
SETS = [FuzzySets(), FuzzySets(close=0.4, far=1.0, slow=0.4, fast=1.0),
        FuzzySets(close=0.2, far=0.7, slow=0.3, fast=0.8, resolution=2001)]
X = np.linspace(-1.2, 1.2, 481)


def test_rules_are_the_papers() -> None:
    """Five sets each side and the paper's five rules, left error -> right speed."""
    assert INPUT_SETS == ("FarR", "CloseR", "Zero", "CloseL", "FarL")
    assert OUTPUT_SETS == ("FastR", "SlowR", "Zero", "SlowL", "FastL")
    assert dict(RULES) == {"FarL": "FastR", "CloseL": "SlowR", "Zero": "Zero",
                           "CloseR": "SlowL", "FarR": "FastL"}


@pytest.mark.parametrize("sets", SETS)
def test_input_sets_partition_unity(sets: FuzzySets) -> None:
    """The input memberships lie in [0, 1] and add up to 1 at every angular error."""
    mu = input_memberships(sets, X)
    assert mu.shape == (X.size, 5)
    assert (mu >= 0.0).all() and (mu <= 1.0).all()
    np.testing.assert_allclose(mu.sum(axis=1), 1.0, atol=1e-12)
    # Zero is fully true at zero; the Far sets at and beyond the edge of the universe.
    np.testing.assert_allclose(input_memberships(sets, 0.0), [0, 0, 1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(input_memberships(sets, 1.0), [0, 0, 0, 0, 1], atol=1e-12)


@pytest.mark.parametrize("sets", SETS)
def test_speed_is_odd(sets: FuzzySets) -> None:
    """speed(-a) = -speed(a): the rule base treats left and right alike."""
    np.testing.assert_allclose(mamdani(sets, -X), -mamdani(sets, X), atol=1e-12)


@pytest.mark.parametrize("sets", SETS)
def test_speed_is_zero_at_zero(sets: FuzzySets) -> None:
    """No angular error, no speed."""
    assert abs(float(mamdani(sets, 0.0))) < 1e-12


@pytest.mark.parametrize("sets", SETS)
def test_speed_is_monotone(sets: FuzzySets) -> None:
    """A larger error to the left never asks for less speed to the right (non-increasing)."""
    s = mamdani(sets, np.linspace(-1.0, 1.0, 2001))
    assert (np.diff(s) <= 1e-12).all()
    assert s[0] > 0.5 and s[-1] < -0.5  # and it does turn: saturated far errors are fast


@pytest.mark.parametrize("sets", SETS)
def test_saturates_beyond_the_universe(sets: FuzzySets) -> None:
    """Errors past the edge of the input universe get the edge's speed."""
    assert float(mamdani(sets, 3.0)) == pytest.approx(float(mamdani(sets, 1.0)), abs=1e-12)


def test_centroid_of_known_shapes() -> None:
    """The centroid integrates piecewise-linear memberships exactly (triangle: mean of corners)."""
    y = np.linspace(-1.0, 1.0, 201)
    tri = np.clip(1.0 - np.abs(y - 0.3) / 0.4, 0.0, None)  # triangle (-0.1, 0.3, 0.7)
    assert float(centroid(y, tri)) == pytest.approx(0.3, abs=1e-12)
    ramp = np.clip((y - 0.2) / 0.8, 0.0, 1.0)  # right triangle (0.2, 1.0, 1.0)
    assert float(centroid(y, ramp)) == pytest.approx((0.2 + 1.0 + 1.0) / 3.0, abs=1e-12)


def test_single_rule_gives_its_set_centroid() -> None:
    """Past the Far edge only FarL fires (fully): the speed is the centroid of FastR."""
    sets = FuzzySets()
    y = output_universe(sets)
    fast_r = output_memberships(sets, y)[OUTPUT_SETS.index("FastR")]
    assert float(mamdani(sets, 1.0)) == pytest.approx(float(centroid(y, fast_r)), abs=1e-12)


@pytest.mark.parametrize("sets", SETS)
def test_table_equals_inference(sets: FuzzySets) -> None:
    """The speed table is the inference at its nodes and interpolates it closely in between."""
    curve = SpeedCurve(sets)
    np.testing.assert_allclose(curve.values, mamdani(sets, curve.nodes), atol=0.0)
    for x in curve.nodes[::97]:
        assert curve(float(x)) == pytest.approx(float(mamdani(sets, x)), abs=1e-12)
    rng = np.random.default_rng(0)
    xs = rng.uniform(-1.1, 1.1, size=300)
    got = np.array([curve(float(x)) for x in xs])
    np.testing.assert_allclose(got, mamdani(sets, xs), atol=1e-4)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # inside scikit-fuzzy
@pytest.mark.parametrize("sets", SETS)
def test_agrees_with_scikit_fuzzy(sets: FuzzySets) -> None:
    """An independent Mamdani implementation (scikit-fuzzy) gives the same speeds within 0.01."""
    fuzz = pytest.importorskip("skfuzzy")
    ctrl = pytest.importorskip("skfuzzy.control")
    ux = np.linspace(-1.0, 1.0, 2001)
    uy = output_universe(sets)
    err = ctrl.Antecedent(ux, "angular_error")
    speed = ctrl.Consequent(uy, "speed", defuzzify_method="centroid")
    c, f, s, v = sets.close, sets.far, sets.slow, sets.fast
    err["FarR"] = fuzz.trapmf(ux, [-3.0, -2.0, -f, -c])
    err["CloseR"] = fuzz.trimf(ux, [-f, -c, 0.0])
    err["Zero"] = fuzz.trimf(ux, [-c, 0.0, c])
    err["CloseL"] = fuzz.trimf(ux, [0.0, c, f])
    err["FarL"] = fuzz.trapmf(ux, [c, f, 2.0, 3.0])
    speed["FastR"] = fuzz.trapmf(uy, [-3.0, -2.0, -v, -s])
    speed["SlowR"] = fuzz.trimf(uy, [-v, -s, 0.0])
    speed["Zero"] = fuzz.trimf(uy, [-s, 0.0, s])
    speed["SlowL"] = fuzz.trimf(uy, [0.0, s, v])
    speed["FastL"] = fuzz.trapmf(uy, [s, v, 2.0, 3.0])
    rules = [ctrl.Rule(err[a], speed[b]) for a, b in RULES]
    sim = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules), cache=False)
    for x in np.linspace(-1.0, 1.0, 41):
        sim.input["angular_error"] = float(x)
        sim.compute()
        assert sim.output["speed"] == pytest.approx(float(mamdani(sets, x)), abs=0.01)


@pytest.mark.parametrize(("kw", "field"), [
    ({"close": 0.0}, "close"), ({"close": 0.8, "far": 0.6}, "close"), ({"far": 1.5}, "far"),
    ({"slow": 1.0}, "slow"), ({"fast": -0.1}, "fast"), ({"resolution": 100}, "resolution"),
    ({"resolution": 1000}, "resolution"),
])
def test_bad_sets_rejected(kw: dict[str, float], field: str) -> None:
    """Invalid membership shapes raise a ConfigError naming the field and its range."""
    with pytest.raises(ConfigError, match=field):
        FuzzySets(**kw)  # type: ignore[arg-type]


# --- the controller ---------------------------------------------------------------------------
def test_far_error_moves_at_fast_speed() -> None:
    """A target far to the left (beyond the input range) turns the pan at FastL for one frame."""
    ctl = make_controller("fuzzy", ARM)
    assert isinstance(ctl, FuzzyController)
    q0 = np.array([0.0, 0.9, 1.2, 0.3, 0.0])
    hand = ARM.fk(q0).hand
    c, s = math.cos(1.0), math.sin(1.0)
    target = np.array([c * hand[0] - s * hand[1], s * hand[0] + c * hand[1], hand[2]])
    dt = 1.0 / 60.0
    res = ctl.solve(q0, target, dt)
    # Angular error -1 rad (the hand is right of the target): FastL, the centroid at x = -1.
    expected = ctl.curve(-1.0) * ARM.max_speed[0] * dt
    assert expected > 0.0
    assert res.q[0] - q0[0] == pytest.approx(expected, rel=1e-9)


def test_small_error_moves_proportionally_less() -> None:
    """A smaller angular error gives a smaller pan speed, in the same direction."""
    q0 = np.array([0.0, 0.9, 1.2, 0.3, 0.0])
    hand = ARM.fk(q0).hand
    steps = []
    for angle in (0.02, 0.05, 0.1):
        c, s = math.cos(angle), math.sin(angle)
        t = np.array([c * hand[0] - s * hand[1], s * hand[0] + c * hand[1], hand[2]])
        steps.append(make_controller("fuzzy", ARM).solve(q0, t, 1.0 / 60.0).q[0] - q0[0])
    assert 0.0 < steps[0] < steps[1] < steps[2]
    assert steps[0] <= 0.02 + 1e-12  # never past alignment (it may stop exactly on it)


def test_large_frame_never_turns_past_alignment() -> None:
    """With a long frame (planning use) a joint stops at alignment instead of overshooting."""
    q0 = np.array([0.0, 0.9, 1.2, 0.3, 0.0])
    q1 = q0 + np.array([0.3, 0.0, 0.0, 0.0, 0.0])
    ctl = make_controller("fuzzy", ARM)
    res = ctl.solve(q0, ARM.fk(q1).hand, 10.0)
    assert 0.0 < res.q[0] - q0[0] <= 0.3 + 1e-9
    q = res.q
    for _ in range(20):
        q = ctl.step(q, ARM.fk(q1).hand, 10.0)
    assert float(np.linalg.norm(ARM.fk(q).hand - ARM.fk(q1).hand)) < 1e-4


def test_controller_accepts_custom_sets() -> None:
    """Membership shapes and ranges are parameters of the controller."""
    sets = FuzzySets(close=0.3, slow=0.5)
    ctl = make_controller("fuzzy", ARM, sets=sets, input_range_rad=0.4)
    assert ctl.curve.sets == sets  # type: ignore[attr-defined]
    with pytest.raises(ConfigError, match="sets"):
        make_controller("fuzzy", ARM, sets={"close": 0.3})


def _pan_target(q0: np.ndarray, angle: float) -> np.ndarray:
    """The hand at ``q0`` turned by ``angle`` about the pan axis (only the pan has an error)."""
    hand = ARM.fk(q0).hand
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * hand[0] - s * hand[1], s * hand[0] + c * hand[1], hand[2]])


@pytest.mark.parametrize("substeps", [1, 2, 3])
def test_substeps_stay_dead_beat_on_small_errors(substeps: int) -> None:
    """With k substeps each evaluation sees the error against input_range / k, so a small pan
    error is still removed within one frame (the per-evaluation gain does not shrink with h)."""
    q0 = np.array([0.0, 0.9, 1.2, 0.3, 0.0])
    ctl = make_controller("fuzzy", ARM, substeps=substeps)
    res = ctl.solve(q0, _pan_target(q0, 0.01), 1.0 / 60.0)
    assert res.q[0] - q0[0] == pytest.approx(0.01, abs=1e-12)


@pytest.mark.parametrize("substeps", [1, 2, 4])
def test_substeps_keep_the_top_speed(substeps: int) -> None:
    """A far error moves the pan by FastL's speed times the frame, however the frame is split."""
    q0 = np.array([0.0, 0.9, 1.2, 0.3, 0.0])
    dt = 1.0 / 60.0
    ctl = make_controller("fuzzy", ARM, substeps=substeps)
    res = ctl.solve(q0, _pan_target(q0, 1.0), dt)
    expected = ctl.curve(-1.0) * ARM.max_speed[0] * dt
    assert res.q[0] - q0[0] == pytest.approx(expected, rel=1e-9)
    assert res.iterations == substeps


def test_oriented_targets_take_the_oriented_substeps() -> None:
    """Position-only targets run ``substeps`` sweeps, targets with a hand direction
    ``oriented_substeps``."""
    q0 = np.array([0.0, 0.9, 1.2, 0.3, 0.0])
    pose = ARM.fk(np.array([0.2, 1.1, 1.0, -0.2, 0.3]))
    ctl = make_controller("fuzzy", ARM, substeps=1, oriented_substeps=3)
    assert ctl.solve(q0, pose.hand, 1.0 / 60.0).iterations == 1
    oriented = HandTarget(pose.hand, normal=pose.palm_normal)
    assert ctl.solve(q0, oriented, 1.0 / 60.0).iterations == 3


@pytest.mark.parametrize("oriented", [False, True])
def test_feedforward_leaves_static_approach_alone(oriented: bool) -> None:
    """A constant target is approached exactly as without feed-forward (it needs a moving one)."""
    pose = ARM.fk(np.array([0.3, 1.0, 1.3, -0.4, 0.2]))
    target = HandTarget(pose.hand, normal=pose.palm_normal if oriented else None)
    runs = []
    for gain in (0.7, 0.0):
        ctl = make_controller("fuzzy", ARM, feedforward=gain)
        q = ARM.home.copy()
        path = []
        for _ in range(120):
            q = ctl.step(q, target, 1.0 / 60.0)
            path.append(q)
        runs.append(np.array(path))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_feedforward_starts_from_the_damped_last_increment() -> None:
    """A moving target is met from q + gain (q - q_prev): a target at the hand of that pose is
    reached without any rule firing, while without feed-forward the arm falls short."""
    dt = 1.0 / 60.0
    q0 = np.array([0.1, 0.9, 1.2, 0.3, 0.0])
    q1 = q0 + np.array([0.01, -0.02, 0.015, 0.01, 0.0])
    results = {}
    for gain in (0.7, 0.0):
        ctl = make_controller("fuzzy", ARM, feedforward=gain)
        ctl.solve(q0, ARM.fk(q1).hand, dt)
        q_pred = q1 + 0.7 * (q1 - q0)
        results[gain] = (ctl.solve(q1, ARM.fk(q_pred).hand, dt), q_pred)
    res, q_pred = results[0.7]
    np.testing.assert_allclose(res.q, q_pred, atol=1e-9)
    assert res.position_error_m < 1e-9
    assert results[0.0][0].position_error_m > 1e-4


def test_feedforward_off_for_a_new_frame_period() -> None:
    """The last increment predicts the next only at the same frame period."""
    q0 = np.array([0.1, 0.9, 1.2, 0.3, 0.0])
    q1 = q0 + np.array([0.01, -0.02, 0.015, 0.01, 0.0])
    target = ARM.fk(q1 + 0.7 * (q1 - q0)).hand
    ctl = make_controller("fuzzy", ARM)
    ctl.solve(q0, ARM.fk(q1).hand, 1.0 / 60.0)
    changed = ctl.solve(q1, target, 1.0 / 50.0)
    fresh = make_controller("fuzzy", ARM).solve(q1, target, 1.0 / 50.0)
    np.testing.assert_array_equal(changed.q, fresh.q)
    ctl.reset()
    ctl.solve(q0, ARM.fk(q1).hand, 1.0 / 60.0)
    ctl.reset()
    again = ctl.solve(q1, target, 1.0 / 60.0)
    np.testing.assert_array_equal(again.q, make_controller("fuzzy", ARM).solve(q1, target,
                                                                             1.0 / 60.0).q)


def _track_mm(oriented: bool, **params: object) -> float:
    """Mean position error [mm] over 3 s of a 2 Hz, +-35 mm vertical oscillation in front of the
    shoulder (palm normal held horizontal if ``oriented``), after settling on its centre."""
    centre = ARM.shoulder + 0.2 * ARM.forward_dir()
    normal = np.cross([0.0, 0.0, 1.0], ARM.forward_dir()) if oriented else None
    ctl = make_controller("fuzzy", ARM, **params)
    q = ARM.home.copy()
    for _ in range(300):
        q = ctl.step(q, HandTarget(centre, normal), 1.0 / 60.0)
    errors = []
    for k in range(240):
        p = centre + np.array([0.0, 0.0, 0.035 * math.sin(2.0 * math.pi * 2.0 * k / 60.0)])
        res = ctl.solve(q, HandTarget(p, normal), 1.0 / 60.0)
        q = res.q
        if k >= 60:
            errors.append(res.position_error_m)
    return 1e3 * float(np.mean(errors))


@pytest.mark.parametrize("oriented", [False, True])
def test_feedforward_and_substeps_reduce_tracking_lag(oriented: bool) -> None:
    """The leaky feed-forward follows a 2 Hz oscillation closer than the bare rate controller,
    and (with an orientation) the second substep closer still."""
    bare = _track_mm(oriented, feedforward=0.0, oriented_substeps=1)
    fed = _track_mm(oriented, oriented_substeps=1)
    assert fed < 0.95 * bare
    if oriented:
        assert _track_mm(True) < 0.8 * fed < 1.2


@pytest.mark.parametrize(("field", "value"), [
    ("feedforward", -0.1), ("feedforward", 1.5), ("oriented_substeps", 0),
    ("oriented_substeps", 2.0),
])
def test_bad_feedforward_and_substeps_rejected(field: str, value: object) -> None:
    """Out-of-range feed-forward gains and substep counts raise a ConfigError naming the field."""
    with pytest.raises(ConfigError, match=field):
        make_controller("fuzzy", ARM, **{field: value})
