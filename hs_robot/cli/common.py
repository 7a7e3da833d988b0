"""Helpers shared by the subcommands: exit codes, value parsing, flag names, telling a run's end.

A run's end is its outputs, its fault, its safe stop and the signals it received.

The library checks every value where it is owned and names the *field* in its errors (e.g.
``rate_hz``, ``dominance.left``, ``report_path``); :data:`FIELD_FLAGS` is the one table that maps
fields to this command's flags, and :func:`flag_errors` applies it, so the user reads
``--rate: ...``. This module stays light (no numpy): ``hs-robot`` imports it before any
heavy library, so an early Ctrl-C is handled.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

from hs_robot import signals
from hs_robot.errors import ConfigError

if TYPE_CHECKING:
    from hs_robot.hal import SafeStopResult

T = TypeVar("T")

EXIT_OK = 0
EXIT_FAULT = 1
EXIT_USAGE = 2
#: Exit statuses after a signal when no run was under way (128 + the signal number).
EXIT_SIGNAL: dict[int, int] = {signal.SIGINT: 130, signal.SIGTERM: 143}

#: The shake count's range for help texts; HandshakeTiming checks it (SHAKES_RANGE), but
#: importing the handshake here would load SciPy for every ``--help``.
SHAKES_HELP = "1..50"

#: Library field (its name up to the first ".") -> the command-line flag that sets it.
FIELD_FLAGS: dict[str, str] = {
    "backend": "--backend",
    "controllers": "--controllers",
    "dominance": "--dominance",
    "scale": "--scale",
    "grip_n": "--grip",
    "jaw_obstacles": "--jaw-obstacle",
    "separation": "--separation",
    "shakes": "--shakes",
    "shake_hz": "--shake-hz",
    "rate_hz": "--rate",
    "video": "--video",
    "view": "--view",
    "config": "--config",
    "ports_file": "--ports-file",
    "rt_priority": "--rt-priority",
    "repeats": "--repeats",
    "static_targets": "--targets",
    "seed": "--seed",
    "seconds": "--seconds",
    "latency_ms": "--latency-ms",
    "twin_images": "--twin-images",
    "report_path": "--report",
    "record_path": "--record",
    "plot_path": "--plot",
    "json_path": "--json",
    "out_dir": "--out",
    "duration": "--duration",
    # teleop
    "source": "--source",
    "arm": "--arm",
    "controller": "--controller",
    "duration_s": "--duration",
    "hold_after_s": "--hold-after",
    "stop_after_s": "--stop-after",
    "max_gap_rad": "--max-gap",
    "min_duration_s": "--engage-time",
    "key_file": "--key",
    "leader_config": "--leader-config",
    "leader_ports_file": "--leader-ports-file",
    "baud": "--baud",
    # a person's handshake
    "sync_to": "--sync-to",
    "preferred_hz": "--shake-hz",
    "motion_scale": "--operator-scale",
    "backends": "--backends",
    "frequencies": "--frequencies",
}
#: What each output is called in the lines that say it was written (``report: out/r.json``).
OUTPUT_NAMES = {"report_path": "report", "record_path": "recording", "plot_path": "plot",
                "video": "video", "json_path": "json"}


@contextmanager
def flag_errors(only: Collection[str] | None = None) -> Iterator[None]:
    """Re-raise a ConfigError about a field set by a flag as one naming the flag.

    ``ConfigError("loop", "rate_hz", "must be in [1, 1000], got 5000")`` becomes
    ``--rate: value: must be in [1, 1000], got 5000``; ``dominance.left`` becomes
    ``--dominance: left: ...``. Errors about other fields (or files) pass unchanged. Wrap only
    the building of settings from flags, so a file's field is never mistaken for a flag, or
    name the fields to map in ``only`` (e.g. around a run that checks its outputs and the
    rate first).
    """
    try:
        yield
    except ConfigError as exc:
        root, _, detail = exc.field.partition(".")
        flag = FIELD_FLAGS.get(root)
        if flag is None or (only is not None and root not in only):
            raise
        raise ConfigError(flag, detail or "value", exc.problem) from None


def pair(text: str, option: str, convert: Callable[[str], T], what: str) -> tuple[T, T]:
    """``"A,B"`` -> (A, B); a single value serves both characters (left first, then right)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2 or not all(parts):
        raise ConfigError(option, "value", f"expects LEFT,RIGHT ({what}), got {text!r}")
    out = []
    for side, p in zip(("left", "right"), parts):
        try:
            out.append(convert(p))
        except ValueError:
            raise ConfigError(option, side, f"{p!r} is not {what}") from None
    return out[0], out[1]


def number(text: str) -> float:
    """A float (NaN and inf pass: the owner's range check reports them with the valid range)."""
    return float(text)


def float_arg(text: str, option: str) -> float:
    """A number option (its range is checked where the value is owned)."""
    try:
        return number(text)
    except ValueError:
        raise ConfigError(option, "value", f"{text!r} is not a number") from None


def int_arg(text: str, option: str) -> int:
    """An integer option (its range is checked where the value is owned)."""
    try:
        return int(text)
    except ValueError:
        raise ConfigError(option, "value", f"{text!r} is not an integer") from None


def add_rt_priority(group: Any) -> None:
    """``--rt-priority N`` (the Dynamixel backend's ``rt_priority``) on an argument group."""
    group.add_argument("--rt-priority", type=int, metavar="N",
                       help="SCHED_FIFO priority of the bus loop, 1..99 (default: normal "
                       "scheduling; needs root, CAP_SYS_NICE or an rtprio limit; 20 is a "
                       "good choice)")


def backend_options(args: argparse.Namespace, keys: Sequence[str]) -> dict[str, Any]:
    """The backend options set by flags, refusing a flag the chosen backend does not take.

    Args:
        args: the parsed command line.
        keys: the options' field names (each an attribute of ``args``).

    Raises:
        ConfigError: an empty path, or a flag the backend does not take
            (``--backend: mock: does not take --video``).
    """
    from hs_robot.hal import backend_names, backend_option_names

    for k in keys:
        if getattr(args, k, None) == "":  # an empty path is a mistake, never "not given"
            raise ConfigError(FIELD_FLAGS[k], "value", "is empty; give a file name")
    values: dict[str, Any] = {k: getattr(args, k) for k in keys if getattr(args, k, None)}
    if values and args.backend in backend_names():
        valid = backend_option_names(args.backend)
        extra = [FIELD_FLAGS[k] for k in values if k not in valid]
        if extra:
            raise ConfigError("--backend", args.backend, f"does not take {', '.join(extra)}")
    return values


def print_progress(i: int, n: int, line: str) -> None:
    """Progress of a multi-run command, one line per run on stderr: ``[3/10] ...``."""
    print(f"[{i}/{n}] {line}", file=sys.stderr, flush=True)


class _Outputs(Protocol):
    written: dict[str, Path]
    failed: dict[str, str]


def tell_outputs(outputs: _Outputs, requested: Mapping[str, str | None]) -> bool:
    """Say which outputs were written and which were not; True if all asked for were.

    Written files go to stdout (``report: PATH``); each one not written gets a line on stderr
    naming its flag.
    """
    ok = True
    for name, path in requested.items():
        if not path:
            continue
        flag = FIELD_FLAGS.get(name, name)
        if name in outputs.written:
            print(f"{OUTPUT_NAMES.get(name, name)}: {outputs.written[name]}")
        else:
            why = outputs.failed.get(name, "not written")
            print(f"hs-robot: error: {flag}: {path!r} not written: {why}", file=sys.stderr)
            ok = False
    return ok


def tell_fault(fault: str | None, safe_stop: SafeStopResult | None) -> bool:
    """Say how a run ended badly in one line on stderr; True if there was anything to say.

    The line names the fault and whether the arms are in their safe state: claimed only when
    the safe stop confirmed it, else naming what it could not confirm.
    """
    unsafe = safe_stop is not None and not safe_stop.confirmed
    if fault is None and not unsafe:
        return False
    what = fault or "the run completed, but the safe stop at its end failed"
    if not unsafe:
        print(f"hs-robot: fault: {what} (arms brought to their safe state)", file=sys.stderr)
    else:
        assert safe_stop is not None
        names = ", ".join(safe_stop.unconfirmed) or "unknown servos"
        print(f"hs-robot: fault: {what}; NOT confirmed in their safe state: {names} "
              "(check them, or cut their power, before going near the arms)", file=sys.stderr)
    return True


def exit_status(fault: bool, outputs_ok: bool = True) -> int:
    """The exit status at the end of a command that ran.

    A fault (a Ctrl-C or SIGTERM that stopped the run included) is 1; a Ctrl-C or SIGTERM that
    came after the run completed is 130 or 143; an output not written is 1; else 0.
    """
    if fault:
        return EXIT_FAULT
    got = signals.received()
    if got is not None:
        what = "interrupted (Ctrl-C)" if got == signal.SIGINT else "terminated (SIGTERM)"
        print(f"hs-robot: {what} after the run", file=sys.stderr)
        return EXIT_SIGNAL.get(got, EXIT_FAULT)
    return EXIT_OK if outputs_ok else EXIT_FAULT


def fmt(v: Any, spec: str = ".2f") -> str:
    """``v`` formatted with ``spec``, or ``-`` where the figure is None (not measured)."""
    return "-" if v is None else format(v, spec)


def finish_run(summary: str, result: Any, requested: Mapping[str, str | None]) -> int:
    """End a run command: print its summary, say which outputs were written and how it ended.

    ``result`` has ``outputs``, ``report["fault"]`` and ``safe_stop`` (a handshake, person or
    teleop run); ``requested`` maps output names to the paths asked for.

    Returns:
        The exit status (:func:`exit_status`).
    """
    print(summary)
    written = tell_outputs(result.outputs, requested)
    return exit_status(tell_fault(result.report["fault"], result.safe_stop), written)


__all__ = [
    "EXIT_FAULT",
    "EXIT_OK",
    "EXIT_SIGNAL",
    "EXIT_USAGE",
    "FIELD_FLAGS",
    "OUTPUT_NAMES",
    "SHAKES_HELP",
    "add_rt_priority",
    "backend_options",
    "exit_status",
    "finish_run",
    "flag_errors",
    "float_arg",
    "fmt",
    "int_arg",
    "number",
    "pair",
    "print_progress",
    "tell_fault",
    "tell_outputs",
]
