"""One emulated servo: its control-table memory, the rules for reading and writing it, and a
motion model that moves Present Position toward Goal Position.

The rules are the servo's, not a mock's: EEPROM is locked while torque is on (access error),
values outside a register's range are refused (data range error), a write must cover whole
registers (data length error), the Bus Watchdog stops the servo and refuses goal writes after it
expires, and a hardware error in the Shutdown mask turns torque off until a reboot.

All methods expect the owning bus's lock to be held; the public properties take it themselves,
so tests may read state while the bus thread runs.
"""

from __future__ import annotations

import math
import struct
import threading
from collections.abc import Callable
from dataclasses import dataclass

from hs_robot.dynamixel.config import MULTI_TURN_LIMIT, ServoConfig
from hs_robot.dynamixel.protocol import ALERT_BIT, ErrorCode, FactoryReset, HardwareError
from hs_robot.dynamixel.tables import ControlTable, Register

_STRUCT = {(1, False): "<B", (1, True): "<b", (2, False): "<H", (2, True): "<h",
           (4, False): "<I", (4, True): "<i"}
_GOAL_REGISTERS = ("goal_position", "goal_velocity", "goal_current", "goal_pwm")
_MULTI_TURN_MODES = ("extended_position", "current_based_position")
#: Motion integration step [s]; long gaps use at most _MAX_SUBSTEPS larger steps.
_STEP_S = 0.002
_MAX_SUBSTEPS = 100
#: Watchdog expired: the register reads -1.
_WATCHDOG_EXPIRED = 0xFF


@dataclass
class _Fast:
    """Precomputed access to one register: offset, packer, and the wrap for out-of-range values."""

    address: int
    fmt: str
    packer: struct.Struct
    register: Register


class EmulatedServo:
    """A servo on an emulated bus.

    Args:
        table: the model's control table.
        servo_id: initial ID.
        baud_code: initial Baud Rate register code.
        clock: monotonic time source [s].
        lock: the bus lock (shared by every servo on the bus).
        start_ticks: physical position at power-on [ticks].
        config: when given, its EEPROM settings are applied at power-on (as after
            ``hs-robot servo apply``): operating mode, position limits, current limit, return
            delay time.
        label: a name for logs, e.g. ``"left/3"``.
    """

    def __init__(self, table: ControlTable, servo_id: int, baud_code: int, *,
                 clock: Callable[[], float], lock: threading.RLock, start_ticks: int = 2048,
                 config: ServoConfig | None = None, label: str = "") -> None:
        self.table = table
        self.label = label or f"{table.model}/{servo_id}"
        self._clock = clock
        self._lock = lock
        self._regs = list(table)
        self._by_name = dict(table.registers)
        self._fast = {r.name: _Fast(r.address, _STRUCT[(r.size, r.signed)],
                                    struct.Struct(_STRUCT[(r.size, r.signed)]), r)
                      for r in self._regs}
        self._eeprom_end = max(r.end for r in self._regs if r.area == "EEPROM")
        self._byte_owner: list[Register | None] = [None] * table.memory_size
        for r in self._regs:
            for a in range(r.address, r.end):
                self._byte_owner[a] = r
        self._indirect = self._indirect_pairs()
        self._indirect_lo = min((a for a, _ in self._indirect), default=-1)
        self._indirect_hi = max((a for a, _ in self._indirect), default=-1)
        self._present_names, self._present_block = self._block_packer(
            ("realtime_tick", "moving", "moving_status", "present_pwm",
             "present_current" if "present_current" in table else "present_load",
             "present_velocity", "present_position", "velocity_trajectory",
             "position_trajectory", "present_input_voltage", "present_temperature"))
        self.mem = bytearray(table.memory_size)
        emu = table.emulation
        self._stall_a = emu.get("stall_current_a", 1.0)
        self._nominal_v = emu.get("nominal_voltage_v", 12.0)
        self._ambient_c = emu.get("ambient_temperature_c", 30.0)
        self._no_load_rpm = emu.get("no_load_speed_rpm", 60.0)
        self._res = table.position_resolution
        self._current_scale = (table["present_current"].unit_scale
                               if "present_current" in table else 0.0)  # mA per count
        self.current_a = 0.0
        self._boot_time = clock()
        for r in self._regs:
            if r.default is not None:
                self._put(r.name, r.default)
        self._put("id", servo_id)
        self._put("baud_rate", baud_code)
        self._put("firmware_version", table.firmware_version)
        if config is not None:
            self._put("operating_mode", config.mode_value)
            self._put("return_delay_time", config.return_delay_time)
            if config.mode == "position" or 0 <= config.min_position_ticks <= 4095:
                self._put("min_position_limit", max(config.min_position_ticks, 0))
                self._put("max_position_limit", min(config.max_position_ticks, 4095))
            if config.current_limit is not None and "current_limit" in table:
                self._put("current_limit", config.current_limit)
        # Physical state.
        self.pos = float(start_ticks)
        self.vel = 0.0
        self.acc = 0.0
        self.temperature = self._ambient_c
        self._t = clock()
        self._last_rx = self._t
        self.watchdog_expired = False
        self.silent = False
        self._pending: tuple[int, bytes] | None = None
        self._boot_ram()

    # -- raw register access (lock held) -----------------------------------------------------

    def _get(self, name: str) -> int:
        f = self._fast[name]
        return int(f.packer.unpack_from(self.mem, f.address)[0])

    def _put(self, name: str, value: int) -> None:
        f = self._fast[name]
        try:
            f.packer.pack_into(self.mem, f.address, value)
        except struct.error:  # out of the register's width: wrap as the hardware would
            r = f.register
            f.packer.pack_into(self.mem, f.address, r.decode(r.encode(int(value))))

    def _get_from(self, mem: bytearray, r: Register) -> int:
        return int(struct.unpack_from(_STRUCT[(r.size, r.signed)], mem, r.address)[0])

    def _block_packer(self, names: tuple[str, ...]) -> tuple[tuple[str, ...], struct.Struct]:
        """One struct that writes several registers at once (gaps are left untouched)."""
        regs = sorted((self._by_name[n] for n in names), key=lambda r: r.address)
        fmt = "<"
        pos = regs[0].address
        for r in regs:
            fmt += "x" * (r.address - pos) + _STRUCT[(r.size, r.signed)][1]
            pos = r.end
        self._present_address = regs[0].address
        return tuple(r.name for r in regs), struct.Struct(fmt)

    def _indirect_pairs(self) -> list[tuple[int, int]]:
        """(indirect data byte address, its indirect address register address) pairs."""
        pairs = []
        for r in self._regs:
            if r.name.startswith("indirect_data_"):
                k = r.name.rsplit("_", 1)[1]
                ref = self._by_name.get(f"indirect_address_{k}")
                if ref is not None:
                    pairs.append((r.address, ref.address))
        return pairs

    def _boot_ram(self) -> None:
        """RAM to factory values, goal := present (what a power-on or reboot does)."""
        for r in self._regs:
            if r.area == "RAM" and r.default is not None:
                self._put(r.name, r.default)
        self.vel = 0.0
        self.acc = 0.0
        self.watchdog_expired = False
        self._pending = None
        self._put("goal_position", round(self.pos))
        self._store_present()

    # -- identity ----------------------------------------------------------------------------

    @property
    def id(self) -> int:
        return self.mem[self._fast["id"].address]

    @property
    def baud_bps(self) -> int:
        code = self.mem[self._fast["baud_rate"].address]
        return self.table.baud_rates.get(code, 0)

    @property
    def status_return_level(self) -> int:
        return self.mem[self._fast["status_return_level"].address]

    @property
    def return_delay_s(self) -> float:
        return self.mem[self._fast["return_delay_time"].address] * 2e-6

    def error_byte(self, code: int = 0) -> int:
        """Status error byte: ``code`` plus the alert bit while a hardware error is set."""
        if self.mem[self._fast["hardware_error_status"].address]:
            return code | ALERT_BIT
        return code

    def ping_data(self) -> bytes:
        """Ping reply parameters: model number (2 bytes) and firmware version."""
        return bytes(self.mem[0:2]) + bytes((self.mem[self._fast["firmware_version"].address],))

    @property
    def supports_fast_read(self) -> bool:
        return self.table.supports_fast_sync_read(self._get("firmware_version"))

    # -- time --------------------------------------------------------------------------------

    def touch(self, now: float) -> None:
        """An instruction reached the servo at ``now``: the Bus Watchdog starts over."""
        self._last_rx = now

    def _watchdog_deadline(self) -> float | None:
        period = self.mem[self._fast["bus_watchdog"].address]
        torque = self.mem[self._fast["torque_enable"].address]
        if self.watchdog_expired or period == 0 or not torque:
            return None
        return self._last_rx + period * 0.020

    def update(self, now: float) -> None:
        """Advance the motion model to ``now`` [s]."""
        deadline = self._watchdog_deadline()
        if deadline is not None and now > deadline:
            self._integrate(deadline)
            self._expire_watchdog()
        self._integrate(now)

    def _expire_watchdog(self) -> None:
        self.watchdog_expired = True
        self.mem[self._fast["bus_watchdog"].address] = _WATCHDOG_EXPIRED
        # The servo stops where it is and holds.
        self._put("goal_position", round(self.pos))
        self.vel = 0.0
        self.acc = 0.0

    def _limits(self) -> tuple[float, float]:
        mode = self._get("operating_mode")
        if mode == self.table.operating_modes.get("position", 3):
            return float(self._get("min_position_limit")), float(self._get("max_position_limit"))
        return -float(MULTI_TURN_LIMIT), float(MULTI_TURN_LIMIT)

    def _max_speed(self) -> float:
        """Velocity bound [ticks/s] from Profile Velocity (0: the model's top speed)."""
        res = self._res
        top = min(self._get("velocity_limit") * 0.229, self._no_load_rpm) * res / 60.0
        pv = self._get("profile_velocity")
        if pv == 0:
            return top
        return min(pv * 0.229 * res / 60.0, top)

    def _max_accel(self) -> float:
        pa = self._get("profile_acceleration")
        if pa == 0:
            return math.inf
        return pa * 214.577 * self._res / 3600.0

    def _integrate(self, now: float) -> None:
        dt = now - self._t
        if dt <= 0:
            return
        self._t = now
        torque = self.mem[self._fast["torque_enable"].address]
        if torque and not self.watchdog_expired:
            lo, hi = self._limits()
            goal = min(max(float(self._get("goal_position")), lo), hi)
            vmax = self._max_speed()
            amax = self._max_accel()
            n = min(_MAX_SUBSTEPS, max(1, math.ceil(dt / _STEP_S)))
            h = dt / n
            p, v = self.pos, self.vel
            v0 = v
            for _ in range(n):
                d = goal - p
                if d == 0.0 and v == 0.0:
                    break
                if math.isinf(amax):
                    step = min(abs(d), vmax * h)
                    v = math.copysign(step / h, d)
                    p += math.copysign(step, d)
                    continue
                v_des = math.copysign(min(vmax, math.sqrt(2.0 * amax * abs(d))), d)
                dv = max(-amax * h, min(amax * h, v_des - v))
                v += dv
                p_new = p + v * h
                if (goal - p_new) * d <= 0.0:  # reached or crossed the goal
                    p_new, v = goal, 0.0
                p = p_new
            self.acc = (v - v0) / dt
            self.pos, self.vel = p, v
        else:
            self.vel = 0.0
            self.acc = 0.0
        self.current_a = self._current_a()
        self._thermal(dt)
        self._store_present()

    def _current_a(self) -> float:
        """A plausible motor current [A]: friction, acceleration and position-error terms."""
        stall = self._stall_a
        torque = self.mem[self._fast["torque_enable"].address]
        if not torque:
            return 0.0
        res = self._res
        err = (self._get("goal_position") - self.pos) / res  # rev
        i = 0.02 + 0.08 * stall * abs(self.vel) / res + 0.002 * abs(self.acc) / res + 2.0 * abs(err)
        i = min(i, stall)
        direction = self.vel if self.vel else err
        return math.copysign(i, direction) if direction else i

    def _thermal(self, dt: float) -> None:
        target = self._ambient_c + 40.0 * (self.current_a / self._stall_a) ** 2
        self.temperature += (target - self.temperature) * min(1.0, dt / 300.0)

    def _store_present(self) -> None:
        p = round(self.pos)
        res = self._res
        vel_units = round(self.vel * 60.0 / res / 0.229)
        current = self.current_a
        stall = self._stall_a
        if self._current_scale:
            load = round(current * 1000.0 / self._current_scale)
        else:
            load = round(max(-1000.0, min(1000.0, 1000.0 * current / stall)))
        threshold = self._get("moving_threshold") * 0.229 * res / 60.0
        moving = abs(self.vel) > threshold
        arrived = abs(self._get("goal_position") - self.pos) < 1.0
        values = {
            "realtime_tick": int((self._t - self._boot_time) * 1000.0) % 32768,
            "moving": int(moving),
            "moving_status": (0x01 if arrived else 0) | (0x02 if moving else 0),
            "present_pwm": round(max(-885.0, min(885.0, 885.0 * current / stall))),
            "present_current": load,
            "present_load": load,
            "present_velocity": vel_units,
            "present_position": p,
            "velocity_trajectory": vel_units,
            "position_trajectory": p,
            "present_input_voltage": round(self._nominal_v * 10.0 - 3.0 * abs(current)),
            "present_temperature": max(0, min(255, round(self.temperature))),
        }
        self._present_block.pack_into(self.mem, self._present_address,
                                      *(values[n] for n in self._present_names))

    # -- faults ------------------------------------------------------------------------------

    def raise_hardware_error(self, bits: int) -> None:
        """Set Hardware Error Status bits; bits in the Shutdown mask turn torque off."""
        self.mem[self._fast["hardware_error_status"].address] |= bits
        if bits & self._get("shutdown"):
            self.mem[self._fast["torque_enable"].address] = 0
            self.vel = 0.0

    # -- instructions ------------------------------------------------------------------------

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        """Read ``length`` bytes at ``address``: (error code, data)."""
        end = address + length
        if length <= 0 or end > len(self.mem):
            return ErrorCode.DATA_RANGE, b""
        if self._indirect_lo < end and address <= self._indirect_hi:
            self._refresh_indirect(address, end)
        return 0, bytes(self.mem[address:end])

    def _refresh_indirect(self, address: int, end: int) -> None:
        for data_addr, ref_addr in self._indirect:
            if address <= data_addr < end:
                target = self.mem[ref_addr] | self.mem[ref_addr + 1] << 8
                if 0 <= target < len(self.mem):
                    self.mem[data_addr] = self.mem[target]

    def _resolve(self, bound: int | str | None, mem: bytearray) -> int | None:
        if bound is None or isinstance(bound, int):
            return bound
        neg = bound.startswith("-")
        v = self._get_from(mem, self._by_name[bound.lstrip("-")])
        return -v if neg else v

    def check_write(self, address: int, data: bytes) -> tuple[int, list[Register]]:
        """Validate a write without doing it: (error code, registers written)."""
        end = address + len(data)
        if not data or end > len(self.mem):
            return ErrorCode.DATA_RANGE, []
        regs: list[Register] = []
        seen: set[str] = set()
        for a in range(address, end):
            r = self._byte_owner[a]
            if r is not None and r.name not in seen:
                seen.add(r.name)
                regs.append(r)
        if not regs:
            return ErrorCode.ACCESS, []
        torque = self.mem[self._fast["torque_enable"].address]
        for r in regs:
            if r.address < address or r.end > end:
                return ErrorCode.DATA_LENGTH, []
            if not r.writable:
                return ErrorCode.ACCESS, []
            if r.area == "EEPROM" and torque:
                return ErrorCode.ACCESS, []
        new = bytearray(self.mem)
        new[address:end] = data
        mode = self._get_from(new, self._by_name["operating_mode"])
        multi = {self.table.operating_modes[m] for m in _MULTI_TURN_MODES
                 if m in self.table.operating_modes}
        for r in regs:
            value = self._get_from(new, r)
            if self.watchdog_expired and r.name in _GOAL_REGISTERS:
                return ErrorCode.DATA_RANGE, []
            if r.name == "bus_watchdog" and self.watchdog_expired and value != 0:
                return ErrorCode.DATA_RANGE, []
            if r.values:
                if value not in r.values:
                    return ErrorCode.DATA_RANGE, []
                continue
            if r.name == "goal_position" and mode in multi:
                lo: int | None = -MULTI_TURN_LIMIT
                hi: int | None = MULTI_TURN_LIMIT
            else:
                lo, hi = self._resolve(r.min, new), self._resolve(r.max, new)
            if (lo is not None and value < lo) or (hi is not None and value > hi):
                return ErrorCode.DATA_RANGE, []
        return 0, regs

    def write(self, address: int, data: bytes, now: float) -> int:
        """Write ``data`` at ``address`` under the servo's rules; returns the error code."""
        err, regs = self.check_write(address, data)
        if err:
            return err
        before_torque = self.mem[self._fast["torque_enable"].address]
        before_offset = self._get("homing_offset")
        for r in regs:
            self.mem[r.address:r.end] = data[r.address - address:r.end - address]
        names = {r.name for r in regs}
        if "torque_enable" in names:
            shutdown = self._get("hardware_error_status") & self._get("shutdown")
            if self.mem[self._fast["torque_enable"].address] and shutdown:
                self.mem[self._fast["torque_enable"].address] = 0  # locked out until reboot
                return ErrorCode.RESULT_FAIL
            if not before_torque and self.mem[self._fast["torque_enable"].address]:
                self._last_rx = now
        if "homing_offset" in names:
            self.pos += self._get("homing_offset") - before_offset
            self._store_present()
        if "bus_watchdog" in names:
            self._last_rx = now
            if self.mem[self._fast["bus_watchdog"].address] == 0:
                self.watchdog_expired = False
        return 0

    def reg_write(self, address: int, data: bytes) -> int:
        """Register a write for a later Action (validated now, done then)."""
        err, _ = self.check_write(address, data)
        if err:
            return err
        self._pending = (address, bytes(data))
        self.mem[self._fast["registered_instruction"].address] = 1
        return 0

    def action(self, now: float) -> int:
        """Execute the registered write, if any."""
        if self._pending is None:
            return 0
        address, data = self._pending
        self._pending = None
        self.mem[self._fast["registered_instruction"].address] = 0
        return self.write(address, data, now)

    def reboot(self) -> None:
        """Restart: RAM to defaults, hardware errors cleared, goal := present."""
        self._boot_ram()

    def factory_reset(self, option: int) -> int:
        """Factory Reset (0xFF all, 0x01 all but ID, 0x02 all but ID and baud)."""
        if option not in (FactoryReset.ALL, FactoryReset.EXCEPT_ID, FactoryReset.EXCEPT_ID_BAUD):
            return ErrorCode.DATA_RANGE
        if self.mem[self._fast["torque_enable"].address]:
            return ErrorCode.ACCESS
        keep = {}
        if option in (FactoryReset.EXCEPT_ID, FactoryReset.EXCEPT_ID_BAUD):
            keep["id"] = self._get("id")
        if option == FactoryReset.EXCEPT_ID_BAUD:
            keep["baud_rate"] = self._get("baud_rate")
        for r in self._regs:
            if r.area == "EEPROM" and r.default is not None:
                self._put(r.name, r.default)
        self._put("firmware_version", self.table.firmware_version)
        for name, v in keep.items():
            self._put(name, v)
        self._boot_ram()
        return 0

    # -- public state (takes the bus lock) ---------------------------------------------------

    def register(self, name: str) -> int:
        """A register's value by name (sign-extended), after advancing the motion model."""
        with self._lock:
            self.update(self._clock())
            self.table[name]  # raises UnknownNameError for a bad name
            return self._get(name)

    def set_register(self, name: str, value: int) -> None:
        """Poke a register directly, bypassing the servo's rules (test setup only)."""
        with self._lock:
            self.table[name]
            self._put(name, value)

    def move_by_hand(self, ticks: int) -> None:
        """Put the horn at ``ticks`` as a hand would (torque off), e.g. to test a bumpless start."""
        with self._lock:
            self.update(self._clock())
            self.pos = float(ticks)
            self.vel = 0.0
            self._store_present()

    @property
    def torque_enabled(self) -> bool:
        return self.register("torque_enable") == 1

    @property
    def goal_position(self) -> int:
        return self.register("goal_position")

    @property
    def present_position(self) -> int:
        return self.register("present_position")

    @property
    def hardware_error(self) -> int:
        """Hardware Error Status bits (0 when healthy)."""
        return self.register("hardware_error_status")

    @property
    def watchdog(self) -> int:
        """Bus Watchdog register as read (0xFF once expired)."""
        return self.register("bus_watchdog")

    @property
    def is_watchdog_expired(self) -> bool:
        with self._lock:
            self.update(self._clock())
            return self.watchdog_expired

    @property
    def model_number(self) -> int:
        return self.register("model_number")

    @property
    def servo_id(self) -> int:
        with self._lock:
            return self.id

    def snapshot(self) -> dict[str, int]:
        """Every register's value by name, at one instant."""
        with self._lock:
            self.update(self._clock())
            return {r.name: self._get(r.name) for r in self._regs}


__all__ = ["EmulatedServo", "HardwareError"]
