"""Global reach: when local descent stalls on a static target, move to a posture found globally.

Every controller here descends locally, frame by frame. Toward a static target that descent can
stall short of it against the joint limits (a local minimum of the distance), although the arm
could reach it in another posture. :class:`GlobalReach` watches each step's result:

1. **Stall.** For a static target (the same position as the frame before) it keeps the best
   error so far; a step that is at a local minimum (``StepResult.stalled``), or
   :data:`PATIENCE_FRAMES` frames without a new best by :data:`PROGRESS`, count as a stall.
2. **Search.** It then asks :func:`~hs_robot.controllers.posture.goal_posture` for the joint
   angles that reach the target (or come closest), quickest to reach from where the arm is.
   That search also decides ``reachable``: the target is in the workspace if the posture's
   residual is within the controller's ``reach_tolerance_m``.
3. **Path.** If that posture is clearly closer than where the descent stalled (below half its
   error, or within the tolerance), the following frames move there along a straight line in
   joint space at the speed caps (all joints arriving together), each step inside the frame's
   feasible box (and through the shared clamp, :func:`~hs_robot.controllers.frame.finish`).
   When the arm arrives, or the target moves, local descent takes over again.

A moving target never starts a search by lack of progress (the error is then a tracking lag);
a local minimum against a moving target does, for ``reachable``, at most once every
:data:`PATIENCE_FRAMES` frames (the verdict of the last search stands in between). A search
costs about a millisecond.
"""

from __future__ import annotations

from hs_robot.arm import ArmModel
from hs_robot.arm.floatmath import Vec3
from hs_robot.controllers.base import Controller, StepResult
from hs_robot.controllers.frame import Frame
from hs_robot.controllers.posture import Posture, goal_posture, polisher

#: Frames without a new best error toward a static target that count as a stall.
PATIENCE_FRAMES = 8
#: A new best error must be below this fraction of the previous best.
PROGRESS = 0.995
#: A path starts when the goal posture's residual is below this fraction of the stalled error.
BETTER = 0.5


class GlobalReach:
    """Stall watch, goal-posture search and joint-space path for one controller.

    Attributes:
        goal: the goal posture [rad] while a path to it is under way, else None.
    """

    def __init__(self, arm: ArmModel, reach_tolerance_m: float) -> None:
        """Global reach for ``arm``; a goal within ``reach_tolerance_m`` [m] is reachable."""
        self.arm = arm
        self.tolerance = reach_tolerance_m
        self._polisher: Controller | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the target, the posture found and any path under way."""
        self._key: Vec3 | None = None  # the target position being watched
        self._best = 0.0
        self._since = 0
        self._posture: Posture | None = None  # goal posture for _key, once searched
        self.goal: list[float] | None = None  # the path's end while one is under way
        self._paths = 0
        self._verdict: bool | None = None  # reachable, by the last search
        self._age = 0  # frames since that search

    def path_step(self, frame: Frame) -> list[float] | None:
        """This frame's point on the path to the goal posture, or None (no path, or it ended).

        The step goes from the frame's start angles straight toward the goal, scaled so that no
        joint leaves the feasible box (the box is the speed cap around the start, within the
        limits): the path is a straight line in joint space at the speed of its slowest joint.
        """
        goal = self.goal
        if goal is None:
            return None
        if frame.position != self._key:
            self.goal = None
            return None
        q = frame.q
        s = 1.0
        for x, g, a, b in zip(q, goal, frame.lo, frame.hi):
            d = g - x
            if d > 0.0 and x + d > b:
                s = min(s, (b - x) / d)
            elif d < 0.0 and x + d < a:
                s = min(s, (a - x) / d)
        if s >= 1.0:
            self.goal = None  # arrives this frame; local descent takes over next frame
            return list(goal)
        return [x + s * (g - x) for x, g in zip(q, goal)]

    def judge(self, frame: Frame, result: StepResult) -> StepResult:
        """Watch ``result`` for a stall; search, start a path and set ``reachable`` as needed.

        Args:
            frame: the step's frame.
            result: the step's result (``reachable`` from the reach sphere, ``stalled`` from
                the local-minimum test of :func:`~hs_robot.controllers.frame.finish`).
        """
        err = result.position_error_m
        if err <= self.tolerance and self.goal is None:
            self._key = None  # reached: nothing to watch
            return result
        key = frame.position
        if key != self._key:
            self._key = key
            self._best = err
            self._since = 0
            self._posture = None
            self._paths = 0
            static = False
        else:
            static = True
            if err < PROGRESS * self._best:
                self._best = err
                self._since = 0
            else:
                self._since += 1
        if err <= self.tolerance or not result.reachable:
            return result  # reached on the way to the goal, or beyond the reach sphere
        if self.goal is not None:  # on the way to the goal posture
            assert self._posture is not None
            return result._replace(reachable=self._posture.residual_m <= self.tolerance)
        if not (result.stalled or (static and self._since >= PATIENCE_FRAMES)):
            return result
        posture = self._posture
        if posture is None:
            if not static and self._verdict is not None and self._age < PATIENCE_FRAMES:
                # A moving target: the verdict of a search at most PATIENCE_FRAMES ago stands.
                self._age += 1
                return result._replace(reachable=self._verdict)
            if self._polisher is None:
                self._polisher = polisher(self.arm)
            posture = goal_posture(self.arm, key, result.q.tolist(), self._polisher)
            self._posture = posture
            self._verdict = posture.residual_m <= self.tolerance
            self._age = 0
        reachable = posture.residual_m <= self.tolerance
        if (static and self._paths == 0
                and (reachable or posture.residual_m < BETTER * err)
                and posture.residual_m < err):
            self.goal = posture.q
            self._paths += 1
            return result._replace(reachable=reachable, stalled=False)
        return result._replace(reachable=reachable)
