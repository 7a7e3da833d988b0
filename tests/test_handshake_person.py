"""A person shakes hands with the robot (issue 11): synthetic people (``operator:synthetic``)
with the responsive partner on the mock, in simulated time, through the whole path
(teleoperation source, arbiter, partner, controllers, HAL). Checks are about behaviour with
tolerances — who invites, who answers, when the partner moves, whether it locks and follows a
frequency change, how it lets go — never about how long a frame took."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hs_robot.cli import main
from hs_robot.errors import ConfigError
from hs_robot.hal.mock import MockBackend
from hs_robot.handshake.person.operator import parse_operator
from hs_robot.handshake.person.partner import PartnerConfig, pull
from hs_robot.handshake.person.run import PersonRun, PersonSettings, run_person_handshake
from hs_robot.handshake.person.synchrony import KEYS
from hs_robot.handshake.run import HandshakeSettings
from hs_robot.sync.phase import analytic
from hs_robot.teleop.patterns import HumanShake


def _settings(person: str, **kw: Any) -> PersonSettings:
    scene_kw = {k: kw.pop(k) for k in ("dominance", "refuse", "backend", "shake_hz",
                                        "backend_options") if k in kw}
    scene = HandshakeSettings(rate_hz=100.0, controllers=("dls", "dls"), **scene_kw)
    return PersonSettings(scene=scene, operator=person, **kw)


@cache
def _run(person: str, sync_to: str = "hand", dominance: tuple[float, float] = (0.5, 0.5),
         refuse: bool = False) -> PersonRun:
    partner = replace(PartnerConfig(), sync_to=sync_to)
    return run_person_handshake(_settings(person, dominance=dominance, refuse=refuse,
                                          partner=partner))


STEADY = "operator:synthetic[hz=3,amp_mm=20,noise_mm=1,seed=1]"
CHIRP = "operator:synthetic[hz=2.5,amp_mm=25,chirp=0.3,noise_mm=1,seed=2]"


def _history(run: PersonRun, name: str) -> list[str]:
    return [p["state"] for p in run.report["phases"][name]]


def test_the_approach_is_an_invitation_the_partner_accepts() -> None:
    """The person's reach is read as an invitation; the partner accepts and both go through
    the initiator's and the invitee's phases to the end, the shake on one shared frame."""
    run = _run(STEADY)
    r = run.report
    assert r["outcome"] == "shook" and r["fault"] is None
    assert _history(run, "left") == ["N1", "D", "A1", "S1", "R1", "N1"]
    assert _history(run, "right") == ["N2", "A2", "S2", "R2", "N2"]
    s1 = next(p["t_start_s"] for p in r["phases"]["left"] if p["state"] == "S1")
    s2 = next(p["t_start_s"] for p in r["phases"]["right"] if p["state"] == "S2")
    assert s1 == s2
    # The invitation comes during the reach, not before it starts.
    person = HumanShake()
    assert person.segments["reach"][0] < r["partner"]["t_invite_s"] < person.segments["reach"][1]
    assert r["partner"]["release_cause"] == "grip_opened"


def test_a_partner_without_openness_refuses_and_stays_in_neutral() -> None:
    """``refuse`` (openness 0): the invitation is refused, the person's character returns to
    N1, and the partner's hand never leaves neutral."""
    run = _run(STEADY, refuse=True)
    r = run.report
    assert r["outcome"] == "refused" and r["fault"] is None
    assert _history(run, "left") == ["N1", "D", "N1"]
    assert _history(run, "right") == ["N2"]
    hand = run.recording["right/hand_m"]
    assert float(np.max(np.linalg.norm(hand - hand[0], axis=1))) < 1e-6
    assert r["synchrony"]["reaction_ms"] is None


def test_the_partner_reacts_after_a_human_delay_and_starts_smoothly() -> None:
    """The partner's hand does not move for its dead time after the invitation, starts
    within 200 ms after it, and its first speeds are small (a smooth onset)."""
    run = _run(STEADY)
    r = run.report
    dead_ms = PartnerConfig().reaction.dead_time_s * 1e3
    reaction = r["synchrony"]["reaction_ms"]
    assert dead_ms <= reaction <= dead_ms + 200.0
    rec = run.recording
    t = rec["t"]
    onset = r["partner"]["t_onset_s"]
    assert onset == pytest.approx(r["partner"]["t_invite_s"] + dead_ms * 1e-3)
    hand = rec["right/hand_m"]
    k = int(np.searchsorted(t, onset - 1e-9))
    speeds = np.linalg.norm(np.diff(hand[k - 3:k + 8], axis=0), axis=1) / 0.01
    assert np.all(speeds[:3] == 0.0)  # at rest until the dead time is over
    assert speeds[3] < 0.02 and np.all(np.diff(speeds[3:]) > 0)  # then from rest, accelerating


def test_the_partner_locks_onto_a_steady_shake() -> None:
    """At 3 Hz the partner is locked within 2 cycles, within 20 degrees RMS, PLV >= 0.9, its
    frequency the person's within 0.15 Hz, the hands within 10 mm of moving together."""
    s = _run(STEADY).report["synchrony"]
    assert set(KEYS) <= set(s)
    assert s["locked"] and s["lock_cycles"] <= 2.0
    assert s["phase_rms_deg"] <= 20.0 and s["plv"] >= 0.9
    assert s["freq_error_hz"] <= 0.15
    assert abs(s["partner_hz"] - s["person_hz"]) <= 0.05
    assert s["person_hz"] == pytest.approx(3.0, abs=0.1)
    assert s["separation_mm"]["mean"] <= 10.0


def test_the_partner_follows_a_frequency_change_mid_shake() -> None:
    """Through a +30 % change mid-shake the partner ends shaking at the person's new
    frequency (its own motion, measured over the last cycles of the main shake)."""
    run = _run(CHIRP)
    rec = run.recording
    person = HumanShake(hz=2.5, chirp=0.3)
    _s0, s1 = person.segments["shake"]
    z = rec["right/hand_m"][:, 2]
    a = analytic(z, 100.0, (1.2, 6.0), smooth_s=0.4)
    t = rec["t"]
    late = (t > s1 - 0.7) & (t < s1 - 0.3)
    assert float(np.median(a.frequency_hz[late])) == pytest.approx(person.final_hz, rel=0.08)
    s = run.report["synchrony"]
    assert s["locked"] and s["phase_rms_deg"] <= 20.0


def test_the_partner_settles_releases_and_retreats() -> None:
    """As the shake decays the partner settles; when the person opens the grip the partner's
    grip opens (and rests closed again on the way back) and it returns to neutral in about the
    human return time."""
    run = _run(STEADY)
    rec = run.recording
    modes = list(rec["hil/partner_mode"])
    assert "settled" in modes
    assert modes.index("settled") < modes.index("release") < modes.index("retreat")
    grip = rec["hil/grip"]
    release = np.asarray(modes) == "release"
    assert float(np.max(grip)) == pytest.approx(1.0) and float(grip[release][-1]) == 0.0
    assert float(grip[-1]) == pytest.approx(1.0)  # at rest
    pa = run.report["partner"]
    assert 0.7 <= pa["t_neutral_s"] - pa["t_release_s"] <= 1.3
    hand, home = rec["right/hand_m"][-1], rec["right/hand_m"][0]
    assert float(np.linalg.norm(hand - home)) < 0.005


def test_a_lost_operator_mid_shake_ends_safely(monkeypatch: pytest.MonkeyPatch) -> None:
    """The person's input stops mid-shake: the partner holds still for ``lost_hold_s``, then
    releases and retreats slowly to neutral; only then does the run end, in the safe stop,
    with the operator's fault and the outputs."""
    stops: list[int] = []
    orig = MockBackend.safe_stop

    def spy(self: MockBackend) -> None:
        stops.append(1)
        orig(self)

    monkeypatch.setattr(MockBackend, "safe_stop", spy)
    person = HumanShake(hz=3.0)
    stall = person.segments["shake"][0] + 0.6
    run = run_person_handshake(_settings(
        f"operator:synthetic[hz=3,amp_mm=20,noise_mm=1,stall_at_s={stall:g}]"))
    r = run.report
    cfg = PartnerConfig()
    assert r["outcome"] == "operator_lost" and "no fresh" in r["fault"]
    assert stops and r["safe_stop"] is not None
    lost = r["partner"]["t_lost_s"]
    assert lost == pytest.approx(stall + 0.5, abs=0.05)  # the watchdog's stop time
    assert r["partner"]["t_release_s"] == pytest.approx(lost + cfg.lost_hold_s, abs=0.02)
    rec = run.recording
    t = rec["t"]
    hold = (t > lost + 0.3) & (t < lost + cfg.lost_hold_s)  # the shake has faded: still
    hand = rec["right/hand_m"]
    assert float(np.ptp(hand[hold], axis=0).max()) < 0.003
    # The slow retreat takes lost_retreat_s and ends at neutral, before the run ends.
    assert r["partner"]["t_neutral_s"] == pytest.approx(
        lost + cfg.lost_hold_s + cfg.release_s + cfg.lost_retreat_s, abs=0.05)
    assert float(np.linalg.norm(hand[-1] - hand[0])) < 0.005
    assert _history(run, "right")[-1] == "N2"


def test_synchronising_with_the_person_predicts_over_an_input_delay() -> None:
    """With a 60 ms input delay and no prediction on the operator's side, a partner
    synchronising with the person is within 30 degrees of the person's own motion (its own
    prediction); one synchronising with the hand lags it."""
    from hs_robot.handshake.person.prediction import PredictionConfig

    person = "operator:synthetic[hz=3,amp_mm=20,noise_mm=1,delay_ms=60,seed=1]"
    off = PredictionConfig(enabled=False)
    runs = {sync: run_person_handshake(_settings(person, prediction=off, partner=replace(
        PartnerConfig(), sync_to=sync))) for sync in ("person", "hand")}
    ahead = runs["person"].report["synchrony"]
    behind = runs["hand"].report["synchrony"]
    assert ahead["reference"] == "person" and ahead["phase_rms_deg"] <= 30.0
    assert behind["versus"]["person"]["phase_rms_deg"] > 45.0
    assert behind["versus"]["person"]["lag_ms"] > 50.0


def test_dominance_sets_the_pull_on_frequency_and_contact() -> None:
    """A partner no more dominant than the person follows it; a fully dominant one keeps its
    own frequency and plan: its contact nearer the person."""
    assert pull(0.3, 0.5) == 0.0 and pull(0.75, 0.5) == pytest.approx(0.5)
    assert pull(1.0, 0.5) == 1.0 and pull(1.0, 1.0) == 0.0
    follow = _run(STEADY, dominance=(0.5, 0.5)).report
    lead = _run(STEADY, dominance=(0.5, 1.0)).report
    assert follow["synchrony"]["partner_hz"] == pytest.approx(3.0, abs=0.05)
    assert lead["synchrony"]["partner_hz"] == pytest.approx(2.0, abs=0.1)  # its own (--shake-hz)
    assert lead["contact_point_m"][0] < follow["contact_point_m"][0]  # toward the person (-x)


def test_partner_joint_speeds_stay_within_half_the_no_load_speed() -> None:
    """Near a person the partner's measured joint speeds never exceed 50 % of each servo's
    no-load speed, and the report says so per joint."""
    sp = _run(STEADY).report["partner"]["speeds"]
    assert sp["within_target"] and sp["max_fraction_of_no_load"] <= 0.5 + 1e-9
    assert set(sp["joints"]) == {"shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex",
                                 "wrist_roll"}
    assert sp["joints"]["shoulder_pan"]["no_load_rad_s"] == pytest.approx(6.39)


def test_operator_specs_are_checked_before_anything_runs() -> None:
    """Operator specs name the flag and the valid choices or range."""
    assert parse_operator("operator:leader").kind == "leader"
    spec = parse_operator("operator:synthetic[hz=2,stall_at_s=3]")
    assert spec.pattern == "human-shake[hz=2]" and spec.stall_at_s == 3.0
    with pytest.raises(ConfigError, match=r"--left: value: unknown operator"):
        parse_operator("operator:joystick")
    with pytest.raises(ConfigError, match=r"--right: hz: must be finite and in \[0.5, 8\]"):
        parse_operator("operator:synthetic[hz=20]", "--right")
    with pytest.raises(ConfigError, match="unknown parameter of operator:synthetic"):
        parse_operator("operator:synthetic[speed=2]")
    with pytest.raises(ConfigError, match="takes no parameters"):
        parse_operator("operator:pose[x=1]")


def test_handshake_command_with_a_synthetic_person(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """``hs-robot handshake --right operator:synthetic[...]`` runs with the person on the right
    and writes a report with its synchrony section; bad combinations exit 2 naming the flag."""
    report = tmp_path / "p.json"
    code = main(["handshake", "--right", "operator:synthetic[hz=2,amp_mm=25,noise_mm=1]",
                 "--report", str(report)])
    out = capsys.readouterr().out
    assert code == 0 and "synchrony (vs the hand)" in out
    r = json.loads(report.read_text())
    assert r["schema"] == "hs_robot.handshake-person/1" and r["outcome"] == "shook"
    assert r["operator"]["side"] == "right" and r["rate_hz"] == 100.0
    assert math.isclose(r["synchrony"]["person_hz"], 2.0, abs_tol=0.1)
    assert main(["handshake", "--left", "operator:pose", "--right", "operator:pose"]) == 2
    assert "one side may be an operator" in capsys.readouterr().err
    assert main(["handshake", "--left", "robot"]) == 2
    assert "--left" in capsys.readouterr().err
    assert main(["handshake", "--left", "operator:synthetic", "--sync-to", "both"]) == 2
    assert "--sync-to: value: must be one of ['hand', 'person']" in capsys.readouterr().err
    assert main(["handshake", "--left", "operator:synthetic[hz=9]"]) == 2
    assert "--left: hz" in capsys.readouterr().err
