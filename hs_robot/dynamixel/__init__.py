"""Dynamixel servos: control tables, firmware config, Protocol 2.0, and the bus emulator.

- :mod:`hs_robot.dynamixel.tables` — control tables as data (``firmware_config/control_tables``).
- :mod:`hs_robot.dynamixel.config` — firmware configs: buses, arms, servos, calibration.
- :mod:`hs_robot.dynamixel.protocol` — pure Protocol 2.0 packets (CRC, stuffing, parsing).
- :mod:`hs_robot.dynamixel.emulator` — servos on pseudo-terminals, for hardware-free runs.

The backend (``hs_robot.dynamixel.backend``) and the servo tools build on these.
"""

from hs_robot.dynamixel.config import (
    ArmServos,
    BusConfig,
    FirmwareConfig,
    ServoConfig,
    calibration_path,
    default_config_path,
    load_calibration,
    load_firmware_config,
    load_ports_file,
    write_calibration,
)
from hs_robot.dynamixel.tables import ControlTable, Register, get_table, known_models

__all__ = [
    "ArmServos",
    "BusConfig",
    "ControlTable",
    "FirmwareConfig",
    "Register",
    "ServoConfig",
    "calibration_path",
    "default_config_path",
    "get_table",
    "known_models",
    "load_calibration",
    "load_firmware_config",
    "load_ports_file",
    "write_calibration",
]
