"""How an engaged operator's commands become one follower arm's joint commands.

One small interface, :class:`FollowerMapping`, with two implementations:

- :class:`JointFollower` (a leader arm, joint commands): on every engage a bumpless slew
  (:mod:`hs_robot.teleop.engage`) from the follower's measured pose to the operator's, then
  joint-to-joint mirroring;
- :class:`CartesianFollower` (a pose stream, hand poses): the clutched, relative mapping with its
  workspace box (:mod:`hs_robot.teleop.cartesian`) and an IK controller.

Both return commands that the HAL then passes through :func:`hs_robot.safety.limit_command`, as
every command; the slew's own cap is tighter than the arm's.
"""

from __future__ import annotations

import abc
import time
from typing import ClassVar, NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.controllers import Controller
from hs_robot.errors import SafetyError
from hs_robot.teleop.cartesian import CartesianMapping
from hs_robot.teleop.command import KIND_JOINTS, KIND_POSE, OperatorCommand
from hs_robot.teleop.engage import EngageConfig, SlewPlan, plan_slew, slew_step
from hs_robot.teleop.workspace import WorkspaceBox

FloatArray = npt.NDArray[np.float64]


class FollowStep(NamedTuple):
    """One frame's follower command.

    Attributes:
        q: (n,) the joint command [rad] (before the HAL's clamp).
        hand_target: (3,) where the operator asks the hand to be, world frame [m] (the leader's
            hand for joint commands, the clamped target for hand poses).
        operator_q: (n,) the follower joints the operator asks for [rad] (joint commands), or
            None.
        engaging: True while the engage slew runs (not yet mirroring).
        clamped: True when the workspace box moved the target.
        step_us: what computing the command cost [µs].
    """

    q: FloatArray
    hand_target: FloatArray
    operator_q: FloatArray | None
    engaging: bool
    clamped: bool
    step_us: float


class FollowerMapping(abc.ABC):
    """Turns an engaged operator's commands into one follower's joint commands."""

    #: The command kind it takes (``"joints"`` or ``"pose"``).
    kind: ClassVar[str]

    def __init__(self, arm: ArmModel) -> None:
        self.arm = arm

    @abc.abstractmethod
    def engage(self, cmd: OperatorCommand, q_meas: FloatArray, t: float) -> None:
        """Start following ``cmd`` from the measured pose ``q_meas`` [rad] at loop time ``t`` [s].

        Called on the first engage and on every re-engage.

        Raises:
            EngageRefusedError: the operator is too far from the follower to engage.
        """

    @abc.abstractmethod
    def step(self, cmd: OperatorCommand, q_meas: FloatArray, q_prev: FloatArray, t: float,
             dt: float) -> FollowStep:
        """The follower's command for this frame.

        Args:
            cmd: the operator's latest engaged command.
            q_meas: the follower's measured joints [rad].
            q_prev: the last command sent [rad].
            t: the loop time [s].
            dt: the control period [s].
        """

    def release(self) -> None:  # noqa: B027 - optional hook
        """The operator let go (clutch, stale input): the next frame engages anew."""


class JointFollower(FollowerMapping):
    """Joint-to-joint mirroring with a bumpless slew on every engage.

    Args:
        arm: the follower.
        engage: the slew's settings (duration, largest gap, speed fraction).
        align: engage even when a joint is more than ``engage.max_gap_rad`` apart.
    """

    kind = KIND_JOINTS

    def __init__(self, arm: ArmModel, engage: EngageConfig | None = None, *,
                 align: bool = False) -> None:
        super().__init__(arm)
        self.config = engage or EngageConfig()
        self.align = align
        self.plan: SlewPlan | None = None
        self.slews = 0

    def engage(self, cmd: OperatorCommand, q_meas: FloatArray, t: float) -> None:
        """Plan the slew from the measured pose to the operator's joints."""
        q_op = self._operator_q(cmd)
        self.plan = plan_slew(q_meas, q_op, self.arm.max_speed, t, self.config,
                              align=self.align, joint_names=self.arm.joint_names)
        self.slews += 1

    def step(self, cmd: OperatorCommand, q_meas: FloatArray, q_prev: FloatArray, t: float,
             dt: float) -> FollowStep:
        """Slew toward the operator's joints while the plan runs, then mirror them."""
        s0 = time.perf_counter_ns()
        q_op = self._operator_q(cmd)
        plan = self.plan
        if plan is not None:
            s = slew_step(plan, q_prev, q_op, t, self.arm.limits, dt)
            q, engaging = s.q, True
            if s.done:
                self.plan = None
        else:
            q, engaging = q_op, False
        hand = np.array(self.arm.fk(q_op).hand, dtype=np.float64)
        return FollowStep(q, hand, q_op, engaging, False, (time.perf_counter_ns() - s0) / 1e3)

    def release(self) -> None:
        """Drop the slew plan: the next engage plans anew."""
        self.plan = None

    def _operator_q(self, cmd: OperatorCommand) -> FloatArray:
        if cmd.joints is None:
            raise SafetyError("joint follower: got a hand pose, takes joint angles")
        if cmd.joints.shape != (self.arm.n,):
            raise SafetyError(f"joint follower: the operator sends {cmd.joints.shape[0]} joint "
                              f"angles, the follower has {self.arm.n}")
        return cmd.joints


class CartesianFollower(FollowerMapping):
    """Relative Cartesian teleoperation through an IK controller.

    Args:
        arm: the follower.
        controller: its IK controller (``hs_robot.controllers.make_controller``).
        box: the workspace box (None: :meth:`WorkspaceBox.for_arm`).
        scale: follower metres per operator metre.
        rotation: (3, 3) operator frame -> follower base frame (None: identity).
    """

    kind = KIND_POSE

    def __init__(self, arm: ArmModel, controller: Controller, box: WorkspaceBox | None = None,
                 *, scale: float = 1.0, rotation: npt.ArrayLike | None = None) -> None:
        super().__init__(arm)
        self.controller = controller
        self.mapping = CartesianMapping(arm, box, scale=scale, rotation=rotation)

    def engage(self, cmd: OperatorCommand, q_meas: FloatArray, t: float) -> None:
        """Drop the mapping's reference (it latches on the next update) and reset the controller."""
        # The mapping latches on its next update: the first target is the follower's own hand.
        self.mapping.release()
        self.controller.reset()

    def step(self, cmd: OperatorCommand, q_meas: FloatArray, q_prev: FloatArray, t: float,
             dt: float) -> FollowStep:
        """Map the command to a hand target in the box and solve the joints toward it."""
        s0 = time.perf_counter_ns()
        cs = self.mapping.update(cmd, q_meas)
        if cs is None:  # the caller engages only engaged commands
            raise SafetyError("cartesian follower: stepped with a disengaged command")
        q = self.controller.solve(q_meas, cs.target, dt).q
        hand = np.array(cs.target.position, dtype=np.float64)
        return FollowStep(q, hand, None, False, cs.clamped, (time.perf_counter_ns() - s0) / 1e3)

    def release(self) -> None:
        """Drop the mapping's reference: the next engaged command latches anew."""
        self.mapping.release()


__all__ = ["CartesianFollower", "FollowStep", "FollowerMapping", "JointFollower"]
