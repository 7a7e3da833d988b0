"""The teleoperation benchmark's arithmetic and table.

Figures only: nothing here asserts how fast anything ran.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hs_robot.bench import teleop as bench
from hs_robot.cli import main
from hs_robot.errors import ConfigError

DT = 0.01


def _figures(**over: Any) -> dict[str, Any]:
    lat = {"p50": 1.0, "p95": 2.0, "p99": 3.0, "max": 4.0, "count": 100}
    leader = {"outcome": "completed", "fault": None, "motion": "shake[hz=3]",
              "rate_hz": {"asked": 100.0, "achieved": 99.0}, "missed_deadlines": 0,
              "input_to_command_ms": lat, "motion_latency_ms": 20.0,
              "motion_latency_windows_ms": {"p50": 20.0, "p95": 25.0, "count": 9}}
    pose = {"input_to_command_ms": lat, "sender": {"sent": 100, "late": 0}, "accepted": 100,
            "superseded": 0, "dropped_total": 0, "hold_delay_ms": 104.0,
            "stop_after_last_ms": 503.0}
    d = {"rate_hz": 100.0, "seconds": 10.0, "wall_time_s": 50.0, "targets": bench.TARGETS,
         "leader": leader, "leader_unlimited_acceleration": leader, "pose": pose,
         "pose_no_wait": pose,
         "machine": {"cpu": "cpu", "cores": 2, "implementation": "CPython", "python": "3"}}
    d.update(over)
    return d


def test_the_table_shows_every_figure_against_its_target() -> None:
    """Each target of the issue appears with a tick when met and a cross when missed."""
    text = bench.table(_figures())
    for needle in ("≥ 95 Hz ✓", "p95 ≤ 5 ✓", "p95 ≤ 30 ✓", "p99 ≤ 5 ✓", "0 dropped ✓",
                   "(110) ✓"):
        assert needle in text, needle
    slow = _figures()
    slow["pose"] = dict(slow["pose"], hold_delay_ms=130.0, dropped_total=2)
    text = bench.table(slow)
    assert "(110) ✗" in text and "0 dropped ✗" in text


def test_the_no_wait_pose_row_is_a_figure_not_a_latency_target() -> None:
    """Only the default pose stream is judged against the latency target; the no-wait row,
    which waits up to a frame by design, shows its figures and its drops only."""
    late = dict(_figures()["pose"], input_to_command_ms={"p50": 6.0, "p95": 9.0, "p99": 9.9,
                                                         "max": 10.0, "count": 100})
    rows = [r for r in bench.table(_figures(pose_no_wait=late)).splitlines() if "no wait" in r]
    assert len(rows) == 1 and "p99 ≤" not in rows[0] and "0 dropped ✓" in rows[0]


def test_windowed_motion_latency_finds_an_exact_delay() -> None:
    """Over 1 s windows of following frames, a follower that is an exact 30 ms copy of the
    leader gives 30 ms in every window; frames not following are left out."""
    t = np.arange(400) * DT
    lead = np.stack([0.2 * np.sin(2 * np.pi * 3 * t), 0.1 * np.cos(2 * np.pi * 3 * t)], axis=1)
    follow = np.vstack([np.repeat(lead[:1], 3, axis=0), lead[:-3]])
    states = np.array(["following"] * 400, dtype=object)
    states[:50] = "engaging"
    rec = {"operator/state": states, "operator/q_rad": lead, "left/q_meas": follow}
    got = bench._windowed_motion_latency(rec, DT)
    assert len(got) == 6 and all(abs(v - 30.0) < 0.1 for v in got)


@pytest.mark.parametrize(("args", "flag"), [
    (["--seconds", "1"], "--seconds"), (["--rate", "5000"], "--rate"),
    (["--motion", "spiral"], "--motion"), (["--latency-ms", "99"], "--latency-ms"),
])
def test_bad_arguments_fail_before_anything_starts(args: list[str], flag: str,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """Out-of-range arguments are one line naming the flag, exit 2, before any emulator."""
    assert main(["bench", "teleop", *args]) == 2
    assert flag in capsys.readouterr().err
    with pytest.raises(ConfigError):
        bench.measure(seconds=0.5)
