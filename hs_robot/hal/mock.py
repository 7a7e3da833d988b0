"""The mock backend: ideal servos that follow commands within their speed limit.

Grippers too: each arm's gripper starts closed (at its lower limit) and follows its commands
within its speed limit; nothing stands in the jaw, so no grip force is measured (None).

It enforces the invariants a real servo bus has, so code that works here does not merely work
because the fake accepts anything: it must be connected, torque must be on before motion, and a
target outside the joint limits is an error (the HAL must have clamped it already).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.config import check_float
from hs_robot.errors import (
    ConfigError,
    HardwareFaultError,
    NotConnectedError,
    SafetyError,
    TorqueDisabledError,
)
from hs_robot.hal.base import Backend, FloatArray
from hs_robot.hal.gripper import GripCommand, GripState
from hs_robot.hal.options import BackendOptions

SOURCE = "backend mock"


@dataclass(frozen=True)
class MockOptions(BackendOptions):
    """The mock backend's options.

    Attributes:
        initial: arm name -> (n,) start angles [rad] (default: each arm's home pose).
        torque_on_connect: enable torque in ``connect``, as the real backends do.
        fault_at: simulated time [s] after which every read raises HardwareFaultError, to
            rehearse a servo fault without hardware (None: never).
    """

    initial: Mapping[str, npt.ArrayLike] | None = None
    torque_on_connect: bool = True
    fault_at: float | None = None

    def __post_init__(self) -> None:
        if self.initial is not None and not isinstance(self.initial, Mapping):
            raise ConfigError(SOURCE, "initial", f"must map arm names to start angles [rad], "
                              f"got {self.initial!r}")
        if not isinstance(self.torque_on_connect, bool):
            raise ConfigError(SOURCE, "torque_on_connect",
                              f"must be true or false, got {self.torque_on_connect!r}")
        if self.fault_at is not None:
            if isinstance(self.fault_at, bool) or not isinstance(self.fault_at, (int, float)):
                raise ConfigError(SOURCE, "fault_at", f"must be a time [s] >= 0, got "
                                  f"{self.fault_at!r}")
            check_float(float(self.fault_at), SOURCE, "fault_at", lo=0.0)


class MockBackend(Backend):
    """Ideal position servos, simulated time (options: :class:`MockOptions`)."""

    name = "mock"
    realtime = False
    options_type = MockOptions

    def __init__(self, arms: Mapping[str, ArmModel], options: MockOptions | None = None) -> None:
        super().__init__(arms, options)
        opts = self.options
        assert isinstance(opts, MockOptions)
        initial = dict(opts.initial or {})
        unknown = sorted(set(initial) - set(arms))
        if unknown:
            raise ConfigError(SOURCE, "initial", f"unknown arm {unknown[0]!r}; valid: "
                              f"{', '.join(sorted(arms))}")
        self._q = {k: np.array(initial.get(k, a.home), dtype=np.float64) for k, a in arms.items()}
        for k, a in arms.items():
            if self._q[k].shape != (a.n,) or not np.isfinite(self._q[k]).all():
                raise ConfigError(SOURCE, f"initial.{k}", f"must be {a.n} finite angles [rad], "
                                  f"got {self._q[k].tolist()}")
        self._goal = {k: v.copy() for k, v in self._q.items()}
        # Limits and speeds as float lists, read once: writes and advances run every frame.
        self._limits = {k: a.limits.tolist() for k, a in arms.items()}
        self._speeds = {k: a.max_speed.tolist() for k, a in arms.items()}
        # Grippers: (lower, upper, speed) per arm, the present angle and the goal [rad].
        self._grip_spec = {k: (a.description.gripper.lower, a.description.gripper.upper,
                               a.description.gripper.max_speed) for k, a in arms.items()}
        self._grip_q = {k: spec[0] for k, spec in self._grip_spec.items()}
        self._grip_goal = dict(self._grip_q)
        self.connected = False
        self.torque = False
        self._torque_on_connect = opts.torque_on_connect
        self.safe_stops = 0
        self.time = 0.0
        self._fault_at = None if opts.fault_at is None else float(opts.fault_at)

    def connect(self) -> None:
        """Connect with goals at the present pose (bumpless); torque on if so configured."""
        self.connected = True
        self._goal = {k: v.copy() for k, v in self._q.items()}  # bumpless: goal = present
        self._grip_goal = dict(self._grip_q)
        if self._torque_on_connect:
            self.torque = True

    def enable_torque(self, on: bool = True) -> None:
        """Switch the simulated torque on or off."""
        self._require_connected()
        self.torque = on

    def read_positions(self) -> dict[str, FloatArray]:
        """The simulated joint angles [rad]."""
        self._require_connected()
        if self._fault_at is not None and self.time >= self._fault_at:
            raise HardwareFaultError(f"mock: injected fault at t = {self._fault_at:g} s")
        return {k: v.copy() for k, v in self._q.items()}

    def write_targets(self, targets: Mapping[str, FloatArray]) -> None:
        """Set the joint goals that :meth:`advance` moves toward.

        Raises:
            SafetyError: a non-finite goal or one outside the joint limits.
        """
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

    def write_grippers(self, commands: Mapping[str, GripCommand]) -> None:
        """Set the gripper goals; one outside its gripper's range is a SafetyError."""
        self._require_connected()
        if not self.torque:
            raise TorqueDisabledError("mock: gripper goal written while torque is off")
        for name, g in commands.items():
            lo, hi, _ = self._grip_spec[name]
            v = g.position_rad
            if not math.isfinite(v) or v < lo - 1e-9 or v > hi + 1e-9:
                raise SafetyError(f"mock: gripper goal for {name} outside [{lo:g}, {hi:g}]: {v}")
            self._grip_goal[name] = v

    def read_grippers(self) -> dict[str, GripState]:
        """The simulated gripper angles (no force measured)."""
        self._require_connected()
        return {k: GripState(v) for k, v in self._grip_q.items()}

    def advance(self, dt: float) -> None:
        """Move joints and grippers toward their goals at their speed limits for ``dt`` [s]."""
        self.time += dt
        if not self.torque:
            return
        for name, (_, _, v) in self._grip_spec.items():
            q, step = self._grip_q[name], v * dt
            d = self._grip_goal[name] - q
            self._grip_q[name] = q + (step if d > step else -step if d < -step else d)
        present, goals = self._q, self._goal
        for name, speeds in self._speeds.items():
            moved = []
            for q, g, v in zip(present[name].tolist(), goals[name].tolist(), speeds):
                step = v * dt
                d = g - q
                moved.append(q + (step if d > step else -step if d < -step else d))
            present[name] = np.array(moved)  # Python floats: float64

    def safe_stop(self) -> None:
        """Torque off (counted in ``safe_stops``)."""
        self.safe_stops += 1
        self.torque = False

    def disconnect(self) -> None:
        """Torque off and disconnect."""
        self.torque = False
        self.connected = False

    def _require_connected(self) -> None:
        if not self.connected:
            raise NotConnectedError("mock: not connected")
