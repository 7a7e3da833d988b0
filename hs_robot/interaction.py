"""What the bridge loop drives: an interaction that turns measured poses into hand targets.

The bridge knows nothing of handshakes: any :class:`Interaction` (a handshake, a high five ...)
gives, each frame, a hand target per character, tags describing the moment, and whether it is
done.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from functools import cached_property
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.controllers import HandTarget

FloatArray = npt.NDArray[np.float64]


class PoseView:
    """A character's measured pose, FK computed on first use (what the arbiter shares)."""

    def __init__(self, arm: ArmModel, q: FloatArray) -> None:
        self.arm = arm
        self.q = q

    @cached_property
    def _chain(self) -> Any:
        return self.arm.chain(self.q)

    @cached_property
    def hand(self) -> FloatArray:
        return np.array(self._chain.hand, dtype=np.float64)

    @cached_property
    def elbow(self) -> FloatArray:
        i = self.arm.joint_names.index(self.arm.description.elbow_joint)
        return np.array(self._chain.positions[i], dtype=np.float64)

    @cached_property
    def orientation(self) -> tuple[FloatArray, FloatArray]:
        """(palm normal, finger direction), world unit vectors."""
        n, f = self.arm.hand_rotation_axes(self._chain.rotation)
        return np.array(n, dtype=np.float64), np.array(f, dtype=np.float64)


class Interaction(abc.ABC):
    """A multi-character animation driven frame by frame."""

    #: Character names in a fixed order (``left`` first).
    names: tuple[str, ...]

    @abc.abstractmethod
    def update(self, t: float, q: Mapping[str, FloatArray]) -> dict[str, HandTarget]:
        """Hand targets for the frame at time ``t`` [s] given measured joint angles [rad]."""

    @property
    @abc.abstractmethod
    def done(self) -> bool:
        """True once every character has finished."""

    @property
    def tags(self) -> frozenset[str]:
        """Labels for the current frame (e.g. ``shake``), for backends' statistics."""
        return frozenset()

    def phase_labels(self) -> dict[str, str]:
        """Each character's current phase name, for recordings."""
        return {n: "" for n in self.names}

    def summary(self) -> dict[str, Any]:
        """Interaction-specific results for the report."""
        return {}
