"""The controller interface: hand target in, next joint angles out.

Every controller returns joint angles inside the joint limits and within one frame's speed limit
of the input angles (it applies :func:`hs_robot.safety.limit_command` itself). An unreachable
target is approached as closely as the arm allows and flagged in :class:`StepResult`; a
non-finite target raises ``ValueError`` before any state changes.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel

FloatArray = npt.NDArray[np.float64]


def _as3(value: npt.ArrayLike, what: str) -> tuple[FloatArray, float, float, float]:
    """A private copy of a 3-vector and its components (plain floats: cheaper checks)."""
    v = np.array(value, dtype=np.float64)
    if v.shape != (3,):
        v = v.reshape(-1)
        if v.shape != (3,):
            raise ValueError(f"{what} must have 3 components, got shape {v.shape}")
    x, y, z = v.tolist()
    return v, x, y, z


def _vec3(value: npt.ArrayLike, what: str) -> FloatArray:
    v, x, y, z = _as3(value, what)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{what} must be finite, got {[x, y, z]}")
    v.setflags(write=False)
    return v


def _unit3(value: npt.ArrayLike, what: str) -> FloatArray:
    _, x, y, z = _as3(value, what)
    n = math.sqrt(x * x + y * y + z * z)
    if not math.isfinite(n):
        raise ValueError(f"{what} must be finite, got {[x, y, z]}")
    if n < 1e-9:
        raise ValueError(f"{what} must be a non-zero vector")
    u = np.array((x / n, y / n, z / n))
    u.setflags(write=False)
    return u


@dataclass(frozen=True)
class HandTarget:
    """Where the hand should be, in the world frame.

    Attributes:
        position: (3,) grip anchor position [m].
        normal: (3,) desired unit palm normal, or None for position only.
        finger: (3,) desired unit finger direction, or None. With ``normal`` it fixes the hand
            orientation completely; the arm's 5 joints can then match position and orientation.
    """

    position: FloatArray
    normal: FloatArray | None = None
    finger: FloatArray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _vec3(self.position, "target position"))
        if self.normal is not None:
            object.__setattr__(self, "normal", _unit3(self.normal, "target palm normal"))
        if self.finger is not None:
            object.__setattr__(self, "finger", _unit3(self.finger, "target finger direction"))

    @classmethod
    def of(cls, target: HandTarget | npt.ArrayLike) -> HandTarget:
        """Accept a HandTarget or a bare (3,) position; raise ValueError if not finite."""
        if isinstance(target, HandTarget):
            return target
        return cls(position=np.asarray(target, dtype=np.float64))

    @property
    def has_orientation(self) -> bool:
        return self.normal is not None or self.finger is not None


class StepResult(NamedTuple):
    """One controller step.

    Attributes:
        q: (n,) next joint angles [rad], inside limits and speed limits.
        reachable: False when the target lies outside the arm's reach (or its joint limits keep
            the hand from it); the controller then moves toward the closest reachable point.
        iterations: solver iterations (or substeps) used this frame.
        position_error_m: distance from the hand at ``q`` to the target position [m].
    """

    q: FloatArray
    reachable: bool
    iterations: int
    position_error_m: float


class Controller(abc.ABC):
    """An animation controller for one arm."""

    #: Registry name.
    name: ClassVar[str] = "abstract"

    def __init__(self, arm: ArmModel, **params: Any) -> None:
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
