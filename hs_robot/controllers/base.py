"""The controller interface: hand target in, next joint angles out.

Every controller returns joint angles inside the joint limits and within one frame's speed limit
of the input angles: inside the feasible box of :mod:`hs_robot.safety`, the set its
:func:`~hs_robot.safety.limit_command` projects onto (a result outside would go through it). A
target outside the workspace is approached as closely as the arm allows and flagged in
:class:`StepResult` (``reachable``), as is a hand that stalls short of a target (``stalled``); a
non-finite target raises ``ValueError`` before any state changes.
"""

from __future__ import annotations

import abc
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel

FloatArray = npt.NDArray[np.float64]


def _as3(value: npt.ArrayLike, what: str) -> tuple[float, float, float]:
    """The components of a 3-vector as plain floats (cheaper checks than on an array)."""
    if type(value) is np.ndarray and value.shape == (3,) and value.dtype == np.float64:
        x, y, z = value.tolist()  # the common case: no intermediate copy
        return x, y, z
    v = np.array(value, dtype=np.float64)
    if v.shape != (3,):
        v = v.reshape(-1)
        if v.shape != (3,):
            raise ValueError(f"{what} must have 3 components, got shape {v.shape}")
    x, y, z = v.tolist()
    return x, y, z


_PACK3 = struct.Struct("=3d").pack  # native doubles, as np.frombuffer reads them by default
_FROMBUFFER = np.frombuffer


def _frozen(x: float, y: float, z: float) -> FloatArray:
    """A read-only (3,) float64 array, as a view of immutable bytes.

    Cheaper than building an array and clearing its write flag; this runs for every target of
    every frame.
    """
    v: FloatArray = _FROMBUFFER(_PACK3(x, y, z))
    return v


def _vec3(x: float, y: float, z: float, what: str) -> FloatArray:
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{what} must be finite, got {[x, y, z]}")
    return _frozen(x, y, z)


def _unit3(x: float, y: float, z: float, what: str) -> FloatArray:
    n = math.sqrt(x * x + y * y + z * z)
    if not math.isfinite(n):
        raise ValueError(f"{what} must be finite, got {[x, y, z]}")
    if n < 1e-9:
        raise ValueError(f"{what} must be a non-zero vector")
    return _frozen(x / n, y / n, z / n)


def _checked(value: npt.ArrayLike, what: str, unit: bool) -> FloatArray:
    """``value`` as a read-only (3,) float64 array, normalised if ``unit``.

    An array that already is one (finite, and for a direction of unit length within 1e-12) is
    shared as it is: nothing can change it, and normalising again would only move round-off.

    Raises:
        ValueError: not 3 components, not finite, or a zero direction.
    """
    if (type(value) is np.ndarray and value.shape == (3,) and value.dtype == np.float64
            and not value.flags.writeable):
        x, y, z = value.tolist()
        if unit:
            if abs(math.sqrt(x * x + y * y + z * z) - 1.0) <= 1e-12:  # False for NaN
                return value
        elif math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
            return value
    x, y, z = _as3(value, what)
    return _unit3(x, y, z, what) if unit else _vec3(x, y, z, what)


def target_position(value: npt.ArrayLike) -> tuple[float, float, float]:
    """A bare position target [m] as three floats, checked as :class:`HandTarget` checks one.

    The controllers take a position without building a HandTarget around it.

    Raises:
        ValueError: not 3 components, or not finite.
    """
    x, y, z = _as3(value, "target position")
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"target position must be finite, got {[x, y, z]}")
    return x, y, z


def _floats3(value: Sequence[float], what: str) -> tuple[float, float, float]:
    if len(value) != 3:
        raise ValueError(f"{what} must have 3 components, got {len(value)}")
    x, y, z = value
    return float(x), float(y), float(z)


@dataclass(frozen=True)
class HandTarget:
    """Where the hand should be, in the world frame.

    Attributes:
        position: (3,) grip anchor position [m].
        normal: (3,) desired unit palm normal, or None for position only.
        finger: (3,) desired unit finger direction, or None. With ``normal`` it fixes the hand
            orientation completely; the arm's 5 joints can then match position and orientation.

    The stored vectors are read-only float64 arrays, so targets can share them. A direction
    given as such an array with unit length (within 1e-12) is kept as it is; any other is
    normalised.
    """

    position: FloatArray
    normal: FloatArray | None = None
    finger: FloatArray | None = None

    def __post_init__(self) -> None:
        """Check and normalise the vectors; ValueError if one is not finite or zero."""
        # A vector that passes as it is (the usual case: from_floats, shared directions) is
        # left in place: a frozen field is set only when checking replaced it.
        pos = self.position
        v = _checked(pos, "target position", False)
        if v is not pos:
            object.__setattr__(self, "position", v)
        nrm = self.normal
        if nrm is not None:
            v = _checked(nrm, "target palm normal", True)
            if v is not nrm:
                object.__setattr__(self, "normal", v)
        fng = self.finger
        if fng is not None:
            v = _checked(fng, "target finger direction", True)
            if v is not fng:
                object.__setattr__(self, "finger", v)

    @classmethod
    def from_floats(cls, position: Sequence[float], normal: Sequence[float] | None = None,
                    finger: Sequence[float] | None = None) -> HandTarget:
        """A target from plain float triples (the handshake's animations build one per frame).

        Raises:
            ValueError: a vector without 3 components, non-finite, or a zero direction.
        """
        what = "target position"
        pos = _vec3(*_floats3(position, what), what)
        what = "target palm normal"
        nrm = None if normal is None else _unit3(*_floats3(normal, what), what)
        what = "target finger direction"
        fng = None if finger is None else _unit3(*_floats3(finger, what), what)
        return cls(pos, nrm, fng)

    @classmethod
    def of(cls, target: HandTarget | npt.ArrayLike) -> HandTarget:
        """Accept a HandTarget or a bare (3,) position; raise ValueError if not finite."""
        if isinstance(target, HandTarget):
            return target
        return cls(position=np.asarray(target, dtype=np.float64))

    def with_position(self, position: Sequence[float]) -> HandTarget:
        """This target's directions (shared: they are read-only) at another position.

        The position [m] is given as three floats and checked like the constructor's.

        Raises:
            ValueError: a position without 3 components or not finite.
        """
        what = "target position"
        return type(self)(_vec3(*_floats3(position, what), what), self.normal, self.finger)

    @property
    def has_orientation(self) -> bool:
        """True if the target asks for a palm normal or a finger direction."""
        return self.normal is not None or self.finger is not None


class StepResult(NamedTuple):
    """One controller step.

    Attributes:
        q: (n,) next joint angles [rad], inside limits and speed limits.
        reachable: False when the target position lies outside the arm's workspace (no joint
            angles within the limits put the hand within ``reach_tolerance_m`` of it); the
            controller then moves toward the closest point it finds. It is False at once for a
            target beyond the reach sphere; otherwise it is decided by a global search when the
            hand stalls short of the target (see ``stalled``, and
            :mod:`hs_robot.controllers.global_reach`), and True until then.
        iterations: solver iterations (or substeps) used this frame (0 on a frame that follows
            the joint-space path to a goal posture).
        position_error_m: distance from the hand at ``q`` to the target position [m].
        stalled: True when the hand has come to rest more than ``reach_tolerance_m`` short of
            the target where no joint, within its limits, can bring it closer: a local minimum
            of the distance (the target outside the workspace, or behind the limits from this
            posture). Global reach then moves the arm to a goal posture if one reaches the
            target.
    """

    q: FloatArray
    reachable: bool
    iterations: int
    position_error_m: float
    stalled: bool = False


class Controller(abc.ABC):
    """An animation controller for one arm."""

    #: Registry name.
    name: ClassVar[str] = "abstract"

    def __init__(self, arm: ArmModel, **params: Any) -> None:
        """A controller for ``arm``; ``params`` are the implementation's parameters."""
        self.arm = arm

    @abc.abstractmethod
    def solve(
        self, q: Sequence[float] | FloatArray, target: HandTarget | npt.ArrayLike, dt: float
    ) -> StepResult:
        """Next joint angles toward ``target`` from ``q``, given the frame period ``dt`` [s]."""

    def step(
        self, q: Sequence[float] | FloatArray, target: HandTarget | npt.ArrayLike, dt: float
    ) -> FloatArray:
        """Next joint angles (n,) [rad]; see :meth:`solve` for the flags."""
        return self.solve(q, target, dt).q

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Forget any internal state (between runs)."""
