"""One emulated servo: control-table memory, its read/write rules and a motion model.

The memory is the servo's control table; the motion model moves Present Position toward Goal
Position.

The rules are the servo's, not a mock's (ROBOTIS e-Manual, X-series control table and Protocol
2.0; the rules and their sources are listed in ``docs/reference/dynamixel-control-table.md``):
EEPROM is locked while torque is on (access error), values outside a register's range are
refused (data range error, 0x04) and values beyond a limit register (Goal Position outside
Min/Max Position Limit, a goal beyond its PWM, current or velocity limit) with a data limit
error (0x06), a write must cover whole registers (data length error), the Bus Watchdog stops the
servo and refuses goal writes after it expires, and a hardware error in the Shutdown mask turns
torque off until a reboot. Indirect Data stands for the registers its Indirect Addresses name,
for writes as for reads. Present Position is reset to within one turn by a reboot, by a switch
to Position Control Mode, by torque-on in Position Control Mode and by the Clear instruction; a
change of Operating Mode also resets the profile, Goal PWM/Current and the gains; in Position
Control Mode a Homing Offset beyond +-1024 is ignored.

All methods expect the owning bus's lock to be held; the public properties take it themselves,
so tests may read state while the bus thread runs.

The hot path is one goal write and one Present Position read per servo per cycle, so the work is
done once where it can be: register addresses are plain integers, what a write of an address
range touches is worked out once per range, the motion limits are recomputed only when a register
they come from changes, and the present-state registers are packed only when something reads
them. Motion is advanced lazily, from the clock, when the servo is read or written (a broadcast
packet only checks the Bus Watchdog): between two of those nothing the motion depends on
changes, so the trajectory is the one advancing it on every packet gives (within a tick: the
integration substeps fall at other instants; a test checks it).
"""

from __future__ import annotations

import math
import struct
import threading
from collections.abc import Callable
from dataclasses import dataclass

from hs_robot.dynamixel.config import ServoConfig
from hs_robot.dynamixel.emulator.contact import JawObstacle, pressing_current
from hs_robot.dynamixel.protocol import ALERT_BIT, ErrorCode, FactoryReset, HardwareError
from hs_robot.dynamixel.tables import SI_UNITS, ControlTable, Register

_STRUCT = {(1, False): "<B", (1, True): "<b", (2, False): "<H", (2, True): "<h",
           (4, False): "<I", (4, True): "<i"}
_GOAL_REGISTERS = frozenset(("goal_position", "goal_velocity", "goal_current", "goal_pwm"))
#: Registers the motion limits (:meth:`EmulatedServo._motion`) are computed from.
_MOTION_REGISTERS = frozenset(("operating_mode", "min_position_limit", "max_position_limit",
                               "velocity_limit", "profile_velocity", "profile_acceleration",
                               "moving_threshold"))
#: Registers whose write does more than store a value.
_SIDE_EFFECTS = frozenset(("torque_enable", "homing_offset", "bus_watchdog", "operating_mode"))
#: The largest Homing Offset magnitude Position Control Mode applies [pulses]; larger ones are
#: ignored there (e-Manual, Homing Offset(20)).
_POSITION_MODE_MAX_OFFSET = 1024
#: Clear (0x10): the option that resets the multi-turn position, its fixed bytes P2..P5, and the
#: first firmware version that has it (e-Manual, Protocol 2.0, Clear).
_CLEAR_MULTI_TURN = 0x01
_CLEAR_FIXED = bytes((0x44, 0x58, 0x4C, 0x22))
_CLEAR_MIN_FIRMWARE = 42
#: Present-state registers, in the order :meth:`EmulatedServo._sync_present` computes them
#: ("load" stands for present_current or present_load, whichever the model has).
_PRESENT = ("realtime_tick", "moving", "moving_status", "present_pwm", "load",
            "present_velocity", "present_position", "velocity_trajectory",
            "position_trajectory", "present_input_voltage", "present_temperature")
_MULTI_TURN_MODES = ("extended_position", "current_based_position")
#: Motion integration step [s]; long gaps use at most _MAX_SUBSTEPS larger steps.
_STEP_S = 0.002
_MAX_SUBSTEPS = 100
#: Watchdog expired: the register reads -1.
_WATCHDOG_EXPIRED = 0xFF
#: Motor-current model [A]: friction, per unit of speed and acceleration (fractions of the stall
#: current per rev/s, per rev/s^2) and per rev of position error.
_FRICTION_A = 0.02
_SPEED_CURRENT = 0.08
_ACCEL_CURRENT = 0.002
_ERROR_CURRENT_A_PER_REV = 2.0
#: Winding temperature model: rise at stall current above ambient [degC], time constant [s].
_STALL_RISE_C = 40.0
_THERMAL_TAU_S = 300.0
#: Supply sag under load [V/A].
_VOLTAGE_SAG_V_PER_A = 0.3


@dataclass
class _Fast:
    """Precomputed access to one register: offset, packer, and the wrap for out-of-range values."""

    address: int
    fmt: str
    packer: struct.Struct
    register: Register


#: A range bound of a write, resolved once per address range: None (none), a number, or
#: (packer, offset in the written data or -1, address in memory, negated) for a bound that is
#: another register's value.
_Bound = int | tuple[struct.Struct, int, int, bool] | None


@dataclass(frozen=True)
class _RegCheck:
    """How to validate one register of a write: where its new value is and what bounds it."""

    name: str
    packer: struct.Struct
    offset: int  # in the written data
    goal: bool  # a goal register (refused once the watchdog has expired)
    values: frozenset[int] | None  # the allowed values, when the range is a list
    lo: _Bound
    hi: _Bound


@dataclass(frozen=True)
class _Layout:
    """What a write of one address range touches, worked out once per (address, length).

    Attributes:
        regs: the registers written, in address order.
        static_error: the error the write gets whatever the servo's state (data length for a
            partial register, access for a read-only one; the first register's counts), else 0.
        eeprom_first: whether an EEPROM register (locked while torque is on) comes before the
            first register with a static error (so torque on makes it an access error).
        checks: per register, how its new value is validated.
        names: the registers' names.
        mode: where the Operating Mode the goal range depends on is read (a bound as above).
        motion: a motion limit register is among them (the cached limits must be recomputed).
        plain: one whole register exactly, without side effects (copied in one slice).
    """

    regs: tuple[Register, ...]
    static_error: int
    eeprom_first: bool
    checks: tuple[_RegCheck, ...]
    names: frozenset[str]
    mode: _Bound
    motion: bool
    plain: bool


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
        # Addresses of the registers the hot path touches, as plain integers.
        address = {r.name: r.address for r in self._regs}
        self._a_id = address["id"]
        self._a_baud = address["baud_rate"]
        self._a_rdt = address["return_delay_time"]
        self._a_srl = address["status_return_level"]
        self._a_torque = address["torque_enable"]
        self._a_hw = address["hardware_error_status"]
        self._a_wd = address["bus_watchdog"]
        self._a_fw = address["firmware_version"]
        self._a_goal = address["goal_position"]
        self._goal_packer = self._fast["goal_position"].packer
        self._multi_modes = frozenset(table.operating_modes[m] for m in _MULTI_TURN_MODES
                                      if m in table.operating_modes)
        self._position_mode = table.operating_modes.get("position")
        # The registers a change of Operating Mode resets to their initial values.
        self._mode_reset = tuple(r.name for r in self._regs
                                 if r.name.endswith("_gain") and r.default is not None)
        self._byte_owner: list[Register | None] = [None] * table.memory_size
        for r in self._regs:
            for a in range(r.address, r.end):
                self._byte_owner[a] = r
        self._layouts: dict[tuple[int, int], _Layout | int] = {}
        self._indirect = self._indirect_pairs()
        self._indirect_ref = dict(self._indirect)
        self._indirect_lo = min((a for a, _ in self._indirect), default=-1)
        self._indirect_hi = max((a for a, _ in self._indirect), default=-1)
        load = "present_current" if "present_current" in table else "present_load"
        names = tuple(load if n == "load" else n for n in _PRESENT)
        order, self._present_block = self._block_packer(names)
        self._present_order = tuple(names.index(n) for n in order)
        self._present_hi = max(self._by_name[n].end for n in names)
        self.mem = bytearray(table.memory_size)
        emu = table.emulation
        self._stall_a = emu.get("stall_current_a", 1.0)
        self._nominal_v = emu.get("nominal_voltage_v", 12.0)
        self._ambient_c = emu.get("ambient_temperature_c", 30.0)
        self._no_load_rpm = emu.get("no_load_speed_rpm", 60.0)
        self._res = table.position_resolution
        # Unit scales come from the control table: ticks/s (ticks/s^2) per register count.
        ticks_per_rad = self._res / (2.0 * math.pi)
        self._velocity_limit_scale = table["velocity_limit"].si_scale * ticks_per_rad
        self._profile_velocity_scale = table["profile_velocity"].si_scale * ticks_per_rad
        self._profile_accel_scale = table["profile_acceleration"].si_scale * ticks_per_rad
        self._moving_threshold_scale = table["moving_threshold"].si_scale * ticks_per_rad
        self._present_velocity_scale = table["present_velocity"].si_scale * ticks_per_rad
        self._no_load_speed = self._no_load_rpm * SI_UNITS["rev/min"][1] * ticks_per_rad
        self._return_delay_scale_s = table["return_delay_time"].si_scale
        self._watchdog_scale_s = table["bus_watchdog"].si_scale
        self._volts_per_count = table["present_input_voltage"].si_scale
        self._tick_counts_per_s = 1.0 / table["realtime_tick"].si_scale
        self._tick_wrap = table.int_range("realtime_tick")[1] + 1
        self._pwm_max = float(table.int_range("pwm_limit")[1])  # Present PWM is within it
        # Present Current [A per count], or Present Load [fraction of the maximum per count]
        # and its range.
        self._current_scale = (table["present_current"].si_scale
                               if "present_current" in table else 0.0)
        self._load_scale, self._load_max = 1.0, 1.0
        if "present_load" in table:
            self._load_scale = table["present_load"].si_scale
            self._load_max = float(table.int_range("present_load")[1])
        self._multi_turn = table.multi_turn_position_limit
        self._position_limit_max = table.int_range("max_position_limit")[1]
        self.current_a = 0.0
        self._boot_time = clock()
        # Motion limits (lo, hi [ticks], vmax [ticks/s], amax [ticks/s^2], moving threshold
        # [ticks/s]); None: recompute.
        self._limits_cache: tuple[float, float, float, float, float] | None = None
        # The present-state registers lag the motion model until something reads them; the
        # state they were last packed from (None: pack them all next time).
        self._present_stale = True
        self._present_key: tuple[float, float, float, int, int, float] | None = None
        self._a_tick = address["realtime_tick"]
        self._tick_packer = self._fast["realtime_tick"].packer
        for r in self._regs:
            if r.default is not None:
                self._put(r.name, r.default)
        self._put("id", servo_id)
        self._put("baud_rate", baud_code)
        self._put("firmware_version", table.firmware_version)
        if config is not None:
            self._put("operating_mode", config.mode_value)
            self._put("return_delay_time", config.return_delay_time)
            top = self._position_limit_max
            if config.mode == "position" or 0 <= config.min_position_ticks <= top:
                self._put("min_position_limit", max(config.min_position_ticks, 0))
                self._put("max_position_limit", min(config.max_position_ticks, top))
            if config.current_limit is not None and "current_limit" in table:
                self._put("current_limit", config.current_limit)
        # Physical state. ``pos`` is Present Position, the Homing Offset in it being
        # ``_offset_applied`` (0 where Position Control Mode ignores the offset).
        self._offset_applied = 0
        self.pos = float(start_ticks)
        self.vel = 0.0
        self.acc = 0.0
        self.temperature = self._ambient_c
        self._t = clock()
        self._last_rx = self._t
        self.watchdog_expired = False
        self.silent = False
        #: A hand on the horn: the horn's position [ticks] at a time [s] on ``clock``; it moves
        #: the horn while torque is off (a torque-on servo resists it). None: nothing moves it.
        self.hand: Callable[[float], float] | None = None
        #: Something in the jaw (:mod:`~hs_robot.dynamixel.emulator.contact`): the horn stops
        #: on it and presses with what the firmware allows. None: nothing there.
        self.obstacle: JawObstacle | None = None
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
        self._limits_cache = None  # direct pokes may change a motion limit
        self._present_key = None  # ... or a present-state register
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
        self._present_stale = True

    # -- identity ----------------------------------------------------------------------------

    @property
    def id(self) -> int:
        """The servo's ID (register ID(7)), read without taking the lock."""
        return self.mem[self._a_id]

    @property
    def baud_bps(self) -> int:
        """The bus speed [bit/s] its Baud Rate register selects (0 for an unknown code)."""
        return self.table.baud_rates.get(self.mem[self._a_baud], 0)

    @property
    def status_return_level(self) -> int:
        """Status Return Level: 0 answers only Ping, 1 also reads, 2 every instruction."""
        return self.mem[self._a_srl]

    @property
    def return_delay_s(self) -> float:
        """Return Delay Time [s]: the wait before the servo sends a status packet."""
        return self.mem[self._a_rdt] * self._return_delay_scale_s

    def error_byte(self, code: int = 0) -> int:
        """Status error byte: ``code`` plus the alert bit while a hardware error is set."""
        if self.mem[self._a_hw]:
            return code | ALERT_BIT
        return code

    def ping_data(self) -> bytes:
        """Ping reply parameters: model number (2 bytes) and firmware version."""
        return bytes(self.mem[0:2]) + bytes((self.mem[self._a_fw],))

    @property
    def supports_fast_read(self) -> bool:
        """Whether its firmware answers Fast Sync Read and Fast Bulk Read."""
        return self.table.supports_fast_sync_read(self.mem[self._a_fw])

    # -- time --------------------------------------------------------------------------------

    def touch(self, now: float) -> None:
        """An instruction reached the servo at ``now``: the Bus Watchdog starts over."""
        self._last_rx = now

    def _watchdog_deadline(self) -> float | None:
        mem = self.mem
        period = mem[self._a_wd]
        if self.watchdog_expired or period == 0 or not mem[self._a_torque]:
            return None
        return self._last_rx + period * self._watchdog_scale_s

    def check_watchdog(self, now: float) -> None:
        """Expire the Bus Watchdog if its deadline passed before ``now``.

        The motion is advanced up to the deadline first: the servo stops where it was then.
        Cheap: no motion update otherwise.
        """
        deadline = self._watchdog_deadline()
        if deadline is not None and now > deadline:
            self._integrate(deadline)
            self._expire_watchdog()

    def hear(self, now: float) -> None:
        """Record a valid instruction at ``now``: an overdue Bus Watchdog expires, else restarts."""
        self.check_watchdog(now)
        self._last_rx = now

    def update(self, now: float) -> None:
        """Advance the motion model to ``now`` [s] (the Bus Watchdog expiring on the way)."""
        mem = self.mem
        if mem[self._a_wd] and not self.watchdog_expired and mem[self._a_torque]:
            deadline = self._last_rx + mem[self._a_wd] * self._watchdog_scale_s
            if now > deadline:
                self._integrate(deadline)
                self._expire_watchdog()
        if now > self._t:
            self._integrate(now)

    def _expire_watchdog(self) -> None:
        self.watchdog_expired = True
        self.mem[self._a_wd] = _WATCHDOG_EXPIRED
        # The servo stops where it is and holds; the profile is reset (e-Manual, Bus Watchdog).
        self._put("goal_position", round(self.pos))
        self._put("profile_velocity", 0)
        self._put("profile_acceleration", 0)
        self.vel = 0.0
        self.acc = 0.0
        self._present_stale = True

    def _limits(self) -> tuple[float, float]:
        mode = self._get("operating_mode")
        if mode == self.table.operating_modes.get("position"):
            return float(self._get("min_position_limit")), float(self._get("max_position_limit"))
        return -float(self._multi_turn), float(self._multi_turn)

    def _max_speed(self) -> float:
        """Velocity bound [ticks/s] from Profile Velocity (0: the model's top speed)."""
        top = min(self._get("velocity_limit") * self._velocity_limit_scale, self._no_load_speed)
        pv = self._get("profile_velocity")
        if pv == 0:
            return top
        return min(pv * self._profile_velocity_scale, top)

    def _max_accel(self) -> float:
        pa = self._get("profile_acceleration")
        if pa == 0:
            return math.inf
        return pa * self._profile_accel_scale

    def _motion(self) -> tuple[float, float, float, float, float]:
        """The motion limits, recomputed only after one of their registers changed.

        Returns:
            (lower, upper position limit [ticks], max speed [ticks/s], max accel [ticks/s^2],
            moving threshold [ticks/s]).
        """
        m = self._limits_cache
        if m is None:
            lo, hi = self._limits()
            threshold = self._get("moving_threshold") * self._moving_threshold_scale
            m = self._limits_cache = (lo, hi, self._max_speed(), self._max_accel(), threshold)
        return m

    def _integrate(self, now: float) -> None:
        dt = now - self._t
        if dt <= 0:
            return
        self._t = now
        goal_raw = self._goal_packer.unpack_from(self.mem, self._a_goal)[0]
        torque = self.mem[self._a_torque] and not self.watchdog_expired
        p, v = self.pos, self.vel
        if torque:
            lo, hi, vmax, amax, _ = self._motion()
            goal = min(max(float(goal_raw), lo), hi)
            v0 = v
            if p != goal or v != 0.0:
                n = min(_MAX_SUBSTEPS, max(1, math.ceil(dt / _STEP_S)))
                h = dt / n
                if amax == math.inf:
                    for _ in range(n):
                        d = goal - p
                        if d == 0.0:
                            v = 0.0
                            break
                        step = min(abs(d), vmax * h)
                        v = math.copysign(step / h, d)
                        p += math.copysign(step, d)
                else:
                    dv_max = amax * h
                    two_a = 2.0 * amax
                    for _ in range(n):
                        d = goal - p
                        if d == 0.0 and v == 0.0:
                            break
                        v_des = math.copysign(min(vmax, math.sqrt(two_a * abs(d))), d)
                        dv = v_des - v
                        v += dv_max if dv > dv_max else -dv_max if dv < -dv_max else dv
                        p_new = p + v * h
                        if (goal - p_new) * d <= 0.0:  # reached or crossed the goal
                            p_new, v = goal, 0.0
                        p = p_new
            obstacle = self.obstacle
            if obstacle is not None:
                p, v = obstacle.stop(self.pos, p, v)
            acc = (v - v0) / dt
            self.pos, self.vel, self.acc = p, v, acc
            # A plausible motor current [A]: friction, acceleration and position-error terms.
            stall, res = self._stall_a, self._res
            err = (goal_raw - p) / res  # rev
            i = min(_FRICTION_A + _SPEED_CURRENT * stall * abs(v) / res
                    + _ACCEL_CURRENT * abs(acc) / res + _ERROR_CURRENT_A_PER_REV * abs(err), stall)
            direction = v if v else err
            current = math.copysign(i, direction) if direction else i
            if obstacle is not None and obstacle.pressing(p, goal):
                current = self._pressing_current(goal - p)
        else:
            hand = self.hand
            if hand is not None:  # back-driven: the horn goes where the hand takes it
                p_new = float(hand(now))
                self.vel, self.pos = (p_new - self.pos) / dt, p_new
            else:
                self.vel = 0.0
            self.acc = 0.0
            current = 0.0
        self.current_a = current
        # First-order winding temperature toward ambient + I^2 heating (time constant 300 s).
        target = self._ambient_c + _STALL_RISE_C * (current / self._stall_a) ** 2
        self.temperature += (target - self.temperature) * min(1.0, dt / _THERMAL_TAU_S)
        self._present_stale = True

    def _pressing_current(self, error_ticks: float) -> float:
        """The current [A] while the horn presses on an obstacle.

        See :func:`~hs_robot.dynamixel.emulator.contact.pressing_current`.
        """
        limit = None
        if (self._get("operating_mode") == self.table.operating_modes.get(
                "current_based_position") and self._current_scale):
            limit = self._get("goal_current") * self._current_scale
        return pressing_current(error_ticks, self._get("position_p_gain"), self._pwm_max,
                                self._stall_a, limit)

    def _sync_present(self) -> None:
        """Pack the motion model's state into the present-state registers."""
        self._present_stale = False
        pos, vel, current = self.pos, self.vel, self.current_a
        goal = self._goal_packer.unpack_from(self.mem, self._a_goal)[0]
        temperature = round(self.temperature)
        threshold = self._motion()[4]
        tick = int((self._t - self._boot_time) * self._tick_counts_per_s) % self._tick_wrap
        key = (pos, vel, current, goal, temperature, threshold)
        if key == self._present_key:  # at rest: only the clock register changes
            self._tick_packer.pack_into(self.mem, self._a_tick, tick)
            return
        self._present_key = key
        p = round(pos)
        vel_units = round(vel / self._present_velocity_scale)
        stall = self._stall_a
        if self._current_scale:
            load = round(current / self._current_scale)
        else:
            top = self._load_max
            load = round(max(-top, min(top, current / stall / self._load_scale)))
        pwm_max = self._pwm_max
        moving = abs(vel) > threshold
        arrived = abs(goal - pos) < 1.0
        values = (  # in _PRESENT order
            tick,
            int(moving),
            (0x01 if arrived else 0) | (0x02 if moving else 0),
            round(max(-pwm_max, min(pwm_max, pwm_max * current / stall))),
            load,
            vel_units,
            p,
            vel_units,
            p,
            round((self._nominal_v - _VOLTAGE_SAG_V_PER_A * abs(current)) / self._volts_per_count),
            0 if temperature < 0 else 255 if temperature > 255 else temperature,
        )
        self._present_block.pack_into(self.mem, self._present_address,
                                      *[values[k] for k in self._present_order])

    # -- faults ------------------------------------------------------------------------------

    def raise_hardware_error(self, bits: int) -> None:
        """Set Hardware Error Status bits; bits in the Shutdown mask turn torque off."""
        self.mem[self._a_hw] |= bits
        if bits & self._get("shutdown"):
            self.mem[self._a_torque] = 0
            self.vel = 0.0
            self._present_stale = True

    # -- instructions ------------------------------------------------------------------------

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        """Read ``length`` bytes at ``address``: (error code, data).

        The motion model is not advanced here: the bus calls :meth:`update` first.
        """
        end = address + length
        if length <= 0 or end > len(self.mem):
            return ErrorCode.DATA_RANGE, b""
        indirect = self._indirect_lo < end and address <= self._indirect_hi
        if self._present_stale and (indirect or (address < self._present_hi
                                                 and end > self._present_address)):
            self._sync_present()
        if indirect:
            self._refresh_indirect(address, end)
        return 0, bytes(self.mem[address:end])

    def read_slot(self, address: int, length: int, now: float) -> tuple[int, int, bytes] | None:
        """This servo's slot of a Fast Sync/Bulk Read at ``now``.

        Returns:
            (error byte, ID, data), data zeroed after an error; None when it takes no part
            (status return level 0 or firmware without fast reads).
        """
        mem = self.mem
        if mem[self._a_srl] < 1 or mem[self._a_fw] < self.table.fast_sync_read_min_firmware:
            return None
        self.update(now)
        err, data = self.read(address, length)
        return self.error_byte(err), mem[self._a_id], bytes(length) if err else data

    def _refresh_indirect(self, address: int, end: int) -> None:
        for data_addr, ref_addr in self._indirect:
            if address <= data_addr < end:
                target = self.mem[ref_addr] | self.mem[ref_addr + 1] << 8
                if 0 <= target < len(self.mem):
                    self.mem[data_addr] = self.mem[target]

    def _layout(self, address: int, length: int) -> _Layout | int:
        """What writing ``length`` bytes at ``address`` touches, or the error it always gets."""
        key = (address, length)
        lay = self._layouts.get(key)
        if lay is None:
            lay = self._layouts[key] = self._make_layout(address, length)
        return lay

    def _make_layout(self, address: int, length: int) -> _Layout | int:
        end = address + length
        if length <= 0 or end > len(self.mem):
            return ErrorCode.DATA_RANGE
        regs: list[Register] = []
        for a in range(address, end):
            r = self._byte_owner[a]
            if r is not None and (not regs or regs[-1] is not r):
                regs.append(r)
        if not regs:
            return ErrorCode.ACCESS
        static = [ErrorCode.DATA_LENGTH if r.address < address or r.end > end
                  else ErrorCode.ACCESS if not r.writable else 0 for r in regs]
        first_static = next((k for k, code in enumerate(static) if code), len(regs))
        first_eeprom = next((k for k, r in enumerate(regs) if r.area == "EEPROM"), len(regs))

        def ref(r: Register, neg: bool = False) -> _Bound:
            inside = address <= r.address and r.end <= end
            return (self._fast[r.name].packer, r.address - address if inside else -1,
                    r.address, neg)

        def bound(b: int | str | None) -> _Bound:
            if b is None or isinstance(b, int):
                return b
            return ref(self._by_name[b.lstrip("-")], b.startswith("-"))

        checks = tuple(
            _RegCheck(r.name, self._fast[r.name].packer, r.address - address,
                      r.name in _GOAL_REGISTERS, frozenset(r.values) if r.values else None,
                      bound(r.min), bound(r.max))
            for r, code in zip(regs, static) if not code)
        names = frozenset(r.name for r in regs)
        single = len(regs) == 1 and regs[0].address == address and regs[0].size == length
        return _Layout(tuple(regs), static[first_static] if first_static < len(regs) else 0,
                       first_eeprom < first_static, checks, names,
                       ref(self._by_name["operating_mode"]), bool(names & _MOTION_REGISTERS),
                       single and not names & _SIDE_EFFECTS)

    def _bound(self, b: _Bound, data: bytes) -> int | None:
        """A bound's value once ``data`` is written (see :data:`_Bound`)."""
        if b is None or isinstance(b, int):
            return b
        packer, offset, address, neg = b
        v = int(packer.unpack_from(data, offset)[0] if offset >= 0
                else packer.unpack_from(self.mem, address)[0])
        return -v if neg else v

    def _check(self, address: int, data: bytes) -> tuple[int, _Layout | None]:
        """Validate a write without doing it: (error code, what it touches)."""
        lay = self._layout(address, len(data))
        if isinstance(lay, int):
            return lay, None
        if lay.eeprom_first and self.mem[self._a_torque]:
            return ErrorCode.ACCESS, None
        if lay.static_error:
            return lay.static_error, None
        expired = self.watchdog_expired
        for c in lay.checks:
            value = c.packer.unpack_from(data, c.offset)[0]
            if expired and (c.goal or (c.name == "bus_watchdog" and value != 0)):
                return ErrorCode.DATA_RANGE, None
            if c.values is not None:
                if value not in c.values:
                    return ErrorCode.DATA_RANGE, None
                continue
            if c.name == "goal_position" and self._bound(lay.mode, data) in self._multi_modes:
                lo_b: _Bound = -self._multi_turn
                hi_b: _Bound = self._multi_turn
            else:
                lo_b, hi_b = c.lo, c.hi
            # Beyond a limit register (Min/Max Position Limit, PWM/Current/Velocity Limit):
            # data limit error; outside the register's own range: data range error.
            lo, hi = self._bound(lo_b, data), self._bound(hi_b, data)
            if lo is not None and value < lo:
                return (ErrorCode.DATA_LIMIT if isinstance(lo_b, tuple)
                        else ErrorCode.DATA_RANGE), None
            if hi is not None and value > hi:
                return (ErrorCode.DATA_LIMIT if isinstance(hi_b, tuple)
                        else ErrorCode.DATA_RANGE), None
        return 0, lay

    def check_write(self, address: int, data: bytes) -> tuple[int, list[Register]]:
        """Validate a write without doing it: (error code, registers written)."""
        if self._touches_indirect(address, len(data)):
            regs: list[Register] = []
            for target, part in self._indirect_runs(address, data):
                err, lay = self._check(target, part)
                if err:
                    return err, []
                regs += [] if lay is None else list(lay.regs)
            return 0, regs
        err, lay = self._check(address, data)
        return err, [] if lay is None else list(lay.regs)

    # -- indirect data -------------------------------------------------------------------------

    def _touches_indirect(self, address: int, length: int) -> bool:
        return self._indirect_lo < address + length and address <= self._indirect_hi

    def _indirect_runs(self, address: int, data: bytes) -> list[tuple[int, bytes]]:
        """A write of ``data`` at ``address`` as writes of the addresses it stands for.

        Each Indirect Data byte stands for the address its Indirect Address holds, with that
        register's size, range and access (e-Manual, Indirect Data); other bytes stand for
        themselves, as do bytes mapped into the Indirect Data area (its factory mapping points
        every Indirect Data byte at itself). Consecutive targets join into one write, so four
        Indirect Data bytes mapped to Goal Position 116..119 write Goal Position.
        """
        runs: list[tuple[int, bytearray]] = []
        mem = self.mem
        for k, b in enumerate(data):
            a = address + k
            ref = self._indirect_ref.get(a)
            target = a if ref is None else mem[ref] | mem[ref + 1] << 8
            if runs and runs[-1][0] + len(runs[-1][1]) == target:
                runs[-1][1].append(b)
            else:
                runs.append((target, bytearray((b,))))
        return [(t, bytes(part)) for t, part in runs]

    def _write_indirect(self, address: int, data: bytes, now: float) -> int:
        """A write touching Indirect Data: every target write validated, then all done."""
        runs = self._indirect_runs(address, data)
        for target, part in runs:
            err, _ = self._check(target, part)
            if err:
                return err
        for target, part in runs:
            self._write_direct(target, part, now)
        return 0

    # -- writes --------------------------------------------------------------------------------

    def write(self, address: int, data: bytes, now: float) -> int:
        """Write ``data`` at ``address`` at time ``now`` under the servo's rules.

        The motion model is advanced to ``now`` first (the old goal held until then).

        Returns:
            The status error code (0 when the write was accepted).
        """
        self.update(now)
        if self._touches_indirect(address, len(data)):
            return self._write_indirect(address, data, now)
        return self._write_direct(address, data, now)

    def _write_direct(self, address: int, data: bytes, now: float) -> int:
        """:meth:`write` of addresses that stand for themselves (motion already advanced)."""
        err, lay = self._check(address, data)
        if lay is None:
            return err
        mem = self.mem
        self._present_stale = True  # e.g. the moving status depends on the goal
        if lay.motion:
            self._limits_cache = None
        if lay.plain:
            mem[address:address + len(data)] = data
            return 0
        names = lay.names
        before_torque = mem[self._a_torque]
        before_mode = self._get("operating_mode")
        for r in lay.regs:
            mem[r.address:r.end] = data[r.address - address:r.end - address]
        if "operating_mode" in names and self._get("operating_mode") != before_mode:
            self._mode_changed()
        if "homing_offset" in names:
            self._apply_offset()
        if "torque_enable" in names:
            torque = mem[self._a_torque]
            if torque and mem[self._a_hw] & self._get("shutdown"):
                mem[self._a_torque] = 0  # locked out until reboot
                return ErrorCode.RESULT_FAIL
            if torque and not before_torque:
                self._last_rx = now
                if self._get("operating_mode") == self._position_mode:
                    self._reset_within_turn()
        if "bus_watchdog" in names:
            self._last_rx = now
            if mem[self._a_wd] == 0:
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
        """Restart the servo: RAM to defaults, hardware errors cleared, goal := present.

        Present Position comes back to within one turn.
        """
        self._reset_within_turn()
        self._boot_ram()

    def clear(self, params: bytes, now: float) -> int:
        """Execute Clear (0x10): reset Present Position to within one turn.

        Only option 0x01 with the fixed bytes 44 58 4C 22 does that. Anything else returns an
        error code: Result Fail while the horn moves, as the e-Manual says, and also for another
        option or other bytes, which it reserves.
        """
        if self.mem[self._a_fw] < _CLEAR_MIN_FIRMWARE:
            return ErrorCode.INSTRUCTION
        if len(params) != 1 + len(_CLEAR_FIXED):
            return ErrorCode.DATA_LENGTH
        if params[0] != _CLEAR_MULTI_TURN or params[1:] != _CLEAR_FIXED:
            return ErrorCode.RESULT_FAIL
        self.update(now)
        if abs(self.vel) > self._motion()[4]:
            return ErrorCode.RESULT_FAIL
        self._reset_within_turn()
        self._put("goal_position", round(self.pos))  # hold where the horn now reads
        return 0

    # -- mode, offset and turn resets ----------------------------------------------------------

    def _reset_within_turn(self) -> None:
        """Bring Present Position to within one turn.

        The result is the absolute position in 0..resolution-1 plus the Homing Offset
        (e-Manual, Present Position(132)).
        """
        actual = (self.pos - self._offset_applied) % self._res
        self.pos = actual + self._offset_applied
        self._present_stale = True

    def _apply_offset(self) -> None:
        """Make Present Position carry the Homing Offset that applies in the present mode."""
        offset = self._get("homing_offset")
        if self._get("operating_mode") == self._position_mode and (
                abs(offset) > _POSITION_MODE_MAX_OFFSET):
            offset = 0  # ignored in Position Control Mode
        self.pos += offset - self._offset_applied
        self._offset_applied = offset
        self._present_stale = True

    def _mode_changed(self) -> None:
        """Reset what a new Operating Mode resets (e-Manual, Operating Mode(11)).

        Profile Velocity and Acceleration go to 0, Goal PWM and Goal Current to their limits,
        the gains to their initial values; Present Position to within one turn when the mode is
        Position Control Mode; and the Homing Offset applies anew.
        """
        self._put("profile_velocity", 0)
        self._put("profile_acceleration", 0)
        if "goal_pwm" in self._fast:
            self._put("goal_pwm", self._get("pwm_limit"))
        if "goal_current" in self._fast and "current_limit" in self._fast:
            self._put("goal_current", self._get("current_limit"))
        for name in self._mode_reset:
            default = self._by_name[name].default
            assert default is not None
            self._put(name, default)
        self._apply_offset()
        if self._get("operating_mode") == self._position_mode:
            self._reset_within_turn()

    def factory_reset(self, option: int) -> int:
        """Factory Reset (0xFF all, 0x01 all but ID, 0x02 all but ID and baud)."""
        if option not in (FactoryReset.ALL, FactoryReset.EXCEPT_ID, FactoryReset.EXCEPT_ID_BAUD):
            return ErrorCode.DATA_RANGE
        if self.mem[self._a_torque]:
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
        self._apply_offset()
        self._reset_within_turn()
        self._boot_ram()
        return 0

    # -- public state (takes the bus lock) ---------------------------------------------------

    def _observe(self) -> None:
        """Bring the motion model and the present-state registers to the clock's now."""
        self.update(self._clock())
        if self._present_stale:
            self._sync_present()

    def register(self, name: str) -> int:
        """A register's value by name (sign-extended), after advancing the motion model."""
        with self._lock:
            self._observe()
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
            self._present_stale = True

    @property
    def torque_enabled(self) -> bool:
        """Whether Torque Enable is on."""
        return self.register("torque_enable") == 1

    @property
    def goal_position(self) -> int:
        """Goal Position register [ticks]."""
        return self.register("goal_position")

    @property
    def present_position(self) -> int:
        """Present Position register [ticks], the motion model advanced to now."""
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
        """Whether the Bus Watchdog has expired (checked at the current time)."""
        with self._lock:
            self.update(self._clock())
            return self.watchdog_expired

    @property
    def model_number(self) -> int:
        """Model Number register (e.g. 1060 for an XL430-W250)."""
        return self.register("model_number")

    @property
    def servo_id(self) -> int:
        """The servo's ID, read under its lock."""
        with self._lock:
            return self.id

    def snapshot(self) -> dict[str, int]:
        """Every register's value by name, at one instant."""
        with self._lock:
            self._observe()
            return {r.name: self._get(r.name) for r in self._regs}


__all__ = ["EmulatedServo", "HardwareError"]
