"""The handshake's grip: when each hand's gripper opens, closes on the partner's hand and lets go.

One :class:`GripSchedule` per character, driven by the phase machine's transitions:

- **rest**: closed (closure 1), no force target: before the handshake and after it;
- **open** (the reach: the initiator's invitation D and approach A1, the invitee's approach A2):
  the jaw opens (closure 0), so the partner's hand can arrive palm on palm;
- **close** (both hands have arrived: the grasp, just before the shake): the jaw closes toward
  closure 1 with the character's grip-force target (trait ``grip_n``), so it stops on the
  partner's hand and squeezes with that force, like a current-based position servo limited to
  its Goal Current; it holds through the shake;
- **release** (the shake has ended: the return begins): the jaw opens again, still limited to the
  target, then without one once open;
- **rest** again half-way back to neutral, the hands apart.

Each change is a linear ramp from wherever the command is at a fraction of the gripper's speed
limit (:data:`SPEED_FRACTION`), so the HAL's clamp (the gripper's speed limit) never has to act.
The default grip force, 2.5 N, is the average human handshake grip Melnyk et al. measured
(IEEE/ASME AIM 2014; see docs/reference).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.hal.gripper import GripCommand, GripRange
from hs_robot.handshake.phases import shake_mask

#: The grip-force target of a character by default [N] (Melnyk et al., IEEE/ASME AIM 2014).
DEFAULT_GRIP_N = 2.5
#: The grip forces a character may have [N] (trait ``grip_n``).
GRIP_N_RANGE = (0.5, 5.0)
#: Ramps run at this fraction of the gripper's speed limit.
SPEED_FRACTION = 0.9
#: Closures of the states.
OPEN, CLOSED = 0.0, 1.0
#: State names (what :attr:`GripSchedule.state` reports).
REST, OPENING, GRIPPING, RELEASING = "rest", "open", "grip", "release"


class GripSchedule:
    """One character's gripper over a handshake (see the module docstring).

    Args:
        arm: the character's arm (its gripper's range and speed limit).
        speed_fraction: ramps run at this fraction of the gripper's speed limit, in (0, 1].

    The schedule starts at rest (closed). Every event starts a ramp at time ``t`` [s] from the
    angle commanded at ``t``; :meth:`command` samples it.
    """

    def __init__(self, arm: ArmModel, *, speed_fraction: float = SPEED_FRACTION) -> None:
        """Start at rest (closed) with ramps at ``speed_fraction`` of the speed limit."""
        if not (math.isfinite(speed_fraction) and 0.0 < speed_fraction <= 1.0):
            raise ValueError(f"speed_fraction must be in (0, 1], got {speed_fraction}")
        self.range = GripRange.for_arm(arm)
        self.speed = speed_fraction * arm.description.gripper.max_speed  # [rad/s]
        rest = self.range.angle(CLOSED)
        self._from = self._to = rest
        self._t0 = 0.0
        self._duration = 0.0
        self._force: float | None = None  # while the ramp runs
        self._force_after: float | None = None  # once it has arrived
        self._held: GripCommand | None = None  # the command once arrived (until the next event)
        self.state = REST

    # --- events --------------------------------------------------------------------------------
    def open(self, t: float) -> None:
        """Open for the reach (no force target)."""
        self._ramp(t, OPEN, None, None)
        self.state = OPENING

    def close(self, t: float, force_n: float) -> None:
        """Close on the partner's hand, squeezing with at most ``force_n`` [N]."""
        self._ramp(t, CLOSED, force_n, force_n)
        self.state = GRIPPING

    def release(self, t: float) -> None:
        """Let go: open, still limited to the grip force until open."""
        held = self._force_after
        self._ramp(t, OPEN, held, None)
        self.state = RELEASING

    def rest(self, t: float) -> None:
        """Back to rest: closed, no force target."""
        self._ramp(t, CLOSED, None, None)
        self.state = REST

    # --- sampling ------------------------------------------------------------------------------
    def position(self, t: float) -> float:
        """The commanded gripper angle at ``t`` [rad]."""
        if self._duration <= 0.0 or t >= self._t0 + self._duration:
            return self._to
        if t <= self._t0:
            return self._from
        return self._from + (self._to - self._from) * (t - self._t0) / self._duration

    def command(self, t: float) -> GripCommand:
        """The gripper command at ``t``: the ramp's angle and the force target in force.

        Once the ramp has arrived the command stays the same until the next event, so that one
        (validated, frozen) command is handed out again instead of a new one every frame.
        """
        arrived = self._duration <= 0.0 or t >= self._t0 + self._duration
        if not arrived:
            return GripCommand(self.position(t), self._force)
        held = self._held
        if held is None:
            held = self._held = GripCommand(self._to, self._force_after)
        return held

    def _ramp(self, t: float, closure: float, during: float | None,
              after: float | None) -> None:
        start = self.position(t)
        goal = self.range.angle(closure)
        self._from, self._to, self._t0 = start, goal, t
        self._held = None
        self._duration = abs(goal - start) / self.speed
        self._force, self._force_after = during, after


def _quantiles(x: npt.NDArray[np.float64]) -> dict[str, float | None]:
    """Median, p10 and p90 of the finite values (None where there are none)."""
    a = x[np.isfinite(x)]
    if a.size == 0:
        return {"median": None, "p10": None, "p90": None}
    return {"median": float(np.median(a)), "p10": float(np.percentile(a, 10)),
            "p90": float(np.percentile(a, 90))}


def _median(x: npt.NDArray[np.float64]) -> float | None:
    a = x[np.isfinite(x)]
    return float(np.median(a)) if a.size else None


def grip_summary(rec: Mapping[str, npt.NDArray[Any]], names: Sequence[str]) -> dict[str, Any]:
    """The grip over a recording's shake frames (both characters in a shake phase).

    From its gripper series: the measured grip force [N] (median, p10, p90; both hands per frame,
    and per arm), the commanded force target, and each jaw's median angle [rad]. Figures a
    backend does not measure (the mock's force) are None.
    """
    idx = np.flatnonzero(shake_mask(*(rec[f"{n}/phase"] for n in names)))
    nan = np.full(len(idx), np.nan)

    def series(key: str) -> npt.NDArray[np.float64]:
        return np.asarray(rec[key], dtype=np.float64)[idx] if key in rec else nan

    arms: dict[str, Any] = {}
    forces = []
    targets = []
    for n in names:
        force = series(f"{n}/grip_force_n")
        target = series(f"{n}/grip_force_target_n")
        forces.append(force)
        targets.append(target)
        arms[n] = {"force_n": _quantiles(force), "force_target_n": _median(target),
                   "jaw_rad": _median(series(f"{n}/grip_rad"))}
    pooled = np.mean(forces, axis=0) if idx.size else nan
    return {
        "force_n": _quantiles(pooled),
        "force_target_n": _median(np.concatenate(targets)) if idx.size else None,
        "arms": arms,
        "shake_frames": int(idx.size),
    }


def add_grip_and_backend_figures(report: dict[str, Any], rec: Mapping[str, npt.NDArray[Any]],
                                 names: Sequence[str], extras: Mapping[str, Any]) -> None:
    """Put the run's ``grip`` section and the backend's figures into ``report`` (in place).

    ``grip`` is :func:`grip_summary` of the recording, refined table by table with the
    backend's own ``grip`` figures (the twin's contacts); every other backend figure is added
    where the report has no key of that name.
    """
    report["grip"] = grip_summary(rec, names)
    for key, value in extras.items():
        if key == "grip" and isinstance(value, Mapping):
            report["grip"] = _merged(report["grip"], value)
        else:
            report.setdefault(key, value)


def _merged(base: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated with ``extra``, tables merged key by key."""
    out = dict(base)
    for key, value in extra.items():
        old = out.get(key)
        out[key] = (_merged(old, value) if isinstance(old, Mapping) and isinstance(value, Mapping)
                    else value)
    return out


__all__ = [
    "CLOSED",
    "DEFAULT_GRIP_N",
    "GRIPPING",
    "GRIP_N_RANGE",
    "OPEN",
    "OPENING",
    "RELEASING",
    "REST",
    "SPEED_FRACTION",
    "GripSchedule",
    "add_grip_and_backend_figures",
    "grip_summary",
]
