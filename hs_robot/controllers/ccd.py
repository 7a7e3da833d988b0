"""Cyclic coordinate descent IK (paper section 6.1, configuration 2).

One sweep visits the joints from the hand back to the base; each joint turns by the angle about
its own axis that best aligns the hand with the target (Wang & Chen 1991; the closed form is in
:func:`hs_robot.controllers.sweep.sweep`), clamped to this frame's feasible box.
Visiting tip-to-base means a joint's own position and axis are not changed by the joints visited
before it in the sweep, so one forward-kinematics pass per sweep suffices: the hand (and palm
directions) are carried along by exact rigid rotations.

Orientation: for the wrist joints (those after the elbow) the objective also rewards turning the
palm normal / finger direction onto the desired ones, weighted by ``orientation_weight_m``
squared. The shoulder and elbow joints keep pure position objectives, so at the fixed point the
position is exact and the wrist settles on the best orientation: position has priority.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.arm.floatmath import Vec3
from hs_robot.config import check_float, check_int
from hs_robot.controllers.arm_facts import arm_facts, joint_order
from hs_robot.controllers.config import SolverConfig, build_config, check_bool
from hs_robot.controllers.frame import Frame
from hs_robot.controllers.solver import Iterate, IterativeController
from hs_robot.controllers.sweep import sweep

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CCDConfig(SolverConfig):
    """CCD parameters.

    Attributes:
        sweeps: maximum tip-to-base sweeps per frame for position-only targets.
        oriented_sweeps: the same for targets with a hand orientation: the wrist joints then
            serve two objectives and one sweep leaves them behind (docs/controllers.md).
        orientation_weight_m: length [m] that one unit of hand-direction error counts as in the
            wrist joints' objective (compared with the position error [m]).
        predict: warm-start each frame from the last joint increments while the target moves
            (the sweeps then correct from where the arm is heading).
        predict_gain: fraction of the last increment the warm start carries on, in [0, 1];
            below 1 it leaks, so motion along the arm's redundancy (which no sweep opposes)
            decays instead of running away (docs/controllers.md).
        predict_curvature: fraction of the change of the increment carried on too, in [0, 1]
            (second-order prediction).
    """

    sweeps: int = 2
    oriented_sweeps: int = 3
    orientation_weight_m: float = 0.1
    predict: bool = True
    predict_gain: float = 0.9
    predict_curvature: float = 0.7

    def __post_init__(self) -> None:
        """Validate the fields; ConfigError names the field and its valid range."""
        super().__post_init__()
        src = "CCDConfig"
        check_int(self.sweeps, src, "sweeps", lo=1, hi=1000)
        check_int(self.oriented_sweeps, src, "oriented_sweeps", lo=1, hi=1000)
        check_float(self.orientation_weight_m, src, "orientation_weight_m", lo=0.0, hi=10.0)
        check_bool(self.predict, src, "predict")
        check_float(self.predict_gain, src, "predict_gain", lo=0.0, hi=1.0)
        check_float(self.predict_curvature, src, "predict_curvature", lo=0.0, hi=1.0)


class CCDController(IterativeController):
    """Cyclic-coordinate-descent IK controller (``"ccd"``); see :class:`CCDConfig`."""

    name = "ccd"
    config: CCDConfig

    def __init__(self, arm: ArmModel, config: CCDConfig | None = None, **params: Any) -> None:
        """A CCD controller for ``arm``: ``config`` (or the defaults), ``params`` overriding."""
        cfg = build_config(CCDConfig, config, params, "ccd controller")
        super().__init__(arm, warm_start_gain=cfg.predict_gain,
                         warm_start_curvature=cfg.predict_curvature)
        self.config = cfg
        self._wrist = arm_facts(arm).wrist
        self._eps = 1e-12 * arm.reach * arm.reach

    def _warm_start(self, frame: Frame) -> bool:
        return self.config.predict

    def _iterate(self, frame: Frame, q: list[float]) -> Iterate:
        """Tip-to-base sweeps in plain floats.

        They stop once the hand is on the target (and, with an orientation, the sweeps no longer
        move the joints) or the sweep budget is spent.
        """
        cfg = self.config
        oriented = frame.oriented
        # Position-only targets skip joints that cannot move the hand (e.g. a roll about it).
        joints = joint_order(self.arm, oriented)
        weight = cfg.orientation_weight_m ** 2
        tx, ty, tz = frame.position
        tol_sq = cfg.tolerance_m * cfg.tolerance_m
        hand: Vec3 = (0.0, 0.0, 0.0)
        its = 0
        sweeps = cfg.oriented_sweeps if oriented else cfg.sweeps
        while its < sweeps:
            hand, moved = sweep(self.arm, frame, q, joints, self._wrist, weight, self._eps)
            its += 1
            ex, ey, ez = tx - hand[0], ty - hand[1], tz - hand[2]
            if ex * ex + ey * ey + ez * ez <= tol_sq and (not oriented or moved < 1e-6):
                break
        return Iterate(q, its, hand=hand)
