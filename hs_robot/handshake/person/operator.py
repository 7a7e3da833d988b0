"""A character driven by a person: the operator's arm in a handshake with a responsive partner.

``hs-robot handshake --left operator:leader|operator:pose|operator:synthetic[...]`` (or
``--right``) makes one character an operator: its arm follows a person through the
teleoperation path (:class:`~hs_robot.teleop.source.TeleopSource`: watchdog, clutch, bumpless
engage, workspace box; a leader arm joint to joint, a pose stream or the synthetic person
through the IK controller), and the arbiter shares its *measured* pose with the partner exactly
as it does between two procedural characters (:mod:`hs_robot.handshake.person.interaction`).

- :func:`parse_operator` reads the spec; ``operator:synthetic[hz=3,amp_mm=40,chirp=0.3,
  noise_mm=1,delay_ms=0,seed=N]`` is the synthetic person of
  :class:`~hs_robot.teleop.patterns.HumanShake` (every parameter of it), plus ``stall_at_s=T``:
  the person's input stops at ``T`` s (a lost operator, rehearsed). In a handshake the person
  reaches from the arm's rest toward the planned point of contact (``reach_mm`` sets how far).
- :class:`OperatorArm` runs the teleoperation source for the operator's arm, frame by frame,
  and says what the partner needs: whether the person is *live* (following), *stale* (the
  watchdog holds, the clutch is open) or *lost* (the watchdog's stop time passed, or the
  operator source failed: a leader that stops answering), the person's grip, and the input
  latency: how long ago the person did what the arm shows now (the input's age, from its time
  stamp, plus the follower's measured lag behind its targets). The person's gripper follows
  their grip (a leader's trigger, a pose's closure) through the teleoperation path to the HAL,
  squeezing with at most the person's character's grip force (``grip_n``).
- :class:`GraspsOnContact`: the synthetic person feels the partner's hand. Its hand stays open
  until contact, closes over the human grasp time on contact, and opens when the person lets go
  (the pattern's release, before its withdrawal).

A synthetic person with an input delay (``delay_ms``, a camera-driven pose) stamps its commands
with the instant the person was where the command says (the capture time), as a camera that
time-stamps its frames does; the input latency then includes the delay.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.errors import ConfigError, HsRobotError
from hs_robot.hal.gripper import GripCommand
from hs_robot.handshake.person.partner import LIVE, LOST, STALE
from hs_robot.handshake.person.prediction import PredictingSource, find_source
from hs_robot.loop import Command, Frame
from hs_robot.paths import min_jerk
from hs_robot.sync.lag import LagConfig, LagEstimator
from hs_robot.teleop.command import OperatorCommand, OperatorSource, WrappedSource
from hs_robot.teleop.engage import EngageRefusedError
from hs_robot.teleop.source import FOLLOWING, TeleopSource

log = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]
PREFIX = "operator:"
#: Operator kinds: a leader arm, a pose stream, the synthetic person.
OPERATOR_KINDS = ("leader", "pose", "synthetic")
#: The synthetic operator's own parameters (besides the synthetic person's).
_SOURCE_PARAMS = ("stall_at_s",)
#: Teleoperation states in which the person is present but the arm does not follow them.
_PAUSED_STATES = frozenset({"stale", "clutched", "refused"})
_NAN3 = np.full(3, math.nan)


@dataclass(frozen=True)
class OperatorSpec:
    """A parsed ``operator:KIND[...]``.

    Attributes:
        kind: ``leader``, ``pose`` or ``synthetic``.
        pattern: the synthetic person as a pattern spec (``human-shake[...]``), else None.
        stall_at_s: the synthetic input stops at this time [s], else None.
    """

    kind: str
    pattern: str | None = None
    stall_at_s: float | None = None

    @property
    def teleop_source(self) -> str:
        """The teleoperation source it is (``leader``, ``pose``, ``synthetic:human-shake[...]``)."""
        return self.kind if self.pattern is None else f"synthetic:{self.pattern}"


def is_operator(text: str) -> bool:
    """True when ``text`` names an operator (``operator:...``)."""
    return text.strip().startswith(PREFIX)


def parse_operator(text: str, source: str = "--left") -> OperatorSpec:
    """``operator:leader``, ``operator:pose`` or ``operator:synthetic[k=v,...]``.

    Raises:
        ConfigError: not an operator, an unknown kind, a bad parameter (named with its range).
    """
    from hs_robot.teleop.patterns import parse_pattern, split_spec

    t = text.strip()
    if not t.startswith(PREFIX):
        raise ConfigError(source, "value", f"must be operator:leader, operator:pose or "
                          f"operator:synthetic[...], got {text!r}")
    body = t[len(PREFIX):]
    name, params = split_spec(body, source)
    if name not in OPERATOR_KINDS:
        raise ConfigError(source, "value", f"unknown operator {name!r}; valid: "
                          f"{', '.join(f'operator:{k}' for k in OPERATOR_KINDS)}")
    if name != "synthetic":
        if params:
            raise ConfigError(source, "value", f"operator:{name} takes no parameters")
        return OperatorSpec(name)
    stall: float | None = None
    if "stall_at_s" in params:
        raw = params.pop("stall_at_s")
        try:
            stall = float(raw)
        except ValueError:
            raise ConfigError(source, "stall_at_s", f"{raw!r} is not a number") from None
        if not (math.isfinite(stall) and 0.0 <= stall <= 3600.0):
            raise ConfigError(source, "stall_at_s", f"must be in [0, 3600] s, got {raw}")
    pattern = "human-shake" + ("[" + ",".join(f"{k}={v}" for k, v in params.items()) + "]"
                               if params else "")
    try:
        parse_pattern(pattern, source=source)  # every parameter and range checked now
    except ConfigError as exc:
        valid = [*_pattern_params(), *_SOURCE_PARAMS]
        field = exc.field.removeprefix("human-shake.")
        problem = exc.problem
        if "unknown parameter" in problem:
            problem = f"unknown parameter of operator:synthetic; valid: {valid}"
        raise ConfigError(source, field, problem) from None
    return OperatorSpec(name, pattern, stall)


def _pattern_params() -> list[str]:
    import inspect

    from hs_robot.teleop.patterns import HumanShake

    return [p for p in inspect.signature(HumanShake).parameters
            if p not in ("centre", "direction")]


class CaptureStamped(WrappedSource):
    """An operator source whose commands are stamped with the instant the person was there.

    Its commands show the person ``delay_s`` ago; they carry that instant (a camera's capture
    time) instead of the instant they were produced.
    """

    def __init__(self, inner: OperatorSource, delay_s: float) -> None:
        super().__init__(inner)
        self.delay_s = delay_s

    def poll(self, now: float) -> OperatorCommand | None:
        """The inner command, stamped ``delay_s`` earlier."""
        cmd = self.inner.poll(now)
        if cmd is None or self.delay_s <= 0.0:
            return cmd
        return OperatorCommand(seq=cmd.seq, t=cmd.t - self.delay_s, engaged=cmd.engaged,
                               joints=cmd.joints, position=cmd.position,
                               palm_normal=cmd.palm_normal, orientation=cmd.orientation,
                               grip=cmd.grip)

    def stats(self) -> dict[str, Any]:
        """The inner source's figures and the capture delay."""
        return {**self.inner.stats(), "capture_delay_s": self.delay_s}


class Stalling(WrappedSource):
    """An operator source that goes silent ``stall_at_s`` after its first poll.

    A lost operator, rehearsed.
    """

    def __init__(self, inner: OperatorSource, stall_at_s: float) -> None:
        super().__init__(inner)
        self.stall_at_s = stall_at_s
        self._start: float | None = None
        self.withheld = 0

    def poll(self, now: float) -> OperatorCommand | None:
        """The inner command until ``stall_at_s``, then nothing."""
        if self._start is None:
            self._start = now
        if now - self._start >= self.stall_at_s:
            self.withheld += 1
            return None
        return self.inner.poll(now)

    def stats(self) -> dict[str, Any]:
        """The inner source's figures, the stall time and the commands withheld."""
        return {**self.inner.stats(), "stall_at_s": self.stall_at_s, "withheld": self.withheld}


class GraspsOnContact(WrappedSource):
    """A synthetic person who feels the partner's hand: its grip closes on contact.

    The wrapped source's grip is a timeline (the pattern closes its grip after its reach,
    whether a hand is there or not). A person closes their hand when they feel the other's:
    this keeps the grip open (closure 0) until :meth:`touch` says the hands are in contact,
    then closes it over ``grasp_s`` (minimum jerk). Once the person's own grip has closed and
    opens again (the pattern's release, before it withdraws), the grip follows it open.

    Args:
        inner: the synthetic person's source (its commands carry a grip).
        grasp_s: how long the hand takes to close on contact [s].
    """

    def __init__(self, inner: OperatorSource, grasp_s: float) -> None:
        super().__init__(inner)
        self.grasp_s = grasp_s
        self._touching = False
        self._t_contact: float | None = None
        self._own_closed = False  # the pattern's own grip has closed (so an opening is a release)

    def touch(self, touching: bool) -> None:
        """Whether the hands are in contact now (the first contact starts the grasp)."""
        self._touching = touching

    @property
    def t_contact(self) -> float | None:
        """When the person felt the contact, on the source's clock [s] (None: not yet)."""
        return self._t_contact

    def poll(self, now: float) -> OperatorCommand | None:
        """The inner command with the grip the person gives on feeling the contact."""
        cmd = self.inner.poll(now)
        if self._touching and self._t_contact is None:
            self._t_contact = now
        if cmd is None or cmd.grip is None:
            return cmd
        own = cmd.grip
        self._own_closed = self._own_closed or own >= 1.0 - 1e-9
        grip = 0.0
        if self._t_contact is not None:
            grip = min_jerk(max(now - self._t_contact, 0.0) / self.grasp_s)
            if self._own_closed:
                grip = min(grip, own)
        grip = min(max(grip, 0.0), 1.0)  # min_jerk may overshoot by an ulp
        return OperatorCommand(seq=cmd.seq, t=cmd.t, engaged=cmd.engaged, joints=cmd.joints,
                               position=cmd.position, palm_normal=cmd.palm_normal,
                               orientation=cmd.orientation, grip=grip)

    def stats(self) -> dict[str, Any]:
        """The inner source's figures and when the person felt the contact."""
        return {**self.inner.stats(), "t_contact_s": self._t_contact}


def synthetic_source(spec: OperatorSpec, reach: npt.ArrayLike | None = None) -> OperatorSource:
    """The synthetic person of ``spec`` as an operator source (in-process, no network).

    Args:
        spec: the synthetic operator.
        reach: (3,) where the person's hand goes from its rest to the contact, in the operator
            arm's base frame [m] (the handshake's planned contact); the person reaches that way,
            that far unless the spec sets ``reach_mm``. None: the pattern's own (+x, 100 mm).
    """
    from dataclasses import replace

    from hs_robot.teleop.patterns import HUMAN_GRASP_S, HumanShake, parse_pattern
    from hs_robot.teleop.synthetic import PatternSource

    if spec.pattern is None:
        raise ConfigError("operator", "kind", f"operator:{spec.kind} is not synthetic")
    pattern = parse_pattern(spec.pattern, source="operator:synthetic")
    if reach is not None and isinstance(pattern, HumanShake):
        d = np.asarray(reach, dtype=np.float64).reshape(3)
        length = float(np.linalg.norm(d))
        if length > 1e-6:
            given = "reach_mm=" in spec.pattern.replace(" ", "")
            u = d / length
            pattern = replace(pattern, direction=(float(u[0]), float(u[1]), float(u[2])),
                              reach_mm=pattern.reach_mm if given
                              else min(length * 1e3, 300.0))
    src: OperatorSource = PatternSource(pattern)
    if isinstance(pattern, HumanShake) and pattern.delay_ms > 0:
        src = CaptureStamped(src, pattern.delay_ms * 1e-3)
    if spec.stall_at_s is not None:
        src = Stalling(src, spec.stall_at_s)
    if isinstance(pattern, HumanShake):
        src = GraspsOnContact(src, HUMAN_GRASP_S)
    return src


def _number(value: Any) -> float:
    """A recorded scalar as a float (NaN when absent)."""
    return math.nan if value is None else float(value)


class OperatorFrame(NamedTuple):
    """The operator's arm on one frame.

    Attributes:
        q: (n,) its joint command [rad], or None to hold (send the last command again).
        state: the teleoperation state (``waiting``, ``engaging``, ``following``, ...) or
            ``lost``.
        status: for the partner: ``live`` (following the person), ``stale`` (present, not
            followed: the watchdog holds, the clutch is open), ``lost``, or ``waiting``
            (not following yet: no input, or the engage slew runs).
        hand_target: (3,) where the person asks the hand to be [m] (NaN while holding).
        grip: the person's grip closure, or None.
        grip_command: the person's gripper command (their closure on the arm's gripper, with
            the person's grip force as its target), or None: the gripper keeps its last.
        input_latency_s: how long ago the person did what the arm shows now [s]: the input's
            age plus the follower's measured lag.
        input_age_s: the input's age [s] (now minus its time stamp; NaN without input).
        step_us: what the teleoperation step cost [µs].
        prediction_weight: the prediction's blend weight on this frame's command, in [0, 1]
            (0 without a prediction).
        prediction_offset_m: the vertical offset the prediction put into the command the arm
            follows [m, world] (0 without one).
        prediction_horizon_s: the latency it predicted over [s] (NaN without one).
    """

    q: FloatArray | None
    state: str
    status: str
    hand_target: FloatArray
    grip: float | None
    grip_command: GripCommand | None
    input_latency_s: float
    input_age_s: float
    step_us: float
    prediction_weight: float = 0.0
    prediction_offset_m: float = 0.0
    prediction_horizon_s: float = math.nan


class OperatorArm:
    """The operator's arm: a teleoperation source run frame by frame (module docstring).

    Args:
        teleop: the command source driving the arm (its operator source opened).
        arm: the arm's model (its measured hand is computed from it).
        dt: the frame period [s].
        lag: the follower-lag measurement's settings.
        grip_n: the force target of the person's gripper [N] (the character's ``grip_n``);
            None: the backend's own squeeze limit.
        predictor: the prediction over the input latency, when the teleoperation source's
            operator is (or wraps) one (:mod:`.prediction`); found in the chain by default.
    """

    def __init__(self, teleop: TeleopSource, arm: ArmModel, dt: float,
                 lag: LagConfig | None = None, grip_n: float | None = None) -> None:
        self.teleop = teleop
        self.predictor: PredictingSource | None = find_source(teleop.operator,
                                                              PredictingSource)
        self._contact = False
        self._wanted = False
        self.grip_n = grip_n
        self.name = teleop.arm_name
        self.arm = arm
        self.lag = LagEstimator(dt, LagConfig(**{**vars(lag or LagConfig()), "initial_s": dt}))
        self.error: HsRobotError | None = None
        self.t_lost: float | None = None
        self.lost_frames = 0
        self._extras: dict[str, Any] = {}
        self._last_target: FloatArray | None = None

    @property
    def lost(self) -> bool:
        """True once the operator is lost (see :attr:`error`)."""
        return self.error is not None

    def feel(self, touching: bool) -> None:
        """Tell a synthetic person whether the hands are in contact (others feel it)."""
        self._contact = touching
        source = find_source(self.teleop.operator, GraspsOnContact)
        if source is not None:
            source.touch(touching)

    def shaking(self, wanted: bool) -> None:
        """Whether both characters shake now (the prediction is wanted only then)."""
        self._wanted = wanted

    @property
    def input_duration_s(self) -> float:
        """How long the operator source has input for [s] (``inf``: live input)."""
        return self.teleop.operator.duration_s

    def step(self, frame: Frame) -> OperatorFrame:
        """This frame's command for the operator's arm.

        A lost operator is not raised (:attr:`error` keeps why).

        Raises:
            EngageRefusedError: the first engage was refused (the run cannot start).
        """
        import time

        s0 = time.perf_counter_ns()
        measured = np.array(self.arm.fk(frame.q[self.name]).hand, dtype=np.float64)
        if self.error is not None:
            self.lost_frames += 1
            self._extras = {}
            self._last_target = None
            return OperatorFrame(None, "lost", LOST, _NAN3, None, None, math.nan, math.nan,
                                 (time.perf_counter_ns() - s0) / 1e3)
        pred = self.predictor
        if pred is not None:
            pred.inform(contact=self._contact, wanted=self._wanted,
                        following=self.teleop.state == FOLLOWING, lag_s=self.lag.lag_s)
        try:
            out = self.teleop.step(frame)
        except EngageRefusedError:
            raise  # the first engage refused: the run cannot start
        except HsRobotError as exc:  # input lost for too long, a leader that failed
            log.warning("operator lost: %s", exc)
            self.error = exc
            self.t_lost = frame.t
            self.lost_frames += 1
            self._extras = {}
            self._last_target = None
            return OperatorFrame(None, "lost", LOST, _NAN3, None, None, math.nan, math.nan,
                                 (time.perf_counter_ns() - s0) / 1e3)
        state = self.teleop.state
        ex = dict(self.teleop.extras(frame))
        self._extras = ex
        q = out.q[self.name] if isinstance(out, Command) else None
        grip_cmd = None
        if isinstance(out, Command) and out.grip is not None and self.name in out.grip:
            g = out.grip[self.name]
            grip_cmd = GripCommand(g.position_rad, self.grip_n if g.force_n is None
                                   else g.force_n)
        target = np.asarray(ex.get("operator/hand_target_m", _NAN3), dtype=np.float64)
        self._last_target = target if q is not None else None
        if self._last_target is not None and np.all(np.isfinite(target)):
            x, y, z = target.tolist()  # this frame's target against this frame's hand
            mx, my, mz = measured.tolist()
            self.lag.add((x, y, z), (mx, my, mz))
            if pred is not None and state == FOLLOWING:
                pred.observe(z, mz)
        grip_v = _number(ex.get("operator/grip"))
        grip = None if not math.isfinite(grip_v) else grip_v
        if state == FOLLOWING:
            status = LIVE
        elif state in _PAUSED_STATES:
            status = STALE
        else:
            status = "waiting"
        unix, _ = self.teleop.clock(frame)
        age = unix - _number(ex.get("operator/t"))  # NaN without input
        latency = (max(age, 0.0) if math.isfinite(age) else 0.0) + self.lag.lag_s
        weight, offset, horizon = 0.0, 0.0, math.nan
        if pred is not None and q is not None:
            weight, offset, horizon = pred.weight, pred.offset_m, pred.horizon_s
            # What the arm shows now is the person predicted ahead: less latency is left.
            latency = max(latency - pred.predicted_s, 0.0)
        return OperatorFrame(q, state, status, target, grip, grip_cmd, latency, age,
                             (time.perf_counter_ns() - s0) / 1e3, weight, offset, horizon)

    def sent(self, frame: Frame, sent: dict[str, FloatArray], sent_ns: int) -> None:
        """Pass on what was written (the teleoperation source stamps its latency)."""
        if self.error is None:
            self.teleop.sent(frame, sent, sent_ns)
            self._extras = dict(self.teleop.extras(frame))

    def extras(self) -> dict[str, Any]:
        """The teleoperation source's series for this frame (``operator/...``)."""
        return self._extras


__all__ = [
    "OPERATOR_KINDS",
    "CaptureStamped",
    "GraspsOnContact",
    "OperatorArm",
    "OperatorFrame",
    "OperatorSpec",
    "Stalling",
    "is_operator",
    "parse_operator",
    "synthetic_source",
]
