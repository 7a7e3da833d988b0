"""Synchrony building blocks: the adaptive-frequency oscillator, its seeding from a shake's
first steady half cycle, the dominance coupling, the online lag estimators (a delay, and the
lag at the shake's frequency), the offline Hilbert phase analysis, the reaction element and the
approach reader. Signals are synthetic and sampled at 100 Hz; every check is about what is learned,
never about time taken."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from hs_robot.errors import ConfigError
from hs_robot.handshake.person.approach import ApproachConfig, ApproachReader
from hs_robot.handshake.person.reaction import Reaction, ReactionConfig
from hs_robot.sync import (
    AdaptiveOscillator,
    CouplingConfig,
    DominanceCoupling,
    LagEstimator,
    OscillatorConfig,
    analytic,
    dominant_hz,
    plv,
)
from hs_robot.sync.halfcycle import HalfCycle, HalfCycleConfig
from hs_robot.sync.lag import HarmonicLag, HarmonicLagConfig
from hs_robot.sync.oscillator import ASSIST_MISMATCH, fit_sinusoid, wrap
from hs_robot.teleop.patterns import HumanShake

DT = 0.01


def _person(hz: float, amp_mm: float, chirp: float = 0.0, noise_mm: float = 1.0
            ) -> tuple[HumanShake, np.ndarray, np.ndarray]:
    p = HumanShake(hz=hz, amp_mm=amp_mm, chirp=chirp, noise_mm=noise_mm, seed=3)
    t = np.arange(0.0, p.duration_s, DT)
    z = np.array([p(float(x)).position[2] for x in t])
    return p, t, z


def _phase_error_deg(p: HumanShake, t: float, phase: float) -> float:
    """The oscillator's phase (cosine convention) against the person's (sine of its cycles)."""
    truth = 2 * math.pi * p._cycles_at(t - p.segments["shake"][0]) - math.pi / 2
    return abs(math.degrees(wrap(phase - truth)))


@pytest.mark.parametrize(("hz", "amp_mm"), [(1.5, 40.0), (3.0, 20.0), (5.0, 12.0)])
def test_oscillator_locks_within_two_cycles_from_rest(hz: float, amp_mm: float) -> None:
    """Fed a person's shake from before it starts, the oscillator is within 20 degrees of the
    person's phase and 5 % of the frequency two cycles in, and stays there to the decay."""
    p, t, z = _person(hz, amp_mm)
    osc = AdaptiveOscillator(OscillatorConfig(initial_hz=3.0))
    s0, s1 = p.segments["shake"]
    k0 = round((s0 - 0.2) / DT)
    osc.reset(float(z[k0]))
    errors, freqs = [], []
    for k in range(k0 + 1, int(s1 / DT)):
        st = osc.update(float(z[k]), DT)
        if t[k] >= s0 + 2.0 / hz:
            errors.append(_phase_error_deg(p, float(t[k]), st.phase))
            freqs.append(st.mean_hz)
    assert max(errors) < 20.0
    assert abs(np.median(freqs) - hz) < 0.05 * hz


@pytest.mark.parametrize("hz", [1.5, 5.0])
def test_oscillator_started_mid_shake_far_from_its_prior_locks(hz: float) -> None:
    """Started in the middle of a shake at a frequency its prior is 2x (or 1/2x) away from,
    the oscillator seeded from the last 0.6 s is in phase within two cycles."""
    p, t, z = _person(hz, 12.0 if hz > 3 else 40.0)
    s0, s1 = p.segments["shake"]
    k0 = round((s0 + 1.5 / hz) / DT)
    osc = AdaptiveOscillator(OscillatorConfig(initial_hz=3.0))
    osc.start(z[k0 - 60:k0 + 1].tolist(), DT)
    errors = []
    for k in range(k0 + 1, int((s1 - 0.2) / DT)):
        st = osc.update(float(z[k]), DT)
        if t[k] >= t[k0] + 2.0 / hz:
            errors.append(_phase_error_deg(p, float(t[k]), st.phase))
    assert max(errors) < 25.0


def test_oscillator_tracks_a_frequency_change_mid_shake() -> None:
    """Through a +30 % change mid-shake the learned frequency ends at the new one (within
    5 %; the smoothed one follows a cycle later) and the phase error stays under 30 degrees."""
    p, t, z = _person(3.0, 20.0, chirp=0.3)
    s0, s1 = p.segments["shake"]
    osc = AdaptiveOscillator(OscillatorConfig(initial_hz=3.0))
    k0 = round((s0 - 0.2) / DT)
    osc.reset(float(z[k0]))
    errors = []
    last = []
    for k in range(k0 + 1, int((s1 - 0.15) / DT)):
        st = osc.update(float(z[k]), DT)
        if t[k] >= s0 + 2.0 / 3.0:
            errors.append(_phase_error_deg(p, float(t[k]), st.phase))
        if t[k] >= s1 - 0.4:
            last.append(st.frequency_hz)
    assert max(errors) < 30.0
    assert abs(np.mean(last) - p.final_hz) < 0.05 * p.final_hz


def test_oscillator_learns_amplitude_and_offset_and_predicts_ahead() -> None:
    """On a steady sinusoid it learns amplitude and centre, and its phase predicted 50 ms
    ahead matches the phase it has 50 ms later."""
    osc = AdaptiveOscillator(OscillatorConfig(initial_hz=2.0))
    w = 2 * math.pi * 2.5
    osc.reset(0.1)
    states = []
    for k in range(400):
        states.append(osc.update(0.1 + 0.02 * math.sin(w * k * DT), DT))
    st = states[300]
    assert st.amplitude == pytest.approx(0.02, rel=0.05)
    assert st.offset == pytest.approx(0.1, abs=1e-3)
    assert st.frequency_hz == pytest.approx(2.5, rel=0.02)
    assert abs(wrap(st.phase_at(0.05) - states[305].phase)) < math.radians(5)


def test_oscillator_free_runs_at_its_learned_frequency() -> None:
    """Without input the phase advances at the learned frequency; what was learned stays."""
    osc = AdaptiveOscillator()
    for k in range(300):
        osc.update(0.02 * math.cos(2 * math.pi * 2.0 * k * DT), DT)
    before = osc.state
    after = osc.free_run(0.1)
    assert abs(wrap(after.phase - before.phase - 2 * math.pi * before.frequency_hz * 0.1)) < 1e-9
    assert after.amplitude == before.amplitude and after.frequency_hz == before.frequency_hz


def test_oscillator_refuses_bad_input_and_bad_config() -> None:
    """A NaN sample or a period <= 0 is refused; a config value out of range names its field."""
    osc = AdaptiveOscillator()
    with pytest.raises(ValueError, match="non-finite"):
        osc.update(math.nan, DT)
    with pytest.raises(ValueError, match="dt"):
        osc.update(0.0, 0.0)
    with pytest.raises(ConfigError, match="initial_hz"):
        OscillatorConfig(initial_hz=12.0)
    with pytest.raises(ConfigError, match="coupling"):
        OscillatorConfig(coupling=0.0)


def test_sinusoid_fit_recovers_frequency_phase_amplitude_and_ignores_a_ramp() -> None:
    """The least-squares fit finds a noisy sinusoid's frequency, amplitude and phase at the
    newest sample; a pure ramp (a hand still reaching) leaves most variance unexplained."""
    rng = np.random.default_rng(0)
    t = np.arange(60) * DT
    v = 0.3 + 0.015 * np.cos(2 * math.pi * 3.7 * t + 0.4) + rng.normal(0, 5e-4, t.size)
    fit = fit_sinusoid(v.tolist(), DT, 0.5, 8.0)
    assert fit is not None
    assert fit.frequency_hz == pytest.approx(3.7, rel=0.03)
    assert fit.amplitude == pytest.approx(0.015, rel=0.1)
    assert abs(wrap(fit.phase - (2 * math.pi * 3.7 * t[-1] + 0.4))) < math.radians(10)
    ramp = fit_sinusoid((0.1 + 0.05 * t).tolist(), DT, 0.5, 8.0)
    assert ramp is None or ramp.residual > 0.2 or ramp.amplitude < 1e-3


def test_a_submissive_partner_follows_and_a_dominant_one_keeps_its_own() -> None:
    """Pull 0 locks onto the person's frequency in phase; pull 1 shakes at its own frequency
    and amplitude; in between the mean frequency moves monotonically from one to the other."""
    def mean_hz(pull: float) -> tuple[float, float, float]:
        c = DominanceCoupling(pull, own_hz=2.0, own_amplitude=0.03, config=CouplingConfig())
        c.reset(0.0, 3.0)
        phases, amp = [], 0.0
        for k in range(1, 801):
            s = c.update(DT, 2 * math.pi * 3.0 * k * DT, 3.0, 0.02)
            phases.append(s.phase)
            amp = s.amplitude
        rel = wrap(phases[-1] - 2 * math.pi * 3.0 * 800 * DT)
        return (phases[-1] - phases[399]) / (2 * math.pi * 400 * DT), rel, amp

    f0, rel0, a0 = mean_hz(0.0)
    f1, _, a1 = mean_hz(1.0)
    assert f0 == pytest.approx(3.0, abs=1e-3) and abs(rel0) < math.radians(1)
    assert a0 == pytest.approx(0.02) and a1 == pytest.approx(0.03)
    assert f1 == pytest.approx(2.0, abs=1e-3)
    sweep = [mean_hz(p)[0] for p in np.linspace(0.0, 1.0, 11)]
    assert all(b <= a + 1e-6 for a, b in itertools.pairwise(sweep))


def test_lag_estimator_measures_a_known_delay() -> None:
    """A hand that follows its targets 3.5 frames late is measured 35 ms late (within 2 ms);
    a hand at rest gives no new figure."""
    est = LagEstimator(DT)
    w = 2 * math.pi * 2.0
    for k in range(300):
        target = (0.2, 0.0, 0.1 + 0.02 * math.sin(w * k * DT))
        meas = (0.2, 0.0, 0.1 + 0.02 * math.sin(w * (k * DT - 0.035)))
        est.add(target, meas)
    assert est.lag_s == pytest.approx(0.035, abs=0.002) and est.figures > 0
    still = LagEstimator(DT)
    for _ in range(300):
        still.add((0.2, 0.0, 0.1), (0.2, 0.0, 0.1))
    assert still.figures == 0 and still.lag_s == 0.0


def test_hilbert_phase_frequency_and_plv() -> None:
    """The band-passed analytic signal of a sinusoid has its frequency; a constant lag gives
    PLV 1, an unrelated signal a PLV near 0."""
    t = np.arange(0, 6, DT)
    a = np.sin(2 * math.pi * 3.0 * t)
    b = np.sin(2 * math.pi * 3.0 * t - 0.5)
    assert dominant_hz(a, 100.0) == pytest.approx(3.0, abs=0.05)
    aa = analytic(a, 100.0, (1.5, 6.0), 0.5)
    ab = analytic(b, 100.0, (1.5, 6.0), 0.5)
    mid = slice(100, -100)
    assert np.median(aa.frequency_hz[mid]) == pytest.approx(3.0, abs=0.02)
    rel = (aa.phase - ab.phase)[mid]
    assert plv(rel) == pytest.approx(1.0, abs=1e-3)
    assert float(np.mean(rel)) == pytest.approx(0.5, abs=0.02)
    rng = np.random.default_rng(1)
    noise = analytic(rng.normal(size=t.size), 100.0, (1.5, 6.0))
    value = plv((aa.phase - noise.phase)[mid])
    assert value is not None and value < 0.3


def test_reaction_waits_its_dead_time_then_starts_smoothly() -> None:
    """Nothing moves before the dead time; then the output starts at zero speed and covers 95 %
    of a step in the rise time (critically damped, no overshoot)."""
    cfg = ReactionConfig(dead_time_s=0.25, rise_s=0.9)
    r = Reaction([0.0, 0.0, 0.0], cfg)
    goal = np.array([0.1, 0.0, 0.0])
    r.start(1.0)
    xs = []
    for k in range(1, 301):
        xs.append(r.update(1.0 + k * DT, goal, DT)[0])
    xs_a = np.array(xs)
    t = 1.0 + np.arange(1, 301) * DT
    assert np.all(xs_a[t <= 1.25] == 0.0)
    first = xs_a[t > 1.25][:3]
    # A quadratic start (zero speed): 0.14 mm of the 100 mm after one 10 ms frame, accelerating.
    assert first[0] < 2e-4 and first[1] - first[0] < first[2] - first[1]
    at_rise = xs_a[np.searchsorted(t, 1.25 + 0.9)]
    assert at_rise == pytest.approx(0.095, abs=0.002)
    assert xs_a.max() <= 0.1 + 1e-12


def test_approach_reader_takes_a_reach_and_not_a_shake_or_noise() -> None:
    """A hand reaching toward the partner inside the zone is an invitation; the same hand
    shaking vertically in place, or jittering by a millimetre, is not."""
    shoulder = [0.2, 0.0, 0.1]
    reach = ApproachReader(shoulder, ApproachConfig())
    got = False
    for k in range(100):
        s = min(k * DT / 0.9, 1.0)
        got |= reach.update(k * DT, [-0.05 + 0.08 * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5),
                                     0.0, 0.1])
    assert got
    shake = ApproachReader(shoulder)
    rng = np.random.default_rng(2)
    for k in range(300):
        z = 0.1 + 0.04 * math.sin(2 * math.pi * 3 * k * DT)
        assert not shake.update(k * DT, [0.0 + rng.normal(0, 1e-3), rng.normal(0, 1e-3), z])
    far = ApproachReader(shoulder, ApproachConfig(zone_m=0.1))
    assert not any(far.update(k * DT, [-0.3 + 0.2 * k * DT, 0.0, 0.1]) for k in range(20))


@pytest.mark.parametrize(("hz", "amp_mm"), [(1.5, 40.0), (3.0, 20.0), (5.0, 12.0)])
def test_half_cycle_reads_a_shake_from_its_first_steady_half_cycle(hz: float, amp_mm: float
                                                                  ) -> None:
    """Fed a person's hand from the grasp on (1 mm noise), the first estimate comes between one
    and 1.7 cycles into the shake (not from the still hand, nor from the first, growing stroke)
    with the frequency within 5 %, the phase within 15 degrees and the amplitude within 15 %."""
    p, t, z = _person(hz, amp_mm)
    s0, _ = p.segments["shake"]
    hc = HalfCycle(HalfCycleConfig(min_reversal=0.006))
    first = None
    for k in range(round((s0 - 0.3) / DT), len(t)):
        est = hc.add(float(t[k]), float(z[k]))
        if est is not None:
            first = (float(t[k]), est)
            break
    assert first is not None
    when, est = first
    assert 1.0 <= (when - s0) * hz <= 1.7
    assert est.half_cycles == 1
    assert est.frequency_hz == pytest.approx(hz, rel=0.05)
    assert _phase_error_deg(p, when, est.phase) < 15.0
    assert est.amplitude == pytest.approx(amp_mm * 1e-3, rel=0.15)


def test_half_cycle_gives_nothing_for_a_still_hand_or_a_reach() -> None:
    """A hand held still with 1 mm of noise, or reaching slowly forward and up, has no rhythm:
    no estimate; a bad setting names its field."""
    rng = np.random.default_rng(5)
    still, reach = HalfCycle(HalfCycleConfig(min_reversal=0.006)), HalfCycle()
    for k in range(500):
        assert still.add(k * DT, 0.1 + float(rng.normal(0.0, 1e-3))) is None
        s = min(k * DT / 0.9, 1.0)
        assert reach.add(k * DT, 0.1 + 0.1 * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)) is None
    with pytest.raises(ConfigError, match="steady_stroke"):
        HalfCycleConfig(steady_stroke=0.0)


def _lock_cycles(p: HumanShake, t: np.ndarray, z: np.ndarray, osc: AdaptiveOscillator,
                 seeded: bool) -> float:
    """Cycles from the shake's start until the oscillator is within 20 degrees of the person's
    phase and 10 % of the frequency for a whole cycle (inf: never)."""
    s0, s1 = p.segments["shake"]
    hc = HalfCycle(HalfCycleConfig(min_reversal=0.006))
    k0 = round((s0 - 0.1) / DT)
    osc.start([float(z[k0])], DT)
    ok = []
    for k in range(k0 + 1, round(s1 / DT)):
        osc.update(float(z[k]), DT)
        est = hc.add(float(t[k]), float(z[k]))
        if seeded and est is not None and est.half_cycles == 1 and \
                abs(osc.state.frequency_hz - est.frequency_hz) > ASSIST_MISMATCH * est.frequency_hz:
            osc.seed(est.frequency_hz, est.phase, est.amplitude, est.offset)
        st = osc.state
        ok.append((float(t[k]), t[k] > s0 and _phase_error_deg(p, float(t[k]), st.phase) < 20.0
                   and abs(st.mean_hz - p.hz) < 0.1 * p.hz))
    m = round(1.0 / (p.hz * DT))
    for i in range(len(ok) - m):
        if all(flag for _, flag in ok[i:i + m]):
            return (ok[i][0] - s0) * p.hz
    return math.inf


def test_a_seeded_oscillator_locks_faster_than_one_from_rest() -> None:
    """A person at 5 Hz and an oscillator that starts at 1.5 Hz: from rest it takes over three
    cycles to lock; seeded from the person's first steady half cycle it locks within 2.5,
    at least 0.75 of a cycle sooner, for every noise seed."""
    cfg = OscillatorConfig(initial_hz=1.5, smoothing_cycles=0.5, amplitude_rate=6.0)
    for seed in range(4):
        p = HumanShake(hz=5.0, amp_mm=12.0, noise_mm=1.0, seed=seed)
        t = np.arange(0.0, p.duration_s, DT)
        z = np.array([p(float(x)).position[2] for x in t])
        rest = _lock_cycles(p, t, z, AdaptiveOscillator(cfg), seeded=False)
        seeded = _lock_cycles(p, t, z, AdaptiveOscillator(cfg), seeded=True)
        assert seeded <= 2.5
        assert rest >= seeded + 0.75


def test_a_seed_sets_the_oscillator_s_state_and_a_bad_one_is_refused() -> None:
    """Seeded, the oscillator holds the seed's frequency (within its range), phase, amplitude
    and centre; a non-finite seed is refused."""
    osc = AdaptiveOscillator(OscillatorConfig(max_hz=8.0))
    osc.seed(4.0, 1.0, 0.01, 0.2)
    st = osc.state
    assert osc.started
    assert (st.frequency_hz, st.mean_hz, st.amplitude, st.offset) == (4.0, 4.0, 0.01, 0.2)
    assert st.phase == pytest.approx(1.0)
    osc.seed(30.0, 0.0, 0.01, 0.2)
    assert osc.state.frequency_hz == 8.0
    with pytest.raises(ValueError, match="finite"):
        osc.seed(math.nan, 0.0, 0.01, 0.2)


def _servo(targets: np.ndarray, wn: float, zeta: float) -> np.ndarray:
    """A second-order position servo following ``targets`` (one per frame), each frame's
    position as measured at the frame's start (before that frame's target acts)."""
    x, v, out = float(targets[0]), 0.0, []
    n = 20
    for u in targets:
        out.append(x)
        for _ in range(n):
            a = wn * wn * (float(u) - x) - 2.0 * zeta * wn * v
            v += a * DT / n
            x += v * DT / n
    return np.array(out)


def test_harmonic_lag_measures_a_servos_phase_lag_at_the_shake() -> None:
    """Targets shaking at 5 Hz on a slow drift, followed by a second-order servo: the lag at the
    shake is its phase lag there plus half a frame (each target held over its frame), within 3
    degrees, and its gain within 3 %, though the reference phase is off by a constant and 3 %
    in frequency; a hand that does not move gives no figure."""
    f, wn, zeta = 5.0, 2 * math.pi * 6.0, 0.6
    k = np.arange(400)
    tt = k * DT
    targets = 0.1 + 0.01 * np.sin(2 * math.pi * f * tt) + 0.02 * tt
    measured = _servo(targets, wn, zeta)
    est = HarmonicLag()
    for i in k:
        est.add(float(targets[i]), float(measured[i]), 2 * math.pi * 1.03 * f * tt[i] + 0.7)
    w = 2 * math.pi * f
    h = wn * wn / complex(wn * wn - w * w, 2 * zeta * wn * w)
    expected = -math.atan2(h.imag, h.real) + w * DT / 2  # the servo's, and the frame's hold
    assert est.lag_rad is not None and est.gain is not None
    assert math.degrees(est.lag_rad) == pytest.approx(math.degrees(expected), abs=3.0)
    assert est.gain == pytest.approx(abs(h), rel=0.03)
    assert est.lag_s(f) == pytest.approx(expected / w, abs=0.002)
    still = HarmonicLag()
    for i in k:
        still.add(0.1, 0.1, 2 * math.pi * f * tt[i])
    assert still.lag_rad is None and still.lag_s(f) is None
    with pytest.raises(ConfigError, match="cycles"):
        HarmonicLagConfig(cycles=0.1)
