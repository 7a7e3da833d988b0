"""The coordinate-wise sweep shared by CCD and the fuzzy controller.

One pass visits the joints from the hand back to the base and turns each about its own axis by
the angle that best aligns the hand with the target (Wang & Chen 1991): CCD takes that angle,
the fuzzy controller's angular error is its negative and its rule base decides the step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from hs_robot.arm import ArmModel
from hs_robot.arm.floatmath import Vec3, cross, dot, rotate
from hs_robot.controllers.frame import Frame


def sweep(arm: ArmModel, frame: Frame, q: list[float], joints: Sequence[int],
          wrist: frozenset[int], weight: float, eps: float,
          step: Callable[[int, float], float] | None = None) -> tuple[Vec3, float]:
    """One pass over ``joints`` (tip to base), updating ``q`` in place.

    For each joint, theta is the angle about its unit axis w that best turns the hand onto the
    target: it maximises sum_k c_k a_k . R(theta) b_k over (weight, wanted, current) pairs -- the
    vectors from the joint to target and hand (weight 1) and, for the ``wrist`` joints, the
    wanted and current palm normal / finger direction (weight ``weight`` [m^2]). The maximiser
    is theta = atan2(S, C) with S = sum c a . (w x b) and C = sum c (a . b - (a . w)(b . w));
    with the position pair alone it is the classic CCD angle. It is 0 when |(S, C)| <= ``eps``
    (the hand on the axis). The joint then turns by ``step(i, theta)`` (theta itself when None),
    clamped into the frame's box. Visiting tip to base keeps each joint's position and axis from
    the one forward-kinematics pass valid; the hand and its directions are carried along by
    exact rotations.

    Args:
        arm: the arm.
        frame: this step's frame (target and feasible box).
        q: joint angles [rad], updated in place.
        joints: the joints to visit, tip to base (:func:`~hs_robot.controllers.arm_facts.
            joint_order`).
        wrist: the joints that also serve the orientation task.
        weight: weight of the orientation pairs [m^2].
        eps: |(S, C)| below which a joint is left alone [m^2].
        step: the joint's turn for its CCD angle, or None for the angle itself.

    Returns:
        (hand position at the new q [m], largest |joint change| [rad]).
    """
    chain = arm.chain(q)
    hand = chain.hand
    tx, ty, tz = frame.position
    want_n, want_f = frame.normal, frame.finger
    oriented = want_n is not None or want_f is not None
    nrm, fng = arm.hand_rotation_axes(chain.rotation) if oriented else (hand, hand)
    lo, hi = frame.lo, frame.hi
    positions, axes = chain.positions, chain.axes
    hx, hy, hz = hand
    moved = 0.0
    for i in joints:
        px, py, pz = positions[i]
        w = axes[i]
        wx, wy, wz = w
        ux, uy, uz = hx - px, hy - py, hz - pz
        vx, vy, vz = tx - px, ty - py, tz - pz
        # The position pair, inline: this is the hot path.
        wux, wuy, wuz = wy * uz - wz * uy, wz * ux - wx * uz, wx * uy - wy * ux  # w x u
        wu = ux * wx + uy * wy + uz * wz
        s_sum = vx * wux + vy * wuy + vz * wuz
        c_sum = vx * ux + vy * uy + vz * uz - (vx * wx + vy * wy + vz * wz) * wu
        if oriented and i in wrist:
            for want, now in ((want_n, nrm), (want_f, fng)):
                if want is not None:
                    s_sum += weight * dot(want, cross(w, now))
                    c_sum += weight * (dot(want, now) - dot(want, w) * dot(now, w))
        if s_sum * s_sum + c_sum * c_sum <= eps * eps:
            continue
        theta = math.atan2(s_sum, c_sum)
        if step is not None:
            theta = step(i, theta)
        x = q[i] + theta
        x = lo[i] if x < lo[i] else hi[i] if x > hi[i] else x
        theta = x - q[i]
        if theta == 0.0:
            continue
        q[i] = x
        cs = math.cos(theta)
        sn = math.sin(theta)
        # Rodrigues: u' = u cos + (w x u) sin + w (w . u)(1 - cos), inline.
        k = wu * (1.0 - cs)
        hx = px + ux * cs + wux * sn + wx * k
        hy = py + uy * cs + wuy * sn + wy * k
        hz = pz + uz * cs + wuz * sn + wz * k
        if oriented:
            nrm = rotate(nrm, w, cs, sn)
            fng = rotate(fng, w, cs, sn)
        if abs(theta) > moved:
            moved = abs(theta)
    return (hx, hy, hz), moved
