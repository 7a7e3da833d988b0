"""The one safety function every outgoing joint command passes through.

Backends never see a command that has not been through :func:`limit_command`: the HAL applies it
on the shared path (see :mod:`hs_robot.hal.base`), and the controllers use it for their own
outputs so that what they return is already admissible.
"""

from __future__ import annotations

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
    q = np.asarray(q_cmd, dtype=np.float64)
    prev = np.asarray(q_prev, dtype=np.float64)
    lim = np.asarray(limits, dtype=np.float64)
    speed = np.asarray(max_speed, dtype=np.float64)
    if q.shape != prev.shape or lim.shape != (*q.shape, 2) or speed.shape != q.shape:
        raise SafetyError(
            f"shape mismatch: command {q.shape}, previous {prev.shape}, limits {lim.shape}, "
            f"speeds {speed.shape}"
        )
    if not np.isfinite(q).all():
        raise SafetyError(f"non-finite joint command {q.tolist()} refused")
    if not np.isfinite(prev).all():
        raise SafetyError(f"non-finite previous command {prev.tolist()}")
    if not (np.isfinite(dt) and dt > 0):
        raise SafetyError(f"control period dt must be finite and > 0 s, got {dt}")
    lo, hi = lim[:, 0], lim[:, 1]
    inside = np.clip(q, lo, hi)
    position_clamped = np.abs(inside - q) > tol
    step = speed * dt
    base = np.clip(prev, lo, hi)
    limited = np.clip(inside, base - step, base + step)
    speed_clamped = np.abs(limited - inside) > tol
    return LimitedCommand(limited, position_clamped, speed_clamped)
