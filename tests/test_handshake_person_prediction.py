"""The person's shake predicted over the input latency on the operator's side (issue 11 §5:
"with 60 ms input delay ... prediction, not just tracking"). The predictor on its own, fed a
delayed sinusoid with an injected clock, and synthetic people on the mock in simulated time
through the whole path. Behaviour with tolerances, never how long anything took."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from hs_robot.cli import main
from hs_robot.errors import ConfigError
from hs_robot.handshake.person.prediction import (
    PredictingSource,
    PredictionConfig,
    parse_predict,
)
from hs_robot.handshake.person.run import PersonRun, PersonSettings, run_person_handshake
from hs_robot.handshake.run import HandshakeSettings
from hs_robot.teleop.command import OperatorCommand, OperatorSource

DT = 0.01
HZ = 3.0
AMP_M = 0.02
DELAY_S = 0.06
DELAYED = f"operator:synthetic[hz={HZ:g},amp_mm=20,noise_mm=1,delay_ms={DELAY_S * 1e3:g},seed=3]"


class _Sine(OperatorSource):
    """A person shaking vertically, seen ``delay_s`` late and stamped with the capture time."""

    def __init__(self, delay_s: float = DELAY_S, hz: float = HZ, amp: float = AMP_M,
                 joints: bool = False) -> None:
        self.delay_s, self.hz, self.amp = delay_s, hz, amp
        self.kind = "joints" if joints else "pose"
        self.seq = 0

    def person_z(self, t: float) -> float:
        return 0.2 + self.amp * math.cos(2.0 * math.pi * self.hz * t)

    def poll(self, now: float) -> OperatorCommand | None:
        self.seq += 1
        t = now - self.delay_s
        if self.kind == "joints":
            return OperatorCommand(self.seq, t, True, joints=np.full(6, self.person_z(t)))
        return OperatorCommand(self.seq, t, True, position=(0.1, 0.0, self.person_z(t)))


def _drive(src: PredictingSource, t0: float, t1: float, **inform: float | bool
           ) -> Iterator[tuple[float, OperatorCommand]]:
    """Poll every frame from ``t0`` to ``t1`` with the circumstances given; each command as it
    comes (the predictor's state is that command's).

    The hands touch from 0.7 s on (the predictor has the input's last 0.6 s to start from, as
    in a handshake, where it sees the person's input from the start).
    """
    for k in range(round((t1 - t0) / DT)):
        now = t0 + k * DT
        state = {"contact": now >= 0.7, "wanted": now >= 0.7, "following": True, "lag_s": 0.0,
                 **inform}
        src.inform(contact=bool(state["contact"]), wanted=bool(state["wanted"]),
                   following=bool(state["following"]), lag_s=float(state["lag_s"]))
        cmd = src.poll(now)
        assert cmd is not None
        yield now, cmd


def test_a_locked_prediction_shows_the_person_now_not_the_delayed_input() -> None:
    """Fed a 60 ms late shake, the predicted command is within a few mm of where the person is
    now, where the delayed input is tens of mm off; the raw input is untouched."""
    inner = _Sine()
    src = PredictingSource(inner, (0.0, 0.0, 1.0), 1.0)
    frames = list(_drive(src, 0.0, 3.0))
    late = [(now, c) for now, c in frames if now >= 2.0]
    assert src.weight == pytest.approx(1.0)
    err_pred = max(abs(float(c.position[2]) - inner.person_z(now)) for now, c in late)
    err_raw = max(abs(inner.person_z(now - DELAY_S) - inner.person_z(now)) for now, _ in late)
    assert err_raw > 0.02
    assert err_pred < 0.2 * err_raw
    assert all(float(c.position[0]) == pytest.approx(0.1) for _, c in frames)


def test_the_prediction_never_moves_the_hand_beyond_its_bound() -> None:
    """Every command is the input moved vertically by at most the bound: a fraction of the
    learned amplitude and an absolute cap, at any horizon; a tight bound is enforced."""
    for cfg in (PredictionConfig(), PredictionConfig(max_offset_fraction=0.3),
                PredictionConfig(max_offset_m=0.005, max_horizon_s=0.5)):
        inner = _Sine(delay_s=0.15)
        src = PredictingSource(inner, (0.0, 0.0, 1.0), 1.0, cfg)
        worst = 0.0
        for _, c in _drive(src, 0.0, 3.0, lag_s=0.05):
            moved = float(c.position[2]) - inner.person_z(c.t)
            amp = src.oscillator.state.amplitude
            limit = min(cfg.max_offset_fraction * amp, cfg.max_offset_m)
            assert src.bound_m == pytest.approx(limit)
            assert abs(moved) <= limit + 1e-12
            assert abs(moved) <= 2.0 * amp + 1e-12
            worst = max(worst, abs(moved))
        assert worst > 0.0
        if cfg.max_offset_fraction < 1.0 or cfg.max_offset_m < 0.01:
            assert src.bounded > 0  # the bound acted


def test_the_prediction_blends_in_and_out_at_its_rate_and_stops_at_once_when_not_followed(
        ) -> None:
    """Once wanted, the horizon predicted over grows by at most max_rate per second; when the
    shake is no longer wanted (settled) it shrinks at that rate; stale or lost (the arm does not
    follow) it is zero at once, and commands pass as the person gave them."""
    cfg = PredictionConfig()
    inner = _Sine()
    src = PredictingSource(inner, (0.0, 0.0, 1.0), 1.0, cfg)
    list(_drive(src, 0.0, 0.8, wanted=False))
    assert src.predicted_s == 0.0
    grown = []
    for _ in range(10):
        list(_drive(src, 0.8 + 0.01 * len(grown), 0.81 + 0.01 * len(grown)))
        grown.append(src.predicted_s)
    assert all(b - a <= cfg.max_rate * DT + 1e-12 for a, b in zip([0.0, *grown], grown,
                                                                   strict=False))
    list(_drive(src, 0.9, 2.0))
    full = src.predicted_s
    assert full == pytest.approx(DELAY_S, abs=1e-9)
    list(_drive(src, 2.0, 2.05, wanted=False))  # settled: fades, not a step
    assert full - cfg.max_rate * 0.05 - 1e-9 <= src.predicted_s < full
    list(_drive(src, 2.05, 3.0, wanted=False))
    assert src.predicted_s == 0.0 and src.offset_m == 0.0
    list(_drive(src, 3.0, 5.0))
    assert src.weight == pytest.approx(1.0)
    stale = list(_drive(src, 5.0, 5.1, following=False))
    assert src.weight == 0.0
    assert all(float(c.position[2]) == inner.person_z(c.t) for _, c in stale)


def test_joint_commands_pass_unchanged() -> None:
    """A leader arm's joint commands are not predicted."""
    inner = _Sine(joints=True)
    src = PredictingSource(inner, (0.0, 0.0, 1.0), 1.0)
    for _, c in _drive(src, 0.0, 1.0):
        assert c.position is None and c.joints is not None
    assert src.predicted == 0


def test_settings_are_checked() -> None:
    """Out-of-range settings and a value other than on/off are refused, naming the field."""
    with pytest.raises(ConfigError, match="max_offset_fraction"):
        PredictionConfig(max_offset_fraction=2.5)
    with pytest.raises(ConfigError, match="max_rate"):
        PredictionConfig(max_rate=0.0)
    assert parse_predict("on") and not parse_predict("OFF")
    with pytest.raises(ConfigError, match="predict-person"):
        parse_predict("maybe")


@cache
def _run(person: str, predict: bool) -> PersonRun:
    scene = HandshakeSettings(rate_hz=100.0, controllers=("dls", "dls"))
    return run_person_handshake(PersonSettings(
        scene=scene, operator=person, prediction=replace(PredictionConfig(), enabled=predict)))


def test_with_prediction_a_delayed_person_is_shaken_with_in_phase() -> None:
    """On the mock, a person 60 ms late: without the prediction the hands shake tens of degrees
    behind the person; with it, within 30 deg of the person and much closer than without, the
    partner still in phase with the hand it holds."""
    off = _run(DELAYED, False).report
    on = _run(DELAYED, True).report
    vs_off = off["synchrony"]["versus"]["person"]["phase_rms_deg"]
    vs_on = on["synchrony"]["versus"]["person"]["phase_rms_deg"]
    assert on["outcome"] == off["outcome"] == "shook"
    assert vs_off > 45.0
    assert vs_on <= 30.0 and vs_on < vs_off - 20.0
    assert on["synchrony"]["versus"]["hand"]["phase_rms_deg"] <= 20.0
    p = on["operator"]["prediction"]
    assert p["active"] and p["full_weight_s"] > 0.5
    assert p["horizon_s_median"] == pytest.approx(DELAY_S + on["operator"]["follower_lag_ms"]
                                                  * 1e-3, abs=0.02)
    assert off["operator"]["prediction"] == {**off["operator"]["prediction"], "active": False,
                                             "why_inactive": "off"}


def test_in_a_run_the_offset_stays_within_its_bound() -> None:
    """Every recorded frame's offset is within the bound (at most twice the amplitude the
    person shakes with, at most max_offset_m), and zero before contact."""
    run = _run(DELAYED, True)
    off = np.asarray(run.recording["hil/predict_offset_m"], dtype=np.float64)
    cfg = PredictionConfig()
    assert np.all(np.abs(off) <= min(cfg.max_offset_fraction * AMP_M * 1.1, cfg.max_offset_m))
    assert np.abs(off).max() > 0.005
    phases = np.asarray(run.recording["left/phase"]).astype(str)
    before = np.flatnonzero(phases == "A1")[:5]
    assert np.all(off[before] == 0.0)


def test_a_lost_operator_ends_the_prediction() -> None:
    """The person's input stops mid-shake: from then on nothing is predicted (the arm holds),
    and the run ends in the partner's slow retreat as without the prediction."""
    person = DELAYED.replace("seed=3]", "seed=3,stall_at_s=3.2]")
    run = _run(person, True)
    r = run.report
    assert r["outcome"] == "operator_lost"
    t = np.asarray(run.recording["t"], dtype=np.float64)
    w = np.asarray(run.recording["hil/predict_weight"], dtype=np.float64)
    status = np.asarray(run.recording["hil/operator_status"]).astype(str)
    assert w[t < 3.0].max() > 0.9  # it was predicting when the input stopped
    assert np.all(w[status != "live"][5:] == 0.0)


def test_the_flag_turns_it_off_and_a_bad_value_is_refused(capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    """``--predict-person off`` runs without it (the summary says so); ``maybe`` is one line
    naming the flag, exit 2."""
    assert main(["handshake", "--left", DELAYED, "--predict-person", "maybe"]) == 2
    assert "--predict-person" in capsys.readouterr().err
    assert main(["handshake", "--left", DELAYED, "--predict-person", "off"]) == 0
    assert "prediction over the input latency: off" in capsys.readouterr().out


def test_the_confidence_rises_at_its_rate_and_shortens_the_horizon() -> None:
    """The confidence in the oscillator rises by at most its rate per second (without the limit
    it would step) and scales the horizon predicted over, never beyond the latency."""
    def run(rate: float) -> list[tuple[float, float, float]]:
        src = PredictingSource(_Sine(delay_s=0.1, hz=5.0), (0.0, 0.0, 1.0), 1.0,
                               PredictionConfig(confidence_rate=rate))
        return [(src.confidence_last, src.predicted_s, src.horizon_s)
                for _ in _drive(src, 0.0, 4.0, lag_s=0.0)]

    limited, free = run(PredictionConfig().confidence_rate), run(100.0)
    q = np.array([f[0] for f in limited])
    assert np.all(np.diff(q) <= PredictionConfig().confidence_rate * DT + 1e-12)
    assert q.max() == pytest.approx(1.0)
    assert np.diff([f[0] for f in free]).max() > 2.0 * PredictionConfig().confidence_rate * DT
    assert all(0.0 <= hq <= c * h + 1e-12 for c, hq, h in limited)
    assert limited[-1][1] == pytest.approx(0.1, abs=1e-6)  # trusted: the whole latency


class _Fading(_Sine):
    """A person shaking steadily, then fading out over one cycle from ``t_fade`` on."""

    def __init__(self, t_fade: float, **kw: float) -> None:
        super().__init__(**kw)
        self.t_fade = t_fade

    def amplitude(self, t: float) -> float:
        return self.amp * min(1.0, max(0.0, 1.0 - (t - self.t_fade) * self.hz))

    def person_z(self, t: float) -> float:
        return 0.2 + self.amplitude(t) * math.cos(2.0 * math.pi * self.hz * t)


def _fade_run(config: PredictionConfig) -> tuple[float, float]:
    """A 5 Hz person 100 ms late fades out at 3 s: the command's widest swing from the centre
    from then on, and its widest once the delayed input is still [m]."""
    inner = _Fading(3.0, delay_s=0.1, hz=5.0, amp=0.012)
    src = PredictingSource(inner, (0.0, 0.0, 1.0), 1.0, config)
    widest = still = 0.0
    for now, c in _drive(src, 0.0, 4.5):
        swing = abs(float(c.position[2]) - 0.2)
        if now >= 3.0:
            widest = max(widest, swing)
        if now >= 3.0 + 1.0 / inner.hz + inner.delay_s:
            still = max(still, swing)
    return widest, still


def test_as_the_person_s_shake_fades_the_prediction_fades_with_it() -> None:
    """Over half a period of latency (5 Hz, 100 ms) the prediction adds the learned shake's
    change, twice the shake if it were still there: as the person fades out, the command never
    swings wider than the person did and is still once the input is. An amplitude learned over
    half a cycle instead (the partner's rate) lags the fade, and the command swings wider than
    the person and goes on shaking after they stopped."""
    widest, still = _fade_run(PredictionConfig())
    assert widest <= 1.05 * 0.012
    assert still <= 5e-4
    slow = replace(PredictionConfig(), oscillator=replace(PredictionConfig().oscillator,
                                                          amplitude_rate=2.0))
    widest_slow, still_slow = _fade_run(slow)
    assert widest_slow > 1.1 * 0.012 and still_slow > 2e-3


class _Starts(OperatorSource):
    """A synthetic person (``HumanShake``) seen ``delay_s`` late, stamped with capture time."""

    kind = "pose"

    def __init__(self, hz: float, delay_s: float) -> None:
        from hs_robot.teleop.patterns import HumanShake

        self.person = HumanShake(hz=hz, amp_mm=12.0, noise_mm=1.0, seed=2)
        self.delay_s = delay_s
        self.seq = 0

    def person_z(self, t: float) -> float:
        return float(self.person(t).position[2])

    def poll(self, now: float) -> OperatorCommand | None:
        self.seq += 1
        t = now - self.delay_s
        return OperatorCommand(self.seq, t, True, position=(0.1, 0.0, self.person_z(t)))


def test_a_shake_far_from_the_oscillator_s_first_frequency_is_seeded_from_its_first_half_cycle(
        ) -> None:
    """A person who starts shaking at 5 Hz at the contact, with the oscillator starting at
    1.5 Hz: the person's first steady half cycle seeds it (once), and a cycle after that the
    command shows the person now within a fifth of how far the delayed input is off."""
    inner = _Starts(5.0, DELAY_S)
    cfg = replace(PredictionConfig(), oscillator=replace(PredictionConfig().oscillator,
                                                         initial_hz=1.5))
    src = PredictingSource(inner, (0.0, 0.0, 1.0), 1.0, cfg)
    s0, s1 = inner.person.segments["shake"]  # the person's time; seen DELAY_S later
    seeded_at = None
    errs_pred, errs_raw = [], []
    for k in range(round((s1 - 0.3) / DT)):
        now = k * DT
        touching = now >= s0
        src.inform(contact=touching, wanted=touching, following=True, lag_s=0.0)
        c = src.poll(now)
        assert c is not None
        if seeded_at is None and src.seeds:
            seeded_at = now
        if seeded_at is not None and now >= seeded_at + 1.0 / 5.0:
            errs_pred.append(float(c.position[2]) - inner.person_z(now))
            errs_raw.append(inner.person_z(now - DELAY_S) - inner.person_z(now))
    assert src.seeds == 1 and seeded_at is not None
    assert (seeded_at - DELAY_S - s0) * 5.0 < 1.7  # in the person's cycles
    rms = float(np.sqrt(np.mean(np.square(errs_pred))))
    assert rms < 0.2 * float(np.sqrt(np.mean(np.square(errs_raw))))


def test_the_prediction_leads_by_the_follower_s_lag_at_the_shake() -> None:
    """Told a follower lag of 10 ms by the cross-correlation but shown an arm whose hand comes
    40 ms after its targets at the shake, the prediction predicts over the input's age plus
    40 ms once it has seen a cycle of the shake, and over age plus 10 ms before."""
    inner = _Sine()
    src = PredictingSource(inner, (0.0, 0.0, 1.0), 1.0)
    targets: list[float] = []
    before = None
    for now, c in _drive(src, 0.0, 3.0, lag_s=0.01):
        targets.append(float(c.position[2]))
        if now < 0.7 + 0.5 / HZ:
            before = src.horizon_s
        lagged = targets[-5] if len(targets) >= 5 else targets[0]  # 4 frames late
        src.observe(targets[-1], lagged)
    assert before == pytest.approx(DELAY_S + 0.01, abs=1e-9)
    assert src.follower_lag_s == pytest.approx(0.04, abs=0.004)
    assert src.horizon_s == pytest.approx(DELAY_S + src.follower_lag_s, abs=1e-3)
