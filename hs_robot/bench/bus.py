"""Bus benchmark: achieved Dynamixel read+write loop rate against the bus's theoretical limit.

One cycle is what the frame loop does per frame through the :class:`~hs_robot.hal.Hal`: a read
(one sync read, or fast sync read, of Present Position per bus) and a send of the positions just
read (through the safety clamp, then one sync write of Goal Position per bus), every bus in
parallel, back to back with no pacing. The limit per bus follows
``docs/reference/dynamixel-bus-timing.md``: bytes on the wire × 10 bits / baud + every replying
servo's return delay + the USB latency timer, with

    sync write   14 + 5 N bytes          sync read   (14 + N) + 15 N bytes
                                         fast        (14 + N) + 8 + 8 N bytes

and buses in parallel, so the slowest bus sets the limit. With no ``--ports-file`` the bench
starts the emulator itself, by default one process per bus (``--emulator threads``: every bus on
a thread of this process, sharing its interpreter lock with the host); its CPU time per cycle is
reported, so a bottleneck in the emulator shows as such. With a ports file, any emulator or real
hardware behind those ports is measured.

Each bus of an emulator started here also reports ``emulator_reply_late_ms``: how long after
its modelled time the emulator wrote a reply, on average (time the emulator adds that hardware
would not; a timer wake-up, about 0.06 ms on a virtual machine, before the bus processes spun
the last part of the wait).

With ``rt_priority`` > 0 the bench runs under ``SCHED_FIFO`` at that priority where the system
grants it, the emulator processes it starts inheriting the policy (what a real run asks for
with ``--rt-priority``); ``scheduling`` in the figures says what was asked and granted, so a
run without the permission is not mistaken for one with it. The default is normal scheduling,
as for a run.

``host_cpu_ms_per_cycle`` is the CPU time the host side (this process, without the threads of an
in-process emulator) spends per cycle: on a machine whose cores the emulator shares, it is the
other half of what decides the ratio.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hs_robot.config import check_float
from hs_robot.realtime import Scheduling, check_priority, fifo

#: Bytes on the wire (docs/reference/dynamixel-bus-timing.md).
SYNC_WRITE_BASE, SYNC_WRITE_PER_SERVO = 14, 5  # 4-byte goals: header..CRC + (ID + 4) per servo
SYNC_READ_BASE, SYNC_READ_PER_SERVO = 14, 1  # instruction: header..CRC + one ID per servo
STATUS_PER_SERVO = 15  # one 4-byte status packet per servo
FAST_STATUS_BASE, FAST_STATUS_PER_SERVO = 8, 8  # one packet: header + (ERR ID data CRC) each
BITS_PER_BYTE = 10
#: The ratio asked for (issue 9: >= 0.85 on 2 cores with the emulator sharing them; 0.95 is
#: the moonshot).
TARGET_RATIO = 0.85
#: ``emulator`` choices -> the report's "emulator" value.
EMULATOR_KINDS = {"processes": "one process per bus", "threads": "in-process"}
#: ``sync_read`` choices -> the backend's ``fast_sync_read`` option.
SYNC_READS: dict[str, bool | None] = {"auto": None, "fast": True, "plain": False}
SOURCE = "bench bus"
#: Ranges of the arguments of :func:`measure`.
SECONDS_RANGE = (0.1, 600.0)
LATENCY_MS_RANGE = (0.0, 255.0)
#: The control period the Hal's speed clamp assumes [s]. The cycle sends back the positions
#: just read, so nothing is ever clamped; the value only has to be a valid period.
_DT = 0.01


@dataclass(frozen=True)
class BusLimit:
    """The theoretical cycle of one bus.

    Attributes:
        servos: N, servos read and written per cycle.
        baud: line rate [bit/s].
        fast: fast sync read (one status packet) rather than sync read.
        bytes: bytes on the wire per cycle.
        return_delay_s: sum of the servos' return delay times [s].
        latency_s: USB latency timer [s], once per read.
    """

    servos: int
    baud: int
    fast: bool
    bytes: int
    return_delay_s: float
    latency_s: float

    @property
    def cycle_s(self) -> float:
        """One cycle's time [s]: wire time of its bytes, return delays and USB latency."""
        return self.bytes * BITS_PER_BYTE / self.baud + self.return_delay_s + self.latency_s

    @property
    def hz(self) -> float:
        """The cycle rate this bound allows [Hz]."""
        return 1.0 / self.cycle_s


def cycle_bytes(n: int, fast: bool) -> int:
    """Bytes per read+write cycle for ``n`` servos with 4-byte positions."""
    write = SYNC_WRITE_BASE + SYNC_WRITE_PER_SERVO * n
    read = SYNC_READ_BASE + SYNC_READ_PER_SERVO * n
    status = FAST_STATUS_BASE + FAST_STATUS_PER_SERVO * n if fast else STATUS_PER_SERVO * n
    return write + read + status


def bus_limit(n: int, baud: int, fast: bool, return_delays_s: float, latency_s: float
              ) -> BusLimit:
    """The theoretical cycle of one bus (see :class:`BusLimit`)."""
    if n < 1 or baud <= 0 or latency_s < 0 or return_delays_s < 0:
        raise ValueError("need n >= 1, baud > 0, latency >= 0, return delays >= 0")
    return BusLimit(n, baud, fast, cycle_bytes(n, fast), return_delays_s, latency_s)


def _thread_cpu_s() -> dict[str, float]:
    """CPU time [s] per live thread, keyed by thread name (Linux per-thread clocks)."""
    out: dict[str, float] = {}
    for t in threading.enumerate():
        if t.ident is None:
            continue
        try:
            clock = time.pthread_getcpuclockid(t.ident)
            out[t.name] = time.clock_gettime(clock)
        except (AttributeError, OSError, ValueError):
            continue
    return out


def _cpu_groups(before: Mapping[str, float], after: Mapping[str, float]) -> dict[str, float]:
    groups = {"emulator": 0.0, "bus_threads": 0.0, "main": 0.0, "other": 0.0}
    main = threading.main_thread().name
    for name, t1 in after.items():
        dt = t1 - before.get(name, 0.0)
        if name.startswith("dxl-emulator"):
            groups["emulator"] += dt
        elif name.startswith("dxl-"):
            groups["bus_threads"] += dt
        elif name == main:
            groups["main"] += dt
        else:
            groups["other"] += dt
    return groups


@contextmanager
def _ports(config: str | None, ports_file: str | None, emulator: str, latency_ms: float
           ) -> Iterator[tuple[str | None, Any]]:
    """(ports file or None for the config's ports, the emulator started here or None)."""
    if ports_file:
        yield ports_file, None
        return
    import tempfile

    from hs_robot.dynamixel.emulator import Emulator, EmulatorProcesses

    emu: Emulator | EmulatorProcesses
    if emulator == "processes":
        emu = EmulatorProcesses(config, latency_ms=latency_ms)
    else:
        emu = Emulator(config, latency_ms=latency_ms)
    emu.start()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            path = emu.write_ports_file(Path(tmp) / "ports.json")
            yield str(path), emu
    finally:
        emu.stop()


def _emulator_cpu_s(emu: Any) -> float:
    """CPU time [s] the bus processes of an :class:`EmulatorProcesses` used so far.

    0 for the in-process emulator, whose threads the per-thread clocks count.
    """
    from hs_robot.dynamixel.emulator import EmulatorProcesses

    return sum(emu.cpu_s().values()) if isinstance(emu, EmulatorProcesses) else 0.0


def _emulator_replies(emu: Any) -> dict[str, tuple[int, float]]:
    """(replies written, their total lateness [s]) per bus of an emulator started here."""
    if emu is None:
        return {}
    return {name: (st.replies_written, st.reply_late_s) for name, st in emu.stats().items()}


def measure(
    *,
    config: str | None = None,
    ports_file: str | None = None,
    seconds: float = 3.0,
    latency_ms: float = 1.0,
    sync_read: str = "auto",
    emulator: str = "processes",
    rt_priority: int = 0,
) -> dict[str, Any]:
    """Run the benchmark; return the figures (see the module docstring).

    Args:
        config: firmware config (default: two Koch v1.1 arms on two 1 Mbit/s buses).
        ports_file: JSON ``{bus: port}``: measure what answers there instead of an emulator
            started here.
        seconds: measuring time [s], in :data:`SECONDS_RANGE`.
        latency_ms: USB latency timer [ms] the emulator started here models and the limit
            counts, in :data:`LATENCY_MS_RANGE` (with ``ports_file`` the limit uses the adapter's
            timer read from sysfs where it can be read).
        sync_read: ``auto`` (fast sync read where the firmware has it), ``fast`` or ``plain``.
        emulator: without ``ports_file``, ``processes`` (one per bus) or ``threads``.
        rt_priority: SCHED_FIFO priority of this thread and of what it starts (the emulator,
            the bus threads) while measuring, in [0, 99]; 0: normal scheduling.

    Raises (before anything runs):
        ConfigError: an argument outside its range or choices.
    """
    import numpy as np

    from hs_robot.arm import ArmModel
    from hs_robot.dynamixel.backend import DynamixelBackend
    from hs_robot.dynamixel.config import load_firmware_config
    from hs_robot.errors import ConfigError
    from hs_robot.hal import Hal, make_backend
    from hs_robot.outputs import machine_info

    check_float(seconds, SOURCE, "seconds", lo=SECONDS_RANGE[0], hi=SECONDS_RANGE[1])
    check_float(latency_ms, SOURCE, "latency_ms", lo=LATENCY_MS_RANGE[0],
                hi=LATENCY_MS_RANGE[1])
    check_priority(rt_priority, SOURCE, "rt_priority")
    for name, value, choices in (("sync_read", sync_read, SYNC_READS),
                                 ("emulator", emulator, EMULATOR_KINDS)):
        if value not in choices:
            raise ConfigError(SOURCE, name, f"must be one of {', '.join(choices)}, got "
                              f"{value!r}")
    fw = load_firmware_config(config)
    arms = {name: ArmModel.default() for name in fw.arms}
    with fifo(rt_priority) as scheduling, _ports(config, ports_file, emulator,
                                                latency_ms) as (ports, emu):
        # The packet timeouts need no option: connect measures the emulator's latency timer.
        options: dict[str, Any] = {"fast_sync_read": SYNC_READS[sync_read]}
        backend = make_backend("dynamixel", arms, config=config, ports_file=ports, **options)
        assert isinstance(backend, DynamixelBackend)
        with Hal(backend, _DT) as hal:
            for _ in range(20):  # warm-up: caches, first-call costs
                hal.send(hal.read())
            stats0 = backend.bus_stats()
            late0 = _emulator_replies(emu)
            emu_cpu0 = _emulator_cpu_s(emu)
            cpu0 = _thread_cpu_s()
            proc0 = time.process_time()
            cycle_s: list[float] = []
            t0 = time.perf_counter()
            end = t0 + seconds
            now = t0
            while now < end:
                hal.send(hal.read())
                t = time.perf_counter()
                cycle_s.append(t - now)
                now = t
            elapsed = now - t0
            proc = time.process_time() - proc0
            cpu = _cpu_groups(cpu0, _thread_cpu_s())
            stats = backend.bus_stats()
            late = _emulator_replies(emu)
            in_process_emulator = cpu["emulator"]
            cpu["emulator"] += _emulator_cpu_s(emu) - emu_cpu0
    cycles = len(cycle_s)
    loop_hz = cycles / elapsed
    buses: dict[str, Any] = {}
    limits: list[BusLimit] = []
    for name, st in stats.items():
        servos = [s for _, s in backend.config.servos_on_bus(name)
                  if s.id in st["servo_ids"]]
        usb = st["usb_latency_timer_ms"]
        lat_ms = float(usb) if emu is None and usb is not None else latency_ms
        lim = bus_limit(len(servos), int(st["baud"]), bool(st["fast_sync_read"]),
                        sum(s.return_delay_s for s in servos), lat_ms / 1000.0)
        limits.append(lim)
        before = stats0[name]
        buses[name] = {
            "port": st["port"],
            "servos": lim.servos,
            "baud": lim.baud,
            "fast_sync_read": lim.fast,
            "bytes_per_cycle": lim.bytes,
            "return_delay_ms": lim.return_delay_s * 1e3,
            "latency_timer_ms": lim.latency_s * 1e3,
            "limit_cycle_ms": lim.cycle_s * 1e3,
            "limit_hz": lim.hz,
            "reads": st["reads"] - before["reads"],
            "read_retries": st["read_retries"] - before["read_retries"],
            "read_failures": st["read_failures"] - before["read_failures"],
        }
        if name in late and name in late0:
            n = late[name][0] - late0[name][0]
            # How long after its modelled time the emulator wrote a reply, on average: time the
            # emulator adds that real hardware would not.
            buses[name]["emulator_reply_late_ms"] = (
                (late[name][1] - late0[name][1]) / n * 1e3 if n > 0 else 0.0)
    limit_hz = min(lim.hz for lim in limits)
    ms = np.array(cycle_s) * 1e3
    machine = machine_info()
    return {
        "loop_hz": loop_hz,
        "limit_hz": limit_hz,
        "ratio": loop_hz / limit_hz,
        "target_ratio": TARGET_RATIO,
        "target_met": loop_hz / limit_hz >= TARGET_RATIO,
        "config": backend.config.source,
        "arms": sorted(arms),
        "emulator": EMULATOR_KINDS[emulator] if emu is not None else "external or hardware",
        "scheduling": scheduling.as_report(),
        "cycles": cycles,
        "seconds": elapsed,
        "cycle_ms": {"median": float(np.median(ms)), "p90": float(np.percentile(ms, 90)),
                     "p99": float(np.percentile(ms, 99)), "max": float(ms.max())},
        "host_cpu_ms_per_cycle": (proc - in_process_emulator) / cycles * 1e3,
        "cpu_ms_per_cycle": {"process": proc / cycles * 1e3,
                             **{k: v / cycles * 1e3 for k, v in cpu.items()}},
        "buses": buses,
        "cores": machine["cores"],
        "python": sys.version.split()[0],
        "machine": machine,
    }


def _describe(s: Mapping[str, Any]) -> str:
    """The report's ``scheduling`` entry as :meth:`Scheduling.describe` words it."""
    return Scheduling(s["policy"], s["priority"], s["requested_priority"], s["note"]).describe()


def format_report(r: Mapping[str, Any]) -> str:
    """The figures as a short table."""
    lines = [
        f"bus loop: {r['loop_hz']:.0f} Hz achieved, {r['limit_hz']:.0f} Hz limit, ratio "
        f"{r['ratio']:.2f} (target {r['target_ratio']:.2f}: "
        f"{'met' if r['target_met'] else 'not met'}); {r['cycles']} cycles in "
        f"{r['seconds']:.1f} s, emulator {r['emulator']}",
        f"  cycle [ms]: median {r['cycle_ms']['median']:.2f}  p90 {r['cycle_ms']['p90']:.2f}  "
        f"p99 {r['cycle_ms']['p99']:.2f}  max {r['cycle_ms']['max']:.2f}",
        f"  host CPU: {r['host_cpu_ms_per_cycle']:.3f} ms per cycle; scheduling "
        f"{_describe(r['scheduling'])}",
        "  CPU [ms/cycle]: " + "  ".join(f"{k} {v:.2f}" for k, v in
                                         r["cpu_ms_per_cycle"].items()) + f"  ({r['cores']} cores)",
        "  bus     N  baud      read   bytes  limit ms  limit Hz  reads  retries  failures"
        "  emu late ms",
    ]
    for name, b in r["buses"].items():
        mode = "fast" if b["fast_sync_read"] else "sync"
        late = b.get("emulator_reply_late_ms")
        lines.append(
            f"  {name:<6} {b['servos']:>2}  {b['baud']:<8}  {mode:<5}"
            f"  {b['bytes_per_cycle']:>5}  {b['limit_cycle_ms']:>8.2f}  {b['limit_hz']:>8.0f}"
            f"  {b['reads']:>5}  {b['read_retries']:>7}  {b['read_failures']:>8}"
            f"  {'-' if late is None else f'{late:.3f}':>11}")
    return "\n".join(lines)


__all__ = ["BusLimit", "bus_limit", "cycle_bytes", "format_report", "measure"]
