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
    # this runs for every arm on every frame (in the controllers and again in the HAL).
    qs = _floats(q_cmd)
    ps = _floats(q_prev)
    lim = limits.tolist() if isinstance(limits, np.ndarray) else np.asarray(limits).tolist()
    speed = _floats(max_speed)
    n = len(qs)
    if len(ps) != n or len(speed) != n or len(lim) != n or any(len(r) != 2 for r in lim):
        raise SafetyError(
            f"shape mismatch: command ({n},), previous ({len(ps)},), limits "
            f"{np.shape(limits)}, speeds ({len(speed)},)"
        )
    if not (math.isfinite(dt) and dt > 0):
        raise SafetyError(f"control period dt must be finite and > 0 s, got {dt}")
    if not all(map(math.isfinite, qs)):
        raise SafetyError(f"non-finite joint command {qs} refused")
    if not all(map(math.isfinite, ps)):
        raise SafetyError(f"non-finite previous command {ps}")
    out: list[float] = []
    pos_flags: list[bool] = []
    spd_flags: list[bool] = []
    for v, p, (lo, hi), vmax in zip(qs, ps, lim, speed):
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


def _floats(x: npt.ArrayLike) -> list[float]:
    """A 1-D array-like as a list of Python floats."""
    a = x if isinstance(x, np.ndarray) else np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise SafetyError(f"expected a 1-D joint vector, got shape {a.shape}")
    out: list[float] = a.astype(np.float64, copy=False).tolist()
    return out
