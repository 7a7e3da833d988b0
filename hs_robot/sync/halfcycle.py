"""A rhythm read from its strokes: frequency, phase and amplitude after one steady half cycle.

An adaptive-frequency oscillator (:mod:`hs_robot.sync.oscillator`) started away from its
input's frequency locks the phase within about half a cycle but learns the frequency over one
or two more, and while the frequency is still off its phase slips again: on a shake of six
cycles that is a third of it. A hand that shakes goes up and down in strokes between turns;
two strokes after each other take half its period. :class:`HalfCycle` finds the turns in the
input as it arrives (a turn counts once the input has come back from it by
:attr:`HalfCycleConfig.reversal_fraction` of the stroke so far, at least
:attr:`HalfCycleConfig.min_reversal`). Two strokes in a row that are alike
(:attr:`HalfCycleConfig.steady_stroke`: not a stroke from rest) give an :class:`Estimate`. Each
of the two is timed where it crosses the centre of the newer one (a least-squares line through
its samples within a quarter of that stroke of the centre): the steepest part, least moved by
noise, where a turn is flat and noise moves its time most; and a zero crossing, which the first,
growing stroke also makes on time. The frequency is half over the time between the crossings,
the phase now -pi/2 at a rising crossing (pi/2 at a falling one) advanced at that frequency
since, the amplitude and centre the newer stroke's: what an oscillator can be seeded with
(:meth:`~hs_robot.sync.oscillator.AdaptiveOscillator.seed`) after the first steady half cycle
of a shake, about one and a half cycles into it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hs_robot.config import check_float

SOURCE = "half cycle"
_TWO_PI = 2.0 * math.pi
#: A stroke is timed by its samples within this fraction of the newer stroke of the centre.
_BAND = 0.25


@dataclass(frozen=True)
class HalfCycleConfig:
    """How turns are found (see the module docstring).

    Attributes:
        min_hz, max_hz: half cycles outside this range of frequencies are no estimate [Hz],
            0 < min < max <= 20.
        reversal_fraction: a turn counts once the input came back from it by this fraction of
            the stroke so far (the largest distance between two turns), in (0, 0.95].
        min_reversal: ... and by at least this, in the input's unit (above its noise), > 0.
        steady_stroke: two strokes in a row give an estimate when they are alike: the
            smaller at least this fraction of the larger, in (0, 1].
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
    """The rhythm from its last two strokes, at the newest sample.

    Attributes:
        frequency_hz: half over the time between their crossings of the centre [Hz].
        phase: at the newest sample [rad] (cosine convention: 0 at a top).
        amplitude: half the newer stroke, in the input's unit.
        offset: its middle, in the input's unit.
        half_cycles: how many half cycles gave an estimate so far (1: this is the first).
    """

    frequency_hz: float
    phase: float
    amplitude: float
    offset: float
    half_cycles: int


class HalfCycle:
    """Turns and strokes of an input as it arrives, and the rhythm they give.

    Args:
        config: what counts as a turn.
    """

    def __init__(self, config: HalfCycleConfig | None = None) -> None:
        self.config = config or HalfCycleConfig()
        self.reset()

    def reset(self) -> None:
        """Forget every turn (a new shake)."""
        self._samples: list[tuple[float, float]] = []  # since the second-newest turn
        self._turns: list[tuple[float, float]] = []  # (time, value), the last three
        self._start: float | None = None  # the first sample's value
        self._extreme: tuple[float, float] | None = None  # the candidate turn (t, value)
        self._sense = 0  # +1 rising (the next turn a top), -1 falling, 0 not known yet
        #: How many half cycles gave an estimate so far.
        self.half_cycles = 0
        #: The newest estimate (None before the first).
        self.estimate: Estimate | None = None

    def _stroke(self) -> float:
        """The largest distance between the last turns (and the candidate)."""
        vals = [v for _, v in self._turns] or ([] if self._start is None else [self._start])
        if self._extreme is not None:
            vals.append(self._extreme[1])
        return max(vals) - min(vals) if vals else 0.0

    def add(self, t: float, value: float) -> Estimate | None:
        """Take the newest sample at time ``t`` [s]; return a new estimate on a new turn.

        Returns:
            The estimate from the two newest strokes when this sample confirmed a turn, the
            strokes are alike and the half cycle lies inside the frequency range; else None.
        """
        if not (math.isfinite(t) and math.isfinite(value)):
            return None
        if self._samples and t <= self._samples[-1][0]:
            return None  # not newer
        cfg = self.config
        if self._extreme is not None and t - self._extreme[0] > 1.0 / cfg.min_hz:
            self.reset()  # no turn for longer than the slowest half cycle: no rhythm
        self._samples.append((t, value))
        if self._start is None:
            self._start = value
            self._extreme = (t, value)
            return None
        assert self._extreme is not None
        te, ve = self._extreme
        if self._sense == 0:  # the first way it goes decides what the first turn is
            self._sense = 1 if value > ve else -1 if value < ve else 0
            self._extreme = (t, value)
            return None
        if (value - ve) * self._sense >= 0.0:  # further the same way: a new candidate
            self._extreme = (t, value)
            return None
        if (ve - value) * self._sense < max(cfg.min_reversal,
                                            cfg.reversal_fraction * self._stroke()):
            return None
        # A turn at the candidate; the next candidate is the furthest sample back since it.
        self._turns = [*self._turns, (te, ve)][-3:]
        self._sense = -self._sense
        after = [(ts, vs) for ts, vs in self._samples if ts > te]
        self._extreme = max(after, key=lambda p: p[1] * self._sense)
        if len(self._turns) < 3:
            return None
        (t0, v0), (t1, v1), (t2, v2) = self._turns
        samples = self._samples
        self._samples = [p for p in samples if p[0] >= t1]  # the next pair starts at t1
        a, b = abs(v1 - v0), abs(v2 - v1)
        if min(a, b) < cfg.steady_stroke * max(a, b):
            return None  # the first, growing stroke (or a stroke from rest)
        # Both strokes timed where they cross the centre of the newer, steady one: the shake's
        # centre, which a growing first stroke also crosses on time.
        centre, half = 0.5 * (v1 + v2), _BAND * b
        ca = self._crossing(t0, t1, centre, half, v1 > v0, samples)
        cb = self._crossing(t1, t2, centre, half, v2 > v1, samples)
        if ca is None or cb is None or not cb > ca:
            return None
        f = 0.5 / (cb - ca)
        if not cfg.min_hz <= f <= cfg.max_hz:
            return None
        self.half_cycles += 1
        # Rising through the centre: cos phase = 0 and growing, phase = -pi/2.
        phase_b = -0.5 * math.pi if v2 > v1 else 0.5 * math.pi
        phase = math.remainder(phase_b + _TWO_PI * f * (t - cb), _TWO_PI)
        self.estimate = Estimate(f, phase, 0.5 * b, 0.5 * (v1 + v2), self.half_cycles)
        return self.estimate

    @staticmethod
    def _crossing(ta: float, tb: float, level: float, half: float, rising: bool,
                  samples: list[tuple[float, float]]) -> float | None:
        """When the stroke between ``ta`` and ``tb`` crossed ``level`` [s].

        A least-squares line through its samples within ``half`` of the level, solved for the
        level; None with fewer than two such samples or a line the wrong way.
        """
        pts = [(ts, vs) for ts, vs in samples if ta <= ts <= tb and abs(vs - level) <= half]
        if len(pts) < 2:
            return None
        tt = np.array([p[0] for p in pts]) - ta
        vv = np.array([p[1] for p in pts])
        slope, icept = np.polyfit(tt, vv, 1)
        if slope == 0.0 or (slope > 0) != rising:
            return None
        tm = ta + (level - icept) / slope
        return tm if ta <= tm <= tb else None


__all__ = ["Estimate", "HalfCycle", "HalfCycleConfig"]
