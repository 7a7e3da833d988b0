"""The step every controller here takes: frame, warm start, iterations, a safe result.

:class:`IterativeController` is the template of all four controllers: :func:`~hs_robot.
controllers.frame.begin` checks the inputs and sets the feasible box, a :class:`~hs_robot.
controllers.predictor.Predictor` may warm-start the iterate, the controller's own
:meth:`~IterativeController._iterate` runs in plain floats, and :func:`~hs_robot.controllers.
frame.finish` clamps and judges the result.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel, Chain
from hs_robot.arm.floatmath import Vec3
from hs_robot.controllers.arm_facts import arm_facts
from hs_robot.controllers.base import Controller, HandTarget, StepResult
from hs_robot.controllers.config import SolverConfig
from hs_robot.controllers.frame import Frame, begin, finish
from hs_robot.controllers.global_reach import GlobalReach
from hs_robot.controllers.predictor import Predictor

FloatArray = npt.NDArray[np.float64]


class Iterate(NamedTuple):
    """Where a controller's iterations ended.

    Attributes:
        q: the final iterate [rad], inside the frame's box.
        iterations: iterations (or sweeps, substeps) used.
        chain: forward kinematics at ``q`` if the solver has it, else None.
        hand: the hand position at ``q`` [m] if the solver knows it exactly without a chain.
    """

    q: list[float]
    iterations: int
    chain: Chain | None = None
    hand: Vec3 | None = None


class IterativeController(Controller):
    """A controller that iterates from a (possibly warm-started) guess inside the frame's box.

    Subclasses set ``config`` and implement :meth:`_iterate`; :meth:`_warm_start` says when the
    predictor's guess replaces the input angles as the start.
    """

    config: SolverConfig

    def __init__(self, arm: ArmModel, warm_start_gain: float = 1.0,
                 warm_start_curvature: float = 0.0) -> None:
        """Set up a controller for ``arm`` with its warm start.

        The warm start is a :class:`~hs_robot.controllers.predictor.Predictor` with
        ``warm_start_gain`` and ``warm_start_curvature``.

        Subclasses set ``config`` after this; global reach is set up on the first step.
        """
        super().__init__(arm)
        self._predictor = Predictor(gain=warm_start_gain, curvature=warm_start_curvature)
        self._reach: GlobalReach | None = None
        self._facts = arm_facts(arm)

    def reset(self) -> None:
        """Forget the previous frame (the warm start) and any goal posture."""
        self._predictor.reset()
        if self._reach is not None:
            self._reach.reset()

    def solve(
        self, q: Sequence[float] | FloatArray, target: HandTarget | npt.ArrayLike, dt: float
    ) -> StepResult:
        """Next joint angles toward ``target`` from ``q``, given the frame period ``dt`` [s]."""
        frame = begin(self.arm, q, target, dt, self._facts)
        cfg = self.config
        reach = self._reach
        if reach is None and cfg.global_reach:
            reach = self._reach = GlobalReach(self.arm, cfg.reach_tolerance_m)
        path = reach.path_step(frame) if reach is not None and reach.goal is not None else None
        if path is not None:
            result = finish(self.arm, frame, path, 0, cfg.reach_tolerance_m)
        else:
            start = self._predictor.guess(frame) if self._warm_start(frame) else list(frame.q)
            it = self._iterate(frame, start)
            result = finish(self.arm, frame, it.q, it.iterations, cfg.reach_tolerance_m,
                            chain=it.chain, hand=it.hand)
        if reach is not None:
            result = reach.judge(frame, result)
        self._predictor.update(frame)
        return result

    def _warm_start(self, frame: Frame) -> bool:
        """True if this frame starts from the predictor's guess (always, by default)."""
        return True

    @abc.abstractmethod
    def _iterate(self, frame: Frame, q: list[float]) -> Iterate:
        """The controller's iterations from the start iterate ``q`` (a list it may change)."""
