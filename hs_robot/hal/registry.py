"""The one registry of backends, keyed by name, and the one place their options are built.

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
from hs_robot.hal.options import BackendOptions, build_options, option_names

_BACKENDS: dict[str, str] = {
    "mock": "hs_robot.hal.mock:MockBackend",
    "mujoco": "hs_robot.sim.backend:MujocoBackend",
    "dynamixel": "hs_robot.dynamixel.backend:DynamixelBackend",
}


def register_backend(name: str, target: str) -> None:
    """Register ``"module:Class"`` under ``name`` (for plug-ins outside the package)."""
    _BACKENDS[name] = target


def backend_names() -> list[str]:
    """The registered backend names, sorted."""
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


def make_options(name: str, **values: Any) -> BackendOptions:
    """The typed options of backend ``name`` built from plain values (checked, nothing built).

    Raises:
        UnknownNameError: no such backend.
        ConfigError: an unknown option (naming the valid ones) or a value out of its range.
    """
    cls = backend_class(name)
    return build_options(cls.options_type, values, f"backend {name}")


def backend_option_names(name: str) -> tuple[str, ...]:
    """The options backend ``name`` takes."""
    return option_names(backend_class(name).options_type)


def make_backend(name: str, arms: Mapping[str, ArmModel], **values: Any) -> Backend:
    """Build (not connect) the backend registered under ``name`` with its typed options.

    ``make_backend("mock", arms, fault_att=0.5)`` raises ConfigError naming ``fault_att`` and
    the valid options.
    """
    cls = backend_class(name)
    return cls(arms, build_options(cls.options_type, values, f"backend {name}"))
