"""The one safety function every outgoing joint command passes through, and its feasible box.

Backends never see a command that has not been through :func:`limit_command`: the HAL applies it
on the shared path (see :mod:`hs_robot.hal.base`), and the controllers use it for their own
outputs so that what they return is already admissible.

:func:`feasible_box` is the set :func:`limit_command` projects onto: the joint limits intersected
with ``max_speed * dt`` around the previous command. The controllers keep their iterates inside
the same box (:func:`hs_robot.controllers.frame.begin`), so the final clamp of their result
changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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
        """True if any joint was clamped to a joint limit."""
        return any(self.position_clamped.tolist())

    @property
    def any_speed_clamped(self) -> bool:
        """True if any joint was clamped to the per-step speed limit."""
        return any(self.speed_clamped.tolist())


class FeasibleBox(NamedTuple):
    """Where each joint may go in one step.

    Attributes:
        start: (n,) the previous command brought inside the joint limits [rad].
        lower: (n,) lower bounds: ``start - max_speed * dt``, not below the lower limit [rad].
        upper: (n,) upper bounds: ``start + max_speed * dt``, not above the upper limit [rad].
    """

    start: list[float]
    lower: list[float]
    upper: list[float]


def feasible_box(q_prev: Sequence[float], limits: Sequence[Sequence[float]],
                 max_speed: Sequence[float], dt: float) -> FeasibleBox:
    """The joint limits intersected with the per-step speed limit around ``q_prev``.

    Plain floats, not validated: :func:`limit_command` and the controllers' frame check their
    inputs (finite values, ``dt > 0``) before calling it.

    Args:
        q_prev: (n,) the last command sent [rad].
        limits: (n, 2) lower/upper joint limits [rad], e.g. ``arm.limits.tolist()``.
        max_speed: (n,) speed limits [rad/s], >= 0.
        dt: control period [s].

    Returns:
        The box; ``start`` is always inside it, and ``lower <= upper``.
    """
    start: list[float] = []
    lower: list[float] = []
    upper: list[float] = []
    for p, (lo, hi), vmax in zip(q_prev, limits, max_speed):
        p = lo if p < lo else hi if p > hi else p
        step = vmax * dt
        start.append(p)
        y = p - step
        lower.append(lo if y < lo else hi if y > hi else y)
        y = p + step
        upper.append(lo if y < lo else hi if y > hi else y)
    return FeasibleBox(start, lower, upper)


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
    # this runs for every arm and gripper on every frame (in the controllers and in the HAL).
    qs = float_list(q_cmd)
    ps = float_list(q_prev)
    lims = _pairs(limits)
    speed = float_list(max_speed)
    n = len(qs)
    if len(ps) != n or len(speed) != n or lims is None or len(lims) != n:
        raise SafetyError(
            f"shape mismatch: command ({n},), previous ({len(ps)},), limits "
            f"{np.shape(limits)}, speeds ({len(speed)},)"
        )
    return limit_floats(qs, ps, lims, speed, dt, tol=tol)


def limit_floats(qs: list[float], ps: list[float], lims: Sequence[Sequence[float]],
                 speed: Sequence[float], dt: float, *, tol: float = 1e-12) -> LimitedCommand:
    """:func:`limit_command` of inputs already converted: its checks and its clamp.

    For a caller that holds the limits and speeds as float lists (converted once from checked
    arrays) and builds the command and the previous one as lists of Python floats, as
    :func:`limit_command` converts them: the HAL, on every arm of every frame. The lengths,
    ``dt`` and every value's finiteness are checked here as there.

    Args:
        qs: (n,) requested joint angles [rad], Python floats.
        ps: (n,) the last command sent [rad], Python floats.
        lims: n (lower, upper) joint limits [rad].
        speed: n speed limits [rad/s].
        dt: control period [s], > 0.
        tol: as :func:`limit_command`'s.

    Raises:
        SafetyError: as :func:`limit_command`.
    """
    n = len(qs)
    if len(ps) != n or len(speed) != n or len(lims) != n:
        raise SafetyError(
            f"shape mismatch: command ({n},), previous ({len(ps)},), limits "
            f"({len(lims)}, 2), speeds ({len(speed)},)"
        )
    if not (math.isfinite(dt) and dt > 0):
        raise SafetyError(f"control period dt must be finite and > 0 s, got {dt}")
    # Clamping into the limits and then into one step of the (limit-clipped) previous command
    # is clamping into their intersection, the feasible box: feasible_box's bounds, computed
    # here joint by joint in the same operations (one loop instead of its three lists).
    out: list[float] = []
    finite = True  # x - x is 0.0 exactly for a finite x, NaN for NaN and +-inf
    for v, p, (lo, hi), vmax in zip(qs, ps, lims, speed):
        if v - v != 0.0 or p - p != 0.0:
            finite = False
        p = lo if p < lo else hi if p > hi else p
        step = vmax * dt
        y = p - step
        a = lo if y < lo else hi if y > hi else y
        y = p + step
        b = lo if y < lo else hi if y > hi else y
        out.append(a if v < a else b if v > b else v)
    if not finite:  # nothing is returned: the same refusals, in the same order, as before
        if not all(map(math.isfinite, qs)):
            raise SafetyError(f"non-finite joint command {qs} refused")
        raise SafetyError(f"non-finite previous command {ps}")
    if out == qs:  # nothing clamped (the common case): no per-joint flag tests
        pos_flags = spd_flags = _no_flags(n)
    else:
        pos: list[bool] = []
        spd: list[bool] = []
        for v, (lo, hi), limited in zip(qs, lims, out):
            inside = lo if v < lo else hi if v > hi else v
            pos.append(abs(inside - v) > tol)
            spd.append(abs(limited - inside) > tol)
        # Read-only bool arrays as views of immutable bytes (cheaper than np.array and a
        # cleared write flag; the gripper's speed clamp makes this path common).
        pos_flags = np.frombuffer(bytes(pos), dtype=np.bool_)
        spd_flags = np.frombuffer(bytes(spd), dtype=np.bool_)
    # The elements of out are Python floats, so np.array makes float64 without being told;
    return LimitedCommand(np.array(out), pos_flags, spd_flags)


def _pairs(limits: npt.ArrayLike) -> list[list[float]] | None:
    """(n, 2) limits as lists of two Python floats, or None if they are not (n, 2)."""
    a = limits if type(limits) is np.ndarray else np.asarray(limits, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        return None
    out: list[list[float]] = (a if a.dtype is _F64 else a.astype(np.float64)).tolist()
    return out


_NO_FLAGS: dict[int, npt.NDArray[np.bool_]] = {}


def _no_flags(n: int) -> npt.NDArray[np.bool_]:
    """A read-only (n,) all-False array, shared: most commands need no clamping."""
    flags = _NO_FLAGS.get(n)
    if flags is None:
        flags = np.zeros(n, dtype=bool)
        flags.setflags(write=False)
        _NO_FLAGS[n] = flags
    return flags


def float_list(x: npt.ArrayLike) -> list[float]:
    """A 1-D joint vector as a list of Python floats (a list of floats is used as it is).

    Raises:
        SafetyError: not 1-D.
    """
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
