"""Global reach: goal postures found globally, the joint-space path to them, honest flags."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hs_robot.arm import ArmDescription, ArmModel
from hs_robot.controllers import HandTarget, StepResult, make_controller
from hs_robot.controllers.frame import begin
from hs_robot.controllers.global_reach import GlobalReach
from hs_robot.controllers.posture import (
    goal_posture,
    move_seconds,
    planar_chain,
    polisher,
)

ARM = ArmModel.default()
NAMES = ["jt", "ccd", "fuzzy", "dls"]
DT = 1.0 / 60.0
#: Targets behind the base, as joint angles, that all four local descents from home miss
#: (found by running them with global_reach=False): the azimuth is beyond the pan's +-2 rad, so
#: the pan must turn the other way and the arm fold back over the base.
BEHIND = [
    np.array([0.81, 1.87, -0.18, 1.31, 0.0]),  # azimuth -2.33 rad, upper arm leaning back
    np.array([0.51, 1.75, -0.04, -1.26, 0.0]),  # azimuth -2.63 rad
    np.array([0.69, 0.12, 2.51, -0.49, 0.0]),  # azimuth -2.45 rad, forearm folded under
]
#: A point inside the reach sphere that no posture reaches: behind the base at shoulder
#: height, 0.31 m out, where the arm would have to point straight back (lift stops at 2 rad).
OUTSIDE = np.array([-0.23, -0.21, 0.14])


def _random_reachable(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    qs = rng.uniform(ARM.limits[:, 0], ARM.limits[:, 1], size=(n, ARM.n))
    return np.array([ARM.chain(q.tolist()).hand for q in qs])


def _run(name: str, target: np.ndarray | HandTarget, frames: int, **params: object
         ) -> tuple[list[np.ndarray], list[StepResult]]:
    """Frames from home toward ``target``; every step is checked against limits and speed."""
    ctl = make_controller(name, ARM, **params)
    q = ARM.home.copy()
    qs, results = [q], []
    cap = ARM.max_speed * DT
    for _ in range(frames):
        res = ctl.solve(q, target, DT)
        assert np.all(res.q >= ARM.limits[:, 0] - 1e-12)
        assert np.all(res.q <= ARM.limits[:, 1] + 1e-12)
        assert np.all(np.abs(res.q - q) <= cap + 1e-12)
        q = res.q
        qs.append(q)
        results.append(res)
    return qs, results


# --- the structure and the search -------------------------------------------------------------
def test_planar_chain_of_the_default_arm() -> None:
    """The default arm is a pan joint and a three-link planar chain (lift up, elbow and wrist
    flex down), links 115, 120 and 115 mm, with the roll left out."""
    pc = planar_chain(ARM)
    assert pc is not None
    assert pc.joints == (1, 2, 3)
    assert pc.signs == (1.0, -1.0, -1.0)
    np.testing.assert_allclose([length for length, _ in pc.links], [0.115, 0.12, 0.115],
                               atol=1e-12)
    np.testing.assert_allclose(pc.pan_axis, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(pc.forward, [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pc.shoulder, ARM.shoulder, atol=1e-12)


def test_goal_posture_reaches_every_reachable_target() -> None:
    """For targets made by forward kinematics of random joint angles, the search finds a
    posture within the limits whose hand is on the target, and its move time is stated."""
    start = ARM.home.tolist()
    pol = polisher(ARM)
    for t in _random_reachable(200, seed=3):
        p = goal_posture(ARM, tuple(t.tolist()), start, pol)
        assert p.residual_m <= 1e-6
        assert ARM.within_limits(p.q)
        assert float(np.linalg.norm(ARM.fk(p.q).hand - t)) == pytest.approx(p.residual_m,
                                                                             abs=1e-12)
        assert p.seconds == pytest.approx(move_seconds(start, p.q, ARM.max_speed.tolist()))


def test_goal_posture_folds_back_for_targets_behind_the_base() -> None:
    """A target behind the pan range is reached with the pan turned the other way (the
    azimuth minus pi) and the arm folded back."""
    for qt in BEHIND[:2]:
        t = ARM.chain(qt.tolist()).hand
        p = goal_posture(ARM, t, ARM.home.tolist())
        assert p.residual_m <= 1e-6
        azimuth = math.atan2(t[1], t[0])
        assert abs(azimuth) > 2.0  # beyond the pan range
        turn = (p.q[0] - azimuth) % (2.0 * math.pi)
        assert turn == pytest.approx(math.pi, abs=1e-6)
        assert p.q[1] > math.pi / 2  # the upper arm leans back


def test_goal_posture_of_a_point_outside_the_workspace() -> None:
    """A point inside the reach sphere but outside the workspace gets the closest posture the
    search finds, a residual well beyond any tolerance."""
    assert float(np.linalg.norm(OUTSIDE - ARM.shoulder)) < ARM.reach
    p = goal_posture(ARM, tuple(OUTSIDE.tolist()), ARM.home.tolist())
    assert p.residual_m > 0.05
    assert ARM.within_limits(p.q)


def test_restart_search_on_an_arm_without_planar_structure() -> None:
    """With the pan axis tilted the closed form does not apply; restarts still reach targets."""
    d = ArmDescription.default()
    joints = list(d.joints)
    joints[0] = replace(joints[0], axis=(0.0, 0.3 / math.hypot(0.3, 1.0),
                                         1.0 / math.hypot(0.3, 1.0)))
    arm = ArmModel(replace(d, joints=tuple(joints)))
    assert planar_chain(arm) is None
    rng = np.random.default_rng(8)
    qs = rng.uniform(arm.limits[:, 0], arm.limits[:, 1], size=(10, arm.n))
    reached = sum(goal_posture(arm, arm.chain(q.tolist()).hand, arm.home.tolist()).residual_m
                  <= 1e-6 for q in qs)
    assert reached >= 9


def test_move_seconds_is_the_slowest_joint() -> None:
    """A joint-space move lasts as long as its slowest joint needs at its speed cap."""
    assert move_seconds([0.0, 0.0], [1.0, -0.5], [2.0, 0.25]) == pytest.approx(2.0)
    assert move_seconds([0.0], [0.0], [0.0]) == 0.0
    assert move_seconds([0.0], [0.1], [0.0]) == math.inf


# --- the controllers ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("index", range(len(BEHIND)))
def test_targets_behind_the_base_are_reached(name: str, index: int) -> None:
    """From home, every controller reaches a target behind the base within 5 s: local descent
    stalls against the pan limit, the arm moves along a joint-space path (iterations 0) at the
    speed caps to a folded-back posture, and the target is never flagged unreachable."""
    target = ARM.fk(BEHIND[index]).hand
    qs, results = _run(name, target, 300)
    assert results[-1].position_error_m < 1e-3
    assert len(_path_frames(qs, results)) >= 3
    assert all(r.reachable for r in results)


def _path_frames(qs: list[np.ndarray], results: list[StepResult]) -> list[int]:
    """The frames that moved along the joint-space path (no solver iteration, yet motion)."""
    return [k for k, r in enumerate(results)
            if r.iterations == 0 and float(np.max(np.abs(qs[k + 1] - qs[k]))) > 0.0]


def test_the_path_is_a_straight_speed_capped_line_in_joint_space() -> None:
    """On the way to the goal posture the joints move along one straight line, the slowest
    joint at its speed cap until the last step, which lands on the goal."""
    target = ARM.fk(BEHIND[0]).hand
    qs, results = _run("dls", target, 300)
    on_path = _path_frames(qs, results)
    assert len(on_path) >= 3
    assert on_path == list(range(on_path[0], on_path[-1] + 1))  # one uninterrupted path
    first, last = on_path[0], on_path[-1]
    start, goal = qs[first], qs[last + 1]
    direction = (goal - start) / np.linalg.norm(goal - start)
    cap = ARM.max_speed * DT
    for k in on_path:
        step = qs[k + 1] - qs[k]
        np.testing.assert_allclose(step / np.linalg.norm(step), direction, atol=1e-9)
        if k != last:
            assert float(np.max(np.abs(step) / cap)) == pytest.approx(1.0)
    assert results[last].position_error_m < 1e-3  # the goal reaches the target


@pytest.mark.parametrize("name", NAMES)
def test_a_target_outside_the_workspace_is_unreachable_and_stalls(name: str) -> None:
    """A point inside the reach sphere that no posture reaches: reachable stays True while the
    hand is on its way, then turns False for good once the hand stops short of it; the hand
    ends at rest (stalled) well away from it."""
    _, results = _run(name, OUTSIDE, 360)
    flags = [r.reachable for r in results]
    assert flags[0] and not flags[-1]
    k = flags.index(False)
    assert not any(flags[k:])
    assert results[-1].stalled
    assert results[-1].position_error_m > 0.05


@pytest.mark.parametrize("name", NAMES)
def test_without_global_reach_only_the_sphere_decides(name: str) -> None:
    """With global_reach off a target behind the base is not reached: the hand stalls against
    the limits (stalled True) and the target is not called unreachable (inside the sphere)."""
    target = ARM.fk(BEHIND[1]).hand
    _, results = _run(name, target, 300, global_reach=False)
    last = results[-1]
    assert last.position_error_m > 0.05
    assert last.reachable and last.stalled


@pytest.mark.parametrize("name", NAMES)
def test_reachable_targets_are_not_flagged(name: str) -> None:
    """Random reachable targets from home: reached within 5 s, none ever flagged unreachable."""
    for t in _random_reachable(12, seed=21):
        _, results = _run(name, t, 300)
        assert min(r.position_error_m for r in results) < 1e-3
        assert all(r.reachable for r in results)


def test_a_moving_target_starts_no_path() -> None:
    """A target that moves every frame is tracked by local descent only: no frame takes the
    joint-space path, even where the hand lags more than the tolerance."""
    ctl = make_controller("ccd", ARM)
    q = ARM.home.copy()
    centre = ARM.shoulder + 0.2 * ARM.forward_dir()
    for k in range(240):
        p = centre + np.array([0.0, 0.06 * math.sin(2 * math.pi * 3.0 * k * DT), 0.0])
        res = ctl.solve(q, p, DT)
        assert res.iterations > 0
        q = res.q


def test_path_step_stays_in_the_box_and_ends_on_the_goal() -> None:
    """GlobalReach's path step moves toward the goal within the frame's feasible box, and lands
    exactly on the goal when it is within one step."""
    reach = GlobalReach(ARM, 1e-3)
    q0 = ARM.home.copy()
    target = (0.1, 0.0, 0.2)
    frame = begin(ARM, q0, target, DT)
    reach.goal = [0.5, 1.0, 1.0, 0.0, 0.0]
    reach._key = frame.position  # the path belongs to this target
    step = reach.path_step(frame)
    assert step is not None
    assert all(a - 1e-12 <= x <= b + 1e-12 for x, a, b in zip(step, frame.lo, frame.hi))
    near = begin(ARM, np.array(reach.goal) + 1e-4, target, DT)
    assert reach.path_step(near) == [0.5, 1.0, 1.0, 0.0, 0.0]
    assert reach.goal is None  # arrived: local descent takes over
    # A different target ends the path.
    reach.goal = [0.5, 1.0, 1.0, 0.0, 0.0]
    assert reach.path_step(begin(ARM, q0, (0.1, 0.05, 0.2), DT)) is None


def test_oriented_target_behind_the_base() -> None:
    """With a palm normal the goal posture is chosen for the position; local descent then turns
    the hand: position within 1 mm and the normal within a degree."""
    qt = BEHIND[0]
    pose = ARM.fk(qt)
    target = HandTarget(pose.hand, pose.palm_normal)
    _, results = _run("dls", target, 300)
    last = results[-1]
    assert last.position_error_m < 1e-3
    normal = ARM.fk(last.q).palm_normal
    assert math.degrees(math.acos(min(1.0, float(normal @ pose.palm_normal)))) < 1.0
