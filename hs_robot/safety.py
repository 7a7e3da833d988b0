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
_F64 = np.dtype(np.float64)


class LimitedCommand(NamedTuple):
    """What :func:`limit_command` lets through.

    Attributes:
        q: (n,) the command actually to send [rad].
        position_clamped: (n,) bool, joints clamped to a joint limit (read-only).
        speed_clamped: (n,) bool, joints clamped to the per-step speed limit (read-only).
    """

    q: FloatArray
    position_clamped: npt.NDArray[np.bool_]
    speed_clamped: npt.NDArray[np.bool_]

    # any() of the flags as a list: ndarray.any() costs a microsecond on a handful of joints.
    @property
    def any_position_clamped(self) -> bool:
        return any(self.position_clamped.tolist())

    @property
    def any_speed_clamped(self) -> bool:
        return any(self.speed_clamped.tolist())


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
    lim_a = limits if isinstance(limits, np.ndarray) else np.asarray(limits)
    speed = _floats(max_speed)
    n = len(qs)
    if len(ps) != n or len(speed) != n or lim_a.shape != (n, 2):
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
    for v, p, (lo, hi), vmax in zip(qs, ps, lim_a.tolist(), speed):
        if v < lo:  # into the joint limits
            v = lo
        elif v > hi:
            v = hi
        if p < lo:
            p = lo
        elif p > hi:
            p = hi
        step = vmax * dt  # within one step of the (limit-clipped) previous command
        if v < p - step:
            v = p - step
        elif v > p + step:
            v = p + step
        out.append(v)
    if out == qs:  # nothing clamped (the common case): no per-joint flag tests
        pos_flags = spd_flags = _no_flags(n)
    else:
        pos: list[bool] = []
        spd: list[bool] = []
        for v, (lo, hi), limited in zip(qs, lim_a.tolist(), out):
            inside = lo if v < lo else hi if v > hi else v
            pos.append(abs(inside - v) > tol)
            spd.append(abs(limited - inside) > tol)
        flags = np.array((pos, spd), dtype=bool)
        flags.setflags(write=False)
        pos_flags, spd_flags = flags[0], flags[1]
    # tuple.__new__: the generated NamedTuple constructor costs as much as the clamping. The
    # elements of out are Python floats, so np.array makes float64 without being told.
    return tuple.__new__(LimitedCommand, (np.array(out), pos_flags, spd_flags))


_NO_FLAGS: dict[int, npt.NDArray[np.bool_]] = {}


def _no_flags(n: int) -> npt.NDArray[np.bool_]:
    """A read-only (n,) all-False array, shared: most commands need no clamping."""
    flags = _NO_FLAGS.get(n)
    if flags is None:
        flags = np.zeros(n, dtype=bool)
        flags.setflags(write=False)
        _NO_FLAGS[n] = flags
    return flags


def _floats(x: npt.ArrayLike) -> list[float]:
    """A 1-D array-like as a list of Python floats (a list of floats is used as it is)."""
    if type(x) is np.ndarray and x.dtype is _F64 and x.ndim == 1:
        fast: list[float] = x.tolist()
        return fast
    if isinstance(x, list) and not [v for v in x if type(v) is not float]:
        return x
    a = x if isinstance(x, np.ndarray) else np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise SafetyError(f"expected a 1-D joint vector, got shape {a.shape}")
    out: list[float] = a.astype(np.float64, copy=False).tolist()
    return out
