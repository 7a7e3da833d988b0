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

Why it lags, and the two measures against it
--------------------------------------------
At 60 Hz the rule base's small-error gain, step / alpha = (speed(x) / x) * v * dt / range, is
1.25-1.46 for the 5 rad/s joints and 2.0-2.3 for the 8 rad/s ones (speed(x)/x = 1.8-2.1 for
|x| <= 0.3), so small errors hit the alignment cap: each joint is then dead-beat and a frame is
one coordinate-descent sweep. One sweep cannot settle coupled joints. In the default handshake
(mock backend) each hand trailed its target by 1.93 mm, 1.89 mm of it along the line between
the bases: the wrist flex carries the shake (0.044 rad per frame against 0.008 elbow, 0.006
lift) on a 0.115 m circle that changes the reach, and the elbow and shoulder steps only align
directions, leaving the reach to later frames. The two errors are mirrored, so ``complete`` was
their sum, 3.76 mm.

1. Velocity feed-forward (``feedforward``). A rate controller follows a moving target without
   lag only if it is told the speed: each frame starts from q + beta * (q - q_prev), the joints'
   own last increment, and the rule base corrects from there (the cap measures alignment from
   the predicted pose). beta = 1, the plain first-order predictor, lets the posture run away:
   the arm is redundant for these targets (the hand pitch is free, so shoulder lift, elbow and
   wrist flex share two position coordinates), motion along that redundancy creates no angular
   error anywhere and no rule ever opposes it, and under beta = 1 the posture is a double
   integrator of the sweep's bias. In the oriented 2 Hz test (tests/test_controllers.py) the
   wrist flex ran within 1 s from -0.63 to -0.24 rad, a posture where even the bare controller
   tracks at 2.1 mm, while without feed-forward it drifts slowly the other way (-1.1 rad after
   10 s, 1.0 mm there). With beta < 1 the redundant velocity decays by beta every frame (a
   single integrator again, as without feed-forward), while along the task the ramp error
   shrinks by (1 - beta). Measured (complete: ``shake_errors_mm`` complete mean, mock backend;
   track: ``hs-robot bench controllers`` mean error, position only, one substep):

   ====  ==========================  ==========================  ==========  ==========
   beta  fuzzy/fuzzy, 1 / 2 subst.   ccd/fuzzy, 1 / 2 subst.     track 2 Hz  track 4 Hz
   ====  ==========================  ==========================  ==========  ==========
   0.0   3.76 / 2.43                 1.83 / 1.31                 1.77        2.01
   0.5   2.85 / 1.28                 1.50 / 0.86                 1.49        1.60
   0.7   2.41 / 1.08                 1.41 / 0.84                 1.53        1.74
   0.9   1.99 / 0.81                 1.33 / 0.77                 1.95        2.87
   1.0   2.11 / 0.76                 1.44 / 0.76                 2.10        5.33
   ====  ==========================  ==========================  ==========  ==========

   0.7 (a velocity memory of 47 ms at 60 Hz) improves every figure. It fires only when the
   target moved and the frame period is unchanged, so static approaches are untouched.

2. Gain-consistent substeps (``substeps`` / ``oriented_substeps``). Splitting the frame into k
   substeps of dt / k with the same input range made tracking worse (2 Hz 1.77 -> 2.37 mm, lag
   0.2 -> 1.8 ms): the per-evaluation gain v * h / range halves with h, the 5 rad/s joints (pan,
   lift) fall to 0.63-0.73, below the cap, and the controller turns from dead-beat into the
   continuous rate controller it approximates, which lags by velocity / gain. A controller
   evaluated k times as often can take k times the gain, so each substep normalises the angular
   error by ``input_range_rad`` / k: a substep is the one-substep rule scaled by 1/k in error
   and in step, stays dead-beat on small errors, and the top speed per frame is unchanged.
   Targets with an orientation take 2 (their wrist joints serve two objectives, as in CCD): the
   oriented 2 Hz test falls from 1.30 to 0.79 mm, the handshake as in the table, at about 125 us
   per arm-frame (one substep 85 us; CCD's two sweeps 115 us). Position-only targets keep 1 for
   the benchmark's cost budget (two would give 2 Hz 0.90 mm, 4 Hz 1.40 mm, at ~100 us).
"""

from __future__ import annotations

import math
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
            / FarR fully true from ``sets.far`` times this on) when the rule base is evaluated
            once per frame; with k substeps each evaluation uses this / k.
        speed_scale: fraction of each joint's speed limit that the output universe's edge means.
        substeps: rule-base evaluations per joint per frame for position-only targets, each over
            dt / substeps.
        oriented_substeps: the same for targets with a hand orientation.
        feedforward: fraction of the last frame's joint increment carried into this frame
            (leaky velocity feed-forward), in [0, 1]; 0 turns it off.
        orientation_weight_m: length [m] that one unit of hand-direction error counts as in the
            wrist joints' angular error.
    """

    sets: FuzzySets = field(default_factory=FuzzySets)
    input_range_rad: float = 0.12
    speed_scale: float = 1.0
    substeps: int = 1
    oriented_substeps: int = 2
    feedforward: float = 0.7
    orientation_weight_m: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        src = "FuzzyConfig"
        if not isinstance(self.sets, FuzzySets):
            raise ConfigError(src, "sets", f"must be a FuzzySets, got {self.sets!r}")
        check_float(self.input_range_rad, src, "input_range_rad", lo=0.0, hi=3.2, lo_open=True)
        check_float(self.speed_scale, src, "speed_scale", lo=0.0, hi=1.0, lo_open=True)
        cm.check_int(self.substeps, src, "substeps", 1, 1000)
        cm.check_int(self.oriented_substeps, src, "oriented_substeps", 1, 1000)
        check_float(self.feedforward, src, "feedforward", lo=0.0, hi=1.0)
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
        self._steps: dict[tuple[float, int], Callable[[int, float], float]] = {}
        self._feedforward = cm.Predictor(gain=self.config.feedforward)

    def reset(self) -> None:
        self._feedforward.reset()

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
        """Normalised speed in [-1, 1] for an angular error ``alpha`` [rad] (one evaluation per
        frame)."""
        return self.curve(alpha * self._inv_range)

    def solve(
        self, q: Sequence[float] | FloatArray, target: HandTarget | npt.ArrayLike, dt: float
    ) -> StepResult:
        frame = cm.begin(self.arm, q, target, dt)
        cfg = self.config
        oriented = frame.normal is not None or frame.finger is not None
        joints = cm.joint_order(self.arm, oriented)
        wo = cfg.orientation_weight_m ** 2
        k = cfg.oriented_substeps if oriented else cfg.substeps
        step = self._step_for(frame.dt, k)
        qs = self._feedforward.guess(frame)
        done = 0
        while True:
            hand, moved = cm.sweep(self.arm, frame, qs, joints, self._wrist, wo, self._eps,
                                   step)
            done += 1
            if done >= k or (math.dist(hand, frame.position) <= cfg.tolerance_m
                             and (not oriented or moved < 1e-6)):
                break
        result = cm.finish(self.arm, frame, qs, done, cfg.reach_tolerance_m, hand=hand)
        self._feedforward.update(frame)
        return result
