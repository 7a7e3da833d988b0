"""One bus of :class:`~hs_robot.dynamixel.emulator.EmulatorProcesses`, in this process.

Started by the parent as ``python -m hs_robot.dynamixel.emulator._bus_process``; the protocol is
JSON lines: the job on stdin first, ``{"port": path}`` (or ``{"error": text}``) back once the
bus serves, then ``stats`` -> ``{"stats": {...}, "cpu_s": s}`` and ``stop`` (or end of stdin) ->
the final stats, and exit.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import signal
import sys
import time

from hs_robot.dynamixel.emulator.emulator import Emulator
from hs_robot.dynamixel.emulator.faults import Fault


def _serve_one_bus() -> int:
    """A bus process: read the job from stdin, emulate the bus and answer requests.

    Stops on ``stop`` or when the parent goes away (stdin closes).
    """
    # Ctrl-C reaches every process of the terminal's group; the parent decides when to stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    job = json.loads(sys.stdin.readline())
    bus = job["bus"]
    try:
        emu = Emulator(job["config"], faults=[Fault(**f) for f in job["faults"]],
                       latency_ms=job["latency_ms"], seed=job["seed"],
                       apply_config=job["apply_config"], buses=[bus],
                       motion=job.get("motion"), jaw_obstacles=job.get("jaw_obstacles"),
                       spin_wait=True)  # this process serves one bus: nothing else waits
        port = emu.start(t0=job["t0"])[bus]
    except Exception as exc:  # the parent raises it
        print(json.dumps({"error": f"{type(exc).__name__}: {exc}"}), flush=True)
        return 1

    def report() -> None:
        stats = dataclasses.asdict(emu.stats()[bus])
        print(json.dumps({"stats": stats, "cpu_s": time.process_time()}), flush=True)

    print(json.dumps({"port": port}), flush=True)
    try:
        for line in sys.stdin:
            if line.strip() == "stats":
                report()
            elif line.strip() == "stop":
                break
        with contextlib.suppress(BrokenPipeError):  # the parent may be gone
            report()  # the final counters
    finally:
        emu.stop()
    return 0


if __name__ == "__main__":
    sys.exit(_serve_one_bus())
