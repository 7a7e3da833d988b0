"""Output files: written atomically, JSON, and the machine description benchmarks carry."""

from __future__ import annotations

import json
from pathlib import Path
from typing import IO

import pytest

from hs_robot.outputs import atomic_write, machine_info, write_json, write_text


def test_json_is_written_and_folders_created(tmp_path: Path) -> None:
    """write_json creates the folder and writes indented JSON that reads back equal."""
    path = write_json(tmp_path / "a" / "b.json", {"x": [1, 2.5], "y": None})
    assert json.loads(path.read_text()) == {"x": [1, 2.5], "y": None}
    assert path.read_text().endswith("\n")


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    """A writer that fails half-way changes nothing: the old file is intact, no temp is left."""
    path = write_text(tmp_path / "report.json", "old\n")

    def half(fh: IO[bytes]) -> None:
        fh.write(b"new, half writ")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, half)
    assert path.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]


def test_the_file_gets_the_mode_a_plain_open_gives(tmp_path: Path) -> None:
    """The finished file is not left private like its temporary: same mode as open() gives."""
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    atomic = write_text(tmp_path / "atomic.txt", "x")
    assert atomic.stat().st_mode == plain.stat().st_mode


def test_machine_info_names_cpu_cores_and_versions() -> None:
    """Every benchmark's JSON says where it was measured, with the same keys."""
    m = machine_info()
    assert {"cpu", "cores", "python", "implementation", "numpy", "platform"} <= set(m)
    assert isinstance(m["cores"], int) and m["cores"] >= 1
    json.dumps(m)


def test_json_safe_replaces_every_non_finite_float_by_none() -> None:
    """NaN and infinities (Python's and numpy's) become None at any depth; other values stay."""
    import numpy as np

    from hs_robot.outputs import json_safe

    data = {"a": float("nan"), "b": [1, np.float32("inf"), (2.5, np.float64(-np.inf))],
            "c": True, "d": 7, "e": "x"}
    assert json_safe(data) == {"a": None, "b": [1, None, [2.5, None]], "c": True, "d": 7,
                               "e": "x"}
