"""What the solvers read from an arm on every step, worked out once per :class:`ArmModel`.

The facts are kept in a :class:`weakref.WeakKeyDictionary` keyed by the arm: an arm's entry goes
when the arm does, so running controllers on many arms (one pair per handshake run) does not
keep them alive.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

from hs_robot.arm import ArmModel
from hs_robot.arm.floatmath import Vec3, cross, dot


@dataclass(frozen=True)
class ArmFacts:
    """Per-arm constants of the solvers, as plain floats.

    Attributes:
        limits: per joint (lower, upper) [rad].
        lower: the lower limits [rad].
        upper: the upper limits [rad].
        max_speed: per-joint speed limits [rad/s].
        all_joints: every joint index, from the hand back to the base.
        hand_joints: the same without the last joint when the grip anchor lies on its axis (a
            roll about the forearm): the joints that can move the hand.
        hand_mask: per joint index, True if it is one of ``hand_joints``.
        wrist: indices of the joints after the elbow (they carry the hand orientation).
        fixed_shoulder: the shoulder point [m] if no joint angle moves it (it lies on the first
            joint's axis), else None: then the arm's reach is a fixed sphere about it.
    """

    limits: tuple[tuple[float, float], ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    max_speed: tuple[float, ...]
    all_joints: tuple[int, ...]
    hand_joints: tuple[int, ...]
    hand_mask: tuple[bool, ...]
    wrist: frozenset[int]
    fixed_shoulder: Vec3 | None


_FACTS: weakref.WeakKeyDictionary[ArmModel, ArmFacts] = weakref.WeakKeyDictionary()


def arm_facts(arm: ArmModel) -> ArmFacts:
    """The solver constants of ``arm`` (computed on first use, then kept with the arm)."""
    facts = _FACTS.get(arm)
    if facts is None:
        facts = _compute(arm)
        _FACTS[arm] = facts
    return facts


def joint_order(arm: ArmModel, oriented: bool) -> tuple[int, ...]:
    """Joint indices from the hand back to the base, for the solvers' sweeps and Jacobians.

    Without an orientation task the joints that cannot move the hand are left out
    (:attr:`ArmFacts.hand_joints`).
    """
    facts = arm_facts(arm)
    return facts.all_joints if oriented else facts.hand_joints


def _compute(arm: ArmModel) -> ArmFacts:
    d = arm.description
    lower: list[float] = arm.limits[:, 0].tolist()
    upper: list[float] = arm.limits[:, 1].tolist()
    speed: list[float] = arm.max_speed.tolist()
    order = list(range(arm.n - 1, -1, -1))
    anchor = d.hand.grip_anchor
    roll = cross(anchor, d.joints[-1].axis)
    if math.sqrt(dot(roll, roll)) <= 1e-12 * max(1.0, math.sqrt(dot(anchor, anchor))):
        hand_joints = tuple(order[1:])
    else:
        hand_joints = tuple(order)
    elbow = arm.joint_names.index(d.elbow_joint)
    shoulder: Vec3 | None = None
    if arm.n > 1:
        off = cross(d.joints[1].origin, d.joints[0].axis)
        if math.sqrt(dot(off, off)) < 1e-12:
            p = arm.chain([0.0] * arm.n).positions[1]
            shoulder = (p[0], p[1], p[2])
    return ArmFacts(
        limits=tuple(zip(lower, upper)),
        lower=tuple(lower),
        upper=tuple(upper),
        max_speed=tuple(speed),
        all_joints=tuple(order),
        hand_joints=hand_joints,
        hand_mask=tuple(i in hand_joints for i in range(arm.n)),
        wrist=frozenset(range(elbow + 1, arm.n)),
        fixed_shoulder=shoulder,
    )
