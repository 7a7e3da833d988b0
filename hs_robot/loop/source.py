"""Command sources: what the frame runner asks, each frame, for the joint commands to send.

A source knows nothing of pacing, homing, safety or faults; the runner does. An interaction with
its controllers is one (:class:`~hs_robot.loop.interaction.InteractionSource`), a recording's
commands another (:class:`~hs_robot.replay.ReplaySource`), an operator's input the next.

The hooks a source has:

- :meth:`CommandSource.start_pose`: where the runner homes the arms before the first frame
  (None: start where they are, e.g. to slew bumplessly toward an operator's pose itself);
- :meth:`CommandSource.step`: the frame's :class:`Command` (joint commands, and gripper commands
  where the source moves the grippers), or None (or a :class:`Hold`, which still says what the
  recording keeps about the frame) to **hold**: the runner sends the last command again (the
  grippers' too) and counts the frame as held, e.g. while input is stale or the clutch is open;
- raising from ``step`` (an :class:`~hs_robot.errors.HsRobotError`, e.g. input lost for too
  long) ends the run with the safe stop, like any fault;
- :meth:`CommandSource.sent`: after the command was written, with what was sent and when, for
  per-frame latency stamps (input time -> goal written);
- :meth:`CommandSource.extras`: after ``sent``, extra per-frame series for the recording (e.g. an
  operator's input), held frames included;
- :attr:`CommandSource.done`: the run ends normally once it is true.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.hal.gripper import GripCommand

FloatArray = npt.NDArray[np.float64]


class Frame(NamedTuple):
    """One frame as the runner hands it to a source.

    Attributes:
        k: frame index (0 for the first frame after homing).
        t: loop time [s], ``k * dt``.
        dt: control period [s].
        q: measured joint angles per arm [rad].
        start_ns: ``time.perf_counter_ns()`` when the frame began (before the read).
        read_ns: ``time.perf_counter_ns()`` when the measured angles were in.
    """

    k: int
    t: float
    dt: float
    q: dict[str, FloatArray]
    start_ns: int
    read_ns: int


class Command(NamedTuple):
    """A frame's joint commands, and what the recording keeps about them.

    Attributes:
        q: joint commands per arm [rad], before the safety clamp.
        targets: hand targets per arm (3,) [m] (recorded; None: not applicable).
        labels: phase label per arm (recorded; None: not applicable).
        step_us: what producing each arm's command cost [µs] (recorded; None: not measured).
        tags: labels of the moment for the backend's statistics (e.g. ``SHAKE_TAG``).
        grip: gripper commands per arm, before the safety clamp (None, or an arm left out:
            that gripper keeps its last command).
    """

    q: Mapping[str, FloatArray]
    targets: Mapping[str, FloatArray] | None = None
    labels: Mapping[str, str] | None = None
    step_us: Mapping[str, float] | None = None
    tags: frozenset[str] = frozenset()
    grip: Mapping[str, GripCommand] | None = None


class Hold(NamedTuple):
    """A held frame (the runner sends the last command again) and what the recording keeps of it.

    ``step`` returning None is ``Hold()``.

    Attributes:
        targets: hand targets per arm (3,) [m] (recorded; None: not applicable).
        labels: phase label per arm (recorded; None: not applicable).
        tags: labels of the moment for the backend's statistics.
    """

    targets: Mapping[str, FloatArray] | None = None
    labels: Mapping[str, str] | None = None
    tags: frozenset[str] = frozenset()


#: Per-frame extra series a source records: key -> this frame's value (a number, a string or
#: an array of one fixed shape per key).
Extras = Mapping[str, npt.ArrayLike]


class CommandSource(abc.ABC):
    """Produces each frame's joint commands for :class:`~hs_robot.loop.runner.FrameRunner`."""

    def start_pose(self, arms: Mapping[str, ArmModel]) -> Mapping[str, FloatArray] | None:
        """The pose [rad] to home ``arms`` to before the first frame (None: no homing)."""
        return None

    @property
    @abc.abstractmethod
    def done(self) -> bool:
        """True once the source has nothing more to command (the run then ends normally)."""

    @abc.abstractmethod
    def step(self, frame: Frame) -> Command | Hold | None:
        """The commands for ``frame``, or a :class:`Hold` (None) to hold the last ones."""

    def sent(  # noqa: B027 - optional hook, no-op by default
        self, frame: Frame, sent: Mapping[str, FloatArray], sent_ns: int
    ) -> None:
        """Observe what was written for ``frame``; called right after the write.

        Args:
            frame: the frame the commands were for.
            sent: what actually went out, per arm (after the clamp) [rad].
            sent_ns: the ``time.perf_counter_ns()`` it was written at.
        """

    def extras(self, frame: Frame) -> Extras | None:
        """Extra series to record for ``frame`` (None: nothing).

        Called after :meth:`sent`, only when the run is recorded. Keys must not be the
        recording's own (``t``, ``<arm>/q_cmd`` ...); a key missing on some frames records NaN
        (or "") there.
        """
        return None
