"""The one registry of backends, keyed by name.

Entries are import paths so that heavy or environment-sensitive modules (MuJoCo reads
``MUJOCO_GL`` at import; the Dynamixel SDK) load only when their backend is asked for.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from hs_robot.arm import ArmModel
from hs_robot.errors import UnknownNameError
from hs_robot.hal.base import Backend

_BACKENDS: dict[str, str] = {
    "mock": "hs_robot.hal.mock:MockBackend",
    "mujoco": "hs_robot.sim.backend:MujocoBackend",
    "dynamixel": "hs_robot.dynamixel.backend:DynamixelBackend",
}


def register_backend(name: str, target: str) -> None:
    """Register ``"module:Class"`` under ``name`` (for plug-ins outside the package)."""
    _BACKENDS[name] = target


def backend_names() -> list[str]:
    return sorted(_BACKENDS)


def backend_class(name: str) -> type[Backend]:
    """The backend class registered under ``name``."""
    if name not in _BACKENDS:
        raise UnknownNameError("backend", name, list(_BACKENDS))
    module_name, _, cls_name = _BACKENDS[name].partition(":")
    cls = getattr(importlib.import_module(module_name), cls_name)
    if not (isinstance(cls, type) and issubclass(cls, Backend)):
        raise TypeError(f"{_BACKENDS[name]} is not a Backend")
    return cls


def make_backend(name: str, arms: Mapping[str, ArmModel], **options: Any) -> Backend:
    """Build (not connect) the backend registered under ``name``."""
    return backend_class(name)(arms, **options)
