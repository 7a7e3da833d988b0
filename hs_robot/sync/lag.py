"""How late an arm's measured hand follows what was asked of it, measured online.

:class:`LagEstimator` keeps the last ``window_s`` of one arm's hand targets and measured hand
positions, one pair per frame, and every ``period_s`` finds the delay that maximises their
normalised cross-correlation (Pearson per overlap, pooled over the three axes) over whole frames
up to ``max_lag_s``, refined below a frame by a parabola through the peak and its neighbours. A
window in which the hand barely moves (less than ``min_motion_m`` standard deviation) or whose
peak correlation is below ``min_correlation`` gives no new figure; the estimate is the mean of
the figures so far, blended in with weight ``smoothing`` each time. This is the *loop* latency
the partner predicts over (its command to its own measured motion: one frame, the servos' lag,
the bus), and the operator's follower lag that adds to the input latency.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from hs_robot.config import check_float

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


__all__ = ["LagConfig", "LagEstimator"]
