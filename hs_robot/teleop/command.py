"""What an operator asks of one arm on one frame, and the interface of every operator source.

An operator source (a leader arm, a pose stream, a synthetic person) yields at most one
:class:`OperatorCommand` per frame: either joint angles (a leader arm with the follower's
kinematics) or a hand pose (position, optionally a palm normal or a full orientation), a grip
closure, the clutch/deadman state and a sequence number. Commands are validated on construction,
so a command that exists is finite, well-shaped and in range; the network decoder and the sources
build nothing else.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

#: Largest sequence number (an unsigned 64-bit integer on the wire).
SEQ_MAX = 2**64 - 1
#: Largest joint vector accepted (the arms here have 5 positioning joints).
MAX_JOINTS = 16
#: Largest position component [m]: a hand pose beyond 10 m is a unit error (mm sent as m).
MAX_POSITION_M = 10.0
#: Tolerance on the norm of a quaternion before it is normalised (beyond: not a rotation).
QUATERNION_NORM_TOL = 1e-2

KIND_JOINTS = "joints"
KIND_POSE = "pose"

_SOURCE = "operator command"


def _frozen_vector(value: npt.ArrayLike, fld: str, length: int | None,
                   source: str) -> FloatArray:
    """A read-only float64 copy of a 1-D vector, refusing bad shapes and non-finite values."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(source, fld, f"must be a vector of numbers, got {value!r}") from None
    if a.ndim != 1 or (length is not None and a.shape[0] != length):
        want = f"({length},)" if length is not None else "1-D"
        raise ConfigError(source, fld, f"must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(source, fld, f"must be finite, got {a.tolist()}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class OperatorCommand:
    """One frame's command from an operator to one arm.

    Exactly one of ``joints`` and ``position`` is given. Arrays are stored as read-only float64
    copies.

    Attributes:
        seq: sequence number, 0..2**64-1; a source's commands have strictly increasing numbers.
        t: when the input was taken, on the Unix clock (``time.time()``) [s]: the sender's send
            time for a pose stream, the bus read time for a leader arm. Input-to-command latency
            is measured from it.
        engaged: the clutch/deadman: False means "do not follow me" (the follower holds).
        joints: (n,) follower joint angles [rad] (a leader arm), or None.
        position: (3,) hand position [m] in the operator's frame, or None.
        palm_normal: (3,) unit palm normal in the operator's frame (normalised here), or None.
        orientation: (4,) unit quaternion (w, x, y, z) of the hand in the operator's frame
            (normalised here), or None. Not together with ``palm_normal``.
        grip: grip closure, 0 (open) .. 1 (closed), or None to leave the gripper alone.
    """

    seq: int
    t: float
    engaged: bool
    joints: FloatArray | None = None
    position: FloatArray | None = None
    palm_normal: FloatArray | None = None
    orientation: FloatArray | None = None
    grip: float | None = None

    def __post_init__(self) -> None:
        source = _SOURCE
        seq = self.seq
        if isinstance(seq, bool) or not isinstance(seq, (int, np.integer)):
            raise ConfigError(source, "seq", f"must be an integer, got {seq!r}")
        if not 0 <= int(seq) <= SEQ_MAX:
            raise ConfigError(source, "seq", f"must be in [0, 2**64-1], got {seq}")
        object.__setattr__(self, "seq", int(seq))
        t = self.t
        if isinstance(t, bool) or not isinstance(t, (int, float, np.floating, np.integer)):
            raise ConfigError(source, "t", f"must be a number [s], got {t!r}")
        if not math.isfinite(float(t)):
            raise ConfigError(source, "t", f"must be finite [s], got {t}")
        object.__setattr__(self, "t", float(t))
        if not isinstance(self.engaged, (bool, np.bool_)):
            raise ConfigError(source, "engaged", f"must be true or false, got {self.engaged!r}")
        object.__setattr__(self, "engaged", bool(self.engaged))
        if (self.joints is None) == (self.position is None):
            raise ConfigError(source, "joints/position",
                              "exactly one of joint angles and a hand position must be given")
        if self.joints is not None:
            q = _frozen_vector(self.joints, "joints", None, source)
            if not 1 <= q.shape[0] <= MAX_JOINTS:
                raise ConfigError(source, "joints",
                                  f"must have 1..{MAX_JOINTS} angles, got {q.shape[0]}")
            object.__setattr__(self, "joints", q)
            if self.palm_normal is not None or self.orientation is not None:
                raise ConfigError(source, "palm_normal/orientation",
                                  "only a hand pose has a palm normal or an orientation")
        elif self.position is not None:
            p = _frozen_vector(self.position, "position", 3, source)
            if float(np.max(np.abs(p))) > MAX_POSITION_M:
                raise ConfigError(source, "position",
                                  f"components must be within ±{MAX_POSITION_M:g} m "
                                  f"(metres, not millimetres), got {p.tolist()}")
            object.__setattr__(self, "position", p)
        if self.palm_normal is not None and self.orientation is not None:
            raise ConfigError(source, "palm_normal/orientation",
                              "give a palm normal or a full orientation, not both")
        if self.palm_normal is not None:
            n = _frozen_vector(self.palm_normal, "palm_normal", 3, source)
            norm = float(np.linalg.norm(n))
            if norm < 1e-6:
                raise ConfigError(source, "palm_normal", "must be a non-zero vector")
            unit = n / norm
            unit.setflags(write=False)
            object.__setattr__(self, "palm_normal", unit)
        if self.orientation is not None:
            quat = _frozen_vector(self.orientation, "orientation", 4, source)
            norm = float(np.linalg.norm(quat))
            if abs(norm - 1.0) > QUATERNION_NORM_TOL:
                raise ConfigError(source, "orientation",
                                  f"must be a unit quaternion (w, x, y, z); norm is {norm:.4g}")
            unit = quat / norm
            unit.setflags(write=False)
            object.__setattr__(self, "orientation", unit)
        if self.grip is not None:
            g = self.grip
            if isinstance(g, bool) or not isinstance(g, (int, float, np.floating, np.integer)):
                raise ConfigError(source, "grip", f"must be a number in [0, 1], got {g!r}")
            gf = float(g)
            if not (math.isfinite(gf) and 0.0 <= gf <= 1.0):
                raise ConfigError(source, "grip", f"must be finite and in [0, 1], got {g}")
            object.__setattr__(self, "grip", gf)

    @property
    def kind(self) -> str:
        """``"joints"`` (joint angles) or ``"pose"`` (a hand pose)."""
        return KIND_JOINTS if self.joints is not None else KIND_POSE


class OperatorSource(abc.ABC):
    """Where an arm's operator commands come from (one source drives one arm).

    A source is polled once per frame and is a context manager (``close`` on exit). It never
    blocks: :meth:`poll` returns the newest command not yet returned, or None when there is none
    (the caller's watchdog counts the frames without one).
    """

    #: What the source yields: ``"joints"`` or ``"pose"``.
    kind: str = KIND_POSE

    @abc.abstractmethod
    def poll(self, now: float) -> OperatorCommand | None:
        """The newest command since the last call, or None.

        Args:
            now: the current time on the Unix clock (``time.time()``) [s], the clock of
                :attr:`OperatorCommand.t`; sources use it to judge staleness or to stamp what
                they read.
        """

    def wait(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` [s] until input may be ready (True), else return False.

        For sources whose input arrives on its own (a socket); sources that read on demand
        return False at once.
        """
        return False

    @property
    def duration_s(self) -> float:
        """How long the source has input for [s]; ``math.inf`` for live input.

        Finite for a recorded or synthetic motion.
        """
        return math.inf

    def close(self) -> None:  # noqa: B027 - optional hook, nothing to release by default
        """Release what the source holds (sockets, ports)."""

    def stats(self) -> dict[str, Any]:
        """Counters for the run's report (e.g. packets dropped by reason); empty by default."""
        return {}

    def __enter__(self) -> OperatorSource:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class WrappedSource(OperatorSource):
    """An operator source that changes what another one yields; the rest is the inner one's.

    Subclasses implement :meth:`poll` (usually from ``self.inner.poll``); waiting, duration,
    closing and the counters are the inner source's, so a wrapper over a socket still wakes
    the loop when a datagram arrives.
    """

    def __init__(self, inner: OperatorSource) -> None:
        """Wrap ``inner``: it yields the same kind of command."""
        self.inner = inner
        self.kind = inner.kind

    def wait(self, timeout_s: float) -> bool:
        """The inner source's wait."""
        return self.inner.wait(timeout_s)

    @property
    def duration_s(self) -> float:
        """How long the inner source has input for [s]."""
        return self.inner.duration_s

    def close(self) -> None:
        """Close the inner source."""
        self.inner.close()

    def stats(self) -> dict[str, Any]:
        """The inner source's figures."""
        return self.inner.stats()
