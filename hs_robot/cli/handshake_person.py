"""``hs-robot handshake --left|--right operator:...``: a person shakes hands with the robot.

The flags of a person's handshake (the operator's source and its teleoperation contract, the
partner's synchronisation) and the run: the settings are built and checked from the flags
before anything opens (``hs_robot.handshake.person.run``), the run prints a summary with the
``synchrony`` figures, and ends like every run that moves arms (outputs, fault, safe stop,
signals).
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from hs_robot.cli.common import (
    finish_run,
    flag_errors,
    float_arg,
    fmt,
)
from hs_robot.errors import ConfigError

if TYPE_CHECKING:
    from hs_robot.handshake.person.run import PersonSettings

PROCEDURAL = "procedural"


def add_person_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of a handshake with a person."""
    g = p.add_argument_group(
        "a person shakes hands (one of --left/--right operator:...)",
        "operator:leader (a leader arm), operator:pose (a UDP pose stream, e.g. hs-robot "
        "pose-send --pattern human-shake) or operator:synthetic[hz=3,amp_mm=40,chirp=0.3,"
        "noise_mm=1,delay_ms=0,seed=N,stall_at_s=T] (the synthetic person, in-process)")
    g.add_argument("--left", default=PROCEDURAL, metavar="SPEC",
                   help="procedural (default) or operator:leader|pose|synthetic[...]")
    g.add_argument("--right", default=PROCEDURAL, metavar="SPEC",
                   help="procedural (default) or operator:leader|pose|synthetic[...]")
    g.add_argument("--sync-to", default="hand", metavar="hand|person",
                   help="the partner shakes in phase with the hand it holds (default) or with "
                   "the person (also predicting over the operator's input latency)")
    g.add_argument("--predict-person", default="on", metavar="on|off",
                   help="predict the person's shake over the input latency on the operator's "
                   "side (hand-pose operators: a pose stream, the synthetic person): the "
                   "operator's arm shows the person as they are now, not as the delayed input "
                   "says (default on)")
    g.add_argument("--duration", metavar="S", help="stop after S seconds (default: when the "
                   "handshake is over)")
    g.add_argument("--listen", metavar="ADDR", help="operator:pose: listen on udp://HOST:PORT "
                   "(default udp://127.0.0.1:5555); any non-loopback address needs --key")
    g.add_argument("--key", metavar="FILE", help="operator:pose: the shared key file")
    g.add_argument("--leader-config", metavar="F", help="operator:leader: the leader's firmware "
                   "config (e.g. firmware_config/koch_v1_1_leader.toml)")
    g.add_argument("--leader-ports-file", metavar="P", help="operator:leader: JSON {bus: port} "
                   "(from hs-robot emulate)")
    g.add_argument("--hold-after", metavar="S", default="0.1", help="hold when no fresh "
                   "operator command came for S seconds (default 0.1)")
    g.add_argument("--stop-after", metavar="S", default="0.5", help="the operator is lost "
                   "after S seconds without a fresh command (default 0.5): the partner holds, "
                   "retreats slowly, and the run ends in the safe stop")
    g.add_argument("--max-gap", metavar="RAD", default="0.8", help="operator:leader: largest "
                   "joint gap engaged without --align [rad] (default 0.8)")
    g.add_argument("--engage-time", metavar="S", default="1.5", help="operator:leader: "
                   "shortest engage slew [s] (default 1.5)")
    g.add_argument("--align", action="store_true", help="operator:leader: engage even when a "
                   "joint is more than --max-gap apart")
    g.add_argument("--operator-scale", default="1", help="operator:pose/synthetic: arm metres "
                   "per operator metre (default 1)")


def person_side(args: argparse.Namespace) -> str | None:
    """Which side is the operator (None: both procedural).

    Raises:
        ConfigError: both sides operators, or a side that is neither.
    """
    from hs_robot.handshake.person.operator import is_operator

    sides = []
    for side in ("left", "right"):
        value = str(getattr(args, side, PROCEDURAL))
        if is_operator(value):
            sides.append(side)
        elif value.strip() != PROCEDURAL:
            raise ConfigError(f"--{side}", "value", f"must be procedural or operator:leader, "
                              f"operator:pose, operator:synthetic[...]; got {value!r}")
    if len(sides) == 2:
        raise ConfigError("--left/--right", "value", "one side may be an operator, the other "
                          "is the responsive partner; both were given")
    return sides[0] if sides else None


def person_settings(args: argparse.Namespace) -> PersonSettings:
    """A person's handshake from the flags; every value checked, nothing opened."""
    from dataclasses import replace

    from hs_robot.cli.handshake import settings_from_args
    from hs_robot.handshake.person.partner import PartnerConfig
    from hs_robot.handshake.person.prediction import PredictionConfig, parse_predict
    from hs_robot.handshake.person.run import PersonSettings
    from hs_robot.teleop.engage import EngageConfig
    from hs_robot.teleop.watchdog import WatchdogConfig

    side = person_side(args)
    assert side is not None
    scene = settings_from_args(args, controllers_default="dls,dls", rate_default="100")
    duration = None if args.duration is None else float_arg(args.duration, "--duration")
    hold = float_arg(args.hold_after, "--hold-after")
    stop = float_arg(args.stop_after, "--stop-after")
    gap = float_arg(args.max_gap, "--max-gap")
    engage_time = float_arg(args.engage_time, "--engage-time")
    motion_scale = float_arg(args.operator_scale, "--operator-scale")
    predict = parse_predict(str(args.predict_person))
    with flag_errors():
        partner = replace(PartnerConfig(), sync_to=args.sync_to, preferred_hz=scene.shake_hz)
        return PersonSettings(
            scene=scene, operator_side=side, operator=getattr(args, side),
            listen=args.listen, key_file=args.key, leader_config=args.leader_config,
            leader_ports_file=args.leader_ports_file,
            engage=EngageConfig(min_duration_s=engage_time, max_gap_rad=gap),
            watchdog=WatchdogConfig(hold_after_s=hold, stop_after_s=stop),
            align=args.align, motion_scale=motion_scale, partner=partner,
            prediction=replace(PredictionConfig(), enabled=predict), duration_s=duration)




def run_person(args: argparse.Namespace) -> int:
    """``hs-robot handshake`` with a person on one side."""
    from hs_robot.cli.handshake import RUN_FIELDS  # the same command's flags
    from hs_robot.handshake.person.run import run_person_handshake

    settings = person_settings(args)
    with flag_errors(only=RUN_FIELDS):
        result = run_person_handshake(settings, report_path=args.report,
                                      record_path=args.record, plot_path=args.plot)
    return finish_run(person_summary(result.report), result, {
        "report_path": args.report, "record_path": args.record, "plot_path": args.plot,
        "video": args.video})



def _prediction_line(p: dict[str, Any]) -> str:
    if not p.get("active"):
        return f"off ({p.get('why_inactive') or 'off'})"
    return (f"on, horizon {fmt((p.get('horizon_s_median') or 0) * 1e3, '.0f')} ms at full "
            f"weight for {fmt(p.get('full_weight_s'))} s, peak offset "
            f"{fmt((p.get('peak_abs_offset_m') or 0) * 1e3, '.1f')} mm")


def person_summary(r: dict[str, Any]) -> str:
    """A short human summary of a person's handshake."""
    s = r["synchrony"]
    op = r["operator"]
    pa = r["partner"]
    sep = s["separation_mm"]
    sp = pa["speeds"]
    lines = [
        f"handshake with a person ({op['source']} on {op['side']}) on {r['backend']}: outcome "
        f"{r['outcome']}" + (f" ({r['fault']})" if r.get("fault") else ""),
        f"  partner: dominance {pa['dominance']:.2f} (pull {pa['pull']:.2f}), sync to "
        f"{pa['sync_to']}, reaction {fmt(s['reaction_ms'], '.0f')} ms, contact at "
        + ", ".join(f"{v * 1e3:.1f}" for v in r["contact_point_m"]) + " mm, released by "
        f"{pa['release_cause'] or '-'}",
        "  prediction over the input latency: " + _prediction_line(op.get("prediction") or {}),
        f"  synchrony (vs the {s['reference']}): lock {fmt(s['lock_cycles'])} cycles "
        f"({fmt(s['lock_s'])} s), phase RMS {fmt(s['phase_rms_deg'], '.1f')} deg, PLV "
        f"{fmt(s['plv'], '.3f')}, |df| {fmt(s['freq_error_hz'], '.3f')} Hz, person "
        f"{fmt(s['person_hz'])} Hz / partner {fmt(s['partner_hz'])} Hz",
        f"  hands: separation mean {fmt(sep['mean'], '.1f')} / max {fmt(sep['max'], '.1f')} mm;"
        f" partner joints peak {fmt(sp['max_fraction_of_no_load'] * 100, '.0f')} % of no-load "
        f"(target <= 50 %); handshake {fmt(s['duration_s'])} s",
        f"  {r['frames']} frames at {r['rate_hz']:g} Hz; limit violations "
        f"{r['limit_violations']}; operator held {op['held_frames']} frames"
        + ("" if op["lost"] is None else f"; operator lost at {op['lost']['t_s']:.2f} s"),
    ]
    grip = r.get("grip") or {}
    arms = grip.get("arms") or {}
    if arms:
        cells = [f"{name} {fmt((g.get('force_n') or {}).get('median'))} (target "
                 f"{fmt(g.get('force_target_n'))})" for name, g in arms.items()]
        extra = ""
        if grip.get("contact_fraction") is not None:
            extra = (f"; contact {fmt(grip['contact_fraction'])} of the shake, slip "
                     f"{fmt(grip.get('slip_mm'))} mm")
        lines.append("  grip force [N]: " + ", ".join(cells) + extra)
    for name, phases in r["phases"].items():
        lines.append(f"  {name:>5}: " + " → ".join(f"{p['state']}@{p['t_start_s']:.2f}s"
                                                    for p in phases))
    return "\n".join(lines)


__all__ = ["add_person_arguments", "person_settings", "person_side", "person_summary",
           "run_person"]
