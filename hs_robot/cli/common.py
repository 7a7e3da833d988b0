"""Argument helpers shared by the subcommands: value pairs, validated numbers, signals."""

from __future__ import annotations

import math
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import TypeVar

from hs_robot.bridge import Terminated
from hs_robot.errors import ConfigError

T = TypeVar("T")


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
            raise ConfigError(option, f"{side} value", f"{p!r} is not {what}") from None
    return out[0], out[1]


def number(text: str) -> float:
    """A float that must be finite (NaN and inf are refused with the valid range later)."""
    v = float(text)
    if math.isnan(v):
        return v  # range checks report NaN with the field's valid range
    return v


def int_arg(text: str, option: str, lo: int, hi: int) -> int:
    """An integer option in [lo, hi]; anything else is a ConfigError naming the option."""
    try:
        v = int(text)
    except ValueError:
        raise ConfigError(option, "value", f"must be an integer in [{lo}, {hi}], got {text!r}"
                          ) from None
    if not lo <= v <= hi:
        raise ConfigError(option, "value", f"must be in [{lo}, {hi}], got {v}")
    return v


def float_arg(text: str, option: str) -> float:
    """A number option (its range is checked where it is used)."""
    try:
        return number(text)
    except ValueError:
        raise ConfigError(option, "value", f"{text!r} is not a number") from None


def print_progress(i: int, n: int, line: str) -> None:
    """Progress of a multi-run command, one line per run on stderr: ``[3/10] ...``."""
    print(f"[{i}/{n}] {line}", file=sys.stderr, flush=True)


@contextmanager
def sigterm_unwinds() -> Iterator[None]:
    """Turn SIGTERM into an exception in the main thread so the run stops safely."""

    def handler(signum: int, frame: FrameType | None) -> None:
        raise Terminated()

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not in the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
