"""The shake measured the paper's way (section 4.1.2) and planned to match it; the range of
scenes the planner covers (contacts moved along the line and in height, pitched hands).

The range grid here is coarse (a dozen one-shake handshakes); `hs-robot sweep` maps the full
range (README, "Sweeps and tuning").
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from hs_robot.arm import ArmModel
from hs_robot.arm.batch_ik import BatchIKConfig, solve_reach_batch
from hs_robot.errors import ConfigError
from hs_robot.handshake.animation import PitchedShake, ShakePath
from hs_robot.handshake.character import facing_pair
from hs_robot.handshake.metrics import line_angles_deg, side_view_angles_deg
from hs_robot.handshake.model import (
    HandshakeParams,
    grip_target,
    pitched_finger,
    plan_batch,
    plan_handshake,
    shake_pitch,
)
from hs_robot.handshake.run import HandshakeSettings, run_handshake
from hs_robot.sweep.params import settings_for


def _deg_vec(angle_deg: float, length: float = 1.0) -> np.ndarray:
    a = math.radians(angle_deg)
    return length * np.array([math.cos(a), 0.0, math.sin(a)])


def test_line_angles_follow_the_paper_convention() -> None:
    """EF is the elbow line's signed elevation, SF the shake line's angle from the floor
    measured from the same side, SE the angle between them; SF = SE + EF in the elbow plane."""
    elbow = _deg_vec(10.0, 0.3)  # the right elbow 10 deg higher
    shake = _deg_vec(100.0, 0.1)  # perpendicular to it, leaning toward the left
    a = line_angles_deg(elbow, shake)
    assert a["EF"] == pytest.approx(10.0)
    assert a["SE"] == pytest.approx(90.0)
    assert a["SF"] == pytest.approx(100.0)
    b = line_angles_deg(_deg_vec(-4.0), _deg_vec(80.0))
    assert b["EF"] == pytest.approx(-4.0) and b["SF"] == pytest.approx(b["SE"] + b["EF"])
    # A shake out of the elbow line's vertical plane breaks the superposition.
    c = line_angles_deg(np.array([1.0, 0.0, 0.0]), np.array([0.5, 1.0, 1.0]))
    assert abs(c["SF"] - (c["SE"] + c["EF"])) > 1.0


def _recording(elbow_drop: float) -> dict[str, Any]:
    """A synthetic shake: the grip goes 0.10 m up and down once; the elbows drop by
    ``elbow_drop`` [m] at the lowest frame only."""
    t = np.arange(20) / 10.0
    z = 0.1 + 0.05 * np.sin(2 * math.pi * t / 2.0)
    n = len(t)
    rec: dict[str, Any] = {"t": t}
    lo = int(np.argmin(z))
    for name, x in (("left", -0.01), ("right", 0.01)):
        rec[f"{name}/hand_m"] = np.column_stack([np.full(n, x), np.zeros(n), z])
        elbow = np.tile([20.0 * x, 0.0, 0.2], (n, 1))  # 0.4 m apart
        if name == "right":
            elbow[lo, 2] -= elbow_drop
        rec[f"{name}/elbow_m"] = elbow
        rec[f"{name}/phase"] = np.array(["S1" if name == "left" else "S2"] * n)
    return rec


def test_side_view_takes_the_elbow_line_at_the_lowest_grip_frame() -> None:
    """The shake is the lowest-to-highest grip travel and the elbow line the one at the lowest
    frame, even when the elbows are elsewhere on every other frame."""
    level = side_view_angles_deg(_recording(0.0), "left", "right")
    assert level["shake_distance_measured_mm"] == pytest.approx(100.0, rel=2e-2)
    assert level["elbow_distance_measured_mm"] == pytest.approx(400.0)
    assert level["shake_ratio"] == pytest.approx(level["shake_distance_measured_mm"] / 400.0)
    assert level["EF"] == pytest.approx(0.0) and level["SE"] == pytest.approx(90.0)
    tilted = side_view_angles_deg(_recording(0.04), "left", "right")
    assert tilted["EF"] == pytest.approx(-math.degrees(math.atan2(0.04, 0.4)))
    assert tilted["SE"] == pytest.approx(90.0 - tilted["EF"])
    assert tilted["SF"] == pytest.approx(tilted["SE"] + tilted["EF"])


def test_no_shake_frames_give_no_side_view() -> None:
    """A recording without shake frames has every side-view figure None."""
    rec = _recording(0.0)
    rec["left/phase"] = np.array(["N1"] * len(rec["t"]))
    assert set(side_view_angles_deg(rec, "left", "right").values()) == {None}


@pytest.mark.parametrize("pair", [facing_pair(), facing_pair(0.5, scales=(0.8, 1.2)),
                                  facing_pair(0.45, dominance=(0.8, 0.2))],
                         ids=["default", "scaled", "dominant"])
def test_plan_solves_the_shake_for_the_elbow_line_at_its_lowest_point(pair: Any) -> None:
    """The plan's shake is 35 % of the elbow distance at the shake's lowest point and
    perpendicular to that elbow line, in its vertical plane, pointing up."""
    plan = plan_handshake(*pair)
    left, right = pair
    e = plan.elbows_low[right.name] - plan.elbows_low[left.name]
    s = plan.shake
    assert np.linalg.norm(s) == pytest.approx(0.35 * np.linalg.norm(e), rel=1e-3)
    a = line_angles_deg(e, s)
    assert a["SE"] == pytest.approx(90.0, abs=0.05)
    assert a["SF"] == pytest.approx(a["SE"] + a["EF"], abs=1e-6)
    assert s[2] > 0.0
    # The elbows at the lowest point differ from those at the contact: solving matters.
    e0 = right.arm.fk(plan.q_contact[right.name]).elbow - left.arm.fk(
        plan.q_contact[left.name]).elbow
    assert abs(np.linalg.norm(e0) - np.linalg.norm(e)) > 0.005


def test_pitched_shake_targets_follow_the_planned_pitch() -> None:
    """During the shake each hand's target keeps the contact's palm normal and pitches its
    finger along the planned parabola: level at the contact, as planned at both ends."""
    left, right = facing_pair()
    plan = plan_handshake(left, right)
    path = ShakePath(plan.contact, plan.shake, 2, 2.0, 0.1, 0.1)
    tgt = grip_target(left.arm, plan.contact)
    assert tgt.normal is not None and tgt.finger is not None
    pitch = plan.shake_pitch[left.name]
    anim = PitchedShake(path, tgt.normal, tgt.finger, pitch, offset=tgt.position - plan.contact)
    assert pitch[1] == 0.0 and pitch[0] < 0.0 < pitch[2]
    for t in np.linspace(0.0, path.duration, 23):
        target = anim.target(float(t))
        assert target.normal is not None and target.finger is not None
        level = path.level(float(t))
        np.testing.assert_allclose(target.normal, tgt.normal, atol=1e-12)
        assert math.asin(target.finger[2]) == pytest.approx(shake_pitch(level, pitch))
        np.testing.assert_allclose(target.position, tgt.position + level * plan.shake,
                                   atol=1e-12)
    assert shake_pitch(-0.5, pitch) == pytest.approx(pitch[0])
    assert shake_pitch(0.5, pitch) == pytest.approx(pitch[2])


def test_close_arms_raise_and_pitch_their_hands() -> None:
    """Bases 0.25 m apart: the level grip at shoulder height is out of the joints' reach, so
    the contact rises and the hands pitch up; at 0.40 m the contact stays put and level."""
    near = plan_handshake(*facing_pair(0.25))
    assert near.height_shift > 0.1
    assert near.shake_pitch["left"][1] > 0.5
    default = plan_handshake(*facing_pair())
    assert default.height_shift == 0.0 and default.shake_pitch["left"][1] == 0.0


def test_planned_poses_keep_the_joint_margin_and_the_palm_above_the_floor() -> None:
    """Every planned pose stays joint_margin inside the limits, and at the lowest point the
    palm stays above the floor; a pair with nothing that fits says so."""
    p = HandshakeParams()
    for pair in (facing_pair(0.25), facing_pair(0.62), facing_pair(0.4, scales=(0.6, 1.0))):
        plan = plan_handshake(*pair, p)
        for ch in pair:
            lim = ch.arm.limits
            for q in (plan.q_contact[ch.name], *plan.q_shake[ch.name]):
                assert np.all(q >= lim[:, 0] + p.joint_margin - 1e-9)
                assert np.all(q <= lim[:, 1] - p.joint_margin + 1e-9)
            low = ch.arm.fk(plan.q_shake[ch.name][0]).hand
            assert low[2] - 0.5 * ch.arm.scale * ch.arm.description.hand.palm_width > 0.0
    (bad,) = plan_batch([facing_pair(0.2)])
    assert isinstance(bad, Exception) and "no contact point" in str(bad)


def _unlimited(arm: ArmModel) -> ArmModel:
    """``arm`` with every joint range widened by 1 rad at both ends (IK that never clamps)."""
    d = arm.description
    joints = tuple(replace(j, lower=j.lower - 1.0, upper=j.upper + 1.0) for j in d.joints)
    return ArmModel(replace(d, joints=joints))


#: Scenes where the contact's pitch is set by a joint limit (close range, mismatched arms).
PRESSED = [facing_pair(s) for s in (0.25, 0.27, 0.28, 0.29, 0.31, 0.33)] + [
    facing_pair(0.32, scales=(0.6, 1.0)), facing_pair(0.24, scales=(0.6, 0.6))]


@pytest.mark.parametrize("pair", PRESSED, ids=lambda p: f"{p[0].arm.base_position[0]:+.3f}"
                         f"x{p[0].arm.scale:g}/{p[1].arm.scale:g}")
def test_planned_shake_keeps_every_joint_inside_its_margin_all_the_way(pair: Any) -> None:
    """At every level of the shake (not only at the planner's checked levels) the hand target
    the run will ask for (position, palm normal, pitched finger) is reached exactly by joint
    angles at least joint_margin inside the limits (within the planner's 0.006 direction
    tolerance): a plan pressed on a limit left jt on its lift limit at 0.27 m and the measured
    elbows 20 mm from the plan's."""
    p = HandshakeParams()
    plan = plan_handshake(*pair, p)
    path = ShakePath(plan.contact, plan.shake, 1, 2.0)
    for ch in pair:
        free = _unlimited(ch.arm)
        tgt = grip_target(ch.arm, plan.contact)
        assert tgt.normal is not None and tgt.finger is not None
        anim = PitchedShake(path, tgt.normal, tgt.finger, plan.shake_pitch[ch.name],
                            offset=tgt.position - plan.contact, base=ch.arm.base_position)
        lim = ch.arm.limits
        q = plan.q_contact[ch.name]
        for t in np.linspace(0.0, 0.75, 31):  # contact -> highest -> lowest point
            target = anim.target(float(t))
            assert target.normal is not None and target.finger is not None
            res = solve_reach_batch(free, target.position[None], target.normal[None],
                                    target.finger[None], q[None], tolerance_m=1e-7,
                                    config=BatchIKConfig(iterations=400,
                                                         direction_tolerance=1e-5))
            q = res.q[0]
            assert res.error_m[0] < 1e-5
            pose = free.fk(q)
            assert target.normal is not None and target.finger is not None
            assert np.linalg.norm(pose.palm_normal - target.normal) < 1e-3
            assert np.linalg.norm(pose.finger - target.finger) < 1e-3
            assert np.all(q >= lim[:, 0] + p.joint_margin - 0.006), (t, q)
            assert np.all(q <= lim[:, 1] - p.joint_margin + 0.006), (t, q)


def test_pitched_shake_fingers_point_away_from_the_base_when_the_shake_leans() -> None:
    """With the arm's base given, the level finger at every level points horizontally from the
    base to the hand (what a five-joint arm can take) and the palm normal stays horizontal and
    perpendicular to it, even where the shake is off vertical (arms of different sizes)."""
    left, right = facing_pair(0.46, scales=(0.8, 1.5))
    plan = plan_handshake(left, right)
    assert abs(plan.shake[0]) > 0.005  # the elbow line tilts, so the shake leans
    path = ShakePath(plan.contact, plan.shake, 1, 2.0)
    for ch in (left, right):
        tgt = grip_target(ch.arm, plan.contact)
        assert tgt.normal is not None and tgt.finger is not None
        anim = PitchedShake(path, tgt.normal, tgt.finger, plan.shake_pitch[ch.name],
                            offset=tgt.position - plan.contact, base=ch.arm.base_position)
        for t in (0.0, 0.125, 0.25, 0.5, 0.75):
            target = anim.target(t)
            assert target.normal is not None and target.finger is not None
            d = (target.position - ch.arm.base_position)[:2]
            level = np.array([*(d / np.linalg.norm(d)), 0.0])
            pitch = shake_pitch(path.level(t), plan.shake_pitch[ch.name])
            np.testing.assert_allclose(target.finger, pitched_finger(level, pitch), atol=1e-12)
            np.testing.assert_allclose(target.normal, np.cross([0.0, 0.0, 1.0], level),
                                       atol=1e-12)


def test_an_infeasible_pair_says_which_check_failed() -> None:
    """The planner's refusal counts the candidates by the first check each failed: 0.67 m
    apart the shake leaves the reach margin; an arm of scale 0.6 facing one of 1.5 would need
    its lift faster than its speed limit to shake 35 % of their elbow distance at 2 Hz, and
    at 1 Hz it can."""
    (far,) = plan_batch([facing_pair(0.67)])
    assert isinstance(far, Exception)
    assert "candidate points" in str(far) and "the shake leaves the reach margin" in str(far)
    mixed = facing_pair(0.42, scales=(0.6, 1.5))
    (fast,) = plan_batch([mixed])
    assert isinstance(fast, Exception) and "faster than its speed limit" in str(fast)
    (slow,) = plan_batch([mixed], shake_hz=1.0)
    assert not isinstance(slow, Exception)


def test_new_parameters_are_checked() -> None:
    """Out-of-range planner parameters are refused, naming the field."""
    with pytest.raises(ConfigError, match="wrist_pitch_gain"):
        HandshakeParams(wrist_pitch_gain=-1.0)
    with pytest.raises(ConfigError, match="joint_margin"):
        HandshakeParams(joint_margin=1.0)


# --- the range grid ---------------------------------------------------------------------------
#: Separations at both ends of the range and where a joint limit sets the contact's pitch (0.27,
#: 0.28 m), scale pairs within 0.6-1.5 (bases apart in proportion; a 0.6 arm facing one of 1.2
#: or more cannot shake fast enough, see test_an_infeasible_pair_says_which_check_failed), a base
#: 0.1 m higher or lower, turned by +-30 deg, and a mix.
RANGE = [
    {"separation": 0.25}, {"separation": 0.27}, {"separation": 0.28}, {"separation": 0.65},
    {"left_scale": 0.6, "right_scale": 1.0, "separation": 0.32},
    {"left_scale": 1.0, "right_scale": 0.6, "separation": 0.32},
    {"left_scale": 0.8, "right_scale": 1.5, "separation": 0.46},
    {"left_scale": 1.5, "right_scale": 0.8, "separation": 0.46},
    {"left_scale": 0.6, "right_scale": 0.6, "separation": 0.24},
    {"left_scale": 1.5, "right_scale": 1.5, "separation": 0.60},
    {"right_height": -0.1}, {"right_height": 0.1},
    {"right_yaw_deg": -30.0}, {"right_yaw_deg": 30.0},
    {"right_height": 0.1, "right_yaw_deg": 30.0, "left_scale": 0.8},
]
#: The same range for the default controller, jt (its three iterations per frame keep up).
JT_RANGE = [
    {"separation": 0.25}, {"separation": 0.27}, {"separation": 0.28}, {"separation": 0.29},
    {"separation": 0.36}, {"separation": 0.56}, {"separation": 0.65},
    {"left_scale": 0.8, "right_scale": 1.2},
    {"left_scale": 0.6, "right_scale": 1.0, "separation": 0.32},
    {"left_scale": 0.8, "right_scale": 1.5, "separation": 0.46},
    {"left_scale": 0.6, "right_scale": 0.6, "separation": 0.24},
    {"left_scale": 1.5, "right_scale": 1.5, "separation": 0.60},
    {"right_height": -0.1}, {"right_height": 0.1},
    {"right_yaw_deg": -30.0}, {"right_yaw_deg": 30.0},
    {"right_height": 0.1, "right_yaw_deg": 30.0, "left_scale": 0.8},
]


def _run(point: dict[str, float], controller: str) -> dict[str, Any]:
    # Three shakes, as a user runs it: at 0.27 m a plan pressed on a joint limit kept the
    # first stroke right and lost the posture on the later ones.
    settings = settings_for(point, controllers=(controller, controller))
    r: dict[str, Any] = run_handshake(settings).report
    return r


def _assert_paper_way(r: dict[str, Any]) -> None:
    a = r["angles_deg"]
    assert r["outcome"] == "shook"
    assert r["limit_violations"] == 0
    assert r["shake_ratio"] == pytest.approx(0.35, abs=0.01)
    assert a["SE"] == pytest.approx(90.0, abs=1.0)
    assert a["SF"] == pytest.approx(a["SE"] + a["EF"], abs=1.0)
    assert r["shake_errors_mm"]["complete"]["mean"] <= 1.0


@pytest.mark.parametrize("point", RANGE, ids=lambda p: ",".join(f"{k}={v:g}" for k, v in p.items()))
def test_range_grid_shakes_the_paper_way_with_a_converged_controller(point: dict[str, float]
                                                                     ) -> None:
    """Across the range (0.25-0.65 m apart, scales 0.6-1.5, heights +-0.1 m, yaw +-30 deg) the
    plan holds: with a controller that tracks it (dls), measured the paper's way the ratio is
    0.35 +- 0.01, SE 90 +- 1 deg, SF = SE + EF within 1 deg, and the complete error <= 1 mm."""
    _assert_paper_way(_run(point, "dls"))


@pytest.mark.parametrize("point", JT_RANGE,
                         ids=lambda p: ",".join(f"{k}={v:g}" for k, v in p.items()))
def test_range_grid_shakes_the_paper_way_with_jt(point: dict[str, float]) -> None:
    """Where jt's three iterations per frame keep up, the same holds for the jt controller."""
    _assert_paper_way(_run(point, "jt"))


def test_default_run_reports_the_side_view_beside_the_design() -> None:
    """The report gives angles and shake ratio measured the paper's way beside the plan's."""
    r = run_handshake(HandshakeSettings(shakes=1)).report
    assert set(r["angles_deg"]) == set(r["design_angles_deg"]) == {"EF", "SF", "SE"}
    assert r["design_shake_ratio"] == pytest.approx(0.35, rel=1e-3)
    assert r["shake_ratio"] == pytest.approx(
        r["shake_distance_measured_mm"] / r["elbow_distance_measured_mm"])
    assert r["elbow_distance_measured_mm"] == pytest.approx(r["elbow_distance_mm"], rel=0.01)
