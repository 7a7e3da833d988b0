"""mink as a peer of our controllers: the same arm, the same tasks, behind the same interface.

mink (https://github.com/kevinzakka/mink) is a differential-IK library on MuJoCo: each frame it
solves one quadratic program for a joint velocity that best satisfies weighted tasks under
inequality limits. :class:`MinkController` wraps it as a :class:`~hs_robot.controllers.
Controller` so the controller benchmark drives it exactly as it drives ours:

- the model is the MuJoCo scene generated from our arm description (:func:`hs_robot.sim.scene.
  scene_xml`; its ``hand`` site is our grip anchor, to round-off);
- one ``FrameTask`` on the hand site (position cost 1, orientation cost 0), and for a target with
  a palm normal an ``AxisAlignTask`` turning the hand's palm-normal axis onto it (a finger
  direction adds a second one);
- a ``ConfigurationLimit`` (our joint limits, from the scene) and a ``VelocityLimit`` with our
  per-joint speed limits, so the box mink may move in is our feasible box;
- one QP per frame (``solve_ik`` with daqp), integrated over the frame period.

mink and daqp are the optional ``[peers]`` extra: :func:`available` says whether they import, and
:func:`missing_reason` what to install.
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.controllers import Controller, HandTarget, StepResult

FloatArray = npt.NDArray[np.float64]

#: The QP solver mink is run with (qpsolvers' name).
QP_SOLVER = "daqp"
#: Weight of a hand-direction task against the position task [m]: one unit of direction error
#: (a unit vectors' difference) costs as much as this much position error. Ours weigh the
#: directions in the position task's null space instead (position first).
DIRECTION_COST_M = 0.1
_ARM = "arm"  # the arm's name in the generated scene


def missing_reason() -> str | None:
    """Why the peer cannot run (a sentence naming what to install), or None if it can."""
    missing = [m for m in ("mink", QP_SOLVER) if importlib.util.find_spec(m) is None]
    if not missing:
        return None
    return (f"{' and '.join(missing)} not installed (pip install 'hs_robot[peers]' installs "
            f"mink and {QP_SOLVER})")


def available() -> bool:
    """True if mink and its QP solver import."""
    return missing_reason() is None


def version() -> str:
    """The installed mink's version string."""
    from importlib.metadata import version as dist_version

    return dist_version("mink")


class MinkController(Controller):
    """mink's differential IK on our arm: one QP per frame (see the module docstring).

    ``reachable`` is always True and ``stalled`` always False (mink judges neither);
    ``iterations`` is 1 (one QP).
    """

    name = "mink"

    def __init__(self, arm: ArmModel, *, direction_cost_m: float = DIRECTION_COST_M,
                 damping: float = 1e-12) -> None:
        """Set up mink on ``arm``; ``damping`` is solve_ik's Levenberg-Marquardt damping.

        The default damping is solve_ik's own.

        Raises:
            ModuleNotFoundError: mink or its QP solver is not installed (see :func:`available`).
        """
        super().__init__(arm)
        reason = missing_reason()
        if reason is not None:
            raise ModuleNotFoundError(reason)
        import mink

        from hs_robot.sim.scene import build_scene

        self._mink = mink
        self.model = build_scene({_ARM: arm})
        self.configuration = mink.Configuration(self.model)
        site = f"{_ARM}/hand"
        self._frame = mink.FrameTask(site, "site", position_cost=1.0, orientation_cost=0.0)
        hand = arm.description.hand
        cost = direction_cost_m
        self._normal = mink.AxisAlignTask(site, "site", axis=hand.palm_normal, cost=cost)
        self._finger = mink.AxisAlignTask(site, "site", axis=hand.finger_axis, cost=cost)
        speeds = {f"{_ARM}/{j}": float(v) for j, v in zip(arm.joint_names, arm.max_speed)}
        self._limits = [mink.ConfigurationLimit(self.model),
                        mink.VelocityLimit(self.model, speeds)]
        self._damping = damping
        # qpos addresses of our joints in the scene (the gripper joint stays where it is).
        self._adr = [int(self.model.joint(f"{_ARM}/{j}").qposadr[0]) for j in arm.joint_names]
        self._qpos = self.model.qpos0.copy()

    def solve(self, q: Sequence[float] | FloatArray, target: HandTarget | npt.ArrayLike,
              dt: float) -> StepResult:
        """One QP step toward ``target`` (a HandTarget or a position) from ``q`` over ``dt``."""
        if isinstance(target, HandTarget):
            position, normal, finger = target.position, target.normal, target.finger
        else:
            position, normal, finger = np.asarray(target, dtype=np.float64), None, None
        qpos = self._qpos
        qpos[self._adr] = q
        cfg = self.configuration
        cfg.update(qpos)
        self._frame.set_target(self._mink.SE3.from_translation(position))
        tasks: list[Any] = [self._frame]
        if normal is not None:
            self._normal.set_target(normal)
            tasks.append(self._normal)
        if finger is not None:
            self._finger.set_target(finger)
            tasks.append(self._finger)
        v = self._mink.solve_ik(cfg, tasks, dt, QP_SOLVER, damping=self._damping,
                                limits=self._limits)
        out = cfg.integrate(v, dt)[self._adr]
        hx, hy, hz = self.arm.chain(out.tolist()).hand
        px, py, pz = position.tolist()
        err = math.sqrt((px - hx) ** 2 + (py - hy) ** 2 + (pz - hz) ** 2)
        return StepResult(out, True, 1, err)
