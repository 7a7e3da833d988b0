"""The backend interface and the HAL, the one façade application code drives a backend through.

A :class:`Backend` drives a set of named arms (``left``/``right``): the MuJoCo twin simulates both
in one scene, and two Dynamixel arms may share one bus, so a backend serves all arms at once.
Application code never calls a backend directly: it goes through :class:`Hal`, which checks the
control rate with the backend before connecting, connects and releases it (a context manager
that safe-stops on an exception, and always before releasing), applies
:func:`hs_robot.safety.limit_command` to every command and counts what it clamped, passes the
per-frame hooks (``advance``, ``on_frame``, ``health``), the final ``report`` and the backend's
own outputs (a video) on, and says what a safe stop could not confirm
(:class:`SafeStopResult`). Safe stops and releases are not cut short by a second Ctrl-C
(:mod:`hs_robot.signals`).

Each arm's gripper travels the same path: a frame may carry a :class:`GripCommand` per arm next to
the joint command, clamped by the same :func:`~hs_robot.safety.limit_command` (the gripper
joint's limits and speed from the arm description) before the backend sees it.
"""

from __future__ import annotations

import abc
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from hs_robot import signals
from hs_robot.arm import ArmModel
from hs_robot.errors import SafeStopError, SafetyError
from hs_robot.hal.gripper import GripCommand, GripState
from hs_robot.hal.options import BackendOptions
from hs_robot.outputs import OutputResults
from hs_robot.safety import float_list, limit_command, limit_floats

FloatArray = npt.NDArray[np.float64]
log = logging.getLogger(__name__)

#: Frame tag: both hands are meant to grip each other (a handshake's shake phase). Interactions
#: set it, backends gather grip statistics over the frames that carry it.
SHAKE_TAG = "shake"


class Backend(abc.ABC):
    """A device (or simulation) that carries joint angles to arms.

    Subclasses implement the five abstract methods. Angles are for each arm's positioning joints,
    in [rad], in ``ArmModel.joint_names`` order. A backend that drives grippers also implements
    :meth:`write_grippers` and :meth:`read_grippers`; by default a backend has none (gripper
    commands are clamped and recorded by the HAL, then ignored, and nothing is measured).

    Args:
        arms: arm name -> model.
        options: an instance of the class's ``options_type`` (None: its defaults). Objects a
            backend depends on (an SDK ...) are keyword-only arguments of the subclass.
    """

    #: Registry name.
    name: ClassVar[str] = "abstract"
    #: True where time passes on its own (hardware): the frame loop must then run on the clock.
    realtime: ClassVar[bool] = False
    #: The options this backend takes (see :mod:`hs_robot.hal.options`).
    options_type: ClassVar[type[BackendOptions]] = BackendOptions

    def __init__(self, arms: Mapping[str, ArmModel], options: BackendOptions | None = None
                 ) -> None:
        self.arms = dict(arms)
        if options is None:
            options = self.options_type()
        if not isinstance(options, self.options_type):
            raise TypeError(f"{type(self).__name__} takes {self.options_type.__name__}, got "
                            f"{type(options).__name__}")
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

    def write_grippers(self, commands: Mapping[str, GripCommand]) -> None:  # noqa: B027
        """Send gripper commands per arm (after the HAL's clamp).

        Only ever called through :class:`Hal`, just before :meth:`write_targets` of the same
        frame (so a backend may send both in one transaction). An arm not named keeps its last
        gripper command. Default: no gripper, nothing to send.
        """

    def read_grippers(self) -> dict[str, GripState]:
        """Measured gripper angle (and force, where known) per arm.

        Called after :meth:`read_positions` of the same frame. Default: no gripper, nothing
        measured.
        """
        return {}

    @abc.abstractmethod
    def safe_stop(self) -> None:
        """Bring every arm to its safe state (torque off, or hold), each attempted.

        Raises:
            SafeStopError: after every servo was attempted, naming those it could not confirm
                safe (any other exception counts as none confirmed).
        """

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Release the device. Safe to call twice."""

    def advance(self, dt: float) -> None:  # noqa: B027 - optional hook, no-op by default
        """Let one control period pass: simulated backends integrate, hardware does nothing."""

    def health(self) -> dict[str, Any]:
        """Backend-specific status polled at a low rate (temperatures, voltages ...)."""
        return {}

    def on_frame(self, t: float, tags: frozenset[str]) -> None:  # noqa: B027 - optional hook
        """Observe one frame: called after ``advance`` with the loop time [s] and its tags.

        The tags describe the moment (e.g. :data:`SHAKE_TAG` while both hands grip), so a
        backend can gather per-phase statistics without knowing the interaction.
        """

    def report(self) -> dict[str, Any]:
        """Backend-specific figures merged into the run report at the end (e.g. grip contact)."""
        return {}

    def check_rate(self, rate_hz: float) -> None:  # noqa: B027 - optional hook, no-op by default
        """Refuse a control rate this device cannot run at; called before ``connect``.

        Raises:
            ConfigError: field ``rate_hz``, naming both values, e.g. for a rate slower than the
                servos' watchdog.
        """

    def output_paths(self) -> dict[str, Path]:
        """The files :meth:`write_outputs` will write, by option name (``video``)."""
        return {}

    def write_outputs(self) -> OutputResults:
        """Write the files this backend makes of a run (e.g. the twin's video).

        Called after the run and after the run's own report and recording.

        Returns:
            Each file written or failed, by option name (``video``).
        """
        return OutputResults()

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


@dataclass(frozen=True)
class SafeStopResult:
    """What a safe stop achieved.

    Attributes:
        unconfirmed: servos or arms not confirmed in their safe state (empty: all confirmed).
        problem: what went wrong (None: the stop succeeded).
    """

    unconfirmed: tuple[str, ...] = ()
    problem: str | None = None

    @property
    def confirmed(self) -> bool:
        """True when every arm was confirmed in its safe state."""
        return self.problem is None

    def as_dict(self) -> dict[str, Any]:
        """For reports."""
        return {"confirmed": self.confirmed, "unconfirmed": list(self.unconfirmed),
                "problem": self.problem}


@dataclass
class SendStats:
    """Counts kept by :class:`Hal` over a run."""

    commands: int = 0
    limit_violations: int = 0  # commands clamped to a joint limit
    speed_clamps: int = 0  # commands clamped to the per-step speed limit
    per_arm_limit_violations: dict[str, int] = field(default_factory=dict)


class Hal:
    """The one façade between the application and a backend.

    Every command goes through :func:`limit_command` against the arm's limits, its speed limits and
    the previous command; what was actually sent is returned and remembered. As a context
    manager it connects on entry and disconnects on exit; the arms are brought to their safe
    state before every release, and what that could not confirm is kept in
    :attr:`safe_stop_result`.

    Args:
        backend: the backend, built but not connected (see :func:`hs_robot.hal.make_backend`).
        dt: the control period [s]: one ``send``'s speed-limit step and one ``advance``.

    Raises:
        ConfigError: the backend cannot run at ``1 / dt`` (``Backend.check_rate``).
    """

    def __init__(self, backend: Backend, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"Hal: dt must be a finite period > 0 s, got {dt}")
        backend.check_rate(1.0 / dt)
        #: The backend itself, for backend-specific inspection (bus statistics ...); motion and
        #: lifecycle go through the Hal's methods.
        self.backend = backend
        self.dt = dt
        self.stats = SendStats(per_arm_limit_violations={k: 0 for k in backend.arms})
        #: The last safe stop's outcome (None: none yet).
        self.safe_stop_result: SafeStopResult | None = None
        self._last: dict[str, FloatArray] = {}
        # Gripper: the last command sent per arm, the previous position the speed limit steps
        # from (the last command, else the first measurement), and each gripper's limits.
        self._last_grip: dict[str, GripCommand] = {}
        self._grip_prev: dict[str, float] = {}
        self._grip_limits = {
            name: (np.array([[a.description.gripper.lower, a.description.gripper.upper]]),
                   [a.description.gripper.max_speed])
            for name, a in backend.arms.items()}
        # An arm's joints and its gripper are clamped in one call of the clamp (joint by joint,
        # as two calls would): limits and speeds with the gripper's as the last row, as float
        # lists converted once for limit_floats (every frame clamps with them).
        self._with_gripper_floats = {
            name: (np.vstack((a.limits, self._grip_limits[name][0])).tolist(),
                   np.append(a.max_speed, a.description.gripper.max_speed).tolist())
            for name, a in backend.arms.items()}

    @property
    def arms(self) -> dict[str, ArmModel]:
        """The arm models by name, as the backend holds them."""
        return self.backend.arms

    @property
    def realtime(self) -> bool:
        """True where the backend's time passes on its own (hardware)."""
        return self.backend.realtime

    # --- lifecycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        """Connect the backend; a Ctrl-C interrupts it.

        If that fails or is interrupted, the backend is safe-stopped and released (each step
        attempted) and the error re-raised: some servos may already hold torque.
        """
        try:
            with signals.interruptible():
                self.backend.connect()
        except BaseException:
            with signals.deferred():
                self.stop_safely()
                self._disconnect_quietly()
            raise

    def disconnect(self) -> None:
        """Bring the arms to their safe state unless done, then release the backend.

        Safe to call twice.
        """
        with signals.deferred():
            if self.safe_stop_result is None:
                self.stop_safely()
            self.backend.disconnect()

    def __enter__(self) -> Hal:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.disconnect()
            return
        with signals.deferred():
            self.stop_safely()
            self._disconnect_quietly()  # the exception in flight is the one to report

    def safe_stop(self) -> None:
        """Bring every arm to its safe state (raises what the backend raises)."""
        self.backend.safe_stop()

    def stop_safely(self) -> SafeStopResult:
        """Bring every arm to its safe state and return what that could not confirm.

        A failed safe stop is logged and returned (also kept in :attr:`safe_stop_result`), never
        raised, so it cannot hide the fault that called for it. Signals are deferred meanwhile.
        """
        with signals.deferred():
            try:
                self.backend.safe_stop()
            except SafeStopError as exc:
                result = SafeStopResult(exc.unconfirmed, str(exc))
            except Exception as exc:  # nothing is known to be safe
                result = SafeStopResult(tuple(f"arm {n}" for n in self.backend.arms), str(exc))
            else:
                result = SafeStopResult()
        if result.problem is not None:
            log.error("safe stop failed (not confirmed in their safe state: %s): %s",
                      ", ".join(result.unconfirmed) or "none", result.problem)
        self.safe_stop_result = result
        return result

    def _disconnect_quietly(self) -> None:
        try:
            self.backend.disconnect()
        except Exception as exc:
            log.error("disconnect failed: %s", exc)

    def write_outputs(self) -> OutputResults:
        """Write the backend's own outputs of the run (e.g. a video), after everything else.

        After a Ctrl-C or SIGTERM (under :func:`hs_robot.signals.handling`) they are skipped; one
        that comes while they are written stops only them. Either way they are returned as
        failed, with the reason.
        """
        planned = self.backend.output_paths()
        results = OutputResults()
        if not planned:
            return results
        if signals.received() is not None:
            results.failed.update({n: "skipped: the run was stopped by a signal" for n in planned})
            return results
        try:
            results.merge(self.backend.write_outputs())
        except (KeyboardInterrupt, signals.Terminated) as exc:
            if signals.received() is None:  # not ours to handle (no signals.handling)
                raise
            what = "Ctrl-C" if isinstance(exc, KeyboardInterrupt) else "SIGTERM"
            for n in planned:
                if n not in results.written:
                    results.failed[n] = f"interrupted ({what})"
        return results

    # --- each frame -----------------------------------------------------------------------------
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

    def read_grippers(self) -> dict[str, GripState]:
        """Measured grippers per arm (empty where the backend has none).

        An arm's first reading also seeds the position its first gripper command is
        speed-limited from.
        """
        states = self.backend.read_grippers()
        prev = self._grip_prev
        for name, st in states.items():
            f = st.force_n
            if not math.isfinite(st.position_rad) or (f is not None and not math.isfinite(f)):
                raise SafetyError(f"arm {name}: non-finite measured gripper {st}")
            if name not in prev:
                prev[name] = float(st.position_rad)
        return states

    def send(self, targets: Mapping[str, npt.ArrayLike],
             grips: Mapping[str, GripCommand] | None = None) -> dict[str, FloatArray]:
        """Limit every arm's command (and gripper command, where given) and send them together.

        Returns the joint commands sent; the gripper commands sent are in :meth:`last_grip`.

        A gripper with neither a previous command nor a measurement (a backend without
        grippers) takes its first command inside its limits, without the speed limit.
        """
        arms = self.backend.arms
        if targets.keys() != arms.keys():
            raise SafetyError(f"targets for {sorted(targets)}, arms are {sorted(arms)}")
        if not self._last:
            self.read()
        last = self._last
        stats = self.stats
        dt = self.dt
        grip_sent: dict[str, GripCommand] = {}
        if grips and not grips.keys() <= arms.keys():
            unknown = sorted(set(grips) - set(arms))
            raise SafetyError(f"gripper commands for {unknown}, arms are {sorted(arms)}")
        sent: dict[str, FloatArray] = {}
        # Limit all arms before sending any: a bad command for one arm sends nothing at all.
        clamped: dict[str, tuple[bool, bool]] = {}
        for name, target in targets.items():
            arm = arms[name]
            g = grips.get(name) if grips else None
            if g is None:
                res = limit_command(target, last[name], arm.limits, arm.max_speed, dt)
                sent[name] = res.q
            else:
                # The joints and the gripper through one limit_command: the same clamp joint by
                # joint, the gripper's position as one more joint.
                goal = g.position_rad
                prev = self._grip_prev.get(name)
                if prev is None:  # nothing known: the command itself, inside the limits
                    lo, hi = self._grip_limits[name][0][0].tolist()
                    prev = min(max(goal, lo), hi) if math.isfinite(goal) else goal
                limits, speeds = self._with_gripper_floats[name]
                # limit_command's conversions, done here: the limits once, the command and the
                # previous one as Python floats (float_list checks the command is 1-D).
                res = limit_floats([*float_list(target), float(goal)],
                                   [*last[name].tolist(), float(prev)], limits, speeds, dt)
                q = res.q
                sent[name] = q[:-1]
                qg = q.tolist()[-1]
                # Unclamped (the usual case) the command goes on as it is: it is frozen.
                grip_sent[name] = g if type(goal) is float and qg == goal else g.with_position(qg)
            # any() of the flags as lists (LimitedCommand.any_*_clamped, without the calls).
            clamped[name] = (any(res.position_clamped.tolist()),
                             any(res.speed_clamped.tolist()))
        for name, (pos, spd) in clamped.items():
            if pos:
                stats.limit_violations += 1
                stats.per_arm_limit_violations[name] += 1
            if spd:
                stats.speed_clamps += 1
        if grip_sent:
            self.backend.write_grippers(grip_sent)
        self.backend.write_targets(sent)
        stats.commands += 1
        last.update(sent)
        for name, g in grip_sent.items():
            self._last_grip[name] = g
            self._grip_prev[name] = g.position_rad
        return sent

    def last_sent(self, name: str) -> FloatArray | None:
        """The last command sent to arm ``name`` (its first measured pose before any send)."""
        return self._last.get(name)

    def last_grip(self, name: str) -> GripCommand | None:
        """The last gripper command sent to arm ``name`` (None: none yet)."""
        return self._last_grip.get(name)

    def advance(self) -> None:
        """Let one control period pass (simulated backends integrate; hardware does nothing)."""
        self.backend.advance(self.dt)

    def on_frame(self, t: float, tags: frozenset[str]) -> None:
        """Tell the backend a frame at loop time ``t`` [s] ended, with the frame's tags."""
        self.backend.on_frame(t, tags)

    def health(self) -> dict[str, Any]:
        """Poll the backend's health (temperatures, voltages ...); a backend raises on a fault."""
        return self.backend.health()

    def report(self) -> dict[str, Any]:
        """The backend's figures for the run report (e.g. grip contact).

        A backend whose report fails gives none (the failure is logged): the run's own report
        must still be written.
        """
        try:
            return self.backend.report()
        except Exception as exc:
            log.error("backend report failed: %s", exc)
            return {}
