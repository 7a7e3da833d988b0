"""A whole handshake on the mock backend: phases, synchronization, outputs, faults."""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hs_robot.controllers import Controller, StepResult, make_controller
from hs_robot.hal import Hal
from hs_robot.hal.mock import MockBackend
from hs_robot.handshake import (
    Character,
    HandshakeInteraction,
    HandshakeSettings,
    HandshakeTiming,
    facing_pair,
    run_handshake,
)
from hs_robot.loop import FrameRunner, InteractionSource
from hs_robot.recording import Recorder, load_recording

REPORT_KEYS = {
    "schema", "outcome", "backend", "controllers", "characters", "phases", "contact_point_m",
    "elbow_distance_mm", "shake_distance_mm", "angles_deg", "shake_errors_mm", "shake_ratio",
    "design_shake_ratio", "design_angles_deg", "elbow_distance_measured_mm",
    "shake_distance_measured_mm", "contact_height_shift_mm",
    "controller_step_us", "frame_us", "limit_violations", "frames", "fault",
}
CONTROLLERS = ("jt", "ccd", "fuzzy", "dls")


@pytest.fixture(scope="module")
def default_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Path]:
    out = tmp_path_factory.mktemp("run")
    run = run_handshake(HandshakeSettings(), report_path=out / "r.json",
                        record_path=out / "r.npz", plot_path=out / "r.png")
    return run, out


def states(report: dict[str, Any], name: str) -> list[str]:
    return [p["state"] for p in report["phases"][name]]


def test_phase_order(default_run: tuple[Any, Path]) -> None:
    """The initiator goes N1 D A1 S1 R1 N1, the other N2 A2 S2 R2 N2."""
    run, _ = default_run
    assert run.outcome == "shook"
    assert states(run.report, "left") == ["N1", "D", "A1", "S1", "R1", "N1"]
    assert states(run.report, "right") == ["N2", "A2", "S2", "R2", "N2"]


def test_shake_starts_on_the_same_frame_once_both_arrived(default_run: tuple[Any, Path]
                                                          ) -> None:
    """Both enter S on one frame, and only when both hands have reached their grip targets."""
    run, _ = default_run
    t_s = {n: next(p["t_start_s"] for p in run.report["phases"][n] if p["state"][0] == "S")
           for n in ("left", "right")}
    assert t_s["left"] == t_s["right"]
    rec = run.recording
    k = int(np.flatnonzero(rec["left/phase"] == "S1")[0])
    assert rec["right/phase"][k] == "S2" and rec["right/phase"][k - 1] == "A2"
    for n in ("left", "right"):
        err = np.linalg.norm(rec[f"{n}/hand_m"][k] - rec[f"{n}/target_m"][k - 1])
        assert err < 0.01
    # the responder arrived first and waited: its approach lasted longer than the initiator's
    t_a = {n: next(p["t_start_s"] for p in run.report["phases"][n] if p["state"][0] == "A")
           for n in ("left", "right")}
    assert t_a["right"] < t_a["left"]


def test_both_hands_follow_one_shared_path(default_run: tuple[Any, Path]) -> None:
    """During the shake both targets are the shared path plus a constant palm offset."""
    run, _ = default_run
    rec = run.recording
    idx = np.flatnonzero(rec["left/phase"] == "S1")
    diff = rec["left/target_m"][idx] - rec["right/target_m"][idx]
    np.testing.assert_allclose(diff, np.broadcast_to(diff[0], diff.shape), atol=1e-12)
    thickness = run.interaction.characters["left"].arm.palm_thickness
    assert np.linalg.norm(diff[0]) == pytest.approx(thickness)


def test_shake_distance_and_angles(default_run: tuple[Any, Path]) -> None:
    """Shake distance is 35 % of the elbow distance; SE ~ 90 deg, EF ~ 0 deg as measured."""
    r = default_run[0].report
    assert r["shake_distance_mm"] == pytest.approx(0.35 * r["elbow_distance_mm"], rel=1e-3)
    assert r["angles_deg"]["SE"] == pytest.approx(90.0, abs=3.0)
    assert r["angles_deg"]["EF"] == pytest.approx(0.0, abs=3.0)
    assert r["shake_distance_measured_mm"] == pytest.approx(r["shake_distance_mm"], rel=0.1)


def test_outputs_have_every_key(default_run: tuple[Any, Path]) -> None:
    """The report JSON and the .npz recording contain every documented key."""
    _, out = default_run
    report = json.loads((out / "r.json").read_text())
    assert set(report) >= REPORT_KEYS
    assert report["schema"] == "hs_robot.handshake/1"
    assert set(report["shake_errors_mm"]) == {"complete", "hand1", "hand2"}
    assert set(report["angles_deg"]) == {"EF", "SF", "SE"}
    assert {c["name"] for c in report["characters"]} == {"left", "right"}
    rec = load_recording(out / "r.npz")
    f = len(rec["t"])
    assert f == report["frames"]
    for arm in ("left", "right"):
        for key, shape in (("q_cmd", (f, 5)), ("q_meas", (f, 5)), ("hand_m", (f, 3)),
                           ("elbow_m", (f, 3)), ("target_m", (f, 3)), ("phase", (f,))):
            assert rec[f"{arm}/{key}"].shape == shape, key
    assert list(rec["joint_names"]) == ["shoulder_pan", "shoulder_lift", "elbow_flex",
                                        "wrist_flex", "wrist_roll"]
    assert (out / "r.png").stat().st_size > 10_000


def test_refusal_returns_without_contact(tmp_path: Path) -> None:
    """On refusal the initiator goes back from D to neutral and the hands never meet."""
    run = run_handshake(HandshakeSettings(refuse=True), report_path=tmp_path / "r.json")
    r = run.report
    assert r["outcome"] == "refused"
    assert states(r, "left") == ["N1", "D", "N1"]
    assert states(r, "right") == ["N2"]
    gap = np.linalg.norm(run.recording["left/hand_m"] - run.recording["right/hand_m"], axis=1)
    assert gap.min() > 3 * run.interaction.characters["left"].arm.palm_thickness
    assert r["shake_errors_mm"]["complete"]["mean"] is None
    home = run.interaction.characters["left"].arm.neutral_hand()
    assert np.linalg.norm(run.recording["left/hand_m"][-1] - home) < 0.005


@pytest.mark.parametrize("pair", list(itertools.product(CONTROLLERS, repeat=2)))
def test_every_controller_pair_completes(pair: tuple[str, str]) -> None:
    """Any controller on either arm shakes hands with no joint-limit violation."""
    run = run_handshake(HandshakeSettings(controllers=pair, shakes=1))
    assert run.outcome == "shook", run.report["fault"]
    assert run.report["limit_violations"] == 0
    assert run.report["shake_errors_mm"]["complete"]["mean"] < 10.0


@pytest.mark.parametrize(
    "settings",
    [
        HandshakeSettings(scale=(0.8, 1.2), shakes=1),
        HandshakeSettings(separation=0.46, dominance=(0.8, 0.2), shakes=1),
        HandshakeSettings(mountings=(((-0.2, 0.05, 0.0), -0.2), ((0.18, -0.04, 0.02), 3.0)),
                          shakes=1),
    ],
    ids=["scaled", "dominant-apart", "shifted-yawed"],
)
def test_geometry_holds_on_scaled_and_shifted_scenes(settings: HandshakeSettings) -> None:
    """Shake = 35 % of the elbow distance and SE = 90 deg hold for other scenes too, as planned
    and as measured the paper's way (lowest and highest grip, the elbow line at the lowest
    frame): ratio 0.35 +- 0.01, SE 90 +- 1 deg, SF = SE + EF within 1 deg."""
    r = run_handshake(settings).report
    assert r["outcome"] == "shook"
    assert r["shake_distance_mm"] == pytest.approx(0.35 * r["elbow_distance_mm"], rel=1e-3)
    assert r["design_shake_ratio"] == pytest.approx(0.35, rel=1e-3)
    assert r["design_angles_deg"]["SE"] == pytest.approx(90.0, abs=0.05)
    a = r["angles_deg"]
    assert r["shake_ratio"] == pytest.approx(0.35, abs=0.01)
    assert a["SE"] == pytest.approx(90.0, abs=1.0)
    assert a["SF"] == pytest.approx(a["SE"] + a["EF"], abs=1.0)


def test_fault_safe_stops_and_still_writes_outputs(tmp_path: Path) -> None:
    """A hardware fault mid-run ends in outcome aborted with the fault named, and the
    recording and report are still written."""
    run = run_handshake(HandshakeSettings(backend_options={"fault_at": 1.0}),
                        report_path=tmp_path / "r.json", record_path=tmp_path / "r.npz")
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["outcome"] == "aborted" and "injected fault" in r["fault"]
    assert set(r) >= REPORT_KEYS
    rec = load_recording(tmp_path / "r.npz")
    assert 50 <= len(rec["t"]) <= 61
    assert run.result.fault is not None
    assert r["frames"] == len(rec["t"])  # the frames run before the fault are counted


class _Interrupting(Controller):
    """Raises KeyboardInterrupt on its 30th step, like a Ctrl-C arriving mid-run."""

    name = "interrupting"

    def __init__(self, arm: Any) -> None:
        super().__init__(arm)
        self.inner = make_controller("jt", arm)
        self.calls = 0

    def solve(self, q: Any, target: Any, dt: float) -> StepResult:
        self.calls += 1
        if self.calls == 30:
            raise KeyboardInterrupt
        return self.inner.solve(q, target, dt)


def test_ctrl_c_brings_arms_to_safe_state() -> None:
    """Ctrl-C in the loop: torque off on the mock, the frames so far kept, fault named."""
    left, right = facing_pair()
    arms = {"left": left.arm, "right": right.arm}
    backend = MockBackend(arms)
    backend.connect()
    recorder = Recorder(arms)
    source = InteractionSource(
        HandshakeInteraction(left, right),
        {"left": _Interrupting(left.arm), "right": make_controller("jt", right.arm)})
    res = FrameRunner(Hal(backend, 1 / 60), recorder=recorder).run(source)
    assert res.fault == "interrupted (Ctrl-C)" and not res.completed
    assert backend.safe_stops == 1 and not backend.torque
    assert len(recorder) == 29 and res.frames == 29


def test_character_change_between_phases_is_picked_up() -> None:
    """A dominance change after the dummy phase began moves the planned contact point."""
    left, right = facing_pair()

    class Changing(HandshakeInteraction):
        def update(self, t: float, q: Any) -> Any:
            if 0.3 <= t < 0.3 + 1 / 60:
                self.replace_character(Character(left.name, left.arm, {"dominance": 1.0}))
            return super().update(t, q)

    inter = Changing(left, right, HandshakeTiming(shakes=1))
    arms = {"left": left.arm, "right": right.arm}
    backend = MockBackend(arms)
    backend.connect()
    ctls = {n: make_controller("jt", a) for n, a in arms.items()}
    assert FrameRunner(Hal(backend, 1 / 60)).run(InteractionSource(inter, ctls)).completed
    assert inter.plan is not None and inter.plan.weight > 0.55
    assert inter.plan.contact[0] > 0.02  # shifted toward the less dominant right character


def test_tagged_frames_are_the_frames_the_metrics_measure(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """One shake-frame definition: the frames the interaction tags for the backend are exactly
    the recording's shake frames the metrics (and a replay) use."""
    from hs_robot.hal import SHAKE_TAG
    from hs_robot.handshake import shake_frames

    tags: list[frozenset[str]] = []
    monkeypatch.setattr(MockBackend, "on_frame",
                        lambda self, t, frame_tags: tags.append(frame_tags))
    run = run_handshake(HandshakeSettings(shakes=1))
    tagged = [k for k, tg in enumerate(tags) if SHAKE_TAG in tg]
    assert tagged and tagged == shake_frames(run.recording, "left", "right").tolist()
