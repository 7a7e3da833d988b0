"""Per-frame recording of a run, saved as numpy ``.npz``.

Keys: ``t`` (F,) [s]; per arm ``<arm>/q_cmd`` (F, n) and ``<arm>/q_meas`` (F, n) [rad],
``<arm>/hand_m``, ``<arm>/elbow_m`` (F, 3) measured positions [m], ``<arm>/target_m`` (F, 3)
hand targets [m], ``<arm>/phase`` (F,) strings, ``<arm>/step_us`` (F,) controller cost [µs];
``frame_us`` (F,) whole-frame cost [µs]; per arm the gripper: ``<arm>/grip_cmd_rad`` and
``<arm>/grip_force_target_n`` (F,) the command sent (after the clamp; the target NaN where none
was set), ``<arm>/grip_rad`` and ``<arm>/grip_force_n`` (F,) as measured (NaN where the backend
does not measure it); ``arms`` and ``joint_names``; per arm the scene it ran in,
``<arm>/base_position_m`` (3,) [m], ``<arm>/yaw_rad`` and ``<arm>/scale`` (scalars), so a replay
can rebuild the same arms (:func:`recording_arms`). Sources may add their own per-frame series
(:meth:`hs_robot.loop.CommandSource.extras`), e.g. a teleoperation run's ``operator/...`` keys.

A frame whose source gives no hand target records NaN, no phase an empty label, no cost NaN; an
extra series records NaN (or an empty string) on frames that did not give it.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmDescription, ArmModel
from hs_robot.config import check_float
from hs_robot.errors import ConfigError
from hs_robot.hal.gripper import GRIP_FORCE_RANGE_N, GripCommand, GripState
from hs_robot.outputs import atomic_write

log = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]
Recording = Mapping[str, npt.NDArray[Any]]
_NO_TARGET = np.full(3, np.nan)
_ZIP_MAGIC = b"PK\x03\x04"  # a zip archive (what .npz is) begins with a local file header
_EMPTY_ZIP_MAGIC = b"PK\x05\x06"  # ... or, with no member, its end record
#: Separation [m] of the default scene, used for recordings that do not say where their arms were.
_DEFAULT_SEPARATION = 0.40


@dataclass
class _ArmTrack:
    q_cmd: list[FloatArray] = field(default_factory=list)
    q_meas: list[FloatArray] = field(default_factory=list)
    target: list[FloatArray] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    step_us: list[float] = field(default_factory=list)
    grip_cmd: list[float] = field(default_factory=list)
    grip_force_target: list[float] = field(default_factory=list)
    grip_meas: list[float] = field(default_factory=list)
    grip_force: list[float] = field(default_factory=list)


class Recorder:
    """Collects frames during a run; FK of the measured poses is done once, at the end."""

    def __init__(self, arms: Mapping[str, ArmModel]) -> None:
        self.arms = dict(arms)
        self.t: list[float] = []
        self.frame_us: list[float] = []
        self._tracks = {name: _ArmTrack() for name in arms}
        self._extras: dict[str, list[Any]] = {}  # key -> per-frame values (None: not given)

    def __len__(self) -> int:
        return len(self.t)

    def add(
        self,
        t: float,
        q_meas: Mapping[str, FloatArray],
        q_cmd: Mapping[str, FloatArray],
        targets: Mapping[str, FloatArray] | None,
        phases: Mapping[str, str] | None,
        step_us: Mapping[str, float] | None,
        frame_us: float,
        extras: Mapping[str, npt.ArrayLike] | None = None,
        *,
        grip_cmd: Mapping[str, GripCommand | None] | None = None,
        grip_meas: Mapping[str, GripState] | None = None,
    ) -> None:
        """Append one frame.

        The frame holds measured and sent joints [rad], hand targets [m], phase labels and
        costs [µs] (each per arm; None where the frame has none), a source's extra series, and
        the gripper commands in force and gripper measurements (per arm; an arm missing: NaN).
        """
        frames = len(self.t)
        if extras:
            for key, value in extras.items():
                col = self._extras.get(key)
                if col is None:
                    col = self._extras[key] = [None] * frames
                col.append(value)
        for col in self._extras.values():
            if len(col) == frames:
                col.append(None)
        self.t.append(t)
        self.frame_us.append(frame_us)
        for name, tr in self._tracks.items():
            tr.q_meas.append(q_meas[name])
            tr.q_cmd.append(q_cmd[name])
            tr.target.append(_NO_TARGET if targets is None else targets[name])
            tr.phase.append("" if phases is None else phases[name])
            tr.step_us.append(math.nan if step_us is None else step_us[name])
            g = None if grip_cmd is None else grip_cmd.get(name)
            tr.grip_cmd.append(math.nan if g is None else g.position_rad)
            tr.grip_force_target.append(math.nan if g is None or g.force_n is None
                                        else g.force_n)
            m = None if grip_meas is None else grip_meas.get(name)
            tr.grip_meas.append(math.nan if m is None else m.position_rad)
            tr.grip_force.append(math.nan if m is None or m.force_n is None else m.force_n)

    def arrays(self) -> dict[str, npt.NDArray[np.generic]]:
        """Every recorded series as arrays (the ``.npz`` layout)."""
        out: dict[str, npt.NDArray[np.generic]] = {
            "t": np.asarray(self.t, dtype=np.float64),
            "frame_us": np.asarray(self.frame_us, dtype=np.float64),
            "arms": np.asarray(list(self._tracks), dtype=str),
        }
        names: Sequence[str] = ()
        for name, tr in self._tracks.items():
            arm = self.arms[name]
            names = arm.joint_names
            n = arm.n
            q_meas = np.asarray(tr.q_meas, dtype=np.float64).reshape(-1, n)
            ei = arm.joint_names.index(arm.description.elbow_joint)
            pose = arm.fk_batch(q_meas)  # every frame at once; equals chain() row by row
            hands = pose.hand
            elbows = pose.joint_positions[:, ei].copy()
            out[f"{name}/q_cmd"] = np.asarray(tr.q_cmd, dtype=np.float64).reshape(-1, n)
            out[f"{name}/q_meas"] = q_meas
            out[f"{name}/hand_m"] = hands
            out[f"{name}/elbow_m"] = elbows
            out[f"{name}/target_m"] = np.asarray(tr.target, dtype=np.float64).reshape(-1, 3)
            out[f"{name}/phase"] = np.asarray(tr.phase, dtype=str)
            out[f"{name}/step_us"] = np.asarray(tr.step_us, dtype=np.float64)
            out[f"{name}/grip_cmd_rad"] = np.asarray(tr.grip_cmd, dtype=np.float64)
            out[f"{name}/grip_force_target_n"] = np.asarray(tr.grip_force_target,
                                                            dtype=np.float64)
            out[f"{name}/grip_rad"] = np.asarray(tr.grip_meas, dtype=np.float64)
            out[f"{name}/grip_force_n"] = np.asarray(tr.grip_force, dtype=np.float64)
            out[f"{name}/base_position_m"] = arm.base_position
            out[f"{name}/yaw_rad"] = np.asarray(arm.yaw, dtype=np.float64)
            out[f"{name}/scale"] = np.asarray(arm.scale, dtype=np.float64)
        out["joint_names"] = np.asarray(list(names), dtype=str)
        for key, col in self._extras.items():
            if key in out:
                raise ValueError(f"extra series {key!r} would overwrite the recording's own")
            out[key] = _series(key, col)
        return out


def _series(key: str, values: list[Any]) -> npt.NDArray[np.generic]:
    """One extra series as an array: frames without a value get NaN (strings: "")."""
    given = [v for v in values if v is not None]
    if len(given) == len(values):
        return np.asarray(values)
    first = np.asarray(given[0])
    if first.dtype.kind in "US":
        return np.asarray(["" if v is None else v for v in values], dtype=str)
    gap = np.full(first.shape, np.nan)
    try:
        return np.asarray([gap if v is None else np.asarray(v, dtype=np.float64)
                           for v in values], dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"extra series {key!r}: values of different shapes ({exc})") from None


def save_recording(path: str | Path, data: Mapping[str, npt.NDArray[np.generic]]) -> Path:
    """Write a recording to ``path`` (``.npz``) atomically, creating the folder."""
    return atomic_write(path, lambda fh: np.savez_compressed(fh, **dict(data)))  # type: ignore[arg-type]


def load_recording(path: str | Path) -> dict[str, npt.NDArray[np.generic]]:
    """Read a recording.

    Raises:
        ConfigError: naming the file, when it is missing, empty, truncated, damaged, not
            ``.npz`` or not a recording.
    """
    src = os.fspath(path)
    if not src:
        raise ConfigError("recording", "<file>", "the file name is empty")
    p = Path(src)
    try:
        with open(p, "rb") as fh:
            magic = fh.read(len(_ZIP_MAGIC))
    except FileNotFoundError:
        raise ConfigError(src, "<file>", "file not found") from None
    except IsADirectoryError:
        raise ConfigError(src, "<file>", "is a folder, not a .npz recording") from None
    except OSError as exc:
        raise ConfigError(src, "<file>", f"cannot be read: {exc.strerror or exc}") from None
    if not magic:
        raise ConfigError(src, "<file>", "is empty, not a .npz recording")
    if magic not in (_ZIP_MAGIC, _EMPTY_ZIP_MAGIC):
        raise ConfigError(src, "<file>", "is not a .npz recording (not a zip archive; "
                          "recordings are written by hs-robot handshake --record)")
    key = "<file>"
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {}
            for key in z.files:
                data[key] = z[key]
    except ValueError as exc:
        if "pickle" in str(exc):  # an object array: never unpickled (it could run code)
            raise ConfigError(src, key, "holds pickled Python objects, which a recording never "
                              "does (not loaded)") from None
        raise ConfigError(src, key, f"damaged .npz recording ({exc})") from None
    except Exception as exc:  # damaged archives raise BadZipFile, EOFError, zlib.error, OSError
        raise ConfigError(src, key, f"damaged or truncated .npz recording "
                          f"({type(exc).__name__}: {exc})") from None
    for key, value in data.items():
        if not isinstance(value, np.ndarray):  # a zip member that is not a .npy array
            raise ConfigError(src, key, "is not an array: not a .npz recording")
    for key in ("t", "arms", "joint_names"):
        if key not in data:
            raise ConfigError(src, key, "missing from recording")
    for arm in data["arms"].reshape(-1).tolist():
        if f"{arm}/q_cmd" not in data:
            raise ConfigError(src, f"{arm}/q_cmd", "missing from recording")
    return data


# --- reading a recording back -------------------------------------------------------------------
def recording_arms(rec: Recording, source: str = "recording") -> dict[str, ArmModel]:
    """The arms a recording was made with, rebuilt from its per-arm mounting and scale.

    Recordings without that metadata get the default scene (``left``/``right`` facing each other
    0.40 m apart), with a warning. Joint names must match the default arm's.
    """
    desc = ArmDescription.default()
    names = [str(a) for a in np.asarray(rec["arms"]).reshape(-1).tolist()]
    if not names:
        raise ConfigError(source, "arms", "the recording names no arm")
    joints = [str(j) for j in np.asarray(rec["joint_names"]).reshape(-1).tolist()]
    if tuple(joints) != desc.joint_names:
        raise ConfigError(source, "joint_names",
                          f"recorded for joints {joints}, this arm has {list(desc.joint_names)}")
    default_pos = {"left": ((-_DEFAULT_SEPARATION / 2, 0.0, 0.0), 0.0),
                   "right": ((_DEFAULT_SEPARATION / 2, 0.0, 0.0), math.pi)}
    arms: dict[str, ArmModel] = {}
    for name in names:
        keys = (f"{name}/base_position_m", f"{name}/yaw_rad", f"{name}/scale")
        if all(k in rec for k in keys):
            try:
                pos = tuple(float(v) for v in np.asarray(rec[keys[0]], dtype=np.float64))
                yaw = float(np.asarray(rec[keys[1]], dtype=np.float64))
                scale = float(np.asarray(rec[keys[2]], dtype=np.float64))
            except (TypeError, ValueError) as exc:
                raise ConfigError(source, f"{name} mounting", f"unreadable: {exc}") from None
            if len(pos) != 3:
                raise ConfigError(source, keys[0], f"must have 3 components, got {len(pos)}")
            check_float(scale, source, keys[2], lo=0.0, hi=10.0, lo_open=True)
        else:
            log.warning("%s: no mounting recorded for arm %s; using the default scene",
                        source, name)
            pos, yaw = default_pos.get(name, ((0.0, 0.0, 0.0), 0.0))
            scale = 1.0
        arms[name] = ArmModel(desc.with_mounting((pos[0], pos[1], pos[2]), yaw)
                              .with_scale(scale))
    return arms


def recording_rate(rec: Recording, source: str = "recording") -> float:
    """The recording's frame rate [Hz], from the median step of ``t``."""
    t = np.asarray(rec["t"], dtype=np.float64).reshape(-1)
    if t.size < 2:
        raise ConfigError(source, "t", "fewer than 2 frames: the rate (rate_hz) must be given")
    dt = float(np.median(np.diff(t)))
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError(source, "t", f"times must increase, median step {dt!r} s")
    return 1.0 / dt


def recorded_joints(
    rec: Recording, arms: Mapping[str, ArmModel], source: str = "recording"
) -> tuple[dict[str, FloatArray], dict[str, FloatArray]]:
    """Per arm the (F, n) commanded and measured joints [rad], checked for shape and finiteness.

    Values beyond the joint limits are allowed here: the safety path clamps them on replay.
    """
    frames = int(np.asarray(rec["t"]).reshape(-1).size)
    if frames == 0:
        raise ConfigError(source, "t", "the recording has no frames")
    cmd: dict[str, FloatArray] = {}
    meas: dict[str, FloatArray] = {}
    for name, arm in arms.items():
        for key, out in ((f"{name}/q_cmd", cmd), (f"{name}/q_meas", meas)):
            if key not in rec:
                raise ConfigError(source, key, "missing from recording")
            a = np.asarray(rec[key])
            if a.shape != (frames, arm.n) or not np.issubdtype(a.dtype, np.number):
                raise ConfigError(source, key, f"must be a number array of shape "
                                  f"({frames}, {arm.n}), got {a.dtype} {a.shape}")
            a = a.astype(np.float64)
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
            if bad.size:
                raise ConfigError(source, key, f"non-finite values at frame {int(bad[0])}")
            out[name] = a
    return cmd, meas


def recorded_grips(rec: Recording, arms: Mapping[str, ArmModel], source: str = "recording"
                   ) -> dict[str, FloatArray]:
    """Per arm the (F, 2) recorded gripper commands: angle [rad] and force target [N].

    NaN where a frame had none; only for the arms whose recording has them. Angles beyond the
    gripper's limits are allowed here: the safety path clamps them on replay.

    Raises:
        ConfigError: a gripper series of the wrong shape or type, or a force target that no
            gripper command may carry (outside :data:`~hs_robot.hal.GRIP_FORCE_RANGE_N`).
    """
    frames = int(np.asarray(rec["t"]).reshape(-1).size)
    out: dict[str, FloatArray] = {}
    for name in arms:
        key, fkey = f"{name}/grip_cmd_rad", f"{name}/grip_force_target_n"
        if key not in rec:
            continue
        cols = []
        for k in (key, fkey):
            a = np.asarray(rec[k]) if k in rec else np.full(frames, np.nan)
            if a.shape != (frames,) or not np.issubdtype(a.dtype, np.number):
                raise ConfigError(source, k, f"must be a number array of shape ({frames},), "
                                  f"got {a.dtype} {a.shape}")
            cols.append(a.astype(np.float64))
        force = cols[1]
        lo, hi = GRIP_FORCE_RANGE_N
        with np.errstate(invalid="ignore"):
            bad = np.flatnonzero(~(np.isnan(force) | ((force >= lo) & (force <= hi))))
        if bad.size:
            raise ConfigError(source, fkey, f"force target {force[bad[0]]} at frame "
                              f"{int(bad[0])} is not a force in [{lo:g}, {hi:g}] N")
        out[name] = np.stack(cols, axis=1)
    return out
