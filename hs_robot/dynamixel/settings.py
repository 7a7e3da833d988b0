"""What a firmware config means on the servos, and the Dynamixel backend's options.

:func:`eeprom_settings` is written by ``hs-robot servo apply`` with torque off and checked by
``servo verify`` and at every backend connect; :func:`ram_settings` is written by the backend at
every connect (RAM forgets it at power-off). :class:`DynamixelOptions` are the backend's
options, validated when they are built.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from hs_robot.dynamixel.bus import DEFAULT_RETRIES, MAX_RETRIES
from hs_robot.dynamixel.config import ServoConfig
from hs_robot.dynamixel.latency import check_latency_timer_ms
from hs_robot.errors import ConfigError
from hs_robot.hal.options import BackendOptions
from hs_robot.realtime import check_priority

#: Default period of the backend's health poll [s].
DEFAULT_HEALTH_PERIOD_S = 0.5
_SOURCE = "backend dynamixel"


@dataclass(frozen=True)
class DynamixelOptions(BackendOptions):
    """Options of :class:`~hs_robot.dynamixel.backend.DynamixelBackend`.

    Attributes:
        config: firmware config file (None: ``firmware_config/koch_v1_1_two_buses.toml``).
        ports_file: JSON ``{bus name: port}`` (e.g. from ``hs-robot emulate``) replacing the
            config's ports, so the emulator and hardware run the same command.
        retries: extra attempts after a failed read or unanswered write, in [0, 20].
        health_period_s: internal health poll period when nobody calls ``health()`` [s], > 0
            (the internal poll waits twice that).
        fast_sync_read: True / False / None (where every servo's firmware has it).
        latency_timer_ms: the USB latency timer [ms] the SDK's packet timeouts assume, in
            (0, 255] (None: see :mod:`hs_robot.dynamixel.latency`).
        verify_eeprom: check the EEPROM settings at connect.
        gripper_positions: arm name -> gripper angle [rad] to hold (absent: where it is).
        rt_priority: SCHED_FIFO priority of the thread that connects, and of the bus threads,
            from connect to disconnect (:mod:`hs_robot.realtime`), in [0, 99]; 0: normal
            scheduling. Refused (no permission) the run goes on under the normal policy and
            its report says why.
    """

    config: str | Path | None = None
    ports_file: str | Path | None = None
    retries: int = DEFAULT_RETRIES
    health_period_s: float = DEFAULT_HEALTH_PERIOD_S
    fast_sync_read: bool | None = None
    latency_timer_ms: float | None = None
    verify_eeprom: bool = True
    gripper_positions: Mapping[str, float] = field(default_factory=dict)
    rt_priority: int = 0

    def __post_init__(self) -> None:
        check_priority(self.rt_priority, _SOURCE, "rt_priority")
        for name in ("config", "ports_file"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, (str, Path)):
                raise ConfigError(_SOURCE, name, f"must be a path, got {value!r}")
        r = self.retries
        if isinstance(r, bool) or not isinstance(r, int) or not 0 <= r <= MAX_RETRIES:
            raise ConfigError(_SOURCE, "retries",
                              f"must be an integer in [0, {MAX_RETRIES}], got {r!r}")
        h = self.health_period_s
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not (
                math.isfinite(h) and h > 0):
            raise ConfigError(_SOURCE, "health_period_s", f"must be > 0 s, got {h!r}")
        if self.fast_sync_read not in (None, True, False):
            raise ConfigError(_SOURCE, "fast_sync_read",
                              f"must be true, false or unset, got {self.fast_sync_read!r}")
        if self.latency_timer_ms is not None:
            check_latency_timer_ms(self.latency_timer_ms, _SOURCE, "latency_timer_ms")
        if not isinstance(self.verify_eeprom, bool):
            raise ConfigError(_SOURCE, "verify_eeprom",
                              f"must be true or false, got {self.verify_eeprom!r}")
        if not isinstance(self.gripper_positions, Mapping):
            raise ConfigError(_SOURCE, "gripper_positions",
                              f"must map arm names to angles [rad], got "
                              f"{self.gripper_positions!r}")
        grip: dict[str, float] = {}
        for arm, q in self.gripper_positions.items():
            if isinstance(q, bool) or not isinstance(q, (int, float)) or not math.isfinite(q):
                raise ConfigError(_SOURCE, f"gripper_positions.{arm}",
                                  f"must be a finite angle [rad], got {q!r}")
            grip[str(arm)] = float(q)
        # Normalised once here (the dataclass is frozen; this is its own constructor).
        object.__setattr__(self, "gripper_positions", MappingProxyType(grip))


def eeprom_settings(servo: ServoConfig) -> dict[str, int]:
    """EEPROM register values a config prescribes for one servo (register name -> value).

    Drive Mode is 0 because direction is applied in software (``ServoConfig.direction``) and the
    profile must be velocity-based for ``profile_velocity`` to mean a speed. Homing Offset is 0
    because zero offsets live in the config and its calibration file. Position limits matter in
    position mode only (the multi-turn modes ignore them), so only then are they prescribed.
    """
    table = servo.table
    out = {
        "return_delay_time": servo.return_delay_time,
        "drive_mode": 0,
        "operating_mode": servo.mode_value,
        "homing_offset": 0,
    }
    if servo.mode == "position":
        out["min_position_limit"] = servo.min_position_ticks
        out["max_position_limit"] = servo.max_position_ticks
    if servo.current_limit is not None and "current_limit" in table:
        out["current_limit"] = servo.current_limit
    return out


def ram_settings(servo: ServoConfig) -> dict[str, int]:
    """RAM register values written at every connect (torque may be on).

    In current-based position mode Goal Current caps the current, so it is set to the
    configured ``goal_current``, else the current limit (a Goal Current of 0 would leave the
    servo limp); a grip-force target changes it later (:mod:`hs_robot.dynamixel.grip_force`).
    """
    out = {
        "profile_acceleration": servo.profile_acceleration,
        "profile_velocity": servo.profile_velocity,
        "position_p_gain": servo.position_p_gain,
        "position_i_gain": servo.position_i_gain,
        "position_d_gain": servo.position_d_gain,
    }
    if servo.mode == "current_based_position" and "goal_current" in servo.table:
        goal = servo.goal_current if servo.goal_current is not None else servo.current_limit
        if goal is not None:
            out["goal_current"] = goal
    return out


__all__ = ["DEFAULT_HEALTH_PERIOD_S", "DynamixelOptions", "eeprom_settings", "ram_settings"]
