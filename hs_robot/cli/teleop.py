"""``hs-robot teleop``: an operator (a leader arm or a pose stream) drives a follower arm.

The run goes through the one frame runner and the safe HAL path (``hs_robot.teleop.run``):
bumpless engage, clutch, stale-input watchdog, workspace box; Ctrl-C, SIGTERM, faults and a lost
stream end in the safe stop with the report and recording written (exit 1). A progress line on
stderr shows rate, latency and engagement.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any, TextIO

from hs_robot.cli.common import (
    add_rt_priority,
    backend_options,
    finish_run,
    flag_errors,
    float_arg,
    fmt,
)
from hs_robot.loop.runner import RATE_RANGE_HZ

if TYPE_CHECKING:
    from hs_robot.teleop.run import TeleopRun, TeleopSettings
    from hs_robot.teleop.source import TeleopStatus

#: Flags that set the follower backend's options (their field names).
BACKEND_FLAGS = ("video", "config", "ports_file", "rt_priority")
#: Errors the run raises before anything moves that are about a flag's value: the output paths
#: and the backend's check of the control rate.
RUN_FIELDS = ("report_path", "record_path", "rate_hz")


def register(sub: Any) -> None:
    """Add ``hs-robot teleop`` and its flags to ``sub``."""
    p = sub.add_parser(
        "teleop",
        help="drive a follower arm from a leader arm or a network pose stream",
        description="Teleoperate one follower arm: from a leader arm on its own Dynamixel bus "
        "(joint to joint), from hand poses over UDP (Cartesian, through an IK controller), or "
        "from a synthetic operator played in-process (synthetic:PATTERN hand poses, "
        "synthetic-leader:MOTION leader joints). The follower engages bumplessly (a slow slew "
        "or a latched reference), holds while the clutch is open or the input is stale, and "
        "safe-stops when the input is lost. Runs until --duration, the synthetic input's end, "
        "or Ctrl-C; the report and recording are written whatever ends it.",
    )
    p.add_argument("--source", required=True, metavar="SRC",
                   help="leader | pose | synthetic:PATTERN (circle, line, shake, human-shake) "
                   "| synthetic-leader:MOTION (sine, shake, human-shake, circle, line, REC.npz)")
    p.add_argument("--backend", default="mock", help="the follower: mock (default), mujoco or "
                   "dynamixel")
    p.add_argument("--arm", default="left", choices=("left", "right"),
                   help="which arm follows (default left)")
    p.add_argument("--controller", default="dls", help="IK controller of pose sources: jt, "
                   "ccd, fuzzy, dls (default dls)")
    p.add_argument("--align", action="store_true", help="engage even when a joint is more "
                   "than --max-gap apart (the follower slews there slowly)")
    p.add_argument("--rate", default="100",
                   help="control rate [Hz], {:g}..{:g} (default 100)".format(*RATE_RANGE_HZ))
    p.add_argument("--duration", metavar="S", help="stop after S seconds (default: when a "
                   "synthetic input ends; live input runs until Ctrl-C)")
    p.add_argument("--hold-after", metavar="S", default="0.1", help="hold when no fresh "
                   "command came for S seconds (default 0.1)")
    p.add_argument("--stop-after", metavar="S", default="0.5", help="safe stop when no fresh "
                   "command came for S seconds (default 0.5)")
    p.add_argument("--max-gap", metavar="RAD", default="0.8", help="largest joint gap engaged "
                   "without --align [rad] (default 0.8)")
    p.add_argument("--engage-time", metavar="S", default="1.5", help="shortest engage slew [s] "
                   "(default 1.5)")
    p.add_argument("--scale", default="1", help="pose sources: follower metres per operator "
                   "metre (default 1)")
    p.add_argument("--report", metavar="FILE.json", help="write the report")
    p.add_argument("--record", metavar="FILE.npz", help="write the recording")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    g = p.add_argument_group("pose source")
    g.add_argument("--listen", metavar="ADDR", help="listen on udp://HOST:PORT (default "
                   "udp://127.0.0.1:5555); any non-loopback address needs --key")
    g.add_argument("--key", metavar="FILE", help="shared key file: every datagram must carry "
                   "a valid HMAC-SHA256 (hs-robot pose-send --new-key FILE makes one)")
    g = p.add_argument_group("leader source")
    g.add_argument("--leader-config", metavar="F", help="the leader's firmware config (e.g. "
                   "firmware_config/koch_v1_1_leader.toml)")
    g.add_argument("--leader-ports-file", metavar="P", help="JSON {bus: port} for the leader "
                   "(from hs-robot emulate)")
    g = p.add_argument_group("mujoco follower")
    g.add_argument("--video", metavar="FILE.mp4", help="render a video (.mp4 or .gif)")
    g = p.add_argument_group("dynamixel follower")
    g.add_argument("--config", metavar="F", help="the follower's firmware config")
    g.add_argument("--ports-file", metavar="P", help="JSON {bus: port} for the follower")
    add_rt_priority(g)
    p.set_defaults(func=run)


def settings_from_args(args: argparse.Namespace) -> TeleopSettings:
    """The run's settings; every value is checked here, before anything opens."""
    from hs_robot.teleop.engage import EngageConfig
    from hs_robot.teleop.run import DEFAULT_LISTEN, TeleopSettings
    from hs_robot.teleop.watchdog import WatchdogConfig

    options = backend_options(args, BACKEND_FLAGS)
    rate = float_arg(args.rate, "--rate")
    duration = None if args.duration is None else float_arg(args.duration, "--duration")
    hold = float_arg(args.hold_after, "--hold-after")
    stop = float_arg(args.stop_after, "--stop-after")
    gap = float_arg(args.max_gap, "--max-gap")
    engage_time = float_arg(args.engage_time, "--engage-time")
    scale = float_arg(args.scale, "--scale")
    with flag_errors():
        return TeleopSettings(
            source=args.source,
            backend=args.backend,
            arm=args.arm,
            controller=args.controller,
            align=args.align,
            rate_hz=rate,
            realtime=True,
            listen=args.listen or DEFAULT_LISTEN,
            key_file=args.key,
            leader_config=args.leader_config,
            leader_ports_file=args.leader_ports_file,
            engage=EngageConfig(min_duration_s=engage_time, max_gap_rad=gap),
            watchdog=WatchdogConfig(hold_after_s=hold, stop_after_s=stop),
            duration_s=duration,
            scale=scale,
            backend_options=options,
        )


class ProgressLine:
    """The progress line: rewritten in place on a terminal, one line per second otherwise."""

    def __init__(self, stream: TextIO = sys.stderr) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.shown = False

    def __call__(self, s: TeleopStatus) -> None:
        """Show one status: rewritten in place on a terminal, else as a new line."""
        lat = "-" if s.latency_p95_ms is None else f"{s.latency_p95_ms:.1f}"
        line = (f"teleop {s.t:7.1f} s  {s.rate_hz:6.1f} Hz  latency p95 {lat} ms  "
                f"{s.state:<9}  engaged {s.engaged_s:.1f} s  input age {s.input_age_ms:.0f} ms"
                f"  dropped {s.dropped}")
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        """End the in-place line with a newline, if one was shown."""
        if self.tty and self.shown:
            self.stream.write("\n")
            self.stream.flush()


def run(args: argparse.Namespace) -> int:
    """Run ``hs-robot teleop``; the exit status."""
    from hs_robot.teleop.run import run_teleop

    settings = settings_from_args(args)
    progress = None if args.quiet else ProgressLine()
    try:
        with flag_errors(only=RUN_FIELDS):
            result = run_teleop(settings, report_path=args.report, record_path=args.record,
                                progress=progress, record=args.record is not None)
    finally:
        if progress is not None:
            progress.close()
    return finish_run(summary(result), result, {
        "report_path": args.report, "record_path": args.record, "video": args.video})



def summary(run: TeleopRun) -> str:
    """A short human summary of a run's report."""
    r = run.report
    lat = r["latency_ms"]["input_to_command"]
    drops = {k: v for k, v in r["dropped_packets"].items() if v}
    stale = r["stale_events"]
    clip = r["clipped_commands"]
    he, je = r["hand_error_mm"], r["joint_error_rad"]
    lines = [
        f"teleop {r['source']} -> {r['backend']}/{r['arm']} ({r['mapping']}): outcome "
        f"{r['outcome']}" + (f" ({r['fault']})" if r["fault"] else ""),
        f"  {r['frames']} frames in {r['duration_s']:.2f} s at "
        f"{fmt(r['rate_hz']['achieved'], '.1f')} Hz (asked {r['rate_hz']['asked']:g}); "
        f"missed deadlines {r['missed_deadlines']}; "
        f"engaged {r['engaged_s']:.2f} s, {r['engage_events']} engage(s)",
        f"  latency input->command [ms]: p50 {fmt(lat['p50'])}  p95 {fmt(lat['p95'])}  "
        f"p99 {fmt(lat['p99'])}; motion latency {fmt(r['motion_latency_ms'], '.1f')} ms",
        f"  tracking error: hand mean {fmt(he['mean'])} / p95 {fmt(he['p95'])} / max "
        f"{fmt(he['max'])} mm" + ("" if je["mean"] is None else
                                   f"; joint max {fmt(je['max'], '.4f')} rad"),
        f"  stale: {stale['hold']} hold(s), {stale['stop']} stop(s); dropped: "
        + (", ".join(f"{k} {v}" for k, v in drops.items()) or "none")
        + f"; clipped: joint limit {clip['joint_limit']}, speed {clip['speed']}, workspace "
        f"box {clip['workspace_box']}",
    ]
    return "\n".join(lines)
