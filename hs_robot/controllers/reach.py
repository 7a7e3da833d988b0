"""Reach: is a target beyond the reach sphere, and has the hand stalled short of it?

:func:`beyond_reach` is the cheap half of reachability: a target outside the reach sphere (for an
arm whose shoulder no joint moves) is out of the workspace. :func:`stalled` tells a local
minimum: the hand rests where no joint, within its limits, can bring it closer.
:func:`hs_robot.controllers.frame.finish` applies both to every step; whether a target inside
the sphere lies in the workspace is decided by the global search
(:mod:`hs_robot.controllers.global_reach`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from hs_robot.arm import ArmModel, Chain
from hs_robot.arm.floatmath import Vec3, cross, dot
from hs_robot.controllers.arm_facts import ArmFacts, arm_facts

#: Below this |J^T e| / (|e| * reach) the hand is at a local minimum of the distance to the target
#: (stretched out, or pressed against joint limits): no joint can bring it closer.
STALL_RATIO = 1e-3


def beyond_reach(arm: ArmModel, target: Vec3) -> bool:
    """True if ``target`` [m] lies outside the fixed reach sphere (False without one)."""
    shoulder = arm_facts(arm).fixed_shoulder
    return shoulder is not None and math.dist(shoulder, target) > arm.reach


def inside_reach(arm: ArmModel, target: Vec3, margin: float,
                 facts: ArmFacts | None = None) -> Vec3:
    """``target``, or if it lies beyond the reach sphere the sphere's nearest point.

    That point is pulled ``margin`` [fraction of the reach] inside. A target within the sphere
    is returned unchanged (it may be reachable, however close to the surface), as it is when
    the shoulder moves with the joints (no fixed sphere). ``facts`` are ``arm_facts(arm)`` if
    the caller keeps them.
    """
    shoulder = (facts or arm_facts(arm)).fixed_shoulder
    if shoulder is None:
        return target
    dx, dy, dz = target[0] - shoulder[0], target[1] - shoulder[1], target[2] - shoulder[2]
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    if d <= arm.reach:
        return target
    k = arm.reach * (1.0 - margin) / d
    return (shoulder[0] + dx * k, shoulder[1] + dy * k, shoulder[2] + dz * k)


def stalled(arm: ArmModel, chain: Chain, q: Sequence[float], e: Vec3, err: float) -> bool:
    """True if no joint, within its limits, can bring the hand closer to the target.

    The target is then either outside the reach sphere or behind the joint limits: the hand sits
    at a local minimum of the distance (the gradient J^T e, with joints pushing against a limit
    removed, vanishes).

    Args:
        arm: the arm.
        chain: forward kinematics at ``q``.
        q: joint angles [rad].
        e: target minus hand [m].
        err: |e| [m].
    """
    shoulder = chain.positions[1] if len(chain.positions) > 1 else chain.positions[0]
    t = (chain.hand[0] + e[0], chain.hand[1] + e[1], chain.hand[2] + e[2])
    if math.dist(shoulder, t) > arm.reach:
        return True
    facts = arm_facts(arm)
    h = chain.hand
    grad_sq = 0.0
    for p, w, x, a, b in zip(chain.positions, chain.axes, q, facts.lower, facts.upper):
        gi = dot(cross(w, (h[0] - p[0], h[1] - p[1], h[2] - p[2])), e)
        if (gi > 0.0 and x >= b - 1e-9) or (gi < 0.0 and x <= a + 1e-9):
            continue
        grad_sq += gi * gi
    return math.sqrt(grad_sq) < STALL_RATIO * err * arm.reach
