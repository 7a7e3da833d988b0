"""Hardware abstraction layer: the backend interface, the registry and the shared safe path."""

from hs_robot.hal.base import Backend, Hal, SendStats
from hs_robot.hal.registry import backend_class, backend_names, make_backend, register_backend

__all__ = [
    "Backend",
    "Hal",
    "SendStats",
    "backend_class",
    "backend_names",
    "make_backend",
    "register_backend",
]
