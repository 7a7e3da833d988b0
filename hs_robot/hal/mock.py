"""The mock backend: ideal servos that follow commands within their speed limit.

It enforces the invariants a real servo bus has, so code that works here does not merely work
because the fake accepts anything: it must be connected, torque must be on before motion, and a
target outside the joint limits is an error (the HAL must have clamped it already).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from hs_robot.arm import ArmModel
from hs_robot.errors import (
    HardwareFaultError,
    NotConnectedError,
    SafetyError,
    TorqueDisabledError,
)
from hs_robot.hal.base import Backend, FloatArray


class MockBackend(Backend):
    """Ideal position servos, simulated time.

    Options:
        initial: mapping arm name -> (n,) start angles [rad] (default: each arm's home pose).
        torque_on_connect: enable torque in ``connect`` (default True), as the real backends do.
        fault_at: simulated time [s] after which every read raises HardwareFaultError, to
            rehearse a servo fault without hardware.
    """

    name = "mock"
    realtime = False

    def __init__(self, arms: Mapping[str, ArmModel], **options: Any) -> None:
        super().__init__(arms, **options)
        initial = options.get("initial") or {}
        self._q = {k: np.array(initial.get(k, a.home), dtype=np.float64) for k, a in arms.items()}
        self._goal = {k: v.copy() for k, v in self._q.items()}
        # Limits and speeds as float lists, read once: writes and advances run every frame.
        self._limits = {k: a.limits.tolist() for k, a in arms.items()}
        self._speeds = {k: a.max_speed.tolist() for k, a in arms.items()}
        self.connected = False
        self.torque = False
        self._torque_on_connect = bool(options.get("torque_on_connect", True))
        self.safe_stops = 0
        self.time = 0.0
        fault_at = options.get("fault_at")
        self._fault_at = None if fault_at is None else float(fault_at)

    def connect(self) -> None:
        self.connected = True
        self._goal = {k: v.copy() for k, v in self._q.items()}  # bumpless: goal = present
        if self._torque_on_connect:
            self.torque = True

    def enable_torque(self, on: bool = True) -> None:
        self._require_connected()
        self.torque = on

    def read_positions(self) -> dict[str, FloatArray]:
        self._require_connected()
        if self._fault_at is not None and self.time >= self._fault_at:
            raise HardwareFaultError(f"mock: injected fault at t = {self._fault_at:g} s")
        return {k: v.copy() for k, v in self._q.items()}

    def write_targets(self, targets: Mapping[str, FloatArray]) -> None:
        self._require_connected()
        if not self.torque:
            raise TorqueDisabledError("mock: goal written while torque is off")
        for name, t in targets.items():
            goal = np.array(t, dtype=np.float64)
            values = goal.tolist()
            for v, (lo, hi) in zip(values, self._limits[name]):
                if not math.isfinite(v):
                    raise SafetyError(f"mock: non-finite goal for {name}")
                if v < lo - 1e-9 or v > hi + 1e-9:
                    raise SafetyError(f"mock: goal for {name} outside joint limits: {values}")
            self._goal[name] = goal

    def advance(self, dt: float) -> None:
        self.time += dt
        if not self.torque:
            return
        present, goals = self._q, self._goal
        for name, speeds in self._speeds.items():
            moved = []
            for q, g, v in zip(present[name].tolist(), goals[name].tolist(), speeds):
                step = v * dt
                d = g - q
                moved.append(q + (step if d > step else -step if d < -step else d))
            present[name] = np.array(moved)  # Python floats: float64

    def safe_stop(self) -> None:
        self.safe_stops += 1
        self.torque = False

    def disconnect(self) -> None:
        self.torque = False
        self.connected = False

    def _require_connected(self) -> None:
        if not self.connected:
            raise NotConnectedError("mock: not connected")
