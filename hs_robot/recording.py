"""Per-frame recording of a run, saved as numpy ``.npz``.

Keys: ``t`` (F,) [s]; per arm ``<arm>/q_cmd`` (F, n) and ``<arm>/q_meas`` (F, n) [rad],
``<arm>/hand_m``, ``<arm>/elbow_m`` (F, 3) measured positions [m], ``<arm>/target_m`` (F, 3)
hand targets [m], ``<arm>/phase`` (F,) strings, ``<arm>/step_us`` (F,) controller cost [µs];
``frame_us`` (F,) whole-frame cost [µs]; ``arms`` and ``joint_names``; per arm the scene it ran in,
``<arm>/base_position_m`` (3,) [m], ``<arm>/yaw_rad`` and ``<arm>/scale`` (scalars), so a replay
can rebuild the same arms.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.errors import ConfigError

FloatArray = npt.NDArray[np.float64]


@dataclass
class _ArmTrack:
    q_cmd: list[FloatArray] = field(default_factory=list)
    q_meas: list[FloatArray] = field(default_factory=list)
    target: list[FloatArray] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    step_us: list[float] = field(default_factory=list)


class Recorder:
    """Collects frames during a run; FK of the measured poses is done once, at the end."""

    def __init__(self, arms: Mapping[str, ArmModel]) -> None:
        self.arms = dict(arms)
        self.t: list[float] = []
        self.frame_us: list[float] = []
        self._tracks = {name: _ArmTrack() for name in arms}

    def __len__(self) -> int:
        return len(self.t)

    def add(
        self,
        t: float,
        q_meas: Mapping[str, FloatArray],
        q_cmd: Mapping[str, FloatArray],
        targets: Mapping[str, FloatArray],
        phases: Mapping[str, str],
        step_us: Mapping[str, float],
        frame_us: float,
    ) -> None:
        self.t.append(t)
        self.frame_us.append(frame_us)
        for name, tr in self._tracks.items():
            tr.q_meas.append(q_meas[name])
            tr.q_cmd.append(q_cmd[name])
            tr.target.append(targets[name])
            tr.phase.append(phases[name])
            tr.step_us.append(step_us[name])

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
            hands = np.empty((len(q_meas), 3))
            elbows = np.empty((len(q_meas), 3))
            ei = arm.joint_names.index(arm.description.elbow_joint)
            for i, q in enumerate(q_meas):
                c = arm.chain(q)
                hands[i] = c.hand
                elbows[i] = c.positions[ei]
            out[f"{name}/q_cmd"] = np.asarray(tr.q_cmd, dtype=np.float64).reshape(-1, n)
            out[f"{name}/q_meas"] = q_meas
            out[f"{name}/hand_m"] = hands
            out[f"{name}/elbow_m"] = elbows
            out[f"{name}/target_m"] = np.asarray(tr.target, dtype=np.float64).reshape(-1, 3)
            out[f"{name}/phase"] = np.asarray(tr.phase, dtype=str)
            out[f"{name}/step_us"] = np.asarray(tr.step_us, dtype=np.float64)
            out[f"{name}/base_position_m"] = arm.base_position
            out[f"{name}/yaw_rad"] = np.asarray(arm.yaw, dtype=np.float64)
            out[f"{name}/scale"] = np.asarray(arm.scale, dtype=np.float64)
        out["joint_names"] = np.asarray(list(names), dtype=str)
        return out


def save_recording(path: str | Path, data: Mapping[str, npt.NDArray[np.generic]]) -> Path:
    """Write a recording to ``path`` (``.npz``), creating the folder."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("wb") as fh:
        np.savez_compressed(fh, **dict(data))  # type: ignore[arg-type]
    return p


def load_recording(path: str | Path) -> dict[str, npt.NDArray[np.generic]]:
    """Read a recording; a missing or malformed file raises ConfigError naming it."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise ConfigError(str(p), "<file>", "file not found") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(str(p), "<file>", f"not a readable .npz recording: {exc}") from None
    for key in ("t", "arms", "joint_names"):
        if key not in data:
            raise ConfigError(str(p), key, "missing from recording")
    for arm in data["arms"].tolist():
        if f"{arm}/q_cmd" not in data:
            raise ConfigError(str(p), f"{arm}/q_cmd", "missing from recording")
    return data
