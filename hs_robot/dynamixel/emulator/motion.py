"""An emulated person on a leader arm: a hand that back-drives the emulated horns.

``hs-robot emulate --config <leader config> --motion (REC.npz | sine | shake | human-shake ...)``
puts a :class:`HandOnArm` on every arm of the config: each positioning joint's servo gets a
``hand`` (see :class:`~hs_robot.dynamixel.emulator.servo.EmulatedServo`) that moves its horn along
the motion while its torque is off, so Present Position follows the motion as under a person's
hand; a torque-on servo (the gripper trigger, or any servo a host enabled) resists it and keeps
its own goal. The gripper is left alone. The motion's time starts at the first instant the bus
asks a servo for its position (when a host starts talking to the leader), so a run started
later still sees the motion from its beginning.

The same hook serves any test of a procedure that asks the user to move a joint.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from hs_robot.arm import ArmDescription, ArmModel
from hs_robot.dynamixel.config import ServoConfig
from hs_robot.teleop.motion import JointMotion, parse_motion


class HandOnArm:
    """One arm's motion as horn positions: the joints at a time, shared by its servos.

    Args:
        motion: the joints' motion [rad].
        servos: the arm's positioning-joint servos, in joint order.
    """

    def __init__(self, motion: JointMotion, servos: list[ServoConfig]) -> None:
        if len(servos) != motion.n:
            raise ValueError(f"the motion has {motion.n} joints, the arm {len(servos)} servos")
        self.motion = motion
        self.servos = servos
        # ticks = centre + scale * rad, as ServoConfig.rad_to_ticks but unrounded (a hand is
        # analog; the servo's encoder rounds when Present Position is read).
        self._centre = [float(s.rad_to_ticks(0.0)) for s in servos]
        self._scale = [s.direction * s.ticks_per_rad for s in servos]
        self.start: float | None = None
        self._at = math.nan
        self._q: list[float] = []

    def joints(self, now: float) -> list[float]:
        """The arm's joints [rad] at ``now`` (the servos' clock), computed once per instant.

        One computation serves every servo of the arm at that instant.
        """
        if now != self._at:
            if self.start is None:
                self.start = now
            self._q = self.motion(now - self.start).q.tolist()
            self._at = now
        return self._q

    def hand(self, index: int) -> Callable[[float], float]:
        """The hand of the ``index``-th joint's servo: its horn position [ticks] at a time."""
        centre, scale = self._centre[index], self._scale[index]

        def horn(now: float) -> float:
            return centre + scale * self.joints(now)[index]

        return horn


def hands_for_arm(spec: str, servos: list[ServoConfig],
                  description: ArmDescription | None = None) -> HandOnArm:
    """A :class:`HandOnArm` from a motion spec (:func:`hs_robot.teleop.motion.parse_motion`).

    Raises:
        ConfigError: a bad motion spec or recording.
    """
    arm = ArmModel(description or ArmDescription.default())
    motion = parse_motion(spec, arm, source="--motion")
    return HandOnArm(motion, servos)


def starting_ticks(hand: HandOnArm) -> list[int]:
    """Each servo's horn at the motion's start [ticks] (where the emulated arm powers on)."""
    q0 = np.asarray(hand.motion(0.0).q, dtype=np.float64)
    return [s.clamp_ticks(s.rad_to_ticks(float(v))) for s, v in zip(hand.servos, q0)]


__all__ = ["HandOnArm", "hands_for_arm", "starting_ticks"]
