"""``hs-robot handshake``: run one handshake and print a summary."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from hs_robot.cli.common import (
    SHAKES_HELP,
    add_rt_priority,
    backend_options,
    finish_run,
    flag_errors,
    float_arg,
    fmt,
    int_arg,
    number,
    pair,
)
from hs_robot.loop.runner import RATE_RANGE_HZ

if TYPE_CHECKING:
    from hs_robot.handshake.run import HandshakeSettings

#: Flags that set backend options (their field names).
BACKEND_FLAGS = ("video", "view", "config", "ports_file", "rt_priority")


def register(sub: Any) -> None:
    """Add ``hs-robot handshake`` and its flags to ``sub``."""
    p = sub.add_parser(
        "handshake",
        help="run one handshake between two arms (or with a person: --left/--right operator:...)",
        description="Run one dominance-weighted handshake. Pairs are LEFT,RIGHT; left invites. "
        "With --left or --right operator:leader|operator:pose|operator:synthetic[...] a person "
        "drives that arm and the other is a responsive partner that reads the approach, reacts "
        "with human timing, phase-locks to the person's shake and lets go when they do.",
    )
    p.add_argument("--backend", default="mock", help="mock (default), mujoco or dynamixel")
    p.add_argument("--controllers", default=None,
                   help="e.g. jt,jt (default) | ccd,fuzzy | dls,dls (default with a person)")
    p.add_argument("--dominance", default="0.5,0.5", help="each in [0, 1]")
    p.add_argument("--scale", default="1,1", help="each > 0")
    p.add_argument("--grip", default="2.5,2.5",
                   help="how hard each hand squeezes [N], each in [0.5, 5] (human handshakes "
                   "average 2.5)")
    p.add_argument("--separation", default="0.40", help="distance between the bases [m]")
    p.add_argument("--refuse", action="store_true", help="the right arm refuses")
    p.add_argument("--shakes", default="3",
                   help=f"number of shakes, {SHAKES_HELP}")
    p.add_argument("--shake-hz", default="2.0", help="shake frequency [Hz]")
    p.add_argument("--rate", default=None,
                   help="control rate [Hz], {:g}..{:g} (default 60; 100 with a person)"
                   .format(*RATE_RANGE_HZ))
    p.add_argument("--realtime", action="store_true", help="pace the loop on the wall clock")
    p.add_argument("--controller-config", metavar="F[,F2]",
                   help="controller parameters from a file (as hs-robot tune writes), for the "
                   "arms using its controller; or LEFT,RIGHT files")
    p.add_argument("--report", metavar="FILE.json", help="write the report")
    p.add_argument("--record", metavar="FILE.npz", help="write the recording")
    p.add_argument("--plot", metavar="FILE.png", help="write the error and phase plot")
    g = p.add_argument_group("mujoco backend")
    g.add_argument("--video", metavar="FILE.mp4", help="render a video (.mp4 or .gif)")
    g.add_argument("--view", action="store_true", help="open the live viewer if a display exists")
    g = p.add_argument_group("dynamixel backend")
    g.add_argument("--config", metavar="FILE", help="firmware_config servo configuration")
    g.add_argument("--ports-file", metavar="PATH", help="JSON {bus: port} (from hs-robot emulate)")
    add_rt_priority(g)
    from hs_robot.cli.handshake_person import add_person_arguments

    add_person_arguments(p)
    p.set_defaults(func=run)


def settings_from_args(args: argparse.Namespace, *, controllers_default: str = "jt,jt",
                       rate_default: str = "60") -> HandshakeSettings:
    """The run's settings; every value is checked here, before anything is built."""
    from hs_robot.handshake.run import HandshakeSettings

    options = backend_options(args, BACKEND_FLAGS)
    controllers = pair(args.controllers or controllers_default, "--controllers", str,
                       "controller names")
    dominance = pair(args.dominance, "--dominance", number, "a number in [0, 1]")
    scale = pair(args.scale, "--scale", number, "a number > 0")
    grip = pair(args.grip, "--grip", number, "a force [N] in [0.5, 5]")
    separation = float_arg(args.separation, "--separation")
    shakes = int_arg(args.shakes, "--shakes")
    shake_hz = float_arg(args.shake_hz, "--shake-hz")
    rate = float_arg(args.rate or rate_default, "--rate")
    params: tuple[dict[str, Any], dict[str, Any]] = ({}, {})
    if getattr(args, "controller_config", None):
        from hs_robot.tuning import load_controller_config, params_for_pair

        files = args.controller_config.split(",")
        params = params_for_pair(controllers, [load_controller_config(f) for f in files])
    with flag_errors():
        return HandshakeSettings(
            backend=args.backend,
            controllers=controllers,
            dominance=dominance,
            scale=scale,
            grip_n=grip,
            separation=separation,
            refuse=args.refuse,
            shakes=shakes,
            shake_hz=shake_hz,
            rate_hz=rate,
            realtime=args.realtime,
            backend_options=options,
            controller_params=params,
        )


#: Errors the run raises before anything moves that are about a flag's value: the output paths
#: and the backend's check of the control rate.
RUN_FIELDS = ("report_path", "record_path", "plot_path", "rate_hz")


def run(args: argparse.Namespace) -> int:
    """Run ``hs-robot handshake`` (with a person when a side is an operator); the exit status."""
    from hs_robot.cli.handshake_person import person_side, run_person
    from hs_robot.handshake.run import run_handshake

    if person_side(args) is not None:
        return run_person(args)
    settings = settings_from_args(args)
    with flag_errors(only=RUN_FIELDS):
        result = run_handshake(settings, report_path=args.report, record_path=args.record,
                               plot_path=args.plot)
    return finish_run(summary_table(result.report), result, {
        "report_path": args.report, "record_path": args.record, "plot_path": args.plot,
        "video": args.video})



def summary_table(r: dict[str, Any]) -> str:
    """A short human summary: outcome, geometry, Table-3-style errors, phase timings."""
    lines = [
        f"handshake on {r['backend']}: {'/'.join(r['controllers'])}, outcome {r['outcome']}"
        + (f" ({r['fault']})" if r.get("fault") else ""),
        "  contact point [mm]: "
        + ", ".join(f"{v * 1e3:.1f}" for v in r["contact_point_m"])
        + f"   elbow distance {fmt(r['elbow_distance_mm'], '.1f')} mm"
        + f" (measured {fmt(r['elbow_distance_measured_mm'], '.1f')} mm)"
        + f"   shake {fmt(r['shake_distance_mm'], '.1f')} mm"
        + f" (measured {fmt(r['shake_distance_measured_mm'], '.1f')} mm)",
        "  side view, measured (planned): shake/elbow "
        + f"{fmt(r['shake_ratio'], '.3f')} ({fmt(r['design_shake_ratio'], '.3f')})  "
        + "  ".join(f"{k} {fmt(v, '.1f')} ({fmt((r['design_angles_deg'] or {}).get(k), '.1f')})"
                    for k, v in r["angles_deg"].items()) + " [deg]",
        "  shake error [mm]     mean    std    max",
    ]
    for key, label in (("complete", "complete"), ("hand1", "hand 1 (left)"),
                       ("hand2", "hand 2 (right)")):
        e = r["shake_errors_mm"][key]
        row = " ".join(f"{fmt(e[k]):>6}" for k in ("mean", "std", "max"))
        lines.append(f"    {label:<16} {row}")
    cs = r["controller_step_us"]
    lines.append(
        f"  cost [µs]: left step {fmt(cs['left']['median'], '.0f')}, right step "
        f"{fmt(cs['right']['median'], '.0f')}, frame {fmt(r['frame_us']['median'], '.0f')} "
        f"(p99 {fmt(r['frame_us']['p99'], '.0f')}); limit violations {r['limit_violations']}; "
        f"{r['frames']} frames at {r['rate_hz']:g} Hz"
    )
    grip = r.get("grip") or {}
    arms = grip.get("arms") or {}
    if arms:
        cells = []
        for name, g in arms.items():
            f = (g.get("force_n") or {}).get("median")
            cells.append(f"{name} {fmt(f)} (target {fmt(g.get('force_target_n'))})")
        extra = ""
        if grip.get("contact_fraction") is not None:
            extra = (f"; contact {fmt(grip['contact_fraction'])} of the shake, slip "
                     f"{fmt(grip.get('slip_mm'))} mm")
        lines.append("  grip force [N]: " + ", ".join(cells) + extra)
    for name, phases in r["phases"].items():
        lines.append(f"  {name:>5}: " + " → ".join(f"{p['state']}@{p['t_start_s']:.2f}s"
                                                    for p in phases))
    return "\n".join(lines)
