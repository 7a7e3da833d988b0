"""The handshake model of section 4.3: point of contact, shake vector, hand orientation/offset.

1. The point of contact lies between the characters, weighted by dominance: a dominant person
   keeps the shake away from their personal space, so it shifts toward the less dominant one.
   Where the arms cannot meet there, it moves along the line between the shoulders and up or
   down (nearest first), as people raise and bend their arms at close range.
2. The shake travels 35 % of the distance between the elbows, perpendicular to the elbow line in
   the vertical plane containing it (SE = 90 degrees). As in the paper's side view (4.1.2) the
   elbow line is the one at the shake's lowest point, so the plan solves for the shake: a
   fixed-point iteration on the elbows predicted there by IK of both arms.
3. Palms are vertical and face each other; each grip anchor sits half its palm thickness behind
   the contact point along its own palm normal, so the palms touch without interpenetrating.
   While shaking the hand pitches as the planner's reach found it would (the finger's elevation
   at the lowest and highest point is part of the plan), so the elbows, and what the paper's
   measurement sees, follow from the plan whatever the controller.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmDescription, ArmModel, Mounting
from hs_robot.arm.batch_ik import BatchIKConfig, solve_reach_batch
from hs_robot.config import check_float
from hs_robot.controllers import HandTarget
from hs_robot.errors import InteractionError
from hs_robot.handshake.character import Character

FloatArray = npt.NDArray[np.float64]
_Z = np.array([0.0, 0.0, 1.0])
#: The shake frequency [Hz] a plan is checked for when none is given (HandshakeTiming's).
DEFAULT_SHAKE_HZ = 2.0


@dataclass(frozen=True)
class HandshakeParams:
    """Parameters of the handshake model (section 4 of the paper; SI units).

    Attributes:
        shake_ratio: shake distance / elbow distance at the shake's lowest point (0.35 in the
            paper's case study).
        dominance_shift: how far a dominance difference of 1 moves the contact point, as a
            fraction of the shoulder-to-shoulder distance.
        height_offset: contact height above the weighted shoulder height [m, scaled by the mean
            character scale].
        height_range: how far the contact may move up or down from that height when the arms
            cannot meet there [m, scaled like ``height_offset``].
        search_step: spacing of the candidate contacts along the line and in height [m, scaled
            like ``height_offset``].
        reach_margin: fraction of an arm's reach a planned target may use.
        plan_tolerance: IK residual [m] under which a planned target counts as reachable.
        shake_tolerance: the shake's fixed point is reached once an iteration changes the shake
            vector by less than this [m].
        orientation_tolerance: a planned hand's palm directions may miss the asked ones by this
            much (unit vectors' difference, about the angle in radians).
        max_contact_pitch: how far the fingers may pitch up or down at the contact where the
            joint limits keep them from level [rad] (at close range).
        wrist_pitch_gain: how far the finger pitches during the shake, as a multiple of the
            pitch of the reach that moves the joints least (1); more lets the wrist lead, which
            the controllers with per-joint steps (ccd, fuzzy) follow more closely.
        floor_clearance: at the shake's lowest point the palm stays this far above the floor,
            the lower of the two bases [m, scaled by the arm].
        joint_margin: planned joint angles keep this far inside every joint's limits [rad], so
            that the controllers keep room to move (a joint pressed on its limit leaves an arm
            of five joints short of one for the hand's position and orientation).
    """

    shake_ratio: float = 0.35
    dominance_shift: float = 0.25
    height_offset: float = 0.0
    height_range: float = 0.25
    search_step: float = 0.02
    reach_margin: float = 0.97
    plan_tolerance: float = 1e-3
    shake_tolerance: float = 1e-4
    orientation_tolerance: float = 0.006
    max_contact_pitch: float = 1.2
    wrist_pitch_gain: float = 1.5
    floor_clearance: float = 0.005
    joint_margin: float = 0.05

    def __post_init__(self) -> None:
        check_float(self.shake_ratio, "handshake", "shake_ratio", lo=0.0, hi=1.0)
        check_float(self.dominance_shift, "handshake", "dominance_shift", lo=0.0, hi=0.5)
        check_float(self.height_offset, "handshake", "height_offset", lo=-1.0, hi=1.0)
        check_float(self.height_range, "handshake", "height_range", lo=0.0, hi=1.0)
        check_float(self.search_step, "handshake", "search_step", lo=1e-3, hi=0.1)
        check_float(self.reach_margin, "handshake", "reach_margin", lo=0.5, hi=1.0)
        check_float(self.plan_tolerance, "handshake", "plan_tolerance", lo=1e-6, hi=0.05,
                    lo_open=True)
        check_float(self.shake_tolerance, "handshake", "shake_tolerance", lo=1e-7, hi=1e-3)
        check_float(self.orientation_tolerance, "handshake", "orientation_tolerance", lo=1e-4,
                    hi=1.0)
        check_float(self.max_contact_pitch, "handshake", "max_contact_pitch", lo=0.0, hi=1.5)
        check_float(self.wrist_pitch_gain, "handshake", "wrist_pitch_gain", lo=0.0, hi=3.0)
        check_float(self.floor_clearance, "handshake", "floor_clearance", lo=0.0, hi=1.0)
        check_float(self.joint_margin, "handshake", "joint_margin", lo=0.0, hi=0.5)


def contact_weight(d_left: float, d_right: float, shift: float) -> float:
    """Fraction of the way from the left to the right character where the contact lies.

    Equal dominance gives 0.5; a more dominant left character pushes it toward the right.
    """
    return 0.5 + shift * (d_left - d_right)


#: Fixed-point steps that settle a grip target's palm normal on where its anchor ends up.
_GRIP_STEPS = 6


def grip_target(arm: ArmModel, contact: npt.ArrayLike) -> HandTarget:
    """Hand target that puts this arm's palm surface on ``contact``.

    Fingers point horizontally away from the arm's pan axis, the palm is vertical with its normal
    horizontal to the arm's left (z x finger); the grip anchor sits half a palm thickness behind
    ``contact`` along that normal. Since the normal depends on where the anchor ends up, a few
    fixed-point steps settle it (it converges after 2-3 for any sensible geometry).
    """
    # grip_targets of one row in plain floats: the same operations (its hypot is numpy's,
    # which is not always libm's), without numpy's cost per call on one row.
    cx, cy, cz = np.asarray(contact, dtype=np.float64).reshape(3).tolist()
    bx, by, _ = arm.base_position.tolist()
    fx, fy, _ = arm.forward_dir().tolist()
    half = 0.5 * arm.palm_thickness
    ax, ay = cx + half * fy, cy - half * fx
    for _ in range(_GRIP_STEPS):
        dx, dy = ax - bx, ay - by
        n = float(np.hypot(dx, dy))
        if n > 1e-9:
            fx, fy = dx / n, dy / n
        ax, ay = cx + half * fy, cy - half * fx
    return HandTarget(position=np.array([ax, ay, cz]), normal=np.array([-fy, fx, 0.0]),
                      finger=np.array([fx, fy, 0.0]))


def grip_targets(base: FloatArray, forward: FloatArray, half_thickness: FloatArray,
                 contact: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Hand targets for B rows at once: :func:`grip_target` vectorised.

    Args:
        base: (B, 3) base positions [m].
        forward: (B, 3) the arms' facing directions at zero pan.
        half_thickness: (B,) half palm thicknesses [m].
        contact: (B, 3) contacts [m].

    Returns:
        (anchor, normal, finger), each (B, 3).
    """
    cx, cy = contact[:, 0], contact[:, 1]
    bx, by = base[:, 0], base[:, 1]
    fx, fy = forward[:, 0], forward[:, 1]
    # normal = z x finger = (-fy, fx, 0); anchor = contact - half * normal (z unchanged).
    ax, ay = cx + half_thickness * fy, cy - half_thickness * fx
    for _ in range(_GRIP_STEPS):
        dx, dy = ax - bx, ay - by
        n = np.hypot(dx, dy)
        ok = n > 1e-9
        safe = np.where(ok, n, 1.0)
        fx = np.where(ok, dx / safe, fx)
        fy = np.where(ok, dy / safe, fy)
        ax, ay = cx + half_thickness * fy, cy - half_thickness * fx
    zero = np.zeros(len(cx))
    anchor = np.stack([ax, ay, contact[:, 2]], axis=1)
    normal = np.stack([-fy, fx, zero], axis=1)
    finger = np.stack([fx, fy, zero], axis=1)
    return anchor, normal, finger


def shake_vector(elbow_left: npt.ArrayLike, elbow_right: npt.ArrayLike, ratio: float
                 ) -> FloatArray:
    """Return the (3,) shake vector [m] for the elbows at ``elbow_left`` and ``elbow_right``.

    Its length is ``ratio`` x the elbow distance; it is perpendicular to the elbow line in the
    vertical plane containing it and points up.

    Raises:
        InteractionError: the elbows coincide or the elbow line is vertical.
    """
    s, valid = _shake_vectors(np.asarray(elbow_left, dtype=np.float64).reshape(1, 3),
                              np.asarray(elbow_right, dtype=np.float64).reshape(1, 3), ratio)
    if not valid[0]:
        e = np.asarray(elbow_right, dtype=np.float64) - np.asarray(elbow_left, dtype=np.float64)
        if float(np.linalg.norm(e)) < 1e-9:
            raise InteractionError("elbows coincide: no elbow line to shake across")
        raise InteractionError("the elbow line is vertical: no shake direction perpendicular to "
                               "it in a vertical plane")
    out: FloatArray = s[0]
    return out


def pitched_finger(finger: npt.ArrayLike, pitch: float) -> FloatArray:
    """Raise the horizontal ``finger`` direction by ``pitch`` [rad] in its vertical plane.

    The palm normal, horizontal and perpendicular to it, is unchanged.

    Returns:
        The (3,) pitched finger direction.
    """
    f = np.asarray(finger, dtype=np.float64)
    out: FloatArray = math.cos(pitch) * f + math.sin(pitch) * _Z
    return out


def shake_pitch(level: float, pitch: tuple[float, float, float]) -> float:
    """The finger's elevation [rad] at shake ``level`` (-0.5 lowest, 0 contact, 0.5 highest).

    The parabola through (-0.5, low), (0, contact) and (0.5, high) of ``pitch`` = (low,
    contact, high).
    """
    low, mid, high = pitch
    return mid + (high - low) * level + 2.0 * (high + low - 2.0 * mid) * level * level


def solve_reach(arm: ArmModel, target: HandTarget, q0: npt.ArrayLike | None = None,
                iterations: int = 300, tolerance: float = 1e-4) -> tuple[FloatArray, float]:
    """Joint angles that bring the hand to ``target`` (planning only, not a control loop).

    One row of :func:`hs_robot.arm.batch_ik.solve_reach_batch`: damped least squares with the
    palm directions as a secondary task and no per-frame speed limit. Returns (q (n,) [rad],
    residual position error [m]).
    """
    res = solve_reach_batch(
        arm, target.position[None],
        None if target.normal is None else target.normal[None],
        None if target.finger is None else target.finger[None],
        None if q0 is None else np.asarray(q0, dtype=np.float64)[None],
        tolerance_m=tolerance, config=BatchIKConfig(iterations=iterations))
    return res.q[0], float(res.error_m[0])


@dataclass(frozen=True)
class HandshakePlan:
    """A feasible handshake for two characters, planned before anything moves.

    Attributes:
        contact: (3,) initial point of contact [m].
        weight: fraction of the way from the left to the right shoulder where the contact lies.
        preferred_weight: the dominance-weighted fraction before any reachability shift.
        height_shift: how far the contact moved up (+) or down from the preferred height [m].
        targets: per character, the grip target at ``contact``.
        q_contact: per character, joint angles reaching that target [rad].
        shake: (3,) shake vector [m], from the lowest to the highest point; the shake is centred
            on ``contact``.
        elbows_low: per character, the elbow point at the shake's lowest point [m].
        elbow_distance: distance between those two elbows [m]; the shake is ``shake_ratio`` of
            it (the paper's side view measures it there).
        shake_pitch: per character, the finger's elevation at the lowest point, at the contact
            and at the highest point of the shake [rad] (:func:`shake_pitch` in between); the
            contact's is 0 (level) unless the joint limits keep the hand from level there.
        q_shake: per character, joint angles at the lowest and at the highest point [rad].
    """

    contact: FloatArray
    weight: float
    preferred_weight: float
    height_shift: float
    targets: Mapping[str, HandTarget]
    q_contact: Mapping[str, FloatArray]
    shake: FloatArray
    elbows_low: Mapping[str, FloatArray]
    elbow_distance: float
    shake_pitch: Mapping[str, tuple[float, float, float]]
    q_shake: Mapping[str, tuple[FloatArray, FloatArray]]

    @property
    def shake_ratio(self) -> float:
        """Shake distance over the elbow distance at the lowest point, as planned."""
        return float(np.linalg.norm(self.shake)) / self.elbow_distance


def plan_handshake(
    left: Character,
    right: Character,
    params: HandshakeParams | None = None,
    q_start: Mapping[str, npt.ArrayLike] | None = None,
    *,
    shake_hz: float = DEFAULT_SHAKE_HZ,
) -> HandshakePlan:
    """Choose the point of contact and the shake, or explain why there is none.

    The contact starts at the dominance-weighted point between the shoulders and moves along the
    line between them and up or down (nearest first, in steps of ``search_step``) until both
    arms reach it and both ends of the shake; the shake is solved at each candidate so that it
    is ``shake_ratio`` of the elbow distance at its lowest point, perpendicular to that elbow
    line.

    Raises:
        InteractionError: no candidate is reachable by both arms (the message says why).
    """
    out = plan_batch([(left, right)], params, None if q_start is None else [q_start],
                     shake_hz=shake_hz)[0]
    if isinstance(out, InteractionError):
        raise out
    return out


#: Candidates tried per pair in successive rounds of :func:`plan_batch`, nearest first: most
#: pairs succeed with the preferred point, so the first round is cheap; the rest widen the
#: search. A pair is infeasible once the nearest sum(_ROUNDS) candidates have failed.
_ROUNDS = (1, 4, 16, 64, 256, 1024)
#: Candidates within this many search steps of the preferred point are a step apart; beyond,
#: _COARSE_FACTOR steps apart.
_FINE_STEPS = 2.5
_COARSE_FACTOR = 2
#: The contact keeps at least this fraction of the line from either shoulder.
_W_LIMITS = (0.05, 0.95)
_CONTACT_ITERATIONS = 300
_SHAKE_ITERATIONS = 60
#: Fixed-point iterations for the shake; each shrinks the change about sixfold on the default
#: arms (the elbow distance moves about 0.9 mm per mm the low point moves).
_FIXED_POINT_ITERATIONS = 12
_IK_TOLERANCE_M = 1e-4
#: The widest wrist swing [rad] from the contact's pitch that ``wrist_pitch_gain`` may make.
_GAINED_SWING_MAX = 0.6
#: The planner's IK also settles the palm directions to this (about 0.3 degrees), so that a
#: hand that cannot turn as asked shows in its direction error.
_IK_DIRECTION_TOLERANCE = 0.005
_IK_CONFIGS = {n: BatchIKConfig(iterations=n, direction_tolerance=_IK_DIRECTION_TOLERANCE)
               for n in (_CONTACT_ITERATIONS, _SHAKE_ITERATIONS)}
#: Where the joint limits set the contact's pitch, it is found with the joints this much
#: further inside their margins [rad]: a contact pressed on the margin leaves the pitch
#: parabola no room, and at 0.27 m the lift then left its margin by 0.019 rad on the way down
#: (0.03 rad from its hard limit), where jt's transient pressed it on the limit.
_CONTACT_ROOM = 0.05
#: Why a candidate failed, by the first check it failed (what an infeasible pair's message
#: counts).
_WHY = ("", "the hand cannot reach the contact inside the joint margins",
        "the palm cannot be vertical at the contact",
        "the fingers would pitch beyond max_contact_pitch at the contact",
        "the lowest point of the shake is out of the joints' reach",
        "the joints leave their margins along the shake",
        "the shake leaves the reach margin", "the palm would touch the floor",
        "the shake needs a joint faster than its speed limit")
(_OK, _CONTACT_REACH, _CONTACT_PALM, _CONTACT_PITCH, _SHAKE_LOW, _SHAKE_PATH, _SHAKE_REACH,
 _SHAKE_FLOOR, _SHAKE_SPEED) = range(len(_WHY))
#: The planned shake may ask each joint for this fraction of its speed limit at most, so that
#: the controllers keep room to correct: at 0.42 m with arms scaled 0.6 and 1.5 the small
#: arm's plan asked lift and elbow for their limits and jt missed by up to 10 mm.
_SPEED_FRACTION = 0.95
#: Levels checked along the shake besides the lowest point (the wrist's parabola must keep the
#: joints inside their margins everywhere between the ends).
_CHECK_LEVELS = (0.5, -0.375, -0.25, -0.125, 0.125, 0.25, 0.375)


class _Arms(NamedTuple):
    """One character's arm per row, as arrays (world frame, SI)."""

    base: FloatArray  # (k, 3) base positions [m]
    cs: FloatArray  # (k, 2) cos, sin of the yaw
    scale: FloatArray  # (k,)
    shoulder: FloatArray  # (k, 3) [m]
    reach: FloatArray  # (k,) [m]
    half: FloatArray  # (k,) half palm thickness [m]
    palm: FloatArray  # (k, 2) half palm length and half palm width [m]
    home: FloatArray  # (k, n) [rad]
    group: npt.NDArray[np.intp]  # (k,) index into the unmounted arm models
    speed: FloatArray  # (k, n) joint speed limits [rad/s]

    def take(self, rows: npt.NDArray[np.intp]) -> _Arms:
        return _Arms(self.base[rows], self.cs[rows], self.scale[rows], self.shoulder[rows],
                     self.reach[rows], self.half[rows], self.palm[rows], self.home[rows],
                     self.group[rows], self.speed[rows])

    @staticmethod
    def concat(parts: Sequence[_Arms]) -> _Arms:
        return _Arms(*(np.concatenate(cols) for cols in zip(*parts)))

    def grips(self, contact: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        forward = np.column_stack([self.cs, np.zeros(len(self.cs))])
        return grip_targets(self.base, forward, self.half, contact)

    def facing(self, anchor: FloatArray) -> tuple[FloatArray, FloatArray]:
        # The palm normal and level finger of a hand at ``anchor`` (k, 3), as grip_targets has
        # them: the finger points horizontally from the base to the anchor, so a hand moved
        # off its contact (a shake not quite vertical) keeps an orientation the arm can take.
        d = anchor[:, :2] - self.base[:, :2]
        n = np.hypot(d[:, 0], d[:, 1])
        ok = n > 1e-9
        fx = np.where(ok, d[:, 0] / np.where(ok, n, 1.0), self.cs[:, 0])
        fy = np.where(ok, d[:, 1] / np.where(ok, n, 1.0), self.cs[:, 1])
        zero = np.zeros(len(n))
        return np.stack([-fy, fx, zero], axis=1), np.stack([fx, fy, zero], axis=1)

    def within_reach(self, anchor: FloatArray, margin: float) -> npt.NDArray[np.bool_]:
        d = anchor - self.shoulder
        out: npt.NDArray[np.bool_] = np.sqrt(np.einsum("ki,ki->k", d, d)) <= margin * self.reach
        return out


#: Planning models by (description, joint margin), shared by every plan of this process
#: (:func:`_shared_model`).
_UNMOUNTED: dict[tuple[ArmDescription, float], ArmModel] = {}


def _shared_model(description: ArmDescription, margin: float) -> ArmModel:
    """:func:`_planning_model`, built once per (description, margin) in this process.

    A model is a function of these two only (frozen description, fixed margin), so sharing it
    changes no plan; building one (its generated kinematics included) costs more than some of
    the solves it is used for.
    """
    key = (description, margin)
    model = _UNMOUNTED.get(key)
    if model is None:
        if len(_UNMOUNTED) >= 64:  # bounded: descriptions are few in practice
            _UNMOUNTED.clear()
        model = _UNMOUNTED[key] = _planning_model(description, margin)
    return model


def _planning_model(description: ArmDescription, margin: float) -> ArmModel:
    """The unmounted, unscaled arm with every joint range narrowed by ``margin`` [rad].

    The margin is taken at both ends (a range too short for that keeps its middle), and the home
    pose is clipped into the narrowed ranges.
    """
    joints = []
    for j in description.joints:
        lo, hi = j.lower + margin, j.upper - margin
        if lo >= hi:
            lo = hi = 0.5 * (j.lower + j.upper)
            lo, hi = lo - 1e-9, hi + 1e-9
        joints.append(replace(j, lower=lo, upper=hi))
    home = tuple(min(max(h, j.lower), j.upper) for h, j in zip(description.home, joints))
    return ArmModel(replace(description, mounting=Mounting(), scale=1.0, joints=tuple(joints),
                            home=home))


def _arms(chs: Sequence[Character], models: list[ArmModel], margin: float) -> _Arms:
    """Row arrays of ``chs``; planning models are appended to ``models`` as met."""
    group = []
    for ch in chs:
        model = _shared_model(replace(ch.arm.description, mounting=Mounting(), scale=1.0),
                              margin)
        g = next((i for i, m in enumerate(models) if m is model), None)
        if g is None:
            models.append(model)
            g = len(models) - 1
        group.append(g)
    yaw = np.array([c.arm.yaw for c in chs])
    return _Arms(
        base=np.array([c.arm.base_position for c in chs]).reshape(-1, 3),
        cs=np.column_stack([np.cos(yaw), np.sin(yaw)]),
        scale=np.array([c.arm.scale for c in chs]),
        shoulder=np.array([c.arm.shoulder for c in chs]).reshape(-1, 3),
        reach=np.array([c.arm.reach for c in chs]),
        half=np.array([0.5 * c.arm.palm_thickness for c in chs]),
        palm=np.array([[0.5 * c.arm.scale * c.arm.description.hand.palm_length,
                        0.5 * c.arm.scale * c.arm.description.hand.palm_width] for c in chs]
                      ).reshape(-1, 2),
        home=np.array([c.arm.home for c in chs]).reshape(len(chs), -1),
        group=np.array(group, dtype=np.intp),
        speed=np.array([c.arm.max_speed for c in chs]).reshape(len(chs), -1),
    )


def _candidates(length: float, preferred: float, step: float, reach_up: float
                ) -> tuple[FloatArray, FloatArray]:
    """Candidate (weights, height shifts [m]) for a shoulder line of ``length`` [m].

    Nearest to the preferred point first; at equal distance, along the line before up before
    down. A grid of ``step`` [m] along the line and in height near the preferred point (within
    :data:`_FINE_STEPS` steps) and of :data:`_COARSE_FACTOR` steps beyond, up to ``reach_up``
    [m] up and down: a far move needs less resolution, and the search stays short for the
    pairs that find nothing.
    """
    coarse = _COARSE_FACTOR * step
    n_along = math.ceil(length / step)
    n_up = math.floor(reach_up / step + 1e-9)
    ks = np.arange(-n_along, n_along + 1)
    js = np.arange(-n_up, n_up + 1)
    kk, jj = (a.ravel() for a in np.meshgrid(ks, js, indexing="ij"))
    fine = kk * kk + jj * jj <= _FINE_STEPS * _FINE_STEPS
    cs_along = np.arange(-math.ceil(length / coarse), math.ceil(length / coarse) + 1)
    cs_up = np.arange(-math.floor(reach_up / coarse + 1e-9), math.floor(reach_up / coarse + 1e-9)
                      + 1)
    ck, cj = (a.ravel() * _COARSE_FACTOR for a in np.meshgrid(cs_along, cs_up, indexing="ij"))
    far = ck * ck + cj * cj > _FINE_STEPS * _FINE_STEPS
    kk = np.concatenate([kk[fine], ck[far]])
    jj = np.concatenate([jj[fine], cj[far]])
    ws = preferred + kk * (step / length)
    keep = (ws >= _W_LIMITS[0] - 1e-12) & (ws <= _W_LIMITS[1] + 1e-12)
    kk, jj = kk[keep], jj[keep]
    order = np.lexsort((kk, -jj, np.abs(jj), kk * kk + jj * jj))
    kk, jj = kk[order], jj[order]
    ws_out = np.asarray(preferred + kk * (step / length), dtype=np.float64)
    dz_out = np.asarray(jj * step, dtype=np.float64)
    return ws_out, dz_out


def plan_batch(
    pairs: Sequence[tuple[Character, Character]],
    params: HandshakeParams | None = None,
    q_start: Sequence[Mapping[str, npt.ArrayLike] | None] | None = None,
    *,
    shake_hz: float = DEFAULT_SHAKE_HZ,
) -> list[HandshakePlan | InteractionError]:
    """:func:`plan_handshake` for many pairs at once, vectorised: the planner's one path.

    Each pair gets its plan, or the InteractionError that :func:`plan_handshake` would raise.
    Candidates are judged independently (the first feasible one in a pair's order wins) and
    every IK row is independent of the others, so a pair's plan does not depend on the batch.
    Arms may differ in mounting and scale: every row is solved on the unmounted, unscaled arm.
    """
    p = params or HandshakeParams()
    n_pairs = len(pairs)
    if n_pairs == 0:
        return []
    starts = list(q_start) if q_start is not None else [None] * n_pairs
    if len(starts) != n_pairs:
        raise ValueError("plan_batch: q_start needs one entry per pair")
    models: list[ArmModel] = []
    sides = (_arms([lr[0] for lr in pairs], models, p.joint_margin),
             _arms([lr[1] for lr in pairs], models, p.joint_margin))
    for side, arms in enumerate(sides):  # explicit start angles replace the home pose
        for i, st in enumerate(starts):
            name = pairs[i][side].name
            if st is not None and name in st:
                arms.home[i] = np.asarray(st[name], dtype=np.float64).reshape(-1)
    left_a, right_a = sides
    sl, sr = left_a.shoulder, right_a.shoulder
    gap = np.hypot(*(sr - sl)[:, :2].T)
    line = np.linalg.norm(sr - sl, axis=1)
    reach_sum = left_a.reach + right_a.reach
    mean_scale = 0.5 * (left_a.scale + right_a.scale)
    lift = p.height_offset * mean_scale
    preferred = np.array([contact_weight(a.dominance, b.dominance, p.dominance_shift)
                          for a, b in pairs])
    results: list[HandshakePlan | InteractionError | None] = [None] * n_pairs
    # Per pair: (weights, height shifts) inside both reach spheres, nearest first.
    cands: list[tuple[FloatArray, FloatArray]] = []
    for i in range(n_pairs):
        if gap[i] >= p.reach_margin * reach_sum[i] or line[i] < 1e-9:
            results[i] = InteractionError(
                f"arms {gap[i]:.2f} m apart (shoulder to shoulder); their reaches sum to "
                f"{reach_sum[i]:.2f} m, so no common contact point exists")
            cands.append((np.empty(0), np.empty(0)))
            continue
        ws, dz = _candidates(float(line[i]), float(preferred[i]),
                             p.search_step * float(mean_scale[i]),
                             p.height_range * float(mean_scale[i]))
        rows = np.full(len(ws), i, dtype=np.intp)
        contact = _contacts(sl[rows], sr[rows], lift[rows] + dz, ws)
        both = _Arms.concat([arms.take(rows) for arms in sides])
        reach = both.within_reach(both.grips(np.concatenate([contact, contact]))[0],
                                  p.reach_margin)
        ok = reach[:len(ws)] & reach[len(ws):]
        cands.append((ws[ok], dz[ok]))
    failed = np.zeros((n_pairs, len(_WHY)), dtype=np.intp)  # per pair, by first failed check
    cursor = 0
    for size in _ROUNDS:
        idx_l: list[int] = []
        ws_l: list[float] = []
        dz_l: list[float] = []
        for i in range(n_pairs):
            if results[i] is None:
                w_i, dz_i = cands[i]
                idx_l += [i] * len(w_i[cursor:cursor + size])
                ws_l += w_i[cursor:cursor + size].tolist()
                dz_l += dz_i[cursor:cursor + size].tolist()
        cursor += size
        if not idx_l:
            continue
        idx = np.array(idx_l, dtype=np.intp)
        found, why = _first_feasible(pairs, sides, models, idx, np.array(ws_l),
                                     np.array(dz_l), p, shake_hz)
        np.add.at(failed, (idx, why), 1)
        for k, plan in found:
            if results[k] is None:
                results[k] = plan
    out: list[HandshakePlan | InteractionError] = []
    for i, r in enumerate(results):
        if r is None:
            n = len(cands[i][0])
            tried = min(n, cursor)
            which = (f"all {n} candidate points within reach" if tried == n
                     else f"the nearest {tried} of {n} candidate points within reach")
            reasons = "; ".join(f"{c} where {_WHY[w]}" for w, c in enumerate(failed[i])
                                if w != _OK and c)
            r = InteractionError(
                f"no contact point between the arms is reachable by both, with room for the "
                f"shake (arms {gap[i]:.2f} m apart, reaches {left_a.reach[i]:.2f} m and "
                f"{right_a.reach[i]:.2f} m; {which} failed the joint limits or the shake: "
                f"{reasons or 'none tried'})")
        out.append(r)
    return out


class _Shake(NamedTuple):
    """The solved shakes of m candidate rows; per side arrays hold left rows, then right."""

    ok: npt.NDArray[np.bool_]  # (m,)
    shake: FloatArray  # (m, 3) [m]
    q_low: FloatArray  # (2m, n) [rad], the pitched targets' solution
    q_high: FloatArray  # (2m, n) [rad]
    pitch: FloatArray  # (2m, 2) finger elevation at the lowest, highest point [rad]
    elbows_low: FloatArray  # (2m, 3) [m]
    why: npt.NDArray[np.intp]  # (m,) the first check failed (_WHY), _OK where it shook


def _first_feasible(pairs: Sequence[tuple[Character, Character]], sides: tuple[_Arms, _Arms],
                    models: list[ArmModel], idx: npt.NDArray[np.intp], ws: FloatArray,
                    dz: FloatArray, p: HandshakeParams, shake_hz: float
                    ) -> tuple[list[tuple[int, HandshakePlan]], npt.NDArray[np.intp]]:
    """Judge candidate rows (pair ``idx``, weight ``ws``, height shift ``dz``).

    Returns:
        The feasible rows as (pair index, plan), each pair's in its candidate order, and per
        row the first check it failed (:data:`_WHY`).
    """
    rows = [arms.take(idx) for arms in sides]
    k = len(idx)
    lift = p.height_offset * 0.5 * (rows[0].scale + rows[1].scale) + dz
    contact = _contacts(rows[0].shoulder, rows[1].shoulder, lift, ws)
    # Both sides in one call (rows 0..k-1 left, k..2k-1 right): a batch's cost is mostly per
    # call and per iteration, not per row.
    both = _Arms.concat(rows)
    anchor, normal, level = both.grips(np.concatenate([contact, contact]))
    q, pitch, why2 = _contact_pose(both, models, (anchor, normal, level), p)
    why = np.maximum(why2[:k], why2[k:])  # both arms' codes; any failure is nonzero
    ok = why == _OK
    sel = np.flatnonzero(ok)
    if not sel.size:
        return [], why
    rows2 = np.concatenate([sel, sel + k])
    sh = _solve_shake(both.take(rows2), models, (anchor[rows2], normal[rows2], level[rows2]),
                      q[rows2], pitch[rows2], p, shake_hz)
    ok[sel] = sh.ok
    why[sel] = sh.why
    m = sel.size
    at = {int(r): j for j, r in enumerate(sel.tolist())}
    finger = np.cos(pitch)[:, None] * level + np.sin(pitch)[:, None] * _Z
    plans: list[tuple[int, HandshakePlan]] = []
    for r in np.flatnonzero(ok).tolist():
        i = int(idx[r])
        j = at[r]
        left, right = pairs[i]
        names = (left.name, right.name)
        elbows = {n: sh.elbows_low[j + side * m].copy() for side, n in enumerate(names)}
        plans.append((i, HandshakePlan(
            contact=contact[r].copy(),
            weight=float(ws[r]),
            preferred_weight=contact_weight(left.dominance, right.dominance, p.dominance_shift),
            height_shift=float(dz[r]),
            targets={n: HandTarget(anchor[r + side * k], normal[r + side * k],
                                   finger[r + side * k])
                     for side, n in enumerate(names)},
            q_contact={n: q[r + side * k].copy() for side, n in enumerate(names)},
            shake=sh.shake[j].copy(),
            elbows_low=elbows,
            elbow_distance=float(np.linalg.norm(elbows[names[1]] - elbows[names[0]])),
            shake_pitch={n: (float(sh.pitch[j + side * m, 0]), float(pitch[r + side * k]),
                             float(sh.pitch[j + side * m, 1]))
                         for side, n in enumerate(names)},
            q_shake={n: (sh.q_low[j + side * m].copy(), sh.q_high[j + side * m].copy())
                     for side, n in enumerate(names)},
        )))
    return plans, why


def _contact_pose(arms: _Arms, models: list[ArmModel],
                  grips: tuple[FloatArray, FloatArray, FloatArray], p: HandshakeParams
                  ) -> tuple[FloatArray, FloatArray, npt.NDArray[np.intp]]:
    """Joint angles at the contact, the finger's pitch there [rad] and whether it is reached.

    The finger is asked to be level; where the joint limits keep it from that (at close range
    the level hand leaves the wrist too near the shoulder), the hand pitches as little as they
    allow, up to ``max_contact_pitch``, with the palm still vertical: that pitch is then
    imposed. Both hands of a pair pitch alike, so the palms still face each other.
    """
    anchor, normal, level = grips
    roomy = [_shared_model(m.description, _CONTACT_ROOM) for m in models]
    q, err, _ = _reach(arms, roomy, grips, arms.home, _CONTACT_ITERATIONS)
    n_now, f_now = _hand_directions(arms, models, q)
    pitch = np.arcsin(np.clip(f_now[:, 2], -1.0, 1.0))
    level_ok = np.linalg.norm(f_now - level, axis=1) <= p.orientation_tolerance
    pitch = np.where(level_ok, 0.0, pitch)
    why = np.full(len(q), _OK, dtype=np.intp)
    why[np.abs(pitch) > p.max_contact_pitch] = _CONTACT_PITCH
    # A level finger the limits forbid tilts the palm too: a pitched hand's palm is judged
    # once its pitch is imposed, below.
    why[level_ok & (np.linalg.norm(n_now - normal, axis=1) > p.orientation_tolerance)] = \
        _CONTACT_PALM
    why[err > p.plan_tolerance] = _CONTACT_REACH
    good = why == _OK
    redo = np.flatnonzero(good & ~level_ok)
    if redo.size:  # impose the pitch found, as the approach will ask for it
        f = np.cos(pitch[redo])[:, None] * level[redo] + np.sin(pitch[redo])[:, None] * _Z
        qr, er, dr = _reach(arms.take(redo), models, (anchor[redo], normal[redo], f), q[redo],
                            _SHAKE_ITERATIONS)
        q[redo] = qr
        why[redo[er > p.plan_tolerance]] = _CONTACT_REACH
        why[redo[(er <= p.plan_tolerance) & (dr > p.orientation_tolerance)]] = _CONTACT_PALM
    return q, pitch, why


def _solve_shake(arms: _Arms, models: list[ArmModel],
                 grips: tuple[FloatArray, FloatArray, FloatArray], q_contact: FloatArray,
                 contact_pitch: FloatArray, p: HandshakeParams, shake_hz: float) -> _Shake:
    """The shake of m candidates (rows 0..m-1 left arms, m..2m-1 right arms, at their contact).

    1. The least-motion shake: from the elbows at the contact the shake vector s; the elbows
       where both arms reach the lowest point (contact - s/2; palm normal imposed, finger free:
       the reach that moves the joints least from the contact pose) give the next s (twice).
       The highest point is reached the same way.
    2. The pitch: the finger's elevation at both ends, ``wrist_pitch_gain`` times as far from
       the contact's as in step 1, is imposed from here on (what the controllers will be asked).
    3. The same fixed point again with the pitched lowest point, so that the shake is
       ``shake_ratio`` of the elbow distance the run will really show there; then both ends are
       checked: reached, orientation met, inside the reach margin, above the floor. Rows that
       fail with the gain try once more with the least-motion pitch (gain 1).
    """
    m = len(q_contact) // 2
    anchor = grips[0]  # the palm directions follow each point (_Arms.facing)
    tol, otol = p.plan_tolerance, p.orientation_tolerance
    el = _elbows(arms, models, q_contact)
    s1, ok1 = _shake_vectors(el[:m], el[m:], p.shake_ratio)
    # Step 1 needs only the wrist's pitch, which hardly moves with the last millimetres of
    # the shake: two iterations, the second solving the lowest and the highest point at once.
    q_low1, ok1 = _fixed_point(arms, models, anchor, None, q_contact, s1, ok1, p,
                               iterations=1)
    free = np.zeros((2 * m, 2))
    q_high1 = q_contact.copy()
    sel = np.flatnonzero(ok1)
    if sel.size:
        r2 = np.concatenate([sel, sel + m])
        sub = arms.take(r2)
        s2 = np.concatenate([s1[sel], s1[sel]])
        ends = np.concatenate([anchor[r2] - 0.5 * s2, anchor[r2] + 0.5 * s2])
        sub2 = _Arms.concat([sub, sub])
        q4, e4, d4 = _reach(sub2, models, (ends, sub2.facing(ends)[0], None),
                            np.concatenate([q_low1[r2], q_contact[r2]]), _SHAKE_ITERATIONS)
        n2 = r2.size
        q_low1[r2], q_high1[r2] = q4[:n2], q4[n2:]
        reached = ((e4 <= tol) & (d4 <= otol)).reshape(4, sel.size).all(axis=0)
        ok1[sel] &= reached
        el = _elbows(sub, models, q4[:n2])
        s_new, valid = _shake_vectors(el[:sel.size], el[sel.size:], p.shake_ratio)
        ok1[sel] &= valid
        s1[sel] = np.where(valid[:, None], s_new, s1[sel])
        for end, q_end in enumerate((q4[:n2], q4[n2:])):
            fz = _hand_directions(sub, models, q_end)[1][:, 2]
            free[r2, end] = np.arcsin(np.clip(fz, -1.0, 1.0))
    mid = contact_pitch[:, None]
    out = _Shake(np.zeros(m, dtype=bool), s1.copy(), q_low1.copy(), q_high1.copy(),
                 np.zeros((2 * m, 2)), np.zeros((2 * m, 3)),
                 np.where(ok1, _OK, _SHAKE_LOW).astype(np.intp))
    todo = ok1.copy()
    for gain in dict.fromkeys((p.wrist_pitch_gain, 1.0)):
        if not todo.any():
            break
        # The gain widens the wrist's swing up to _GAINED_SWING_MAX, never beyond it (a swing
        # that is wider already stays as the least-motion reach has it).
        swing = free - mid
        cap = np.maximum(np.abs(swing), _GAINED_SWING_MAX)
        pitch = mid + np.clip(gain * swing, -cap, cap)
        s = s1.copy()
        q_low, ok = _fixed_point(arms, models, anchor, pitch[:, 0], q_low1, s, todo, p)
        out.why[todo & ~ok] = _SHAKE_LOW
        q_high = q_high1.copy()
        sel = np.flatnonzero(ok)
        if sel.size:
            r2 = np.concatenate([sel, sel + m])
            sub = arms.take(r2)
            s2 = np.concatenate([s[sel], s[sel]])
            hi = anchor[r2] + 0.5 * s2
            # The highest point, and the levels on the way, in one call.
            levels = _CHECK_LEVELS
            nl = len(levels)
            n2 = r2.size
            trio = (pitch[r2, 0], mid[r2, 0], pitch[r2, 1])
            pts = np.concatenate([anchor[r2] + lv * s2 for lv in levels])
            subs = _Arms.concat([sub] * nl)
            n_pts, l_pts = subs.facing(pts)
            fs = _pitched(l_pts, np.concatenate([np.array([shake_pitch(lv, t) for t in
                                                           zip(*trio)]) for lv in levels]))
            # Each level starts from the ends' poses blended toward it.
            q_start = np.concatenate([
                q_high1[r2] if lv == 0.5 else q_contact[r2] + 2.0 * abs(lv) * (
                    (q_high1[r2] if lv > 0 else q_low[r2]) - q_contact[r2])
                for lv in levels])
            qx, ex, dx = _reach(subs, models, (pts, n_pts, fs), q_start, _SHAKE_ITERATIONS)
            qh = qx[:n2]
            reached = ((ex <= tol) & (dx <= otol)).reshape(nl, n2).all(axis=0)
            eh, dh = np.where(reached, 0.0, np.inf), np.zeros(n2)
            q_high[r2] = qh
            lo = anchor[r2] - 0.5 * s2
            # The palm (a box centred on the anchor, pitched) clears the floor: the lower base.
            floor = np.minimum(arms.base[r2, 2], arms.base[np.concatenate([sel + m, sel]), 2])
            tilt = np.abs(pitch[r2, 0])
            corner = sub.palm[:, 1] * np.cos(tilt) + sub.palm[:, 0] * np.sin(tilt)
            checks = ((_SHAKE_PATH, (eh <= tol) & (dh <= otol)),
                      (_SHAKE_REACH, sub.within_reach(hi, p.reach_margin)
                       & sub.within_reach(lo, p.reach_margin)),
                      (_SHAKE_FLOOR, lo[:, 2] - corner >= floor
                       + p.floor_clearance * arms.scale[r2]),
                      (_SHAKE_SPEED, _within_speed(
                          levels, qx.reshape(nl, n2, -1), q_low[r2], q_contact[r2],
                          shake_hz, _SPEED_FRACTION * sub.speed)))
            for code, passed in reversed(checks):  # the first failed check is kept
                both_pass = passed[:sel.size] & passed[sel.size:]
                out.why[sel[~both_pass]] = code
                ok[sel] &= both_pass
        done = np.flatnonzero(ok)
        r2 = np.concatenate([done, done + m])
        out.ok[done] = True
        out.why[done] = _OK
        out.shake[done] = s[done]
        out.q_low[r2], out.q_high[r2], out.pitch[r2] = q_low[r2], q_high[r2], pitch[r2]
        todo &= ~ok
    sel = np.flatnonzero(out.ok)
    r2 = np.concatenate([sel, sel + m])
    if r2.size:
        out.elbows_low[r2] = _elbows(arms.take(r2), models, out.q_low[r2])
    return out


def _within_speed(levels: Sequence[float], q_levels: FloatArray, q_low: FloatArray,
                  q_contact: FloatArray, shake_hz: float, limit: FloatArray
                  ) -> npt.NDArray[np.bool_]:
    """Whether the joints keep inside ``limit`` (k, n) [rad/s] along a shake at ``shake_hz``.

    Judged from their angles at the checked ``levels`` (q_levels (len(levels), k, n)), the
    lowest point and the contact.

    The path's level moves as half cosines (ShakePath): at level l its speed is at most
    pi f sqrt(1 - 4 l^2) in the full strokes and pi f sqrt(1 - (1 - 4|l|)^2) in the quarter
    strokes from and back to the contact; each joint's speed is its slope between neighbouring
    levels times that speed at their middle.
    """
    lv = np.array([-0.5, 0.0, *levels])
    qs = np.concatenate([q_low[None], q_contact[None], q_levels])
    order = np.argsort(lv, kind="stable")
    lv, qs = lv[order], qs[order]
    dl = np.diff(lv)
    mid = 0.5 * (lv[1:] + lv[:-1])
    rate = math.pi * shake_hz * np.maximum(
        np.sqrt(np.clip(1.0 - 4.0 * mid * mid, 0.0, None)),
        np.sqrt(np.clip(1.0 - (1.0 - 4.0 * np.abs(mid)) ** 2, 0.0, None)))
    speed = np.abs(np.diff(qs, axis=0)) / dl[:, None, None] * rate[:, None, None]
    out: npt.NDArray[np.bool_] = np.all(speed <= limit[None], axis=(0, 2))
    return out


def _pitched(level: FloatArray, pitch: FloatArray) -> FloatArray:
    """(k, 3) the level finger directions raised by ``pitch`` (k,) [rad]."""
    out: FloatArray = np.cos(pitch)[:, None] * level + np.sin(pitch)[:, None] * _Z
    return out


def _fixed_point(arms: _Arms, models: list[ArmModel], anchor: FloatArray,
                 pitch: FloatArray | None, q0: FloatArray, s: FloatArray,
                 ok: npt.NDArray[np.bool_], p: HandshakeParams, iterations: int | None = None
                 ) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Iterate s <- shake of the elbows where both arms reach the lowest point contact - s/2.

    ``pitch`` is imposed at the lowest point (or left free when None); the iteration starts
    from ``q0`` and runs on the rows still ``ok``. ``s`` (m, 3) is updated in place.

    Returns:
        The angles at the lowest point and which rows settled (with a fixed number of
        ``iterations``: which rows were reached).
    """
    m = len(s)
    ok = ok.copy()
    settled = np.zeros(m, dtype=bool)
    q = q0.copy()
    last = np.zeros((m, 3))  # the previous step's residual f(s) - s, per row
    for it in range(iterations or _FIXED_POINT_ITERATIONS):
        act = np.flatnonzero(ok & ~settled)
        if not act.size:
            break
        r2 = np.concatenate([act, act + m])
        sub = arms.take(r2)
        s2 = np.concatenate([s[act], s[act]])
        low = anchor[r2] - 0.5 * s2
        n_low, l_low = sub.facing(low)
        qa, ea, da = _reach(sub, models, (low, n_low,
                                          None if pitch is None else _pitched(l_low, pitch[r2])),
                            q[r2], _SHAKE_ITERATIONS)
        q[r2] = qa
        na = act.size
        el = _elbows(sub, models, qa)
        s_new, valid = _shake_vectors(el[:na], el[na:], p.shake_ratio)
        reached = (ea <= p.plan_tolerance) & (da <= p.orientation_tolerance)
        good = valid & reached[:na] & reached[na:]
        d = s_new - s[act]
        moved = np.linalg.norm(d, axis=1)
        # Secant step on the residual: with the contraction c estimated from the last two
        # residuals, s + d / (1 - c) lands where a plain fixed point would converge to.
        prev = last[act]
        c = np.einsum("ki,ki->k", d, prev) / np.maximum(np.einsum("ki,ki->k", prev, prev),
                                                        1e-30)
        c = np.clip(np.where(it > 0, c, 0.0), -0.8, 0.8)
        last[act] = d
        step = d / (1.0 - c)[:, None]
        s[act] = np.where(good[:, None], s[act] + step, s[act])
        ok[act[~good]] = False
        settled[act[good & (moved < p.shake_tolerance)]] = True
    return q, ok if iterations else ok & settled


def _contacts(sl: FloatArray, sr: FloatArray, lift: FloatArray, ws: FloatArray) -> FloatArray:
    """(k, 3) contacts at fractions ``ws`` from the left to the right shoulder, ``lift`` [m] up."""
    out: FloatArray = sl + ws[:, None] * (sr - sl)
    out[:, 2] += lift
    return out


def _to_local(v: FloatArray, cs: FloatArray) -> FloatArray:
    """World vectors (k, 3) into the unrotated base frame: Rz(-yaw) v."""
    c, s = cs[:, 0], cs[:, 1]
    return np.column_stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]])


def _to_world(v: FloatArray, cs: FloatArray) -> FloatArray:
    c, s = cs[:, 0], cs[:, 1]
    return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]])


def _reach(arms: _Arms, models: list[ArmModel],
           grips: tuple[FloatArray, FloatArray | None, FloatArray | None], q0: FloatArray,
           iterations: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Solve the IK of one grip target per row on that row's arm.

    Rows are solved in their arm's base frame, unscaled, grouped by unmounted arm; a direction
    given as None is left free.

    Returns:
        (q (k, n) [rad], position residual (k,) [m], direction residual (k,) [unit vectors'
        difference]).
    """
    anchor, normal, finger = grips
    local = _to_local(anchor - arms.base, arms.cs) / arms.scale[:, None]
    ln = None if normal is None else _to_local(normal, arms.cs)
    lf = None if finger is None else _to_local(finger, arms.cs)
    q = np.empty_like(q0)
    err = np.empty(len(q0))
    derr = np.empty(len(q0))
    cfg = _IK_CONFIGS[iterations]
    for g in np.unique(arms.group):
        sel = np.flatnonzero(arms.group == g)
        res = solve_reach_batch(models[g], local[sel], None if ln is None else ln[sel],
                                None if lf is None else lf[sel], q0[sel],
                                tolerance_m=_IK_TOLERANCE_M / arms.scale[sel], config=cfg)
        q[sel] = res.q
        err[sel] = res.error_m * arms.scale[sel]
        derr[sel] = res.direction_error
    return q, err, derr


def _elbows(arms: _Arms, models: list[ArmModel], q: FloatArray) -> FloatArray:
    """(k, 3) world elbow points of each row's arm at ``q``."""
    out = np.empty((len(q), 3))
    for g in np.unique(arms.group):
        sel = np.flatnonzero(arms.group == g)
        model = models[g]
        elbow = model.joint_names.index(model.description.elbow_joint)
        out[sel] = model.fk_batch(q[sel]).joint_positions[:, elbow]
    world: FloatArray = arms.base + _to_world(out, arms.cs) * arms.scale[:, None]
    return world


def _hand_directions(arms: _Arms, models: list[ArmModel], q: FloatArray
                     ) -> tuple[FloatArray, FloatArray]:
    """(k, 3) world palm normals and finger directions of each row's arm at ``q``."""
    n = np.empty((len(q), 3))
    f = np.empty((len(q), 3))
    for g in np.unique(arms.group):
        sel = np.flatnonzero(arms.group == g)
        model = models[g]
        rot = model.fk_batch(q[sel]).rotation
        hand = model.description.hand
        n[sel] = rot @ np.array(hand.palm_normal)
        f[sel] = rot @ np.array(hand.finger_axis)
    return _to_world(n, arms.cs), _to_world(f, arms.cs)


def _shake_vectors(elbow_left: FloatArray, elbow_right: FloatArray, ratio: float
                   ) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """:func:`shake_vector` per row, with a validity mask where it would raise."""
    e = elbow_right - elbow_left
    dist = np.linalg.norm(e, axis=1)
    u = e / np.maximum(dist, 1e-300)[:, None]
    s = _Z - u[:, 2:3] * u
    ns = np.linalg.norm(s, axis=1)
    valid = (dist >= 1e-9) & (ns >= 1e-6)
    out: FloatArray = ratio * dist[:, None] * s / np.maximum(ns, 1e-300)[:, None]
    return out, valid
