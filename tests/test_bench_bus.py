"""The bus benchmark: its limit arithmetic and its JSON, against the in-process emulator.

Figures only: nothing here asserts how fast the loop ran.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from dxl_fixtures import relaxed_config

from hs_robot.bench.bus import BusLimit, bus_limit, cycle_bytes
from hs_robot.cli import main
from hs_robot.dynamixel.config import default_config_path
from hs_robot.realtime import DEFAULT_PRIORITY, current
from hs_robot.resources import firmware_config_dir


def test_cycle_bytes_follow_the_packet_sizes() -> None:
    """A cycle is a sync write (14 + 5N) plus a sync read instruction (14 + N) plus either N
    15-byte status packets or one 8 + 8N fast status packet."""
    assert cycle_bytes(6, fast=False) == (14 + 30) + (14 + 6) + 90
    assert cycle_bytes(6, fast=True) == (14 + 30) + (14 + 6) + (8 + 48)
    assert cycle_bytes(12, fast=False) - cycle_bytes(6, fast=False) == 6 * (5 + 1 + 15)


def test_limit_is_wire_time_plus_return_delays_plus_latency() -> None:
    """The limit of one 6-servo bus at 1 Mbit/s with a 1 ms latency timer is 154 bytes of
    10 bits plus 1 ms (394 Hz), less with return delays, far less at 16 ms latency."""
    lim = bus_limit(6, 1_000_000, False, 0.0, 1e-3)
    assert isinstance(lim, BusLimit)
    assert lim.cycle_s == pytest.approx(154e-5 + 1e-3)
    assert lim.hz == pytest.approx(1.0 / 2.54e-3)
    slow = bus_limit(6, 1_000_000, False, 6 * 500e-6, 1e-3)
    assert slow.cycle_s == pytest.approx(lim.cycle_s + 3e-3)
    assert bus_limit(6, 1_000_000, False, 0.0, 16e-3).hz < 60.0
    assert bus_limit(6, 4_000_000, True, 0.0, 1e-3).hz > bus_limit(6, 1_000_000, True, 0.0,
                                                                    1e-3).hz
    with pytest.raises(ValueError):
        bus_limit(0, 1_000_000, False, 0.0, 1e-3)


def _run(tmp_path: Path, *extra: str, config: Path | None = None) -> dict[str, Any]:
    """Run the bench on a config (default: the default one) relaxed for a busy machine: the
    figures are checked, not the rate, so the SDK's timeouts and the watchdog are generous."""
    out = tmp_path / "bus.json"
    relaxed = relaxed_config(config, tmp_path)
    assert main(["bench", "bus", "--seconds", "0.3", "--json", str(out), "--config",
                 str(relaxed), *extra]) == 0
    data: dict[str, Any] = json.loads(out.read_text())
    return data


def test_bench_reports_rate_limit_and_ratio_for_two_buses(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """With no ports file the bench starts the emulator itself (one process per bus), runs both
    arms on the default two buses, and reports loop_hz, limit_hz (the slowest bus's limit for
    that configuration) and their ratio, with per-bus detail (the emulator's reply lateness too),
    the bus processes' CPU time and no failed read. Asked for SCHED_FIFO it says whether it got
    it (and why not), and gives this thread its policy back."""
    before = current()
    r = _run(tmp_path, "--rt-priority", str(DEFAULT_PRIORITY))
    assert current() == before
    s = r["scheduling"]
    assert s["requested_priority"] == DEFAULT_PRIORITY
    if s["granted"]:
        assert s["policy"] == "SCHED_FIFO" and s["priority"] == DEFAULT_PRIORITY
    else:  # no permission here: the run went on under the normal policy, saying why
        assert s["policy"] != "SCHED_FIFO" and s["note"]
    assert r["emulator"] == "one process per bus"
    assert r["cpu_ms_per_cycle"]["emulator"] > 0.0
    # The host's CPU per cycle: the whole process here (the emulator runs in its own).
    assert 0.0 < r["host_cpu_ms_per_cycle"] == pytest.approx(r["cpu_ms_per_cycle"]["process"])
    assert r["arms"] == ["left", "right"]
    assert r["config"] == str(tmp_path / f"relaxed_{default_config_path().name}")
    loop, limit, ratio = r["loop_hz"], r["limit_hz"], r["ratio"]
    assert loop > 0 and ratio == pytest.approx(loop / limit)
    buses = r["buses"]
    assert set(buses) == {"left", "right"}
    for b in buses.values():
        expected = bus_limit(6, 1_000_000, b["fast_sync_read"], 0.0, 1e-3)
        assert b["servos"] == 6 and b["bytes_per_cycle"] == expected.bytes
        assert b["limit_hz"] == pytest.approx(expected.hz)
        assert b["read_failures"] == 0 and b["reads"] >= r["cycles"]
        assert b["emulator_reply_late_ms"] >= 0.0  # replies never leave before their time
    assert limit == pytest.approx(min(b["limit_hz"] for b in buses.values()))
    out = capsys.readouterr().out
    assert "limit" in out and "host CPU:" in out


def test_bench_on_one_shared_bus_counts_twelve_servos(tmp_path: Path) -> None:
    """On the shared-bus config both arms' twelve servos are on one bus, so the limit is that
    bus's 12-servo cycle; plain sync read and the in-process emulator can be chosen."""
    cfg = firmware_config_dir() / "koch_v1_1_shared_bus.toml"
    r = _run(tmp_path, "--sync-read", "plain", "--emulator", "threads", "--rt-priority", "0",
             config=cfg)
    assert r["emulator"] == "in-process"
    assert r["scheduling"]["requested_priority"] == 0 and not r["scheduling"]["granted"]
    assert r["cpu_ms_per_cycle"]["emulator"] > 0.0
    cpu = r["cpu_ms_per_cycle"]
    assert r["host_cpu_ms_per_cycle"] == pytest.approx(cpu["process"] - cpu["emulator"])
    buses = r["buses"]
    assert list(buses) == ["shared"]
    b = buses["shared"]
    assert b["servos"] == 12 and b["fast_sync_read"] is False
    assert r["limit_hz"] == pytest.approx(bus_limit(12, 1_000_000, False, 0.0, 1e-3).hz)
