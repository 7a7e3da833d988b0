"""The emulator through the real dynamixel-sdk over real pseudo-terminals (no SDK mocks)."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import dynamixel_sdk
import pytest

from hs_robot.dynamixel.bus import READ_BLOCK_S, DynamixelBus
from hs_robot.dynamixel.config import BusConfig, default_config_path, load_firmware_config
from hs_robot.dynamixel.emulator import (
    EmulatedBus,
    EmulatedServo,
    Emulator,
    EmulatorProcesses,
    parse_faults,
)
from hs_robot.dynamixel.protocol import (
    ALERT_BIT,
    ErrorCode,
    HardwareError,
    Instruction,
    Packet,
    PacketParser,
    build_instruction,
)
from hs_robot.dynamixel.tables import get_table
from hs_robot.errors import ConfigError, UnknownNameError

XL430 = get_table("XL430-W250")
XL330 = get_table("XL330-M288")
A = {name: XL430[name].address for name in XL430.registers}  # addresses by name (X-series)
OK = dynamixel_sdk.COMM_SUCCESS
TIMEOUT = dynamixel_sdk.COMM_RX_TIMEOUT
if TYPE_CHECKING:
    from dxl_fixtures import EmulatorFixture

    Factory = Callable[..., EmulatorFixture]

# These tests check behaviour, not rate: generous SDK packet timeouts hold on a busy machine.
pytestmark = pytest.mark.usefixtures("generous_sdk_timeouts")


class Bus:
    """A dynamixel-sdk port + packet handler on one emulated bus."""

    def __init__(self, path: str, baud: int = 1_000_000) -> None:
        self.port = dynamixel_sdk.PortHandler(path)
        assert self.port.openPort()
        assert self.port.setBaudRate(baud)
        # As DynamixelBus does: the SDK's receive loop then sleeps in select instead of
        # spinning, which would hold the interpreter lock the emulator threads need.
        self.port.ser.timeout = READ_BLOCK_S
        self.ph = dynamixel_sdk.PacketHandler(2.0)

    def close(self) -> None:
        self.port.closePort()

    def w1(self, sid: int, name: str, value: int) -> tuple[int, int]:
        return self.ph.write1ByteTxRx(self.port, sid, A[name], value)

    def w4(self, sid: int, name: str, value: int) -> tuple[int, int]:
        return self.ph.write4ByteTxRx(self.port, sid, A[name],
                                      value & 0xFFFFFFFF)

    def r1(self, sid: int, name: str) -> tuple[int, int, int]:
        return self.ph.read1ByteTxRx(self.port, sid, A[name])

    def r2(self, sid: int, name: str) -> tuple[int, int, int]:
        return self.ph.read2ByteTxRx(self.port, sid, A[name])

    def r4(self, sid: int, name: str) -> tuple[int, int, int]:
        return self.ph.read4ByteTxRx(self.port, sid, A[name])


@pytest.fixture
def left(dxl_emulator: EmulatorFixture) -> Iterator[Bus]:
    bus = Bus(dxl_emulator.ports["left"])
    yield bus
    bus.close()


def _until(pred: Callable[[], bool], limit_s: float = 5.0) -> bool:
    """Poll ``pred`` until true or ``limit_s`` passes (a bound, not a timing assertion)."""
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


# -- discovery ---------------------------------------------------------------------------------


def test_ping_finds_configured_servos(dxl_emulator: EmulatorFixture) -> None:
    """Each bus answers pings from IDs 1-6 with the right model numbers and nothing else."""
    for bus_name in ("left", "right"):
        bus = Bus(dxl_emulator.ports[bus_name])
        models = {}
        for sid in range(1, 8):
            model, res, err = bus.ph.ping(bus.port, sid)
            if res == OK:
                models[sid] = model
                assert err == 0
            else:
                assert res == TIMEOUT
        bus.close()
        assert models == {1: 1060, 2: 1060, 3: 1200, 4: 1200, 5: 1200, 6: 1200}


def test_broadcast_ping_lists_every_servo(left: Bus) -> None:
    """A broadcast ping returns every servo with model and firmware version."""
    found, res = left.ph.broadcastPing(left.port)
    assert res == OK
    assert {sid: m for sid, (m, _fw) in found.items()} == {1: 1060, 2: 1060, 3: 1200, 4: 1200,
                                                           5: 1200, 6: 1200}
    assert found[1][1] == XL430.firmware_version and found[3][1] == XL330.firmware_version


def test_wrong_baud_rate_hears_nothing(dxl_emulator: EmulatorFixture) -> None:
    """At 57600 bit/s the 1 Mbps servos do not answer (as on a real line)."""
    bus = Bus(dxl_emulator.ports["left"], baud=57600)
    assert bus.ph.ping(bus.port, 1)[1] == TIMEOUT
    bus.close()


# -- read, write and the servo's rules ---------------------------------------------------------


def test_goal_moves_present_position(dxl_emulator: EmulatorFixture, left: Bus) -> None:
    """With torque on, present position moves to the goal and the emulator state agrees."""
    start, res, _ = left.r4(1, "present_position")
    assert res == OK and start == dxl_emulator.servo("left", 1).present_position
    assert left.w1(1, "torque_enable", 1) == (OK, 0)
    target = start + 300
    assert left.w4(1, "goal_position", target) == (OK, 0)
    assert _until(lambda: left.r4(1, "present_position")[0] == target)
    servo = dxl_emulator.servo("left", 1)
    assert servo.torque_enabled and servo.goal_position == target
    assert left.r1(1, "moving")[0] == 0


def test_torque_off_does_not_move(dxl_emulator: EmulatorFixture, left: Bus) -> None:
    """A goal written with torque off leaves the horn where it is (no stale-goal motion)."""
    start = left.r4(2, "present_position")[0]
    assert left.w4(2, "goal_position", start - 200) == (OK, 0)
    time.sleep(0.05)
    assert left.r4(2, "present_position")[0] == start


@pytest.mark.timing
def test_profile_velocity_bounds_the_motion(dxl_emulator: EmulatorFixture, left: Bus) -> None:
    """Between two reads the horn travels no further than profile velocity allows."""
    left.w4(3, "profile_velocity", 20)  # 20 x 0.229 rev/min = 312.6 ticks/s
    left.w1(3, "torque_enable", 1)
    p0 = left.r4(3, "present_position")[0]
    t0 = time.monotonic()
    left.w4(3, "goal_position", p0 - 1000)
    time.sleep(0.2)
    p1 = left.r4(3, "present_position")[0]
    elapsed = time.monotonic() - t0
    v_max = 20 * 0.229 * 4096 / 60.0
    assert p1 < p0
    assert p0 - p1 <= v_max * elapsed + 2
    vel = left.r4(3, "present_velocity")[0]
    assert XL330["present_velocity"].decode(vel) == -20


def test_eeprom_is_locked_while_torque_is_on(left: Bus) -> None:
    """An EEPROM write with torque on gets an access error and changes nothing."""
    assert left.w1(4, "return_delay_time", 7) == (OK, 0)
    assert left.w1(4, "torque_enable", 1) == (OK, 0)
    assert left.w1(4, "return_delay_time", 9) == (OK, ErrorCode.ACCESS)
    assert left.r1(4, "return_delay_time")[0] == 7
    assert left.w1(4, "torque_enable", 0) == (OK, 0)
    assert left.w1(4, "return_delay_time", 0) == (OK, 0)


def test_range_length_and_access_errors(left: Bus) -> None:
    """Out-of-range values, partial registers and read-only registers are refused; a goal
    beyond a limit register gets the data limit error (e-Manual, Protocol 2.0 status packet:
    0x04 "outside the range of the minimum/maximum value", 0x06 "outside of the configured
    Limit value"; X-series Goal Position(116): Min Position Limit(52) ~ Max Position
    Limit(48))."""
    assert left.w4(5, "goal_position", 5000) == (OK, ErrorCode.DATA_LIMIT)  # beyond max limit
    assert left.w4(5, "goal_position", -1) == (OK, ErrorCode.DATA_LIMIT)  # below min limit
    assert left.w1(5, "operating_mode", 2) == (OK, ErrorCode.DATA_RANGE)  # no mode 2
    assert left.w1(1, "operating_mode", 5) == (OK, ErrorCode.DATA_RANGE)  # XL430: no current
    res, err = left.ph.write2ByteTxRx(left.port, 5, A["goal_position"], 100)
    assert (res, err) == (OK, ErrorCode.DATA_LENGTH)
    assert left.w4(5, "present_position", 100) == (OK, ErrorCode.ACCESS)
    assert left.w1(5, "status_return_level", 3) == (OK, ErrorCode.DATA_RANGE)


def test_status_return_level(left: Bus) -> None:
    """Level 1 answers pings and reads but not writes; level 0 answers pings only."""
    assert left.w1(2, "status_return_level", 1) == (OK, 0)
    assert left.w1(2, "led", 1)[0] == TIMEOUT
    assert left.r1(2, "led") == (1, OK, 0)
    assert left.ph.write1ByteTxOnly(left.port, 2, A["status_return_level"], 0) == OK
    time.sleep(0.01)
    assert left.r1(2, "led")[1] == TIMEOUT
    assert left.ph.ping(left.port, 2)[1] == OK


def test_return_delay_and_ids_are_config_values(dxl_emulator: EmulatorFixture, left: Bus) -> None:
    """Servos start with the config's EEPROM (RDT 0, limits, modes, gripper current limit)."""
    cfg = dxl_emulator.config.arms["left"]
    for s in cfg.servos:
        assert left.r1(s.id, "return_delay_time")[0] == 0
        assert left.r4(s.id, "min_position_limit")[0] == s.min_position_ticks
        assert left.r4(s.id, "max_position_limit")[0] == s.max_position_ticks
        assert left.r1(s.id, "operating_mode")[0] == s.mode_value
    current_limit = XL330["current_limit"].address
    assert left.ph.read2ByteTxRx(left.port, 6, current_limit)[0] == cfg.gripper.current_limit


def test_factory_settings_option(dxl_emulator_factory: Factory) -> None:
    """apply_config=False starts with factory EEPROM apart from ID and baud rate."""
    emu = dxl_emulator_factory(apply_config=False)
    bus = Bus(emu.ports["left"])
    assert bus.r1(3, "return_delay_time")[0] == 250
    assert bus.r4(3, "max_position_limit")[0] == 4095
    bus.close()


def test_reg_write_and_action(left: Bus) -> None:
    """A registered write takes effect only on Action."""
    left.ph.regWriteTxRx(left.port, 3, A["led"], 1, [1])
    assert left.r1(3, "registered_instruction")[0] == 1
    assert left.r1(3, "led")[0] == 0
    left.ph.action(left.port, dynamixel_sdk.BROADCAST_ID)
    time.sleep(0.01)
    assert left.r1(3, "led")[0] == 1
    assert left.r1(3, "registered_instruction")[0] == 0


def test_reboot_and_factory_reset(dxl_emulator: EmulatorFixture, left: Bus) -> None:
    """Reboot restores RAM defaults; factory reset (all but ID and baud) restores EEPROM."""
    left.w1(4, "led", 1)
    left.w1(4, "torque_enable", 1)
    assert left.ph.reboot(left.port, 4) == (OK, 0)
    assert left.r1(4, "torque_enable")[0] == 0 and left.r1(4, "led")[0] == 0
    assert left.ph.factoryReset(left.port, 4, 0x02) == (OK, 0)
    assert left.r1(4, "return_delay_time")[0] == 250
    assert left.r4(4, "max_position_limit")[0] == 4095
    assert left.ph.ping(left.port, 4)[1] == OK  # ID and baud kept


# -- group instructions ------------------------------------------------------------------------


def _sync_read(bus: Bus, ids: list[int], fast: bool) -> dict[int, int] | None:
    g = dynamixel_sdk.GroupSyncRead(bus.port, bus.ph, A["present_position"], 4)
    for i in ids:
        g.addParam(i)
    res = g.fastSyncRead() if fast else g.txRxPacket()
    if res != OK:
        return None
    assert all(g.isAvailable(i, A["present_position"], 4) for i in ids)
    return {i: g.getData(i, A["present_position"], 4) for i in ids}


def test_sync_write_then_sync_and_fast_sync_read(dxl_emulator: EmulatorFixture, left: Bus) -> None:
    """Sync write moves all six servos; sync read and fast sync read report the same ticks."""
    ids = [1, 2, 3, 4, 5, 6]
    truth = {i: dxl_emulator.servo("left", i).present_position for i in ids}
    assert _sync_read(left, ids, fast=False) == truth
    assert _sync_read(left, ids, fast=True) == truth
    torque = dynamixel_sdk.GroupSyncWrite(left.port, left.ph, A["torque_enable"], 1)
    goals = dynamixel_sdk.GroupSyncWrite(left.port, left.ph, A["goal_position"], 4)
    targets = {i: truth[i] + (20 if i % 2 else -20) for i in ids}
    for i in ids:
        torque.addParam(i, [1])
        goals.addParam(i, targets[i].to_bytes(4, "little"))
    assert torque.txPacket() == OK
    assert goals.txPacket() == OK
    assert _until(lambda: _sync_read(left, ids, fast=True) == targets)
    assert {i: dxl_emulator.servo("left", i).goal_position for i in ids} == targets


def test_bulk_read_and_write(left: Bus) -> None:
    """Bulk write sets different registers per servo; bulk read and fast bulk read get them."""
    w = dynamixel_sdk.GroupBulkWrite(left.port, left.ph)
    w.addParam(1, A["led"], 1, [1])
    w.addParam(3, A["profile_velocity"], 4, list((77).to_bytes(4, "little")))
    assert w.txPacket() == OK
    for fast in (False, True):
        r = dynamixel_sdk.GroupBulkRead(left.port, left.ph)
        r.addParam(1, A["led"], 1)
        r.addParam(3, A["profile_velocity"], 4)
        assert (r.fastBulkRead() if fast else r.txRxPacket()) == OK
        assert r.getData(1, A["led"], 1) == 1
        assert r.getData(3, A["profile_velocity"], 4) == 77


def test_sync_read_with_missing_id_fails(left: Bus) -> None:
    """A sync read listing an ID nobody has fails as a whole (never a silent zero)."""
    assert _sync_read(left, [1, 2, 9], fast=False) is None
    assert _sync_read(left, [1, 9, 2], fast=True) is None


# -- bus watchdog ------------------------------------------------------------------------------


@pytest.mark.timing
def test_bus_watchdog_expiry_and_clear(dxl_emulator: EmulatorFixture, left: Bus) -> None:
    """After silence longer than the watchdog the servo stops, reads 0xFF, refuses goals and
    has its profile reset to 0 (e-Manual, Bus Watchdog(98), example steps 4-6)."""
    p0 = left.r4(2, "present_position")[0]
    assert left.w4(2, "profile_velocity", 20) == (OK, 0)
    left.w1(2, "torque_enable", 1)
    assert left.w1(2, "bus_watchdog", 2) == (OK, 0)  # 40 ms
    time.sleep(0.15)
    assert dxl_emulator.servo("left", 2).is_watchdog_expired
    assert left.r1(2, "bus_watchdog")[0] == 0xFF
    assert left.r4(2, "profile_velocity")[0] == 0
    assert left.w4(2, "goal_position", p0 + 100) == (OK, ErrorCode.DATA_RANGE)
    assert left.w1(2, "bus_watchdog", 5) == (OK, ErrorCode.DATA_RANGE)
    assert left.w1(2, "bus_watchdog", 0) == (OK, 0)
    assert left.w4(2, "goal_position", p0 + 100) == (OK, 0)
    assert left.r1(2, "torque_enable")[0] == 1


@pytest.mark.timing
def test_watchdog_stops_motion_mid_move(dxl_emulator: EmulatorFixture, left: Bus) -> None:
    """A servo moving slowly toward a far goal stops short of it when the host goes quiet."""
    left.w4(5, "profile_velocity", 10)
    left.w1(5, "torque_enable", 1)
    p0 = left.r4(5, "present_position")[0]
    # Goal first, then the 20 ms watchdog: a stalled test must not let it expire in between.
    assert left.w4(5, "goal_position", p0 + 1500) == (OK, 0)
    left.w1(5, "bus_watchdog", 1)
    time.sleep(0.3)
    servo = dxl_emulator.servo("left", 5)
    assert servo.is_watchdog_expired
    stopped = servo.present_position
    time.sleep(0.05)
    assert servo.present_position == stopped
    assert p0 < stopped < p0 + 1500
    assert servo.goal_position == stopped


@pytest.mark.timing
def test_watchdog_inactive_with_torque_off(dxl_emulator: EmulatorFixture, left: Bus) -> None:
    """With torque off the watchdog does not expire."""
    left.w1(6, "bus_watchdog", 1)
    time.sleep(0.1)
    assert not dxl_emulator.servo("left", 6).is_watchdog_expired
    assert left.r1(6, "bus_watchdog")[0] == 1


# -- faults ------------------------------------------------------------------------------------


def test_fault_spec_parsing() -> None:
    """A SPEC parses into faults; each bad item is named in the error."""
    f = parse_faults("left:3:silent@2.0, left:*:drop=0.05,right:2:overload@3,right:*:crc=0.01")
    assert [(x.bus, x.servo_id, x.kind, x.value, x.at_s) for x in f] == [
        ("left", 3, "silent", None, 2.0), ("left", None, "drop", 0.05, 0.0),
        ("right", 2, "overload", None, 3.0), ("right", None, "crc", 0.01, 0.0)]
    for bad in ("left:3", "left:x:drop=0.1", "left:3:drop", "left:3:drop=2", "left:3:melt@1",
                "left:3:silent", "left:3:silent=1@2", "left:3:crc=0.1@-1", "left:300:drop=0.1"):
        with pytest.raises(ConfigError) as info:
            parse_faults(f"right:1:drop=0.1,{bad}")
        assert bad in str(info.value)
    with pytest.raises(ConfigError, match="middle"):
        Emulator(faults="middle:1:drop=0.1")
    with pytest.raises(ConfigError, match="no servo ID 9"):
        Emulator(faults="left:9:drop=0.1")


def test_drop_fault_loses_replies(dxl_emulator_factory: Factory) -> None:
    """drop=1 on one servo: its reads time out while its neighbours still answer."""
    emu = dxl_emulator_factory(faults="left:3:drop=1.0")
    bus = Bus(emu.ports["left"])
    assert bus.r4(3, "present_position")[1] == TIMEOUT
    assert bus.r4(2, "present_position")[1] == OK
    assert _sync_read(bus, [1, 2, 3], fast=False) is None
    assert emu.emulator.stats()["left"].dropped >= 2
    bus.close()


def test_drop_fault_is_reproducible_with_a_seed(dxl_emulator_factory: Factory) -> None:
    """The same seed drops the same replies of the same request sequence."""
    patterns = []
    for _ in range(2):
        emu = dxl_emulator_factory(faults="right:*:drop=0.5", seed=7)
        bus = Bus(emu.ports["right"])
        patterns.append([bus.ph.ping(bus.port, 1)[1] == OK for _ in range(12)])
        bus.close()
        emu.emulator.stop()
    assert patterns[0] == patterns[1]
    assert any(patterns[0]) and not all(patterns[0])


def test_crc_fault_corrupts_replies(dxl_emulator_factory: Factory) -> None:
    """crc=1 makes every reply of that servo fail the SDK's CRC check."""
    emu = dxl_emulator_factory(faults="right:*:crc=1.0")
    bus = Bus(emu.ports["right"])
    assert bus.ph.ping(bus.port, 1)[1] == dynamixel_sdk.COMM_RX_CORRUPT
    g = dynamixel_sdk.GroupSyncRead(bus.port, bus.ph, A["present_position"], 4)
    g.addParam(1)
    g.addParam(2)
    assert g.fastSyncRead() != OK
    bus.close()


def test_silent_fault(dxl_emulator_factory: Factory) -> None:
    """A servo gone silent stops answering; the rest of the bus carries on."""
    emu = dxl_emulator_factory(faults="left:3:silent@0")
    bus = Bus(emu.ports["left"])
    assert bus.ph.ping(bus.port, 3)[1] == TIMEOUT
    assert bus.ph.ping(bus.port, 4)[1] == OK
    assert emu.servo("left", 3).silent
    bus.close()


def test_silent_fault_at_a_later_time(dxl_emulator_factory: Factory) -> None:
    """silent@T leaves the servo answering before T."""
    emu = dxl_emulator_factory(faults="left:6:silent@30")
    bus = Bus(emu.ports["left"])
    assert bus.ph.ping(bus.port, 6)[1] == OK
    assert not emu.servo("left", 6).silent
    bus.close()


def test_overload_fault(dxl_emulator_factory: Factory) -> None:
    """Overload sets the hardware error and alert bits, drops torque, and locks it until reboot."""
    emu = dxl_emulator_factory(faults="right:2:overload@0")
    bus = Bus(emu.ports["right"])
    _model, res, err = bus.ph.ping(bus.port, 2)
    assert res == OK and err & ALERT_BIT
    assert bus.r1(2, "hardware_error_status")[0] == HardwareError.OVERLOAD
    assert bus.r1(2, "torque_enable")[0] == 0
    res, err = bus.w1(2, "torque_enable", 1)
    assert err == ErrorCode.RESULT_FAIL | ALERT_BIT
    assert not emu.servo("right", 2).torque_enabled
    assert bus.ph.reboot(bus.port, 2)[0] == OK
    assert bus.r1(2, "hardware_error_status") == (0, OK, 0)
    assert bus.w1(2, "torque_enable", 1) == (OK, 0)
    assert bus.ph.ping(bus.port, 1)[2] == 0  # the neighbour never had an alert
    bus.close()


def test_overload_on_a_moving_servo_stops_it(dxl_emulator_factory: Factory) -> None:
    """Torque goes off when the overload strikes, so the servo stops moving."""
    emu = dxl_emulator_factory(faults="left:4:overload@0.3")
    bus = Bus(emu.ports["left"])
    bus.w4(4, "profile_velocity", 10)
    bus.w1(4, "torque_enable", 1)
    p0 = bus.r4(4, "present_position")[0]
    bus.w4(4, "goal_position", p0 + 1500)
    assert _until(lambda: emu.servo("left", 4).hardware_error != 0)
    servo = emu.servo("left", 4)
    stopped = servo.present_position
    time.sleep(0.05)
    assert servo.present_position == stopped < p0 + 1500
    assert not servo.torque_enabled
    bus.close()


# -- ports file and CLI ------------------------------------------------------------------------


def test_ports_file_is_written(dxl_emulator: EmulatorFixture) -> None:
    """The ports file holds {bus: pty path} and the paths are real terminals."""
    data = json.loads(dxl_emulator.ports_file.read_text())
    assert data == dxl_emulator.ports
    assert set(data) == {"left", "right"}
    assert all(os.isatty(os.open(p, os.O_RDWR | os.O_NOCTTY)) for p in data.values())


def test_shared_bus_config_emulates_twelve_servos(dxl_emulator_factory: Factory) -> None:
    """The shared-bus config is one pty with IDs 1-6 and 11-16."""
    emu = dxl_emulator_factory(config=default_config_path().with_name(
        "koch_v1_1_shared_bus.toml"))
    assert list(emu.ports) == ["shared"]
    bus = Bus(emu.ports["shared"])
    ids = [*range(1, 7), *range(11, 17)]
    got = _sync_read(bus, ids, fast=True)
    assert got is not None and set(got) == set(ids)
    bus.close()


def test_cli_starts_writes_ports_and_stops_on_sigterm(tmp_path: Path) -> None:
    """`hs-robot emulate` writes the ports file, answers pings, and exits 0 on SIGTERM."""
    ports_file = tmp_path / "ports.json"
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys; from hs_robot.cli import main; sys.exit(main())",
         "emulate", "--ports-file", str(ports_file)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _until(ports_file.exists, limit_s=30.0), proc.stderr.read() if proc.stderr else ""
        ports = json.loads(ports_file.read_text())
        bus = Bus(ports["right"])
        assert bus.ph.ping(bus.port, 5)[:2] == (1200, OK)
        bus.close()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert ports["left"] in out and ports["right"] in out
    assert not ports_file.exists()  # removed on exit: no stale ports left behind


@pytest.mark.parametrize("duration", ["-1", "nan", "0", "inf"])
def test_cli_refuses_a_duration_that_is_not_a_positive_number(
        duration: str, capsys: pytest.CaptureFixture[str]) -> None:
    """`hs-robot emulate --duration -1` (or nan, 0, inf) exits 2 with one line naming
    --duration, before any pty opens, instead of starting and stopping at once with status 0."""
    from hs_robot.cli import main

    assert main(["emulate", "--duration", duration]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hs-robot: error: --duration") and err.count("\n") == 1


@pytest.mark.parametrize("value", ["-1", "100", "x"])
def test_cli_refuses_an_rt_priority_outside_0_to_99(
        value: str, capsys: pytest.CaptureFixture[str]) -> None:
    """`hs-robot emulate --rt-priority 100` (or -1, x) exits 2 with one line naming the flag,
    before any pty opens."""
    from hs_robot.cli import main

    assert main(["emulate", "--rt-priority", value, "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hs-robot: error: --rt-priority") and err.count("\n") == 1


def test_cli_serves_under_sched_fifo_where_granted(capsys: pytest.CaptureFixture[str]) -> None:
    """`hs-robot emulate --rt-priority 3` says which policy its buses run under (SCHED_FIFO
    where granted, else why not), serves, and leaves the caller's policy as it was."""
    from hs_robot.cli import main
    from hs_robot.realtime import current

    before = current()
    assert main(["emulate", "--rt-priority", "3", "--duration", "0.2", "--threads"]) == 0
    out = capsys.readouterr().out
    assert "scheduling: SCHED_FIFO priority 3" in out or "refused" in out
    assert current() == before


# -- wire-level details ------------------------------------------------------------------------


def test_byte_stuffing_end_to_end(left: Bus) -> None:
    """A value whose bytes contain FF FF FD survives the SDK's stuffing and the emulator's."""
    value = -131073  # little-endian FF FF FD FF
    assert (value & 0xFFFFFFFF).to_bytes(4, "little") == b"\xff\xff\xfd\xff"
    assert left.w4(3, "homing_offset", value) == (OK, 0)
    raw, res, err = left.r4(3, "homing_offset")
    assert (res, err) == (OK, 0)
    assert XL330["homing_offset"].decode(raw) == value


def test_bad_crc_gets_a_crc_error_status(dxl_emulator: EmulatorFixture, left: Bus) -> None:
    """An instruction with a corrupt CRC is answered with error 3 (CRC error)."""
    from hs_robot.dynamixel.protocol import Instruction, PacketParser, build_instruction

    pkt = bytearray(build_instruction(2, Instruction.READ, [132, 0, 4, 0]))
    pkt[-1] ^= 0x01
    left.port.ser.reset_input_buffer()
    left.port.ser.write(bytes(pkt))
    parser = PacketParser()
    got = []
    end = time.monotonic() + 5.0
    while not got and time.monotonic() < end:
        got += parser.feed(left.port.ser.read(64))
        time.sleep(0.002)
    assert got and got[0].is_status and got[0].id == 2 and got[0].error == ErrorCode.CRC
    assert dxl_emulator.emulator.stats()["left"].crc_errors == 1


def test_indirect_data_reads_follow_indirect_addresses(left: Bus) -> None:
    """Indirect Data k reads the byte Indirect Address k points at."""
    ia1, id1 = XL330["indirect_address_1"].address, XL330["indirect_data_1"].address
    target = XL330["present_position"].address
    for k in range(4):
        assert left.ph.write2ByteTxRx(left.port, 4, ia1 + 2 * k, target + k) == (OK, 0)
    direct = left.r4(4, "present_position")[0]
    assert left.ph.read4ByteTxRx(left.port, 4, id1)[0] == direct


# -- the motion model, on a hand-driven clock --------------------------------------------------


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _servo_on_clock(start: int = 2048) -> tuple[EmulatedServo, _Clock]:
    clock = _Clock()
    servo = EmulatedServo(XL330, 1, 3, clock=clock, lock=threading.RLock(), start_ticks=start)
    return servo, clock


def test_trapezoidal_profile_matches_the_kinematics() -> None:
    """With profile velocity and acceleration the horn follows the trapezoid v(t), x(t)."""
    servo, clock = _servo_on_clock()
    pv, pa = 100, 50  # register units
    v = pv * 0.229 * 4096 / 60.0  # ticks/s
    a = pa * 214.577 * 4096 / 3600.0  # ticks/s^2
    for name, value in (("profile_velocity", pv), ("profile_acceleration", pa),
                        ("torque_enable", 1), ("goal_position", 3500)):
        assert servo.write(A[name], XL330[name].encode(value).to_bytes(XL330[name].size,
                                                                        "little"), 0.0) == 0
    t_acc = v / a
    for t in (0.5 * t_acc, t_acc, t_acc + 0.1):
        clock.t = t
        expected = 0.5 * a * t * t if t <= t_acc else 0.5 * a * t_acc**2 + v * (t - t_acc)
        assert servo.present_position - 2048 == pytest.approx(expected, abs=0.02 * expected + 2)
    clock.t = 10.0
    assert servo.present_position == 3500
    assert servo.register("present_velocity") == 0 and servo.register("moving") == 0


def test_unlimited_profile_moves_at_top_speed_without_overshoot() -> None:
    """Without a profile the servo moves at its top speed and lands on the goal, no overshoot."""
    servo, clock = _servo_on_clock(1000)
    top = min(XL330["velocity_limit"].default or 0, 445) * 0.229 * 4096 / 60.0
    servo.write(A["torque_enable"], b"\x01", 0.0)
    servo.write(A["goal_position"], (3000).to_bytes(4, "little"), 0.0)
    positions = []
    for k in range(1, 200):
        clock.t = k * 0.01
        positions.append(servo.present_position)
    assert positions[0] == pytest.approx(1000 + top * 0.01, abs=2)
    assert max(positions) == 3000 and positions[-1] == 3000
    assert positions == sorted(positions)


def test_stale_goal_jump_after_moving_by_hand() -> None:
    """A horn moved by hand with torque off returns to the old goal when torque comes on."""
    servo, clock = _servo_on_clock(2048)
    servo.move_by_hand(2500)
    assert servo.present_position == 2500 and servo.goal_position == 2048
    servo.write(A["torque_enable"], b"\x01", clock.t)
    clock.t = 5.0
    assert servo.present_position == 2048


def test_lazy_motion_matches_motion_advanced_at_every_packet() -> None:
    """A servo whose motion is advanced only when it is written or read follows, within a tick,
    the same trajectory as one advanced every millisecond, goal changes included."""
    def make() -> tuple[EmulatedServo, _Clock]:
        servo, clock = _servo_on_clock()
        for name, value in (("profile_velocity", 100), ("profile_acceleration", 50),
                            ("torque_enable", 1)):
            servo.write(A[name], XL330[name].encode(value).to_bytes(XL330[name].size, "little"),
                        0.0)
        return servo, clock

    eager, eager_clock = make()
    lazy, lazy_clock = make()
    goals = {1: 3000, 137: 2500, 300: 3500, 550: 1000}  # ms -> ticks
    diffs = []
    for ms in range(1, 3001):
        t = ms / 1000.0
        if ms in goals:
            for s in (eager, lazy):
                assert s.write(A["goal_position"], goals[ms].to_bytes(4, "little"), t) == 0
        eager.update(t)
        if ms % 50 == 0:
            eager_clock.t = lazy_clock.t = t
            diffs.append(abs(eager.present_position - lazy.present_position))
    assert lazy.present_position == 1000 and max(diffs) <= 1


def _hand_bus(*rdt: int) -> tuple[EmulatedBus, _Clock]:
    """Servos 1..len(rdt) (XL330, 1 Mbit/s) with those Return Delay Times on a bus with no pty,
    a hand-driven clock and a 1 ms latency timer."""
    clock = _Clock()
    lock = threading.RLock()
    servos = []
    for i, r in enumerate(rdt, start=1):
        s = EmulatedServo(XL330, i, 3, clock=clock, lock=lock, start_ticks=2000 + i)
        s.set_register("return_delay_time", r)
        servos.append(s)
    return EmulatedBus("hand", 1_000_000, servos, lock=lock, clock=clock, t0=0.0,
                       latency_s=1e-3), clock


def _packet(inst: int, params: bytes) -> Packet:
    return PacketParser().feed(build_instruction(0xFE, inst, params))[0]


def test_reply_time_counts_from_the_instruction_arrival() -> None:
    """A fast sync read right behind a sync write is answered at arrival + the write's, the
    read's and the reply's wire time + return delays + latency timer, whatever the clock reads
    while the emulator works (its processing is absorbed, not added)."""
    bus, clock = _hand_bus(0, 0, 0, 0, 0, 0)
    ids = bytes(range(1, 7))
    write = _packet(Instruction.SYNC_WRITE, struct.pack("<HH", A["goal_position"], 4)
                    + b"".join(bytes((i,)) + struct.pack("<i", 2000 + i) for i in ids))
    read = _packet(Instruction.FAST_SYNC_READ, struct.pack("<HH", A["present_position"], 4)
                   + ids)
    assert len(write.raw) == 14 + 5 * 6 and len(read.raw) == 14 + 6
    clock.t = 99.0  # the emulator's own time does not enter the schedule
    assert bus.schedule(write, 10.0, 1_000_000)[0] == b""
    reply, deliver = bus.schedule(read, 10.0001, 1_000_000)
    assert len(reply) == 8 + 8 * 6
    assert deliver == pytest.approx(10.0 + (44 + 20 + 56) * 10e-6 + 1e-3, abs=1e-9)
    # On an idle bus the read waits for nothing but itself; each reply adds its return delay.
    slow, _ = _hand_bus(0, 250, 0, 0, 0, 0)
    reply, deliver = slow.schedule(read, 20.0, 1_000_000)
    assert deliver == pytest.approx(20.0 + (20 + 56) * 10e-6 + 500e-6 + 1e-3, abs=1e-9)
    sync = _packet(Instruction.SYNC_READ, read.params)
    reply, deliver = slow.schedule(sync, 30.0, 1_000_000)
    assert len(reply) == 6 * 15
    assert deliver == pytest.approx(30.0 + (20 + 90) * 10e-6 + 500e-6 + 1e-3, abs=1e-9)


def test_emulator_can_serve_a_subset_of_buses() -> None:
    """``buses=`` emulates only the named buses of the config; an unknown name is refused."""
    with Emulator(buses=["right"]) as emu:
        assert list(emu.ports) == ["right"]
        bus = Bus(emu.ports["right"])
        assert bus.ph.ping(bus.port, 2)[:2] == (1060, OK)
        bus.close()
    with pytest.raises(UnknownNameError):
        Emulator(buses=["middle"])


def test_emulator_processes_serve_every_bus_in_its_own_process() -> None:
    """One process per bus: both buses answer through the SDK with faults applied per bus,
    their counters and CPU time are readable while running and after stop."""
    with pytest.raises(ConfigError, match="middle"):
        EmulatorProcesses(faults="middle:1:drop=0.1")  # refused before any process starts
    emu = EmulatorProcesses(faults="left:3:drop=1.0", seed=0)
    ports = emu.start()
    try:
        assert set(ports) == {"left", "right"} and emu.running
        left, right = Bus(ports["left"]), Bus(ports["right"])
        assert _sync_read(right, [1, 2, 3, 4, 5, 6], fast=True) is not None
        assert left.r4(3, "present_position")[1] == TIMEOUT
        assert left.r4(2, "present_position")[1] == OK
        left.close()
        right.close()
        live = emu.stats()
        assert live["left"].dropped >= 1 and live["right"].dropped == 0
        assert live["right"].packets >= 1 and all(c > 0 for c in emu.cpu_s().values())
        # Every reply written is counted with how late it left (never early: >= 0).
        assert live["right"].replies_written >= 1
        assert live["right"].reply_late_s >= 0.0
        assert 0.0 <= live["right"].reply_late_max_s <= live["right"].reply_late_s
    finally:
        emu.stop()
    assert not emu.running and emu.stats()["left"].packets >= live["left"].packets


def test_bus_sync_write_sends_the_sdk_group_sync_write_bytes() -> None:
    """DynamixelBus.sync_write (which builds its packet itself, for speed) puts on the line
    exactly the packet the SDK's GroupSyncWrite sends for the same goals, and stuffs a goal
    whose bytes hold FF FF FD as Protocol 2.0 requires."""
    master, slave = os.openpty()
    try:
        os.set_blocking(master, False)
        path = os.ttyname(slave)
        servos = [s for _, s in load_firmware_config(None).servos_on_bus("left")]
        bus = DynamixelBus(BusConfig(name="left", port=path, baud=1_000_000), servos)

        def sent() -> bytes:
            time.sleep(0.05)
            return os.read(master, 4096)

        goals = {1: 2048, 2: -5, 3: 0, 4: 4095, 5: 1, 6: 0x7FFFFFFF}
        bus.open()
        bus.sync_write("goal_position", goals)
        ours = sent()
        stuffed = {**goals, 2: -131073}  # little-endian FF FF FD FF
        bus.sync_write("goal_position", stuffed)
        ours_stuffed = sent()
        bus.close()
        port = dynamixel_sdk.PortHandler(path)
        assert port.openPort() and port.setBaudRate(1_000_000)
        group = dynamixel_sdk.GroupSyncWrite(port, dynamixel_sdk.PacketHandler(2.0),
                                             A["goal_position"], 4)
        for i, v in goals.items():
            group.addParam(i, list((v & 0xFFFFFFFF).to_bytes(4, "little")))
        assert group.txPacket() == OK
        theirs = sent()
        port.closePort()
    finally:
        os.close(master)
        os.close(slave)
    assert ours == theirs
    pkt = PacketParser().feed(ours_stuffed)[0]
    assert pkt.crc_ok and b"\xff\xff\xfd\xfd" in ours_stuffed[7:]
    assert pkt.params == struct.pack("<HH", A["goal_position"], 4) + b"".join(
        bytes((i,)) + (v & 0xFFFFFFFF).to_bytes(4, "little") for i, v in stuffed.items())
    # 2- and 1-byte registers (signed values in two's complement) through the same packing.
    for name, size, values in (("goal_pwm", 2, {1: -885, 2: 0, 3: 885}), ("led", 1, {1: 1, 3: 0})):
        params = bus.sync_write_packet(name, values)
        got = PacketParser().feed(params)[0].params
        mask = (1 << (8 * size)) - 1
        assert got == struct.pack("<HH", A[name], size) + b"".join(
            bytes((i,)) + (v & mask).to_bytes(size, "little") for i, v in values.items())


def test_spin_wait_never_hands_a_reply_over_early() -> None:
    """With ``spin_wait`` a bus returns from waiting for a reply's time at that time or later,
    never before, and its sleep margin stays inside its bounds, whatever the scheduler does."""
    bus = EmulatedBus("spin", 1_000_000, [], lock=threading.RLock(), clock=time.monotonic,
                      t0=0.0, latency_s=1e-3, spin_wait=True)
    plain = EmulatedBus("plain", 1_000_000, [], lock=threading.RLock(), clock=time.monotonic,
                        t0=0.0, latency_s=1e-3)
    for b in (bus, plain):
        for k in range(60):
            deliver = time.monotonic() + (k % 4) * 250e-6
            late = b._wait_until(deliver)
            assert time.monotonic() >= deliver and late >= 0.0
    assert 0.0 <= bus._margin_s <= 300e-6
