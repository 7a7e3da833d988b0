"""One teleoperation run end to end: operator source, follower, frame runner, report, recording.

Everything that can be checked is checked before anything opens: settings, the controller, the
backend's options, the source's spec (a pattern, a motion, an address, a key file). The operator
source opens before the follower connects (a leader that does not answer, or an address that
cannot be bound, never leaves a follower with torque on). Once the loop runs, the report and the
recording are written whatever happens: the run's end, Ctrl-C, SIGTERM, a follower or leader
fault, a lost stream.

Sources (``TeleopSettings.source``):

- ``pose``: hand poses over UDP (:class:`~hs_robot.teleop.listener.PoseListener` on ``listen``,
  authenticated with ``key_file``), Cartesian teleoperation through the IK ``controller``;
- ``leader``: a leader arm on its own Dynamixel bus (``leader_config``, ``leader_ports_file``),
  joint to joint;
- ``synthetic:PATTERN``: a hand pattern played in-process (no network), Cartesian;
- ``synthetic-leader:MOTION``: a leader motion played in-process (no bus), joint to joint.
"""

from __future__ import annotations

import logging
import platform
import time
from collections.abc import Callable, Mapping
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot import signals
from hs_robot.arm import ArmModel
from hs_robot.config import check_float
from hs_robot.controllers import controller_class, make_controller
from hs_robot.errors import ConfigError
from hs_robot.hal import Hal, SafeStopResult, make_backend, make_options
from hs_robot.loop import FrameRunner, RunnerConfig, RunResult
from hs_robot.outputs import (
    JSON_SUFFIXES,
    NPZ_SUFFIXES,
    OutputResults,
    check_output_path,
    json_safe,
    write_json,
)
from hs_robot.recording import Recorder, save_recording
from hs_robot.teleop.command import KIND_JOINTS, OperatorSource
from hs_robot.teleop.engage import EngageConfig
from hs_robot.teleop.follower import CartesianFollower, FollowerMapping, JointFollower
from hs_robot.teleop.latency import latency_summary_ms, motion_latency_ms
from hs_robot.teleop.source import (
    FOLLOWING,
    STATES,
    Clock,
    LoopClock,
    TeleopConfig,
    TeleopSource,
    TeleopStatus,
    wall_clock,
)
from hs_robot.teleop.watchdog import WatchdogConfig
from hs_robot.teleop.workspace import WorkspaceBox

log = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]
SCHEMA = "hs_robot.teleop/1"
SOURCE = "teleop"
#: The follower arms (the default scene's: ``left`` at -0.2 m facing +x, ``right`` facing it).
ARMS = ("left", "right")
#: Source kinds; ``synthetic`` and ``synthetic-leader`` take a spec after a colon.
SOURCE_KINDS = ("pose", "leader", "synthetic", "synthetic-leader")
DEFAULT_LISTEN = "udp://127.0.0.1:5555"
DEFAULT_RATE_HZ = 100.0
#: Realtime frames wait for input that has not arrived up to this fraction of a period after
#: their start (the rest of the period is the follower's write and the backend's time).
INPUT_WAIT_FRACTION = 0.8


def parse_source(text: str) -> tuple[str, str]:
    """``"pose"`` -> ("pose", ""); ``"synthetic:circle"`` -> ("synthetic", "circle").

    Raises:
        ConfigError: an unknown kind, a synthetic source without its spec, or a spec after a
            kind that takes none.
    """
    kind, sep, spec = text.partition(":")
    kind = kind.strip()
    if kind not in SOURCE_KINDS:
        raise ConfigError(SOURCE, "source", f"must be one of pose, leader, synthetic:PATTERN, "
                          f"synthetic-leader:MOTION; got {text!r}")
    takes_spec = kind.startswith("synthetic")
    if takes_spec and not spec.strip():
        raise ConfigError(SOURCE, "source", f"{kind} needs what to play, e.g. {kind}:"
                          f"{'circle' if kind == 'synthetic' else 'sine'}")
    if sep and not takes_spec:
        raise ConfigError(SOURCE, "source", f"{kind} takes no ':...' part, got {text!r}")
    return kind, spec.strip()


@dataclass(frozen=True)
class TeleopSettings:
    """Everything one teleoperation run needs.

    Attributes:
        source: the operator source (see the module docstring).
        backend: the follower's backend (registry name).
        arm: which arm of the default scene follows (``left`` or ``right``; for Dynamixel, the
            arm of the follower config).
        controller: the IK controller of Cartesian sources (registry name).
        align: engage even when a joint is more than ``engage.max_gap_rad`` apart.
        rate_hz: control rate [Hz].
        realtime: pace on the wall clock (live input always is; False for simulated tests).
        listen: the pose listener's address (``pose``).
        key_file: the shared key (``pose``; required off loopback).
        leader_config: the leader's firmware config (``leader``).
        leader_ports_file: JSON ``{bus: port}`` replacing the leader config's ports.
        leader_arm: the leader arm's name in its config (None: its only arm).
        engage: the engage slew's settings.
        watchdog: the stale-input timeouts.
        duration_s: end after this long [s]; None: when the source ends (live input: Ctrl-C).
        input_wait: realtime frames wait for input that has not arrived yet, up to this
            fraction of a period after their start, in [0, 0.95] (0: never wait).
        scale: Cartesian motion scale (follower metres per operator metre).
        workspace: the workspace box (None: the arm's default box).
        backend_options: the follower backend's options as plain values.
    """

    source: str = "pose"
    backend: str = "mock"
    arm: str = "left"
    controller: str = "dls"
    align: bool = False
    rate_hz: float = DEFAULT_RATE_HZ
    realtime: bool = True
    listen: str = DEFAULT_LISTEN
    key_file: str | None = None
    leader_config: str | None = None
    leader_ports_file: str | None = None
    leader_arm: str | None = None
    engage: EngageConfig = field(default_factory=EngageConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    duration_s: float | None = None
    input_wait: float = INPUT_WAIT_FRACTION
    scale: float = 1.0
    workspace: WorkspaceBox | None = None
    backend_options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        kind, _ = parse_source(self.source)
        if self.arm not in ARMS:
            raise ConfigError(SOURCE, "arm", f"must be one of {list(ARMS)}, got {self.arm!r}")
        controller_class(self.controller)  # UnknownNameError naming the valid ones
        if kind == "leader" and self.leader_config is None:
            raise ConfigError(SOURCE, "leader_config", "the leader source needs the leader's "
                              "firmware config (e.g. firmware_config/koch_v1_1_leader.toml)")
        if kind != "leader":
            for name in ("leader_config", "leader_ports_file", "leader_arm"):
                if getattr(self, name) is not None:
                    raise ConfigError(SOURCE, name, "applies to the leader source only")
        if kind != "pose" and self.key_file is not None:
            raise ConfigError(SOURCE, "key_file", "applies to the pose source only")
        check_float(self.scale, SOURCE, "scale", lo=0.05, hi=20.0)
        check_float(self.input_wait, SOURCE, "input_wait", lo=0.0, hi=0.95)
        self.loop_config()
        self.teleop_config()
        make_options(self.backend, **dict(self.backend_options))  # also: an unknown backend

    @property
    def kind(self) -> str:
        """The source kind (``pose``, ``leader``, ``synthetic``, ``synthetic-leader``)."""
        return parse_source(self.source)[0]

    @property
    def joint_space(self) -> bool:
        """True for leader sources (joint to joint), False for hand poses (Cartesian)."""
        return self.kind in ("leader", "synthetic-leader")

    def loop_config(self) -> RunnerConfig:
        """The frame loop's settings (checks ``rate_hz``); the source ends the run."""
        return RunnerConfig(rate_hz=self.rate_hz, realtime=self.realtime, max_duration=None)

    def teleop_config(self) -> TeleopConfig:
        """The command source's settings (checks ``duration_s``).

        Realtime runs wait for input up to ``input_wait`` of a period after a frame's start.
        """
        wait = self.input_wait / self.rate_hz if self.realtime else 0.0
        return TeleopConfig(engage=self.engage, watchdog=self.watchdog, align=self.align,
                            duration_s=self.duration_s, input_wait_s=wait)

    def follower_arm(self) -> ArmModel:
        """The follower's model, mounted as in the default two-arm scene."""
        from hs_robot.handshake.character import facing_pair

        left, right = facing_pair()
        return left.arm if self.arm == "left" else right.arm


@dataclass
class TeleopRun:
    """The outcome of :func:`run_teleop`.

    Attributes:
        report: the report (``hs_robot.teleop/1``).
        recording: the recording's arrays (None when not kept).
        result: the frame runner's result.
        source: the command source (its per-frame trace and counters).
        outputs: which output files were written, and why others were not.
        safe_stop: what the follower's safe stop achieved (None: none was needed).
    """

    report: dict[str, Any]
    recording: dict[str, npt.NDArray[Any]] | None
    result: RunResult
    source: TeleopSource
    outputs: OutputResults = field(default_factory=OutputResults)
    safe_stop: SafeStopResult | None = None

    @property
    def outcome(self) -> str:
        """The report's outcome: ``completed``, or ``aborted`` after a fault or a signal."""
        return str(self.report["outcome"])


def open_operator(settings: TeleopSettings, arm: ArmModel) -> OperatorSource:
    """The operator source the settings name, opened (a socket bound, a bus connected).

    Raises:
        ConfigError: a bad pattern, motion, address or key file.
        BackendError: a leader that cannot be opened or does not answer.
    """
    kind, spec = parse_source(settings.source)
    if kind == "pose":
        from hs_robot.teleop.keyfile import load_key
        from hs_robot.teleop.listener import PoseListener

        key = None if settings.key_file is None else load_key(settings.key_file)
        return PoseListener(settings.listen, key=key,
                            max_age_s=settings.watchdog.hold_after_s)
    if kind == "synthetic":
        from hs_robot.teleop.patterns import parse_pattern
        from hs_robot.teleop.synthetic import PatternSource

        return PatternSource(parse_pattern(spec, source="--source"))
    if kind == "synthetic-leader":
        from hs_robot.teleop.motion import parse_motion
        from hs_robot.teleop.synthetic import JointMotionSource

        return JointMotionSource(parse_motion(spec, arm, source="--source"))
    from hs_robot.teleop.leader_source import open_leader

    assert settings.leader_config is not None
    return open_leader(settings.leader_config, arm, ports_file=settings.leader_ports_file,
                       arm_name=settings.leader_arm)


def make_follower(settings: TeleopSettings, arm: ArmModel) -> FollowerMapping:
    """The follower mapping for the settings' source kind."""
    if settings.joint_space:
        return JointFollower(arm, settings.engage, align=settings.align)
    return CartesianFollower(arm, make_controller(settings.controller, arm), settings.workspace,
                             scale=settings.scale)


def run_teleop(
    settings: TeleopSettings,
    *,
    report_path: str | Path | None = None,
    record_path: str | Path | None = None,
    operator: OperatorSource | None = None,
    clock: Clock | None = None,
    progress: Callable[[TeleopStatus], None] | None = None,
    record: bool = True,
) -> TeleopRun:
    """Run teleoperation and write the requested outputs (also after a fault).

    Args:
        settings: what to run.
        report_path: where to write the report (JSON), or None for no report file.
        record_path: where to write the recording (.npz), or None for no recording file.
        operator: an operator source to use instead of the one ``settings.source`` names (its
            kind must match; it is closed at the end).
        clock: the frames' clock (default: the real clocks when realtime, else the loop's).
        progress: called with a status every second of wall time.
        record: keep the recording in memory (always when ``record_path`` is given).

    Returns:
        The run's report, recording, result and outputs. Outputs that cannot be written after
        the run (a full disk) are reported in ``TeleopRun.outputs.failed``, never raised.

    Raises:
        ConfigError: before anything moves, for bad settings or an output path that cannot be
            written.
        BackendError: before anything moves, for a leader or follower that cannot connect.
            A refused first engage is not raised: it ends the run as a fault, like a lost
            stream.
    """
    check_outputs(report_path, record_path)
    arm = settings.follower_arm()
    arms = {settings.arm: arm}
    follower = make_follower(settings, arm)
    cfg = settings.loop_config()
    backend = make_backend(settings.backend, arms, **dict(settings.backend_options))
    if clock is None:
        clock = wall_clock if (settings.realtime or backend.realtime) else \
            LoopClock(time.time())
    recorder = Recorder(arms) if (record or record_path is not None) else None
    outputs = OutputResults()
    hal = Hal(backend, cfg.dt)
    with ExitStack() as stack:
        op = operator if operator is not None else open_operator(settings, arm)
        stack.enter_context(op)  # closed last: a leader's torque goes off after the follower's
        source = TeleopSource(op, follower, settings.arm, settings.teleop_config(), clock=clock,
                              progress=progress)
        # From here a Ctrl-C or SIGTERM stops the run between frames, waits for the safe stop
        # and for report and recording (connecting stays interruptible: see Hal.connect).
        with signals.deferred():
            with hal:  # a failed connect safe-stops and raises; the arms are safe after it
                result = FrameRunner(hal, cfg, recorder).run(source)
                extras = hal.report()  # {} where the backend cannot report
            source_stats = op.stats()
            recording = recorder.arrays() if recorder is not None else None
            report = build_report(settings, source, result, hal, extras, source_stats)
            outputs.write("report_path", report_path, lambda p: write_json(p, report))
            if recording is not None:
                outputs.write("record_path", record_path,
                              lambda p: save_recording(p, recording))
    outputs.merge(hal.write_outputs())  # last: a Ctrl-C here costs only these (a video)
    return TeleopRun(report, recording, result, source, outputs, hal.safe_stop_result)


def check_outputs(report_path: str | Path | None = None,
                  record_path: str | Path | None = None) -> None:
    """Refuse output paths that could not be written or have an unsupported format.

    Called before anything opens, so a bad path costs nothing.

    Raises:
        ConfigError: naming the argument (``report_path`` or ``record_path``).
    """
    if report_path is not None:
        check_output_path(report_path, SOURCE, "report_path", JSON_SUFFIXES)
    if record_path is not None:
        check_output_path(record_path, SOURCE, "record_path", NPZ_SUFFIXES)


def _stats(values: list[float], scale: float) -> dict[str, float | None]:
    if not values:
        return {"mean": None, "p95": None, "max": None}
    a = np.asarray(values, dtype=np.float64) * scale
    return {"mean": float(a.mean()), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def _longest_run(states: list[str], state: str) -> tuple[int, int]:
    """[start, end) of the longest stretch of consecutive frames in ``state``."""
    best = (0, 0)
    start = None
    for k, s in enumerate([*states, ""]):
        if s == state and start is None:
            start = k
        elif s != state and start is not None:
            if k - start > best[1] - best[0]:
                best = (start, k)
            start = None
    return best


def motion_latency(source: TeleopSource, dt: float) -> float | None:
    """The follower's motion delay behind the operator [ms], over the longest following stretch.

    Leader joints are compared with the follower's measured joints (joint sources), the hand
    target with the follower's measured hand (Cartesian). None when the stretch is too short
    (under 32 frames, or too short for the lag search).
    """
    tr = source.trace
    lo, hi = _longest_run(tr.states, FOLLOWING)
    if hi - lo < 32:
        return None
    arm = source.follower.arm
    follower_q = np.array(tr.measured_q[lo:hi])
    if source.follower.kind == KIND_JOINTS:
        lead = np.array(tr.operator_q[lo:hi])
        follow = follower_q
    else:
        lead = np.array(tr.hand_target[lo:hi])
        follow = np.array([arm.fk(q).hand for q in follower_q])
    t = np.arange(hi - lo) * dt
    try:
        return motion_latency_ms(t, lead, follow)
    except ConfigError as exc:  # too short a stretch for the lag search
        log.info("motion latency not measured: %s", exc)
        return None


def build_report(settings: TeleopSettings, source: TeleopSource, result: RunResult, hal: Hal,
                 extras: Mapping[str, Any], source_stats: Mapping[str, Any]) -> dict[str, Any]:
    """The run report (schema ``hs_robot.teleop/1``); every key is present in every run."""
    dt = 1.0 / settings.rate_hz
    tr = source.trace
    counts = {s: 0 for s in STATES}
    for s in tr.states:
        counts[s] += 1
    achieved = result.frames / result.wall_time_s if result.wall_time_s > 0 else None
    cartesian = isinstance(source.follower, CartesianFollower)
    box = source.follower.mapping.box if isinstance(source.follower, CartesianFollower) else None
    report: dict[str, Any] = {
        "schema": SCHEMA,
        "outcome": "completed" if result.completed else "aborted",
        "fault": result.fault,
        "source": settings.source,
        "source_stats": dict(source_stats),
        "backend": settings.backend,
        "arm": settings.arm,
        "mapping": "cartesian" if cartesian else "joint",
        "controller": settings.controller if cartesian else None,
        "align": settings.align,
        "rate_hz": {"asked": settings.rate_hz, "achieved": achieved},
        "realtime": settings.realtime or hal.realtime,
        "missed_deadlines": result.missed_deadlines,
        "frames": result.frames,
        "held_frames": result.held_frames,
        "duration_s": result.sim_time_s,
        "wall_time_s": result.wall_time_s,
        "engaged_s": source.engaged_frames * dt,
        "state_s": {s: n * dt for s, n in counts.items()},
        "engage_events": source.engage_events,
        "engage_refusals": source.engage_refusals,
        "engage": {"min_duration_s": settings.engage.min_duration_s,
                   "max_gap_rad": settings.engage.max_gap_rad,
                   "speed_fraction": settings.engage.speed_fraction},
        "stale_events": {**source.watchdog.report(),
                         "hold_delay_ms": [d * 1e3 for d in tr.hold_delay_s]},
        "dropped_packets": source.dropped(),
        "clipped_commands": {"joint_limit": result.limit_violations,
                             "speed": result.speed_clamps,
                             "workspace_box": source.workspace_clamps},
        "joint_error_rad": _stats(tr.joint_error_rad, 1.0) if not cartesian
        else {"mean": None, "p95": None, "max": None},
        "hand_error_mm": _stats(tr.hand_error_m, 1e3),
        "latency_ms": {"input_to_command": latency_summary_ms(tr.latency_s)},
        "motion_latency_ms": motion_latency(source, dt),
        "workspace_box_m": None if box is None else {"lower": list(box.lower),
                                                      "upper": list(box.upper)},
        "fresh_frames": source.fresh_frames,
        "reused_frames": source.reused_frames,
        "python": platform.python_version(),
    }
    for key, value in extras.items():
        report.setdefault(key, value)
    out: dict[str, Any] = json_safe(report)
    return out



__all__ = [
    "ARMS",
    "DEFAULT_LISTEN",
    "DEFAULT_RATE_HZ",
    "SCHEMA",
    "SOURCE_KINDS",
    "TeleopRun",
    "TeleopSettings",
    "build_report",
    "check_outputs",
    "make_follower",
    "motion_latency",
    "open_operator",
    "parse_source",
    "run_teleop",
]
