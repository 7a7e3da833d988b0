"""The emulator with every bus in a process of its own.

Real buses run side by side; an emulated bus is Python code that needs the interpreter while it
parses a packet and builds the reply. With every bus on a thread of one process (or of the
host's process), the buses queue for one interpreter lock, so a reply waits for the other
bus's work, and the time the instruction was seen (from which the modelled wire time, return
delay and latency timer count) is late. One process per bus removes that queue: each bus then
answers at the modelled time whatever the others do.

    with EmulatorProcesses() as emu:   # the default two-arm config, one process per bus
        emu.ports                      # {"left": "/dev/pts/3", "right": "/dev/pts/4"}
        emu.cpu_s()                    # CPU time each bus process used so far [s]

Each bus process is ``python -m hs_robot.dynamixel.emulator._bus_process`` talking JSON lines
over its stdin and stdout (not :mod:`multiprocessing`, whose spawn start re-imports the caller's
main module). The servos' state lives in the bus processes; for tests that inspect or poke it use
the in-process :class:`~hs_robot.dynamixel.emulator.Emulator`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import select
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from hs_robot.dynamixel.emulator.bus import BusStats
from hs_robot.dynamixel.emulator.emulator import DEFAULT_LATENCY_MS, Emulator, write_ports_file
from hs_robot.dynamixel.emulator.faults import Fault
from hs_robot.errors import BackendError

log = logging.getLogger(__name__)

#: The module a bus process runs.
_BUS_PROCESS = "hs_robot.dynamixel.emulator._bus_process"
#: How long a bus process may take to import, open its pty and report [s].
START_TIMEOUT_S = 60.0
#: How long a bus process may take to answer a request or to stop [s].
REPLY_TIMEOUT_S = 5.0


@dataclasses.dataclass
class _Child:
    name: str
    proc: subprocess.Popen[str]
    stdin: IO[str]
    stdout: IO[str]


def _read_line(child: _Child, timeout_s: float) -> dict[str, Any]:
    """The next JSON message of a bus process; BackendError if none comes in time."""
    ready, _, _ = select.select([child.stdout], [], [], timeout_s)
    line = child.stdout.readline() if ready else ""
    if not line:
        code = child.proc.poll()
        state = f"exited with status {code}" if code is not None else "did not answer"
        raise BackendError(f"emulator: the process of bus {child.name} {state} (see its "
                           "messages above)")
    msg: dict[str, Any] = json.loads(line)
    return msg


class EmulatorProcesses:
    """The emulator of a firmware config, one child process per bus.

    Args:
        config: path of a firmware config, or None for the default config.
        faults: a fault SPEC string or parsed faults (each bus gets its own).
        latency_ms: modelled USB latency timer added before each reply [ms].
        seed: seed for the drop/crc faults (the same per-bus sequences as the in-process
            emulator with that seed).
        apply_config: start the servos with the config's EEPROM settings applied.
        motion: a person's hand on every arm (see :class:`Emulator`).
        jaw_obstacles: arm name -> gripper angle [rad] of something in its jaw (see
            :class:`Emulator`).

    Raises:
        ConfigError: a bad config or fault SPEC (checked here, before any process starts).
    """

    def __init__(self, config: str | Path | None = None,
                 faults: str | Sequence[Fault] | None = None,
                 latency_ms: float = DEFAULT_LATENCY_MS, *, seed: int | None = None,
                 apply_config: bool = True, motion: str | None = None,
                 jaw_obstacles: Mapping[str, float] | None = None) -> None:
        # Checks everything (the motion too) before any process starts.
        probe = Emulator(config, faults=faults, latency_ms=latency_ms, seed=seed,
                         apply_config=apply_config, motion=motion, jaw_obstacles=jaw_obstacles)
        self.motion = motion
        self.jaw_obstacles = probe.jaw_obstacles
        self.config = probe.config
        self.faults = probe.faults
        self.latency_ms = latency_ms
        self.seed = seed
        self._config_path = None if config is None else str(config)
        self._apply_config = apply_config
        self._children: dict[str, _Child] = {}
        self._ports: dict[str, str] = {}
        self._final: dict[str, tuple[BusStats, float]] = {}
        self.t0 = 0.0

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self) -> dict[str, str]:
        """Start one process per bus and wait until each serves; returns {bus: port path}.

        Raises:
            BackendError: a bus process failed to start (its error is on stderr).
        """
        if self._children:
            return dict(self._ports)
        self.t0 = time.monotonic()  # one fault clock for every bus (CLOCK_MONOTONIC)
        self._final.clear()
        try:
            for name in self.config.buses:
                proc = subprocess.Popen([sys.executable, "-m", _BUS_PROCESS],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        text=True, bufsize=1)
                assert proc.stdin is not None and proc.stdout is not None
                child = _Child(name, proc, proc.stdin, proc.stdout)
                self._children[name] = child
                job = {"config": self._config_path, "bus": name,
                       "faults": [dataclasses.asdict(f) for f in self.faults if f.bus == name],
                       "latency_ms": self.latency_ms, "seed": self.seed,
                       "apply_config": self._apply_config, "t0": self.t0,
                       "motion": self.motion, "jaw_obstacles": self.jaw_obstacles}
                child.stdin.write(json.dumps(job) + "\n")
                child.stdin.flush()
            for name, child in self._children.items():
                msg = _read_line(child, START_TIMEOUT_S)
                if "port" not in msg:
                    raise BackendError(f"emulator: bus {name} failed to start: "
                                       f"{msg.get('error', msg)}")
                self._ports[name] = str(msg["port"])
        except BaseException:
            self.stop()
            raise
        log.info("emulator serving %s (one process per bus)",
                 ", ".join(f"{b} on {p}" for b, p in self._ports.items()))
        return dict(self._ports)

    def stop(self) -> None:
        """Stop every bus process (idempotent); their last counters stay readable."""
        for name, child in self._children.items():
            try:
                child.stdin.write("stop\n")
                child.stdin.flush()
                msg = _read_line(child, REPLY_TIMEOUT_S)
                if "stats" in msg:
                    self._final[name] = (BusStats(**msg["stats"]), float(msg["cpu_s"]))
            except (OSError, ValueError, BackendError) as exc:
                log.debug("emulator: bus %s at stop: %s", name, exc)
            try:
                child.proc.wait(REPLY_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                log.warning("emulator: bus %s did not stop; terminating it", name)
                child.proc.terminate()
                child.proc.wait(REPLY_TIMEOUT_S)
            for stream in (child.stdin, child.stdout):
                with contextlib.suppress(OSError):
                    stream.close()
        self._children.clear()
        self._ports.clear()

    def __enter__(self) -> EmulatorProcesses:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    # -- access ------------------------------------------------------------------------------

    @property
    def ports(self) -> dict[str, str]:
        """{bus name: pty slave path} (empty before :meth:`start`)."""
        return dict(self._ports)

    @property
    def running(self) -> bool:
        """Whether bus processes are running (between :meth:`start` and :meth:`stop`)."""
        return bool(self._children)

    def _ask(self) -> dict[str, tuple[BusStats, float]]:
        """(counters, CPU time [s]) per bus: live from running processes, else the last."""
        out = dict(self._final)
        for name, child in self._children.items():
            child.stdin.write("stats\n")
            child.stdin.flush()
            msg = _read_line(child, REPLY_TIMEOUT_S)
            out[name] = (BusStats(**msg["stats"]), float(msg["cpu_s"]))
        return out

    def stats(self) -> dict[str, BusStats]:
        """Per-bus counters (the last ones once stopped)."""
        return {name: st for name, (st, _cpu) in self._ask().items()}

    def cpu_s(self) -> dict[str, float]:
        """CPU time [s] each bus process has used (user + system)."""
        return {name: cpu for name, (_st, cpu) in self._ask().items()}

    def write_ports_file(self, path: str | Path) -> Path:
        """Write {bus name: port} as JSON, atomically (readers never see a partial file)."""
        return write_ports_file(self._ports, path)


__all__ = ["EmulatorProcesses"]
