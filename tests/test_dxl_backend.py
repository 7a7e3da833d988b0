"""The Dynamixel backend driving the real dynamixel-sdk against the emulator on real ptys."""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from dxl_fixtures import TEST_LATENCY_TIMER_MS, relaxed_config, relaxed_config_text

from hs_robot.arm import ArmModel
from hs_robot.dynamixel.backend import DynamixelBackend
from hs_robot.dynamixel.config import ServoConfig, default_config_path, load_firmware_config
from hs_robot.dynamixel.health import hardware_error_text
from hs_robot.dynamixel.settings import DynamixelOptions
from hs_robot.errors import BackendError, ConfigError, HardwareFaultError, TorqueDisabledError
from hs_robot.hal import Hal, make_backend
from hs_robot.realtime import current

if TYPE_CHECKING:
    from dxl_fixtures import EmulatorFixture

    Factory = Callable[..., EmulatorFixture]

ARMS = ("left", "right")


def _arms() -> dict[str, ArmModel]:
    return {name: ArmModel.default() for name in ARMS}


def _backend(emu: EmulatorFixture, config: str | Path | None = None,
             **options: Any) -> DynamixelBackend:
    """A backend on the emulator's ports, with the config it emulates unless one is given (the
    fixtures' configs are relaxed for a busy machine)."""
    return DynamixelBackend(_arms(), DynamixelOptions(
        config=config or emu.config_path, ports_file=emu.ports_file, **options))


def _variant(tmp_path: Path, replacements: list[tuple[str, str]], name: str = "cfg.toml") -> Path:
    """A copy of the default config, relaxed for a busy machine, with text replaced (each
    replacement must apply once)."""
    text = relaxed_config_text(default_config_path().read_text())
    for old, new in replacements:
        assert text.count(old) >= 1, old
        text = text.replace(old, new, 1)
    path = tmp_path / name
    path.write_text(text)
    return path


def _cycle_until_fault(backend: DynamixelBackend, max_s: float = 20.0) -> HardwareFaultError:
    """Run read/write cycles (health every 0.25 s) until a HardwareFaultError; fail if none."""
    hal = Hal(backend, 1.0 / 60.0)
    end = time.monotonic() + max_s
    next_health = 0.0
    while time.monotonic() < end:
        try:
            q = hal.read()
            hal.send(q)
            if time.monotonic() >= next_health:
                backend.health()
                next_health = time.monotonic() + 0.25
        except HardwareFaultError as exc:
            return exc
        time.sleep(0.002)
    pytest.fail("no HardwareFaultError although a fault was injected")


def _torque_off_where_answering(emu: EmulatorFixture) -> list[str]:
    """Labels of servos that still answer and still have torque on (should be empty)."""
    return [s.label for _, s in emu.emulator.servos() if not s.silent and s.torque_enabled]


def test_registry_builds_the_dynamixel_backend(dxl_emulator: EmulatorFixture) -> None:
    """The HAL registry entry "dynamixel" builds this backend with config and ports file."""
    b = make_backend("dynamixel", _arms(), ports_file=dxl_emulator.ports_file)
    assert isinstance(b, DynamixelBackend)
    assert b.realtime and b.name == "dynamixel"
    assert set(b.config.buses) == {"left", "right"}
    assert b.config.buses["left"].port == dxl_emulator.ports["left"]


def test_bumpless_start_ignores_a_stale_goal(dxl_emulator: EmulatorFixture) -> None:
    """A stale Goal Position left in RAM does not make any servo move at connect: goal = present
    is written before torque comes on, and every servo ends with torque on holding still."""
    emu = dxl_emulator
    before = {}
    for bus, s in emu.emulator.servos():
        before[(bus, s.id)] = s.present_position
        s.set_register("goal_position", s.present_position + 400)  # what torque-on would chase
    backend = _backend(emu)
    backend.connect()
    try:
        time.sleep(0.2)  # give a wrongly ordered start the time to move
        for bus, s in emu.emulator.servos():
            assert s.torque_enabled
            assert s.goal_position == before[(bus, s.id)]
            assert abs(s.present_position - before[(bus, s.id)]) <= 1
    finally:
        backend.disconnect()


def test_read_matches_servo_ticks_and_write_reaches_the_servos(
        dxl_emulator: EmulatorFixture) -> None:
    """Through the Hal, measured angles are the servos' ticks converted by the config, and a
    sent target becomes each servo's Goal Position and then its position."""
    emu = dxl_emulator
    backend = _backend(emu)
    cfg = backend.config
    with backend:
        hal = Hal(backend, 1.0 / 60.0)
        q = hal.read()
        for arm in ARMS:
            for k, s in enumerate(cfg.arms[arm].joints):
                ticks = emu.servo(cfg.arms[arm].bus, s.id).present_position
                assert q[arm][k] == s.ticks_to_rad(ticks)  # the same arithmetic, exactly
        target = {arm: q[arm] + np.array([0.05, -0.05, 0.05, -0.05, 0.05]) for arm in ARMS}
        sent = hal.send(target)  # 0.05 rad is within one 60 Hz step of every joint
        np.testing.assert_allclose(sent["left"], target["left"])
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            reached = hal.read()
            if all(np.abs(reached[a] - target[a]).max() < 2e-3 for a in ARMS):
                break
            hal.send(target)
            time.sleep(0.01)
        for arm in ARMS:
            for k, s in enumerate(cfg.arms[arm].joints):
                servo = emu.servo(cfg.arms[arm].bus, s.id)
                assert servo.goal_position == s.rad_to_ticks(target[arm][k])
            np.testing.assert_allclose(reached[arm], target[arm], atol=2e-3)


def test_direction_and_offset_are_applied(dxl_emulator_factory: Factory,
                                          tmp_path: Path) -> None:
    """A servo mounted reversed with a zero offset reads and writes through its config's
    mapping: +rad on the joint is -ticks on the servo, around 2048 + offset."""
    path = _variant(tmp_path, [
        ("[arm.left.joint.elbow_flex]\nid = 3\n",
         "[arm.left.joint.elbow_flex]\nid = 3\ndirection = -1\nzero_offset_ticks = 120\n"),
    ])
    emu = dxl_emulator_factory(config=path)
    backend = _backend(emu, config=path)
    s = backend.config.arms["left"].joints[2]
    assert s.direction == -1 and s.zero_offset_ticks == 120
    with backend:
        q = backend.read_positions()["left"]
        servo = emu.servo("left", 3)
        assert q[2] == pytest.approx(-(servo.present_position - 2048 - 120) * 2 * math.pi / 4096)
        target = backend.read_positions()
        target["left"][2] += 0.02
        backend.write_targets(target)
        backend.read_positions()  # the write is in flight until the next bus call
        assert servo.goal_position == s.rad_to_ticks(target["left"][2])
        assert servo.goal_position < round(2048 + 120 - q[2] * 4096 / (2 * math.pi))


def test_goal_ticks_are_the_config_mapping_clamped() -> None:
    """The goal the backend sends, ServoConfig.goal_ticks, is exactly rad_to_ticks clamped into
    the servo's position limits, for both directions and several offsets, and reading the
    ticks back gives the mapping's angle."""
    rng = np.random.default_rng(0)
    for direction in (1, -1):
        for offset in (-300, 0, 7, 511):
            s = ServoConfig(joint="j", id=1, model="XL430-W250", direction=direction,
                            zero_offset_ticks=offset, min_position_ticks=200,
                            max_position_ticks=3900)
            for rad in rng.uniform(-3.5, 3.5, 200):
                t = s.goal_ticks(float(rad))
                assert t == min(max(s.rad_to_ticks(float(rad)), 200), 3900)
                # The compiled conversion the backend's cycle inlines gives the same ticks.
                c, d, per_rad, lo, hi = s.tick_scale
                assert min(max(round(c + d * float(rad) * per_rad), lo), hi) == t
                assert d * (t - c) / per_rad == s.ticks_to_rad(t)
                expected = direction * (t - 2048 - offset) * 2 * math.pi / 4096
                assert s.ticks_to_rad(t) == pytest.approx(expected, abs=1e-12)


def test_missing_id_names_it_and_what_answered(dxl_emulator: EmulatorFixture,
                                               tmp_path: Path) -> None:
    """A configured ID that does not answer is a BackendError that lists it and what a
    broadcast ping found instead."""
    path = _variant(tmp_path, [("[arm.left.joint.shoulder_pan]\nid = 1\n",
                                "[arm.left.joint.shoulder_pan]\nid = 9\n")])
    backend = _backend(dxl_emulator, config=path)
    with pytest.raises(BackendError) as info:
        backend.connect()
    msg = str(info.value)
    assert "IDs [9]" in msg and "shoulder_pan" in msg
    assert "ID 1 (XL430-W250)" in msg and "ID 6 (XL330-M288)" in msg
    assert "servo scan" in msg
    # Nothing is left on: the right bus had connected fine and was released.
    assert not any(s.torque_enabled for _, s in dxl_emulator.emulator.servos())


def test_wrong_model_is_refused(dxl_emulator: EmulatorFixture, tmp_path: Path) -> None:
    """A servo of another model than configured is a BackendError naming both models."""
    path = _variant(tmp_path, [("[arm.right.joint.elbow_flex]\nid = 3\nmodel = \"XL330-M288\"",
                                "[arm.right.joint.elbow_flex]\nid = 3\nmodel = \"XM430-W350\"")])
    backend = _backend(dxl_emulator, config=path)
    with pytest.raises(BackendError, match=r"expected XM430-W350, found XL330-M288"):
        backend.connect()


def test_unchanged_eeprom_is_required(dxl_emulator_factory: Factory) -> None:
    """Servos with factory EEPROM settings are refused at connect with the differences and the
    command that fixes them."""
    emu = dxl_emulator_factory(apply_config=False)
    backend = _backend(emu)
    with pytest.raises(BackendError, match=r"return_delay_time = 250, config says 0.*"
                                           r"servo apply"):
        backend.connect()


def test_a_port_that_cannot_open_fails_loudly(tmp_path: Path) -> None:
    """A port that does not exist is a BackendError naming it; there is no fallback."""
    ports = tmp_path / "ports.json"
    ports.write_text(json.dumps({"left": str(tmp_path / "nope0"),
                                 "right": str(tmp_path / "nope1")}))
    backend = DynamixelBackend(_arms(), DynamixelOptions(ports_file=ports))
    with pytest.raises(BackendError, match="cannot open"):
        backend.connect()


def test_unknown_option_and_arm_are_config_errors(dxl_emulator: EmulatorFixture) -> None:
    """Misspelt options and arms the config does not have are refused when building; the valid
    options listed are the typed ones (no internal sdk or seed)."""
    with pytest.raises(ConfigError, match="unknown option") as info:
        make_backend("dynamixel", _arms(), ports_file=dxl_emulator.ports_file, retrys=2)
    assert "retries" in str(info.value) and "sdk" not in str(info.value)
    assert "seed" not in str(info.value)
    with pytest.raises(ConfigError, match="no servos configured for arm 'middle'"):
        DynamixelBackend({"middle": ArmModel.default()},
                         DynamixelOptions(ports_file=dxl_emulator.ports_file))


@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        ({"retries": 21}, r"retries: must be an integer in \[0, 20\], got 21"),
        ({"retries": True}, "retries"),
        ({"health_period_s": 0.0}, "health_period_s: must be > 0 s"),
        ({"latency_timer_ms": 300}, r"latency_timer_ms: must be in \(0, 255\] ms"),
        ({"fast_sync_read": "yes"}, "fast_sync_read: must be true, false or unset"),
        ({"verify_eeprom": 1}, "verify_eeprom: must be true or false"),
        ({"gripper_positions": {"left": math.nan}}, "gripper_positions.left: must be a finite"),
        ({"rt_priority": 100}, r"rt_priority: must be an integer in \[0, 99\]"),
    ],
)
def test_options_are_validated_when_built(spec: dict[str, Any], needle: str) -> None:
    """DynamixelOptions refuses out-of-range or mistyped values, naming the backend, the
    field and the valid range."""
    with pytest.raises(ConfigError, match=needle) as info:
        DynamixelOptions(**spec)
    assert str(info.value).startswith("backend dynamixel: ")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_FIFO is Linux's")
def test_rt_priority_holds_sched_fifo_from_connect_to_disconnect(
        dxl_emulator: EmulatorFixture) -> None:
    """With rt_priority the thread that connects, and the bus threads it starts, run under
    SCHED_FIFO until disconnect where the system grants it (else the normal policy, with the
    reason in the report); after disconnect the thread has its policy back."""
    before = current()
    backend = _backend(dxl_emulator, rt_priority=9)
    with Hal(backend, 1.0 / 60.0) as hal:
        hal.send(hal.read())
        s = backend.report()["dynamixel"]["scheduling"]
        assert s["requested_priority"] == 9
        if s["granted"]:
            assert current().policy == "SCHED_FIFO" and current().priority == 9
            bus_threads = [t for t in threading.enumerate() if t.name.startswith("dxl-")
                           and not t.name.startswith("dxl-emulator") and t.native_id]
            for t in bus_threads:
                assert os.sched_getscheduler(t.native_id) == os.SCHED_FIFO
        else:
            assert current() == before and s["note"]
    assert current() == before
    assert backend.report()["dynamixel"]["scheduling"] == s  # still in the final report


def test_options_typed_or_through_the_registry_build_the_same_backend(
        dxl_emulator: EmulatorFixture) -> None:
    """Typed options and the same options as registry keywords give equal options; the SDK is a
    keyword-only dependency, not an option."""
    typed = DynamixelBackend(_arms(), DynamixelOptions(ports_file=dxl_emulator.ports_file,
                                                       retries=5), sdk=None)
    keywords = make_backend("dynamixel", _arms(), ports_file=dxl_emulator.ports_file, retries=5)
    assert typed.options == keywords.options
    assert isinstance(keywords, DynamixelBackend) and keywords.retries == 5
    with pytest.raises(ConfigError, match="unknown option"):
        make_backend("dynamixel", _arms(), sdk_bundle=None)
    with pytest.raises(TypeError):
        DynamixelBackend(_arms(), DynamixelOptions(), retries=2)  # type: ignore[call-arg]


#: The Bus Watchdog of the watchdog tests [ms]: long against a stalled test between two packets,
#: short enough to wait out.
WATCHDOG_TEST_MS = 500


@pytest.mark.timing
def test_watchdog_is_armed_and_its_expiry_is_a_fault(dxl_emulator_factory: Factory) -> None:
    """After the first cycle every servo's Bus Watchdog holds the configured value; when the
    host then falls silent beyond it, the next health poll raises a HardwareFaultError."""
    emu = dxl_emulator_factory(watchdog_ms=WATCHDOG_TEST_MS)
    backend = _backend(emu)
    with backend:
        for _, s in emu.emulator.servos():
            assert s.watchdog == 0  # cleared at connect
        backend.write_targets(backend.read_positions())
        backend.read_positions()
        cfg = {(b, s.id): s.bus_watchdog for b in ARMS for _, s in backend.config.servos_on_bus(b)}
        for bus, s in emu.emulator.servos():
            assert s.watchdog == cfg[(bus, s.id)] == WATCHDOG_TEST_MS // 20
        time.sleep(2.0 * WATCHDOG_TEST_MS / 1000.0)  # silence well beyond the watchdog
        with pytest.raises(HardwareFaultError, match="Bus Watchdog expired"):
            backend.health()


def test_gripper_is_held_not_driven(dxl_emulator: EmulatorFixture) -> None:
    """The gripper is not in the chain: its goal stays at its start position while the arm
    moves, or at the configured position when one is given."""
    emu = dxl_emulator
    grip_start = emu.servo("left", 6).present_position
    with _backend(emu) as backend:
        hal = Hal(backend, 1.0 / 60.0)
        q = hal.read()
        assert set(q) == set(ARMS) and q["left"].shape == (5,)
        for _ in range(5):
            hal.send({a: v + 0.01 for a, v in q.items()})
            q = hal.read()
        assert emu.servo("left", 6).goal_position == grip_start
    with _backend(emu, gripper_positions={"right": 0.5}) as backend:
        s = backend.config.arms["right"].gripper
        assert emu.servo("right", 6).goal_position == s.rad_to_ticks(0.5)


def test_safe_stop_turns_torque_off_and_hold_keeps_it(dxl_emulator_factory: Factory,
                                                      tmp_path: Path) -> None:
    """safe_stop switches torque off on a torque_off arm and keeps a hold arm's torque on with
    goal = present and the watchdog cleared; afterwards goals are refused."""
    path = _variant(tmp_path, [('[arm.right]\nbus = "right"\nsafe_stop = "torque_off"',
                                '[arm.right]\nbus = "right"\nsafe_stop = "hold"')])
    emu = dxl_emulator_factory(config=path)
    backend = _backend(emu, config=path)
    backend.connect()
    try:
        backend.write_targets(backend.read_positions())
        backend.read_positions()
        backend.safe_stop()
        for _, s in emu.emulator.servos("left"):
            assert not s.torque_enabled
        for _, s in emu.emulator.servos("right"):
            assert s.torque_enabled
            assert abs(s.goal_position - s.present_position) <= 1
            assert s.watchdog == 0
        with pytest.raises(TorqueDisabledError):
            backend.write_targets(backend.read_positions())
    finally:
        backend.disconnect()


def test_disconnect_after_a_normal_end_leaves_torque_off(dxl_emulator: EmulatorFixture) -> None:
    """Disconnecting without a fault still brings every servo to torque off, and a second
    disconnect is harmless."""
    backend = _backend(dxl_emulator)
    backend.connect()
    backend.write_targets(backend.read_positions())
    backend.disconnect()
    backend.disconnect()
    assert not any(s.torque_enabled for _, s in dxl_emulator.emulator.servos())
    stats = backend.report()["dynamixel"]["buses"]
    assert set(stats) == {"left", "right"} and stats["left"]["read_failures"] == 0


FAULT_AT_S = 1.5


@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        (f"left:3:silent@{FAULT_AT_S}", "IDs [3] do not answer"),
        (f"right:2:overload@{FAULT_AT_S}", "overload"),
        (f"left:*:drop=0.95@{FAULT_AT_S}", "failed after 4 attempts"),
        (f"right:*:crc=0.95@{FAULT_AT_S}", "failed after 4 attempts"),
    ],
)
def test_each_injected_fault_ends_in_a_fault_and_a_safe_stop(
        dxl_emulator_factory: Factory, spec: str, needle: str) -> None:
    """An injected fault makes a cycle raise HardwareFaultError with a clear message, and the
    safe stop then leaves torque off on every servo that still answers."""
    emu = dxl_emulator_factory(faults=spec)
    backend = _backend(emu)
    backend.connect()
    assert emu.emulator.elapsed() < FAULT_AT_S, "connect took longer than the fault's delay"
    try:
        exc = _cycle_until_fault(backend)
        assert needle in str(exc)
        assert "bus" in str(exc)
        try:
            backend.safe_stop()
        except HardwareFaultError as stop_exc:  # the silent servo cannot be reached
            assert "silent" in spec or "drop" in spec or "crc" in spec, stop_exc
        assert _torque_off_where_answering(emu) == []
    finally:
        backend.disconnect()


def test_small_drop_rates_are_absorbed_by_retries(dxl_emulator_factory: Factory) -> None:
    """With 1 % of replies lost on every servo, reads succeed through retries: retries are
    counted, no read fails, and no value is a silent zero."""
    emu = dxl_emulator_factory(faults="left:*:drop=0.01,right:*:drop=0.01")
    with _backend(emu) as backend:
        hal = Hal(backend, 1.0 / 60.0)
        for _ in range(250):
            q = hal.read()
            assert all(np.isfinite(v).all() and np.abs(v).max() < 3.2 for v in q.values())
            hal.send(q)
        stats = backend.bus_stats()
    assert sum(s["read_retries"] for s in stats.values()) > 0
    assert all(s["read_failures"] == 0 for s in stats.values())


def test_hardware_error_bits_are_named() -> None:
    """Hardware Error Status bits are decoded into their e-manual names."""
    assert hardware_error_text(0x20) == "overload"
    assert hardware_error_text(0x05) == "input voltage, overheating"
    assert "unknown bits 0x02" in hardware_error_text(0x02)


def test_handshake_cli_against_the_emulator_has_the_mock_report_keys(
        dxl_emulator: EmulatorFixture, tmp_path: Path) -> None:
    """`hs-robot handshake --backend dynamixel --ports-file P` completes against the emulator
    and its report has every key of a mock run's report (plus the bus figures)."""
    from hs_robot.cli import main

    mock_report, dxl_report = tmp_path / "mock.json", tmp_path / "dxl.json"
    assert main(["handshake", "--shakes", "1", "--report", str(mock_report)]) == 0
    code = main(["handshake", "--backend", "dynamixel", "--shakes", "1", "--ports-file",
                 str(dxl_emulator.ports_file), "--config", str(dxl_emulator.config_path),
                 "--report", str(dxl_report)])
    assert code == 0
    mock = json.loads(mock_report.read_text())
    dxl = json.loads(dxl_report.read_text())
    assert dxl["outcome"] == mock["outcome"] and dxl["fault"] is None
    assert set(mock) <= set(dxl)
    assert set(dxl) - set(mock) == {"dynamixel"}
    assert dxl["dynamixel"]["buses"]["left"]["read_failures"] == 0
    assert not any(s.torque_enabled for _, s in dxl_emulator.emulator.servos())


def test_handshake_cli_fault_exits_1_after_safe_stop(dxl_emulator_factory: Factory,
                                                     tmp_path: Path) -> None:
    """A servo going silent mid-run ends the handshake with exit status 1, an "aborted" report
    naming the fault, and torque off on every servo that still answers."""
    from hs_robot.cli import main

    emu = dxl_emulator_factory(faults="right:4:silent@2.0")
    report = tmp_path / "r.json"
    code = main(["handshake", "--backend", "dynamixel", "--shakes", "3", "--ports-file",
                 str(emu.ports_file), "--config", str(emu.config_path), "--report", str(report)])
    assert code == 1
    r = json.loads(report.read_text())
    assert r["outcome"] == "aborted"
    assert "HardwareFaultError" in r["fault"] and "IDs [4] do not answer" in r["fault"]
    assert _torque_off_where_answering(emu) == []


def test_default_config_loads_for_the_backend() -> None:
    """The default firmware config describes both arms with five chain servos and a gripper."""
    cfg = load_firmware_config()
    for arm in ARMS:
        assert len(cfg.arms[arm].joints) == 5
        assert cfg.arms[arm].gripper.joint == "gripper"


def test_latency_timer_is_read_through_by_id_links(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """The adapter's latency timer is read from sysfs for the ttyUSB device a /dev/serial/by-id
    link points to, and the advice names that file and the 1 ms setting."""
    from hs_robot.dynamixel import latency as bus_module

    dev = tmp_path / "ttyUSB7"
    dev.write_text("")
    link = tmp_path / "usb-FTDI_USB__-__Serial_Converter_X-if00-port0"
    link.symlink_to(dev)
    sysfs = tmp_path / "sys"
    (sysfs / "ttyUSB7").mkdir(parents=True)
    (sysfs / "ttyUSB7" / "latency_timer").write_text("16\n")
    monkeypatch.setattr(bus_module, "_SYSFS_USB_SERIAL", sysfs)
    assert bus_module.read_usb_latency_timer_ms(str(link)) == 16
    advice = bus_module.latency_timer_advice(str(link))
    assert str(sysfs / "ttyUSB7" / "latency_timer") in advice and "echo 1" in advice
    assert bus_module.read_usb_latency_timer_ms("/dev/pts/3") is None


def test_sdk_timeouts_assume_the_slowest_latency_timer(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        caplog: pytest.LogCaptureFixture) -> None:
    """The latency the SDK's packet timeouts assume (its module-level LATENCY_TIMER, not the
    package's copy): 4 ms on a pseudo-terminal, the config's latency_timer_ms where a bus states
    one, the SDK's stock 16 ms where nothing is known, the option's value when given, and the
    timer sysfs reports, with a warning saying how to set 1 ms at the factory 16 ms."""
    import dynamixel_sdk.port_handler as port_handler

    from hs_robot.dynamixel import connect
    from hs_robot.dynamixel.bus import DynamixelBus
    from hs_robot.dynamixel.sdk import load_sdk
    from hs_robot.dynamixel.worker import BusWorker, Slot

    sdk = load_sdk()
    monkeypatch.setattr(port_handler, "LATENCY_TIMER", port_handler.LATENCY_TIMER)

    def assumed(config: Path, ports: dict[str, str], option: float | None = None) -> float:
        cfg = load_firmware_config(config).with_ports(ports)
        workers = {}
        for name, bc in cfg.buses.items():
            slots = [Slot(arm, None, s) for arm, s in cfg.servos_on_bus(name)]
            workers[name] = BusWorker(DynamixelBus(bc, [sl.servo for sl in slots], sdk), slots)
        ms = connect.set_sdk_latency(sdk, workers, option)
        assert ms == port_handler.LATENCY_TIMER
        return ms

    ptys = {"left": "/dev/pts/8", "right": "/dev/pts/9"}
    relaxed = tmp_path / "relaxed.toml"
    relaxed.write_text(relaxed_config_text(default_config_path().read_text()))
    assert assumed(default_config_path(), ptys) == 4.0
    assert assumed(relaxed, ptys) == TEST_LATENCY_TIMER_MS
    assert assumed(default_config_path(), {"left": "/dev/ttyACM0", "right": "COM3"}) == 16.0
    assert assumed(default_config_path(), ptys, option=1) == 1.0
    monkeypatch.setattr(connect, "read_usb_latency_timer_ms", lambda p: 16)
    with caplog.at_level("WARNING"):
        assert assumed(relaxed, ptys) == 16.0  # what sysfs reads beats the config's statement
    warned = [r.getMessage() for r in caplog.records if "latency timer" in r.getMessage()]
    assert len(warned) == 2 and "16 ms" in warned[0] and "to 1 ms" in warned[0]


def test_connect_sets_the_sdk_latency_and_disconnect_restores_it(
        dxl_emulator: EmulatorFixture) -> None:
    """Connecting sets the SDK's process-wide packet-timeout latency for its buses, reported in
    the bus stats, and disconnecting puts the previous value back."""
    import dynamixel_sdk.port_handler as port_handler

    before = port_handler.LATENCY_TIMER
    with _backend(dxl_emulator) as backend:
        assert port_handler.LATENCY_TIMER == TEST_LATENCY_TIMER_MS
        stats = backend.bus_stats()["left"]
        assert stats["sdk_latency_timer_ms"] == TEST_LATENCY_TIMER_MS
        assert stats["usb_latency_timer_ms"] is None  # a pty has no sysfs timer
    assert before == port_handler.LATENCY_TIMER


@pytest.mark.timing
def test_an_expired_watchdog_from_an_earlier_session_is_cleared(
        dxl_emulator_factory: Factory, tmp_path: Path) -> None:
    """After a session whose host went silent (watchdog expired, goals refused), the next
    connect clears the watchdog and runs normally."""
    emu = dxl_emulator_factory(watchdog_ms=WATCHDOG_TEST_MS)
    (tmp_path / "next").mkdir()
    next_session = relaxed_config(None, tmp_path / "next")  # the usual long watchdog
    with _backend(emu) as backend:
        backend.write_targets(backend.read_positions())
        backend.read_positions()
        time.sleep(2.0 * WATCHDOG_TEST_MS / 1000.0)  # silence well beyond the watchdog
        assert all(s.is_watchdog_expired for _, s in emu.emulator.servos())
    with _backend(emu, config=next_session) as backend:
        assert not any(s.is_watchdog_expired for _, s in emu.emulator.servos())
        q = backend.read_positions()
        backend.write_targets({a: v + 0.01 for a, v in q.items()})
        backend.read_positions()
        s = backend.config.arms["left"].joints[0]
        assert emu.servo("left", s.id).goal_position == s.rad_to_ticks(q["left"][0] + 0.01)


def test_old_firmware_falls_back_to_plain_sync_read(dxl_emulator: EmulatorFixture) -> None:
    """A servo whose firmware predates Fast Sync Read makes its bus use plain sync read; the
    other bus keeps the fast one, and both read correctly."""
    dxl_emulator.servo("left", 4).set_register("firmware_version", 40)
    with _backend(dxl_emulator) as backend:
        stats = backend.bus_stats()
        assert stats["left"]["fast_sync_read"] is False
        assert stats["right"]["fast_sync_read"] is True
        q = backend.read_positions()
        s = backend.config.arms["left"].joints[3]
        assert q["left"][3] == s.ticks_to_rad(dxl_emulator.servo("left", 4).present_position)


def test_health_reports_every_servo_with_units(dxl_emulator: EmulatorFixture) -> None:
    """health() has one entry per servo (gripper included) with temperature, input voltage and
    current (XL330) or load (XL430), and no hardware error."""
    with _backend(dxl_emulator) as backend:
        h = backend.health()
    for arm in ARMS:
        assert set(h[arm]) == {"shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex",
                               "wrist_roll", "gripper"}
        for joint, e in h[arm].items():
            assert e["hardware_error"] == 0 and not e["watchdog_expired"]
            assert 0.0 < e["temperature_c"] < 80.0
            if joint.startswith("shoulder"):
                assert e["input_voltage_v"] == pytest.approx(12.0, abs=1.0)
                assert "load_percent" in e
            else:
                assert e["input_voltage_v"] == pytest.approx(5.0, abs=0.5)
                assert "current_ma" in e
