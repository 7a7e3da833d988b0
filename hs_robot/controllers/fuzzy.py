"""Fuzzy-logic joint controllers (paper section 6.2, configuration 3).

A fuzzy controller is attached to every joint. Its input is the joint's *angular error*
alpha_i: the rotation about the joint's axis between the target and the hand, seen from the
joint (the negative of the CCD angle, computed the same geometric way; wrist joints also weigh
the palm-normal / finger-direction errors). The rule base of :mod:`fuzzy_logic` turns
alpha_i / ``input_range_rad`` into a speed, a fraction of the joint's speed limit, and the joint
moves at that speed for the (sub)step. The controller is reactive: it needs no motion path and
approaches static targets by itself.

Joints are updated one after the other from the hand to the base, each seeing the hand where the
previous ones left it (all joints stepping at once on the same error overshoot together). A joint
never turns past the angle that would align the hand (|step| <= |alpha|), which keeps the loop
stable for any frame period.

Against the lag of a rate controller on a moving target it has two measures, both tuned on the
handshake and the tracking benchmark (the measurements are in docs/controllers.md):

1. Velocity feed-forward (``feedforward``): each frame starts from q + beta * (q - q_prev), the
   joints' own last increment, and the rule base corrects from there. beta < 1 (a leak) keeps the
   redundant posture from running away, which beta = 1 lets it do; it fires only when the target
   moved and the frame period is unchanged, so static approaches are untouched.
2. Gain-consistent substeps (``substeps`` / ``oriented_substeps``): with k substeps each
   evaluation normalises the angular error by ``input_range_rad`` / k, so a substep is the
   one-substep rule scaled by 1/k in error and in step and stays dead-beat on small errors; the
   top speed per frame is unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.config import check_float, check_int
from hs_robot.controllers.arm_facts import arm_facts, joint_order
from hs_robot.controllers.config import SolverConfig, build_config
from hs_robot.controllers.frame import Frame
from hs_robot.controllers.fuzzy_logic import FuzzySets, SpeedCurve
from hs_robot.controllers.solver import Iterate, IterativeController
from hs_robot.controllers.sweep import sweep
from hs_robot.errors import ConfigError

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FuzzyConfig(SolverConfig):
    """Fuzzy controller parameters.

    Attributes:
        sets: membership-function shapes (:class:`FuzzySets`).
        input_range_rad: angular error [rad] that maps to the edge of the input universe (FarL
            / FarR fully true from ``sets.far`` times this on) when the rule base is evaluated
            once per frame; with k substeps each evaluation uses this / k.
        speed_scale: fraction of each joint's speed limit that the output universe's edge means.
        substeps: rule-base evaluations per joint per frame for position-only targets, each over
            dt / substeps.
        oriented_substeps: the same for targets with a hand orientation.
        feedforward: fraction of the last frame's joint increment carried into this frame
            (leaky velocity feed-forward), in [0, 1]; 0 turns it off.
        feedforward_curvature: fraction of the change of that increment carried on too, in
            [0, 1] (a second-order feed-forward).
        orientation_weight_m: length [m] that one unit of hand-direction error counts as in the
            wrist joints' angular error.
    """

    sets: FuzzySets = field(default_factory=FuzzySets)
    input_range_rad: float = 0.12
    speed_scale: float = 1.0
    substeps: int = 2
    oriented_substeps: int = 3
    feedforward: float = 0.9
    feedforward_curvature: float = 0.7
    orientation_weight_m: float = 0.1

    def __post_init__(self) -> None:
        """Validate the fields; ConfigError names the field and its valid range."""
        super().__post_init__()
        src = "FuzzyConfig"
        if not isinstance(self.sets, FuzzySets):
            raise ConfigError(src, "sets", f"must be a FuzzySets, got {self.sets!r}")
        check_float(self.input_range_rad, src, "input_range_rad", lo=0.0, hi=3.2, lo_open=True)
        check_float(self.speed_scale, src, "speed_scale", lo=0.0, hi=1.0, lo_open=True)
        check_int(self.substeps, src, "substeps", lo=1, hi=1000)
        check_int(self.oriented_substeps, src, "oriented_substeps", lo=1, hi=1000)
        check_float(self.feedforward, src, "feedforward", lo=0.0, hi=1.0)
        check_float(self.feedforward_curvature, src, "feedforward_curvature", lo=0.0, hi=1.0)
        check_float(self.orientation_weight_m, src, "orientation_weight_m", lo=0.0, hi=10.0)


class FuzzyController(IterativeController):
    """Per-joint fuzzy-logic controller (``"fuzzy"``); parameters: see :class:`FuzzyConfig`.

    Every frame starts from the feed-forward guess (the warm start with gain ``feedforward``).
    """

    name = "fuzzy"
    config: FuzzyConfig

    def __init__(self, arm: ArmModel, config: FuzzyConfig | None = None,
                 **params: Any) -> None:
        """A fuzzy controller for ``arm``: ``config`` (or the defaults), ``params`` overriding."""
        cfg = build_config(FuzzyConfig, config, params, "fuzzy controller")
        super().__init__(arm, warm_start_gain=cfg.feedforward,
                         warm_start_curvature=cfg.feedforward_curvature)
        self.config = cfg
        self.curve = SpeedCurve(self.config.sets)
        self._wrist = arm_facts(arm).wrist
        self._eps = 1e-12 * arm.reach * arm.reach
        self._speed: list[float] = (arm.max_speed * self.config.speed_scale).tolist()
        self._inv_range = 1.0 / self.config.input_range_rad
        self._steps: dict[tuple[float, int], Callable[[int, float], float]] = {}

    def _step_for(self, dt: float, substeps: int) -> Callable[[int, float], float]:
        """The per-joint step rule for one of ``substeps`` substeps of a ``dt`` frame (cached).

        Over h = dt / substeps with the input normalised by input_range_rad / substeps, the
        rule is the one-substep rule scaled by 1 / substeps in both error and step.
        """
        key = (dt, substeps)
        rule = self._steps.get(key)
        if rule is None:
            curve = self.curve
            inv_range = self._inv_range * substeps
            h = dt / substeps
            gains = [v * h for v in self._speed]  # rad per unit normalised speed

            def rule(i: int, theta: float) -> float:
                # theta is the CCD angle; the angular error is -theta. Never turn past alignment.
                d = curve(-theta * inv_range) * gains[i]
                return d if abs(d) < abs(theta) else theta

            if len(self._steps) >= 8:  # frame periods vary only in planning and tests
                self._steps.clear()
            self._steps[key] = rule
        return rule

    def speed(self, alpha: float) -> float:
        """Normalised speed in [-1, 1] for an angular error ``alpha`` [rad].

        One evaluation per frame (no substeps).
        """
        return self.curve(alpha * self._inv_range)

    def _iterate(self, frame: Frame, q: list[float]) -> Iterate:
        """Rule-base sweeps, one per substep.

        They stop once the hand is on the target (and, with an orientation, the joints stop
        moving) or the substeps are spent.
        """
        cfg = self.config
        oriented = frame.oriented
        joints = joint_order(self.arm, oriented)
        weight = cfg.orientation_weight_m ** 2
        substeps = cfg.oriented_substeps if oriented else cfg.substeps
        rule = self._step_for(frame.dt, substeps)
        done = 0
        while True:
            hand, moved = sweep(self.arm, frame, q, joints, self._wrist, weight, self._eps, rule)
            done += 1
            if done >= substeps or (math.dist(hand, frame.position) <= cfg.tolerance_m
                                    and (not oriented or moved < 1e-6)):
                break
        return Iterate(q, done, hand=hand)
