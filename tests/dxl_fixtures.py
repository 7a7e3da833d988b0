"""Pytest fixtures: the Dynamixel emulator in-process on real pseudo-terminals.

Use from any test module under ``tests/``::

    from dxl_fixtures import dxl_emulator, dxl_emulator_factory  # noqa: F401

    def test_something(dxl_emulator):
        ports = dxl_emulator.ports                 # {"left": "/dev/pts/N", "right": ...}
        dxl_emulator.ports_file                    # the same as a JSON ports file (tmp_path)
        servo = dxl_emulator.emulator.servo("left", 1)
        assert not servo.torque_enabled

``dxl_emulator`` runs the default two-bus config (servos with the config's EEPROM applied, 1 ms
latency, seeded faults RNG). ``dxl_emulator_factory(config=None, faults=None, latency_ms=1.0,
apply_config=True, seed=0, start_ticks=None)`` makes more, each stopped at teardown.

The SDK busy-waits for replies while holding the GIL between system calls; the fixtures shorten
the interpreter's switch interval so the emulator thread gets to answer within the SDK's packet
timeout, and restore it afterwards.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from hs_robot.dynamixel.config import FirmwareConfig
from hs_robot.dynamixel.emulator import Emulator

#: Interpreter switch interval while an in-process emulator runs [s] (Python's default is 5 ms).
SWITCH_INTERVAL_S = 0.0002


@dataclass
class EmulatorFixture:
    """What the fixtures yield.

    Attributes:
        emulator: the running :class:`Emulator` (``.servo(bus, id)`` for state, ``.stats()``).
        ports: {bus name: pty path}.
        ports_file: a JSON ports file with ``ports``, as ``hs-robot emulate --ports-file`` writes.
        config: the firmware config being emulated.
    """

    emulator: Emulator
    ports: dict[str, str]
    ports_file: Path
    config: FirmwareConfig

    def servo(self, bus: str, servo_id: int) -> Any:
        """Shortcut for ``emulator.servo(bus, servo_id)``."""
        return self.emulator.servo(bus, servo_id)


@pytest.fixture
def dxl_emulator_factory(tmp_path: Path) -> Iterator[Callable[..., EmulatorFixture]]:
    """A factory of running emulators; every one is stopped at teardown."""
    started: list[Emulator] = []
    previous = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)

    def make(config: FirmwareConfig | str | Path | None = None, faults: str | None = None,
             latency_ms: float = 1.0, apply_config: bool = True, seed: int | None = 0,
             start_ticks: Mapping[tuple[str, int], int] | None = None) -> EmulatorFixture:
        emu = Emulator(config, faults=faults, latency_ms=latency_ms, seed=seed,
                       apply_config=apply_config, start_ticks=start_ticks)
        ports = emu.start()
        started.append(emu)
        ports_file = emu.write_ports_file(tmp_path / f"ports{len(started)}.json")
        return EmulatorFixture(emulator=emu, ports=ports, ports_file=ports_file,
                               config=emu.config)

    try:
        yield make
    finally:
        for emu in started:
            emu.stop()
        sys.setswitchinterval(previous)


@pytest.fixture
def dxl_emulator(dxl_emulator_factory: Callable[..., EmulatorFixture]) -> EmulatorFixture:
    """The default two-arm config emulated on two ptys (buses ``left`` and ``right``)."""
    return dxl_emulator_factory()
