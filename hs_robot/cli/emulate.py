"""``hs-robot emulate``: emulated Dynamixel servos on pseudo-terminals, until stopped.

Opens one pty per bus of the firmware config, prints the paths, writes them as JSON
``{bus name: path}`` to ``--ports-file`` once the buses answer, and serves until SIGINT or
SIGTERM. Point ``hs-robot handshake --backend dynamixel --ports-file PATH`` (or any
dynamixel-sdk program) at those paths. ``--motion`` puts a person's hand on a leader arm: the
joints whose torque is off follow the motion, as if moved by hand. Each bus runs in a process
of its own, so buses answer side by side as real ones do (``--threads``: every bus on a thread
of this process).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Any

from hs_robot.cli.common import EXIT_OK, flag_errors, float_arg, int_arg
from hs_robot.realtime import Grant, check_priority


def register(sub: Any) -> None:
    """Add ``emulate`` to the ``hs-robot`` subparsers ``sub``."""
    p = sub.add_parser(
        "emulate",
        help="emulate the configured Dynamixel servos on pseudo-terminals",
        description=(__doc__ or "").replace("``", "`"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", metavar="F", help="firmware config (default: the two-bus Koch "
                   "v1.1 config in firmware_config/)")
    p.add_argument("--ports-file", metavar="PATH",
                   help="write {bus name: pty path} as JSON here once ready (removed on exit)")
    p.add_argument("--faults", metavar="SPEC", default="",
                   help="comma-separated BUS:ID:KIND[=VALUE][@T]; KIND drop=p, crc=p, silent@t, "
                   "overload@t; ID * = every servo on the bus (e.g. left:3:silent@2.0)")
    p.add_argument("--latency-ms", metavar="L", type=float, default=1.0,
                   help="modelled USB latency timer before each reply [ms] (default 1; "
                   "FTDI factory setting 16)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed for the drop/crc faults (reproducible runs)")
    p.add_argument("--factory", action="store_true",
                   help="start with factory EEPROM settings (only ID and baud rate from the "
                   "config), as before `hs-robot servo apply`")
    p.add_argument("--motion", metavar="M", help="a person's hand on every arm (a leader "
                   "config): back-drives the joints whose torque is off along M: sine[amp_rad="
                   "A,hz=F], shake, human-shake[hz=F,...], circle, line, or a REC.npz's "
                   "measured joints; starts when a host first reads the servos")
    p.add_argument("--jaw-obstacle", metavar="[ARM=]RAD[,...]", default=None,
                   help="something in a gripper's jaw (a partner's hand) at gripper angle RAD: "
                   "closing, the horn stops there and presses with Goal Current; ARM=RAD for "
                   "one arm, RAD alone for every arm (e.g. 0.2 or left=0.2,right=0.25)")
    p.add_argument("--duration", metavar="S", default=None,
                   help="stop after S seconds, > 0 (default: run until SIGINT/SIGTERM)")
    p.add_argument("--rt-priority", metavar="N", default="0",
                   help="SCHED_FIFO priority of the bus processes (or threads), 0..99 "
                   "(default 0: normal scheduling; as the host's --rt-priority; needs root, "
                   "CAP_SYS_NICE or an rtprio limit)")
    p.add_argument("--threads", action="store_true",
                   help="run every bus on a thread of this process instead of one process per "
                   "bus (the buses then share one interpreter and answer later under load)")
    p.set_defaults(func=run)


#: The longest --duration [s] (a week): beyond it, leave --duration out.
MAX_DURATION_S = 7 * 24 * 3600.0


def run(args: argparse.Namespace) -> int:
    """Run ``hs-robot emulate``: serve the buses until a signal or ``--duration`` ends it.

    Returns:
        0 once the emulator has stopped (its packet counts go to stderr).

    Raises:
        ConfigError: an invalid ``--duration`` or ``--ports-file`` (named by its flag).
    """
    from hs_robot.config import check_float
    from hs_robot.outputs import check_output_path

    duration = None
    if args.duration is not None:
        duration = float_arg(args.duration, "--duration")
        with flag_errors():
            check_float(duration, "emulate", "duration", lo=0.0, hi=MAX_DURATION_S,
                        lo_open=True)
    if args.ports_file is not None:
        with flag_errors():
            check_output_path(args.ports_file, "emulate", "ports_file")
    args.jaw_obstacles = _jaw_obstacles(args.jaw_obstacle)
    args.rt_priority = int_arg(args.rt_priority, "--rt-priority")
    with flag_errors():
        check_priority(args.rt_priority, "emulate", "rt_priority")
    return _serve(args, duration)


def _jaw_obstacles(spec: str | None) -> dict[str, float] | None:
    """Parse ``--jaw-obstacle``: ``RAD`` (every arm: ``*``) or ``ARM=RAD`` items, comma-separated.

    The angles and arms are checked by the emulator.
    """
    if spec is None:
        return None
    out: dict[str, float] = {}
    for item in spec.split(","):
        arm, sep, value = item.strip().rpartition("=")
        out[arm if sep else "*"] = float_arg(value, "--jaw-obstacle")
    return out


def _serve(args: argparse.Namespace, duration: float | None) -> int:
    from hs_robot.dynamixel.emulator import Emulator, EmulatorProcesses

    kind = Emulator if args.threads else EmulatorProcesses
    with flag_errors(only=("jaw_obstacles",)):
        emu: Emulator | EmulatorProcesses = kind(
            args.config, faults=args.faults, latency_ms=args.latency_ms, seed=args.seed,
            apply_config=not args.factory, motion=args.motion,
            jaw_obstacles=args.jaw_obstacles)
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    ports_file = Path(args.ports_file) if args.ports_file else None
    final: dict[str, Any] = {}
    # The bus processes (threads) started under the grant inherit its policy.
    grant = Grant(args.rt_priority)
    try:
        ports = emu.start()
        if args.rt_priority:
            print(f"scheduling: {grant.scheduling.describe()}")
        for bus, path in ports.items():
            ids = [s.id for _, s in emu.config.servos_on_bus(bus)]
            baud = emu.config.buses[bus].baud
            print(f"{bus}: {path}  ({len(ids)} servos, IDs {ids}, {baud} bit/s)")
        if emu.faults:
            print("faults: " + ", ".join(f.item for f in emu.faults))
        if args.motion:
            print(f"motion: {args.motion} on {', '.join(emu.config.arms)} (torque-off joints)")
        if emu.jaw_obstacles:
            print("jaw obstacles: " + ", ".join(f"{a} at {r:g} rad"
                                                for a, r in emu.jaw_obstacles.items()))
        if ports_file is not None:
            emu.write_ports_file(ports_file)
            print(f"ports written to {ports_file}")
        print(f"emulating {emu.config.source} with {args.latency_ms:g} ms latency; "
              "stop with Ctrl-C or SIGTERM", flush=True)
        stop.wait(duration)
    finally:
        final = emu.stats()
        emu.stop()
        grant.release()
        for s, h in previous.items():
            signal.signal(s, h)
        if ports_file is not None:
            ports_file.unlink(missing_ok=True)
    stats = ", ".join(f"{b}: {s.packets} packets, {s.replies} replies, {s.dropped} dropped, "
                      f"{s.corrupted} corrupted" for b, s in final.items())
    print(f"emulator stopped ({stats})" if stats else "emulator stopped", file=sys.stderr)
    return EXIT_OK
