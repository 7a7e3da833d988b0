"""The one safety function every outgoing joint command passes through.

Backends never see a command that has not been through :func:`limit_command`: the HAL applies it
on the shared path (see :mod:`hs_robot.hal.base`), and the controllers use it for their own
outputs so that what they return is already admissible.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.errors import SafetyError

FloatArray = npt.NDArray[np.float64]


class LimitedCommand(NamedTuple):
    """What :func:`limit_command` lets through.

    Attributes:
        q: (n,) the command actually to send [rad].
        position_clamped: (n,) bool, joints clamped to a joint limit.
        speed_clamped: (n,) bool, joints clamped to the per-step speed limit.
    """

    q: FloatArray
    position_clamped: npt.NDArray[np.bool_]
    speed_clamped: npt.NDArray[np.bool_]

    @property
    def any_position_clamped(self) -> bool:
        return bool(self.position_clamped.any())

    @property
    def any_speed_clamped(self) -> bool:
        return bool(self.speed_clamped.any())


def limit_command(
    q_cmd: npt.ArrayLike,
    q_prev: npt.ArrayLike,
    limits: npt.ArrayLike,
    max_speed: npt.ArrayLike,
    dt: float,
    *,
    tol: float = 1e-12,
) -> LimitedCommand:
    """Clamp a joint command to the joint limits and to a per-step speed limit.

    Args:
        q_cmd: (n,) requested joint angles [rad].
        q_prev: (n,) the last command sent (or the measured position at start) [rad].
        limits: (n, 2) lower/upper joint limits [rad].
        max_speed: (n,) speed limits [rad/s].
        dt: control period [s], > 0.
        tol: slack [rad] below which a difference does not count as a clamp (round-off).

    Returns:
        The admissible command, inside ``limits`` and within ``max_speed * dt`` of ``q_prev``
        (``q_prev`` itself is first brought inside the limits, so the result is always inside).

    Raises:
        SafetyError: a non-finite command or previous value, or a bad ``dt``; nothing may be
            sent then.
    """
    # Plain floats: on 5-6 joints numpy's per-call overhead costs more than the arithmetic, and
    # this runs for every arm on every frame.
    q = np.asarray(q_cmd, dtype=np.float64)
    prev = np.asarray(q_prev, dtype=np.float64)
    lim = np.asarray(limits, dtype=np.float64)
    speed = np.asarray(max_speed, dtype=np.float64)
    if q.shape != prev.shape or lim.shape != (*q.shape, 2) or speed.shape != q.shape:
        raise SafetyError(
            f"shape mismatch: command {q.shape}, previous {prev.shape}, limits {lim.shape}, "
            f"speeds {speed.shape}"
        )
    if not (math.isfinite(dt) and dt > 0):
        raise SafetyError(f"control period dt must be finite and > 0 s, got {dt}")
    qs: list[float] = q.tolist()
    ps: list[float] = prev.tolist()
    if not all(math.isfinite(v) for v in qs):
        raise SafetyError(f"non-finite joint command {qs} refused")
    if not all(math.isfinite(v) for v in ps):
        raise SafetyError(f"non-finite previous command {ps}")
    out: list[float] = []
    pos_flags: list[bool] = []
    spd_flags: list[bool] = []
    for v, p, (lo, hi), vmax in zip(qs, ps, lim.tolist(), speed.tolist()):
        inside = lo if v < lo else hi if v > hi else v
        base = lo if p < lo else hi if p > hi else p
        step = vmax * dt
        limited = base - step if inside < base - step else base + step if inside > base + step \
            else inside
        pos_flags.append(abs(inside - v) > tol)
        spd_flags.append(abs(limited - inside) > tol)
        out.append(limited)
    return LimitedCommand(np.array(out, dtype=np.float64), np.array(pos_flags, dtype=bool),
                          np.array(spd_flags, dtype=bool))
