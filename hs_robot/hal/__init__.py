"""Hardware abstraction layer: the backend interface, typed options, the registry and the Hal.

:class:`Hal` is the one façade (safe path included) application code drives a backend through.
"""

from hs_robot.hal.base import SHAKE_TAG, Backend, Hal, SafeStopResult, SendStats
from hs_robot.hal.gripper import GRIP_FORCE_RANGE_N, GripCommand, GripRange, GripState
from hs_robot.hal.options import BackendOptions, build_options, option_names
from hs_robot.hal.registry import (
    backend_class,
    backend_names,
    backend_option_names,
    make_backend,
    make_options,
    register_backend,
)

__all__ = [
    "GRIP_FORCE_RANGE_N",
    "SHAKE_TAG",
    "Backend",
    "BackendOptions",
    "GripCommand",
    "GripRange",
    "GripState",
    "Hal",
    "SafeStopResult",
    "SendStats",
    "backend_class",
    "backend_names",
    "backend_option_names",
    "build_options",
    "make_backend",
    "make_options",
    "option_names",
    "register_backend",
]
