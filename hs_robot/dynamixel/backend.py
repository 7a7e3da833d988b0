"""The Dynamixel backend: two (or more) arms of Protocol 2.0 servos on one or more buses.

``DynamixelBackend`` maps each arm of the HAL to an arm of a firmware config
(:mod:`hs_robot.dynamixel.config`), each arm to a bus, and each joint to a servo. The work is
split by job:

- :mod:`~hs_robot.dynamixel.worker`: one thread per bus for connect and the safe stop, so buses
  work in parallel;
- :mod:`~hs_robot.dynamixel.connect`: open, check and a bumpless start of each bus, and the
  packet timeouts, checked against each bus's measured ping time
  (:mod:`~hs_robot.dynamixel.latency`);
- :mod:`~hs_robot.dynamixel.cycle`: each cycle, one sync write of goal positions and one (fast)
  sync read of present positions per bus, all buses at once in the caller's thread; a failed or
  partial read is retried a bounded number of times, then :class:`HardwareFaultError`;
- :mod:`~hs_robot.dynamixel.health`: hardware error status, temperature, input voltage,
  load/current and watchdog, polled at a low rate by ``health()`` (the bridge calls it every
  0.5 s) and from ``read_positions`` when nobody asked for a while; a hardware error is a
  :class:`HardwareFaultError`;
- :mod:`~hs_robot.dynamixel.safe_stop`: torque off on every servo, each attempted even when
  another fails (or, where the config's ``safe_stop = "hold"``, hold the present pose);
- :mod:`~hs_robot.dynamixel.settings`: the options and the RAM/EEPROM settings a config means.

Moving to the start pose at limited speed is the bridge's homing phase: its commands go through
the HAL's shared safety path, which limits the speed of every step.

Grippers (current-based position mode): a gripper command's position goes out with the next goal
write; its grip-force target becomes the gripper's Goal Current (written when it changes) through
the servo's torque constant and jaw lever (:mod:`~hs_robot.dynamixel.grip_force`); without a
target the configured squeeze (``goal_current``) applies. While a gripper of a bus holds a
grip-force target, that bus's cycle reads the grippers' Present Current with the positions (10
bytes a servo instead of 4) and reports it as their grip force; otherwise the force is not
measured (None), and the cycle stays as short as without grippers.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np

from hs_robot.arm import ArmDescription, ArmModel
from hs_robot.dynamixel import connect
from hs_robot.dynamixel.bus import DynamixelBus
from hs_robot.dynamixel.config import (
    FirmwareConfig,
    ServoConfig,
    TickScale,
    default_config_path,
    load_firmware_config,
    load_ports_file,
)
from hs_robot.dynamixel.cycle import arm_watchdog, read_all, read_ticks, write_all_goals
from hs_robot.dynamixel.grip_force import (
    force_from_current,
    goal_current,
    measures_force,
    write_goal_currents,
)
from hs_robot.dynamixel.health import (
    WATCHDOG_EXPIRED,
    hardware_error_text,
    health_entry,
    health_faults,
)
from hs_robot.dynamixel.latency import (
    HINT_LATENCY_MS,
    PTY_LATENCY_MS,
    UNKNOWN_LATENCY_MS,
    latency_hint,
)
from hs_robot.dynamixel.safe_stop import stop_bus
from hs_robot.dynamixel.sdk import Sdk, load_sdk
from hs_robot.dynamixel.settings import DEFAULT_HEALTH_PERIOD_S, DynamixelOptions
from hs_robot.dynamixel.worker import BusWorker, Slot, gather, on_buses
from hs_robot.errors import (
    BackendError,
    ConfigError,
    HardwareFaultError,
    NotConnectedError,
    SafeStopError,
    TorqueDisabledError,
)
from hs_robot.hal.base import Backend, FloatArray
from hs_robot.hal.gripper import GripCommand, GripState
from hs_robot.hal.options import BackendOptions
from hs_robot.realtime import Grant, Scheduling

log = logging.getLogger(__name__)
T = TypeVar("T")


class DynamixelBackend(Backend):
    """Arms of Dynamixel X-series servos (Protocol 2.0) through ``dynamixel-sdk``.

    Args:
        arms: arm name -> ArmModel; every name must be an arm of the firmware config.
        options: see :class:`~hs_robot.dynamixel.settings.DynamixelOptions` (None: defaults).
        sdk: SDK constructors (default: the installed ``dynamixel_sdk``).
        **values: the options as keywords, built into ``options`` (until the registry builds
            them; ``seed``, which the handshake runner still passes to every backend, is
            dropped).
    """

    name = "dynamixel"
    realtime = True
    options_type: ClassVar[type[BackendOptions]] = DynamixelOptions

    def __init__(
        self,
        arms: Mapping[str, ArmModel],
        options: DynamixelOptions | None = None,
        *,
        sdk: Sdk | None = None,
    ) -> None:
        super().__init__(arms, options)
        opts = self.options
        assert isinstance(opts, DynamixelOptions)
        self._opts = opts
        self._sdk = sdk

        descriptions = self._descriptions(opts.config)
        self.config: FirmwareConfig = load_firmware_config(opts.config, descriptions)
        if opts.ports_file is not None:
            self.config = self.config.with_ports(load_ports_file(opts.ports_file),
                                                 str(opts.ports_file))
        missing = sorted(set(self.arms) - set(self.config.arms))
        if missing:
            raise ConfigError(self.config.source, "arm",
                              f"no servos configured for arm {missing[0]!r}; the config has "
                              f"{sorted(self.config.arms)}")
        for name, model in self.arms.items():
            got = tuple(s.joint for s in self.config.arms[name].joints)
            if got != model.joint_names:
                raise ConfigError(self.config.source, f"arm.{name}",
                                  f"joints {list(got)} do not match the arm's "
                                  f"{list(model.joint_names)}")
        for name, q in opts.gripper_positions.items():
            if name not in self.arms:
                raise ConfigError(f"backend {self.name}", f"gripper_positions.{name}",
                                  f"no such arm; valid: {sorted(self.arms)}")
            grip = self.arms[name].description.gripper
            if not grip.lower <= q <= grip.upper:
                raise ConfigError(f"backend {self.name}", f"gripper_positions.{name}",
                                  f"must be in [{grip.lower:g}, {grip.upper:g}] rad, got {q}")

        self._workers: dict[str, BusWorker] = {}
        self._chains: dict[str, list[Slot]] = {}
        # Per cycle conversions, compiled at connect: bus -> ID -> (arm, chain index or None
        # for the gripper, its TickScale); arm -> (its bus, (ID, TickScale) per joint).
        self._decode: dict[str, dict[int, tuple[str, int | None, TickScale]]] = {}
        self._encode: dict[str, tuple[str, tuple[tuple[int, TickScale], ...]]] = {}
        self._n = {name: a.n for name, a in self.arms.items()}
        self._q: dict[str, list[float]] = {}
        self._gripper_q: dict[str, float] = {}
        self._gripper_force: dict[str, float | None] = {}
        self._grip_target: dict[str, bool] = {}  # arm -> its gripper holds a force target
        self._grip_slots: dict[str, tuple[BusWorker, Slot]] = {}
        self._force_warned: set[str] = set()
        self._connected = False
        self._torque_on = False
        self._stopped = False
        self._last_health = 0.0
        self._health: dict[str, Any] = {}
        self._lock = threading.Lock()  # guards connect/stop/disconnect against each other
        self.cycles = 0
        # This connection's read cycles: [time of the first, time of the last, count].
        self._cycle_span: list[float] = []
        self._final_stats: dict[str, dict[str, Any]] = {}
        self._sdk_latency_before: float | None = None
        self._rt: Grant | None = None  # SCHED_FIFO from connect to disconnect (rt_priority)
        self._scheduling: Scheduling | None = None

    def _descriptions(self, config: str | Path | None) -> dict[str, ArmDescription]:
        # Config arms the caller did not pass still need a description to validate against.
        from hs_robot.config import load_toml

        path = Path(config) if config is not None else default_config_path()
        raw_arms = load_toml(path).get("arm", {})
        names = list(raw_arms) if isinstance(raw_arms, Mapping) else []
        default = ArmDescription.default()
        out = {n: default for n in names}
        out.update({n: a.description for n, a in self.arms.items()})
        return out

    # -- helpers ---------------------------------------------------------------------------

    @property
    def retries(self) -> int:
        """Extra attempts after a failed read or unanswered write."""
        return self._opts.retries

    @property
    def health_period_s(self) -> float:
        """Period of the internal health poll [s]."""
        return self._opts.health_period_s

    @property
    def sdk(self) -> Sdk:
        """The dynamixel-sdk module in use, imported on first use when none was injected."""
        if self._sdk is None:
            self._sdk = load_sdk()
        return self._sdk

    def _on_buses(self, fn: Callable[[BusWorker], T],
                  workers: Mapping[str, BusWorker] | None = None) -> dict[str, T]:
        """Run ``fn`` on every bus in its own thread; wait for all; raise the errors together."""
        return on_buses(self._workers if workers is None else workers, fn)

    def _require(self) -> None:
        if not self._connected:
            raise NotConnectedError("dynamixel: not connected")

    # -- connect ---------------------------------------------------------------------------

    def connect(self) -> None:
        """Open every bus, check the servos and hold the present pose with torque on."""
        with self._lock:
            if self._connected:
                return
            workers: dict[str, BusWorker] = {}
            for bus_name, bc in self.config.buses.items():
                slots = [Slot(arm, self._index(arm, s), s)
                         for arm, s in self.config.servos_on_bus(bus_name) if arm in self.arms]
                if not slots:
                    continue
                bus = DynamixelBus(bc, [s.servo for s in slots], self.sdk, retries=self.retries)
                workers[bus_name] = BusWorker(bus, slots)
            self._chains = {
                arm: sorted((sl for w in workers.values() for sl in w.slots
                             if sl.arm == arm and sl.chain_index is not None),
                            key=lambda sl: sl.chain_index or 0)
                for arm in self.arms}
            self._grip_slots = {sl.arm: (w, sl) for w in workers.values() for sl in w.slots
                                if sl.chain_index is None}
            self._decode = {name: {sl.servo.id: (sl.arm, sl.chain_index, sl.servo.tick_scale)
                                   for sl in w.slots} for name, w in workers.items()}
            self._encode = {arm: (self.config.arms[arm].bus,
                                  tuple((sl.servo.id, sl.servo.tick_scale) for sl in chain))
                            for arm, chain in self._chains.items()}
            opts = self._opts
            self._sdk_latency_before = self.sdk.get_latency_timer()
            assumed = connect.set_sdk_latency(self.sdk, workers, opts.latency_timer_ms)
            check = functools.partial(connect.open_and_check, source=self.config.source,
                                      verify_eeprom=opts.verify_eeprom,
                                      fast_option=opts.fast_sync_read)
            if opts.rt_priority and self._rt is None:
                # Before the bus threads start (they inherit the policy); released with the
                # ports (_close_all), also when this connect fails.
                self._rt = Grant(opts.rt_priority)
                self._scheduling = self._rt.scheduling
                if not self._scheduling.granted:
                    log.warning("dynamixel: SCHED_FIFO priority %d refused (%s); running under "
                                "%s", opts.rt_priority, self._scheduling.note,
                                self._scheduling.policy)
            try:
                self._on_buses(connect.probe_latency, workers)
                connect.adopt_measured_latency(self.sdk, workers, assumed,
                                               opts.latency_timer_ms)
                self._on_buses(check, workers)
                self._workers = workers
                self._on_buses(functools.partial(connect.start_bus,
                                                 gripper_rad=opts.gripper_positions))
            except BaseException:
                self._workers = workers
                self._abort_connect()
                raise
            self._connected = True
            self._torque_on = True
            self._stopped = False
            self._last_health = time.monotonic()
            self._cycle_span = []
            self._store_positions(read_ticks(self._workers))
            log.info("dynamixel: connected %s", ", ".join(
                f"{w.bus.name} ({w.bus.port_name}, {len(w.ids)} servos, "
                f"{'fast ' if w.fast else ''}sync read)" for w in self._workers.values()))

    def _index(self, arm: str, servo: ServoConfig) -> int | None:
        joints = self.config.arms[arm].joints
        for k, s in enumerate(joints):
            if s.id == servo.id and s.joint == servo.joint:
                return k
        return None  # the gripper

    def _abort_connect(self) -> None:
        """Connect failed half-way: torque off wherever it may be on, close everything."""
        try:
            self._on_buses(self._stop_bus)
        except BaseException as exc:
            log.error("dynamixel: torque off after a failed connect: %s", exc)
        self._close_all()

    # -- cycle -----------------------------------------------------------------------------

    def read_positions(self) -> dict[str, FloatArray]:
        """Measured joint angles per arm [rad], one (fast) sync read per bus, all at once."""
        self._require()
        now = time.monotonic()
        if now - self._last_health > 2.0 * self.health_period_s:
            self.health()
        if self.config.role == "leader":
            # A leader is read, never written: its first read after connect arms the Bus
            # Watchdog, so a torque-on joint (the trigger) goes limp when the host stops.
            for w in self._workers.values():
                if not w.watchdog_armed:
                    arm_watchdog(w)
        self._store_positions(read_ticks(self._workers))
        self.cycles += 1
        span = self._cycle_span
        if span:
            span[1] = now
            span[2] += 1
        else:
            span += [now, now, 1]
        return {k: np.array(v) for k, v in self._q.items()}

    def _store_positions(self, ticks: Mapping[str, Mapping[int, int]]) -> None:
        # Plain floats and the compiled conversions: this runs between a cycle's replies and
        # its goal write, where every microsecond is bus time lost (ServoConfig.ticks_to_rad's
        # arithmetic, in the same order).
        q = {name: [0.0] * n for name, n in self._n.items()}
        for bus_name, values in ticks.items():
            decode = self._decode[bus_name]
            for i, t in values.items():
                arm, k, (center, direction, per_rad, _, _) = decode[i]
                rad = direction * (t - center) / per_rad
                if k is None:
                    w, slot = self._grip_slots[arm]
                    self._gripper_q[arm] = rad
                    current = w.last_read.get(i, {}).get("present_current")
                    self._gripper_force[arm] = (
                        None if current is None else force_from_current(slot.servo, current))
                else:
                    q[arm][k] = rad
        self._q = q

    def write_grippers(self, commands: Mapping[str, GripCommand]) -> None:
        """Set the gripper goals and, where the grip-force target changed, Goal Current.

        The goals go out with the next goal write; Goal Current is written now (see the module
        docstring).
        """
        self._require()
        if self.config.role == "leader":
            raise BackendError(f"dynamixel: {self.config.source} is a leader arm's config: its "
                               "arms are read, never commanded")
        if self._stopped or not self._torque_on:
            raise TorqueDisabledError("dynamixel: gripper goal written after a safe stop")
        currents: dict[str, dict[int, int]] = {}
        gripping: dict[str, bool] = {}
        for arm, cmd in commands.items():
            if arm not in self._grip_slots:
                raise BackendError(f"dynamixel: no gripper for arm {arm!r}")
            w, slot = self._grip_slots[arm]
            s = slot.servo
            if not np.isfinite(cmd.position_rad):
                raise BackendError(f"dynamixel: bad gripper goal for {arm}: {cmd.position_rad}")
            w.gripper_goal[s.id] = s.goal_ticks(cmd.position_rad)
            if not measures_force(s):
                if cmd.force_n is not None and arm not in self._force_warned:
                    self._force_warned.add(arm)
                    log.warning("dynamixel: %s/%s cannot take a grip-force target (needs "
                                "current-based position mode and jaw_lever_m in %s); "
                                "position only", arm, s.joint, self.config.source)
                continue
            default = s.goal_current if s.goal_current is not None else s.current_limit
            want = default if cmd.force_n is None else goal_current(s, cmd.force_n)
            self._grip_target[arm] = cmd.force_n is not None
            gripping[w.bus.name] = gripping.get(w.bus.name, False) or cmd.force_n is not None
            if want is not None and w.gripper_current.get(s.id, default) != want:
                currents.setdefault(w.bus.name, {})[s.id] = want
        # Sync writes have no replies: handed to each bus's port, not waited for.
        gather({name: functools.partial(write_goal_currents, self._workers[name], values)
                for name, values in currents.items()})
        for bus_name in gripping:
            w = self._workers[bus_name]
            w.read_grip_force(any(self._grip_target.get(sl.arm, False) for sl in w.slots
                                  if sl.chain_index is None))

    def read_grippers(self) -> dict[str, GripState]:
        """Measured gripper angles [rad] and grip forces [N] from the last cycle's read.

        A force is None where it is not measured.
        """
        self._require()
        return {arm: GripState(q, self._gripper_force.get(arm))
                for arm, q in self._gripper_q.items() if arm in self.arms}

    def write_targets(self, targets: Mapping[str, FloatArray]) -> None:
        """Goal positions per arm [rad]: one sync write per bus (the gripper's hold included)."""
        self._require()
        if self.config.role == "leader":
            raise BackendError(f"dynamixel: {self.config.source} is a leader arm's config: its "
                               "arms are read, never commanded")
        if self._stopped or not self._torque_on:
            raise TorqueDisabledError("dynamixel: goal written after a safe stop")
        goals: dict[str, dict[int, int]] = {name: dict(w.gripper_goal)
                                            for name, w in self._workers.items()}
        encode = self._encode
        for arm_name, t in targets.items():
            if arm_name not in encode:
                raise BackendError(f"dynamixel: no arm {arm_name!r}")
            # Plain floats: numpy's per-call costs exceed the arithmetic on a handful of joints.
            v = t.tolist() if isinstance(t, np.ndarray) and t.ndim == 1 else np.asarray(
                t, dtype=np.float64).tolist()
            # The sum of finite floats is finite (short of 1e308 rad, no joint angle either).
            if len(v) != self._n[arm_name] or not math.isfinite(sum(v)):
                raise BackendError(f"dynamixel: bad target for {arm_name}: {v}")
            bus_name, servos = encode[arm_name]
            bus_goals = goals[bus_name]
            # ServoConfig.goal_ticks, inlined with the compiled conversions (same arithmetic).
            for (sid, (center, direction, per_rad, lo, hi)), rad in zip(servos, v):
                tick = round(center + direction * rad * per_rad)
                bus_goals[sid] = lo if tick < lo else hi if tick > hi else tick
        # A sync write has no replies: each bus's packet is handed to its port and not waited
        # for, so the buses' wire time overlaps; all are built before the first is written.
        write_all_goals(self._workers, goals)

    # -- health ----------------------------------------------------------------------------

    def health(self) -> dict[str, Any]:
        """Poll every servo's health (one sync read per bus) and raise on a hardware error.

        Returns:
            ``{arm: {joint: {"hardware_error": bits, "temperature_c", "input_voltage_v",
            "current_ma" or "load_percent", "watchdog_expired"}}}``.

        Raises:
            HardwareFaultError: a servo reports a hardware error (it has switched its torque
                off) or its Bus Watchdog expired (the host paused too long).
        """
        self._require()
        self._last_health = time.monotonic()
        polled = read_all(self._workers, {name: w.plans()[1] for name, w in self._workers.items()})
        out: dict[str, Any] = {a: {} for a in self.arms}
        faults: list[str] = []
        for bus_name, values in polled.items():
            w = self._workers[bus_name]
            for i, regs in values.items():
                slot = w.by_id[i]
                s = slot.servo
                entry = health_entry(s, bus_name, regs)
                out[slot.arm][s.joint] = entry
                faults += health_faults(
                    s, f"bus {bus_name} ID {i} ({slot.arm}/{s.joint}, {s.model})", entry)
        self._health = out
        if faults:
            raise HardwareFaultError("; ".join(faults))
        return out

    # -- stop ------------------------------------------------------------------------------

    def safe_stop(self) -> None:
        """Torque off on every servo (or hold, per arm's ``safe_stop``), each attempted.

        Raises:
            SafeStopError: after every servo was attempted, naming those not confirmed safe.
        """
        with self._lock:
            if not self._workers:
                return
            self._stopped = True
            self._torque_on = False
            try:
                stopped = self._on_buses(self._stop_bus)
            finally:
                log.info("dynamixel: safe stop done")
            unconfirmed = [u for failed, _ in stopped.values() for u in failed]
            if unconfirmed:
                raise SafeStopError("; ".join(f"bus {b}: safe stop incomplete: {'; '.join(e)}"
                                              for b, (f, e) in stopped.items() if f),
                                    unconfirmed)

    def _stop_bus(self, w: BusWorker) -> tuple[list[str], list[str]]:
        return stop_bus(w, {a: self.config.arms[a].safe_stop for a in self.arms})

    def disconnect(self) -> None:
        """Safe-stop if that has not happened, then close every port. Safe to call twice."""
        if self._workers and not self._stopped:
            try:
                self.safe_stop()
            except Exception as exc:  # the ports are closed whatever happened
                log.error("dynamixel: safe stop at disconnect: %s", exc)
        with self._lock:
            self._close_all()
            self._connected = False

    def _close_all(self) -> None:
        if self._workers:
            self._final_stats = self.bus_stats()
        workers, self._workers = self._workers, {}
        for w in workers.values():
            try:
                w.submit(lambda w: w.bus.close()).result()
            except BaseException as exc:
                log.warning("dynamixel: closing bus %s: %s", w.bus.name, exc)
            w.shutdown()
        if self._sdk_latency_before is not None:  # the SDK's setting is process-wide
            self.sdk.set_latency_timer(self._sdk_latency_before)
            self._sdk_latency_before = None
        if self._rt is not None:
            self._rt.release()
            self._rt = None

    # -- report ----------------------------------------------------------------------------

    @property
    def gripper_positions(self) -> dict[str, float]:
        """Last measured gripper angle per arm [rad]."""
        return dict(self._gripper_q)

    def bus_stats(self) -> dict[str, dict[str, Any]]:
        """Per bus: port, baud, read mode, latency timer and the read/retry/failure counts.

        ``usb_latency_timer_ms`` is the adapter's timer read from sysfs (None where it cannot
        be read), ``measured_latency_ms`` the adapter latency the connect probe's fastest ping
        implies, ``sdk_latency_timer_ms`` what the packet timeouts assume and
        ``latency_source`` where that came from.
        """
        out: dict[str, dict[str, Any]] = {}
        for name, w in self._workers.items():
            out[name] = {
                "port": w.bus.port_name,
                "baud": w.bus.baud,
                "servo_ids": list(w.ids),
                "fast_sync_read": w.fast,
                "usb_latency_timer_ms": w.latency_ms,
                "ping_reply_ms": None if w.reply_ms is None else round(w.reply_ms, 2),
                "measured_latency_ms": (None if w.measured_latency_ms is None
                                        else round(w.measured_latency_ms, 2)),
                "sdk_latency_timer_ms": self.sdk.get_latency_timer(),
                "latency_source": w.latency_source,
                **w.bus.stats.as_dict(),
            }
        return out

    @property
    def achieved_cycle_hz(self) -> float | None:
        """Read cycles per second between the first and last ``read_positions`` (None before two).

        Counted over this connection only.
        """
        span = self._cycle_span
        if not span or span[2] < 2 or span[1] <= span[0]:
            return None
        return (span[2] - 1) / (span[1] - span[0])

    def hints(self, stats: Mapping[str, Mapping[str, Any]] | None = None) -> list[str]:
        """What would make the buses faster, one line per slow bus.

        A bus is slow when its adapter latency (read from sysfs, else measured) is at least
        :data:`~hs_robot.dynamixel.latency.HINT_LATENCY_MS`.
        """
        out = []
        hz = self.achieved_cycle_hz
        for name, st in (self.bus_stats() if stats is None else stats).items():
            usb, measured = st["usb_latency_timer_ms"], st["measured_latency_ms"]
            lat, source = (usb, "sysfs") if usb is not None else (measured, "measured")
            if lat is not None and lat >= HINT_LATENCY_MS:
                out.append(latency_hint(name, st["port"], float(lat), source, hz))
        return out

    def report(self) -> dict[str, Any]:
        """Extras for the run report.

        Returns:
            ``{"dynamixel": {"buses", "health", "cycles", "achieved_cycle_hz", "hints"}}``, and
            ``"scheduling"`` (:meth:`hs_robot.realtime.Scheduling.as_report`) where
            ``rt_priority`` asked for SCHED_FIFO.
        """
        stats = self.bus_stats() if self._workers else self._final_stats
        hz = self.achieved_cycle_hz
        out = {"config": self.config.source, "cycles": self.cycles,
               "achieved_cycle_hz": None if hz is None else round(hz, 1),
               "buses": stats, "health": self._health, "hints": self.hints(stats)}
        if self._scheduling is not None:
            out["scheduling"] = self._scheduling.as_report()
        return {"dynamixel": out}

    def check_rate(self, rate_hz: float) -> None:
        """Refuse a rate whose frames are further apart than half the shortest Bus Watchdog.

        The servos would otherwise stop on their own between frames.

        Raises:
            ConfigError: field ``rate_hz``, for a rate below 2000 / (shortest watchdog [ms]).
        """
        ms = min((s.bus_watchdog_ms for b in self.config.buses
                  for a, s in self.config.servos_on_bus(b) if a in self.arms and s.bus_watchdog),
                 default=0)
        if ms and rate_hz < 2000.0 / ms:
            raise ConfigError(self.config.source, "rate_hz",
                              f"{rate_hz:g} Hz leaves {1000.0 / rate_hz:.0f} ms between goals, "
                              f"more than half the servos' Bus Watchdog ({ms} ms, in "
                              f"{self.config.source}), which stops them when a goal is late; "
                              f"use at least {2000.0 / ms:g} Hz")


__all__ = [
    "DEFAULT_HEALTH_PERIOD_S",
    "PTY_LATENCY_MS",
    "UNKNOWN_LATENCY_MS",
    "WATCHDOG_EXPIRED",
    "DynamixelBackend",
    "DynamixelOptions",
    "hardware_error_text",
]
