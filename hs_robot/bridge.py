"""The bridge loop: read both arms, step the interaction and the controllers, write both.

It runs at a fixed rate (default 60 Hz, up to 1 kHz), in simulated time as fast as possible or on
the wall clock (``realtime``, forced for hardware backends), counting missed deadlines. On any
fault, Ctrl-C or SIGTERM the backend is brought to its safe state, and whatever was recorded is
kept for the caller to write.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from hs_robot.config import check_float
from hs_robot.controllers import Controller
from hs_robot.errors import HsRobotError
from hs_robot.hal import Backend, Hal
from hs_robot.interaction import FloatArray, Interaction
from hs_robot.recording import Recorder

log = logging.getLogger(__name__)
_SETTLE_FRAMES = 5  # frames at rest that end homing short of the tolerance
_REST_STEP = 1e-3  # [rad] per frame: below this an arm counts as at rest


class Terminated(Exception):  # noqa: N818 - a signal, not an error
    """Raised from a SIGTERM handler so the loop unwinds through the safe stop."""


@dataclass(frozen=True)
class BridgeConfig:
    """Loop settings.

    Attributes:
        rate_hz: control rate [Hz], 1..1000.
        realtime: pace frames on the wall clock.
        max_duration: give up (fault) after this much interaction time [s].
        homing_tolerance: joint error [rad] under which an arm counts as at its start pose.
        homing_timeout: longest time to reach the start pose [s].
        health_period: how often to poll the backend's health [s].
    """

    rate_hz: float = 60.0
    realtime: bool = False
    max_duration: float = 60.0
    homing_tolerance: float = 0.01
    homing_timeout: float = 15.0
    health_period: float = 0.5

    def __post_init__(self) -> None:
        check_float(self.rate_hz, "bridge", "rate_hz", lo=1.0, hi=1000.0)
        check_float(self.max_duration, "bridge", "max_duration", lo=0.0, hi=3600.0, lo_open=True)
        check_float(self.homing_tolerance, "bridge", "homing_tolerance", lo=0.0, hi=1.0,
                    lo_open=True)
        check_float(self.homing_timeout, "bridge", "homing_timeout", lo=0.0, hi=600.0)
        check_float(self.health_period, "bridge", "health_period", lo=0.0, hi=60.0, lo_open=True)

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


@dataclass
class BridgeResult:
    """How a run ended.

    Attributes:
        completed: the interaction finished.
        fault: what stopped the run early (None if it completed).
        frames: interaction frames run.
        homing_frames: frames spent moving to the start pose first.
        missed_deadlines: realtime frames that overran their period.
        sim_time_s: interaction time [s].
        wall_time_s: wall-clock time of the loop [s].
    """

    completed: bool
    fault: str | None
    frames: int
    homing_frames: int
    missed_deadlines: int
    sim_time_s: float
    wall_time_s: float


class Bridge:
    """Drives one interaction on a HAL with one controller per arm."""

    def __init__(
        self,
        hal: Hal,
        interaction: Interaction,
        controllers: Mapping[str, Controller],
        config: BridgeConfig | None = None,
        recorder: Recorder | None = None,
    ) -> None:
        missing = set(interaction.names) - set(controllers)
        if missing:
            raise ValueError(f"no controller for {sorted(missing)}")
        self.hal = hal
        self.interaction = interaction
        self.controllers = dict(controllers)
        self.config = config or BridgeConfig()
        self.recorder = recorder if recorder is not None else Recorder(hal.arms)
        self.realtime = self.config.realtime or hal.backend.realtime

    def run(self) -> BridgeResult:
        """Home, run the interaction to its end, and safe-stop on any fault."""
        cfg = self.config
        dt = cfg.dt
        fault: str | None = None
        frames = homing = missed = 0
        wall0 = time.perf_counter()
        try:
            homing, missed = self._home()
            frames, m = self._loop()
            missed += m
        except (Exception, KeyboardInterrupt) as exc:  # any fault, Ctrl-C, SIGTERM, a bug
            fault = stop_safely(self.hal.backend, exc)
        return BridgeResult(
            completed=fault is None and self.interaction.done,
            fault=fault,
            frames=frames,
            homing_frames=homing,
            missed_deadlines=missed,
            sim_time_s=frames * dt,
            wall_time_s=time.perf_counter() - wall0,
        )

    # --- internals ------------------------------------------------------------------------------
    def _home(self) -> tuple[int, int]:
        """Move every arm to its home pose first (see :func:`move_to`)."""
        cfg = self.config
        return move_to(self.hal, {name: arm.home for name, arm in self.hal.arms.items()},
                       cfg.dt, self.realtime, cfg.homing_tolerance, cfg.homing_timeout)

    def _loop(self) -> tuple[int, int]:
        cfg = self.config
        dt = cfg.dt
        hal = self.hal
        backend = hal.backend
        inter = self.interaction
        ctls = self.controllers
        rec = self.recorder
        pacer = Pacer(dt, self.realtime)
        max_frames = math.ceil(cfg.max_duration / dt)
        next_health = 0.0
        perf = time.perf_counter_ns
        k = 0
        while not inter.done:
            if k >= max_frames:
                raise HsRobotError(f"interaction did not finish within {cfg.max_duration:g} s")
            t = k * dt
            f0 = perf()
            q = hal.read()
            targets = inter.update(t, q)
            cmd: dict[str, FloatArray] = {}
            step_us: dict[str, float] = {}
            for name, ctl in ctls.items():
                s0 = perf()
                cmd[name] = ctl.solve(q[name], targets[name], dt).q
                step_us[name] = (perf() - s0) / 1000.0
            sent = hal.send(cmd)
            backend.advance(dt)
            frame_us = (perf() - f0) / 1000.0
            backend.on_frame(t, inter.tags)
            rec.add(t, q, sent, {n: tg.position for n, tg in targets.items()},
                    inter.phase_labels(), step_us, frame_us)
            if t >= next_health:
                backend.health()
                next_health = t + cfg.health_period
            k += 1
            pacer.wait()
        return k, pacer.missed


class Pacer:
    """Wall-clock pacing for realtime runs (counting missed deadlines); a no-op in simulated
    time."""

    def __init__(self, dt: float, realtime: bool) -> None:
        self.dt = dt
        self.realtime = realtime
        self.missed = 0
        self._next = time.perf_counter() + dt

    def wait(self) -> None:
        if not self.realtime:
            return
        now = time.perf_counter()
        if now > self._next:
            self.missed += 1
            self._next = now + self.dt  # re-anchor: do not try to catch up with a burst
            return
        time.sleep(self._next - now)
        self._next += self.dt


def fault_text(exc: BaseException) -> str:
    """How a run-ending exception is named in reports."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (Ctrl-C)"
    if isinstance(exc, Terminated):
        return "terminated (SIGTERM)"
    if isinstance(exc, HsRobotError):
        return f"{type(exc).__name__}: {exc}"
    log.error("unexpected error in the loop", exc_info=exc)  # a bug: keep its traceback
    return f"unexpected {type(exc).__name__}: {exc}"


def stop_safely(backend: Backend, exc: BaseException) -> str:
    """Bring ``backend``'s arms to their safe state after ``exc`` ended a loop; the fault text
    (with a failed safe stop appended, which is reported, never raised over the fault)."""
    fault = fault_text(exc)
    log.error("run stopped: %s; bringing the arms to their safe state", fault)
    try:
        backend.safe_stop()
    except Exception as stop_exc:
        log.error("safe stop failed: %s", stop_exc)
        fault += f"; safe stop failed: {stop_exc}"
    return fault


def move_to(hal: Hal, pose: Mapping[str, FloatArray], dt: float, realtime: bool,
            tolerance: float, timeout: float) -> tuple[int, int]:
    """Move every arm to ``pose`` in joint space through the safe path (speed-limited).

    Ends once ``pose`` has been commanded and each arm is within ``tolerance`` [rad] of it or has
    come to rest (a loaded real servo settles a little off its goal).

    Returns:
        (frames used, missed deadlines).

    Raises:
        HsRobotError: not there after ``timeout`` seconds.
    """
    backend = hal.backend
    pacer = Pacer(dt, realtime)
    q = hal.read()
    frames = still = 0
    while True:
        off = max(float(np.max(np.abs(q[n] - pose[n]))) for n in q)
        if off <= tolerance or still >= _SETTLE_FRAMES:
            return frames, pacer.missed
        if frames * dt > timeout:
            raise HsRobotError(f"arms did not reach their start pose within {timeout:g} s "
                               f"(still {off:.3f} rad = {math.degrees(off):.2f} deg off)")
        sent = hal.send(pose)
        backend.advance(dt)
        frames += 1
        pacer.wait()
        q_prev, q = q, hal.read()
        commanded = all(np.array_equal(sent[n], pose[n]) for n in sent)
        moved = max(float(np.max(np.abs(q[n] - q_prev[n]))) for n in q)
        still = still + 1 if commanded and moved < _REST_STEP else 0
