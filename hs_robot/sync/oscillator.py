"""An adaptive-frequency oscillator that learns a rhythmic signal online.

It learns the phase, frequency, amplitude and offset of the person's vertical hand motion while
shaking.

The oscillator is the Hopf adaptive-frequency oscillator of Righetti, Buchli and Ijspeert
(*Dynamic Hebbian learning in adaptive frequency oscillators*, Physica D 216:269-281, 2006,
doi 10.1016/j.physd.2006.02.009)::

    x' = gamma (mu - r^2) x - omega y + eps F
    y' = gamma (mu - r^2) y + omega x
    omega' = -eps_w F y / r

with ``mu = 1``. It is fed, as in their pools of oscillators coupled through a negative mean
field (Buchli, Righetti and Ijspeert, Physica D 2008), with the error between the input and its
one-harmonic reconstruction, ``F = (p - offset - amplitude * x / r) / amplitude`` (clipped to
±2, so a large error — a start in a shake under way — cannot kick it), while the offset and the
amplitude are learned from the same error. At convergence the reconstruction is the input, the
error vanishes, and ``phase = atan2(y, x)`` is the input's phase:
``p(t) ~ offset + amplitude * cos(phase)``.

What makes it lock within about a cycle (issue 11 asks for two) over 1.5-5 Hz:

- the gains scale with the oscillator's own frequency (``eps = coupling * omega``, the
  amplitude and offset rates per cycle), so a lock takes the same number of cycles at every
  frequency;
- the frequency learns with its own gain ``eps_w = frequency_gain * eps^2`` rather than
  ``eps_w = eps``: linearised, the phase error obeys ``psi'' + (eps/2) psi' + (eps_w/2) psi = 0``,
  critically damped for ``eps_w = eps^2/8``; the default (``eps^2/4``, damping 0.71) settles
  within about a cycle where ``eps_w = eps`` would take several seconds (Righetti et al.'s later
  work controls that relaxation time explicitly too);
- an acquisition aid, as phase-locked loops have one: every half cycle a sinusoid (and a linear
  trend) is fitted by least squares to the last :data:`ASSIST_WINDOW_S` of input over a grid of
  frequencies (:func:`fit_sinusoid`) while the oscillator's own reconstruction explains the input
  poorly (error RMS above :data:`ASSIST_POOR` of the amplitude); when the fit explains at least
  80 % of the variance and its frequency is more than 20 % from the oscillator's, the oscillator
  is re-seeded from it. An
  oscillator started at twice (or half) the true frequency, or in the middle of a shake, would
  otherwise take many cycles or lock onto nothing; once locked the aid never acts.
  :meth:`AdaptiveOscillator.start` seeds it the same way from the samples before it starts.

The input between two samples is interpolated linearly across the sub-steps, so the state after
:meth:`AdaptiveOscillator.update` refers to the instant of the newest sample. While the learned
amplitude is below ``3 * amplitude_floor_m`` the frequency does not adapt (noise and a hand at
rest carry no frequency).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hs_robot.config import check_float, check_int

SOURCE = "oscillator"
_TWO_PI = 2.0 * math.pi
#: The normalised error is clipped to this.
ERROR_CLIP = 2.0
#: The acquisition aid fits the input's last this many seconds ...
ASSIST_WINDOW_S = 0.6
#: ... every this many of the oscillator's cycles ...
ASSIST_EVERY_CYCLES = 0.5
#: ... at frequencies it holds at least this many cycles of ...
FIT_MIN_CYCLES = 0.75
#: ... and acts when the fit leaves at most this fraction of the variance unexplained and its
#: frequency differs from the oscillator's by more than this fraction of it.
FIT_MAX_RESIDUAL = 0.2
ASSIST_MISMATCH = 0.2
#: The aid looks only while the oscillator's own reconstruction error (RMS over about a cycle)
#: exceeds this fraction of its amplitude: a locked oscillator tracking a frequency change is
#: left alone.
ASSIST_POOR = 0.35


@dataclass(frozen=True)
class OscillatorConfig:
    """Gains of the adaptive oscillator (see the module docstring).

    Attributes:
        initial_hz: the frequency before any input [Hz], inside [min_hz, max_hz].
        min_hz, max_hz: the range the frequency adapts in [Hz], 0 < min < max <= 20.
        coupling: ``eps / omega``, the input's pull on the phase, in (0, 10].
        frequency_gain: ``eps_w / eps^2``, how fast the frequency learns, in (0, 10].
        amplitude_rate: amplitude learning rate [1/cycle], in (0, 20].
        offset_rate: offset learning rate [1/cycle], in (0, 20].
        radius_gain: ``gamma / omega``, attraction to the unit circle, in (0, 50].
        amplitude_floor_m: the error is normalised by ``max(amplitude, floor)`` [m], in (0, 1].
        substeps: integration steps per update, in [1, 64].
        smoothing_cycles: the smoothed frequency (:attr:`OscillatorState.mean_hz`) follows the
            learned one with this time constant [cycles], in (0, 20]: the learned frequency
            rings while it adapts, and noise moves it.
        assist: the acquisition aid (module docstring) on or off.
    """

    initial_hz: float = 2.5
    min_hz: float = 0.5
    max_hz: float = 8.0
    coupling: float = 1.6
    frequency_gain: float = 0.25
    amplitude_rate: float = 2.0
    offset_rate: float = 1.0
    radius_gain: float = 5.0
    amplitude_floor_m: float = 0.002
    substeps: int = 4
    smoothing_cycles: float = 1.0
    assist: bool = True

    def __post_init__(self) -> None:
        check_float(self.min_hz, SOURCE, "min_hz", lo=0.0, hi=20.0, lo_open=True)
        check_float(self.max_hz, SOURCE, "max_hz", lo=self.min_hz, hi=20.0, lo_open=True)
        check_float(self.initial_hz, SOURCE, "initial_hz", lo=self.min_hz, hi=self.max_hz)
        check_float(self.coupling, SOURCE, "coupling", lo=0.0, hi=10.0, lo_open=True)
        check_float(self.frequency_gain, SOURCE, "frequency_gain", lo=0.0, hi=10.0,
                    lo_open=True)
        check_float(self.amplitude_rate, SOURCE, "amplitude_rate", lo=0.0, hi=20.0,
                    lo_open=True)
        check_float(self.offset_rate, SOURCE, "offset_rate", lo=0.0, hi=20.0, lo_open=True)
        check_float(self.radius_gain, SOURCE, "radius_gain", lo=0.0, hi=50.0, lo_open=True)
        check_float(self.amplitude_floor_m, SOURCE, "amplitude_floor_m", lo=0.0, hi=1.0,
                    lo_open=True)
        check_int(self.substeps, SOURCE, "substeps", lo=1, hi=64)
        check_float(self.smoothing_cycles, SOURCE, "smoothing_cycles", lo=0.0, hi=20.0,
                    lo_open=True)
        if not isinstance(self.assist, bool):
            from hs_robot.errors import ConfigError

            raise ConfigError(SOURCE, "assist", f"must be true or false, got {self.assist!r}")


class OscillatorState(NamedTuple):
    """What the oscillator has learned of its input, at the newest sample.

    Attributes:
        phase: the input's phase [rad], wrapped into (-pi, pi]:
            ``input ~ offset + amplitude * cos(phase)``.
        frequency_hz: its frequency [Hz] (the oscillator's omega).
        amplitude: its amplitude (half the stroke), in the input's unit.
        offset: its centre, in the input's unit.
        error: the last input minus the reconstruction, in the input's unit.
        mean_hz: the learned frequency smoothed over ``smoothing_cycles`` [Hz] (what to predict
            with and to follow).
    """

    phase: float
    frequency_hz: float
    amplitude: float
    offset: float
    error: float
    mean_hz: float

    def phase_at(self, horizon_s: float) -> float:
        """The phase ``horizon_s`` seconds ahead [rad].

        ``phase + omega * horizon`` with the smoothed frequency (unwrapped).
        """
        return self.phase + _TWO_PI * self.mean_hz * horizon_s


class Fit(NamedTuple):
    """A sinusoid fitted to samples (:func:`fit_sinusoid`).

    Attributes:
        frequency_hz: [Hz].
        offset: the centre at the newest sample (trend included), in the samples' unit.
        amplitude: in the samples' unit.
        phase: at the newest sample [rad], cosine convention.
        residual: the fraction of the samples' variance it leaves unexplained.
    """

    frequency_hz: float
    offset: float
    amplitude: float
    phase: float
    residual: float


def fit_sinusoid(values: Sequence[float], dt: float, min_hz: float, max_hz: float
                 ) -> Fit | None:
    """The least-squares ``offset + trend * t + a cos(omega t + phase)`` through ``values``.

    Over frequencies 2 % apart in [min_hz, max_hz], each with at least
    :data:`FIT_MIN_CYCLES` of its cycles in the samples. The trend keeps a hand still rising
    from its reach from passing for a slow shake.

    Args:
        values: the samples, oldest first.
        dt: their spacing [s].
        min_hz: the lowest frequency tried [Hz].
        max_hz: the highest frequency tried [Hz].

    Returns:
        The best fit, or None for fewer than 8 samples or samples that do not move.
    """
    v = np.asarray(values, dtype=np.float64)
    n = v.size
    if n < 8 or not (math.isfinite(dt) and dt > 0.0):
        return None
    total = float(((v - v.mean()) ** 2).sum())
    if total <= 0.0:
        return None
    t = (np.arange(n) - (n - 1)) * dt  # 0 at the newest sample
    freqs = np.exp(np.arange(math.log(min_hz), math.log(max_hz) + 1e-12, math.log(1.02)))
    freqs = freqs[freqs * (n - 1) * dt >= FIT_MIN_CYCLES]
    if freqs.size == 0:
        return None
    wt = _TWO_PI * freqs[:, None] * t[None, :]  # (F, n)
    basis = np.stack([np.ones_like(wt), np.broadcast_to(t, wt.shape), np.cos(wt), np.sin(wt)],
                     axis=2)  # (F, n, 4)
    gram = np.einsum("fni,fnj->fij", basis, basis)
    rhs = np.einsum("fni,n->fi", basis, v)
    try:
        coef = np.linalg.solve(gram, rhs[..., None])[..., 0]  # (F, 4)
    except np.linalg.LinAlgError:
        return None
    resid = ((np.einsum("fni,fi->fn", basis, coef) - v[None, :]) ** 2).sum(axis=1)
    k = int(np.argmin(resid))
    c0, _, a, b = (float(x) for x in coef[k])
    # a cos(wt) + b sin(wt) = A cos(wt - psi): the phase at t = 0 is -psi.
    return Fit(float(freqs[k]), c0, math.hypot(a, b), -math.atan2(b, a),
               float(resid[k]) / total)


class AdaptiveOscillator:
    """The Hopf adaptive-frequency oscillator of the module docstring, one input channel.

    Args:
        config: its gains.
    """

    def __init__(self, config: OscillatorConfig | None = None) -> None:
        self.config = config or OscillatorConfig()
        self._x = 1.0
        self._y = 0.0
        self._omega = _TWO_PI * self.config.initial_hz
        self._amplitude = 0.0
        self._offset = 0.0
        self._last: float | None = None
        self._error = 0.0
        self._mean_hz = self.config.initial_hz
        self._history: deque[float] = deque()
        self._dt = 0.0
        self._since_assist = 0.0  # cycles since the aid last looked
        self._err2 = 0.0  # the reconstruction error's mean square over about a cycle
        #: How many times the acquisition aid re-seeded the oscillator.
        self.reseeds = 0

    def reset(self, value: float, frequency_hz: float | None = None) -> None:
        """Start again from rest on ``value`` (the input's current value).

        No learned amplitude, at ``frequency_hz`` (default: the configured initial frequency).
        """
        cfg = self.config
        f = cfg.initial_hz if frequency_hz is None else frequency_hz
        self._x, self._y = 1.0, 0.0
        self._omega = _TWO_PI * min(max(f, cfg.min_hz), cfg.max_hz)
        self._amplitude = 0.0
        self._offset = float(value)
        self._last = float(value)
        self._error = 0.0
        self._mean_hz = self._omega / _TWO_PI
        self._history.clear()
        self._since_assist = 0.0
        self._err2 = 0.0

    def start(self, history: Sequence[float], dt: float,
              frequency_hz: float | None = None) -> None:
        """Start on the input's recent samples, as from a shake that may already be under way.

        The samples are oldest first, ``dt`` [s] apart.

        When a sinusoid fitted to them (:func:`fit_sinusoid`) explains at least 80 % of their
        variance with an amplitude above ``3 * amplitude_floor_m``, the oscillator starts from
        it (frequency, phase at the newest sample, amplitude, offset); otherwise from rest on
        the newest sample at ``frequency_hz`` (default: the configured initial one).
        """
        values = [float(v) for v in history]
        if not values:
            raise ValueError("oscillator: start needs at least one sample")
        if not all(math.isfinite(v) for v in values):
            raise ValueError("oscillator: non-finite sample in the history")
        self.reset(values[-1], frequency_hz)
        fit = self._fit(values, dt)
        if fit is not None:
            self._seed(fit)
        if math.isfinite(dt) and dt > 0.0:
            self._dt = dt
            self._history.extend(values[-self._history_length(dt):])

    def _fit(self, values: Sequence[float], dt: float) -> Fit | None:
        cfg = self.config
        fit = fit_sinusoid(values, dt, cfg.min_hz, cfg.max_hz)
        if fit is None or fit.residual > FIT_MAX_RESIDUAL or \
                fit.amplitude <= 3.0 * cfg.amplitude_floor_m:
            return None
        return fit

    def seed(self, frequency_hz: float, phase: float, amplitude: float, offset: float) -> None:
        """Start again from an estimate of the input (e.g. :mod:`hs_robot.sync.halfcycle`).

        Its frequency (clamped to the range), its phase at the newest sample, amplitude and
        centre; the history the acquisition aid fits is kept.

        Raises:
            ValueError: a non-finite value.
        """
        if not all(math.isfinite(v) for v in (frequency_hz, phase, amplitude, offset)):
            raise ValueError("oscillator: a seed must be finite")
        cfg = self.config
        f = min(max(frequency_hz, cfg.min_hz), cfg.max_hz)
        self._seed(Fit(f, offset, max(amplitude, 0.0), phase, 0.0))
        if self._last is None:
            self._last = offset + amplitude * math.cos(phase)
        self._since_assist = 0.0

    def _seed(self, fit: Fit) -> None:
        self._omega = _TWO_PI * fit.frequency_hz
        self._mean_hz = fit.frequency_hz
        self._x, self._y = math.cos(fit.phase), math.sin(fit.phase)
        self._amplitude = fit.amplitude
        self._offset = fit.offset

    @staticmethod
    def _history_length(dt: float) -> int:
        return max(8, round(ASSIST_WINDOW_S / dt) + 1)

    @property
    def started(self) -> bool:
        """True once it has seen an input (or was reset)."""
        return self._last is not None

    @property
    def error_rms(self) -> float:
        """The reconstruction error's RMS over about the last cycle, in the input's unit.

        Small against :attr:`OscillatorState.amplitude` when the oscillator explains its input
        (locked); the acquisition aid looks above :data:`ASSIST_POOR` of it.
        """
        return math.sqrt(self._err2)

    @property
    def state(self) -> OscillatorState:
        """The current estimate."""
        return OscillatorState(math.atan2(self._y, self._x), self._omega / _TWO_PI,
                               self._amplitude, self._offset, self._error, self._mean_hz)

    def update(self, value: float, dt: float) -> OscillatorState:
        """Take the input's newest sample ``value`` after ``dt`` seconds; return the estimate.

        Raises:
            ValueError: a non-finite sample or ``dt`` not > 0.
        """
        if not math.isfinite(value):
            raise ValueError(f"oscillator: non-finite input {value}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"oscillator: dt must be > 0 s, got {dt}")
        if self._last is None:
            self.reset(value)
        cfg = self.config
        n = cfg.substeps
        h = dt / n
        x, y, w, a1, a0 = self._x, self._y, self._omega, self._amplitude, self._offset
        prev = self._last if self._last is not None else value
        floor = cfg.amplitude_floor_m
        w_lo, w_hi = _TWO_PI * cfg.min_hz, _TWO_PI * cfg.max_hz
        e = 0.0
        for j in range(1, n + 1):
            p = prev + (value - prev) * j / n
            r = math.hypot(x, y) or 1.0
            c, s = x / r, y / r
            e = p - (a0 + a1 * c)
            en = max(-ERROR_CLIP, min(ERROR_CLIP, e / (a1 if a1 > floor else floor)))
            gate = min(1.0, a1 / (3.0 * floor))
            eps = cfg.coupling * w
            gamma = cfg.radius_gain * w
            radial = gamma * (1.0 - r * r)
            dx = radial * x - w * y + eps * en
            dy = radial * y + w * x
            dw = -cfg.frequency_gain * eps * eps * en * s * gate
            f = w / _TWO_PI
            a1 += h * cfg.amplitude_rate * f * 2.0 * e * c
            a0 += h * cfg.offset_rate * f * e
            x += h * dx
            y += h * dy
            w = min(max(w + h * dw, w_lo), w_hi)
            a1 = max(a1, 0.0)
        self._x, self._y, self._omega, self._amplitude, self._offset = x, y, w, a1, a0
        self._last = value
        self._error = e
        f = w / _TWO_PI
        self._mean_hz += min(1.0, dt * f / cfg.smoothing_cycles) * (f - self._mean_hz)
        self._err2 += min(1.0, dt * f) * (e * e - self._err2)
        if cfg.assist:
            self._assist(value, dt, f)
        return self.state

    def _assist(self, value: float, dt: float, f: float) -> None:
        """The acquisition aid (module docstring)."""
        if dt != self._dt:
            self._history.clear()
            self._dt = dt
        hist = self._history
        hist.append(value)
        while len(hist) > self._history_length(dt):
            hist.popleft()
        self._since_assist += dt * f
        if self._since_assist < ASSIST_EVERY_CYCLES or len(hist) < self._history_length(dt):
            return
        self._since_assist = 0.0
        if math.sqrt(self._err2) <= ASSIST_POOR * max(self._amplitude,
                                                      self.config.amplitude_floor_m):
            return  # the oscillator explains its input: nothing to acquire
        fit = self._fit(hist, dt)
        if fit is not None and abs(fit.frequency_hz - f) > ASSIST_MISMATCH * fit.frequency_hz:
            self._seed(fit)
            self.reseeds += 1

    def free_run(self, dt: float) -> OscillatorState:
        """Advance ``dt`` seconds without input (input lost).

        The phase goes on at the learned frequency; frequency, amplitude and offset are kept.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"oscillator: dt must be > 0 s, got {dt}")
        r = math.hypot(self._x, self._y) or 1.0
        a = math.atan2(self._y, self._x) + self._omega * dt
        self._x, self._y = r * math.cos(a), r * math.sin(a)
        return self.state


def wrap(angle: float) -> float:
    """``angle`` wrapped into (-pi, pi] [rad]."""
    out = math.remainder(angle, _TWO_PI)
    return math.pi if out == -math.pi else out


__all__ = ["AdaptiveOscillator", "Fit", "OscillatorConfig", "OscillatorState", "fit_sinusoid",
           "wrap"]
