"""``hs-robot bench NAME``: benchmarks that print figures and write JSON.

Each benchmark is a module in :mod:`hs_robot.bench` with ``measure(...)`` and a table; this
module maps the flags onto ``measure``'s arguments (whose ranges the benchmark states), prints
the table and writes ``--json``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Mapping
from typing import Any

from hs_robot.bench import bus, controllers, handshake, sweep, twin
from hs_robot.bench import hil as hil_bench
from hs_robot.bench import teleop as teleop_bench
from hs_robot.cli.common import (
    EXIT_FAULT,
    EXIT_OK,
    SHAKES_HELP,
    flag_errors,
    float_arg,
    int_arg,
    print_progress,
    tell_outputs,
)
from hs_robot.realtime import DEFAULT_PRIORITY


def register(sub: Any) -> None:
    """Add ``hs-robot bench`` and one subcommand per benchmark to ``sub``."""
    p = sub.add_parser("bench", help="run a benchmark and print its figures")
    bsub = p.add_subparsers(dest="bench", metavar="BENCH")
    bsub.required = True
    for name, module, add, run in (
        ("controllers", controllers, _controllers_arguments, _run_controllers),
        ("handshake", handshake, _repeat_arguments(handshake), _run_repeated(handshake)),
        ("twin", twin, _repeat_arguments(twin), _run_repeated(twin)),
        ("bus", bus, _bus_arguments, _run_bus),
        ("sweep", sweep, _sweep_arguments, _run_sweep),
        ("teleop", teleop_bench, _teleop_arguments, _run_teleop),
        ("hil", hil_bench, _hil_arguments, _run_hil),
    ):
        bp = bsub.add_parser(name, help=(module.__doc__ or "").strip().splitlines()[0])
        bp.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
        add(bp)
        bp.set_defaults(func=run)


def _check_json(args: argparse.Namespace) -> None:
    """Refuse a ``--json`` that could not be written, before measuring anything."""
    from hs_robot.outputs import JSON_SUFFIXES, check_output_path

    if args.json is not None:
        with flag_errors():
            check_output_path(args.json, "bench", "json_path", JSON_SUFFIXES)


def _finish(args: argparse.Namespace, data: Mapping[str, Any], text: str) -> int:
    """Print the table; write the JSON where asked (a failed write: one line, exit 1)."""
    from hs_robot.outputs import OutputResults, write_json

    print(text)
    outputs = OutputResults()
    outputs.write("json_path", args.json, lambda p: write_json(p, data))
    return EXIT_OK if tell_outputs(outputs, {"json_path": args.json}) else EXIT_FAULT


# --- controllers ---------------------------------------------------------------------------------
def _controllers_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controllers", default="jt,ccd,fuzzy,dls",
                   help="comma-separated controller names (default: all four)")
    p.add_argument("--targets", default="500", help="static targets, {}..{} (default 500)"
                   .format(*controllers.STATIC_TARGETS_RANGE))
    p.add_argument("--repeats", default="3", help="timed tracking runs, {}..{} (default 3)"
                   .format(*controllers.REPEATS_RANGE))
    p.add_argument("--seed", default="0", help="seed of the static targets (default 0)")
    p.add_argument("--peers", action="store_true",
                   help="also run mink (the [peers] extra) on the same cases, interleaved, and "
                   "print our figures' ratios to its; skipped, saying so, without mink")


def _run_controllers(args: argparse.Namespace) -> int:
    _check_json(args)
    names = [n.strip() for n in str(args.controllers).split(",") if n.strip()]
    targets = int_arg(args.targets, "--targets")
    repeats = int_arg(args.repeats, "--repeats")
    seed = int_arg(args.seed, "--seed")
    with flag_errors():
        data = controllers.measure(
            names, static_targets=targets, repeats=repeats, seed=seed, peers=args.peers,
            progress=lambda line: print(line, file=sys.stderr, flush=True))
    return _finish(args, data, controllers.table(data))


# --- handshake, twin: repeated handshakes --------------------------------------------------------
def _repeat_arguments(module: Any) -> Callable[[argparse.ArgumentParser], None]:
    def add(p: argparse.ArgumentParser) -> None:
        lo, hi = module.REPEATS_RANGE
        p.add_argument("--repeats", default=str(module.REPEATS),
                       help=f"runs per configuration, {lo}..{hi} (default {module.REPEATS})")
        p.add_argument("--shakes", default="3",
                       help=f"shakes per handshake, {SHAKES_HELP} (default 3)")

    return add


def _run_repeated(module: Any) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        _check_json(args)
        repeats = int_arg(args.repeats, "--repeats")
        shakes = int_arg(args.shakes, "--shakes")
        with flag_errors():
            data = module.measure(module.BENCH_CONFIGS, repeats=repeats, shakes=shakes,
                                  progress=print_progress)
        return _finish(args, data, module.table(data))

    return run


# --- bus ------------------------------------------------------------------------------------------
def _bus_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="F", help="firmware config (default: two Koch v1.1 "
                   "arms on two 1 Mbit/s buses)")
    p.add_argument("--ports-file", metavar="PATH", help="JSON {bus: port}: measure what "
                   "answers there instead of an emulator started here")
    p.add_argument("--seconds", default="3", help="measuring time [s], {:g}..{:g} (default 3)"
                   .format(*bus.SECONDS_RANGE))
    p.add_argument("--latency-ms", default="1",
                   help="USB latency timer [ms] the emulator started here models and the "
                   "limit counts (default 1); with --ports-file the limit uses the "
                   "adapter's timer read from sysfs, else this value")
    p.add_argument("--sync-read", choices=tuple(bus.SYNC_READS), default="auto",
                   help="fast sync read where the firmware has it (auto), always, or never")
    p.add_argument("--emulator", choices=tuple(bus.EMULATOR_KINDS), default="processes",
                   help="without --ports-file: the emulator with one process per bus "
                   "(default) or on threads of this process")
    p.add_argument("--rt-priority", default="0", metavar="N",
                   help="SCHED_FIFO priority while measuring, 0..99 (default 0: normal "
                   f"scheduling, as a run; {DEFAULT_PRIORITY} is a good value; refused "
                   "without root, CAP_SYS_NICE or an rtprio limit, which the figures say)")


def _run_bus(args: argparse.Namespace) -> int:
    _check_json(args)
    seconds = float_arg(args.seconds, "--seconds")
    latency_ms = float_arg(args.latency_ms, "--latency-ms")
    rt_priority = int_arg(args.rt_priority, "--rt-priority")
    with flag_errors():
        data = bus.measure(config=args.config, ports_file=args.ports_file, seconds=seconds,
                           latency_ms=latency_ms, sync_read=args.sync_read,
                           emulator=args.emulator, rt_priority=rt_priority)
    return _finish(args, data, bus.format_report(data))


# --- sweep ----------------------------------------------------------------------------------------
def _sweep_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--handshakes", default="20", help="in-process handshakes, {}..{} (default 20)"
                   .format(*sweep.HANDSHAKES_RANGE))
    p.add_argument("--points", default="32", help="points of the scaling sweep, {}..{} "
                   "(default 32)".format(*sweep.POINTS_RANGE))
    p.add_argument("--map-points", default=str(sweep.MAP_TARGET_POINTS),
                   help="points of the feasibility map, {}..{} (default {})".format(
                       *sweep.MAP_POINTS_RANGE, sweep.MAP_TARGET_POINTS))
    p.add_argument("--workers", default="2", help="workers for scaling and map, {}..{} "
                   "(default 2)".format(*sweep.WORKERS_RANGE))
    p.add_argument("--profile", action="store_true", help="add cProfile's top functions")


def _run_sweep(args: argparse.Namespace) -> int:
    _check_json(args)
    handshakes = int_arg(args.handshakes, "--handshakes")
    points = int_arg(args.points, "--points")
    map_points = int_arg(args.map_points, "--map-points")
    workers = int_arg(args.workers, "--workers")
    with flag_errors():
        data = sweep.measure(handshakes=handshakes, points=points, map_points=map_points,
                             workers=workers, profile=args.profile, progress=print_progress)
    return _finish(args, data, sweep.table(data))


# --- teleop ---------------------------------------------------------------------------------------
def _teleop_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", default="10", help="length of each run [s], {:g}..{:g} "
                   "(default 10)".format(*teleop_bench.SECONDS_RANGE))
    p.add_argument("--rate", default="100", help="control and pose-stream rate [Hz], "
                   "{:g}..{:g} (default 100)".format(*teleop_bench.RATE_RANGE_HZ))
    p.add_argument("--motion", default=teleop_bench.DEFAULT_MOTION,
                   help=f"the emulated person's motion on the leader (default "
                   f"{teleop_bench.DEFAULT_MOTION})")
    p.add_argument("--latency-ms", default="1", help="emulated USB latency timer [ms] "
                   "(default 1)")


def _run_teleop(args: argparse.Namespace) -> int:
    seconds = float_arg(args.seconds, "--seconds")
    rate = float_arg(args.rate, "--rate")
    latency_ms = float_arg(args.latency_ms, "--latency-ms")
    with flag_errors():
        data = teleop_bench.measure(seconds=seconds, rate_hz=rate, motion=args.motion,
                                    latency_ms=latency_ms,
                                    progress=lambda line: print(line, file=sys.stderr,
                                                                flush=True))
    return _finish(args, data, teleop_bench.table(data))


# --- hil ------------------------------------------------------------------------------------------
def _hil_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backends", default=",".join(hil_bench.BACKENDS),
                   help="comma-separated: mock, mujoco (default both)")
    p.add_argument("--frequencies", default=",".join(f"{f:g}" for f in hil_bench.FREQUENCIES_HZ),
                   help="the synthetic people's shake frequencies [Hz], each in [0.5, 8] "
                   "(default 1.5,2,3,4,5)")
    p.add_argument("--rate", default=f"{hil_bench.RATE_HZ:g}", help="control rate [Hz], "
                   "20..1000 (default 100)")
    p.add_argument("--seed", default="0", help="the synthetic people's noise seed (default 0)")


def _run_hil(args: argparse.Namespace) -> int:
    from hs_robot.errors import ConfigError

    _check_json(args)
    backends = [b.strip() for b in str(args.backends).split(",") if b.strip()]
    freqs = []
    for f in str(args.frequencies).split(","):
        if f.strip():
            freqs.append(float_arg(f.strip(), "--frequencies"))
    if not freqs:
        raise ConfigError("--frequencies", "value", "give at least one frequency")
    rate = float_arg(args.rate, "--rate")
    seed = int_arg(args.seed, "--seed")
    with flag_errors():
        data = hil_bench.measure(backends=backends, frequencies=freqs, rate_hz=rate, seed=seed,
                                 progress=print_progress)
    return _finish(args, data, hil_bench.table(data))
