"""A person shakes hands with the robot, end to end: the run, its report and recording.

The operator source, both arms, the frame runner, the report (with its ``synchrony`` and
``grip`` sections) and the recording.

Everything that can be checked is checked before anything opens: the scene and the partner's
settings, the operator's spec and its teleoperation settings (a pattern, an address, a key file,
a leader config), the output paths, and whether the handshake can be planned at all. The
operator source opens before the arms connect (a leader that does not answer, an address that
cannot be bound, leave no arm with torque on). Once the loop runs, the report and the recording
are written whatever happens, as for every run.
"""

from __future__ import annotations

import itertools
import logging
import math
import platform
import time
from collections.abc import Mapping
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot import signals
from hs_robot.config import check_float
from hs_robot.controllers import make_controller
from hs_robot.errors import ConfigError
from hs_robot.hal import Hal, SafeStopResult, make_backend
from hs_robot.handshake.character import Character
from hs_robot.handshake.grip import add_grip_and_backend_figures
from hs_robot.handshake.metrics import quantiles, shake_errors_mm, side_view_angles_deg
from hs_robot.handshake.model import plan_handshake
from hs_robot.handshake.person.interaction import HilSource, PersonHandshake
from hs_robot.handshake.person.operator import (
    OperatorArm,
    OperatorSpec,
    parse_operator,
    synthetic_source,
)
from hs_robot.handshake.person.partner import PartnerConfig, no_load_speeds
from hs_robot.handshake.person.prediction import PredictingSource, PredictionConfig
from hs_robot.handshake.person.synchrony import synchrony
from hs_robot.handshake.phases import Phase
from hs_robot.handshake.run import SIDES, HandshakeSettings, check_outputs
from hs_robot.loop import FrameRunner, RunnerConfig, RunResult
from hs_robot.outputs import OutputResults, json_safe, write_json
from hs_robot.recording import Recorder, save_recording
from hs_robot.teleop.command import OperatorSource
from hs_robot.teleop.engage import EngageConfig
from hs_robot.teleop.run import TeleopSettings, make_follower, open_operator
from hs_robot.teleop.source import STATES, LoopClock, TeleopSource, wall_clock
from hs_robot.teleop.watchdog import WatchdogConfig

log = logging.getLogger(__name__)
SCHEMA = "hs_robot.handshake-person/1"
SOURCE = "handshake"


@dataclass(frozen=True)
class PersonSettings:
    """A handshake between a person (an operator) and a responsive partner.

    Attributes:
        scene: the two characters, their controllers, the backend and the loop (as for a
            procedural handshake; ``refuse`` makes the partner refuse: its openness 0;
            ``shake_hz`` is the partner's preferred frequency unless ``partner`` sets one).
        operator_side: which character is the operator, ``left`` or ``right``.
        operator: ``operator:leader``, ``operator:pose`` or ``operator:synthetic[...]``.
        listen, key_file: the pose stream (``operator:pose``).
        leader_config, leader_ports_file, leader_arm: the leader arm (``operator:leader``).
        engage, watchdog, align, motion_scale: the teleoperation contract (bumpless engage,
            stale input, Cartesian scale).
        partner: how the partner reads, reacts, shakes and ends.
        prediction: the person's shake predicted over the input latency on the operator's
            side (:mod:`hs_robot.handshake.person.prediction`; hand-pose operators only).
        duration_s: end after this much loop time [s], in (0, 3600]; None: when the handshake
            is over.
    """

    scene: HandshakeSettings = field(default_factory=lambda: HandshakeSettings(rate_hz=100.0))
    operator_side: str = "left"
    operator: str = "operator:synthetic"
    listen: str | None = None
    key_file: str | None = None
    leader_config: str | None = None
    leader_ports_file: str | None = None
    leader_arm: str | None = None
    engage: EngageConfig = field(default_factory=EngageConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    align: bool = False
    motion_scale: float = 1.0
    partner: PartnerConfig = field(default_factory=PartnerConfig)
    prediction: PredictionConfig = field(default_factory=PredictionConfig)
    duration_s: float | None = None

    def __post_init__(self) -> None:
        if self.operator_side not in SIDES:
            raise ConfigError(SOURCE, "operator_side", f"must be left or right, got "
                              f"{self.operator_side!r}")
        self.spec()
        check_float(self.motion_scale, SOURCE, "motion_scale", lo=0.05, hi=20.0)
        self.teleop_settings()
        if self.duration_s is not None:
            check_float(self.duration_s, SOURCE, "duration_s", lo=0.0, hi=3600.0, lo_open=True)

    def spec(self) -> OperatorSpec:
        """The operator's spec (checks it)."""
        return parse_operator(self.operator, f"--{self.operator_side}")

    @property
    def partner_side(self) -> str:
        """The partner's side, the other one."""
        return SIDES[1 - SIDES.index(self.operator_side)]

    def teleop_settings(self) -> TeleopSettings:
        """The operator arm's teleoperation settings (checks them)."""
        from hs_robot.teleop.run import DEFAULT_LISTEN

        sc = self.scene
        i = SIDES.index(self.operator_side)
        return TeleopSettings(
            source=self.spec().teleop_source, backend=sc.backend, arm=self.operator_side,
            controller=sc.controllers[i], align=self.align, rate_hz=sc.rate_hz,
            realtime=sc.realtime, listen=self.listen or DEFAULT_LISTEN, key_file=self.key_file,
            leader_config=self.leader_config, leader_ports_file=self.leader_ports_file,
            leader_arm=self.leader_arm, engage=self.engage, watchdog=self.watchdog,
            scale=self.motion_scale, backend_options=sc.backend_options)

    def characters(self) -> tuple[Character, Character]:
        """(left, right), the partner refusing when ``scene.refuse``."""
        left, right = self.scene.characters()
        if not self.scene.refuse:
            return left, right
        chars = {"left": left, "right": right}
        p = chars[self.partner_side]
        chars[self.partner_side] = Character(p.name, p.arm, {**p.traits, "openness": 0.0})
        return chars["left"], chars["right"]

    def loop_config(self) -> RunnerConfig:
        """The frame loop (the source ends the run)."""
        return RunnerConfig(rate_hz=self.scene.rate_hz, realtime=self.scene.realtime,
                            max_duration=None)


@dataclass
class PersonRun:
    """The outcome of :func:`run_person_handshake`.

    Attributes:
        report: the report (``hs_robot.handshake-person/1``).
        recording: the recording's arrays.
        result: how the frame loop ended.
        source: the command source (operator, interaction, partner).
        outputs: what was written and what failed.
        safe_stop: the last safe stop and what it could not confirm.
    """

    report: dict[str, Any]
    recording: dict[str, npt.NDArray[Any]]
    result: RunResult
    source: HilSource
    outputs: OutputResults = field(default_factory=OutputResults)
    safe_stop: SafeStopResult | None = None

    @property
    def outcome(self) -> str:
        """How the handshake ended (the report's ``outcome``)."""
        return str(self.report["outcome"])


def open_person(settings: PersonSettings, person: Character, reach_to: Any) -> OperatorSource:
    """The operator source the settings name, opened.

    Args:
        settings: the run's settings (the operator's spec and teleoperation settings).
        person: the operator's character.
        reach_to: (3,) where a synthetic person reaches from the arm's rest [m, world] (its grip
            anchor at the planned contact).

    Returns:
        The open source (a synthetic person in-process; a leader or a pose listener).
    """
    spec = settings.spec()
    if spec.kind == "synthetic":
        arm = person.arm
        rest = np.array(arm.fk(arm.home).hand, dtype=np.float64)
        c, s = math.cos(arm.yaw), math.sin(arm.yaw)
        d = np.asarray(reach_to, dtype=np.float64) - rest
        local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])  # base frame
        return synthetic_source(spec, local)
    return open_operator(settings.teleop_settings(), person.arm)


def neutral_reach(left: Character, right: Character, person: str) -> Any:
    """Where a synthetic person reaches [m, world], shape (3,).

    Its grip anchor at the contact planned as between two equally dominant characters (the
    middle), whatever the characters' dominance, so a partner's dominance never changes what
    the person does.
    """
    neutral = [Character(c.name, c.arm, {**c.traits, "dominance": 0.5}) for c in (left, right)]
    return plan_handshake(neutral[0], neutral[1]).targets[person].position


def run_person_handshake(
    settings: PersonSettings,
    *,
    report_path: str | Path | None = None,
    record_path: str | Path | None = None,
    plot_path: str | Path | None = None,
    operator: OperatorSource | None = None,
) -> PersonRun:
    """Run a handshake between a person and the partner; write the outputs (also after a fault).

    Args:
        settings: what to run.
        report_path: where to write the report (JSON), or None.
        record_path: where to write the recording (``.npz``), or None.
        plot_path: where to write the plot (PNG), or None.
        operator: an operator source to use instead of the one the settings name (its kind must
            be the follower's; it is closed at the end).

    Returns:
        The report, the recording, how the loop ended, the source and what was written.

    Raises:
        ConfigError: bad settings or output paths (before anything moves).
        InteractionError: no common point of contact (before anything moves).
        BackendError: an operator source or an arm that cannot connect (before anything
            moves).
    """
    check_outputs(report_path, record_path, plot_path)
    sc = settings.scene
    left, right = settings.characters()
    chars = {"left": left, "right": right}
    person, partner = chars[settings.operator_side], chars[settings.partner_side]
    plan = plan_handshake(left, right)  # InteractionError before anything opens
    arms = {left.name: left.arm, right.name: right.arm}
    tsettings = settings.teleop_settings()
    follower = make_follower(tsettings, person.arm)
    pi = SIDES.index(settings.partner_side)
    controller = make_controller(sc.controllers[pi], partner.arm, **dict(sc.controller_params[pi]))
    cfg = settings.loop_config()
    backend = make_backend(sc.backend, arms, **dict(sc.backend_options))
    realtime = sc.realtime or backend.realtime
    clock = wall_clock if realtime else LoopClock(time.time())
    pcfg = settings.partner
    cap = None if pcfg.speed_fraction is None else pcfg.speed_fraction * no_load_speeds(
        partner.arm)
    recorder = Recorder(arms)
    outputs = OutputResults()
    hal = Hal(backend, cfg.dt)
    with ExitStack() as stack:
        op = operator if operator is not None else open_person(
            settings, person, neutral_reach(left, right, person.name))
        stack.enter_context(op)
        op = predicting(op, follower, settings.prediction, person.arm.scale)
        teleop = TeleopSource(op, follower, person.name, tsettings.teleop_config(), clock=clock)
        op_arm = OperatorArm(teleop, person.arm, cfg.dt, pcfg.lag, grip_n=person.grip_n)
        handshake = PersonHandshake(person, partner, plan, cfg.dt, pcfg)
        source = HilSource(op_arm, handshake, controller, arms, speed_cap=cap,
                           duration_s=settings.duration_s)
        with signals.deferred():
            with hal:
                result = FrameRunner(hal, cfg, recorder).run(source)
                extras = hal.report()  # {} where the backend cannot report
            source_stats = op.stats()
            recording = recorder.arrays()
            report = build_report(settings, (left, right), source, result, hal, recording,
                                  extras, source_stats, cap)
            outputs.write("report_path", report_path, lambda p: write_json(p, report))
            outputs.write("record_path", record_path, lambda p: save_recording(p, recording))
            if plot_path is not None:
                from hs_robot.handshake.plots import plot_run

                outputs.write("plot_path", plot_path, lambda p: plot_run(recording, report, p))
    outputs.merge(hal.write_outputs())
    return PersonRun(report, recording, result, source, outputs, hal.safe_stop_result)


def predicting(source: OperatorSource, follower: Any, config: PredictionConfig,
               arm_scale: float) -> OperatorSource:
    """``source`` wrapped in the prediction when it is on and the follower maps hand poses.

    The mapping's rotation and scale say which operator direction is the world's vertical.
    """
    from hs_robot.teleop.follower import CartesianFollower

    if not config.enabled or not isinstance(follower, CartesianFollower):
        return source
    mapping = follower.mapping
    up = mapping.rotation.T @ np.array([0.0, 0.0, 1.0])  # the yaw leaves the vertical alone
    return PredictingSource(source, up, mapping.scale, config, arm_scale)


def prediction_report(settings: PersonSettings, source: HilSource,
                      rec: Mapping[str, npt.NDArray[Any]]) -> dict[str, Any]:
    """The report's ``operator.prediction``: on or off, and what it did (SI)."""
    pred = source.operator.predictor
    cfg = settings.prediction
    out: dict[str, Any] = {"enabled": cfg.enabled, "active": pred is not None,
                           "why_inactive": None, "max_offset_fraction": cfg.max_offset_fraction,
                           "max_offset_m": cfg.max_offset_m,
                           "max_horizon_s": cfg.max_horizon_s, "max_rate": cfg.max_rate}
    if pred is None:
        out["why_inactive"] = "off" if not cfg.enabled else "joint commands (a leader arm)"
        return out
    w = np.asarray(rec.get("hil/predict_weight", np.zeros(0)), dtype=np.float64)
    hz = np.asarray(rec.get("hil/predict_horizon_s", np.zeros(0)), dtype=np.float64)
    dt = 1.0 / settings.scene.rate_hz
    full = w >= 0.99
    out.update(pred.summary())
    out["weight_max"] = float(w.max()) if w.size else 0.0
    out["full_weight_s"] = float(full.sum() * dt)
    out["horizon_s_median"] = float(np.median(hz[full])) if full.any() else None
    return out


def _neutral_time(history: list[tuple[str, float]]) -> float | None:
    """When the partner was back in neutral after retreating [s]."""
    for (a, _), (b, t) in itertools.pairwise(history):
        if a == Phase.R2.value and b == Phase.N2.value:
            return t
    return None


def partner_speeds(rec: Mapping[str, npt.NDArray[Any]], partner: str, arm: Any,
                   cap: npt.NDArray[np.float64] | None, fraction: float | None
                   ) -> dict[str, Any]:
    """An arm's measured joint speeds against each servo's no-load speed.

    The partner's (with its cap), or the operator's (no cap).
    """
    q = np.asarray(rec[f"{partner}/q_meas"], dtype=np.float64)
    t = np.asarray(rec["t"], dtype=np.float64)
    no_load = no_load_speeds(arm)
    joints: dict[str, Any] = {}
    peak = np.zeros(arm.n)
    if len(t) > 1:
        v = np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None]
        peak = v.max(axis=0)
    for j, name in enumerate(arm.joint_names):
        joints[name] = {
            "peak_rad_s": float(peak[j]),
            "no_load_rad_s": float(no_load[j]),
            "fraction_of_no_load": float(peak[j] / no_load[j]),
        }
    worst = max((d["fraction_of_no_load"] for d in joints.values()), default=0.0)
    return {"joints": joints, "max_fraction_of_no_load": worst,
            "target_fraction": 0.5, "within_target": worst <= 0.5 + 1e-9,
            "cap_fraction": fraction,
            "cap_rad_s": None if cap is None else [float(c) for c in cap]}


def build_report(settings: PersonSettings, characters: tuple[Character, Character],
                 source: HilSource, result: RunResult, hal: Hal,
                 rec: Mapping[str, npt.NDArray[Any]], extras: Mapping[str, Any],
                 source_stats: Mapping[str, Any], cap: npt.NDArray[np.float64] | None
                 ) -> dict[str, Any]:
    """The report (schema ``hs_robot.handshake-person/1``); every key in every run."""
    sc = settings.scene
    hs = source.handshake
    op = source.operator
    teleop = op.teleop
    person, partner = hs.names
    left, right = characters
    outcome = hs.outcome
    if outcome == "pending":
        outcome = "no_invitation" if hs.t_invite is None and result.fault is None else "aborted"
    if result.fault is not None and outcome != "operator_lost":
        outcome = "aborted"
    history = hs.phase_history()
    t_neutral = _neutral_time(history[partner])
    summary = hs.summary()
    psum = summary["partner"]
    sync = synchrony(rec, person, partner, t_invite=hs.t_invite, t_neutral=t_neutral,
                     scale=hs.partner.scale, reference=settings.partner.sync_to)
    angles = side_view_angles_deg(rec, left.name, right.name)
    measured_shake = angles.pop("shake_distance_measured_mm", None)
    dt = 1.0 / sc.rate_hz
    counts = {s: 0 for s in (*STATES, "lost")}
    for s in np.asarray(rec.get("hil/operator_state", np.array([], dtype=str))).tolist():
        counts[str(s)] = counts.get(str(s), 0) + 1
    tr = teleop.trace
    contact = psum["contact_at_touch_m"] or psum["planned_contact_m"]
    report: dict[str, Any] = {
        "schema": SCHEMA,
        "outcome": outcome,
        "fault": result.fault,
        "backend": sc.backend,
        "controllers": list(sc.controllers),
        "characters": [
            {"name": ch.name, "role": "operator" if ch.name == person else "partner",
             "dominance": ch.dominance, "scale": ch.scale,
             "openness": float(ch.traits.get("openness", 1.0)),
             "base_position_m": ch.arm.base_position.tolist(), "yaw_rad": ch.arm.yaw,
             "reach_m": ch.arm.reach}
            for ch in characters
        ],
        "phases": {name: [{"state": s, "t_start_s": round(t, 6)} for s, t in h]
                   for name, h in history.items()},
        "contact_point_m": [float(v) for v in contact],
        "planned_contact_m": psum["planned_contact_m"],
        "contact_weight": hs.partner.pull,
        "synchrony": sync,
        "operator": {
            "side": person,
            "source": settings.operator,
            "source_stats": dict(source_stats),
            "state_s": {s: n * dt for s, n in counts.items()},
            "engage_events": teleop.engage_events,
            "held_frames": source.held_frames,
            "stale_events": teleop.watchdog.report(),
            "dropped_packets": teleop.dropped(),
            "hand_error_mm": _stats_mm(tr.hand_error_m),
            "latency_ms": {"input_to_command": _latency(tr.latency_s)},
            "follower_lag_ms": op.lag.lag_s * 1e3,
            "prediction": prediction_report(settings, source, rec),
            "speeds": partner_speeds(rec, person, op.arm, None, None),
            "lost": None if op.error is None else {"t_s": op.t_lost, "cause": str(op.error)},
        },
        "partner": {
            **{k: v for k, v in psum.items() if k not in ("planned_contact_m",)},
            "approach_peak_speed_mps": summary["approach_peak_speed_mps"],
            "t_invite_s": hs.t_invite,
            "t_neutral_s": t_neutral,
            "capped_frames": source.capped_frames,
            "speeds": partner_speeds(rec, partner, hs.partner.character.arm, cap,
                                     settings.partner.speed_fraction),
        },
        "angles_deg": angles,
        "shake_distance_measured_mm": measured_shake,
        "shake_errors_mm": shake_errors_mm(rec, left.name, right.name),
        "controller_step_us": {n: quantiles(rec[f"{n}/step_us"]) for n in (left.name,
                                                                             right.name)},
        "frame_us": quantiles(rec["frame_us"]),
        "limit_violations": hal.stats.limit_violations,
        "speed_clamps": hal.stats.speed_clamps,
        "frames": result.frames,
        "homing_frames": result.homing_frames,
        "rate_hz": sc.rate_hz,
        "realtime": sc.realtime or hal.realtime,
        "missed_deadlines": result.missed_deadlines,
        "sim_time_s": result.sim_time_s,
        "wall_time_s": result.wall_time_s,
        "safe_stop": None if hal.safe_stop_result is None else hal.safe_stop_result.as_dict(),
        "python": platform.python_version(),
    }
    add_grip_and_backend_figures(report, rec, (left.name, right.name), extras)
    out: dict[str, Any] = json_safe(report)
    return out



def _stats_mm(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"mean": None, "p95": None, "max": None}
    a = np.asarray(values, dtype=np.float64) * 1e3
    return {"mean": float(a.mean()), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def _latency(values: list[float]) -> dict[str, Any]:
    from hs_robot.teleop.latency import latency_summary_ms

    return latency_summary_ms(values)



__all__ = ["SCHEMA", "PersonRun", "PersonSettings", "build_report", "partner_speeds",
           "run_person_handshake"]
