"""Firmware configuration: which servo drives which joint, on which bus, with which settings.

A firmware config is a TOML file under ``firmware_config/`` (see its README). It names the buses
(serial port and baud rate), and for each arm the bus it hangs on and one servo per joint: ID,
model, direction, zero offset, operating mode and the RAM/EEPROM settings to write at connect.
Joint limits in ticks are derived from the arm description's limits in radians, so the servos'
own position limits always sit just outside the software clamp.

A calibration file beside the config (``<stem>.calibration.toml``, written by
``hs-robot servo calibrate`` through :func:`write_calibration`) overrides the zero offsets.

Everything is validated at load; each problem is a :class:`~hs_robot.errors.ConfigError` that
names the file, the field and the valid range.

Tick convention (4096 ticks per revolution)::

    ticks = 2048 + zero_offset_ticks + direction * rad * 4096 / (2 pi)

so 2048 is 0 rad at zero offset 0, and ``direction = -1`` mirrors a servo mounted the other way.
"""

from __future__ import annotations

import functools
import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

from hs_robot.arm import ArmDescription, JointSpec
from hs_robot.config import get_float, get_int, get_str, load_toml
from hs_robot.dynamixel.latency import check_latency_timer_ms
from hs_robot.dynamixel.protocol import MAX_ID
from hs_robot.dynamixel.tables import (
    ControlTable,
    all_tables,
    get_table,
    known_models,
    normalize_model_name,
)
from hs_robot.errors import ConfigError, UnknownNameError
from hs_robot.resources import firmware_config_dir

#: The tick that means 0 rad at zero offset 0 (the middle of one revolution).
CENTER_TICK = 2048
#: Operating modes a joint may use (names as in the control tables).
JOINT_MODES = ("position", "current_based_position")
#: Safe-stop policies: torque off every servo, or keep holding the last goal.
SAFE_STOP_POLICIES = ("torque_off", "hold")
#: What a config's arms are for: commanded by the loop, or moved by hand and only read.
CONFIG_ROLES = ("follower", "leader")
DEFAULT_CONFIG_NAME = "koch_v1_1_two_buses.toml"
_BUS_KEYS = ("port", "baud", "latency_timer_ms")
CALIBRATION_SUFFIX = ".calibration.toml"
_CONFIG_FORMAT = 1


def default_config_path() -> Path:
    """The default firmware config: two Koch v1.1 followers on two adapters."""
    return firmware_config_dir() / DEFAULT_CONFIG_NAME


def calibration_path(config_path: str | Path) -> Path:
    """Where the calibration file of a config lives: ``<stem>.calibration.toml`` beside it."""
    p = Path(config_path)
    return p.with_name(p.stem + CALIBRATION_SUFFIX)


@dataclass(frozen=True)
class ServoConfig:
    """One servo and the joint it drives.

    Attributes:
        joint: joint name (``shoulder_pan`` ... ``gripper``).
        id: bus ID, 0..252 (:data:`~hs_robot.dynamixel.protocol.MAX_ID`).
        model: model name (``"XL430-W250"``).
        direction: +1, or -1 when positive joint angles turn the servo backwards.
        zero_offset_ticks: ticks added to 2048 at 0 rad [ticks].
        mode: ``"position"`` or ``"current_based_position"``.
        min_position_ticks, max_position_ticks: servo position limits [ticks].
        profile_velocity: Profile Velocity register value [0.229 rev/min; 0 = unlimited].
        profile_acceleration: Profile Acceleration register value [214.577 rev/min²; 0 = unlimited].
        position_p_gain, position_i_gain, position_d_gain: position PID register values.
        current_limit: Current Limit register value [model unit], None to leave it alone.
        return_delay_time: Return Delay Time register value [2 µs].
        bus_watchdog: Bus Watchdog register value [20 ms]; 0 = off.
        torque: torque on at connect (False on a leader arm's back-driven joints).
        hold_rad: the goal [rad] a torque-on joint holds when no loop commands it (a leader's
            spring-return trigger), None for commanded joints.
        goal_current: Goal Current register value [model unit] written at connect in
            current-based position mode, the squeeze when no grip-force target is commanded
            (None: ``current_limit``).
        jaw_lever_m: a gripper's jaw lever [m]: from the horn's axis to where the jaw presses,
            so that grip force × lever = horn torque (None: no force conversion).

    Unit scales and ranges of register values are the model's control table's. The table and
    the tick conversion constants are looked up once per servo (the backend converts every
    servo every cycle).
    """

    joint: str
    id: int
    model: str
    direction: int = 1
    zero_offset_ticks: int = 0
    mode: str = "position"
    min_position_ticks: int = 0
    max_position_ticks: int = 4095
    profile_velocity: int = 0
    profile_acceleration: int = 0
    position_p_gain: int = 800
    position_i_gain: int = 0
    position_d_gain: int = 0
    current_limit: int | None = None
    return_delay_time: int = 0
    bus_watchdog: int = 0
    torque: bool = True
    hold_rad: float | None = None
    goal_current: int | None = None
    jaw_lever_m: float | None = None

    def __post_init__(self) -> None:
        src = f"servo {self.joint}"
        if self.direction not in (1, -1):
            raise ConfigError(src, "direction", f"must be +1 or -1, got {self.direction}")
        if not 0 <= self.id <= MAX_ID:
            raise ConfigError(src, "id", f"must be in [0, {MAX_ID}], got {self.id}")
        if self.mode not in JOINT_MODES:
            raise ConfigError(src, "mode", f"must be one of {list(JOINT_MODES)}, got {self.mode!r}")
        if not self.min_position_ticks < self.max_position_ticks:
            raise ConfigError(src, "position limits", f"min ({self.min_position_ticks}) must be "
                              f"< max ({self.max_position_ticks})")
        lo, hi = self.table.int_range("bus_watchdog")
        if not lo <= self.bus_watchdog <= hi:
            raise ConfigError(src, "bus_watchdog", f"must be in [{lo}, {hi}], got "
                              f"{self.bus_watchdog}")

    @functools.cached_property
    def table(self) -> ControlTable:
        """The model's control table."""
        return get_table(self.model)

    @functools.cached_property
    def ticks_per_rad(self) -> float:
        """Position ticks per radian of this servo's model."""
        return self.table.position_resolution / (2.0 * math.pi)

    @functools.cached_property
    def _center_tick(self) -> int:
        return CENTER_TICK + self.zero_offset_ticks

    @property
    def mode_value(self) -> int:
        """Operating Mode register value."""
        return self.table.mode_value(self.mode)

    @property
    def bus_watchdog_ms(self) -> int:
        """The Bus Watchdog setting in milliseconds (0: disabled)."""
        return round(self.bus_watchdog * self.table["bus_watchdog"].si_scale * 1000.0)

    @property
    def return_delay_s(self) -> float:
        """The Return Delay Time setting in seconds."""
        return self.return_delay_time * self.table["return_delay_time"].si_scale

    @property
    def profile_velocity_rad_s(self) -> float:
        """Profile velocity [rad/s]; 0 means unlimited."""
        scale = self.table["profile_velocity"].unit_scale  # rev/min per count
        return self.profile_velocity * scale * 2.0 * math.pi / 60.0

    def rad_to_ticks(self, rad: float) -> int:
        """Joint angle [rad] -> Goal Position [ticks], rounded to the nearest tick."""
        return round(self._center_tick + self.direction * rad * self.ticks_per_rad)

    def ticks_to_rad(self, ticks: int) -> float:
        """Present Position [ticks] -> joint angle [rad]; ``rad_to_ticks`` inverts it exactly."""
        return self.direction * (ticks - self._center_tick) / self.ticks_per_rad

    def goal_ticks(self, rad: float) -> int:
        """Joint angle [rad] -> Goal Position [ticks] inside the servo's position limits."""
        return min(max(self.rad_to_ticks(rad), self.min_position_ticks), self.max_position_ticks)

    @functools.cached_property
    def tick_scale(self) -> TickScale:
        """The numbers :meth:`ticks_to_rad` and :meth:`goal_ticks` compute with.

        For loops that convert a whole bus or arm each cycle, where three method calls per servo
        cost more than the arithmetic (a test checks both ways agree).
        """
        return TickScale(self._center_tick, self.direction, self.ticks_per_rad,
                         self.min_position_ticks, self.max_position_ticks)

    def clamp_ticks(self, ticks: int) -> int:
        """``ticks`` clamped into the servo's position limits."""
        return min(max(ticks, self.min_position_ticks), self.max_position_ticks)


class TickScale(NamedTuple):
    """One servo's position conversion (see :attr:`ServoConfig.tick_scale`).

    ``rad = direction * (ticks - center) / per_rad``; a goal is
    ``round(center + direction * rad * per_rad)`` clamped into ``[lo, hi]``.
    """

    center: int
    direction: int
    per_rad: float
    lo: int
    hi: int


@dataclass(frozen=True)
class BusConfig:
    """One serial bus (one adapter).

    Attributes:
        name: bus name.
        port: serial device path.
        baud: line speed [bit/s], > 0 (the servo models on the bus must support it).
        latency_timer_ms: the adapter's USB latency timer as the SDK's packet timeouts assume
            it where it cannot be read from Linux sysfs (other systems, a pseudo-terminal; a
            larger value allows for a busy host) [ms], in (0, 255]; None: the default (see
            :mod:`hs_robot.dynamixel.latency`).
    """

    name: str
    port: str
    baud: int
    latency_timer_ms: float | None = None

    def __post_init__(self) -> None:
        if self.baud <= 0:
            raise ConfigError(f"bus {self.name}", "baud", f"must be > 0, got {self.baud}")
        if self.latency_timer_ms is not None:
            check_latency_timer_ms(self.latency_timer_ms, f"bus {self.name}", "latency_timer_ms")


@dataclass(frozen=True)
class ArmServos:
    """The servos of one arm.

    Attributes:
        name: arm name (``left``/``right``).
        bus: name of the bus the arm's servos hang on.
        joints: one servo per positioning joint, in the arm description's joint order.
        gripper: the gripper servo.
        safe_stop: ``"torque_off"`` (default) or ``"hold"``.
    """

    name: str
    bus: str
    joints: tuple[ServoConfig, ...]
    gripper: ServoConfig
    safe_stop: str = "torque_off"

    def __post_init__(self) -> None:
        if self.safe_stop not in SAFE_STOP_POLICIES:
            raise ConfigError(f"arm {self.name}", "safe_stop",
                              f"must be one of {list(SAFE_STOP_POLICIES)}, got {self.safe_stop!r}")

    @property
    def servos(self) -> tuple[ServoConfig, ...]:
        """Joint servos then the gripper."""
        return (*self.joints, self.gripper)

    @property
    def ids(self) -> tuple[int, ...]:
        """The servo IDs of this arm: joint servos, then the gripper."""
        return tuple(s.id for s in self.servos)

    def servo(self, joint: str) -> ServoConfig:
        """The servo that drives ``joint``.

        Raises:
            UnknownNameError: no servo of this arm drives ``joint``.
        """
        for s in self.servos:
            if s.joint == joint:
                return s
        raise UnknownNameError(f"joint of arm {self.name}", joint, [s.joint for s in self.servos])


@dataclass(frozen=True)
class FirmwareConfig:
    """A whole firmware config: buses and arms.

    Attributes:
        source: the file it was loaded from.
        buses: bus name -> :class:`BusConfig`.
        arms: arm name -> :class:`ArmServos`.
        calibration_source: the calibration file merged in, or None.
        role: ``"follower"`` (arms commanded by the loop) or ``"leader"`` (arms moved by an
            operator's hand and only read).
    """

    source: str
    buses: Mapping[str, BusConfig]
    arms: Mapping[str, ArmServos]
    calibration_source: str | None = None
    role: str = "follower"

    def __post_init__(self) -> None:
        check_distinct_ports(self.buses, self.source, "bus.{bus}.port")

    def servos_on_bus(self, bus: str) -> list[tuple[str, ServoConfig]]:
        """(arm name, servo) pairs on a bus, in ID order."""
        if bus not in self.buses:
            raise UnknownNameError("bus", bus, list(self.buses))
        pairs = [(a.name, s) for a in self.arms.values() if a.bus == bus for s in a.servos]
        return sorted(pairs, key=lambda p: p[1].id)

    def iter_servos(self) -> Iterator[tuple[str, ServoConfig]]:
        """Every (arm name, servo) pair."""
        for a in self.arms.values():
            for s in a.servos:
                yield a.name, s

    def with_ports(self, ports: Mapping[str, str], source: str = "ports") -> FirmwareConfig:
        """The same config with bus ports replaced (e.g. from an emulator's ports file).

        Every bus must be named in ``ports``; unknown names are an error.
        """
        unknown = sorted(set(ports) - set(self.buses))
        if unknown:
            raise ConfigError(source, unknown[0], f"no such bus in {self.source}; "
                              f"valid: {sorted(self.buses)}")
        missing = sorted(set(self.buses) - set(ports))
        if missing:
            raise ConfigError(source, missing[0], "bus missing from the ports file")
        buses = {n: replace(b, port=ports[n]) for n, b in self.buses.items()}
        check_distinct_ports(buses, source, "{bus}")
        return replace(self, buses=buses)


def check_distinct_ports(buses: Mapping[str, BusConfig], source: str, field: str) -> None:
    """Check that every bus has its own port.

    Two buses on one adapter would each take the other's replies for their own (a wrong model,
    a missing ID, a different failure every run), so they are refused up front. Ports are
    compared after resolving symbolic links (``/dev/serial/by-id/...``).

    Args:
        buses: the buses by name.
        source: the config file or other source named in the error.
        field: the error's field, with ``{bus}`` standing for the second bus's name.

    Raises:
        ConfigError: two buses resolve to the same port.
    """
    seen: dict[str, str] = {}
    for name, b in buses.items():
        key = os.path.realpath(b.port)
        first = seen.setdefault(key, name)
        if first != name:
            same = "" if buses[first].port == b.port else f" ({buses[first].port} is {key})"
            raise ConfigError(source, field.format(bus=name),
                              f"buses {first!r} and {name!r} both use port {b.port}{same}; "
                              "each bus needs its own adapter (put both arms on one bus with "
                              "distinct IDs instead, as koch_v1_1_shared_bus.toml does)")


# ---------------------------------------------------------------------------------------------
# Loading


def _int_field(data: Mapping[str, Any], defaults: Mapping[str, Any], key: str, src: str,
               prefix: str, lo: int, hi: int, default: int | None = None) -> int:
    """An int from the joint table, else ``[servo_defaults]``, else ``default``."""
    if key in data:
        return get_int(data, key, src, prefix, lo=lo, hi=hi)
    if key in defaults:
        return get_int(defaults, key, src, "servo_defaults.", lo=lo, hi=hi)
    if default is None:
        raise ConfigError(src, f"{prefix}{key}", "missing")
    return default


def _str_field(data: Mapping[str, Any], defaults: Mapping[str, Any], key: str, src: str,
               prefix: str, default: str | None = None) -> str:
    if key in data:
        return get_str(data, key, src, prefix)
    if key in defaults:
        return get_str(defaults, key, src, "servo_defaults.")
    if default is None:
        raise ConfigError(src, f"{prefix}{key}", "missing")
    return default


def _max_offset_ticks() -> int:
    """The widest multi-turn position range of any known model [ticks].

    Calibration offsets are read before their servo's model is known, so they are checked
    against this.
    """
    return max(t.multi_turn_position_limit for t in all_tables().values())


def _servo(raw: Any, defaults: Mapping[str, Any], spec: JointSpec, margin: float, src: str,
           prefix: str, offset_override: int | None, *, gripper: bool = False) -> ServoConfig:
    if not isinstance(raw, Mapping):
        raise ConfigError(src, prefix.rstrip("."), "must be a table")
    known_keys = {"id", "model", "direction", "zero_offset_ticks", "mode", "min_position_ticks",
                  "max_position_ticks", "profile_velocity", "profile_acceleration",
                  "position_p_gain", "position_i_gain", "position_d_gain", "current_limit",
                  "return_delay_time", "bus_watchdog_ms", "torque", "hold_rad", "goal_current",
                  "jaw_lever_m"}
    for key in raw:
        if key not in known_keys:
            raise ConfigError(src, f"{prefix}{key}", f"unknown key; valid: {sorted(known_keys)}")
    model_raw = _str_field(raw, defaults, "model", src, prefix)
    try:
        table = get_table(model_raw)
    except UnknownNameError:
        field_name = f"{prefix}model" if "model" in raw else "servo_defaults.model"
        raise ConfigError(src, field_name, f"unknown servo model {model_raw!r}; "
                          f"valid: {known_models()}") from None
    sid = _int_field(raw, defaults, "id", src, prefix, 0, MAX_ID)
    direction = _int_field(raw, defaults, "direction", src, prefix, -1, 1, default=1)
    if direction == 0:
        raise ConfigError(src, f"{prefix}direction", "must be +1 or -1, got 0")
    multi_turn = table.multi_turn_position_limit
    offset = _int_field(raw, defaults, "zero_offset_ticks", src, prefix, -multi_turn,
                        multi_turn, default=0)
    if offset_override is not None:
        offset = offset_override
    mode = _str_field(raw, defaults, "mode", src, prefix, default="position")
    if mode not in JOINT_MODES:
        raise ConfigError(src, f"{prefix}mode", f"must be one of {list(JOINT_MODES)}, got {mode!r}")
    if mode not in table.operating_modes:
        raise ConfigError(src, f"{prefix}mode", f"{table.model} has no {mode!r} mode; valid: "
                          f"{sorted(set(JOINT_MODES) & set(table.operating_modes))}")

    rng = table.int_range

    # Limits: explicit ticks, else the arm's joint limits (plus a margin) through the mapping.
    probe = ServoConfig(joint=spec.name, id=sid, model=table.model, direction=direction,
                        zero_offset_ticks=offset, mode=mode)
    derived = sorted((probe.rad_to_ticks(spec.lower - margin),
                      probe.rad_to_ticks(spec.upper + margin)))
    lo_t = _int_field(raw, {}, "min_position_ticks", src, prefix, -multi_turn, multi_turn,
                      default=derived[0])
    hi_t = _int_field(raw, {}, "max_position_ticks", src, prefix, -multi_turn, multi_turn,
                      default=derived[1])
    if mode == "position":
        valid_lo, valid_hi = rng("max_position_limit")
    else:
        valid_lo, valid_hi = -multi_turn, multi_turn
    explicit = "min_position_ticks" in raw or "max_position_ticks" in raw
    if not (valid_lo <= lo_t < hi_t <= valid_hi):
        how = ("as given" if explicit else
               f"from joint limits [{spec.lower:g}, {spec.upper:g}] rad ± {margin:g} rad, "
               f"zero_offset_ticks {offset}, direction {direction:+d}")
        fld = f"{prefix}min_position_ticks" if explicit else f"{prefix}zero_offset_ticks"
        raise ConfigError(src, fld, f"position limits [{lo_t}, {hi_t}] ticks ({how}) must lie in "
                          f"[{valid_lo}, {valid_hi}] in {mode} mode and min < max")
    if explicit:
        # The servo's limits must not be tighter than the arm's: the clamp would fight them.
        for q in (spec.lower, spec.upper):
            t = probe.rad_to_ticks(q)
            if not lo_t <= t <= hi_t:
                raise ConfigError(src, f"{prefix}min_position_ticks",
                                  f"limits [{lo_t}, {hi_t}] ticks exclude the joint limit "
                                  f"{q:g} rad (= {t} ticks)")

    current_limit: int | None
    if "current_limit" in raw or "current_limit" in defaults:
        if "current_limit" not in table:
            fld = f"{prefix}current_limit" if "current_limit" in raw else \
                "servo_defaults.current_limit"
            raise ConfigError(src, fld, f"{table.model} has no Current Limit register")
        clo, chi = rng("current_limit")
        current_limit = _int_field(raw, defaults, "current_limit", src, prefix, clo, chi)
    else:
        current_limit = None
    goal_current: int | None = None
    if "goal_current" in raw or "goal_current" in defaults:
        fld = f"{prefix}goal_current" if "goal_current" in raw else "servo_defaults.goal_current"
        if "goal_current" not in table:
            raise ConfigError(src, fld, f"{table.model} has no Goal Current register")
        top = current_limit if current_limit is not None else rng("current_limit")[1]
        goal_current = _int_field(raw, defaults, "goal_current", src, prefix, 0, top)
    jaw_lever: float | None = None
    if "jaw_lever_m" in raw:
        if not gripper:
            raise ConfigError(src, f"{prefix}jaw_lever_m", "only the gripper has a jaw")
        jaw_lever = get_float(raw, "jaw_lever_m", src, prefix, lo=0.0, hi=0.5, lo_open=True)
    # The config states milliseconds; the register counts in its table's unit (20 ms).
    wd_unit_ms = round(table["bus_watchdog"].si_scale * 1000.0)
    wd_lo, wd_hi = rng("bus_watchdog")
    wd_ms = _int_field(raw, defaults, "bus_watchdog_ms", src, prefix, wd_lo * wd_unit_ms,
                       wd_hi * wd_unit_ms, default=0)
    if wd_ms % wd_unit_ms:
        fld = f"{prefix}bus_watchdog_ms" if "bus_watchdog_ms" in raw else \
            "servo_defaults.bus_watchdog_ms"
        raise ConfigError(src, fld, f"must be a multiple of {wd_unit_ms} ms in "
                          f"[{wd_lo * wd_unit_ms}, {wd_hi * wd_unit_ms}], got {wd_ms}")
    pv_lo, pv_hi = rng("profile_velocity")
    pa_lo, pa_hi = rng("profile_acceleration")
    g_lo, g_hi = rng("position_p_gain")
    rd_lo, rd_hi = rng("return_delay_time")
    return ServoConfig(
        joint=spec.name,
        id=sid,
        model=table.model,
        direction=direction,
        zero_offset_ticks=offset,
        mode=mode,
        min_position_ticks=lo_t,
        max_position_ticks=hi_t,
        profile_velocity=_int_field(raw, defaults, "profile_velocity", src, prefix, pv_lo, pv_hi,
                                    default=0),
        profile_acceleration=_int_field(raw, defaults, "profile_acceleration", src, prefix,
                                        pa_lo, pa_hi, default=0),
        position_p_gain=_int_field(raw, defaults, "position_p_gain", src, prefix, g_lo, g_hi,
                                   default=table["position_p_gain"].default or 0),
        position_i_gain=_int_field(raw, defaults, "position_i_gain", src, prefix, g_lo, g_hi,
                                   default=table["position_i_gain"].default or 0),
        position_d_gain=_int_field(raw, defaults, "position_d_gain", src, prefix, g_lo, g_hi,
                                   default=table["position_d_gain"].default or 0),
        current_limit=current_limit,
        return_delay_time=_int_field(raw, defaults, "return_delay_time", src, prefix,
                                     rd_lo, rd_hi, default=0),
        bus_watchdog=wd_ms // wd_unit_ms,
        torque=_bool_field(raw, defaults, "torque", src, prefix, default=True),
        hold_rad=(get_float(raw, "hold_rad", src, prefix, lo=spec.lower, hi=spec.upper)
                  if "hold_rad" in raw else None),
        goal_current=goal_current,
        jaw_lever_m=jaw_lever,
    )


def _bool_field(data: Mapping[str, Any], defaults: Mapping[str, Any], key: str, src: str,
                prefix: str, default: bool) -> bool:
    if key in data:
        raw, fld = data[key], f"{prefix}{key}"
    elif key in defaults:
        raw, fld = defaults[key], f"servo_defaults.{key}"
    else:
        return default
    if not isinstance(raw, bool):
        raise ConfigError(src, fld, f"must be true or false, got {raw!r}")
    return raw


def _arm_descriptions(arm: ArmDescription | Mapping[str, ArmDescription] | None,
                      names: list[str]) -> dict[str, ArmDescription]:
    if arm is None:
        d = ArmDescription.default()
        return {n: d for n in names}
    if isinstance(arm, ArmDescription):
        return {n: arm for n in names}
    return dict(arm)


def parse_firmware_config(
    data: Mapping[str, Any],
    src: str,
    arm: ArmDescription | Mapping[str, ArmDescription] | None = None,
    calibration: Mapping[str, Mapping[str, int]] | None = None,
    calibration_source: str | None = None,
) -> FirmwareConfig:
    """Validate parsed config data (see :func:`load_firmware_config`)."""
    fmt = get_int(data, "format", src, lo=1, hi=1000, default=_CONFIG_FORMAT)
    if fmt != _CONFIG_FORMAT:
        raise ConfigError(src, "format", f"must be {_CONFIG_FORMAT}, got {fmt}")
    for key in data:
        if key not in ("format", "role", "bus", "arm", "servo_defaults", "limit_margin_rad"):
            raise ConfigError(src, key, "unknown key; valid: format, role, bus, arm, "
                              "servo_defaults, limit_margin_rad")
    role = get_str(data, "role", src, default="follower")
    if role not in CONFIG_ROLES:
        raise ConfigError(src, "role", f"must be one of {list(CONFIG_ROLES)}, got {role!r}")
    raw_buses = data.get("bus")
    if not isinstance(raw_buses, Mapping) or not raw_buses:
        raise ConfigError(src, "bus", "must be a table of [bus.NAME] tables")
    buses: dict[str, BusConfig] = {}
    for name, b in raw_buses.items():
        prefix = f"bus.{name}."
        if not isinstance(b, Mapping):
            raise ConfigError(src, f"bus.{name}", "must be a table")
        for key in b:
            if key not in _BUS_KEYS:
                raise ConfigError(src, f"{prefix}{key}", f"unknown key; valid: {list(_BUS_KEYS)}")
        latency = b.get("latency_timer_ms")
        buses[name] = BusConfig(
            name=name, port=get_str(b, "port", src, prefix),
            baud=get_int(b, "baud", src, prefix, lo=1, hi=10_000_000),
            latency_timer_ms=None if latency is None else check_latency_timer_ms(
                latency, src, f"{prefix}latency_timer_ms"))
    defaults = data.get("servo_defaults", {})
    if not isinstance(defaults, Mapping):
        raise ConfigError(src, "servo_defaults", "must be a table")
    margin = get_float(data, "limit_margin_rad", src, lo=0.0, hi=0.5, default=0.05)
    raw_arms = data.get("arm")
    if not isinstance(raw_arms, Mapping) or not raw_arms:
        raise ConfigError(src, "arm", "must be a table of [arm.NAME] tables")
    descriptions = _arm_descriptions(arm, list(raw_arms))
    calibration = calibration or {}
    cal_src = calibration_source or "calibration"
    for arm_name, offsets in calibration.items():
        if arm_name not in raw_arms:
            raise ConfigError(cal_src, f"arm.{arm_name}",
                              f"no such arm in {src}; valid: {sorted(raw_arms)}")
        for joint in offsets:
            desc = descriptions.get(arm_name)
            valid = [*desc.joint_names, desc.gripper.name] if desc else []
            if joint not in valid:
                raise ConfigError(cal_src, f"arm.{arm_name}.{joint}",
                                  f"no such joint; valid: {valid}")

    arms: dict[str, ArmServos] = {}
    used: dict[tuple[str, int], str] = {}  # (bus, id) -> field that claimed it
    for arm_name, a in raw_arms.items():
        aprefix = f"arm.{arm_name}."
        if not isinstance(a, Mapping):
            raise ConfigError(src, f"arm.{arm_name}", "must be a table")
        if arm_name not in descriptions:
            raise ConfigError(src, f"arm.{arm_name}",
                              f"no arm description given; have {sorted(descriptions)}")
        desc = descriptions[arm_name]
        bus = get_str(a, "bus", src, aprefix)
        if bus not in buses:
            raise ConfigError(src, f"{aprefix}bus", f"no such bus {bus!r}; valid: {sorted(buses)}")
        safe_stop = get_str(a, "safe_stop", src, aprefix, default="torque_off")
        if safe_stop not in SAFE_STOP_POLICIES:
            raise ConfigError(src, f"{aprefix}safe_stop",
                              f"must be one of {list(SAFE_STOP_POLICIES)}, got {safe_stop!r}")
        raw_joints = a.get("joint")
        if not isinstance(raw_joints, Mapping):
            raise ConfigError(src, f"{aprefix}joint", "must be a table of [arm.NAME.joint.JOINT]")
        specs = [*desc.joints, desc.gripper]
        spec_names = [s.name for s in specs]
        for jn in raw_joints:
            if jn not in spec_names:
                raise ConfigError(src, f"{aprefix}joint.{jn}",
                                  f"not a joint of arm {desc.name!r}; valid: {spec_names}")
        arm_cal = calibration.get(arm_name, {})
        servos: list[ServoConfig] = []
        for spec in specs:
            jprefix = f"{aprefix}joint.{spec.name}."
            if spec.name not in raw_joints:
                raise ConfigError(src, f"{aprefix}joint.{spec.name}",
                                  f"joint {spec.name!r} of arm {desc.name!r} has no servo")
            s = _servo(raw_joints[spec.name], defaults, spec, margin, src, jprefix,
                       arm_cal.get(spec.name), gripper=spec is desc.gripper)
            slot = (bus, s.id)
            if slot in used:
                raise ConfigError(src, f"{jprefix}id", f"ID {s.id} is already used on bus "
                                  f"{bus!r} by {used[slot]}; IDs on one bus must be distinct")
            used[slot] = f"{jprefix}id"
            table = s.table
            if buses[bus].baud not in table.baud_rates.values():
                raise ConfigError(src, f"bus.{bus}.baud",
                                  f"{buses[bus].baud} bit/s is not supported by {table.model} "
                                  f"({jprefix.rstrip('.')}); valid: "
                                  f"{sorted(table.baud_rates.values())}")
            servos.append(s)
        arms[arm_name] = ArmServos(name=arm_name, bus=bus, joints=tuple(servos[:-1]),
                                   gripper=servos[-1], safe_stop=safe_stop)
    return FirmwareConfig(source=src, buses=buses, arms=arms,
                          calibration_source=calibration_source, role=role)


def load_firmware_config(
    path: str | Path | None = None,
    arm: ArmDescription | Mapping[str, ArmDescription] | None = None,
    *,
    use_calibration: bool = True,
) -> FirmwareConfig:
    """Load and validate a firmware config, merging its calibration file if present.

    Args:
        path: the TOML file; None for :func:`default_config_path`.
        arm: the arm description for every arm, or one per arm name; None for the default
            Koch v1.1 description. Joint limits in ticks derive from its limits.
        use_calibration: merge ``<stem>.calibration.toml`` when it exists.
    """
    p = Path(path) if path is not None else default_config_path()
    data = load_toml(p)
    cal: dict[str, dict[str, int]] | None = None
    cal_src: str | None = None
    cp = calibration_path(p)
    if use_calibration and cp.exists():
        cal = load_calibration(cp)
        cal_src = str(cp)
    return parse_firmware_config(data, str(p), arm, cal, cal_src)


# ---------------------------------------------------------------------------------------------
# Calibration files
#
#   # written by hs-robot servo calibrate
#   format = 1
#   [arm.left]                 # zero_offset_ticks per joint
#   shoulder_pan = 12
#   gripper = -40


def load_calibration(path: str | Path) -> dict[str, dict[str, int]]:
    """Read a calibration file: {arm name: {joint name: zero_offset_ticks}}."""
    src = str(path)
    data = load_toml(path)
    fmt = get_int(data, "format", src, lo=1, hi=1000, default=_CONFIG_FORMAT)
    if fmt != _CONFIG_FORMAT:
        raise ConfigError(src, "format", f"must be {_CONFIG_FORMAT}, got {fmt}")
    arms = data.get("arm", {})
    if not isinstance(arms, Mapping):
        raise ConfigError(src, "arm", "must be a table of [arm.NAME] tables")
    out: dict[str, dict[str, int]] = {}
    for arm_name, joints in arms.items():
        if not isinstance(joints, Mapping):
            raise ConfigError(src, f"arm.{arm_name}", "must be a table of joint = ticks")
        limit = _max_offset_ticks()
        out[arm_name] = {j: get_int(joints, j, src, f"arm.{arm_name}.", lo=-limit, hi=limit)
                         for j in joints}
    return out


def write_calibration(path: str | Path, offsets: Mapping[str, Mapping[str, int]],
                      comment: str = "") -> Path:
    """Write zero offsets [ticks] per arm and joint as a calibration file (atomically).

    Args:
        path: usually ``calibration_path(config_path)``.
        offsets: {arm name: {joint name: zero_offset_ticks}}.
        comment: free text for the header (e.g. when and how it was measured).

    Returns:
        The path written.
    """
    p = Path(path)
    lines = ["# hs_robot servo calibration: zero_offset_ticks per joint, merged over the config.",
             "# ticks = 2048 + zero_offset_ticks + direction * rad * 4096 / (2 pi)"]
    lines += [f"# {c}" for c in comment.splitlines() if c.strip()]
    lines += [f"format = {_CONFIG_FORMAT}", ""]
    for arm_name, joints in offsets.items():
        lines.append(f"[arm.{_toml_key(arm_name)}]")
        for joint, ticks in joints.items():
            if isinstance(ticks, bool) or not isinstance(ticks, int):
                raise ConfigError(str(p), f"arm.{arm_name}.{joint}",
                                  f"must be an integer number of ticks, got {ticks!r}")
            lines.append(f"{_toml_key(joint)} = {ticks}")
        lines.append("")
    fd, tmp = tempfile.mkstemp(prefix=p.name, suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines))
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def _toml_key(name: str) -> str:
    if name and all(c.isalnum() or c in "_-" for c in name):
        return name
    return json.dumps(name)


# ---------------------------------------------------------------------------------------------
# Ports files (written by ``hs-robot emulate --ports-file``)


def load_ports_file(path: str | Path) -> dict[str, str]:
    """Read a ports file: JSON ``{bus name: port path}``."""
    src = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(src, "<file>", "file not found") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(src, "<file>", f"not a JSON ports file: {exc}") from None
    if not isinstance(data, dict) or not all(
            isinstance(k, str) and isinstance(v, str) and v for k, v in data.items()):
        raise ConfigError(src, "<file>", "must be a JSON object {bus name: port path}")
    return dict(data)


__all__ = [
    "CENTER_TICK",
    "JOINT_MODES",
    "SAFE_STOP_POLICIES",
    "ArmServos",
    "BusConfig",
    "FirmwareConfig",
    "ServoConfig",
    "calibration_path",
    "check_distinct_ports",
    "default_config_path",
    "load_calibration",
    "load_firmware_config",
    "load_ports_file",
    "normalize_model_name",
    "parse_firmware_config",
    "write_calibration",
]

