"""Interactions, and the command source that drives one with a controller per arm.

The loop knows nothing of handshakes: any :class:`Interaction` (a handshake, a high five ...)
gives, each frame, a hand target per character, tags describing the moment, whether it is
done, and (optionally) a gripper command per character. :class:`InteractionSource` turns the
targets into joint commands with one controller per arm, for the frame runner.
"""

from __future__ import annotations

import abc
import time
from collections.abc import Mapping
from functools import cached_property
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.controllers import Controller, HandTarget
from hs_robot.hal.gripper import GripCommand
from hs_robot.loop.source import Command, CommandSource, Frame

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
        """The hand position (3,) [m], world frame."""
        return np.array(self._chain.hand, dtype=np.float64)

    @cached_property
    def elbow(self) -> FloatArray:
        """The elbow joint's position (3,) [m], world frame."""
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
        """Labels for the current frame (e.g. :data:`~hs_robot.hal.SHAKE_TAG`).

        Backends gather their per-phase statistics by them.
        """
        return frozenset()

    def phase_labels(self) -> dict[str, str]:
        """Each character's current phase name, for recordings."""
        return {n: "" for n in self.names}

    def grips(self) -> Mapping[str, GripCommand] | None:
        """This frame's gripper command per character (after :meth:`update`).

        None: the interaction leaves the grippers alone.
        """
        return None

    def summary(self) -> dict[str, Any]:
        """Interaction-specific results for the report."""
        return {}


class InteractionSource(CommandSource):
    """An interaction and one controller per character, as the frame runner's command source.

    Each frame the interaction turns the measured poses into hand targets and each controller
    its target into the arm's next joint angles; the cost of each ``solve`` is recorded. The arms
    are homed to their home pose first.

    Args:
        interaction: what to perform.
        controllers: character name -> its arm's controller (one per character).
    """

    def __init__(self, interaction: Interaction, controllers: Mapping[str, Controller]) -> None:
        missing = set(interaction.names) - set(controllers)
        if missing:
            raise ValueError(f"no controller for {sorted(missing)}")
        self.interaction = interaction
        self.controllers = dict(controllers)

    def start_pose(self, arms: Mapping[str, ArmModel]) -> dict[str, FloatArray]:
        """Each arm's home pose."""
        return {name: arm.home for name, arm in arms.items()}

    @property
    def done(self) -> bool:
        """True once the interaction is done."""
        return self.interaction.done

    def step(self, frame: Frame) -> Command:
        """Hand targets from the interaction, then each character's joints from its controller."""
        q = frame.q
        dt = frame.dt
        inter = self.interaction
        targets = inter.update(frame.t, q)
        perf = time.perf_counter_ns
        cmd: dict[str, FloatArray] = {}
        step_us: dict[str, float] = {}
        for name, ctl in self.controllers.items():
            s0 = perf()
            cmd[name] = ctl.solve(q[name], targets[name], dt).q
            step_us[name] = (perf() - s0) / 1000.0
        return Command(cmd, {n: tg.position for n, tg in targets.items()},
                       inter.phase_labels(), step_us, inter.tags, inter.grips())
