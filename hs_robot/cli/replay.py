"""``hs-robot replay``: play a recording's joint commands back through the safe HAL path.

The replay itself is :mod:`hs_robot.replay`; this module is its command line.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from hs_robot.cli.common import (
    add_rt_priority,
    backend_options,
    exit_status,
    flag_errors,
    float_arg,
    tell_fault,
    tell_outputs,
)

if TYPE_CHECKING:
    from hs_robot.replay import ReplayOptions, ReplayResult

#: Flags that set backend options (their field names).
BACKEND_FLAGS = ("video", "config", "ports_file", "rt_priority")


def register(sub: Any) -> None:
    """Add ``replay`` to the ``hs-robot`` subparsers ``sub``."""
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
    add_rt_priority(g)
    p.set_defaults(func=run)


def options_from_args(args: argparse.Namespace) -> ReplayOptions:
    """The replay's options (backend name and options checked before the file is read)."""
    from hs_robot.hal import make_options
    from hs_robot.replay import ReplayOptions

    rate = None if args.rate is None else float_arg(args.rate, "--rate")
    options = backend_options(args, BACKEND_FLAGS)
    with flag_errors():
        make_options(args.backend, **options)
        return ReplayOptions(rate_hz=rate, realtime=args.realtime, backend_options=options)


def run(args: argparse.Namespace) -> int:
    """Run ``hs-robot replay``: replay the file, print the summary and the outputs written.

    Returns:
        The exit status: 0, or the fault's or a failed output's status.
    """
    from hs_robot.recording import load_recording
    from hs_robot.replay import replay_recording

    options = options_from_args(args)
    rec = load_recording(args.file)
    with flag_errors(only=("rate_hz",)):  # the backend's check of the rate, before connecting
        result = replay_recording(rec, args.backend, options, source=args.file)
    print(summary(result, args.file))
    written = tell_outputs(result.outputs, {"video": args.video})
    return exit_status(tell_fault(result.fault, result.safe_stop), written)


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
