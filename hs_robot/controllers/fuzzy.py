"""Fuzzy-logic joint controllers (paper section 6.2, configuration 3).

A fuzzy controller is attached to every joint. Its input is the joint's *angular error*
alpha_i: the rotation about the joint's axis between the target and the hand, seen from the
joint (the negative of the CCD angle, computed the same geometric way; wrist joints also weigh
the palm-normal / finger-direction errors). The rule base of :mod:`fuzzy_logic` turns
alpha_i / ``input_range_rad`` into a speed, a fraction of the joint's speed limit, and the joint
moves at that speed for the (sub)step. The controller is reactive: it needs no motion path and
approaches static targets by itself.

Joints are updated one after the other from the hand to the base, each seeing the hand where the
previous ones left it (the reference notes of this project: all joints stepping at once on the
same error overshoot together). A joint never turns past the angle that would align the hand
(|step| <= |alpha|), which keeps the loop stable for any frame period.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.config import check_float
from hs_robot.controllers import _common as cm
from hs_robot.controllers.base import Controller, HandTarget, StepResult
from hs_robot.controllers.fuzzy_logic import FuzzySets, SpeedCurve
from hs_robot.errors import ConfigError

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FuzzyConfig(cm.SolverConfig):
    """Fuzzy controller parameters.

    Attributes:
        sets: membership-function shapes (:class:`FuzzySets`).
        input_range_rad: angular error [rad] that maps to the edge of the input universe (FarL
            / FarR fully true from ``sets.far`` times this on).
        speed_scale: fraction of each joint's speed limit that the output universe's edge means.
        substeps: rule-base evaluations per joint per frame, each over dt / substeps.
        orientation_weight_m: length [m] that one unit of hand-direction error counts as in the
            wrist joints' angular error.
    """

    sets: FuzzySets = field(default_factory=FuzzySets)
    input_range_rad: float = 0.12
    speed_scale: float = 1.0
    substeps: int = 1
    orientation_weight_m: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        src = "FuzzyConfig"
        if not isinstance(self.sets, FuzzySets):
            raise ConfigError(src, "sets", f"must be a FuzzySets, got {self.sets!r}")
        check_float(self.input_range_rad, src, "input_range_rad", lo=0.0, hi=3.2, lo_open=True)
        check_float(self.speed_scale, src, "speed_scale", lo=0.0, hi=1.0, lo_open=True)
        cm.check_int(self.substeps, src, "substeps", 1, 1000)
        check_float(self.orientation_weight_m, src, "orientation_weight_m", lo=0.0, hi=10.0)


class FuzzyController(Controller):
    """Per-joint fuzzy-logic controller (``"fuzzy"``); parameters: see :class:`FuzzyConfig`."""

    name = "fuzzy"

    def __init__(self, arm: ArmModel, config: FuzzyConfig | None = None,
                 **params: Any) -> None:
        super().__init__(arm)
        self.config = cm.build_config(FuzzyConfig, config, params, "fuzzy controller")
        self.curve = SpeedCurve(self.config.sets)
        self._wrist = cm.wrist_joints(arm)
        self._eps = 1e-12 * arm.reach * arm.reach
        self._speed: list[float] = (arm.max_speed * self.config.speed_scale).tolist()
        self._inv_range = 1.0 / self.config.input_range_rad
        self._cached_h = -1.0
        self._cached_step: Callable[[int, float], float] = lambda i, theta: theta

    def _step_for(self, h: float) -> Callable[[int, float], float]:
        """The per-joint step rule for a substep of ``h`` seconds (cached for the last h)."""
        if self._cached_h != h:
            curve = self.curve
            inv_range = self._inv_range
            gains = [v * h for v in self._speed]  # rad per unit normalised speed

            def step(i: int, theta: float) -> float:
                # theta is the CCD angle; the angular error is -theta. Never turn past alignment.
                d = curve(-theta * inv_range) * gains[i]
                return d if abs(d) < abs(theta) else theta

            self._cached_h = h
            self._cached_step = step
        return self._cached_step

    def speed(self, alpha: float) -> float:
        """Normalised speed in [-1, 1] for an angular error ``alpha`` [rad]."""
        return self.curve(alpha * self._inv_range)

    def solve(
        self, q: Sequence[float] | FloatArray, target: HandTarget | npt.ArrayLike, dt: float
    ) -> StepResult:
        frame = cm.begin(self.arm, q, target, dt)
        cfg = self.config
        oriented = frame.normal is not None or frame.finger is not None
        joints = cm.joint_order(self.arm, oriented)
        wo = cfg.orientation_weight_m ** 2
        step = self._step_for(frame.dt / cfg.substeps)
        qs = list(frame.q)
        hand: cm.Vec3 = (0.0, 0.0, 0.0)
        for _ in range(cfg.substeps):
            hand, _moved = cm.sweep(self.arm, frame, qs, joints, self._wrist, wo, self._eps,
                                    step)
        return cm.finish(self.arm, frame, qs, cfg.substeps, cfg.reach_tolerance_m, hand=hand)
