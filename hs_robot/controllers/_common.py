"""Shared machinery of the joint-angle controllers.

Every controller step has the same frame around its own solver:

1. :func:`begin` validates the target (through :meth:`HandTarget.of`, so a non-finite target
   raises ``ValueError`` before anything else happens), the joint angles and ``dt``, and computes
   this frame's *feasible box*: the joint limits intersected with ``max_speed * dt`` around the
   input angles. Solvers keep their iterates inside it, so what they converge to is what the arm
   can actually do in one frame.
2. The solver iterates in plain floats (numpy's per-call overhead dominates on 3-vectors).
3. :func:`finish` passes the result through :func:`hs_robot.safety.limit_command` (the one shared
   clamp; for an in-box iterate it changes nothing) and judges reachability.

Also here: float vector helpers, the coordinate-wise sweep shared by CCD and the fuzzy
controller (whose angular error is the CCD angle), the joint-space predictor that warm-starts
the IK solvers, and the task-priority helpers of the orientation paths.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, NamedTuple, TypeVar

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel, Chain
from hs_robot.config import check_float
from hs_robot.controllers.base import Controller, HandTarget, StepResult
from hs_robot.errors import ConfigError
from hs_robot.safety import limit_command

FloatArray = npt.NDArray[np.float64]
Vec3 = tuple[float, float, float]

#: Below this |J^T e| / (|e| * reach) the hand is at a local minimum of the distance to the target
#: (stretched out, or pressed against joint limits): no joint can bring it closer.
STALL_RATIO = 1e-3


# --- configuration -------------------------------------------------------------------------------
@dataclass(frozen=True)
class SolverConfig:
    """Parameters every controller shares.

    Attributes:
        tolerance_m: the solver stops iterating within a frame once the hand is this close to the
            target [m].
        reach_tolerance_m: a hand farther than this from the target, with no joint able to bring
            it closer, marks the target unreachable [m].
    """

    tolerance_m: float = 1e-5
    reach_tolerance_m: float = 1e-3

    def __post_init__(self) -> None:
        src = f"{type(self).__name__}"
        check_float(self.tolerance_m, src, "tolerance_m", lo=0.0, hi=0.1, lo_open=True)
        check_float(self.reach_tolerance_m, src, "reach_tolerance_m", lo=0.0, hi=1.0,
                    lo_open=True)


@dataclass(frozen=True)
class JacobianSolverConfig(SolverConfig):
    """Parameters the Jacobian solvers (JT, DLS) share.

    Attributes:
        iterations: maximum iterations per frame.
        error_clamp_reach: the position error followed in one step is clamped to this fraction
            of the arm's reach, keeping each step where the linearisation holds.
        orientation_clamp: largest hand-direction error followed in one step (unit vectors'
            difference, 0.5 is about 29 degrees).
        predict: warm-start each frame from the last joint increment while the target moves.
    """

    iterations: int = 1
    error_clamp_reach: float = 0.2
    orientation_clamp: float = 0.5
    predict: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        src = type(self).__name__
        check_int(self.iterations, src, "iterations", 1, 1000)
        check_float(self.error_clamp_reach, src, "error_clamp_reach", lo=0.0, hi=10.0,
                    lo_open=True)
        check_float(self.orientation_clamp, src, "orientation_clamp", lo=0.0, hi=2.0,
                    lo_open=True)
        check_bool(self.predict, src, "predict")


def check_int(value: object, source: str, field: str, lo: int, hi: int) -> int:
    """An integer in [lo, hi], or ConfigError naming the field and range."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(source, field, f"must be an integer in [{lo}, {hi}], got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(source, field, f"must be in [{lo}, {hi}], got {value}")
    return value


def check_bool(value: object, source: str, field: str) -> bool:
    """A true/false flag, or ConfigError naming the field."""
    if not isinstance(value, bool):
        raise ConfigError(source, field, f"must be true or false, got {value!r}")
    return value


C = TypeVar("C", bound=SolverConfig)


def build_config(cls: type[C], config: C | None, params: Mapping[str, Any], source: str) -> C:
    """``config`` (or the defaults) with ``params`` overriding fields; unknown names rejected."""
    base = cls() if config is None else config
    known = {f.name for f in fields(cls)}
    for key in params:
        if key not in known:
            raise ConfigError(source, key, f"unknown parameter; valid: {', '.join(sorted(known))}")
    return replace(base, **params) if params else base


# --- float vector helpers ------------------------------------------------------------------------
def cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def rotate(v: Vec3, w: Vec3, c: float, s: float) -> Vec3:
    """``v`` rotated about the unit axis ``w`` by the angle with cosine ``c`` and sine ``s``."""
    k = (w[0] * v[0] + w[1] * v[1] + w[2] * v[2]) * (1.0 - c)
    return (
        v[0] * c + (w[1] * v[2] - w[2] * v[1]) * s + w[0] * k,
        v[1] * c + (w[2] * v[0] - w[0] * v[2]) * s + w[1] * k,
        v[2] * c + (w[0] * v[1] - w[1] * v[0]) * s + w[2] * k,
    )


# --- the frame around every solver ---------------------------------------------------------------
class Frame(NamedTuple):
    """One prepared controller step.

    Attributes:
        target: the validated target.
        position: target position [m].
        normal, finger: desired palm normal / finger direction (unit), or None.
        q_in: (n,) the input joint angles [rad], as given.
        q: start iterate [rad], the input brought inside the limits (list of n floats).
        lo, hi: this frame's feasible box [rad]: limits intersected with max_speed * dt.
        dt: frame period [s].
    """

    target: HandTarget
    position: Vec3
    normal: Vec3 | None
    finger: Vec3 | None
    q_in: FloatArray
    q: list[float]
    lo: list[float]
    hi: list[float]
    dt: float


def _vec(v: FloatArray | None) -> Vec3 | None:
    if v is None:
        return None
    x, y, z = v.tolist()
    return (x, y, z)


def begin(arm: ArmModel, q: Sequence[float] | FloatArray, target: HandTarget | npt.ArrayLike,
          dt: float) -> Frame:
    """Validate one step's inputs and compute its feasible box.

    Raises:
        ValueError: a non-finite or malformed target, joint vector or ``dt``. Nothing has been
            changed when it is raised: callers change their state only after this returns.
    """
    tgt = HandTarget.of(target)
    q_in = np.asarray(q, dtype=np.float64)
    if q_in.shape != (arm.n,):
        raise ValueError(f"joint angles must have shape ({arm.n},), got {q_in.shape}")
    ql: list[float] = q_in.tolist()
    if not all(map(math.isfinite, ql)):
        raise ValueError(f"joint angles must be finite, got {ql}")
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"frame period dt must be a number, got {dt!r}") from None
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"frame period dt must be finite and > 0 s, got {dt!r}")
    lo_l, hi_l, spd = _limits(arm)
    start: list[float] = []
    lo: list[float] = []
    hi: list[float] = []
    # The same arithmetic as limit_command, so its final clamp of an in-box iterate is a no-op.
    for x, a, b, v in zip(ql, lo_l, hi_l, spd):
        base = a if x < a else b if x > b else x
        step = v * dt
        start.append(base)
        y = base - step
        lo.append(a if y < a else b if y > b else y)
        y = base + step
        hi.append(a if y < a else b if y > b else y)
    px, py, pz = tgt.position.tolist()
    # tuple.__new__: the generated NamedTuple constructor is a Python call (this runs every step).
    return tuple.__new__(Frame, (tgt, (px, py, pz), _vec(tgt.normal), _vec(tgt.finger), q_in,
                                 start, lo, hi, dt))


_LIMIT_CACHE: dict[int, tuple[list[float], list[float], list[float], ArmModel]] = {}


def _limits(arm: ArmModel) -> tuple[list[float], list[float], list[float]]:
    """The arm's limits and speeds as float lists (cached per arm object)."""
    hit = _LIMIT_CACHE.get(id(arm))
    if hit is None or hit[3] is not arm:
        hit = (arm.limits[:, 0].tolist(), arm.limits[:, 1].tolist(), arm.max_speed.tolist(), arm)
        _LIMIT_CACHE[id(arm)] = hit
    return hit[0], hit[1], hit[2]


_ORDER_CACHE: dict[tuple[int, bool], tuple[tuple[int, ...], ArmModel]] = {}


def joint_order(arm: ArmModel, oriented: bool) -> tuple[int, ...]:
    """Joint indices from the hand back to the base, for coordinate-wise solvers.

    Without an orientation task the last joint is left out when the grip anchor lies on its axis
    (a roll about the forearm): it can never move the hand.
    """
    key = (id(arm), oriented)
    hit = _ORDER_CACHE.get(key)
    if hit is None or hit[1] is not arm:
        order = list(range(arm.n - 1, -1, -1))
        if not oriented:
            d = arm.description
            anchor = d.hand.grip_anchor
            if math.sqrt(dot(cross(anchor, d.joints[-1].axis), cross(anchor, d.joints[-1].axis))
                         ) <= 1e-12 * max(1.0, math.sqrt(dot(anchor, anchor))):
                order.pop(0)
        hit = (tuple(order), arm)
        _ORDER_CACHE[key] = hit
    return hit[0]


def wrist_joints(arm: ArmModel) -> frozenset[int]:
    """Indices of the joints after the elbow (they carry the hand orientation)."""
    elbow = arm.joint_names.index(arm.description.elbow_joint)
    return frozenset(range(elbow + 1, arm.n))


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def finish(arm: ArmModel, frame: Frame, q: Sequence[float], iterations: int,
           reach_tolerance_m: float, *, chain: Chain | None = None,
           hand: Vec3 | None = None) -> StepResult:
    """Apply the shared safety clamp to the solver's result and judge reachability.

    The target is flagged unreachable when it lies beyond the reach sphere (if the arm has a
    fixed shoulder), or when the hand, more than ``reach_tolerance_m`` from it, has come to rest
    (:func:`at_rest`) where no joint can bring it closer (:func:`stalled`). A hand still moving
    toward a target inside the sphere is not judged yet.

    Args:
        q: the solver's final iterate [rad] (inside the frame's box).
        chain: forward kinematics at ``q`` if the solver has it, else None.
        hand: the hand position at ``q`` if the solver knows it exactly (without a chain).
    """
    out = limit_command(q, frame.q_in, arm.limits, arm.max_speed, frame.dt).q
    out.setflags(write=False)
    qo: list[float] = out.tolist()
    if qo != (q if isinstance(q, list) else list(q)):
        # Only round-off can get here (iterates stay in the box); recompute to stay exact.
        chain = arm.chain(qo)
    if chain is not None:
        hand = chain.hand
    elif hand is None:
        chain = arm.chain(qo)
        hand = chain.hand
    t = frame.position
    ex, ey, ez = t[0] - hand[0], t[1] - hand[1], t[2] - hand[2]
    err = math.sqrt(ex * ex + ey * ey + ez * ez)
    reachable = True
    if err > reach_tolerance_m:
        shoulder = _fixed_shoulder(arm)
        if shoulder is not None and math.dist(shoulder, t) > arm.reach:
            reachable = False
        elif at_rest(frame, qo):
            if chain is None:
                chain = arm.chain(qo)
            reachable = not stalled(arm, chain, qo, (ex, ey, ez), err)
    return tuple.__new__(StepResult, (out, reachable, iterations, err))


#: A solver whose joints all moved less than this fraction of their per-frame speed limit has come
#: to rest; only then is a remaining error judged (a moving arm is still getting closer).
REST_FRACTION = 0.01


def at_rest(frame: Frame, q: Sequence[float]) -> bool:
    """True if no joint moved more than REST_FRACTION of its speed limit this frame."""
    for x, x0, a, b in zip(q, frame.q, frame.lo, frame.hi):
        if abs(x - x0) > REST_FRACTION * 0.5 * (b - a):
            return False
    return True


def inside_reach(arm: ArmModel, target: Vec3, margin: float) -> Vec3:
    """``target``, or if it lies beyond the reach sphere the sphere's nearest point, pulled
    ``margin`` [fraction of the reach] inside. Unchanged when the shoulder moves with the joints
    (no fixed sphere).
    """
    shoulder = _fixed_shoulder(arm)
    if shoulder is None:
        return target
    dx, dy, dz = target[0] - shoulder[0], target[1] - shoulder[1], target[2] - shoulder[2]
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    r = arm.reach * (1.0 - margin)
    if d <= r:
        return target
    k = r / d
    return (shoulder[0] + dx * k, shoulder[1] + dy * k, shoulder[2] + dz * k)


_SHOULDER_CACHE: dict[int, tuple[Vec3 | None, ArmModel]] = {}


def _fixed_shoulder(arm: ArmModel) -> Vec3 | None:
    """The shoulder point if no joint angle moves it (it sits on the first joint's axis)."""
    hit = _SHOULDER_CACHE.get(id(arm))
    if hit is None or hit[1] is not arm:
        fixed = None
        if arm.n > 1:
            d = arm.description
            o = d.joints[1].origin
            if math.sqrt(dot(cross(o, d.joints[0].axis), cross(o, d.joints[0].axis))) < 1e-12:
                p = arm.chain([0.0] * arm.n).positions[1]
                fixed = (p[0], p[1], p[2])
        hit = (fixed, arm)
        _SHOULDER_CACHE[id(arm)] = hit
    return hit[0]


def stalled(arm: ArmModel, chain: Chain, q: Sequence[float], e: Vec3, err: float) -> bool:
    """True if no joint, within its limits, can bring the hand closer to the target.

    The target is then either outside the reach sphere or behind the joint limits: the hand sits
    at a local minimum of the distance (the gradient J^T e, with joints pushing against a limit
    removed, vanishes).
    """
    shoulder = chain.positions[1] if len(chain.positions) > 1 else chain.positions[0]
    t = (chain.hand[0] + e[0], chain.hand[1] + e[1], chain.hand[2] + e[2])
    if math.dist(shoulder, t) > arm.reach:
        return True
    lo_l, hi_l, _ = _limits(arm)
    h = chain.hand
    g2 = 0.0
    for p, w, x, a, b in zip(chain.positions, chain.axes, q, lo_l, hi_l):
        gi = dot(cross(w, (h[0] - p[0], h[1] - p[1], h[2] - p[2])), e)
        if (gi > 0.0 and x >= b - 1e-9) or (gi < 0.0 and x <= a + 1e-9):
            continue
        g2 += gi * gi
    return math.sqrt(g2) < STALL_RATIO * err * arm.reach


# --- warm start ----------------------------------------------------------------------------------
class Predictor:
    """Joint-space predictor that warm-starts an iterative solver when the target moves.

    Between frames of a smoothly moving target the last joint increment is the best guess of the
    next one: the start is q + gain * (q - q_prev) (a first-order predictor at gain 1; the
    solver then corrects from there; below 1 it leaks, see the fuzzy controller). It only fires
    when the target moved and the frame period is unchanged, so static targets and planning loops
    (large dt, constant target) run the plain solver.
    """

    def __init__(self, gain: float = 1.0) -> None:
        self.gain = gain
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame."""
        self._q: list[float] | None = None
        self._target: Vec3 | None = None
        self._dt = 0.0

    def guess(self, frame: Frame) -> list[float]:
        """Start iterate for this frame (inside the frame's box)."""
        q = frame.q
        prev = self._q
        g = self.gain
        if (g == 0.0 or prev is None or self._target == frame.position
                or abs(frame.dt - self._dt) > 1e-6 * self._dt):
            return list(q)
        guess: list[float] = []
        for x, p, a, b in zip(q, prev, frame.lo, frame.hi):
            y = 2.0 * x - p if g == 1.0 else x + g * (x - p)
            guess.append(a if y < a else b if y > b else y)
        return guess

    def update(self, frame: Frame) -> None:
        """Remember this frame (call once the step has succeeded)."""
        self._q = frame.q
        self._target = frame.position
        self._dt = frame.dt


class TaskPrioritySolver(Controller):
    """Shared frame of the Jacobian solvers (JT, DLS): a position-only path and a path with an
    orientation task, both warm-started by a :class:`Predictor` when ``config.predict``.

    Subclasses set ``config`` (a :class:`SolverConfig` with ``predict``) and implement the two
    paths, each returning (q, forward kinematics at q, iterations).
    """

    config: Any

    def __init__(self, arm: ArmModel, **params: Any) -> None:
        super().__init__(arm, **params)
        self._predictor = Predictor()

    def reset(self) -> None:
        self._predictor.reset()

    def solve(
        self, q: Sequence[float] | FloatArray, target: HandTarget | npt.ArrayLike, dt: float
    ) -> StepResult:
        frame = begin(self.arm, q, target, dt)
        start = self._predictor.guess(frame) if self.config.predict else list(frame.q)
        if frame.normal is None and frame.finger is None:
            qs, chain, its = self._solve_position(frame, start)
        else:
            qs, chain, its = self._solve_oriented(frame, start)
        result = finish(self.arm, frame, qs, its, self.config.reach_tolerance_m, chain=chain)
        self._predictor.update(frame)
        return result

    @abc.abstractmethod
    def _solve_position(self, frame: Frame, q: list[float]) -> tuple[list[float], Chain, int]:
        """Iterations toward a position-only target."""

    @abc.abstractmethod
    def _solve_oriented(self, frame: Frame, q: list[float]) -> tuple[list[float], Chain, int]:
        """Iterations toward a target with a hand orientation."""


# --- coordinate-wise sweeps (CCD, fuzzy) ---------------------------------------------------------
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

    Returns:
        (hand position at the new q [m], largest |joint change| [rad]).
    """
    c = arm.chain(q)
    hand = c.hand
    tx, ty, tz = frame.position
    want_n, want_f = frame.normal, frame.finger
    oriented = want_n is not None or want_f is not None
    nrm, fng = arm.hand_rotation_axes(c.rotation) if oriented else (hand, hand)
    lo, hi = frame.lo, frame.hi
    positions, axes = c.positions, c.axes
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
        s = vx * wux + vy * wuy + vz * wuz
        cc = vx * ux + vy * uy + vz * uz - (vx * wx + vy * wy + vz * wz) * wu
        if oriented and i in wrist:
            for want, now in ((want_n, nrm), (want_f, fng)):
                if want is not None:
                    s += weight * dot(want, cross(w, now))
                    cc += weight * (dot(want, now) - dot(want, w) * dot(now, w))
        if s * s + cc * cc <= eps * eps:
            continue
        theta = math.atan2(s, cc)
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


def min_eigenvalue(a00: float, a01: float, a02: float, a11: float, a12: float, a22: float
                   ) -> float:
    """Smallest eigenvalue of a symmetric 3x3 matrix (closed form, Smith 1961)."""
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    m = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - m, a11 - m, a22 - m
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
    if p2 <= 1e-30 * (m * m + 1e-300):
        return m
    p = math.sqrt(p2 / 6.0)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
           + a02 * (a01 * a12 - b11 * a02))
    r = det / (2.0 * p * p * p)
    r = -1.0 if r < -1.0 else 1.0 if r > 1.0 else r
    return m + 2.0 * p * math.cos(math.acos(r) / 3.0 + 2.0 * math.pi / 3.0)


def solve3_sym(a00: float, a01: float, a02: float, a11: float, a12: float, a22: float,
               y: Vec3) -> Vec3:
    """Solve A z = y for a symmetric positive definite 3x3 A (cofactors; A well conditioned)."""
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    inv = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    y0, y1, y2 = y
    return ((c00 * y0 + c01 * y1 + c02 * y2) * inv,
            (c01 * y0 + c11 * y1 + c12 * y2) * inv,
            (c02 * y0 + c12 * y1 + c22 * y2) * inv)


def full_rank3(a00: float, a01: float, a02: float, a11: float, a12: float, a22: float,
               det: float, tol2: float) -> bool:
    """True if the symmetric positive semi-definite 3x3 A (with determinant ``det``) has its
    smallest eigenvalue above ``tol2``.

    The eigenvalue is needed only near the threshold: lambda_min >= 4 det / trace^2 (the other
    two eigenvalues multiply to at most (trace / 2)^2), so when that bound clears twice the
    threshold -- a margin far above the determinant's round-off -- the answer is already known.
    """
    tr = a00 + a11 + a22
    if 2.0 * det > tol2 * tr * tr:
        return True
    return min_eigenvalue(a00, a01, a02, a11, a12, a22) > tol2


def null_space_direction_step(j1: Sequence[Vec3], axes: Sequence[Vec3], dirs: Sequence[Vec3],
                              errs: Sequence[Vec3], free: Sequence[bool], q: Sequence[float],
                              lo: Sequence[float], hi: Sequence[float], tol: float
                              ) -> list[float] | None:
    """:func:`null_space_step` with Buss's transpose step for a hand-direction task, in floats.

    The secondary task is "direction d_k should move by e_k" for the hand directions ``dirs``
    (palm normal, finger), whose Jacobian columns are axis_i x d_k; ``j1`` holds the primary
    (position) Jacobian's columns. The products with that Jacobian reduce to cross products:
    J2^T e = [axis_i . u] with u = sum_k d_k x e_k, and J2 g = [w x d_k] with w = sum_i g_i axis_i,
    so it is never built. The null-space projection is N h = h - J1^T (J1 J1^T)^-1 J1 h, equal
    to the SVD projector of :func:`null_space_projector` when J1 (restricted to the moving joints)
    has full rank 3 with every singular value above ``tol``; otherwise None is returned so the
    caller can take the SVD path.
    """
    # This runs every iteration of the JT orientation path: one pass in the common case (no
    # joint pushed against the box), no per-pass index lists, the eigenvalue only when needed.
    n = len(q)
    ux = uy = uz = 0.0
    for (dx, dy, dz), (ex, ey, ez) in zip(dirs, errs):
        ux += dy * ez - dz * ey
        uy += dz * ex - dx * ez
        uz += dx * ey - dy * ex
    h_all = [wx * ux + wy * uy + wz * uz for wx, wy, wz in axes]
    tol2 = tol * tol
    rng = range(n)
    active = list(free)
    step = [0.0] * n
    for _ in rng:
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        y0 = y1 = y2 = 0.0
        anyactive = False
        for i in rng:
            if active[i]:
                anyactive = True
                x, y, z = j1[i]
                a00 += x * x
                a01 += x * y
                a02 += x * z
                a11 += y * y
                a12 += y * z
                a22 += z * z
                h = h_all[i]
                y0 += x * h
                y1 += y * h
                y2 += z * h
        if not anyactive:
            return [0.0] * n
        # (J1 J1^T)^-1 J1 h by cofactors (A is well conditioned once full_rank3 holds).
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        det = a00 * c00 + a01 * c01 + a02 * c02
        if not full_rank3(a00, a01, a02, a11, a12, a22, det, tol2):
            return None
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        inv = 1.0 / det
        z0 = (c00 * y0 + c01 * y1 + c02 * y2) * inv
        z1 = (c01 * y0 + c11 * y1 + c12 * y2) * inv
        z2 = (c02 * y0 + c12 * y1 + c22 * y2) * inv
        step = [0.0] * n
        ox = oy = oz = 0.0
        for i in rng:
            if active[i]:
                x, y, z = j1[i]
                g = h_all[i] - (x * z0 + y * z1 + z * z2)
                step[i] = g
                wx, wy, wz = axes[i]
                ox += g * wx
                oy += g * wy
                oz += g * wz
        vv = 0.0
        for dx, dy, dz in dirs:
            vx, vy, vz = oy * dz - oz * dy, oz * dx - ox * dz, ox * dy - oy * dx
            vv += vx * vx + vy * vy + vz * vz
        alpha = (ox * ux + oy * uy + oz * uz) / vv if vv > 1e-300 else 0.0
        blocked = False
        for i in rng:
            if active[i]:
                s = alpha * step[i]
                step[i] = s
                if (s > 0.0 and q[i] >= hi[i]) or (s < 0.0 and q[i] <= lo[i]):
                    active[i] = False
                    blocked = True
        if not blocked:
            break
    scale = 1.0
    for x, d, a, b in zip(q, step, lo, hi):
        if d > 0.0 and x + d > b:
            scale = min(scale, max(b - x, 0.0) / d)
        elif d < 0.0 and x + d < a:
            scale = min(scale, max(x - a, 0.0) / -d)
    return step if scale == 1.0 else [scale * d for d in step]


def null_space_projector(jac: FloatArray, tol: float) -> FloatArray:
    """(n, n) orthogonal projector onto the null space of ``jac`` (k, n).

    Exact (I - V_r V_r^T over the singular values above ``tol``), not the damped
    I - J^T (J J^T + lambda^2)^-1 J: a damped projector leaks the secondary task into the primary
    one, which then settles with a residual error wherever the two disagree.
    """
    _, sv, vt = np.linalg.svd(jac)
    vr = vt[: int(np.count_nonzero(sv > tol))]
    out: FloatArray = np.eye(jac.shape[1]) - vr.T @ vr
    return out


def fit_scale(q: FloatArray, step: FloatArray, lo: FloatArray, hi: FloatArray) -> float:
    """Largest s in [0, 1] with lo <= q + s * step <= hi (``q`` itself inside)."""
    s = 1.0
    for x, d, a, b in zip(q.tolist(), step.tolist(), lo.tolist(), hi.tolist()):
        if d > 0.0 and x + d > b:
            s = min(s, max(b - x, 0.0) / d)
        elif d < 0.0 and x + d < a:
            s = min(s, max(x - a, 0.0) / -d)
    return s


def null_space_step(j1: FloatArray, j2: FloatArray, e2: FloatArray, free: npt.NDArray[np.bool_],
                    q: FloatArray, lo: FloatArray, hi: FloatArray, tol: float,
                    damping2: float | None) -> FloatArray:
    """Step of a secondary task that leaves the primary task alone, fitted into the box.

    The step moves only ``free`` joints, lies in the null space of the primary Jacobian ``j1``
    (k1, n) restricted to them, and reduces the secondary error ``e2`` (k2,) with Jacobian ``j2``
    (k2, n): a damped least-squares step (damping ``damping2``) or, with ``damping2`` None, a
    transpose step with Buss's step size. Joints resting on a bound that the step pushes outward
    are dropped and the step recomputed; then the whole step is scaled down to fit the box from
    ``q`` (scaling keeps it in the null space, clipping joint by joint would not).
    """
    n = q.size
    active = free.copy()
    step = np.zeros(n)
    for _ in range(n):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            return np.zeros(n)
        j2n = j2[:, idx] @ null_space_projector(j1[:, idx], tol)
        if damping2 is None:
            g = j2n.T @ e2
            v = j2n @ g
            vv = float(v @ v)
            d = (float(e2 @ v) / vv) * g if vv > 1e-300 else np.zeros(idx.size)
        else:
            d = j2n.T @ np.linalg.solve(j2n @ j2n.T + damping2 * np.eye(j2n.shape[0]), e2)
        step = np.zeros(n)
        step[idx] = d
        blocked = active & (((step > 0.0) & (q >= hi)) | ((step < 0.0) & (q <= lo)))
        if not blocked.any():
            break
        active &= ~blocked
    out: FloatArray = fit_scale(q, step, lo, hi) * step
    return out
