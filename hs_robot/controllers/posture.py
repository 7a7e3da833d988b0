"""Goal postures found globally: the joint angles that put the hand on a target, anywhere.

The controllers descend locally, frame by frame; from a poor start that descent can stall
against the joint limits short of a target the arm could reach in another posture (behind the
base with the arm folded back, or beyond the pan range through the other side).
:func:`goal_posture` searches the whole joint space instead:

- **Pan + planar chain** (this project's arms: a pan joint whose axis carries the shoulder, then
  joints with parallel axes perpendicular to it that move the hand in one plane through the pan
  axis, and at most a roll about the hand): the pan angle is the target's azimuth or its
  opposite (the arm reaching forward or folded back over the base), and in that plane a
  two-link chain has two closed-form solutions (elbow up, elbow down). A third planar link adds
  one redundant angle, sampled every :data:`PLANAR_SAMPLES`-th of a turn. Every candidate whose
  joint angles lie within the limits reaches the target exactly.
- **Any other arm**: restarts of a damped least-squares descent from fixed, well-spread seeds
  (a Halton sequence over the limits) plus the start.

Candidates that reach the target are ranked by the time a speed-capped joint-space move from the
current angles takes (the slowest joint decides); when none does exactly, the least violating
ones are polished by damped least squares within the limits and the closest wins. The search
also decides reachability: the target is in the arm's workspace when the best residual is within
a tolerance.

Everything here runs once per stalled target, not per frame (about a millisecond).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from hs_robot.arm import ArmModel
from hs_robot.arm.floatmath import Vec3, cross, dot
from hs_robot.controllers.arm_facts import arm_facts

if TYPE_CHECKING:
    from hs_robot.controllers.base import Controller

#: Samples of the redundant planar angle per turn (2.5 degrees apart).
PLANAR_SAMPLES = 144
#: Seeds of the restart search on arms without the planar structure.
RESTART_SEEDS = 16
#: Candidates polished when none reaches the target exactly.
POLISHED = 4
#: Polishing iterations (damped least squares within the limits, no speed cap).
POLISH_ITERATIONS = 40
#: A frame period long enough that the speed cap never binds while polishing [s].
_UNBOUNDED_DT = 1e3
_TWO_PI = 2.0 * math.pi


class Posture(NamedTuple):
    """A goal posture.

    Attributes:
        q: joint angles [rad], within the limits (n floats).
        residual_m: distance from the hand at ``q`` to the target [m].
        seconds: duration of the speed-capped joint-space move from the start angles [s].
    """

    q: list[float]
    residual_m: float
    seconds: float


@dataclass(frozen=True)
class PlanarChain:
    """A pan joint and a planar chain behind it (see the module docstring).

    Attributes:
        shoulder: the first planar joint's origin, on the pan axis [m].
        pan_axis: the pan joint's unit axis (world).
        forward: unit vector in the plane of the chain at pan 0, perpendicular to the pan axis.
        side: pan_axis x forward.
        joints: the planar joints' indices, base to tip (the pan joint is 0).
        signs: per planar joint, +1 if a positive angle turns the chain from ``forward`` toward
            ``pan_axis``, else -1.
        links: per planar joint, the length [m] and the angle at zero [rad] (in the plane,
            from ``forward`` toward ``pan_axis``) of the link to the next joint or the hand.
    """

    shoulder: Vec3
    pan_axis: Vec3
    forward: Vec3
    side: Vec3
    joints: tuple[int, ...]
    signs: tuple[float, ...]
    links: tuple[tuple[float, float], ...]


_PLANAR: weakref.WeakKeyDictionary[ArmModel, tuple[PlanarChain | None]] = (
    weakref.WeakKeyDictionary())


def planar_chain(arm: ArmModel) -> PlanarChain | None:
    """The arm's pan + planar structure, or None if it has none (computed once per arm)."""
    entry = _PLANAR.get(arm)
    if entry is None:
        entry = (_planar(arm),)
        _PLANAR[arm] = entry
    return entry[0]


def _planar(arm: ArmModel) -> PlanarChain | None:
    facts = arm_facts(arm)
    hand_joints = sorted(facts.hand_joints)
    m = len(hand_joints) - 1
    if facts.fixed_shoulder is None or hand_joints != list(range(m + 1)) or m not in (2, 3):
        return None
    c = arm.chain([0.0] * arm.n)
    w0 = c.axes[0]
    w1 = c.axes[1]
    if abs(dot(w0, w1)) > 1e-9:
        return None
    f = cross(w0, w1)
    nf = math.sqrt(dot(f, f))
    f = (f[0] / nf, f[1] / nf, f[2] / nf)
    side = cross(w0, f)
    normal = cross(f, w0)  # the chain's plane normal: turning about it goes forward -> up
    s = c.positions[1]
    points = [*(c.positions[j] for j in hand_joints[1:]), c.hand]
    signs: list[float] = []
    links: list[tuple[float, float]] = []
    for k, j in enumerate(hand_joints[1:]):
        w = c.axes[j]
        if math.sqrt(dot(cross(w, w1), cross(w, w1))) > 1e-9:
            return None
        a, b = points[k], points[k + 1]
        d = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
        rel = (b[0] - s[0], b[1] - s[1], b[2] - s[2])
        if abs(dot(rel, w1)) > 1e-9 * max(1.0, arm.reach):
            return None  # out of the plane through the pan axis
        signs.append(1.0 if dot(w, normal) > 0.0 else -1.0)
        u, v = dot(d, f), dot(d, w0)
        links.append((math.hypot(u, v), math.atan2(v, u)))
    return PlanarChain(s, w0, f, side, tuple(hand_joints[1:]), tuple(signs), tuple(links))


def move_seconds(q_from: Sequence[float], q_to: Sequence[float],
                 max_speed: Sequence[float]) -> float:
    """Duration [s] of a joint-space move at the speed caps: the slowest joint decides."""
    t = 0.0
    for a, b, v in zip(q_from, q_to, max_speed):
        if v > 0.0:
            t = max(t, abs(b - a) / v)
        elif a != b:
            return math.inf
    return t


def _wrap(x: float, lo: float, hi: float) -> tuple[float, float]:
    """Wrap ``x`` [rad] by a multiple of 2 pi into [lo, hi].

    Returns:
        (``x`` + 2 pi k, 0) when some k puts it inside, else (the nearest bound, the distance
        to it) [rad].
    """
    if lo <= x <= hi:
        return x, 0.0
    y = x - _TWO_PI * math.floor((x - lo) / _TWO_PI)  # y in [lo, lo + 2 pi)
    if y <= hi:
        return y, 0.0
    below, above = y - hi, lo + _TWO_PI - y  # distances to hi and to lo (one turn up)
    return (hi, below) if below <= above else (lo, above)


def _planar_candidates(arm: ArmModel, pc: PlanarChain, target: Vec3, q_from: Sequence[float]
                       ) -> list[tuple[float, list[float]]]:
    """(violation [rad], joint angles) for every sampled closed-form solution."""
    facts = arm_facts(arm)
    lower, upper = facts.lower, facts.upper
    s = pc.shoulder
    r = (target[0] - s[0], target[1] - s[1], target[2] - s[2])
    v = dot(r, pc.pan_axis)
    hu, hs = dot(r, pc.forward), dot(r, pc.side)
    radius = math.hypot(hu, hs)
    if radius > 1e-9:
        psi = math.atan2(hs, hu)
        pans = [(psi, radius), (psi + math.pi, -radius)]
    else:
        pans = [(q_from[0], 0.0)]  # on the pan axis: any pan will do
    (l1, b1), (l2, b2) = pc.links[0], pc.links[1]
    third = pc.links[2] if len(pc.links) == 3 else None
    j1, j2 = pc.joints[0], pc.joints[1]
    s1, s2 = pc.signs[0], pc.signs[1]
    out: list[tuple[float, list[float]]] = []
    samples = [2.0 * math.pi * k / PLANAR_SAMPLES for k in range(PLANAR_SAMPLES)]
    for pan, u in pans:
        p0, viol0 = _wrap(pan, lower[0], upper[0])
        for alpha3 in (samples if third is not None else [0.0]):
            wu, wv = u, v
            if third is not None:
                l3, _ = third
                wu -= l3 * math.cos(alpha3)
                wv -= l3 * math.sin(alpha3)
            d2 = wu * wu + wv * wv
            c = (d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
            reach_viol = 0.0
            if c > 1.0 or c < -1.0:
                # The wrist point is out of the two links' reach: the nearest stretched or
                # folded solution, with the shortfall [m] over the links as its violation.
                reach_viol = abs(math.sqrt(d2) - (l1 + l2 if c > 1.0 else abs(l1 - l2))) / l1
                c = 1.0 if c > 1.0 else -1.0
            delta = math.acos(c)
            heading = math.atan2(wv, wu)
            for dlt in ((delta, -delta) if delta > 0.0 else (0.0,)):
                a1 = heading - math.atan2(l2 * math.sin(dlt), l1 + l2 * math.cos(dlt))
                a2 = a1 + dlt
                phi1 = a1 - b1
                phi2 = a2 - b2
                q = list(q_from)
                q[0] = p0
                viol = viol0 + reach_viol
                q[j1], e1 = _wrap(s1 * phi1, lower[j1], upper[j1])
                q[j2], e2 = _wrap(s2 * (phi2 - phi1), lower[j2], upper[j2])
                viol += e1 + e2
                if third is not None:
                    j3, s3 = pc.joints[2], pc.signs[2]
                    phi3 = alpha3 - third[1]
                    q[j3], e3 = _wrap(s3 * (phi3 - phi2), lower[j3], upper[j3])
                    viol += e3
                out.append((viol, q))
    return out


def _halton(i: int, base: int) -> float:
    f, r = 1.0, 0.0
    while i > 0:
        f /= base
        r += f * (i % base)
        i //= base
    return r


def _restart_seeds(arm: ArmModel, q_from: Sequence[float]) -> list[list[float]]:
    """The start, home and :data:`RESTART_SEEDS` Halton points over the limits."""
    facts = arm_facts(arm)
    primes = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37)
    seeds = [list(q_from), arm.home.tolist()]
    for k in range(1, RESTART_SEEDS + 1):
        seeds.append([a + (b - a) * (0.05 + 0.9 * _halton(k, primes[i % len(primes)]))
                      for i, (a, b) in enumerate(zip(facts.lower, facts.upper))])
    return seeds


def polisher(arm: ArmModel) -> Controller:
    """A damped-least-squares controller for polishing postures (no global reach of its own)."""
    from hs_robot.controllers.dls import DampedLeastSquaresController

    return DampedLeastSquaresController(arm, iterations=POLISH_ITERATIONS, global_reach=False,
                                        tolerance_m=1e-12)


def polish(polisher: Controller, q: Sequence[float], target: Vec3) -> tuple[list[float], float]:
    """Damped least squares from ``q`` toward ``target`` within the limits (no speed cap).

    Returns:
        (joint angles [rad], residual [m]).
    """
    res = polisher.solve(q, target, _UNBOUNDED_DT)
    out: list[float] = res.q.tolist()
    return out, res.position_error_m


def goal_posture(arm: ArmModel, target: Vec3, q_from: Sequence[float],
                 polish_with: Controller | None = None) -> Posture:
    """The posture that puts the hand on ``target`` [m], quickest to reach from ``q_from``.

    If no posture within the limits reaches the target, the closest one found (the residual
    says how close).

    Args:
        arm: the arm.
        target: hand position [m].
        q_from: the current joint angles [rad] (inside the limits).
        polish_with: a controller from :func:`polisher` for ``arm`` (one is made if None; pass
            one to reuse it).
    """
    facts = arm_facts(arm)
    pol = polish_with if polish_with is not None else polisher(arm)
    speed = facts.max_speed
    pc = planar_chain(arm)
    exact: list[tuple[float, list[float]]] = []
    rough: list[tuple[float, list[float]]] = []
    if pc is not None:
        for viol, q in _planar_candidates(arm, pc, target, q_from):
            if viol == 0.0:
                exact.append((move_seconds(q_from, q, speed), q))
            else:
                rough.append((viol, q))
    else:
        for seed in _restart_seeds(arm, q_from):
            q, err = polish(pol, seed, target)
            rough.append((err, q))
    # The closed form is exact up to round-off (one polish pass removes that): its best two;
    # otherwise the POLISHED best of the rough candidates (violations, restarts).
    pool, keep = (exact, 2) if exact else (rough, POLISHED)
    pool.sort(key=lambda c: c[0])
    best: Posture | None = None
    for _, q in pool[:keep]:
        qp, err = polish(pol, q, target)
        cand = Posture(qp, err, move_seconds(q_from, qp, speed))
        if best is None or _better(cand, best):
            best = cand
    assert best is not None
    return best


def _better(a: Posture, b: Posture, tie_m: float = 1e-9) -> bool:
    """True if ``a`` is closer to the target, or as close and quicker to reach."""
    if abs(a.residual_m - b.residual_m) > tie_m:
        return a.residual_m < b.residual_m
    return a.seconds < b.seconds
