"""Warm start of the iterative solvers from the last joint increments."""

from __future__ import annotations

from hs_robot.arm.floatmath import Vec3
from hs_robot.controllers.frame import Frame


class Predictor:
    """Joint-space predictor that warm-starts an iterative solver when the target moves.

    Between frames of a smoothly moving target the last joint increment is the best guess of the
    next one: the start is q + gain * (q - q_prev) (a first-order predictor at gain 1; the
    solver then corrects from there; below 1 it leaks, see the fuzzy controller). With
    ``curvature`` c the change of the increment is carried on too,
    q + gain * (q - q_prev) + c * ((q - q_prev) - (q_prev - q_prev2)): at c = 1 a quadratic
    extrapolation, whose error is third order in the frame period instead of second (for a 2 Hz,
    35 mm oscillation at 60 Hz about 0.3 mm instead of 1.5 mm). It only fires when the target
    moved and the frame period is unchanged, so static targets and planning loops (large dt,
    constant target) run the plain solver; the curvature term needs two such frames in a row.
    """

    def __init__(self, gain: float = 1.0, curvature: float = 0.0) -> None:
        """A predictor carrying ``gain`` of the last increment and ``curvature`` of its change."""
        self.gain = gain
        self.curvature = curvature
        self.reset()

    def reset(self) -> None:
        """Forget the previous frames."""
        self._q: list[float] | None = None
        self._q2: list[float] | None = None  # the frame before, if it moved the same way
        self._target: Vec3 | None = None
        self._dt = 0.0

    def guess(self, frame: Frame) -> list[float]:
        """Start iterate for this frame (inside the frame's box)."""
        q = frame.q
        prev = self._q
        gain = self.gain
        if (gain == 0.0 or prev is None or self._target == frame.position
                or abs(frame.dt - self._dt) > 1e-6 * self._dt):
            return list(q)
        guess: list[float] = []
        prev2 = self._q2
        if prev2 is not None and self.curvature != 0.0:
            c = self.curvature
            for x, p, p2, a, b in zip(q, prev, prev2, frame.lo, frame.hi):
                y = x + gain * (x - p) + c * ((x - p) - (p - p2))
                guess.append(a if y < a else b if y > b else y)
            return guess
        for x, p, a, b in zip(q, prev, frame.lo, frame.hi):
            y = 2.0 * x - p if gain == 1.0 else x + gain * (x - p)
            guess.append(a if y < a else b if y > b else y)
        return guess

    def update(self, frame: Frame) -> None:
        """Remember this frame (call once the step has succeeded)."""
        moving = (self._q is not None and self._target != frame.position
                  and abs(frame.dt - self._dt) <= 1e-6 * self._dt)
        self._q2 = self._q if moving else None
        self._q = frame.q
        self._target = frame.position
        self._dt = frame.dt
