"""The MuJoCo twin backend: both arms in one generated scene, driven by servo-like actuators.

Targets written through the HAL become the position actuators' set points; ``advance(dt)`` steps
the physics for one control period in equal steps no longer than the configured timestep;
``read_positions`` returns the simulated joint angles, so controllers see the servos' lag.

Grippers: a gripper command sets the jaw's position servo and, like a current-based position
servo's Goal Current, its force limit: the grip-force target times the jaw's lever
(:func:`~hs_robot.sim.scene.jaw_lever`), at most the servo's stall torque (without a target:
the stall torque). Closed
past the partner's hand, the jaw stops on it and presses with that limit. ``read_grippers``
returns the jaw angle and the force its pad presses the partner's hand with, from MuJoCo's
contact forces. Per frame :class:`~hs_robot.sim.contacts.ContactMeter` gathers the grip
(forces, contact, slip) and the closest approach between the arms; ``report()`` returns the
figures for the run report.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.config import check_float
from hs_robot.errors import (
    BackendError,
    ConfigError,
    HardwareFaultError,
    NotConnectedError,
    SafetyError,
    TorqueDisabledError,
)
from hs_robot.hal.base import Backend, FloatArray
from hs_robot.hal.gripper import GripCommand, GripState
from hs_robot.hal.options import BackendOptions
from hs_robot.outputs import VIDEO_SUFFIXES, OutputResults, check_output_path, failure_text
from hs_robot.sim.actuators import GRIPPER, TwinConfig, load_twin_config
from hs_robot.sim.contacts import ContactMeter
from hs_robot.sim.render import (
    DEFAULT_FPS,
    DEFAULT_SIZE,
    framing,
    write_video,
)
from hs_robot.sim.scene import build_scene, jaw_lever

log = logging.getLogger(__name__)

SOURCE = "backend mujoco"


@dataclass(frozen=True)
class MujocoOptions(BackendOptions):
    """The twin's options.

    Attributes:
        initial: arm name -> (n,) start angles [rad] (default: each arm's home pose).
        video: path of a ``.mp4`` or ``.gif`` to render after the run (``write_outputs``).
        video_fps: frames per second of the video, 1..240.
        video_size: (width, height) of the video [px].
        view: open the live viewer when a display exists.
        actuators: path of an actuator file (default ``sim/actuators.toml``).
        progress: show a progress bar while rendering.
    """

    initial: Mapping[str, npt.ArrayLike] | None = None
    video: str | Path | None = None
    video_fps: float = DEFAULT_FPS
    video_size: tuple[int, int] = DEFAULT_SIZE
    view: bool = False
    actuators: str | Path | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        if self.initial is not None and not isinstance(self.initial, Mapping):
            raise ConfigError(SOURCE, "initial", f"must map arm names to start angles [rad], "
                              f"got {self.initial!r}")
        if self.video is not None:  # writable and a video format, before anything runs
            check_output_path(self.video, SOURCE, "video", VIDEO_SUFFIXES)
        if isinstance(self.video_fps, bool) or not isinstance(self.video_fps, (int, float)):
            raise ConfigError(SOURCE, "video_fps", f"must be a number in [1, 240], got "
                              f"{self.video_fps!r}")
        check_float(float(self.video_fps), SOURCE, "video_fps", lo=1.0, hi=240.0)
        size = tuple(self.video_size)
        if len(size) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0
                                     for v in size):
            raise ConfigError(SOURCE, "video_size", f"must be (width, height) in px, got "
                              f"{self.video_size!r}")
        for name in ("view", "progress"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(SOURCE, name, f"must be true or false, got "
                                  f"{getattr(self, name)!r}")


class MujocoBackend(Backend):
    """Both arms simulated in one MuJoCo scene (options: :class:`MujocoOptions`).

    ``safe_stop`` holds: every actuator's set point becomes its joint's present angle, so the
    arms stay where they are (as servos with torque on would), and later writes are refused.
    """

    name = "mujoco"
    realtime = False
    options_type = MujocoOptions

    def __init__(self, arms: Mapping[str, ArmModel], options: MujocoOptions | None = None
                 ) -> None:
        super().__init__(arms, options)
        opts = self.options
        assert isinstance(opts, MujocoOptions)
        self.config: TwinConfig = (load_twin_config(opts.actuators)
                                   if opts.actuators is not None else TwinConfig.default())
        self.model = build_scene(self.arms, self.config)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qadr: dict[str, np.ndarray[Any, np.dtype[np.intp]]] = {}
        self._act: dict[str, np.ndarray[Any, np.dtype[np.intp]]] = {}
        self._gripper: dict[str, tuple[int, int]] = {}
        for name, arm in self.arms.items():
            self._qadr[name] = np.array(
                [m.jnt_qposadr[m.joint(f"{name}/{j}").id] for j in arm.joint_names], dtype=np.intp)
            self._act[name] = np.array(
                [m.actuator(f"{name}/{j}").id for j in arm.joint_names], dtype=np.intp)
            self._gripper[name] = (int(m.jnt_qposadr[m.joint(f"{name}/{GRIPPER}").id]),
                                   int(m.actuator(f"{name}/{GRIPPER}").id))
        self._initial = self._initial_pose(opts.initial or {})
        self.contacts = ContactMeter(m, self.arms)
        gripper_servo = self.config.servo_for(GRIPPER)
        self._grip_stall = gripper_servo.stall_torque
        self._jaw_lever = {name: jaw_lever(arm) for name, arm in self.arms.items()}
        self._grip_target: dict[str, float | None] = {name: None for name in self.arms}
        self._setup_sag()
        self._video: dict[str, Any] | None = None
        if opts.video:
            self._video = {"path": Path(opts.video), "fps": float(opts.video_fps),
                           "size": (int(opts.video_size[0]), int(opts.video_size[1]))}
        self._view_requested = opts.view
        self._progress = opts.progress
        self.connected = False
        self.holding = False
        self._viewer: Any = None
        self._reset_stats()

    # --- setup helpers ----------------------------------------------------------------------
    def _initial_pose(self, initial: Mapping[str, Any]) -> dict[str, FloatArray]:
        out: dict[str, FloatArray] = {}
        for name, arm in self.arms.items():
            q = np.array(initial.get(name, arm.home), dtype=np.float64).reshape(-1)
            if q.shape != (arm.n,) or not np.isfinite(q).all():
                raise ConfigError(SOURCE, f"initial.{name}",
                                  f"must be {arm.n} finite angles [rad], got {q.tolist()}")
            if not arm.within_limits(q):
                raise ConfigError(SOURCE, f"initial.{name}",
                                  f"outside the joint limits: {q.tolist()}")
            out[name] = q
        unknown = set(initial) - set(self.arms)
        if unknown:
            raise ConfigError(SOURCE, "initial", f"unknown arms {sorted(unknown)}")
        return out

    def _setup_sag(self) -> None:
        """Prepare what measuring the gravity sag needs.

        That is each joint's DOF and its servo's position gain, and a scratch state in which
        gravity alone is evaluated.
        """
        m = self.model
        self._sag_dof = {name: np.array([m.jnt_dofadr[m.joint(f"{name}/{j}").id]
                                         for j in arm.joint_names], dtype=np.intp)
                         for name, arm in self.arms.items()}
        self._sag_kp = {name: np.array([m.actuator_gainprm[a, 0] for a in self._act[name]])
                        for name in self.arms}
        self._gravity_data = mujoco.MjData(m)
        self._gravity_force = np.zeros(m.nv)

    def _measure_sag(self) -> None:
        """Measure, per arm joint, the angle its position servo gives way under gravity.

        At the present pose: gravity torque / position gain (0 where gravity is compensated).
        """
        if self.config.gravcomp:
            return
        m, g = self.model, self._gravity_data
        g.qpos[:] = self.data.qpos
        g.qvel[:] = 0.0
        mujoco.mj_kinematics(m, g)
        mujoco.mj_comPos(m, g)
        mujoco.mj_rne(m, g, 0, self._gravity_force)  # qvel = 0: gravity alone
        for name, dof in self._sag_dof.items():
            sag = np.abs(self._gravity_force[dof]) / self._sag_kp[name]
            self._sag_sum[name] += sag
            np.maximum(self._sag_max[name], sag, out=self._sag_max[name])
        self._sag_frames += 1

    def _sag_report(self) -> dict[str, Any]:
        """``sag_deg`` of the report: per arm and joint, mean and max over the run [deg]."""
        n = self._sag_frames
        out: dict[str, Any] = {}
        for name, arm in self.arms.items():
            out[name] = {
                j: {"mean": math.degrees(float(self._sag_sum[name][i]) / n) if n else 0.0,
                    "max": math.degrees(float(self._sag_max[name][i])) if n else 0.0}
                for i, j in enumerate(arm.joint_names)}
        return out

    def _reset_stats(self) -> None:
        self._sim_time = 0.0
        self._physics_wall = 0.0
        self._busy = 0.0  # wall time spent inside this backend's methods [s]
        self._advances = 0
        self._wall_start: float | None = None
        self._wall_last: float | None = None
        self.contacts.reset()
        self._substeps = 0
        self._states: list[FloatArray] = []
        self._next_video_t = 0.0
        self._rendered = False
        self._sag_frames = 0
        self._sag_sum = {name: np.zeros(arm.n) for name, arm in self.arms.items()}
        self._sag_max = {name: np.zeros(arm.n) for name, arm in self.arms.items()}

    # --- Backend ------------------------------------------------------------------------------
    def connect(self) -> None:
        """Reset the physics to the initial pose with every actuator holding it."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for name, q in self._initial.items():
            d.qpos[self._qadr[name]] = q
            d.ctrl[self._act[name]] = q
            qa, act = self._gripper[name]
            g = self.arms[name].description.gripper
            hold = min(max(self.config.gripper_hold, g.lower), g.upper)
            d.qpos[qa] = hold
            d.ctrl[act] = hold
            self._set_grip_force(name, None)
        mujoco.mj_forward(m, d)
        self._reset_stats()
        self.connected = True
        self.holding = False
        if self._video is not None:
            self._record_state()
        if self._view_requested and self._viewer is None:
            from hs_robot.sim.viewer import open_viewer

            self._viewer = open_viewer(m, d, framing(self.arms))
        self._wall_start = time.perf_counter()

    def read_positions(self) -> dict[str, FloatArray]:
        """The simulated joint angles [rad] (``qpos``)."""
        self._require_connected()
        t0 = time.perf_counter()
        q = self.data.qpos
        out = {name: q[adr].copy() for name, adr in self._qadr.items()}
        self._busy += time.perf_counter() - t0
        return out

    def write_targets(self, targets: Mapping[str, FloatArray]) -> None:
        """Set the position actuators' goals; a bad or out-of-limit goal is a SafetyError."""
        self._require_connected()
        if self.holding:
            raise TorqueDisabledError("mujoco: safe-stopped (holding); no further goals accepted")
        t0 = time.perf_counter()
        for name, t in targets.items():
            arm = self.arms[name]
            v = np.asarray(t, dtype=np.float64).reshape(-1)
            if v.shape != (arm.n,) or not np.isfinite(v).all():
                raise SafetyError(f"mujoco: bad goal for {name}: {v.tolist()}")
            if np.any(v < arm.limits[:, 0] - 1e-9) or np.any(v > arm.limits[:, 1] + 1e-9):
                raise SafetyError(f"mujoco: goal for {name} outside joint limits: {v.tolist()}")
            self.data.ctrl[self._act[name]] = v
        self._busy += time.perf_counter() - t0

    def write_grippers(self, commands: Mapping[str, GripCommand]) -> None:
        """Jaw set points and force limits (see the module docstring)."""
        self._require_connected()
        if self.holding:
            raise TorqueDisabledError("mujoco: safe-stopped (holding); no further goals accepted")
        for name, g in commands.items():
            spec = self.arms[name].description.gripper
            v = g.position_rad
            if not (math.isfinite(v) and spec.lower - 1e-9 <= v <= spec.upper + 1e-9):
                raise SafetyError(f"mujoco: gripper goal for {name} outside [{spec.lower:g}, "
                                  f"{spec.upper:g}]: {v}")
            self.data.ctrl[self._gripper[name][1]] = v
            self._set_grip_force(name, g.force_n)

    def _set_grip_force(self, name: str, force_n: float | None) -> None:
        """The jaw servo's torque limit for a grip-force target (None: the stall torque)."""
        self._grip_target[name] = force_n
        limit = self._grip_stall
        if force_n is not None:
            limit = min(limit, force_n * self._jaw_lever[name])
        self.model.actuator_forcerange[self._gripper[name][1]] = (-limit, limit)

    def read_grippers(self) -> dict[str, GripState]:
        """Jaw angles [rad] and the force each pad presses the partner's hand with [N]."""
        self._require_connected()
        jaw = self.contacts.forces(self.data).jaw
        q = self.data.qpos
        return {name: GripState(float(q[qa]), jaw[name])
                for name, (qa, _) in self._gripper.items()}

    def advance(self, dt: float) -> None:
        """Integrate ``dt`` seconds in ceil(dt / timestep) equal steps."""
        self._require_connected()
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"advance: dt must be > 0 s, got {dt}")
        m, d = self.model, self.data
        n = max(1, math.ceil(dt / self.config.timestep - 1e-9))
        m.opt.timestep = dt / n
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=n)
        t1 = time.perf_counter()
        self._physics_wall += t1 - t0
        self._substeps = n
        self._advances += 1
        self._sim_time += dt
        if not np.isfinite(d.qpos).all():
            raise HardwareFaultError("mujoco: the simulation diverged (non-finite joint state)")
        self._measure_sag()
        if self._video is not None:
            self._record_state()
        t2 = time.perf_counter()
        self._busy += t2 - t0
        if self._viewer is not None:
            self._viewer.sync(self._sim_time)
        self._wall_last = time.perf_counter()

    def on_frame(self, t: float, tags: frozenset[str]) -> None:
        """Gather the per-frame grip and clearance figures (after ``advance``)."""
        if not self.connected:
            return
        t0 = time.perf_counter()
        self.contacts.frame(self.data, tags, self._grip_target)
        self._busy += time.perf_counter() - t0

    def report(self) -> dict[str, Any]:
        """Grip, clearance and speed figures for the run report.

        ``grip`` (:meth:`~hs_robot.sim.contacts.ContactMeter.report`): over the frames tagged
        :data:`~hs_robot.hal.SHAKE_TAG`, the jaws' grip force [N] (median, p10, p90; both hands
        per frame, and per arm with its commanded target), the share of frames in which the
        hands touch (real contacts with a normal force), the palms' force on each other, the
        slip [mm] and the palm gap [mm] (negative: pressed in).
        ``sag_deg``: per arm and joint, how far its position servo gives way under gravity
        (gravity torque at the present pose / the servo's position gain), mean and max over the
        run's control periods; all 0 when the twin compensates gravity (``gravcomp``).
        ``min_link_distance_mm``: closest approach over the run between the two arms, hands
        (everything beyond the wrist-flex joint) against hands excepted. ``realtime_factor``:
        simulated time per wall-clock second from ``connect`` to the last ``advance``, controllers
        and the frame loop included.
        """
        wall = ((self._wall_last or 0.0) - (self._wall_start or 0.0)) if self._wall_last else 0.0
        c = self.contacts
        return {
            "grip": c.report(),
            "min_link_distance_mm": (c.min_distance * 1e3
                                     if math.isfinite(c.min_distance) else None),
            "sag_deg": self._sag_report(),
            "realtime_factor": self._sim_time / wall if wall > 0 else None,
            "twin": {
                "physics_realtime_factor": (self._sim_time / self._physics_wall
                                            if self._physics_wall > 0 else None),
                "backend_realtime_factor": (self._sim_time / self._busy
                                            if self._busy > 0 else None),
                "backend_us_per_frame": (self._busy / self._advances * 1e6
                                         if self._advances else None),
                "physics_steps_per_frame": self._substeps,
                "timestep_s": self.config.timestep,
                "gravcomp": self.config.gravcomp,
                "arm_contact_frames": c.arm_contact_frames,
                "self_contact_frames": c.self_contact_frames,
                "frames": c.frames,
                "video_requested": str(self._video["path"]) if self._video else None,
            },
        }

    def safe_stop(self) -> None:
        """Hold every joint at its present angle; refuse further goals."""
        if not self.connected:
            return
        d = self.data
        for name, adr in self._qadr.items():
            d.ctrl[self._act[name]] = d.qpos[adr]
            qa, act = self._gripper[name]
            d.ctrl[act] = d.qpos[qa]  # the jaw holds too, with the force limit it had
        self.holding = True

    def disconnect(self) -> None:
        """Close the viewer (the video is rendered by ``write_outputs``). Safe to call twice."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        self.connected = False

    # --- video ----------------------------------------------------------------------------------
    def _record_state(self) -> None:
        assert self._video is not None
        # Sample the state whenever a video frame time has been reached (at most one per frame).
        if self.data.time + 1e-9 >= self._next_video_t:
            self._states.append(self.data.qpos.copy())
            self._next_video_t += 1.0 / self._video["fps"]

    def output_paths(self) -> dict[str, Path]:
        """``{"video": path}`` when a video was asked for."""
        return {} if self._video is None else {"video": self._video["path"]}

    def write_outputs(self) -> OutputResults:
        """Render the video of the recorded states (once), written atomically."""
        results = OutputResults()
        if self._video is None or self._rendered:
            return results
        self._rendered = True
        if not self._states:
            results.failed["video"] = "no states were recorded"
            return results
        try:
            results.written["video"] = self._render()
        except (BackendError, ConfigError, OSError) as exc:
            results.failed["video"] = failure_text(exc)
        return results

    def _render(self) -> Path:
        v = self._video
        assert v is not None
        t0 = time.perf_counter()
        out = write_video(v["path"], self.model, self._states,
                          framing(self.arms, aspect=v["size"][0] / v["size"][1]),
                          fps=v["fps"], size=v["size"], show_progress=self._progress)
        log.info("video: %s (%d frames in %.1f s)", out, len(self._states),
                 time.perf_counter() - t0)
        return out

    def render_video(self) -> Path | None:
        """Render the recorded states now; errors are logged, not raised (the run is over)."""
        if self._video is None or not self._states:
            return None
        try:
            return self._render()
        except (BackendError, ConfigError, OSError) as exc:
            log.error("video not written: %s", exc)
            return None

    @property
    def viewing(self) -> bool:
        """True while the live viewer window is open."""
        return self._viewer is not None and self._viewer.running

    @property
    def recorded_states(self) -> int:
        """Number of states recorded for the video so far."""
        return len(self._states)

    def _require_connected(self) -> None:
        if not self.connected:
            raise NotConnectedError("mujoco: not connected")
