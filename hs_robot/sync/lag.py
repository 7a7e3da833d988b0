"""How late an arm's measured hand follows what was asked of it, measured online.

:class:`LagEstimator` keeps the last ``window_s`` of one arm's hand targets and measured hand
positions, one pair per frame, and every ``period_s`` finds the delay that maximises their
normalised cross-correlation (Pearson per overlap, pooled over the three axes) over whole frames
up to ``max_lag_s``, refined below a frame by a parabola through the peak and its neighbours. A
window in which the hand barely moves (less than ``min_motion_m`` standard deviation) or whose
peak correlation is below ``min_correlation`` gives no new figure; the estimate is the mean of
the figures so far, blended in with weight ``smoothing`` each time. This is the *loop* latency
the partner predicts over (its command to its own measured motion: one frame, the servos' lag,
the bus).

A delay is one figure for every frequency; a position servo is not: it lags the more the
faster it is asked to move, and the hand's other motions (a reach, a settle) dominate the
cross-correlation. :class:`HarmonicLag` measures the lag *at the shake*: the first harmonics of
one axis of the targets and of the measured hand over the last ``cycles`` of a reference phase
(the shake's own, from an oscillator that follows it), their ratio the arm's response there, its
angle the phase lag and ``lag / omega`` the time it stands for. This is the operator arm's lag
the prediction on the operator's side leads its commands by.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from hs_robot.config import check_float, check_int

SOURCE = "lag estimator"


@dataclass(frozen=True)
class LagConfig:
    """How the lag is measured.

    Attributes:
        window_s: the stretch correlated [s], in (0, 10].
        max_lag_s: the longest lag searched [s], in (0, 1], shorter than the window.
        period_s: how often a new figure is computed [s], in (0, 10].
        min_motion_m: the hand must move at least this much (standard deviation) [m], >= 0.
        min_correlation: the peak correlation a figure needs, in [0, 1].
        smoothing: weight of a new figure, in (0, 1].
        initial_s: the estimate before any figure [s], in [0, 1].
    """

    window_s: float = 1.0
    max_lag_s: float = 0.25
    period_s: float = 0.2
    min_motion_m: float = 0.002
    min_correlation: float = 0.8
    smoothing: float = 0.3
    initial_s: float = 0.0

    def __post_init__(self) -> None:
        check_float(self.window_s, SOURCE, "window_s", lo=0.0, hi=10.0, lo_open=True)
        check_float(self.max_lag_s, SOURCE, "max_lag_s", lo=0.0, hi=min(1.0, self.window_s),
                    lo_open=True)
        check_float(self.period_s, SOURCE, "period_s", lo=0.0, hi=10.0, lo_open=True)
        check_float(self.min_motion_m, SOURCE, "min_motion_m", lo=0.0, hi=1.0)
        check_float(self.min_correlation, SOURCE, "min_correlation", lo=0.0, hi=1.0)
        check_float(self.smoothing, SOURCE, "smoothing", lo=0.0, hi=1.0, lo_open=True)
        check_float(self.initial_s, SOURCE, "initial_s", lo=0.0, hi=1.0)


class LagEstimator:
    """The delay of a measured hand behind its targets (see the module docstring).

    Args:
        dt: the frame period [s].
        config: window, search range, acceptance.
    """

    def __init__(self, dt: float, config: LagConfig | None = None) -> None:
        check_float(dt, SOURCE, "dt", lo=0.0, hi=1.0, lo_open=True)
        self.dt = dt
        self.config = config or LagConfig()
        n = max(4, round(self.config.window_s / dt))
        self._target: deque[tuple[float, float, float]] = deque(maxlen=n)
        self._measured: deque[tuple[float, float, float]] = deque(maxlen=n)
        self._max_lag = max(1, min(n // 2, round(self.config.max_lag_s / dt)))
        self._every = max(1, round(self.config.period_s / dt))
        self._since = 0
        self.lag_s = self.config.initial_s
        self.figures = 0

    def add(self, target: tuple[float, float, float], measured: tuple[float, float, float]
            ) -> float:
        """Record one frame and return the current estimate [s].

        Args:
            target: the hand target of this frame's command [m].
            measured: the hand measured at this frame's start [m].
        """
        self._target.append(target)
        self._measured.append(measured)
        self._since += 1
        if self._since >= self._every and len(self._target) == self._target.maxlen:
            self._since = 0
            lag = self._measure()
            if lag is not None:
                w = self.config.smoothing if self.figures else 1.0
                self.lag_s = (1.0 - w) * self.lag_s + w * lag
                self.figures += 1
        return self.lag_s

    def _measure(self) -> float | None:
        cmd = np.asarray(self._target, dtype=np.float64)  # (n, 3)
        meas = np.asarray(self._measured, dtype=np.float64)
        if float(np.sqrt(cmd.var(axis=0).sum())) < self.config.min_motion_m:
            return None
        scores = np.full(self._max_lag + 1, -np.inf)
        for lag in range(self._max_lag + 1):
            a = cmd[: len(cmd) - lag] if lag else cmd
            b = meas[lag:]
            a = a - a.mean(axis=0)
            b = b - b.mean(axis=0)
            den = math.sqrt(float((a * a).sum()) * float((b * b).sum()))
            if den > 0.0:
                scores[lag] = float((a * b).sum()) / den
        k = int(np.argmax(scores))
        if not scores[k] >= self.config.min_correlation:
            return None
        frac = 0.0
        if 0 < k < self._max_lag:
            lo, mid, hi = scores[k - 1], scores[k], scores[k + 1]
            den = lo - 2.0 * mid + hi
            if den < 0.0:
                frac = min(max(0.5 * (lo - hi) / den, -0.5), 0.5)
        return (k + frac) * self.dt


@dataclass(frozen=True)
class HarmonicLagConfig:
    """How the lag at the shake frequency is measured (:class:`HarmonicLag`).

    Attributes:
        cycles: the window, in cycles of the reference phase, in [0.5, 10].
        min_amplitude_m: the targets' and the hand's first harmonics must be at least this
            [m] (amplitude), >= 0.
        max_lead_rad: a lead up to this [rad] reads as a lead (noise about a small lag), a
            larger one as a lag beyond pi, in [0, pi].
        smoothing_cycles: the response is averaged with this time constant, in cycles of the
            reference, in [0, 20] (0: the window's own figure).
        max_samples: the window holds at most this many samples, in [8, 100000] (a reference
            that stops turning).
    """

    cycles: float = 1.0
    min_amplitude_m: float = 0.001
    max_lead_rad: float = 0.5 * math.pi
    smoothing_cycles: float = 1.0
    max_samples: int = 2000

    def __post_init__(self) -> None:
        check_float(self.cycles, SOURCE, "cycles", lo=0.5, hi=10.0)
        check_float(self.min_amplitude_m, SOURCE, "min_amplitude_m", lo=0.0, hi=1.0)
        check_float(self.max_lead_rad, SOURCE, "max_lead_rad", lo=0.0, hi=math.pi)
        check_float(self.smoothing_cycles, SOURCE, "smoothing_cycles", lo=0.0, hi=20.0)
        check_int(self.max_samples, SOURCE, "max_samples", lo=8, hi=100000)


class HarmonicLag:
    """The phase lag of a measured hand behind its targets at the shake's frequency.

    Each frame adds one target, one measured position (one axis) and the reference phase then.
    The first harmonics ``T = sum (x - mean x) exp(-i phase)`` of the targets and ``M`` of the
    measured positions over the last :attr:`HarmonicLagConfig.cycles` of the reference give the
    arm's response at that frequency, ``M / T``, averaged over
    :attr:`HarmonicLagConfig.smoothing_cycles`: :attr:`lag_rad` is its angle's negative (the
    measured behind the targets), :attr:`gain` its modulus. Both signals are demodulated with
    the same phase, so an error in the reference's phase cancels; its rate matters only to
    turn the angle into a time (:meth:`lag_s`).

    Args:
        config: window and acceptance.
    """

    def __init__(self, config: HarmonicLagConfig | None = None) -> None:
        self.config = config or HarmonicLagConfig()
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new shake)."""
        self._phase: deque[float] = deque()
        self._target: deque[float] = deque()
        self._measured: deque[float] = deque()
        self._unwrapped = 0.0
        self._last: float | None = None
        self._full = False
        self._response: complex | None = None  # the smoothed M / T
        #: The lag at the reference's frequency [rad] (None: no figure yet).
        self.lag_rad: float | None = None
        #: The measured first harmonic's amplitude over the target's (None: no figure).
        self.gain: float | None = None

    def add(self, target: float, measured: float, phase: float) -> float | None:
        """Record one frame; return the lag [rad] (None while there is none).

        Args:
            target: this frame's target along the axis [m].
            measured: the measured position at this frame's start [m].
            phase: the reference phase now [rad] (wrapped or not; it is unwrapped here).
        """
        if not (math.isfinite(target) and math.isfinite(measured) and math.isfinite(phase)):
            return self.lag_rad
        cfg = self.config
        step = 0.0
        if self._last is not None:
            step = math.remainder(phase - self._last, 2.0 * math.pi)
            self._unwrapped += step
        self._last = phase
        self._phase.append(self._unwrapped)
        self._target.append(target)
        self._measured.append(measured)
        span = 2.0 * math.pi * cfg.cycles
        while len(self._phase) > cfg.max_samples or \
                (len(self._phase) > 1 and self._phase[1] <= self._unwrapped - span):
            self._full = True  # the oldest sample falls out: the window spans its cycles
            self._phase.popleft()
            self._target.popleft()
            self._measured.popleft()
        r = self._measure() if self._full else None
        if r is None:
            return self.lag_rad
        sc = cfg.smoothing_cycles
        a = 1.0 if sc <= 0.0 or self._response is None else \
            min(1.0, max(step, 0.0) / (2.0 * math.pi * sc))
        z = r if self._response is None else self._response + a * (r - self._response)
        self._response = z
        lag = -math.atan2(z.imag, z.real)  # (-pi, pi]
        if lag < -cfg.max_lead_rad:
            lag += 2.0 * math.pi
        self.lag_rad = lag
        self.gain = abs(z)
        return self.lag_rad

    def _measure(self) -> complex | None:
        """The window's response ``M / T``, or None (too few samples, too little motion)."""
        n = len(self._phase)
        if n < 8:
            return None
        rot = np.exp(-1j * np.asarray(self._phase, dtype=np.float64))
        t = np.asarray(self._target, dtype=np.float64)
        m = np.asarray(self._measured, dtype=np.float64)
        ht = complex(np.sum((t - t.mean()) * rot)) * 2.0 / n
        hm = complex(np.sum((m - m.mean()) * rot)) * 2.0 / n
        floor = self.config.min_amplitude_m
        if abs(ht) < max(floor, 1e-12) or abs(hm) < floor:
            return None
        return hm / ht

    def lag_s(self, frequency_hz: float) -> float | None:
        """The lag as a time at ``frequency_hz`` [s]: ``lag_rad / omega`` (None: no figure)."""
        if self.lag_rad is None or not (math.isfinite(frequency_hz) and frequency_hz > 0):
            return None
        return self.lag_rad / (2.0 * math.pi * frequency_hz)


__all__ = ["HarmonicLag", "HarmonicLagConfig", "LagConfig", "LagEstimator"]
