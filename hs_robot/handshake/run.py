"""One handshake, end to end: characters, controllers, backend, frame loop, report, recording.

Everything that can be checked is checked before a backend is even built: settings (the backend's
options included, and whether the planned handshake fits the run's time limit), the output paths
and formats, controller names, and whether a common reachable point of contact exists; the
backend checks the control rate before it connects. Once the loop runs, the arms are brought to
their safe state and then report, recording and plot are written whatever happens (faults,
Ctrl-C, SIGTERM included; each on its own, so one that fails costs none of the others), and only
then the backend's own outputs (a video), which a Ctrl-C may cut short without costing the rest.
"""

from __future__ import annotations

import functools
import logging
import math
import platform
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot import signals
from hs_robot.arm import ArmDescription
from hs_robot.config import check_float
from hs_robot.controllers import controller_class, make_controller
from hs_robot.errors import ConfigError
from hs_robot.hal import Hal, SafeStopResult, make_backend, make_options
from hs_robot.handshake.character import Character, facing_pair
from hs_robot.handshake.grip import DEFAULT_GRIP_N, GRIP_N_RANGE, add_grip_and_backend_figures
from hs_robot.handshake.handshake import HandshakeInteraction, HandshakeTiming
from hs_robot.handshake.metrics import quantiles, shake_errors_mm, side_view_angles_deg
from hs_robot.handshake.model import HandshakeParams
from hs_robot.loop import FrameRunner, InteractionSource, RunnerConfig, RunResult
from hs_robot.outputs import (
    JSON_SUFFIXES,
    NPZ_SUFFIXES,
    OutputResults,
    check_output_path,
    json_safe,
    plot_suffixes,
    write_json,
)
from hs_robot.recording import Recorder, save_recording

log = logging.getLogger(__name__)
SCHEMA = "hs_robot.handshake/1"
SIDES = ("left", "right")
SOURCE = "handshake"
#: The run's own outputs (argument of :func:`run_handshake`) -> what they are called.
OUTPUTS = {"report_path": "report", "record_path": "recording", "plot_path": "plot"}


@dataclass(frozen=True)
class HandshakeSettings:
    """Everything one handshake run needs. Pairs are (left, right); left initiates.

    Each value is checked where it is owned: the shakes by :class:`HandshakeTiming`, the rate by
    :class:`~hs_robot.loop.RunnerConfig`, the backend's options by its options type; errors name
    the field (e.g. ``dominance.left``, ``rate_hz``) in a ConfigError; an unknown controller or
    backend is an UnknownNameError listing the valid names.

    Attributes:
        backend: registry name of the backend.
        controllers: controller names.
        dominance: each character's dominance, in [0, 1].
        scale: each arm's scale, in (0, 10].
        grip_n: how hard each character's hand squeezes [N], in
            :data:`~hs_robot.handshake.grip.GRIP_N_RANGE`.
        separation: distance between the two bases [m], in (0, 100] (default scene: facing on
            the x axis).
        mountings: explicit ((x, y, z) [m], yaw [rad]) per character, overriding separation.
        refuse: the right character refuses the invitation.
        shakes, shake_hz: number and frequency [Hz] of shakes.
        rate_hz: control rate [Hz].
        realtime: pace the loop on the wall clock.
        backend_options: the backend's options as plain values (see
            :func:`hs_robot.hal.make_backend`).
        controller_params: per character, passed to ``make_controller``.
        arm: the arm description both characters use (the embedded default when None).
    """

    backend: str = "mock"
    controllers: tuple[str, str] = ("jt", "jt")
    dominance: tuple[float, float] = (0.5, 0.5)
    scale: tuple[float, float] = (1.0, 1.0)
    grip_n: tuple[float, float] = (DEFAULT_GRIP_N, DEFAULT_GRIP_N)
    separation: float = 0.40
    mountings: tuple[tuple[tuple[float, float, float], float], ...] | None = None
    refuse: bool = False
    shakes: int = 3
    shake_hz: float = 2.0
    rate_hz: float = 60.0
    realtime: bool = False
    backend_options: Mapping[str, Any] = field(default_factory=dict)
    controller_params: tuple[Mapping[str, Any], Mapping[str, Any]] = ({}, {})
    arm: ArmDescription | None = None

    def __post_init__(self) -> None:
        for name in ("controllers", "dominance", "scale", "grip_n"):
            if len(getattr(self, name)) != 2:
                raise ConfigError(SOURCE, name, "takes 2 values (left, right)")
        if self.mountings is not None and len(self.mountings) != 2:
            raise ConfigError(SOURCE, "mountings", "takes 2 (position, yaw) pairs")
        for ctl in self.controllers:
            controller_class(ctl)  # UnknownNameError naming the valid ones
        for side, d in zip(SIDES, self.dominance):
            check_float(float(d), SOURCE, f"dominance.{side}", lo=0.0, hi=1.0)
        for side, s in zip(SIDES, self.scale):
            check_float(float(s), SOURCE, f"scale.{side}", lo=0.0, hi=10.0, lo_open=True)
        for side, g in zip(SIDES, self.grip_n):
            check_float(float(g), SOURCE, f"grip_n.{side}", lo=GRIP_N_RANGE[0],
                        hi=GRIP_N_RANGE[1])
        check_float(self.separation, SOURCE, "separation", lo=0.0, hi=100.0, lo_open=True)
        timing = self.timing()
        limit = self.loop_config().max_duration
        if not self.refuse and limit is not None:
            _check_fits(timing, limit)
        make_options(self.backend, **dict(self.backend_options))  # also: an unknown backend

    def characters(self) -> tuple[Character, Character]:
        """The (left, right) characters these settings describe."""
        arm = self.arm or _default_description()
        if self.mountings is None:
            left, right = facing_pair(self.separation, scales=self.scale,
                                      dominance=self.dominance, description=arm)
        else:
            (pl, yl), (pr, yr) = self.mountings
            left = Character.build("left", pl, yl, scale=self.scale[0],
                                   dominance=self.dominance[0], description=arm)
            right = Character.build("right", pr, yr, scale=self.scale[1],
                                    dominance=self.dominance[1], description=arm)
        gl, gr = self.grip_n
        return (Character(left.name, left.arm, {**left.traits, "grip_n": gl}),
                Character(right.name, right.arm, {**right.traits, "grip_n": gr}))

    def timing(self) -> HandshakeTiming:
        """The phase timing (checks ``shakes`` and ``shake_hz``)."""
        return HandshakeTiming(shakes=self.shakes, shake_hz=self.shake_hz)

    def loop_config(self) -> RunnerConfig:
        """The frame loop's settings (checks ``rate_hz``)."""
        return RunnerConfig(rate_hz=self.rate_hz, realtime=self.realtime)


@functools.cache
def _default_description() -> ArmDescription:
    """The embedded default arm, read once per process (frozen, so it can be shared).

    Reading and validating its TOML costs more than a millisecond: two characters per run
    would otherwise read it twice per handshake.
    """
    return ArmDescription.default()


def planned_duration(timing: HandshakeTiming) -> float:
    """How long an accepted handshake lasts as planned [s].

    The sum of start delay, invitation, approach, grasp, grip, shake, grip and retreat; an
    approach that arrives late adds up to its arrival timeout.
    """
    return (timing.start_delay + max(timing.dummy, timing.response_delay) + timing.approach
            + timing.grasp + timing.grip_before + timing.shakes / timing.shake_hz
            + timing.grip_after + timing.retreat)


def _check_fits(timing: HandshakeTiming, limit: float) -> None:
    """Refuse a handshake planned longer than the run may last (it would abort at the limit)."""
    planned = planned_duration(timing)
    if planned <= limit:
        return
    rest = planned - timing.shakes / timing.shake_hz
    most = math.floor((limit - rest) * timing.shake_hz)
    fit = (f"at {timing.shake_hz:g} Hz at most {most} shakes fit" if most >= 1
           else f"no shake fits at {timing.shake_hz:g} Hz")
    need = timing.shakes / (limit - rest)
    if need <= 10.0:
        fit += f", or {timing.shakes} shakes from {math.ceil(need * 100) / 100:g} Hz (shake_hz)"
    raise ConfigError(SOURCE, "shakes",
                      f"{timing.shakes} shakes at {timing.shake_hz:g} Hz plan a {planned:.1f} s "
                      f"handshake, longer than the {limit:g} s a run may last; {fit}")


@dataclass
class HandshakeRun:
    """The outcome of :func:`run_handshake`.

    Attributes:
        report: the report (also written to ``report_path``).
        recording: the recording's arrays (also written to ``record_path``).
        result: how the frame loop ended.
        interaction: the handshake itself.
        outputs: what was written and what failed, by argument name (``report_path``,
            ``record_path``, ``plot_path``) or backend option (``video``).
        safe_stop: the last safe stop (after a fault, or before the backend was released) and
            what it could not confirm.
    """

    report: dict[str, Any]
    recording: dict[str, npt.NDArray[Any]]
    result: RunResult
    interaction: HandshakeInteraction
    outputs: OutputResults = field(default_factory=OutputResults)
    safe_stop: SafeStopResult | None = None

    @property
    def outcome(self) -> str:
        """The handshake's outcome, as in the report."""
        return str(self.report["outcome"])


def check_outputs(report_path: str | Path | None = None, record_path: str | Path | None = None,
                  plot_path: str | Path | None = None) -> None:
    """Refuse output paths that could not be written, or formats not supported, before a run.

    Raises:
        ConfigError: naming the argument (``report_path``, ``record_path`` or ``plot_path``).
    """
    if report_path is not None:
        check_output_path(report_path, SOURCE, "report_path", JSON_SUFFIXES)
    if record_path is not None:
        check_output_path(record_path, SOURCE, "record_path", NPZ_SUFFIXES)
    if plot_path is not None:
        check_output_path(plot_path, SOURCE, "plot_path", plot_suffixes())


def run_handshake(
    settings: HandshakeSettings,
    *,
    report_path: str | Path | None = None,
    record_path: str | Path | None = None,
    plot_path: str | Path | None = None,
    params: HandshakeParams | None = None,
    on_built: Callable[[HandshakeInteraction], None] | None = None,
) -> HandshakeRun:
    """Run one handshake and write the requested outputs (also after a fault).

    Outputs that cannot be written after the run (a full disk) are reported in
    ``HandshakeRun.outputs.failed``, never raised.

    Raises (before anything moves): ConfigError for an output path that cannot be written or a
    control rate the backend cannot run at (``rate_hz``), InteractionError when no common contact
    exists, BackendError when the backend cannot connect.
    """
    check_outputs(report_path, record_path, plot_path)
    left, right = settings.characters()
    arms = {left.name: left.arm, right.name: right.arm}
    controllers = {
        ch.name: make_controller(name, ch.arm, **dict(cp))
        for ch, name, cp in zip((left, right), settings.controllers, settings.controller_params)
    }
    interaction = HandshakeInteraction(left, right, settings.timing(), params,
                                       refuse=settings.refuse)
    plan = interaction.feasibility()  # fails here, before any backend exists
    if on_built is not None:
        on_built(interaction)
    cfg = settings.loop_config()
    hal = Hal(make_backend(settings.backend, arms, **dict(settings.backend_options)), cfg.dt)
    recorder = Recorder(arms)
    outputs = OutputResults()
    # From here a Ctrl-C or SIGTERM stops the run between frames, waits for the safe stop and
    # for report, recording and plot (connecting stays interruptible: see Hal.connect).
    with signals.deferred():
        with hal:  # a failed connect safe-stops and raises; the arms are safe after the block
            result = FrameRunner(hal, cfg, recorder).run(
                InteractionSource(interaction, controllers))
            extras = hal.report()  # {} where the backend cannot report
        recording = recorder.arrays()
        report = build_report(settings, (left, right), interaction, result, hal, recording,
                              extras, plan_contact=plan.contact)
        outputs.write("report_path", report_path, lambda p: write_json(p, report))
        outputs.write("record_path", record_path, lambda p: save_recording(p, recording))
        if plot_path is not None:
            from hs_robot.handshake.plots import plot_run

            outputs.write("plot_path", plot_path, lambda p: plot_run(recording, report, p))
    outputs.merge(hal.write_outputs())  # last: a Ctrl-C here costs only these
    return HandshakeRun(report, recording, result, interaction, outputs, hal.safe_stop_result)


def build_report(
    settings: HandshakeSettings,
    characters: tuple[Character, Character],
    interaction: HandshakeInteraction,
    result: RunResult,
    hal: Hal,
    rec: Mapping[str, npt.NDArray[Any]],
    extras: Mapping[str, Any],
    *,
    plan_contact: npt.NDArray[np.float64],
) -> dict[str, Any]:
    """The run report (schema ``hs_robot.handshake/1``); every key is present in every run."""
    left, right = characters
    summary = interaction.summary()
    outcome = "aborted" if result.fault is not None else summary["outcome"]
    if outcome == "pending":
        outcome = "aborted"
    contact = summary["contact_point_m"] or plan_contact.tolist()
    elbow = summary["elbow_distance_m"]
    if elbow is None and interaction.plan is not None:
        elbow = interaction.plan.elbow_distance
    shake = summary["shake_distance_m"]
    side = side_view_angles_deg(rec, left.name, right.name)
    angles = {k: side[k] for k in ("EF", "SF", "SE")}
    report: dict[str, Any] = {
        "schema": SCHEMA,
        "outcome": outcome,
        "fault": result.fault,
        "backend": settings.backend,
        "controllers": list(settings.controllers),
        "characters": [
            {
                "name": ch.name,
                "dominance": ch.dominance,
                "scale": ch.scale,
                "base_position_m": ch.arm.base_position.tolist(),
                "yaw_rad": ch.arm.yaw,
                "reach_m": ch.arm.reach,
                "grip_n": ch.grip_n,
            }
            for ch in characters
        ],
        "phases": {
            name: [{"state": s, "t_start_s": round(t, 6)} for s, t in hist]
            for name, hist in interaction.phase_history().items()
        },
        "contact_point_m": [float(v) for v in contact],
        "contact_weight": None if interaction.plan is None else interaction.plan.weight,
        "contact_height_shift_mm": (None if interaction.plan is None
                                    else interaction.plan.height_shift * 1e3),
        # Design (the plan) beside measured (the recording, the paper's way: lowest and highest
        # grip, the elbow line at the lowest point).
        "elbow_distance_mm": None if elbow is None else elbow * 1e3,
        "elbow_distance_measured_mm": side["elbow_distance_measured_mm"],
        "shake_distance_mm": None if shake is None else shake * 1e3,
        "shake_distance_measured_mm": side["shake_distance_measured_mm"],
        "shake_ratio": side["shake_ratio"],
        "design_shake_ratio": summary["design_shake_ratio"],
        "angles_deg": angles,
        "design_angles_deg": summary["design_angles_deg"],
        "shake_errors_mm": shake_errors_mm(rec, left.name, right.name),
        "controller_step_us": {n: quantiles(rec[f"{n}/step_us"]) for n in (left.name, right.name)},
        "frame_us": quantiles(rec["frame_us"]),
        "limit_violations": hal.stats.limit_violations,
        "speed_clamps": hal.stats.speed_clamps,
        "frames": result.frames,
        "homing_frames": result.homing_frames,
        "rate_hz": settings.rate_hz,
        "realtime": settings.realtime or hal.realtime,
        "missed_deadlines": result.missed_deadlines,
        "sim_time_s": result.sim_time_s,
        "wall_time_s": result.wall_time_s,
        "planned_duration_s": (None if settings.refuse
                               else planned_duration(interaction.timing)),
        "safe_stop": (None if hal.safe_stop_result is None
                      else hal.safe_stop_result.as_dict()),
        "timing_s": {k: v for k, v in vars(interaction.timing).items()
                     if isinstance(v, float)},
        "shakes": settings.shakes,
        "shake_hz": settings.shake_hz,
        "python": platform.python_version(),
    }
    add_grip_and_backend_figures(report, rec, (left.name, right.name), extras)
    out: dict[str, Any] = json_safe(report)
    return out


