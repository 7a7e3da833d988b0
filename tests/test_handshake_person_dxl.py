"""A person shakes hands with the robot on the emulated Dynamixel path: an emulated person moves
an emulated leader arm (``hs-robot emulate --motion human-shake``), the operator's follower and
the partner are emulated Dynamixel servos, everything through the real dynamixel-sdk on real
pseudo-terminals, on the wall clock.

The emulators run in this process with relaxed configs (generous SDK timeouts, 2 s Bus
Watchdogs) and the operator's watchdog is generous too, so a busy machine's hiccups are waited
out rather than taken for a lost operator. The synthetic person rests a few seconds first (the
leader's motion starts with the first read of it, before the follower has connected and
engaged). The checks are about behaviour with wide tolerances, never about how fast a frame was.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

from hs_robot.dynamixel.emulator import Emulator
from hs_robot.handshake.person.run import PersonSettings, run_person_handshake
from hs_robot.handshake.run import HandshakeSettings
from hs_robot.resources import firmware_config_dir
from hs_robot.teleop.engage import EngageConfig
from hs_robot.teleop.watchdog import WatchdogConfig

pytest.importorskip("dynamixel_sdk")

if TYPE_CHECKING:
    from dxl_fixtures import EmulatorFixture

LEADER = firmware_config_dir() / "koch_v1_1_leader.toml"
#: The emulated person: rests while the run connects and engages, reaches 60 mm, shakes.
PERSON = "human-shake[rest_s=5,reach_mm=60,hz=2.5,amp_mm=20,noise_mm=0.5,seed=1]"


@pytest.fixture
def emulated(dxl_emulator_factory: Callable[..., EmulatorFixture], tmp_path: Path
             ) -> Callable[..., tuple[PersonSettings, Emulator, Emulator]]:
    """Leader (with the person's hand on it) and follower emulators, and the settings of a
    handshake between the leader's operator (left) and the partner (right)."""

    def make(faults: str | None = None) -> tuple[PersonSettings, Emulator, Emulator]:
        leader = dxl_emulator_factory(config=LEADER, motion=PERSON, faults=faults)
        follower = dxl_emulator_factory()
        scene = HandshakeSettings(
            backend="dynamixel", controllers=("dls", "dls"), rate_hz=50.0,
            backend_options={"config": str(follower.config_path),
                             "ports_file": str(follower.ports_file)})
        settings = PersonSettings(
            scene=scene, operator="operator:leader", leader_config=str(leader.config_path),
            leader_ports_file=str(leader.ports_file), engage=EngageConfig(min_duration_s=0.5),
            watchdog=WatchdogConfig(hold_after_s=0.5, stop_after_s=2.0), duration_s=40.0)
        return settings, leader.emulator, follower.emulator

    return make


def test_a_person_on_an_emulated_leader_shakes_hands_with_the_partner(
        emulated: Any, tmp_path: Path) -> None:
    """The emulated person's reach invites, the partner accepts, locks onto the shake and
    lets go when the person opens the grip; every servo is off at the end."""
    settings, leader, follower = emulated()
    run = run_person_handshake(settings, report_path=tmp_path / "p.json",
                               record_path=tmp_path / "p.npz")
    r = run.report
    assert r["outcome"] == "shook", r["fault"]
    assert [p["state"] for p in r["phases"]["right"]] == ["N2", "A2", "S2", "R2", "N2"]
    s = r["synchrony"]
    assert s["locked"] and s["plv"] >= 0.8
    assert s["person_hz"] == pytest.approx(2.5, rel=0.1)
    assert abs(s["partner_hz"] - s["person_hz"]) < 0.15
    assert r["partner"]["release_cause"] in ("grip_opened", "withdrawal")
    assert r["realtime"] and "dynamixel" in r
    assert (tmp_path / "p.json").exists() and (tmp_path / "p.npz").exists()
    assert not any(srv.torque_enabled for _, srv in follower.servos())
    assert not any(srv.torque_enabled for _, srv in leader.servos())


def test_a_leader_going_silent_mid_shake_ends_safely(emulated: Any) -> None:
    """The leader's elbow stops answering during the shake: the operator is lost, the partner
    holds, then retreats slowly to neutral, and the run ends in the safe stop naming the
    servo."""
    settings, _leader, follower = emulated(faults="leader:3:silent@7.5")
    run = run_person_handshake(settings)
    r = run.report
    assert r["outcome"] == "operator_lost", r["fault"]
    assert "HardwareFaultError" in r["fault"] and "3" in r["fault"]
    pa = r["partner"]
    assert pa["t_lost_s"] is not None and pa["release_cause"] == "operator_lost"
    assert pa["t_neutral_s"] is not None
    assert pa["t_neutral_s"] - pa["t_lost_s"] >= 2.0  # held, then the slow retreat
    hand = run.recording["right/hand_m"]
    assert float(np.linalg.norm(hand[-1] - hand[0])) < 0.01
    assert not any(srv.torque_enabled for _, srv in follower.servos())
