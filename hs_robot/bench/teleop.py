"""Teleoperation benchmark: rate and latency of the leader path, the pose stream and the watchdog.

Three measurements, each a real run of ``hs_robot.teleop.run`` through the one frame runner on
the wall clock (figures, not tests):

- **leader -> follower**: a Koch leader and a Koch follower, each on an emulated 1 Mbit/s bus with
  a 1 ms latency timer (one emulator process per bus, the real dynamixel-sdk), at ``rate_hz``; an
  emulated person moves the leader (``motion``, default a 3 Hz shake). Figures: the achieved rate,
  input-to-command latency (leader read start -> follower goal written) p50/p95/p99, and the
  motion latency (cross-correlation of the leader's and the follower's measured joints), over
  the whole following stretch and over 1 s windows (p50/p95 of those); once with the shipped
  follower config and once with its servos' profile acceleration unlimited (``profile_
  acceleration = 0``), which separates the servos' profile from the loop's share.
- **pose stream**: ``hs-robot pose-send`` in its own process streams a pattern at ``rate_hz`` to
  a listener on 127.0.0.1 (mock follower): input-to-command latency (send time -> goal written)
  p50/p95/p99, datagrams sent, accepted, dropped (by reason) and superseded (two in one frame),
  with frames waiting for input that has not arrived yet (the default) and without.
- **watchdog**: when that sender stops, the time from its last datagram to the follower's hold
  (target: within 100 ms + one frame) and to the safe stop.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hs_robot.config import check_float
from hs_robot.errors import ConfigError
from hs_robot.outputs import machine_info

SOURCE = "bench teleop"
#: Ranges of :func:`measure`'s arguments.
SECONDS_RANGE = (3.0, 600.0)
RATE_RANGE_HZ = (10.0, 500.0)
LATENCY_MS_RANGE = (0.0, 32.0)
#: The scripted leader motion (a 3 Hz shake: at 3 Hz each millisecond is about 1 degree of
#: phase) and the pose pattern.
DEFAULT_MOTION = "shake[hz=3]"
POSE_PATTERN = "circle"
#: Windows of the windowed motion latency [s], overlapping by half.
WINDOW_S = 1.0
#: Targets of issue 10 (figures, not tests).
TARGETS = {"leader_rate_hz": 95.0, "leader_input_to_command_p95_ms": 5.0,
           "motion_latency_p95_ms": 30.0, "pose_input_to_command_p99_ms": 5.0,
           "pose_dropped": 0, "hold_after_ms": 100.0}


def _windowed_motion_latency(rec: Mapping[str, Any], dt: float) -> list[float]:
    """Motion latency [ms] over 1 s windows (half-overlapping) of following frames."""
    from hs_robot.teleop.latency import motion_latency_ms

    following = np.asarray(rec["operator/state"]) == "following"
    lead, follow = np.asarray(rec["operator/q_rad"]), np.asarray(rec["left/q_meas"])
    n = round(WINDOW_S / dt)
    out: list[float] = []
    k = 0
    while k + n <= len(following):
        if following[k:k + n].all():
            try:
                v = motion_latency_ms(np.arange(n) * dt, lead[k:k + n], follow[k:k + n],
                                      max_lag_s=0.1)
            except ConfigError:
                v = None
            if v is not None:
                out.append(v)
        k += n // 2
    return out


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


_PROFILE_ACCELERATION = re.compile(r"^(profile_acceleration\s*=\s*)\d+", re.MULTILINE)


def measure_leader(*, seconds: float, rate_hz: float, motion: str, latency_ms: float,
                   unlimited_acceleration: bool = False,
                   progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Leader and follower on emulated buses (one process per bus); see the module docstring.

    ``unlimited_acceleration``: the follower config with ``profile_acceleration = 0`` (no
    acceleration limit in the servos' profile), to separate the servos' profile from the loop.
    """
    from hs_robot.resources import firmware_config_dir

    leader_cfg = firmware_config_dir() / "koch_v1_1_leader.toml"
    follower_cfg = firmware_config_dir() / "koch_v1_1_two_buses.toml"
    with tempfile.TemporaryDirectory() as tmp:
        if unlimited_acceleration:
            text, n = _PROFILE_ACCELERATION.subn(r"\g<1>0", follower_cfg.read_text())
            if n == 0:
                raise ConfigError(str(follower_cfg), "profile_acceleration", "not set")
            follower_cfg = Path(tmp) / "follower_unlimited_acceleration.toml"
            follower_cfg.write_text(text)
        return _leader_run(Path(tmp), leader_cfg, follower_cfg, seconds=seconds,
                           rate_hz=rate_hz, motion=motion, latency_ms=latency_ms,
                           unlimited_acceleration=unlimited_acceleration, progress=progress)


def _leader_run(tmp: Path, leader_cfg: Path, follower_cfg: Path, *, seconds: float,
                rate_hz: float, motion: str, latency_ms: float, unlimited_acceleration: bool,
                progress: Callable[[str], None] | None) -> dict[str, Any]:
    from hs_robot.dynamixel.emulator import EmulatorProcesses
    from hs_robot.teleop.run import TeleopSettings, run_teleop

    with EmulatorProcesses(leader_cfg, latency_ms=latency_ms, motion=motion) as leader, \
            EmulatorProcesses(follower_cfg, latency_ms=latency_ms) as follower:
        leader_ports = leader.write_ports_file(tmp / "leader.json")
        follower_ports = follower.write_ports_file(tmp / "follower.json")
        if progress is not None:
            progress(f"leader -> follower: {seconds:g} s at {rate_hz:g} Hz, motion {motion}"
                     + (", follower without profile acceleration limit"
                        if unlimited_acceleration else ""))
        settings = TeleopSettings(
            source="leader", leader_config=str(leader_cfg), leader_ports_file=str(leader_ports),
            backend="dynamixel", rate_hz=rate_hz, duration_s=seconds,
            backend_options={"config": str(follower_cfg), "ports_file": str(follower_ports)})
        run = run_teleop(settings)
    r = run.report
    rec = run.recording
    assert rec is not None
    windows = _windowed_motion_latency(rec, 1.0 / rate_hz)
    lat = r["latency_ms"]["input_to_command"]
    return {
        "outcome": r["outcome"], "fault": r["fault"], "motion": motion,
        "rate_hz": r["rate_hz"], "missed_deadlines": r["missed_deadlines"],
        "frames": r["frames"], "engaged_s": r["engaged_s"],
        "input_to_command_ms": {k: lat[k] for k in ("p50", "p95", "p99", "max", "count")},
        "motion_latency_ms": r["motion_latency_ms"],
        "motion_latency_windows_ms": {"p50": _pct(windows, 50), "p95": _pct(windows, 95),
                                      "count": len(windows)},
        "hand_error_mm": r["hand_error_mm"], "joint_error_rad": r["joint_error_rad"],
        "latency_timer_ms": latency_ms, "unlimited_acceleration": unlimited_acceleration,
    }


def _sender_line(text: str) -> dict[str, int]:
    m = re.search(r"(\d+) sent .* (\d+) dropped \(--drop\), (\d+) withheld \(--stall-at\), "
                  r"(\d+) late", text)
    if m is None:
        return {"sent": -1, "late": -1}
    return {"sent": int(m.group(1)), "late": int(m.group(4))}


def measure_pose(*, seconds: float, rate_hz: float, synchronise: bool = True,
                 progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Measure a pose stream from ``hs-robot pose-send`` to a listener driving the mock.

    The sender is its own process and sends to 127.0.0.1; the run ends when the stream stops
    (the watchdog's safe stop).

    Args:
        seconds: how long the sender streams [s].
        rate_hz: the sender's datagram rate and the run's frame rate [Hz].
        synchronise: frames wait for input that has not arrived yet (the default of
            ``hs-robot teleop``); False: each frame takes what has arrived.
        progress: called with one line of text before the run, or None.
    """
    from hs_robot.teleop.listener import PoseListener
    from hs_robot.teleop.run import INPUT_WAIT_FRACTION, TeleopSettings, run_teleop

    wait = INPUT_WAIT_FRACTION if synchronise else 0.0
    listener = PoseListener("udp://127.0.0.1:0")
    address = f"udp://127.0.0.1:{listener.address.port}"
    if progress is not None:
        progress(f"pose stream: {seconds:g} s at {rate_hz:g} Hz to {address}, "
                 + ("frames wait for late input" if synchronise else "frames do not wait"))
    sender = subprocess.Popen(
        [sys.executable, "-m", "hs_robot.cli", "pose-send", "--to", address, "--pattern",
         POSE_PATTERN, "--rate", f"{rate_hz:g}", "--duration", f"{seconds:g}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        settings = TeleopSettings(source="pose", backend="mock", rate_hz=rate_hz,
                                  input_wait=wait, duration_s=seconds + 60.0)
        run = run_teleop(settings, operator=listener)
    finally:
        try:
            out, err = sender.communicate(timeout=seconds + 30.0)
        except subprocess.TimeoutExpired:
            sender.kill()
            out, err = sender.communicate()
    r = run.report
    lat = r["latency_ms"]["input_to_command"]
    stats = r["source_stats"]
    stale = r["stale_events"]
    return {
        "outcome": r["outcome"], "fault": r["fault"], "synchronised": synchronise,
        "rate_hz": r["rate_hz"], "missed_deadlines": r["missed_deadlines"],
        "input_to_command_ms": {k: lat[k] for k in ("p50", "p95", "p99", "max", "count")},
        "sender": _sender_line(out + err),
        "accepted": stats.get("accepted"), "superseded": stats.get("superseded"),
        "dropped": {k: v for k, v in r["dropped_packets"].items()},
        "dropped_total": sum(r["dropped_packets"].values()),
        "hold_delay_ms": stale["hold_delay_ms"][0] if stale["hold_delay_ms"] else None,
        "stop_after_last_ms": stale["max_gap_ms"],
        "hold_after_ms": stale["hold_after_ms"], "stop_after_ms": stale["stop_after_ms"],
    }


def measure(*, seconds: float = 10.0, rate_hz: float = 100.0, motion: str = DEFAULT_MOTION,
            latency_ms: float = 1.0, progress: Callable[[str], None] | None = None
            ) -> dict[str, Any]:
    """All three measurements (see the module docstring).

    Args:
        seconds: length of each run [s], in :data:`SECONDS_RANGE`.
        rate_hz: control rate and pose-stream rate [Hz], in :data:`RATE_RANGE_HZ`.
        motion: the emulated person's motion on the leader
            (:func:`hs_robot.teleop.motion.parse_motion`).
        latency_ms: the emulated USB latency timer [ms], in :data:`LATENCY_MS_RANGE`.
        progress: called with a line per stage.

    Raises:
        ConfigError: an argument out of its range, or a bad motion.
    """
    check_float(seconds, SOURCE, "seconds", lo=SECONDS_RANGE[0], hi=SECONDS_RANGE[1])
    check_float(rate_hz, SOURCE, "rate_hz", lo=RATE_RANGE_HZ[0], hi=RATE_RANGE_HZ[1])
    check_float(latency_ms, SOURCE, "latency_ms", lo=LATENCY_MS_RANGE[0],
                hi=LATENCY_MS_RANGE[1])
    from hs_robot.teleop.motion import parse_motion

    parse_motion(motion, source="--motion")  # a bad motion fails before anything starts
    t0 = time.perf_counter()
    leader = measure_leader(seconds=seconds, rate_hz=rate_hz, motion=motion,
                            latency_ms=latency_ms, progress=progress)
    leader_fast = measure_leader(seconds=seconds, rate_hz=rate_hz, motion=motion,
                                 latency_ms=latency_ms, unlimited_acceleration=True,
                                 progress=progress)
    pose = measure_pose(seconds=seconds, rate_hz=rate_hz, progress=progress)
    no_wait = measure_pose(seconds=seconds, rate_hz=rate_hz, synchronise=False,
                                  progress=progress)
    return {"bench": "teleop", "seconds": seconds, "rate_hz": rate_hz,
            "leader": leader, "leader_unlimited_acceleration": leader_fast, "pose": pose,
            "pose_no_wait": no_wait,
            "targets": TARGETS, "wall_time_s": time.perf_counter() - t0,
            "machine": machine_info()}


def _f(v: Any, spec: str = ".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _mark(value: float | None, limit: float, *, at_least: bool = False) -> str:
    """" ✓"/" ✗" against a target ("" without a figure)."""
    if value is None:
        return ""
    ok = value >= limit if at_least else value <= limit
    return " ✓" if ok else " ✗"


def table(d: Mapping[str, Any]) -> str:
    """The figures as a Markdown table, with the issue's targets."""
    t = d["targets"]
    le, po, pn = d["leader"], d["pose"], d["pose_no_wait"]
    frame_ms = 1000.0 / d["rate_hz"]
    lat, wl = le["input_to_command_ms"], le["motion_latency_windows_ms"]
    rate = le["rate_hz"]["achieved"]
    hold = po["hold_delay_ms"]
    hold_limit = t["hold_after_ms"] + frame_ms
    rows = [
        "| measurement | figure | target |",
        "|---|---|---|",
        f"| leader -> follower, emulated 1 Mbit/s buses ({le['motion']}) | achieved "
        f"{_f(rate, '.1f')} Hz of {d['rate_hz']:g}, {le['missed_deadlines']} missed deadlines, "
        f"outcome {le['outcome']} | ≥ {t['leader_rate_hz']:g} Hz"
        f"{_mark(rate, t['leader_rate_hz'], at_least=True)} |",
        f"| leader read -> goal written [ms] | p50 {_f(lat['p50'])} / p95 {_f(lat['p95'])} / "
        f"p99 {_f(lat['p99'])} | p95 ≤ {t['leader_input_to_command_p95_ms']:g}"
        f"{_mark(lat['p95'], t['leader_input_to_command_p95_ms'])} |",
        f"| motion latency leader -> follower [ms] | {_f(le['motion_latency_ms'], '.1f')} "
        f"(1 s windows: p50 {_f(wl['p50'], '.1f')} / p95 {_f(wl['p95'], '.1f')}, "
        f"{wl['count']} windows) | p95 ≤ {t['motion_latency_p95_ms']:g}"
        f"{_mark(wl['p95'], t['motion_latency_p95_ms'])} |",
    ]
    lf = d["leader_unlimited_acceleration"]
    wf = lf["motion_latency_windows_ms"]
    rows.append(
        f"| the same, follower servos without a profile acceleration limit [ms] | "
        f"{_f(lf['motion_latency_ms'], '.1f')} (1 s windows: p50 {_f(wf['p50'], '.1f')} / p95 "
        f"{_f(wf['p95'], '.1f')}); {_f(lf['rate_hz']['achieved'], '.1f')} Hz, read -> goal p95 "
        f"{_f(lf['input_to_command_ms']['p95'])} ms | p95 ≤ {t['motion_latency_p95_ms']:g}"
        f"{_mark(wf['p95'], t['motion_latency_p95_ms'])} |")
    for label, p, judged in (("frames wait for late input (default)", po, True),
                             ("no wait", pn, False)):
        pl = p["input_to_command_ms"]
        # The latency target is the default's; without the wait a datagram waits up to a frame
        # for the next one by design, so that row is a figure, not a target.
        latency_target = (f"p99 ≤ {t['pose_input_to_command_p99_ms']:g}"
                          f"{_mark(pl['p99'], t['pose_input_to_command_p99_ms'])}, "
                          if judged else "")
        rows.append(
            f"| pose stream at {d['rate_hz']:g} Hz on 127.0.0.1, {label}: send -> goal written "
            f"[ms] | p50 {_f(pl['p50'])} / p95 {_f(pl['p95'])} / p99 {_f(pl['p99'])}; "
            f"{p['sender']['sent']} sent, {p['accepted']} accepted, {p['superseded']} "
            f"superseded, {p['dropped_total']} dropped | {latency_target}0 dropped"
            f"{_mark(p['dropped_total'], 0)} |")
    rows.append(
        f"| watchdog: last datagram -> hold [ms] | {_f(hold, '.1f')} (safe stop "
        f"{_f(po['stop_after_last_ms'], '.0f')} ms after it) | ≤ {t['hold_after_ms']:g} + one "
        f"frame ({hold_limit:g}){_mark(hold, hold_limit)} |")
    m = d["machine"]
    rows.append("")
    rows.append(f"{m['cpu']}, {m['cores']} cores, {m['implementation']} {m['python']}; "
                f"{d['seconds']:g} s per run, {d['wall_time_s']:.0f} s in all.")
    return "\n".join(rows)


__all__ = ["DEFAULT_MOTION", "TARGETS", "measure", "measure_leader", "measure_pose", "table"]
