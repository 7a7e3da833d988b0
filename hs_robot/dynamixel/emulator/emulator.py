"""The emulator: every configured servo, one pseudo-terminal and thread per bus.

Example:
    with Emulator() as emu:                  # the default two-arm config
        ports = emu.ports                    # {"left": "/dev/pts/3", "right": "/dev/pts/4"}
        ...                                  # dynamixel-sdk opens those paths like a U2D2
        emu.servo("left", 1).torque_enabled  # inspect (or poke) a servo's state
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType

from hs_robot.arm import ArmDescription
from hs_robot.dynamixel.config import FirmwareConfig, ServoConfig, load_firmware_config
from hs_robot.dynamixel.emulator.bus import BusStats, EmulatedBus
from hs_robot.dynamixel.emulator.contact import JawObstacle
from hs_robot.dynamixel.emulator.faults import Fault, parse_faults
from hs_robot.dynamixel.emulator.motion import HandOnArm, hands_for_arm, starting_ticks
from hs_robot.dynamixel.emulator.servo import EmulatedServo
from hs_robot.errors import ConfigError, UnknownNameError

log = logging.getLogger(__name__)

DEFAULT_LATENCY_MS = 1.0


class Emulator:
    """Emulated Dynamixel buses behind pseudo-terminals.

    Args:
        config: a :class:`FirmwareConfig`, a path to one, or None for the default config.
        faults: a fault SPEC string (see :mod:`hs_robot.dynamixel.emulator.faults`) or parsed
            :class:`Fault` items.
        latency_ms: modelled USB latency timer added before each reply [ms] (FTDI default 16,
            1 after tuning).
        seed: seed for the drop/crc faults (None: not reproducible).
        apply_config: start the servos with the config's EEPROM settings applied (operating
            mode, limits, current limit, return delay), as after ``hs-robot servo apply``.
            False: factory settings except ID and baud rate.
        arm: the arm description whose ``home`` pose the servos start in (default Koch v1.1).
        start_ticks: explicit start positions {(bus, id): ticks}, overriding the home pose.
        buses: emulate only these buses of the config (default: every bus), e.g. one bus per
            process (:class:`~hs_robot.dynamixel.emulator.processes.EmulatorProcesses`).
        motion: a person's hand on every arm (:mod:`hs_robot.dynamixel.emulator.motion`): a
            motion spec (``sine``, ``shake``, ``human-shake[...]``, a ``REC.npz`` ...) that
            back-drives the positioning joints while their torque is off; they power on at the
            motion's start pose.
        jaw_obstacles: arm name (``*``: every arm not named) -> gripper angle [rad] at which
            something sits in that arm's jaw (the partner's hand): closing, the horn stops
            there and presses with Goal Current (:mod:`hs_robot.dynamixel.emulator.contact`).
        spin_wait: spin the last part of each wait for a reply's time instead of sleeping
            through it, so replies leave on time rather than a timer wake-up late (see
            :mod:`hs_robot.dynamixel.emulator.bus`); for one bus per process, where no other
            thread needs the interpreter lock meanwhile.
    """

    def __init__(
        self,
        config: FirmwareConfig | str | Path | None = None,
        faults: str | Sequence[Fault] | None = None,
        latency_ms: float = DEFAULT_LATENCY_MS,
        *,
        seed: int | None = None,
        apply_config: bool = True,
        arm: ArmDescription | None = None,
        start_ticks: Mapping[tuple[str, int], int] | None = None,
        buses: Sequence[str] | None = None,
        motion: str | None = None,
        jaw_obstacles: Mapping[str, float] | None = None,
        spin_wait: bool = False,
    ) -> None:
        if isinstance(config, FirmwareConfig):
            self.config = config
        else:
            self.config = load_firmware_config(config, arm)
        if not 0.0 <= latency_ms <= 1000.0:
            raise ConfigError("emulator", "latency_ms",
                              f"must be in [0, 1000] ms, got {latency_ms}")
        self.latency_ms = latency_ms
        if buses is None:
            self.bus_names = tuple(self.config.buses)
        else:
            unknown = [b for b in buses if b not in self.config.buses]
            if unknown:
                raise UnknownNameError("bus", unknown[0], list(self.config.buses))
            self.bus_names = tuple(b for b in self.config.buses if b in buses)
        if isinstance(faults, str) or faults is None:
            parsed = parse_faults(faults)
        else:
            parsed = tuple(faults)
        self._check_faults(parsed)
        self.faults = parsed
        self.seed = seed
        self._apply_config = apply_config
        self._arm = arm or ArmDescription.default()
        self._start_ticks = dict(start_ticks or {})
        self.motion = motion
        self._hands: dict[str, HandOnArm] = {}
        if motion is not None:
            for arm_name, arm_servos in self.config.arms.items():
                if buses is None or arm_servos.bus in self.bus_names:
                    hand = hands_for_arm(motion, list(arm_servos.joints), self._arm)
                    self._hands[arm_name] = hand
                    for sc, t in zip(arm_servos.joints, starting_ticks(hand)):
                        self._start_ticks.setdefault((arm_servos.bus, sc.id), t)
        self.jaw_obstacles = self._check_obstacles(jaw_obstacles or {})
        self.spin_wait = spin_wait
        self._clock = time.monotonic
        self.t0 = 0.0
        self._buses: dict[str, EmulatedBus] = {}
        self._ports: dict[str, str] = {}
        self._started = False

    def _check_faults(self, faults: Sequence[Fault]) -> None:
        for f in faults:
            if f.bus not in self.config.buses:
                raise ConfigError("emulator faults", f.item or f.bus,
                                  f"no bus {f.bus!r} in {self.config.source}; "
                                  f"valid: {sorted(self.config.buses)}")
            if f.servo_id is not None:
                ids = [s.id for _, s in self.config.servos_on_bus(f.bus)]
                if f.servo_id not in ids:
                    raise ConfigError("emulator faults", f.item or str(f.servo_id),
                                      f"no servo ID {f.servo_id} on bus {f.bus!r}; valid: {ids}")

    def _check_obstacles(self, obstacles: Mapping[str, float]) -> dict[str, float]:
        out: dict[str, float] = {}
        grip = self._arm.gripper
        if "*" in obstacles:
            obstacles = {**{a: obstacles["*"] for a in self.config.arms},
                         **{a: r for a, r in obstacles.items() if a != "*"}}
        for arm, rad in obstacles.items():
            if arm not in self.config.arms:
                raise ConfigError("emulator", f"jaw_obstacles.{arm}",
                                  f"no such arm in {self.config.source}; valid: "
                                  f"{sorted(self.config.arms)}")
            if isinstance(rad, bool) or not isinstance(rad, (int, float)) or not (
                    math.isfinite(rad) and grip.lower <= rad <= grip.upper):
                raise ConfigError("emulator", f"jaw_obstacles.{arm}",
                                  f"must be a gripper angle in [{grip.lower:g}, {grip.upper:g}] "
                                  f"rad, got {rad!r}")
            out[arm] = float(rad)
        return out

    def _obstacle(self, arm: str, servo: ServoConfig) -> JawObstacle | None:
        """The obstacle in ``arm``'s jaw, on its gripper servo's horn (None without one).

        Closing lowers the gripper angle: in ticks, the direction -servo.direction.
        """
        rad = self.jaw_obstacles.get(arm)
        if rad is None:
            return None
        centre = float(servo.rad_to_ticks(0.0))
        return JawObstacle(centre + servo.direction * rad * servo.ticks_per_rad,
                           -servo.direction)

    def _start_position(self, bus: str, servo: ServoConfig) -> int:
        if (bus, servo.id) in self._start_ticks:
            return int(self._start_ticks[(bus, servo.id)])
        arm = self._arm
        if servo.joint in arm.joint_names:
            q = arm.home[arm.joint_names.index(servo.joint)]
        else:
            q = arm.gripper.lower
        return servo.clamp_ticks(servo.rad_to_ticks(q))

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self, t0: float | None = None) -> dict[str, str]:
        """Open the ptys and start serving; returns {bus name: port path}.

        Args:
            t0: the instant fault times count from, on ``time.monotonic`` (default: now); the
                processes of one emulator share the parent's.
        """
        if self._started:
            return dict(self._ports)
        self.t0 = self._clock() if t0 is None else t0
        try:
            for name in self.bus_names:
                bus_cfg = self.config.buses[name]
                lock = threading.RLock()
                servos = []
                for arm_name, sc in self.config.servos_on_bus(name):
                    table = sc.table
                    servo = EmulatedServo(
                        table, sc.id, table.baud_code(bus_cfg.baud), clock=self._clock,
                        lock=lock, start_ticks=self._start_position(name, sc),
                        config=sc if self._apply_config else None,
                        label=f"{name}/{sc.id} ({arm_name} {sc.joint})")
                    hand = self._hands.get(arm_name)
                    joints = self.config.arms[arm_name].joints
                    if hand is not None and sc in joints:
                        servo.hand = hand.hand(joints.index(sc))
                    if sc is self.config.arms[arm_name].gripper:
                        servo.obstacle = self._obstacle(arm_name, sc)
                    servos.append(servo)
                rng = random.Random(f"{self.seed}:{name}") if self.seed is not None else None
                bus = EmulatedBus(
                    name, bus_cfg.baud, servos, lock=lock, clock=self._clock, t0=self.t0,
                    latency_s=self.latency_ms / 1000.0,
                    faults=[f for f in self.faults if f.bus == name], rng=rng,
                    spin_wait=self.spin_wait)
                self._ports[name] = bus.open()
                self._buses[name] = bus
            for bus in self._buses.values():
                bus.start()
        except BaseException:
            self.stop()
            raise
        self._started = True
        log.info("emulator serving %s", ", ".join(f"{b} on {p}" for b, p in self._ports.items()))
        return dict(self._ports)

    def stop(self) -> None:
        """Stop every bus thread and close the ptys (idempotent)."""
        for bus in self._buses.values():
            bus.stop()
        self._buses.clear()
        self._started = False

    def __enter__(self) -> Emulator:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    # -- access ------------------------------------------------------------------------------

    @property
    def ports(self) -> dict[str, str]:
        """{bus name: pty slave path} (empty before :meth:`start`)."""
        return dict(self._ports)

    @property
    def running(self) -> bool:
        """Whether the buses are serving (between :meth:`start` and :meth:`stop`)."""
        return self._started

    def elapsed(self) -> float:
        """Seconds since :meth:`start` (the time base of fault times)."""
        return self._clock() - self.t0

    def bus(self, name: str) -> EmulatedBus:
        """The emulated bus called ``name``.

        Raises:
            UnknownNameError: no bus of that name.
        """
        try:
            return self._buses[name]
        except KeyError:
            raise UnknownNameError("emulated bus", name, list(self._buses)) from None

    def servo(self, bus: str, servo_id: int) -> EmulatedServo:
        """The servo with ID ``servo_id`` on ``bus`` (its present ID, after any renumbering)."""
        b = self.bus(bus)
        b.apply_due_faults()
        with b.lock:
            for s in b.servos:
                if s.id == servo_id:
                    return s
        raise UnknownNameError(f"servo ID on bus {bus}", str(servo_id),
                               [str(s.id) for s in b.servos])

    def servos(self, bus: str | None = None) -> Iterator[tuple[str, EmulatedServo]]:
        """(bus name, servo) for every servo (on one bus if given)."""
        for name, b in self._buses.items():
            if bus is None or name == bus:
                b.apply_due_faults()
                for s in b.servos:
                    yield name, s

    def stats(self) -> dict[str, BusStats]:
        """Per-bus counters."""
        return {n: b.stats for n, b in self._buses.items()}

    def write_ports_file(self, path: str | Path) -> Path:
        """Write {bus name: port} as JSON, atomically (readers never see a partial file)."""
        return write_ports_file(self._ports, path)


def write_ports_file(ports: Mapping[str, str], path: str | Path) -> Path:
    """Write ``ports`` ({bus name: port}) as JSON to ``path``, atomically."""
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=p.name, suffix=".tmp", dir=p.parent or ".")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(dict(ports), fh, indent=2, sort_keys=True)
            fh.write("\n")
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p
