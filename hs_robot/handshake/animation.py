"""Partial animations: what one character's hand does during one phase.

A partial animation is built right before its phase starts, from the character's current state,
so changes between phases are picked up (section 6). It samples a hand target (position and palm
orientation) by time since the phase began.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from hs_robot.controllers import HandTarget
from hs_robot.paths import MotionPath, SplinePath, min_jerk

FloatArray = npt.NDArray[np.float64]


def unit(v: FloatArray) -> FloatArray:
    """``v`` normalised (unchanged if ~zero)."""
    n = float(np.linalg.norm(v))
    out: FloatArray = v / n if n > 1e-12 else v
    return out


def _all_close(a: FloatArray, b: FloatArray) -> bool:
    """``np.allclose(a, b)`` (rtol 1e-5, atol 1e-8) of two short vectors, in plain floats.

    The same test element by element (isclose: |a - b| <= atol + rtol |b| with b finite, or
    a == b), without numpy's per-call cost: every partial animation asks it once.
    """
    for x, y in zip(a.tolist(), b.tolist()):
        if not ((abs(x - y) <= 1e-8 + 1e-5 * abs(y) and math.isfinite(y)) or x == y):
            return False
    return True


class ShakePath(MotionPath):
    """The shared shake path of the point of contact (section 6).

    It holds the contact for ``hold_before`` seconds, travels ``shakes`` full up-down cycles of
    the shake vector at ``frequency`` Hz centred on the contact (up first), returns to the contact
    and holds it for ``hold_after`` seconds. Each half stroke goes from rest to rest between the
    two extremes, so the hands stop at the top and bottom as real shakes do and the travel between
    lowest and highest point is exactly the shake vector's length.

    Each stroke is a half cosine: the middle strokes join into one sinusoid, and its peak speed
    (pi x travel x frequency) is 16 % below a minimum-jerk stroke's, which matters because the
    shake is what comes closest to the servos' speed limits.
    """

    def __init__(self, contact: npt.ArrayLike, shake: npt.ArrayLike, shakes: int,
                 frequency: float, hold_before: float = 0.0, hold_after: float = 0.0) -> None:
        if shakes < 1:
            raise ValueError(f"shakes must be >= 1, got {shakes}")
        if not (math.isfinite(frequency) and frequency > 0):
            raise ValueError(f"shake frequency must be > 0 Hz, got {frequency}")
        self.contact = np.array(contact, dtype=np.float64).reshape(3)
        self.shake = np.array(shake, dtype=np.float64).reshape(3)
        cx, cy, cz = self.contact.tolist()
        sx, sy, sz = self.shake.tolist()
        self._contact_shake = ((cx, cy, cz), (sx, sy, sz))
        self.shakes = int(shakes)
        self.frequency = float(frequency)
        self.hold_before = float(hold_before)
        self.hold_after = float(hold_after)
        period = 1.0 / self.frequency
        # Offsets along the shake vector (in units of its length) and segment durations.
        levels = [0.0, 0.5] + [(-0.5 if i % 2 == 0 else 0.5) for i in range(2 * shakes - 1)]
        levels.append(0.0)
        durations = [period / 4] + [period / 2] * (2 * shakes - 1) + [period / 4]
        self._levels = levels
        self._starts = [self.hold_before + sum(durations[:i]) for i in range(len(durations))]
        self._durations = durations
        self._ends = [t0 + d for t0, d in zip(self._starts, durations)]
        self.shake_time = self.shakes * period
        self.duration = self.hold_before + self.shake_time + self.hold_after

    def level(self, t: float) -> float:
        """Offset along the shake vector at ``t``, as a fraction of its length (-0.5..0.5)."""
        if t <= self.hold_before:
            return 0.0
        i = bisect.bisect_right(self._ends, t)  # the first segment ending after t
        if i == len(self._ends):
            return 0.0
        t0, d = self._starts[i], self._durations[i]
        a, b = self._levels[i], self._levels[i + 1]
        return a + (b - a) * 0.5 * (1.0 - math.cos(math.pi * (t - t0) / d))

    def sample(self, t: float) -> FloatArray:
        """The (3,) position [m] at ``t``: contact + level x shake vector."""
        out: FloatArray = self.contact + self.level(t) * self.shake
        return out

    def sample_xyz(self, t: float) -> tuple[float, float, float]:
        """:meth:`sample` as a float triple."""
        return self.at_level(self.level(t))

    def at_level(self, level: float) -> tuple[float, float, float]:
        """The position [m] at ``level`` (as :meth:`level` gives it): contact + level x shake."""
        # The same element-wise arithmetic as sample(), in floats.
        (cx, cy, cz), (sx, sy, sz) = self._contact_shake
        return cx + level * sx, cy + level * sy, cz + level * sz


class PartialAnimation:
    """A hand path plus an orientation blend for one phase.

    Position follows ``path``; the palm normal and finger direction blend from ``start`` to
    ``end`` orientation with the same minimum-jerk timing (or stay fixed when they are equal).
    With ``free_finger`` only the palm normal is imposed: the palm stays vertical while the hand
    may pitch, as a wrist does in a real shake (and the wrist need not counter-rotate at speed).
    ``offset`` is added to every sampled position (the palm offset when following the shared
    contact path).
    """

    def __init__(
        self,
        path: MotionPath,
        start_orientation: tuple[FloatArray, FloatArray],
        end_orientation: tuple[FloatArray, FloatArray] | None = None,
        offset: npt.ArrayLike | None = None,
        label: str = "",
        free_finger: bool = False,
    ) -> None:
        self.path = path
        self.label = label
        self.free_finger = free_finger
        self._n0, self._f0 = (np.asarray(v, dtype=np.float64) for v in start_orientation)
        if end_orientation is None:
            self._n1, self._f1 = self._n0, self._f0
        else:
            self._n1, self._f1 = (np.asarray(v, dtype=np.float64) for v in end_orientation)
        self._fixed = _all_close(self._n0, self._n1) and _all_close(self._f0, self._f1)
        self._offset = None if offset is None else np.asarray(offset, dtype=np.float64)
        self._offset_xyz = None if self._offset is None else tuple(self._offset.tolist())
        self._vecs = tuple(v.tolist() for v in (self._f0, self._f1, self._n0, self._n1))
        self._blend_time = path.duration if math.isfinite(path.duration) else 1.0
        self._fixed_target: HandTarget | None = None

    @property
    def duration(self) -> float:
        """The path's duration [s]."""
        return self.path.duration

    def finished(self, t: float) -> bool:
        """True once ``t`` seconds into the phase reach the end of the path."""
        return t >= self.path.duration

    def orientation(self, t: float) -> tuple[FloatArray, FloatArray]:
        """(palm normal, finger direction) at ``t``, world unit vectors."""
        if self._fixed:
            return self._n1, self._f1
        n, f = self._orientation_floats(t)
        return np.array(n), np.array(f)

    def _orientation_floats(self, t: float) -> tuple[Sequence[float], Sequence[float]]:
        """(palm normal, finger direction) at ``t`` as floats; :meth:`orientation` as arrays."""
        f0, f1, n0, n1 = self._vecs
        if self._fixed:
            return n1, f1
        s = min_jerk(t / self._blend_time)
        # Plain floats: this runs every frame for every arm.
        fx, fy, fz = f0[0] + s * (f1[0] - f0[0]), f0[1] + s * (f1[1] - f0[1]), \
            f0[2] + s * (f1[2] - f0[2])
        fn = math.sqrt(fx * fx + fy * fy + fz * fz) or 1.0
        fx, fy, fz = fx / fn, fy / fn, fz / fn
        nx, ny, nz = n0[0] + s * (n1[0] - n0[0]), n0[1] + s * (n1[1] - n0[1]), \
            n0[2] + s * (n1[2] - n0[2])
        d = nx * fx + ny * fy + nz * fz
        nx, ny, nz = nx - d * fx, ny - d * fy, nz - d * fz
        nn = math.sqrt(nx * nx + ny * ny + nz * nz) or 1.0
        return (nx / nn, ny / nn, nz / nn), (fx, fy, fz)

    def _position_xyz(self, t: float) -> tuple[float, float, float]:
        x, y, z = self.path.sample_xyz(t)
        if self._offset_xyz is not None:
            ox, oy, oz = self._offset_xyz
            return x + ox, y + oy, z + oz
        return x, y, z

    def _offset_by(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        """A path position [m] with this animation's offset added."""
        if self._offset_xyz is not None:
            ox, oy, oz = self._offset_xyz
            return x + ox, y + oy, z + oz
        return x, y, z

    def position(self, t: float) -> FloatArray:
        """(3,) the target position at ``t`` [m] (``target(t).position``)."""
        return np.array(self._position_xyz(t))

    def target(self, t: float) -> HandTarget:
        """The hand target at ``t``: position on the path, the blended orientation."""
        # From floats: the path, the offset and the blend are float arithmetic, and
        # HandTarget.from_floats applies the constructor's checks without array round trips.
        # A fixed orientation is normalised once; each frame's target shares its directions.
        if self._fixed_target is not None:
            return self._fixed_target.with_position(self._position_xyz(t))
        n, f = self._orientation_floats(t)
        target = HandTarget.from_floats(self._position_xyz(t), n,
                                        None if self.free_finger else f)
        if self._fixed:
            self._fixed_target = target
        return target


def line(start: npt.ArrayLike, end: npt.ArrayLike, duration: float) -> SplinePath:
    """The shortest path between two points, starting and ending at rest (section 6.1)."""
    return SplinePath(start, end, duration)


class PitchedShake(PartialAnimation):
    """One hand on the shared shake path, its finger pitching with the shake.

    The palm normal stays the contact's (vertical palm); the finger's elevation follows
    ``pitch`` = (lowest, contact, highest) [rad] along the parabola of
    :func:`hs_robot.handshake.model.shake_pitch` in the path's level, in the vertical plane of
    the level finger direction ``level``. Imposing it leaves the arm no free joint, so its elbows
    are where the plan put them.
    """

    def __init__(self, path: ShakePath, normal: npt.ArrayLike, level: npt.ArrayLike,
                 pitch: tuple[float, float, float], offset: npt.ArrayLike | None = None,
                 label: str = "shake", base: npt.ArrayLike | None = None) -> None:
        n = np.asarray(normal, dtype=np.float64)
        f = np.asarray(level, dtype=np.float64)
        low, mid, high = (float(v) for v in pitch)
        start = math.cos(mid) * f + math.sin(mid) * np.array([0.0, 0.0, 1.0])
        super().__init__(path, (n, start), offset=offset, label=label)
        self._shake_path = path
        # shake_pitch(level) = mid + a level + b level^2 (the same parabola, in floats).
        self._mid, self._a, self._b = mid, high - low, 2.0 * (high + low - 2.0 * mid)
        self._n3 = tuple(n.tolist())
        self._f3 = tuple(f.tolist())
        # With the arm's base, the level finger points from it to the hand at every level, as
        # the plan solved it (a shake off vertical moves the hand sideways of the contact's
        # direction, and a 5-joint arm can only point its fingers away from its pan axis).
        self._base = None if base is None else tuple(
            float(v) for v in np.asarray(base, dtype=np.float64).reshape(3)[:2])

    def target(self, t: float) -> HandTarget:
        """The hand target at ``t``, the finger pitched for the path's level."""
        path = self._shake_path
        level = path.level(t)
        pitch = self._mid + (self._a + self._b * level) * level
        c, s = math.cos(pitch), math.sin(pitch)
        pos = self._offset_by(*path.at_level(level))  # the level once: it costs a cosine
        fx, fy, fz = self._f3
        normal = self._n3
        if self._base is not None:
            dx, dy = pos[0] - self._base[0], pos[1] - self._base[1]
            d = math.hypot(dx, dy)
            if d > 1e-9:
                fx, fy = dx / d, dy / d
                normal = (-fy, fx, 0.0)
        return HandTarget.from_floats(pos, normal, (c * fx, c * fy, c * fz + s))
