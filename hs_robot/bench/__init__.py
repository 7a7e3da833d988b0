"""Benchmarks: figures printed and written as JSON, never asserted by the clock."""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable, Sequence
from typing import Any


def median_of(values: Sequence[float | None]) -> float | None:
    """Median of the values that exist (None when there are none): runs may lack a figure."""
    vs = [v for v in values if v is not None]
    return float(statistics.median(vs)) if vs else None


def add_repeat_arguments(parser: argparse.ArgumentParser, repeats: int, max_repeats: int
                         ) -> None:
    """``--repeats`` and ``--shakes`` for the benchmarks that repeat handshakes."""
    parser.add_argument("--repeats", default=str(repeats),
                        help=f"runs per configuration, 1..{max_repeats} (default {repeats})")
    parser.add_argument("--shakes", default="3", help="shakes per handshake, 1..50 (default 3)")
    parser.set_defaults(max_repeats=max_repeats)


def run_repeated(args: argparse.Namespace, measure: Callable[..., dict[str, Any]],
                 table: Callable[[dict[str, Any]], str]) -> int:
    """Run a repeated-handshake benchmark from its arguments: progress on stderr, the table on
    stdout, the JSON to ``--json``."""
    from hs_robot.cli.common import int_arg, print_progress
    from hs_robot.handshake.run import write_json

    repeats = int_arg(args.repeats, "--repeats", 1, args.max_repeats)
    shakes = int_arg(args.shakes, "--shakes", 1, 50)
    data = measure(repeats=repeats, shakes=shakes, progress=print_progress)
    print(table(data))
    if args.json:
        write_json(args.json, data)
        print(f"json: {args.json}")
    return 0
