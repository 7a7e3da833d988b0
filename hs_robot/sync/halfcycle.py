"""A rhythm read from its turning points: frequency, phase and amplitude after half a cycle.

An adaptive-frequency oscillator (:mod:`hs_robot.sync.oscillator`) started away from its
input's frequency locks the phase within about half a cycle but learns the frequency over one
or two more, and while the frequency is still off its phase slips again: on a shake of six
cycles that is a third of it. A hand that shakes turns at the top and at the bottom of each
stroke, and the time between two turns is half its period. :class:`HalfCycle` finds those
turns in the input as it arrives (a turn counts once the input has come back from it by
:attr:`HalfCycleConfig.reversal_fraction` of the stroke so far, at least
:attr:`HalfCycleConfig.min_reversal`), times each by the vertex of a parabola through the
samples around it, and from the last two — when the strokes into and out of the older one are
alike (:attr:`HalfCycleConfig.steady_stroke`): not the start of the first stroke from rest, nor
the top of that first, growing stroke — gives an :class:`Estimate`: the frequency (half over
their distance in time), the amplitude and centre (half their difference and their mean), and
the phase now (0 at a top, pi at a bottom, advanced at that frequency since): what an
oscillator can be seeded with (:meth:`~hs_robot.sync.oscillator.AdaptiveOscillator.seed`)
after the first steady half cycle of a shake, about one and a quarter cycles into it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hs_robot.config import check_float

SOURCE = "half cycle"
_TWO_PI = 2.0 * math.pi
#: Samples each side of a turn that its parabola is fitted through.
_VERTEX_HALF_WIDTH = 2


@dataclass(frozen=True)
class HalfCycleConfig:
    """How turns are found (see the module docstring).

    Attributes:
        min_hz, max_hz: half cycles outside this range of frequencies are no estimate [Hz],
            0 < min < max <= 20.
        reversal_fraction: a turn counts once the input came back from it by this fraction of
            the stroke so far (the largest distance between two turns), in (0, 0.95].
        min_reversal: ... and by at least this, in the input's unit (above its noise), > 0.
        steady_stroke: a half cycle gives an estimate when the strokes into and out of its
            first turn are alike: the smaller at least this fraction of the larger, in
            (0, 1].
    """

    min_hz: float = 0.5
    max_hz: float = 8.0
    reversal_fraction: float = 0.3
    min_reversal: float = 0.003
    steady_stroke: float = 0.7

    def __post_init__(self) -> None:
        check_float(self.min_hz, SOURCE, "min_hz", lo=0.0, hi=20.0, lo_open=True)
        check_float(self.max_hz, SOURCE, "max_hz", lo=self.min_hz, hi=20.0, lo_open=True)
        check_float(self.reversal_fraction, SOURCE, "reversal_fraction", lo=0.0, hi=0.95,
                    lo_open=True)
        check_float(self.min_reversal, SOURCE, "min_reversal", lo=0.0, hi=1.0, lo_open=True)
        check_float(self.steady_stroke, SOURCE, "steady_stroke", lo=0.0, hi=1.0, lo_open=True)


class Estimate(NamedTuple):
    """The rhythm from its last two turns, at the newest sample.

    Attributes:
        frequency_hz: half over the time between the two turns [Hz].
        phase: at the newest sample [rad] (cosine convention: 0 at a top).
        amplitude: half the difference of the two turns, in the input's unit.
        offset: their mean, in the input's unit.
        half_cycles: how many half cycles gave an estimate so far (1: this is the first).
    """

    frequency_hz: float
    phase: float
    amplitude: float
    offset: float
    half_cycles: int


class HalfCycle:
    """Turning points of an input as it arrives, and the rhythm they give.

    Args:
        config: what counts as a turn.
    """

    def __init__(self, config: HalfCycleConfig | None = None) -> None:
        self.config = config or HalfCycleConfig()
        self.reset()

    def reset(self) -> None:
        """Forget every turn (a new shake)."""
        self._t_last: float | None = None
        # (time, value, +1 top / -1 bottom, the stroke into it)
        self._turns: list[tuple[float, float, int, float]] = []
        self._extreme: tuple[float, float] | None = None  # the running candidate (t, value)
        self._sense = 0  # +1 while rising (looking for a top), -1 falling, 0 not yet known
        self._start: float | None = None  # the first sample's value
        self._pending: list[tuple[float, float]] = []  # samples after the candidate
        self._before: list[tuple[float, float]] = []  # samples up to the candidate
        #: How many half cycles gave an estimate so far.
        self.half_cycles = 0
        #: The newest estimate (None before the second turn).
        self.estimate: Estimate | None = None

    def _stroke(self) -> float:
        """The largest distance between the last turns (and the running candidate)."""
        vals = [v for _, v, _, _ in self._turns]
        if not vals and self._start is not None:
            vals.append(self._start)
        if self._extreme is not None:
            vals.append(self._extreme[1])
        return max(vals) - min(vals) if vals else 0.0

    def add(self, t: float, value: float) -> Estimate | None:
        """Take the newest sample at time ``t`` [s]; return a new estimate on a new turn.

        Returns:
            The estimate from the two newest turns when this sample confirmed a turn (and
            the half cycle between them lies inside the frequency range), else None.
        """
        if not (math.isfinite(t) and math.isfinite(value)):
            return None
        if self._t_last is not None and t <= self._t_last:
            return None  # not newer
        self._t_last = t
        if self._extreme is not None and t - self._extreme[0] > 1.0 / self.config.min_hz:
            # No turn for longer than the slowest half cycle: no rhythm; start again here.
            self.reset()
            self._t_last = t
        if self._start is None:
            self._start = value
            self._extreme = (t, value)
            self._before = [(t, value)]
            return None
        assert self._extreme is not None
        te, ve = self._extreme
        if self._sense == 0:  # which way it goes first decides what the first turn is
            self._sense = 1 if value > ve else -1 if value < ve else 0
            self._extreme = (t, value)
            self._before = [*self._before, (t, value)][-(_VERTEX_HALF_WIDTH + 1):]
            return None
        if (value - ve) * self._sense > 0:  # further the same way: a new candidate
            self._before = [*self._before, *self._pending, (t, value)][-(_VERTEX_HALF_WIDTH + 1):]
            self._pending = []
            self._extreme = (t, value)
            return None
        self._pending.append((t, value))
        cfg = self.config
        reversal = max(cfg.min_reversal, cfg.reversal_fraction * self._stroke())
        if (ve - value) * self._sense < reversal:
            return None
        # A turn: time it by the vertex of a parabola through the samples around it.
        pts = self._before + self._pending[:_VERTEX_HALF_WIDTH]
        tt = self._vertex(pts, te)
        before = self._turns[-1][1] if self._turns else self._start
        assert before is not None
        self._turns.append((tt, ve, self._sense, abs(ve - before)))
        self._turns = self._turns[-3:]
        self._sense = -self._sense
        # The samples after the turn start the search for the next one.
        after = self._pending
        k = int(np.argmax([v * self._sense for _, v in after]))
        self._extreme = after[k]
        self._before = after[max(0, k - _VERTEX_HALF_WIDTH):k + 1]
        self._pending = after[k + 1:]
        if len(self._turns) < 2:
            return None
        (t1, v1, _, into), (t2, v2, s2, out) = self._turns[-2], self._turns[-1]
        half = t2 - t1
        # Half a cycle between two turns of one steady stroke: the strokes into and out of the
        # older turn alike. Not from the start of the first stroke (rest, or the noise about
        # it), nor from the top of the first, growing stroke.
        if not (half > 0.0 and min(into, out) >= cfg.steady_stroke * max(into, out)):
            return None
        f = 0.5 / half
        if not cfg.min_hz <= f <= cfg.max_hz:
            return None
        self.half_cycles += 1
        phase0 = 0.0 if s2 > 0 else math.pi
        phase = math.remainder(phase0 + _TWO_PI * f * (t - t2), _TWO_PI)
        self.estimate = Estimate(f, phase, 0.5 * abs(v2 - v1), 0.5 * (v1 + v2),
                                 self.half_cycles)
        return self.estimate

    @staticmethod
    def _vertex(pts: list[tuple[float, float]], t_peak: float) -> float:
        """The time of the vertex of the least-squares parabola through ``pts``.

        ``t_peak`` (the extreme sample's time) when there are too few points or the vertex
        lies outside them.
        """
        if len(pts) < 3:
            return t_peak
        tt = np.array([p[0] for p in pts]) - t_peak
        vv = np.array([p[1] for p in pts])
        c2, c1, _ = np.polyfit(tt, vv, 2)
        if c2 == 0.0:
            return t_peak
        tv = -c1 / (2.0 * c2)
        if not float(tt.min()) <= tv <= float(tt.max()):
            return t_peak
        return t_peak + float(tv)


__all__ = ["Estimate", "HalfCycle", "HalfCycleConfig"]
