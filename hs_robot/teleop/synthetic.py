"""Operator sources that play a motion: the synthetic person, with no network and no hardware.

- :class:`PatternSource` plays a hand pattern (``--source synthetic:PATTERN``): the same commands
  a pose stream of that pattern would carry, for the Cartesian path.
- :class:`JointMotionSource` plays a leader motion (``--source synthetic-leader:MOTION``): the
  joint commands a leader arm moved that way would give, for the joint path.

Each poll samples the motion at the time since the source's first poll, so with an injected
clock the whole teleoperation path runs deterministically in tests and benchmarks.
"""

from __future__ import annotations

import math
from typing import Any

from hs_robot.errors import ConfigError
from hs_robot.teleop.command import KIND_JOINTS, KIND_POSE, OperatorCommand, OperatorSource
from hs_robot.teleop.leader import LeaderMapping
from hs_robot.teleop.motion import JointMotion
from hs_robot.teleop.patterns import Pattern


def _check_rate(rate_hz: float | None, source: str) -> None:
    if rate_hz is not None and not (math.isfinite(rate_hz) and 0 < rate_hz <= 10_000):
        raise ConfigError(source, "rate_hz", f"must be in (0, 10000] Hz, got {rate_hz}")


class _Cadence:
    """A source's own rate: says whether a sample is due at ``now``.

    Keeps the cadence; after a gap of a period or more it restarts from now instead of producing
    the missed samples in a burst.
    """

    def __init__(self, rate_hz: float | None) -> None:
        self.period = None if rate_hz is None else 1.0 / rate_hz
        self._next_due: float | None = None

    def due(self, now: float) -> bool:
        if self.period is None:
            return True
        if self._next_due is not None and now < self._next_due:
            return False
        due = now if self._next_due is None else self._next_due
        nxt = due + self.period
        self._next_due = nxt if nxt > now else now + self.period
        return True


class PatternSource(OperatorSource):
    """Commands from a :class:`~hs_robot.teleop.patterns.Pattern`.

    Args:
        pattern: the motion.
        rate_hz: the source's own rate [Hz] (a sender slower than the loop); None for one
            command per poll.
        seq_start: the first sequence number.
    """

    kind = KIND_POSE

    def __init__(self, pattern: Pattern, *, rate_hz: float | None = None,
                 seq_start: int = 0) -> None:
        _check_rate(rate_hz, "pattern source")
        self.pattern = pattern
        self.rate_hz = rate_hz
        self._seq = seq_start
        self._start: float | None = None
        self._cadence = _Cadence(rate_hz)
        self.produced = 0

    @property
    def started_at(self) -> float | None:
        """The time of the first poll [s] (the pattern's time 0), None before."""
        return self._start

    def poll(self, now: float) -> OperatorCommand | None:
        """The pattern's sample at ``now`` when one is due at the source's rate, else None."""
        if self._start is None:
            self._start = now
        if not self._cadence.due(now):
            return None
        sample = self.pattern(now - self._start)
        cmd = OperatorCommand(seq=self._seq, t=now, engaged=sample.engaged,
                              position=sample.position, grip=sample.grip)
        self._seq += 1
        self.produced += 1
        return cmd

    @property
    def duration_s(self) -> float:
        """The pattern's length [s]."""
        return self.pattern.duration_s

    def stats(self) -> dict[str, Any]:
        """Commands produced and the pattern's name."""
        return {"produced": self.produced, "pattern": self.pattern.name}


class JointMotionSource(OperatorSource):
    """Joint commands from a :class:`~hs_robot.teleop.motion.JointMotion`.

    They are what a leader arm moved that way would give (through its
    :class:`~hs_robot.teleop.leader.LeaderMapping`).

    Args:
        motion: the leader's motion.
        mapping: leader -> follower joints (identity when None).
        rate_hz: the source's own rate [Hz]; None for one command per poll.
        seq_start: the first sequence number.
    """

    kind = KIND_JOINTS

    def __init__(self, motion: JointMotion, mapping: LeaderMapping | None = None, *,
                 rate_hz: float | None = None, seq_start: int = 0) -> None:
        _check_rate(rate_hz, "joint motion source")
        self.motion = motion
        if mapping is not None and mapping.n != motion.n:
            raise ConfigError("joint motion source", "mapping", f"maps {mapping.n} joints, the "
                              f"motion has {motion.n}")
        self.mapping = mapping
        self._seq = seq_start
        self._start: float | None = None
        self._cadence = _Cadence(rate_hz)
        self.produced = 0

    def poll(self, now: float) -> OperatorCommand | None:
        """The motion's joints at ``now`` (mapped to the follower) when due, else None."""
        if self._start is None:
            self._start = now
        if not self._cadence.due(now):
            return None
        q = self.motion(now - self._start).q
        if self.mapping is not None:
            cmd = self.mapping.command(self._seq, now, q, None)
        else:
            cmd = OperatorCommand(seq=self._seq, t=now, engaged=True, joints=q)
        self._seq += 1
        self.produced += 1
        return cmd

    @property
    def duration_s(self) -> float:
        """The motion's length [s]."""
        return self.motion.duration_s

    def stats(self) -> dict[str, Any]:
        """Commands produced and the motion's name."""
        return {"produced": self.produced, "motion": self.motion.name}
