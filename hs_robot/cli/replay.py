"""``hs-robot replay``: play a recording's joint commands back through the safe HAL path.

The recording's ``q_cmd`` frames go through :class:`hs_robot.hal.Hal` exactly as a live run's do:
every frame through :func:`hs_robot.safety.limit_command` (joint limits and per-step speed), on a
backend from the registry. The arms are first brought to the recording's first measured pose at
limited speed; on a fault, Ctrl-C or SIGTERM they are brought to their safe state. The replayed
measured joints are compared with the recording's ``q_meas``.

The replay logic (:func:`replay_recording`) is apart from the argument parsing so that tests and
scripts can call it on an in-memory recording.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmDescription, ArmModel
from hs_robot.config import check_float
from hs_robot.errors import ConfigError

log = logging.getLogger(__name__)
EXIT_FAULT = 1
FloatArray = npt.NDArray[np.float64]
Recording = Mapping[str, npt.NDArray[Any]]

#: Separation [m] of the default scene, used for recordings that do not say where their arms were.
_DEFAULT_SEPARATION = 0.40


@dataclass(frozen=True)
class ReplayOptions:
    """How to replay.

    Attributes:
        rate_hz: playback rate [Hz]; None = the recording's own rate (from ``t``).
        realtime: pace frames on the wall clock (hardware backends always are).
        home_tolerance: joint error [rad] under which an arm counts as at the start pose.
        home_timeout: longest time to reach the start pose [s].
        health_period: how often to poll the backend's health [s].
        backend_options: passed to the backend's constructor.
    """

    rate_hz: float | None = None
    realtime: bool = False
    home_tolerance: float = math.radians(0.2)
    home_timeout: float = 15.0
    health_period: float = 0.5
    backend_options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.rate_hz is not None:
            check_float(self.rate_hz, "--rate", "replay rate [Hz]", lo=1.0, hi=1000.0)
        check_float(self.home_tolerance, "replay", "home_tolerance [rad]", lo=0.0, hi=1.0,
                    lo_open=True)
        check_float(self.home_timeout, "replay", "home_timeout [s]", lo=0.0, hi=600.0)
        check_float(self.health_period, "replay", "health_period [s]", lo=0.0, hi=60.0,
                    lo_open=True)


@dataclass(frozen=True)
class ReplayResult:
    """What a replay did.

    Attributes:
        backend: registry name of the backend.
        rate_hz: playback rate [Hz].
        frames_sent: recorded frames sent (after homing).
        frames_total: frames in the recording.
        homing_frames: frames spent moving to the start pose first.
        limit_violations: replayed commands clamped to a joint limit.
        speed_clamps: replayed commands clamped to the per-step speed limit.
        max_deviation_deg: per arm, the largest |replayed measured - recorded q_meas| over all
            frames and joints [deg] (None if no frame was compared).
        worst_joint: per arm, the joint where that largest deviation occurred.
        missed_deadlines: realtime frames that overran their period.
        fault: what stopped the replay early, or None.
        wall_time_s: wall-clock duration [s].
    """

    backend: str
    rate_hz: float
    frames_sent: int
    frames_total: int
    homing_frames: int
    limit_violations: int
    speed_clamps: int
    max_deviation_deg: dict[str, float | None]
    worst_joint: dict[str, str | None]
    missed_deadlines: int
    fault: str | None
    wall_time_s: float

    @property
    def completed(self) -> bool:
        return self.fault is None and self.frames_sent == self.frames_total


# --- reading a recording ------------------------------------------------------------------------
def recording_arms(rec: Recording, source: str = "recording") -> dict[str, ArmModel]:
    """The arms a recording was made with, rebuilt from its per-arm mounting and scale.

    Recordings without that metadata get the default scene (``left``/``right`` facing each other
    0.40 m apart), with a warning. Joint names must match the default arm's.
    """
    desc = ArmDescription.default()
    names = [str(a) for a in np.asarray(rec["arms"]).reshape(-1).tolist()]
    if not names:
        raise ConfigError(source, "arms", "the recording names no arm")
    joints = [str(j) for j in np.asarray(rec["joint_names"]).reshape(-1).tolist()]
    if tuple(joints) != desc.joint_names:
        raise ConfigError(source, "joint_names",
                          f"recorded for joints {joints}, this arm has {list(desc.joint_names)}")
    default_pos = {"left": ((-_DEFAULT_SEPARATION / 2, 0.0, 0.0), 0.0),
                   "right": ((_DEFAULT_SEPARATION / 2, 0.0, 0.0), math.pi)}
    arms: dict[str, ArmModel] = {}
    for name in names:
        keys = (f"{name}/base_position_m", f"{name}/yaw_rad", f"{name}/scale")
        if all(k in rec for k in keys):
            try:
                pos = tuple(float(v) for v in np.asarray(rec[keys[0]], dtype=np.float64))
                yaw = float(np.asarray(rec[keys[1]], dtype=np.float64))
                scale = float(np.asarray(rec[keys[2]], dtype=np.float64))
            except (TypeError, ValueError) as exc:
                raise ConfigError(source, f"{name} mounting", f"unreadable: {exc}") from None
            if len(pos) != 3:
                raise ConfigError(source, keys[0], f"must have 3 components, got {len(pos)}")
            check_float(scale, source, keys[2], lo=0.0, hi=10.0, lo_open=True)
        else:
            log.warning("%s: no mounting recorded for arm %s; using the default scene",
                        source, name)
            pos, yaw = default_pos.get(name, ((0.0, 0.0, 0.0), 0.0))
            scale = 1.0
        arms[name] = ArmModel(desc.with_mounting((pos[0], pos[1], pos[2]), yaw)
                              .with_scale(scale))
    return arms


def recording_rate(rec: Recording, source: str = "recording") -> float:
    """The recording's frame rate [Hz], from the median step of ``t``."""
    t = np.asarray(rec["t"], dtype=np.float64).reshape(-1)
    if t.size < 2:
        raise ConfigError(source, "t", "fewer than 2 frames: give the rate with --rate")
    dt = float(np.median(np.diff(t)))
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError(source, "t", f"times must increase, median step {dt!r} s")
    rate = 1.0 / dt
    check_float(rate, source, "frame rate from t [Hz]", lo=1.0, hi=1000.0)
    return rate


def recorded_commands(
    rec: Recording, arms: Mapping[str, ArmModel], source: str = "recording"
) -> tuple[dict[str, FloatArray], dict[str, FloatArray]]:
    """Per arm the (F, n) commanded and measured joints [rad], checked for shape and finiteness.

    Values beyond the joint limits are allowed here: the safety path clamps them on replay.
    """
    frames = int(np.asarray(rec["t"]).reshape(-1).size)
    if frames == 0:
        raise ConfigError(source, "t", "the recording has no frames")
    cmd: dict[str, FloatArray] = {}
    meas: dict[str, FloatArray] = {}
    for name, arm in arms.items():
        for key, out in ((f"{name}/q_cmd", cmd), (f"{name}/q_meas", meas)):
            if key not in rec:
                raise ConfigError(source, key, "missing from recording")
            a = np.asarray(rec[key])
            if a.shape != (frames, arm.n) or not np.issubdtype(a.dtype, np.number):
                raise ConfigError(source, key, f"must be a number array of shape "
                                  f"({frames}, {arm.n}), got {a.dtype} {a.shape}")
            a = a.astype(np.float64)
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
            if bad.size:
                raise ConfigError(source, key, f"non-finite values at frame {int(bad[0])}")
            out[name] = a
    return cmd, meas


def _shake_tags(rec: Recording, arms: Mapping[str, ArmModel]) -> npt.NDArray[np.bool_]:
    """Per frame: every arm was in the shake phase (so a backend can gather grip statistics)."""
    frames = int(np.asarray(rec["t"]).reshape(-1).size)
    both = np.ones(frames, dtype=bool)
    for name in arms:
        key = f"{name}/phase"
        if key not in rec or np.asarray(rec[key]).shape != (frames,):
            return np.zeros(frames, dtype=bool)
        both &= np.char.startswith(np.asarray(rec[key]).astype(str), "S")
    return both


# --- the replay ---------------------------------------------------------------------------------
def replay_recording(
    rec: Recording,
    backend: str = "mock",
    options: ReplayOptions | None = None,
    *,
    source: str = "recording",
) -> ReplayResult:
    """Play ``rec``'s commands back on ``backend`` through the safe path.

    Everything about the recording is checked before the backend is built (a bad recording raises
    ConfigError and sends nothing). Faults during the replay (including Ctrl-C and SIGTERM, see
    :func:`hs_robot.cli.common.sigterm_unwinds`) bring the arms to their safe state and are
    returned in ``fault``.
    """
    from hs_robot.bridge import Pacer, move_to, stop_safely
    from hs_robot.hal import Hal, backend_class

    opts = options or ReplayOptions()
    arms = recording_arms(rec, source)
    cmd, meas = recorded_commands(rec, arms, source)
    rate = opts.rate_hz if opts.rate_hz is not None else recording_rate(rec, source)
    dt = 1.0 / rate
    tags = _shake_tags(rec, arms)
    frames_total = len(next(iter(cmd.values())))
    cls = backend_class(backend)
    dev = cls(arms, **dict(opts.backend_options))
    hal = Hal(dev, dt)
    realtime = opts.realtime or dev.realtime
    max_dev = {name: 0.0 for name in arms}
    worst = {name: 0 for name in arms}
    fault: str | None = None
    sent = homing = missed = 0
    base_limits = base_speed = 0
    wall0 = time.perf_counter()
    dev.connect()
    try:
        try:
            start = {name: arm.clip(meas[name][0]) for name, arm in arms.items()}
            homing, missed = move_to(hal, start, dt, realtime, opts.home_tolerance,
                                     opts.home_timeout)
            base_limits, base_speed = hal.stats.limit_violations, hal.stats.speed_clamps
            pacer = Pacer(dt, realtime)
            next_health = 0.0
            shake = frozenset({"shake"})
            for k in range(frames_total):
                t = k * dt
                q = hal.read()
                for name in arms:
                    d = np.abs(q[name] - meas[name][k])
                    j = int(np.argmax(d))
                    if d[j] > max_dev[name]:
                        max_dev[name], worst[name] = float(d[j]), j
                hal.send({name: cmd[name][k] for name in arms})
                sent += 1
                dev.advance(dt)
                dev.on_frame(t, shake if tags[k] else frozenset())
                if t >= next_health:
                    dev.health()
                    next_health = t + opts.health_period
                pacer.wait()
            missed += pacer.missed
        except (Exception, KeyboardInterrupt) as exc:  # any fault, Ctrl-C, SIGTERM, a bug
            fault = stop_safely(dev, exc)
    finally:
        dev.disconnect()
    compared = sent > 0
    joint_names = next(iter(arms.values())).joint_names
    return ReplayResult(
        backend=backend,
        rate_hz=rate,
        frames_sent=sent,
        frames_total=frames_total,
        homing_frames=homing,
        limit_violations=hal.stats.limit_violations - base_limits,
        speed_clamps=hal.stats.speed_clamps - base_speed,
        max_deviation_deg={n: math.degrees(v) if compared else None for n, v in max_dev.items()},
        worst_joint={n: joint_names[j] if compared else None for n, j in worst.items()},
        missed_deadlines=missed,
        fault=fault,
        wall_time_s=time.perf_counter() - wall0,
    )


# --- the command --------------------------------------------------------------------------------
def register(sub: Any) -> None:
    p = sub.add_parser(
        "replay",
        help="play a recording back through the safety path",
        description="Play a recording's joint commands (q_cmd) back on a backend, every frame "
        "through the joint-limit and speed clamp, after moving the arms to the recording's "
        "first pose at limited speed.",
    )
    p.add_argument("file", metavar="FILE.npz", help="a recording from hs-robot handshake --record")
    p.add_argument("--backend", default="mock", help="mock (default), mujoco or dynamixel")
    p.add_argument("--rate", metavar="HZ", help="playback rate [Hz] (default: the recording's)")
    p.add_argument("--realtime", action="store_true", help="pace the replay on the wall clock")
    g = p.add_argument_group("mujoco backend")
    g.add_argument("--video", metavar="FILE.mp4", help="render a video (.mp4 or .gif)")
    g = p.add_argument_group("dynamixel backend")
    g.add_argument("--config", metavar="FILE", help="firmware_config servo configuration")
    g.add_argument("--ports-file", metavar="PATH", help="JSON {bus: port} (from hs-robot emulate)")
    p.set_defaults(func=run)


def options_from_args(args: argparse.Namespace) -> ReplayOptions:
    from hs_robot.cli.common import number

    rate: float | None = None
    if args.rate is not None:
        try:
            rate = number(args.rate)
        except ValueError:
            raise ConfigError("--rate", "value", f"{args.rate!r} is not a number") from None
    backend_options: dict[str, Any] = {}
    for key in ("video", "config", "ports_file"):
        if getattr(args, key, None):
            backend_options[key] = getattr(args, key)
    if backend_options and args.backend == "mock":
        flags = ", ".join("--" + k.replace("_", "-") for k in backend_options)
        raise ConfigError("--backend", "mock", f"does not take {flags}")
    return ReplayOptions(rate_hz=rate, realtime=args.realtime, backend_options=backend_options)


def run(args: argparse.Namespace) -> int:
    from hs_robot.cli.common import sigterm_unwinds
    from hs_robot.hal import backend_names
    from hs_robot.recording import load_recording

    if args.backend not in backend_names():
        raise ConfigError("--backend", "value",
                          f"unknown backend {args.backend!r}; valid: {', '.join(backend_names())}")
    options = options_from_args(args)
    rec = load_recording(args.file)
    with sigterm_unwinds():
        result = replay_recording(rec, args.backend, options, source=args.file)
    print(summary(result, args.file))
    if result.fault is not None:
        print(f"hs-robot: fault: {result.fault} (arms brought to their safe state)",
              file=sys.stderr)
        return EXIT_FAULT
    return 0


def summary(r: ReplayResult, source: str) -> str:
    """Frames sent, clamps, and the deviation from the recorded measured joints."""
    lines = [
        f"replay of {source} on {r.backend} at {r.rate_hz:g} Hz: {r.frames_sent}/{r.frames_total} "
        f"frames sent (after {r.homing_frames} homing frames)"
        + (f", {r.missed_deadlines} missed deadlines" if r.missed_deadlines else ""),
        f"  limit violations {r.limit_violations}, speed clamps {r.speed_clamps}",
        "  max deviation from the recorded q_meas [deg]:",
    ]
    for name, v in r.max_deviation_deg.items():
        where = f" ({r.worst_joint[name]})" if v is not None and v >= 5e-4 else ""
        lines.append(f"    {name:<6} {'-' if v is None else format(v, '.3f')}{where}")
    if r.fault is not None:
        lines.append(f"  stopped early: {r.fault}")
    return "\n".join(lines)
