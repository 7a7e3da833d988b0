"""hs_robot: two robot arms perform a dominance-weighted procedural handshake.

Controllers turn hand targets into joint angles, the handshake model produces the targets and the
shared motion paths, and the hardware abstraction layer carries joint angles to a mock, a MuJoCo
twin or Dynamixel servos.
"""

from hs_robot.arm import ArmDescription, ArmModel
from hs_robot.errors import (
    BackendError,
    ConfigError,
    HardwareFaultError,
    HsRobotError,
    InteractionError,
    SafetyError,
)
from hs_robot.safety import limit_command

__version__ = "0.1.0"

__all__ = [
    "ArmDescription",
    "ArmModel",
    "BackendError",
    "ConfigError",
    "HardwareFaultError",
    "HsRobotError",
    "InteractionError",
    "SafetyError",
    "__version__",
    "limit_command",
]
