"""Benchmarks: figures printed and written as JSON, never asserted by the clock."""

from __future__ import annotations

import statistics
from collections.abc import Sequence


def median_of(values: Sequence[float | None]) -> float | None:
    """Median of the values that exist (None when there are none): runs may lack a figure."""
    vs = [v for v in values if v is not None]
    return float(statistics.median(vs)) if vs else None
