"""A person's handshake grips: the partner's gripper follows the procedural handshake's rules
through the HAL (open for the reach, closed on contact with its force target, released when the
person lets go or withdraws, at rest after), and the person's gripper follows the person (a
synthetic person closes its hand on contact). On the mock the commands are checked; on the twin
(real MuJoCo) the jaws' measured grip force. Behaviour with tolerances, never timing."""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
import pytest

from hs_robot.arm import ArmModel
from hs_robot.hal.gripper import GripRange
from hs_robot.handshake.character import facing_pair
from hs_robot.handshake.person.run import (
    PersonRun,
    PersonSettings,
    neutral_reach,
    open_person,
    run_person_handshake,
)
from hs_robot.handshake.run import HandshakeSettings
from hs_robot.teleop.command import OperatorCommand, OperatorSource

PERSON = "operator:synthetic[hz=3,amp_mm=20,noise_mm=1,seed=1]"


def _settings(person: str = PERSON, backend: str = "mock") -> PersonSettings:
    scene = HandshakeSettings(rate_hz=100.0, controllers=("dls", "dls"), backend=backend)
    return PersonSettings(scene=scene, operator=person)


@cache
def _run(backend: str = "mock") -> PersonRun:
    return run_person_handshake(_settings(backend=backend))


def _jaw() -> GripRange:
    arm: ArmModel = facing_pair()[1].arm
    return GripRange.for_arm(arm)


def _frames(run: PersonRun, *modes: str) -> Any:
    return np.isin(np.asarray(run.recording["hil/partner_mode"]), modes)


class _NoGrip(OperatorSource):
    """A person whose commands carry no grip (a pose sender without a trigger)."""

    def __init__(self, inner: OperatorSource) -> None:
        self.inner = inner
        self.kind = inner.kind

    def poll(self, now: float) -> OperatorCommand | None:
        cmd = self.inner.poll(now)
        if cmd is None:
            return None
        return OperatorCommand(seq=cmd.seq, t=cmd.t, engaged=cmd.engaged,
                               position=cmd.position)

    @property
    def duration_s(self) -> float:
        return self.inner.duration_s


def test_the_partners_gripper_opens_for_the_reach_and_closes_on_contact() -> None:
    """At rest the partner's jaw is closed without a force target; it is fully open when the
    hands meet; from the grasp through the shake it is commanded closed with the partner's
    grip force (2.5 N) as its target; after the handshake it rests closed again."""
    run = _run()
    rec = run.recording
    jaw = _jaw()
    cmd = rec["right/grip_cmd_rad"]
    force = rec["right/grip_force_target_n"]
    neutral = _frames(run, "neutral")
    assert neutral.any() and np.allclose(cmd[neutral], jaw.closed_rad)
    assert np.all(np.isnan(force[neutral]))
    approach = np.flatnonzero(_frames(run, "approach"))
    assert cmd[approach[-1]] == pytest.approx(jaw.open_rad)  # open as the hands meet
    assert np.all(np.isnan(force[approach]))
    held = _frames(run, "shake", "settled")
    assert np.allclose(cmd[held], jaw.closed_rad) and np.allclose(force[held], 2.5)
    grasp = _frames(run, "grasp")
    assert grasp.any() and np.allclose(force[grasp], 2.5)
    assert cmd[-1] == pytest.approx(jaw.closed_rad) and np.isnan(force[-1])
    g = run.report["grip"]
    assert g["force_target_n"] == pytest.approx(2.5) and g["shake_frames"] > 100
    assert g["arms"]["right"]["force_target_n"] == pytest.approx(2.5)
    assert g["force_n"]["median"] is None  # the mock measures no force


def test_the_partner_lets_go_when_the_person_opens_the_grip() -> None:
    """The person opens their hand: the partner's jaw opens fully while its hand holds still,
    before the hand retreats."""
    run = _run()
    assert run.report["partner"]["release_cause"] == "grip_opened"
    cmd = run.recording["right/grip_cmd_rad"]
    release = np.flatnonzero(_frames(run, "release"))
    assert release.size and cmd[release[-1]] == pytest.approx(_jaw().open_rad)
    assert np.all(np.diff(cmd[release]) >= 0.0)  # opening all along


def test_the_synthetic_persons_hand_closes_on_contact_and_opens_before_it_withdraws() -> None:
    """The person's jaw, commanded from the person's grip with the person's force target, is
    open until the hands meet, closed during the shake (its first second) and open again when
    the partner lets go; the partner reads the same grip."""
    run = _run()
    rec = run.recording
    jaw = _jaw()
    cmd = rec["left/grip_cmd_rad"]
    approach = _frames(run, "approach")
    assert np.allclose(cmd[approach], jaw.open_rad)
    t = rec["t"]
    shake = _frames(run, "shake") & (t < run.report["partner"]["t_contact_s"] + 1.0)
    assert shake.any() and np.allclose(cmd[shake], jaw.closed_rad, atol=0.01)
    assert np.allclose(rec["left/grip_force_target_n"][shake], 2.5)
    retreat = np.flatnonzero(_frames(run, "retreat"))
    assert cmd[retreat[0]] == pytest.approx(jaw.open_rad)
    grip = rec["operator/grip"]
    assert np.allclose(grip[approach], 0.0) and np.allclose(grip[shake], 1.0, atol=0.01)
    t_contact = run.report["operator"]["source_stats"]["t_contact_s"]
    assert t_contact is not None


def test_the_partner_lets_go_when_a_person_without_a_grip_withdraws() -> None:
    """A person whose commands carry no grip: their gripper is left alone, and the partner
    releases on the withdrawal, its jaw opening as its hand retreats."""
    settings = _settings()
    left, right = settings.characters()
    src = _NoGrip(open_person(settings, left, neutral_reach(left, right, left.name)))
    run = run_person_handshake(settings, operator=src)
    r = run.report
    assert r["outcome"] == "shook" and r["partner"]["release_cause"] == "withdrawal"
    rec = run.recording
    assert np.all(np.isnan(rec["left/grip_force_target_n"]))  # never commanded
    cmd = rec["right/grip_cmd_rad"]
    held = _frames(run, "shake", "settled")
    assert np.allclose(cmd[held], _jaw().closed_rad)
    t = rec["t"]
    after = (t >= r["partner"]["t_release_s"]) & _frames(run, "retreat")
    assert float(np.max(cmd[after])) == pytest.approx(_jaw().open_rad)


def test_a_lost_operator_mid_shake_ends_with_the_partners_grip_released() -> None:
    """The person's input stops mid-shake: the partner keeps its grip while it holds, then
    opens its jaw fully before retreating; the run ends in the safe stop with the jaw at rest
    and no force target."""
    run = run_person_handshake(_settings(
        "operator:synthetic[hz=3,amp_mm=20,noise_mm=1,stall_at_s=2.6]"))
    r = run.report
    assert r["outcome"] == "operator_lost" and r["safe_stop"] is not None
    rec = run.recording
    t = rec["t"]
    cmd = rec["right/grip_cmd_rad"]
    force = rec["right/grip_force_target_n"]
    jaw = _jaw()
    lost, released = r["partner"]["t_lost_s"], r["partner"]["t_release_s"]
    hold = (t >= lost) & (t < released)
    assert hold.any() and np.allclose(cmd[hold], jaw.closed_rad)
    assert np.allclose(force[hold], 2.5)
    after = t >= released
    assert float(np.max(cmd[after])) == pytest.approx(jaw.open_rad)
    assert cmd[-1] == pytest.approx(jaw.closed_rad) and np.isnan(force[-1])


def test_on_the_twin_the_hands_grip_each_other_with_the_target_force() -> None:
    """On the MuJoCo twin a synthetic person's handshake grips: over the shake the jaws'
    measured force (MuJoCo contact forces) has its median within 0.5 N of the 2.5 N target
    and the hands are in contact in at least 90 % of the shake frames."""
    run = _run("mujoco")
    r = run.report
    assert r["outcome"] == "shook", r["fault"]
    g = r["grip"]
    assert g["force_n"]["median"] == pytest.approx(2.5, abs=0.5)
    assert g["contact_fraction"] >= 0.9
    for arm in ("left", "right"):
        assert g["arms"][arm]["force_target_n"] == pytest.approx(2.5)
        assert g["arms"][arm]["force_n"]["median"] > 1.0  # both hands squeeze
    assert g["slip_mm"] is not None and g["shake_frames"] > 100
