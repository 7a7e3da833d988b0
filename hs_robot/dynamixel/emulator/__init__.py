"""A byte-faithful Dynamixel Protocol 2.0 emulator on pseudo-terminals.

The real ``dynamixel-sdk`` opens the emulator's pty paths as it would a U2D2 adapter, so every
line of the Dynamixel code runs without hardware. See :class:`Emulator` (every bus on a thread of
the calling process, state open to inspection), :class:`EmulatorProcesses` (one process per bus)
and ``hs-robot emulate``.
"""

from hs_robot.dynamixel.emulator.bus import BusStats, EmulatedBus
from hs_robot.dynamixel.emulator.emulator import DEFAULT_LATENCY_MS, Emulator
from hs_robot.dynamixel.emulator.faults import KINDS, Fault, parse_faults
from hs_robot.dynamixel.emulator.processes import EmulatorProcesses
from hs_robot.dynamixel.emulator.servo import EmulatedServo

__all__ = [
    "DEFAULT_LATENCY_MS",
    "KINDS",
    "BusStats",
    "EmulatedBus",
    "EmulatedServo",
    "Emulator",
    "EmulatorProcesses",
    "Fault",
    "parse_faults",
]
