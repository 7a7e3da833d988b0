"""The frame around every controller step: inputs checked, a feasible box, a safe result.

Every controller step has the same frame around its own solver:

1. :func:`begin` validates the target (as :class:`HandTarget` does, so a non-finite target
   raises ``ValueError`` before anything else happens), the joint angles and ``dt``, and takes
   this frame's *feasible box* from :func:`hs_robot.safety.feasible_box`: the joint limits
   intersected with ``max_speed * dt`` around the input angles. Solvers keep their iterates
   inside it (:func:`clip_step`), so what they converge to is what the arm can actually do in
   one frame.
2. The solver iterates in plain floats (numpy's per-call overhead dominates on 3-vectors).
3. :func:`finish` makes the result admissible: an iterate inside the box is what
   :func:`hs_robot.safety.limit_command` (the one shared clamp, which projects onto the same
   box) would return unchanged, anything else goes through it. Then it flags a target beyond
   the reach sphere and a hand stalled short of the target (:mod:`hs_robot.controllers.reach`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel, Chain
from hs_robot.arm.floatmath import Vec3
from hs_robot.controllers.arm_facts import ArmFacts, arm_facts
from hs_robot.controllers.base import HandTarget, StepResult, target_position
from hs_robot.controllers.reach import beyond_reach, stalled
from hs_robot.safety import feasible_box, limit_command

FloatArray = npt.NDArray[np.float64]

_F64 = np.dtype(np.float64)


_PACKERS: dict[int, Callable[..., bytes]] = {}


def _frozen_vector(q: list[float]) -> FloatArray:
    """A read-only float64 array of ``q``, as a view of immutable bytes.

    The same values as ``np.array(q)`` with its write flag cleared, for less (every step's
    result is one).
    """
    n = len(q)
    pack = _PACKERS.get(n)
    if pack is None:
        pack = _PACKERS[n] = struct.Struct(f"={n}d").pack  # native doubles, as frombuffer reads
    out: FloatArray = np.frombuffer(pack(*q))
    return out


#: A solver whose joints all moved less than this fraction of their per-frame speed limit has come
#: to rest; only then is a remaining error judged (a moving arm is still getting closer).
REST_FRACTION = 0.01


class Frame(NamedTuple):
    """One prepared controller step.

    Attributes:
        position: target position [m].
        normal: desired palm normal (unit), or None.
        finger: desired finger direction (unit), or None.
        q_in: (n,) the input joint angles [rad], as given.
        q: start iterate [rad], the input brought inside the limits (list of n floats).
        lo: this frame's feasible box, lower bounds [rad]: limits intersected with
            max_speed * dt.
        hi: the box's upper bounds [rad].
        dt: frame period [s].
    """

    position: Vec3
    normal: Vec3 | None
    finger: Vec3 | None
    q_in: FloatArray
    q: list[float]
    lo: list[float]
    hi: list[float]
    dt: float

    @property
    def oriented(self) -> bool:
        """True if the target asks for a hand orientation."""
        return self.normal is not None or self.finger is not None


def begin(arm: ArmModel, q: Sequence[float] | FloatArray, target: HandTarget | npt.ArrayLike,
          dt: float, facts: ArmFacts | None = None) -> Frame:
    """Validate one step's inputs and compute its feasible box.

    ``target`` is a :class:`HandTarget` or a bare position, checked as its constructor checks
    one; ``facts`` are ``arm_facts(arm)`` if the caller keeps them.

    Raises:
        ValueError: a non-finite or malformed target, joint vector or ``dt``. Nothing has been
            changed when it is raised: callers change their state only after this returns.
    """
    if isinstance(target, HandTarget):
        px, py, pz = target.position.tolist()
        nv, fv = target.normal, target.finger
        normal: Vec3 | None = None if nv is None else tuple(nv.tolist())
        finger: Vec3 | None = None if fv is None else tuple(fv.tolist())
    else:
        px, py, pz = target_position(target)
        normal = finger = None
    # The HAL's float64 arrays as they are (asarray would return them unchanged, at a cost).
    q_in = q if type(q) is np.ndarray and q.dtype is _F64 else np.asarray(q, dtype=np.float64)
    if q_in.shape != (arm.n,):
        raise ValueError(f"joint angles must have shape ({arm.n},), got {q_in.shape}")
    ql: list[float] = q_in.tolist()
    # A finite sum means every angle is finite (an inf or NaN makes it inf or NaN); only a sum
    # that is not (a non-finite angle, or an overflow) needs the joint-by-joint test.
    if not math.isfinite(sum(ql)) and not all(map(math.isfinite, ql)):
        raise ValueError(f"joint angles must be finite, got {ql}")
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"frame period dt must be a number, got {dt!r}") from None
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"frame period dt must be finite and > 0 s, got {dt!r}")
    if facts is None:
        facts = arm_facts(arm)
    start, lower, upper = feasible_box(ql, facts.limits, facts.max_speed, dt)
    return Frame((px, py, pz), normal, finger, q_in, start, lower, upper, dt)


def clip_step(q: Sequence[float], dq: Sequence[float], lo: Sequence[float],
              hi: Sequence[float], scale: float = 1.0) -> list[float]:
    """``q + scale * dq`` clipped into the box [lo, hi], joint by joint."""
    out: list[float] = []
    for x, d, a, b in zip(q, dq, lo, hi):
        x += scale * d
        out.append(a if x < a else b if x > b else x)
    return out


def at_rest(frame: Frame, q: Sequence[float]) -> bool:
    """True if no joint moved more than REST_FRACTION of its speed limit this frame."""
    for x, x0, a, b in zip(q, frame.q, frame.lo, frame.hi):
        if abs(x - x0) > REST_FRACTION * 0.5 * (b - a):
            return False
    return True


def finish(arm: ArmModel, frame: Frame, q: Sequence[float], iterations: int,
           reach_tolerance_m: float, *, chain: Chain | None = None,
           hand: Vec3 | None = None) -> StepResult:
    """Make the solver's result admissible; flag a target beyond reach or a stall.

    The result must lie in the frame's feasible box (:func:`hs_robot.safety.feasible_box`, the
    set :func:`hs_robot.safety.limit_command` projects onto, computed by :func:`begin`). An
    iterate inside it is exactly what ``limit_command`` would return, so it is returned as it
    is; one outside (round-off, or a solver's fault; NaN included) goes through
    ``limit_command``, which clamps it or refuses it. The HAL applies ``limit_command`` to
    every command it sends in any case.

    ``reachable`` is False here only for a target beyond the reach sphere (if the arm has a
    fixed shoulder): :class:`~hs_robot.controllers.global_reach.GlobalReach` decides the other
    cases. ``stalled`` is True when the hand, more than ``reach_tolerance_m`` from the target,
    has come to rest (:func:`at_rest`) where no joint can bring it closer (:func:`~hs_robot.
    controllers.reach.stalled`). A hand still moving toward a target is not judged.

    Args:
        arm: the arm stepped.
        frame: this step's frame (from :func:`begin`).
        q: the solver's final iterate [rad] (inside the frame's box).
        iterations: solver iterations used, reported as they are.
        reach_tolerance_m: distance [m] below which the target counts as reached.
        chain: forward kinematics at ``q`` if the solver has it, else None.
        hand: the hand position at ``q`` if the solver knows it exactly (without a chain).
    """
    qo: list[float] = q if isinstance(q, list) else list(q)
    for x, a, b in zip(qo, frame.lo, frame.hi):
        if not a <= x <= b:  # False for NaN too
            qo = limit_command(qo, frame.q_in, arm.limits, arm.max_speed, frame.dt).q.tolist()
            chain = hand = None  # forward kinematics at the clamped angles
            break
    out = _frozen_vector(qo)
    if chain is not None:
        hand = chain.hand
    elif hand is None:
        chain = arm.chain(qo)
        hand = chain.hand
    t = frame.position
    ex, ey, ez = t[0] - hand[0], t[1] - hand[1], t[2] - hand[2]
    err = math.sqrt(ex * ex + ey * ey + ez * ez)
    if err <= reach_tolerance_m:
        return StepResult(out, True, iterations, err, False)
    reachable = not beyond_reach(arm, t)
    stuck = False
    if at_rest(frame, qo):
        if chain is None:
            chain = arm.chain(qo)
        stuck = stalled(arm, chain, qo, (ex, ey, ez), err)
    return StepResult(out, reachable, iterations, err, stuck)
