"""The backend interface and the shared HAL path every command takes.

A :class:`Backend` drives a set of named arms (``left``/``right``): the MuJoCo twin simulates both
in one scene, and two Dynamixel arms may share one bus, so a backend serves all arms at once.
Application code never calls ``Backend.write_targets`` directly: it goes through :class:`Hal`,
which applies :func:`hs_robot.safety.limit_command` to every command and counts what it clamped.
"""

from __future__ import annotations

import abc
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.errors import SafetyError
from hs_robot.safety import limit_command

FloatArray = npt.NDArray[np.float64]
log = logging.getLogger(__name__)


class Backend(abc.ABC):
    """A device (or simulation) that carries joint angles to arms.

    Subclasses implement the five abstract methods. Angles are for each arm's positioning joints,
    in [rad], in ``ArmModel.joint_names`` order.
    """

    #: Registry name.
    name: ClassVar[str] = "abstract"
    #: True where time passes on its own (hardware): the bridge loop must then run on the clock.
    realtime: ClassVar[bool] = False

    def __init__(self, arms: Mapping[str, ArmModel], **options: Any) -> None:
        self.arms = dict(arms)
        self.options = options

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the device, enable torque and hold the present pose (bumpless)."""

    @abc.abstractmethod
    def read_positions(self) -> dict[str, FloatArray]:
        """Measured joint angles per arm [rad]."""

    @abc.abstractmethod
    def write_targets(self, targets: Mapping[str, FloatArray]) -> None:
        """Send joint targets per arm [rad]; only ever called through :class:`Hal`."""

    @abc.abstractmethod
    def safe_stop(self) -> None:
        """Bring every arm to its safe state (torque off, or hold), each attempted."""

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Release the device. Safe to call twice."""

    def advance(self, dt: float) -> None:  # noqa: B027 - optional hook, no-op by default
        """Let one control period pass: simulated backends integrate, hardware does nothing."""

    def health(self) -> dict[str, Any]:
        """Backend-specific status polled at a low rate (temperatures, voltages ...)."""
        return {}

    def on_frame(self, t: float, tags: frozenset[str]) -> None:  # noqa: B027 - optional hook
        """Called by the bridge once per frame after ``advance``, with the simulated or wall time
        [s] and tags describing the interaction (e.g. ``{"shake"}`` while both arms shake), so a
        backend can gather per-phase statistics without knowing the interaction."""

    def report(self) -> dict[str, Any]:
        """Backend-specific figures merged into the run report at the end (e.g. grip contact)."""
        return {}

    def __enter__(self) -> Backend:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if exc_type is not None:
                self.safe_stop()
        finally:
            self.disconnect()


@dataclass
class SendStats:
    """Counts kept by :class:`Hal` over a run."""

    commands: int = 0
    limit_violations: int = 0  # commands clamped to a joint limit
    speed_clamps: int = 0  # commands clamped to the per-step speed limit
    per_arm_limit_violations: dict[str, int] = field(default_factory=dict)


class Hal:
    """The shared path from the application to a backend.

    Every command goes through :func:`limit_command` against the arm's limits, its speed limits and
    the previous command; what was actually sent is returned and remembered.
    """

    def __init__(self, backend: Backend, dt: float) -> None:
        self.backend = backend
        self.dt = dt
        self.stats = SendStats(per_arm_limit_violations={k: 0 for k in backend.arms})
        self._last: dict[str, FloatArray] = {}

    @property
    def arms(self) -> dict[str, ArmModel]:
        return self.backend.arms

    def read(self) -> dict[str, FloatArray]:
        """Measured joint angles; the first read also seeds the previous command."""
        q = self.backend.read_positions()
        last = self._last
        for name, v in q.items():
            if not math.isfinite(sum(v.tolist())):  # any NaN/inf makes the sum non-finite
                raise SafetyError(f"arm {name}: non-finite measured position {v.tolist()}")
            if name not in last:
                last[name] = np.array(v, dtype=np.float64)
        return q

    def send(self, targets: Mapping[str, npt.ArrayLike]) -> dict[str, FloatArray]:
        """Limit every arm's command, send them together, and return what was sent."""
        arms = self.backend.arms
        if targets.keys() != arms.keys():
            raise SafetyError(f"targets for {sorted(targets)}, arms are {sorted(arms)}")
        if not self._last:
            self.read()
        last = self._last
        stats = self.stats
        sent: dict[str, FloatArray] = {}
        # Limit all arms before sending any: a bad command for one arm sends nothing at all.
        for name, target in targets.items():
            arm = arms[name]
            res = limit_command(target, last[name], arm.limits, arm.max_speed, self.dt)
            if res.any_position_clamped:
                stats.limit_violations += 1
                stats.per_arm_limit_violations[name] += 1
            if res.any_speed_clamped:
                stats.speed_clamps += 1
            sent[name] = res.q
        self.backend.write_targets(sent)
        stats.commands += 1
        last.update(sent)
        return sent

    def last_sent(self, name: str) -> FloatArray | None:
        return self._last.get(name)
