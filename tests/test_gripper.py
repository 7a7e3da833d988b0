"""The gripper channel: commands through the one safety clamp, the mock's gripper, the
recording, replay, the handshake's grip schedule and trait, and teleoperation's grip."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from hs_robot.arm import ArmModel
from hs_robot.cli import main
from hs_robot.errors import ConfigError, SafetyError
from hs_robot.hal import Backend, GripCommand, GripRange, Hal
from hs_robot.hal.base import FloatArray
from hs_robot.hal.mock import MockBackend
from hs_robot.handshake.character import Character
from hs_robot.handshake.grip import DEFAULT_GRIP_N, SPEED_FRACTION, GripSchedule
from hs_robot.handshake.run import HandshakeSettings, run_handshake
from hs_robot.recording import load_recording
from hs_robot.replay import replay_recording

DT = 1.0 / 60.0


def _arms() -> dict[str, ArmModel]:
    return {"left": ArmModel.default(), "right": ArmModel.default()}


def test_grip_command_refuses_a_bad_force_target() -> None:
    """A force target must be a finite number in [0, 20] N (None: the backend's own limit)."""
    assert GripCommand(0.3).force_n is None
    assert GripCommand(0.3, 2).force_n == 2.0
    for bad in (-0.1, 21.0, math.nan, math.inf, True, "2"):
        with pytest.raises(SafetyError, match="grip-force target"):
            GripCommand(0.3, bad)  # type: ignore[arg-type]


def test_hal_clamps_gripper_commands_with_the_gripper_limits_and_speed() -> None:
    """Gripper commands pass limit_command with the arm description's gripper limits and speed:
    a command beyond the upper limit arrives at the speed limit, step by step, then at the
    limit; the clamps are counted, what was sent is remembered and the mock follows it."""
    arms = _arms()
    g = arms["left"].description.gripper
    with Hal(MockBackend(arms), DT) as hal:
        hal.read()
        assert hal.read_grippers()["left"].position_rad == g.lower  # starts closed
        before = hal.stats.speed_clamps
        sent = []
        for _ in range(30):
            hal.send(hal.read(), {"left": GripCommand(5.0, 2.5)})
            cmd = hal.last_grip("left")
            assert cmd is not None and cmd.force_n == 2.5
            sent.append(cmd.position_rad)
            hal.advance()
        steps = np.diff([g.lower, *sent])
        assert np.all(steps <= g.max_speed * DT + 1e-12)
        assert steps[0] == pytest.approx(g.max_speed * DT)
        assert sent[-1] == g.upper
        assert hal.stats.speed_clamps > before and hal.stats.limit_violations > 0
        assert hal.read_grippers()["left"].position_rad == pytest.approx(g.upper)
        assert hal.last_grip("right") is None  # never commanded: left alone


def test_a_non_finite_gripper_command_sends_nothing() -> None:
    """A NaN gripper command (or one for an unknown arm) is refused before any arm is sent."""
    arms = _arms()
    with Hal(MockBackend(arms), DT) as hal:
        q = hal.read()
        commands = hal.stats.commands
        with pytest.raises(SafetyError):
            hal.send({k: v + 0.01 for k, v in q.items()}, {"left": GripCommand(math.nan)})
        with pytest.raises(SafetyError, match="gripper commands for"):
            hal.send(q, {"middle": GripCommand(0.1)})
        assert hal.stats.commands == commands
        assert np.array_equal(hal.last_sent("left"), q["left"])


class NoGripper(Backend):
    """A backend with arms and no gripper (the defaults of write/read_grippers)."""

    def connect(self) -> None:
        self.q = {n: a.home.copy() for n, a in self.arms.items()}

    def read_positions(self) -> dict[str, FloatArray]:
        return {n: v.copy() for n, v in self.q.items()}

    def write_targets(self, targets: Mapping[str, FloatArray]) -> None:
        self.q = {n: np.array(v) for n, v in targets.items()}

    def safe_stop(self) -> None:
        pass

    def disconnect(self) -> None:
        pass


def test_a_backend_without_grippers_still_gets_clamped_commands() -> None:
    """Without grippers nothing is measured and commands are ignored by the backend, but the
    HAL still clamps them (the first inside the limits, then the speed limit)."""
    arms = _arms()
    g = arms["left"].description.gripper
    with Hal(NoGripper(arms), DT) as hal:
        assert hal.read_grippers() == {}
        hal.send(hal.read(), {"left": GripCommand(9.0)})
        first = hal.last_grip("left")
        assert first is not None and first.position_rad == g.upper
        hal.send(hal.read(), {"left": GripCommand(-9.0)})
        second = hal.last_grip("left")
        assert second is not None
        assert second.position_rad == pytest.approx(g.upper - g.max_speed * DT)


def test_grip_schedule_ramps_at_a_fraction_of_the_speed_limit() -> None:
    """Rest is closed without a target; opening, closing (with the force target, held while
    closed) and releasing (still limited until open) are linear ramps at 90 % of the
    gripper's speed limit from wherever the command is."""
    arm = ArmModel.default()
    g = arm.description.gripper
    speed = SPEED_FRACTION * g.max_speed
    s = GripSchedule(arm)
    assert s.command(0.0) == GripCommand(g.lower, None) and s.state == "rest"
    s.open(1.0)
    assert s.position(1.0 + 0.5 / speed) == pytest.approx(g.lower + 0.5)
    assert s.command(5.0) == GripCommand(g.upper, None)
    s.close(5.0, 2.5)
    mid = s.command(5.0 + 0.2 / speed)
    assert mid.position_rad == pytest.approx(g.upper - 0.2) and mid.force_n == 2.5
    assert s.command(9.0) == GripCommand(g.lower, 2.5) and s.state == "grip"
    s.release(9.0)
    assert s.command(9.0 + 0.1 / speed).force_n == 2.5  # still limited while it opens
    assert s.command(12.0) == GripCommand(g.upper, None)
    s.rest(12.0)
    s.open(12.0 + 0.3 / speed)  # reversed mid-ramp: from where the command was
    assert s.position(12.0 + 0.3 / speed) == pytest.approx(g.upper - 0.3)


def test_grip_trait_is_validated_on_the_character() -> None:
    """grip_n defaults to 2.5 N and must be a number in [0.5, 5] N, named in the error."""
    arm = ArmModel.default()
    assert Character("a", arm).grip_n == DEFAULT_GRIP_N
    assert Character("a", arm, {"grip_n": 4}).grip_n == 4.0
    for bad in (0.4, 5.1, math.nan):
        with pytest.raises(ConfigError, match="grip_n"):
            Character("a", arm, {"grip_n": bad})
    with pytest.raises(ValueError, match="grip_n"):
        Character("a", arm, {"grip_n": "hard"})
    with pytest.raises(ConfigError, match=r"grip_n\.right"):
        HandshakeSettings(grip_n=(2.5, 7.0))


def test_grip_flag_is_checked_before_anything_runs(capsys: pytest.CaptureFixture[str]) -> None:
    """`hs-robot handshake --grip 2,9` exits 2 with one line naming --grip, the side and the
    range."""
    assert main(["handshake", "--grip", "2,9"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hs-robot: error: --grip: right: ") and "[0.5, 5]" in err


def test_handshake_grippers_follow_the_phases(tmp_path: Path) -> None:
    """On the mock: closed at rest, opened for the reach, closed with each character's force
    target at the grasp (both hands arrived, before the shake), held through the shake, opened
    when the return begins and closed again at neutral; never clamped; the force targets are
    in the recording and the report."""
    run = run_handshake(HandshakeSettings(grip_n=(2.0, 3.5)), record_path=tmp_path / "h.npz",
                        report_path=tmp_path / "h.json")
    assert run.outcome == "shook" and run.report["speed_clamps"] == 0
    rec = load_recording(tmp_path / "h.npz")
    g = ArmModel.default().description.gripper
    t = rec["t"]
    for side, force in (("left", 2.0), ("right", 3.5)):
        phase = rec[f"{side}/phase"].astype(str)
        cmd, target = rec[f"{side}/grip_cmd_rad"], rec[f"{side}/grip_force_target_n"]
        shake = np.char.startswith(phase, "S")
        retreat = np.char.startswith(phase, "R")
        assert cmd[0] == g.lower and math.isnan(target[0])
        assert cmd[np.flatnonzero(np.char.startswith(phase, "A"))[-1] - 25] == g.upper
        assert np.all(cmd[shake] == g.lower) and np.all(target[shake] == force)
        first_r = np.flatnonzero(retreat)[0]
        assert cmd[first_r + 15] == g.upper  # opened early in the return
        assert cmd[-1] == g.lower and math.isnan(target[-1])
        assert np.allclose(rec[f"{side}/grip_rad"][1:], cmd[:-1])  # the mock follows
        assert np.all(np.isnan(rec[f"{side}/grip_force_n"]))  # the mock measures no force
        # The grasp: the jaws start closing grasp seconds before the shake phase.
        closing = np.flatnonzero(target == force)[0]
        assert t[np.flatnonzero(shake)[0]] - t[closing] == pytest.approx(
            run.interaction.timing.grasp, abs=1.5 * DT)
    report = json.loads((tmp_path / "h.json").read_text())
    assert [c["grip_n"] for c in report["characters"]] == [2.0, 3.5]
    assert report["grip"]["arms"]["right"]["force_target_n"] == 3.5
    assert report["grip"]["force_n"]["median"] is None


def test_refused_handshake_opens_and_closes_the_initiators_hand() -> None:
    """Refused: the initiator's hand opens with the invitation and closes back to rest."""
    run = run_handshake(HandshakeSettings(refuse=True))
    assert run.outcome == "refused"
    cmd = run.recording["left/grip_cmd_rad"]
    g = ArmModel.default().description.gripper
    assert cmd.max() > g.lower + 0.5 and cmd[-1] == g.lower
    assert np.all(run.recording["right/grip_cmd_rad"] == g.lower)


def test_replay_plays_the_grippers_back(tmp_path: Path) -> None:
    """A recording's gripper commands replay through the same clamp: the mock's gripper ends
    where it ended in the run, and a recording without gripper series still replays."""
    run = run_handshake(HandshakeSettings(shakes=1), record_path=tmp_path / "h.npz")
    rec = load_recording(tmp_path / "h.npz")
    sent: list[float] = []

    class Watching(MockBackend):
        def write_grippers(self, commands: Mapping[str, GripCommand]) -> None:
            super().write_grippers(commands)
            sent.append(commands["left"].position_rad)

    from hs_robot.hal import registry

    registry.register_backend("watching-mock", f"{__name__}:_WatchingFactory")
    globals()["_WatchingFactory"] = Watching
    result = replay_recording(rec, "watching-mock")
    assert result.completed and result.speed_clamps == 0
    assert sent[-len(rec["t"]):] == pytest.approx(rec["left/grip_cmd_rad"].tolist())
    bare = {k: v for k, v in rec.items() if "/grip_" not in k}
    assert replay_recording(bare, "mock").completed
    assert run.outcome == "shook"


def test_bad_recorded_force_target_is_refused_before_the_backend(tmp_path: Path) -> None:
    """A recorded force target outside [0, 20] N is a ConfigError naming its series."""
    rec = dict(run_handshake(HandshakeSettings(shakes=1)).recording)
    target = rec["left/grip_force_target_n"].copy()
    target[10] = 50.0
    rec["left/grip_force_target_n"] = target
    with pytest.raises(ConfigError, match=r"left/grip_force_target_n.*frame 10"):
        replay_recording(rec, "mock")


def test_teleop_grip_reaches_the_followers_gripper() -> None:
    """A synthetic person's grip closure (0 open .. 1 closed) drives the follower's gripper:
    from the engage on its command is the closure mapped onto the jaw's range, reached at no
    more than the gripper's speed limit."""
    from hs_robot.teleop.run import TeleopSettings, run_teleop
    from hs_robot.teleop.source import LoopClock

    run = run_teleop(TeleopSettings(source="synthetic:human-shake", realtime=False,
                                    duration_s=5.0), clock=LoopClock(1.7e9))
    rec = run.recording
    assert rec is not None and run.outcome == "completed"
    grip = rec["operator/grip"]
    engaged = np.isfinite(grip) & np.isin(rec["operator/state"].astype(str),
                                          ["engaging", "following"])
    assert engaged.any() and grip[engaged].max() > 0.9  # the pattern closes its hand
    arm = ArmModel.default()
    jaw = GripRange.for_arm(arm)
    sent = rec["left/grip_cmd_rad"]
    first = np.flatnonzero(engaged)[0]
    assert np.all(np.isnan(sent[:first]))  # nothing before the operator engages
    # The jaw moves from where it was at no more than its speed limit (the HAL's clamp) ...
    steps = np.abs(np.diff(np.concatenate([[arm.description.gripper.lower], sent[first:]])))
    assert np.all(steps <= arm.description.gripper.max_speed / 100.0 + 1e-12)
    # ... and once there it is the operator's closure on the jaw's range.
    late = engaged & (np.arange(len(grip)) > first + 20)  # 1.2 rad at 8 rad/s: 15 frames
    assert sent[late] == pytest.approx([jaw.angle(c) for c in grip[late]], abs=1e-12)


def test_backend_grip_figures_refine_the_recorded_grip_section() -> None:
    """The backend's ``grip`` tables merge into the recording's key by key; other backend
    figures are added only where the report has no such key."""
    import numpy as np

    from hs_robot.handshake.grip import add_grip_and_backend_figures

    rec = {"left/phase": np.array(["S1", "S1"]), "right/phase": np.array(["S2", "S2"]),
           "left/grip_force_n": np.array([2.0, 3.0]), "right/grip_force_n": np.array([2.0, 3.0])}
    report: dict[str, object] = {"outcome": "shook"}
    add_grip_and_backend_figures(report, rec, ("left", "right"), {
        "grip": {"contact_fraction": 1.0, "force_n": {"p90": 9.0}},
        "outcome": "overwritten?", "realtime_factor": 40.0})
    grip = report["grip"]
    assert isinstance(grip, dict)
    assert grip["contact_fraction"] == 1.0 and grip["shake_frames"] == 2
    assert grip["force_n"]["median"] == 2.5 and grip["force_n"]["p90"] == 9.0
    assert report["outcome"] == "shook" and report["realtime_factor"] == 40.0
