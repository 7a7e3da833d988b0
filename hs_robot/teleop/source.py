"""The teleoperation command source: an operator driving one follower arm in the frame runner.

:class:`TeleopSource` is a :class:`~hs_robot.loop.CommandSource`, so teleoperation runs through
the one frame runner (homing skipped: it engages bumplessly itself; the safe stop, pacing,
recording and outputs are the runner's). Each frame it polls the operator source, feeds the
stale-input watchdog, and decides:

- ``waiting`` (no input yet), ``stale`` (no fresh command for ``hold_after_s``), ``clutched``
  (the operator disengaged), ``refused`` (a re-engage too far from the follower): **hold**;
- no fresh command for ``stop_after_s``: raise :class:`~hs_robot.teleop.watchdog.StaleInputError`,
  so the runner brings the arms to their safe state;
- on every engage (the first, after the clutch, after a stale hold): the follower mapping engages
  anew: a joint follower slews, a Cartesian one relatches. The first engage refused (too far
  apart, no ``align``) ends the run; a later one holds until the operator is close again;
- ``engaging`` (the slew runs) and ``following``: the follower mapping's command, and the
  operator's grip (closure 0..1, where the command carries one) mapped onto the follower's
  gripper (:class:`~hs_robot.hal.gripper.GripRange`) as its gripper command, through the same
  safety clamp (the gripper's limits and speed); without a grip the gripper keeps its last
  command.

Between fresh commands (a pose stream slightly slower than the loop) the newest command is used
again while the watchdog says the input is live. In realtime runs a frame whose input has not
arrived yet may wait for it (``input_wait_s`` after the frame's start, then the frame goes on
without), so a stream at the loop's rate is used as it arrives rather than up to a frame later.
Input-to-command latency is measured on every frame whose command came from a fresh input: the
input's time (a pose's send time, the leader's read) to the instant the goal was written, on the
Unix clock. The tracking error compares each
frame's operator target with the follower's pose measured on the next frame.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.hal.gripper import GripCommand, GripRange
from hs_robot.loop import Command, CommandSource, Extras, Frame, Hold
from hs_robot.teleop.command import KIND_JOINTS, OperatorCommand, OperatorSource
from hs_robot.teleop.engage import EngageConfig, EngageRefusedError
from hs_robot.teleop.follower import FollowerMapping
from hs_robot.teleop.watchdog import (
    InputWatchdog,
    StaleInputError,
    WatchdogConfig,
    WatchdogState,
)
from hs_robot.teleop.wire import DropReason

log = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]

#: A frame's time on the Unix clock and on a monotonic clock [s].
Clock = Callable[[Frame], tuple[float, float]]

#: Teleoperation states (the recording's phase labels).
WAITING = "waiting"
ENGAGING = "engaging"
FOLLOWING = "following"
CLUTCHED = "clutched"
STALE = "stale"
REFUSED = "refused"
STATES = (WAITING, ENGAGING, FOLLOWING, CLUTCHED, STALE, REFUSED)
#: Drop reason for a command of the wrong kind (joint angles to a Cartesian follower ...).
WRONG_KIND = "wrong_kind"
_NAN3 = np.full(3, math.nan)



def wall_clock(frame: Frame) -> tuple[float, float]:
    """The real time: ``time.time()`` and ``time.monotonic()``."""
    return time.time(), time.monotonic()


@dataclass(frozen=True)
class LoopClock:
    """Loop time as the clock (simulated runs, tests).

    ``start + frame.t`` on the Unix clock and ``frame.t`` on the monotonic one, so timeouts and
    patterns follow the frames, not the scheduler.

    Attributes:
        start: the Unix time of frame 0 [s].
    """

    start: float = 1.7e9

    def __call__(self, frame: Frame) -> tuple[float, float]:
        """The (Unix, monotonic) times [s] of ``frame``."""
        return self.start + frame.t, frame.t


@dataclass(frozen=True)
class TeleopConfig:
    """How a teleoperation run engages, holds and ends.

    Attributes:
        engage: the joint-space engage slew (duration, largest gap, speed fraction).
        watchdog: the stale-input timeouts (hold, safe stop).
        align: engage even when the follower is far from the operator (slews there).
        duration_s: end the run after this much loop time [s], in (0, 86400]; None: when the
            operator source's input ends (never for live input: Ctrl-C ends the run).
        progress_period_s: how often the progress callback is called [s of wall time].
        input_wait_s: how long after a frame's start it may wait for input that has not
            arrived yet [s], in [0, 1] (realtime runs: a stream at the loop's rate is then taken
            as it arrives, not a frame later; 0: never wait).
    """

    engage: EngageConfig = field(default_factory=EngageConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    align: bool = False
    duration_s: float | None = None
    progress_period_s: float = 1.0
    input_wait_s: float = 0.0

    def __post_init__(self) -> None:
        from hs_robot.config import check_float

        if self.duration_s is not None:
            check_float(self.duration_s, "teleop", "duration_s", lo=0.0, hi=86_400.0,
                        lo_open=True)
        check_float(self.progress_period_s, "teleop", "progress_period_s", lo=0.0, hi=3600.0,
                    lo_open=True)
        check_float(self.input_wait_s, "teleop", "input_wait_s", lo=0.0, hi=1.0)
        if not isinstance(self.align, bool):
            from hs_robot.errors import ConfigError

            raise ConfigError("teleop", "align", f"must be true or false, got {self.align!r}")


class TeleopStatus(NamedTuple):
    """A snapshot for a progress line.

    Attributes:
        t: loop time [s].
        frames: frames so far.
        rate_hz: frames per second of wall time since the last snapshot.
        state: the teleoperation state.
        latency_p95_ms: input-to-command p95 since the last snapshot [ms] (None: no sample).
        engaged_s: time engaged so far [s].
        dropped: commands dropped so far (all reasons).
        input_age_ms: time since the last fresh command [ms].
    """

    t: float
    frames: int
    rate_hz: float
    state: str
    latency_p95_ms: float | None
    engaged_s: float
    dropped: int
    input_age_ms: float


@dataclass
class TeleopTrace:
    """What the source keeps per frame for the report (the recording is optional).

    Frames are the runner's, in order. ``operator_q`` and ``hand_target`` are NaN where the
    frame had no operator target; ``latency_s`` holds one value per frame whose command came
    from a fresh input.
    """

    states: list[str] = field(default_factory=list)
    measured_q: list[FloatArray] = field(default_factory=list)
    operator_q: list[FloatArray] = field(default_factory=list)
    hand_target: list[FloatArray] = field(default_factory=list)
    latency_s: list[float] = field(default_factory=list)
    joint_error_rad: list[float] = field(default_factory=list)
    hand_error_m: list[float] = field(default_factory=list)
    hold_delay_s: list[float] = field(default_factory=list)


class TeleopSource(CommandSource):
    """An operator source driving one follower arm (see the module docstring).

    Args:
        operator: where the commands come from (a pose listener, a leader arm, a synthetic
            person); its kind must be the follower mapping's.
        follower: how commands become joint commands.
        arm: the follower's name in the HAL; other arms of the HAL hold where they are.
        config: engage, watchdog, duration.
        clock: the frame's Unix and monotonic times (default: the real clocks; a
            :class:`LoopClock` for simulated runs and tests).
        progress: called with a :class:`TeleopStatus` every ``config.progress_period_s`` of wall
            time (e.g. to print a progress line).
    """

    def __init__(self, operator: OperatorSource, follower: FollowerMapping, arm: str,
                 config: TeleopConfig | None = None, *, clock: Clock = wall_clock,
                 progress: Callable[[TeleopStatus], None] | None = None) -> None:
        from hs_robot.errors import ConfigError

        if operator.kind != follower.kind:
            raise ConfigError("teleop", "source", f"the operator source gives {operator.kind} "
                              f"commands, the follower takes {follower.kind}")
        self.operator = operator
        self.follower = follower
        self.arm_name = arm
        self.grip_range = GripRange.for_arm(follower.arm)
        self.config = config or TeleopConfig()
        self.clock = clock
        self.progress = progress
        self.watchdog = InputWatchdog(self.config.watchdog)
        self.trace = TeleopTrace()
        self.state = WAITING
        self.engage_events = 0
        self.engage_refusals = 0
        self.workspace_clamps = 0
        self.wrong_kind = 0
        self.frames = 0
        self.engaged_frames = 0
        self.fresh_frames = 0
        self.reused_frames = 0
        self._latest: OperatorCommand | None = None
        self._following = False
        self._refusal_logged = False
        self._last_sent: dict[str, FloatArray] = {}
        self._pending_input: float | None = None  # the fresh input's age at step time [s]
        self._step_ns = 0
        self._target: tuple[FloatArray | None, FloatArray] | None = None  # last frame's
        self._frame_extras: dict[str, Any] = {}
        self._age_s = 0.0
        self._max_frames = math.inf
        duration = self.config.duration_s
        if duration is None and math.isfinite(operator.duration_s):
            duration = operator.duration_s
        self.duration_s = duration
        self._progress_at = time.monotonic()
        self._progress_frames = 0
        self._progress_latency = 0

    # --- CommandSource ----------------------------------------------------------------------
    @property
    def done(self) -> bool:
        """Whether the run's duration has passed (never, without one)."""
        return self.frames >= self._max_frames

    def step(self, frame: Frame) -> Command | Hold:
        """Poll the operator and decide this frame: a follower command or a hold.

        Raises:
            StaleInputError: no fresh operator command for the watchdog's stop time.
        """
        if self.frames == 0 and self.duration_s is not None:
            self._max_frames = max(1, math.ceil(self.duration_s / frame.dt - 1e-9))
        self._step_ns = time.perf_counter_ns()
        unix, mono = self.clock(frame)
        q_meas = frame.q[self.arm_name]
        self._track_error(q_meas)
        cmd = self.operator.poll(unix)
        if cmd is None and self.config.input_wait_s > 0:
            left = self.config.input_wait_s - (time.perf_counter_ns() - frame.start_ns) / 1e9
            if left > 0 and self.operator.wait(left):
                # The latency counts from the input's time: take "now" again, on both clocks.
                self._step_ns = time.perf_counter_ns()
                unix, mono = self.clock(frame)
                cmd = self.operator.poll(unix)
        if cmd is not None and cmd.kind != self.follower.kind:
            self.wrong_kind += 1
            cmd = None
        fresh = cmd is not None
        if cmd is not None:
            self._latest = cmd
            self.fresh_frames += 1
        status = self.watchdog.update(mono, fresh)
        self._age_s = status.age_s
        self._pending_input = None
        if status.state is WatchdogState.STOP:
            raise StaleInputError(status.age_s, self.config.watchdog.stop_after_s)
        if status.event == "hold":
            if self._latest is not None:
                self.trace.hold_delay_s.append(unix - self._latest.t)
            log.warning("teleop: no fresh operator command for %.0f ms: holding",
                        status.age_s * 1e3)
            self._let_go()
        out = self._decide(frame, q_meas, status.state, fresh, unix)
        self.frames += 1
        return out

    def sent(self, frame: Frame, sent: Mapping[str, FloatArray], sent_ns: int) -> None:
        """Note what was sent and the input-to-send latency of this frame."""
        self._last_sent = dict(sent)
        latency = math.nan
        if self._pending_input is not None:
            latency = self._pending_input + (sent_ns - self._step_ns) / 1e9
            self.trace.latency_s.append(latency)
        self._frame_extras["operator/latency_ms"] = latency * 1e3
        if self.progress is not None:
            self._maybe_progress(frame)

    def extras(self, frame: Frame) -> Extras:
        """This frame's recorded extras (``operator/...`` columns)."""
        return self._frame_extras

    # --- the decision -------------------------------------------------------------------------
    def _decide(self, frame: Frame, q_meas: FloatArray, wd: WatchdogState, fresh: bool,
                unix: float) -> Command | Hold:
        cmd = self._latest
        self._record_input(cmd, fresh)
        if wd is WatchdogState.WAITING or cmd is None:
            return self._hold(WAITING)
        if wd is WatchdogState.HOLD:
            return self._hold(STALE)
        if not cmd.engaged:
            self._let_go()
            return self._hold(CLUTCHED)
        if not self._following:
            try:
                self.follower.engage(cmd, q_meas, frame.t)
            except EngageRefusedError as exc:
                if self.engage_events == 0:
                    raise  # refuse to start
                self.engage_refusals += 1
                if not self._refusal_logged:
                    log.warning("teleop: %s; holding until the operator is closer", exc)
                    self._refusal_logged = True
                return self._hold(REFUSED)
            self._following = True
            self._refusal_logged = False
            self.engage_events += 1
            log.info("teleop: engaged (%d)", self.engage_events)
        if not fresh:
            self.reused_frames += 1
        q_prev = self._last_sent.get(self.arm_name, q_meas)
        fs = self.follower.step(cmd, q_meas, q_prev, frame.t, frame.dt)
        if fs.clamped:
            self.workspace_clamps += 1
        self.state = ENGAGING if fs.engaging else FOLLOWING
        self.engaged_frames += 1
        if fresh:
            self._pending_input = unix - cmd.t
        # The tracking error is judged while mirroring, not while the slew closes the gap.
        self._target = None if fs.engaging else (fs.operator_q, fs.hand_target)
        n = self.follower.arm.n
        self._note_frame(fs.operator_q if fs.operator_q is not None else np.full(n, math.nan),
                         fs.hand_target)
        q = {name: self._last_sent.get(name, v) for name, v in frame.q.items()}
        q[self.arm_name] = fs.q
        name = self.arm_name
        grip = None
        if cmd.grip is not None:
            grip = {name: GripCommand(self.grip_range.angle(cmd.grip))}
        return Command(q, {name: fs.hand_target}, {name: self.state}, {name: fs.step_us},
                       grip=grip)

    def _hold(self, state: str) -> Hold:
        self.state = state
        self._target = None
        n = self.follower.arm.n
        self._note_frame(np.full(n, math.nan), _NAN3)
        return Hold(labels={self.arm_name: state})

    def _let_go(self) -> None:
        if self._following:
            self.follower.release()
        self._following = False

    # --- per-frame records ----------------------------------------------------------------------
    def _note_frame(self, operator_q: FloatArray, hand: FloatArray) -> None:
        tr = self.trace
        tr.states.append(self.state)
        tr.operator_q.append(operator_q)
        tr.hand_target.append(hand)
        ex = self._frame_extras
        ex["operator/state"] = self.state
        ex["operator/hand_target_m"] = hand

    def _record_input(self, cmd: OperatorCommand | None, fresh: bool) -> None:
        n = self.follower.arm.n
        ex = self._frame_extras = {}
        ex["operator/fresh"] = fresh
        ex["operator/seq"] = math.nan if cmd is None else float(cmd.seq)
        ex["operator/t"] = math.nan if cmd is None else cmd.t
        ex["operator/engaged"] = cmd is not None and cmd.engaged
        ex["operator/grip"] = math.nan if cmd is None or cmd.grip is None else cmd.grip
        if self.follower.kind == KIND_JOINTS:
            ex["operator/q_rad"] = np.full(n, math.nan) if cmd is None or cmd.joints is None \
                else cmd.joints
        else:
            ex["operator/pos_m"] = _NAN3 if cmd is None or cmd.position is None \
                else cmd.position

    def _track_error(self, q_meas: FloatArray) -> None:
        """The previous frame's target against the pose measured now (after it was sent)."""
        self.trace.measured_q.append(np.array(q_meas, dtype=np.float64))
        if self._target is None:
            return
        op_q, hand = self._target
        arm = self.follower.arm
        if op_q is not None:
            self.trace.joint_error_rad.append(float(np.max(np.abs(q_meas - op_q))))
        self.trace.hand_error_m.append(float(np.linalg.norm(arm.fk(q_meas).hand - hand)))

    def _maybe_progress(self, frame: Frame) -> None:
        now = time.monotonic()
        elapsed = now - self._progress_at
        if elapsed < self.config.progress_period_s:
            return
        assert self.progress is not None
        frames = self.frames - self._progress_frames
        lat = self.trace.latency_s[self._progress_latency:]
        p95 = float(np.percentile(lat, 95)) * 1e3 if lat else None
        self._progress_at, self._progress_frames = now, self.frames
        self._progress_latency = len(self.trace.latency_s)
        self.progress(TeleopStatus(
            t=frame.t, frames=self.frames, rate_hz=frames / elapsed, state=self.state,
            latency_p95_ms=p95, engaged_s=self.engaged_frames * frame.dt,
            dropped=self.dropped_total(), input_age_ms=self._age_s * 1e3))

    # --- figures --------------------------------------------------------------------------------
    def dropped(self) -> dict[str, int]:
        """Commands dropped, by reason.

        The listener's reasons (every one, zero or not) and ``wrong_kind``.
        """
        out = {r.value: 0 for r in DropReason}
        stats = self.operator.stats()
        for k, v in dict(stats.get("dropped", {})).items():
            out[str(k)] = int(v)
        out[WRONG_KIND] = self.wrong_kind
        return out

    def dropped_total(self) -> int:
        """Commands dropped for any reason."""
        return sum(self.dropped().values())


__all__ = [
    "CLUTCHED",
    "ENGAGING",
    "FOLLOWING",
    "REFUSED",
    "STALE",
    "STATES",
    "WAITING",
    "WRONG_KIND",
    "Clock",
    "LoopClock",
    "TeleopConfig",
    "TeleopSource",
    "TeleopStatus",
    "TeleopTrace",
    "wall_clock",
]
