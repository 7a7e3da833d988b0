"""Operator hand motions as pure functions of time, for the reference sender, tests and demos.

A :class:`Pattern` maps time since its start [s] to a :class:`PatternSample` (hand position [m],
grip closure, clutch, a phase label). Positions are relative to a ``centre`` [m], by default the
centre of the default arm's workspace box (:func:`default_centre`), so a stream of them fits the
default arm. The Cartesian mapping is relative, so a follower follows the motion wherever it
starts.

- ``circle``: a circle in the vertical plane facing the arm (y-z).
- ``line``: back and forth along y.
- ``shake``: up and down (a bare handshake stroke).
- ``human-shake``: the synthetic person: rest, reach with human timing, grasp, a decaying
  sinusoidal shake with an optional frequency change, release, withdraw (:class:`HumanShake`).
- a recording's hand path (:class:`RecordedPath`).

Periodic patterns start at the centre and grow to full amplitude over their first second, so
their start is smooth too. :func:`parse_pattern` reads ``"human-shake[hz=3,amp_mm=40]"``.
"""

from __future__ import annotations

import abc
import functools
import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.errors import ConfigError
from hs_robot.paths import min_jerk
from hs_robot.teleop.workspace import WorkspaceBox

FloatArray = npt.NDArray[np.float64]
Vec3 = tuple[float, float, float]

#: Time over which periodic patterns grow to full amplitude [s].
ONSET_S = 1.0

# Human handshake timing (Frontiers in Robotics and AI 2022, doi 10.3389/frobt.2022.758519):
# reach about 0.9 s, return about 0.75 s; the grip closes before and opens after the shake.
HUMAN_REACH_S = 0.9
HUMAN_RETURN_S = 0.75
HUMAN_GRASP_S = 0.3
HUMAN_RELEASE_S = 0.35
#: Rest before the reach and after the withdrawal [s].
HUMAN_REST_S = 0.5
#: Shake frequency range people use, about 1.5-5 Hz (Melnyk et al., IEEE/ASME AIM 2014);
#: the synthetic person accepts a little more on either side.
SHAKE_HZ_RANGE = (0.5, 8.0)


class PatternSample(NamedTuple):
    """The operator's hand at one time.

    Attributes:
        position: (3,) hand position [m].
        grip: closure 0 (open) .. 1 (closed), or None (the pattern does not grip).
        engaged: the clutch.
        phase: what the hand is doing (``"move"``, or the synthetic person's phase).
    """

    position: FloatArray
    grip: float | None
    engaged: bool
    phase: str


@functools.cache
def _default_centre() -> Vec3:
    c = WorkspaceBox.for_arm(ArmModel.default()).centre
    return (float(c[0]), float(c[1]), float(c[2]))


def default_centre() -> FloatArray:
    """(3,) the centre of the default arm's workspace box, in its base frame [m]."""
    return np.array(_default_centre())


def _vec3(v: Any, name: str, src: str) -> Vec3:
    try:
        a = [float(x) for x in v]
    except (TypeError, ValueError):
        raise ConfigError(src, name, f"must be 3 numbers [m], got {v!r}") from None
    if len(a) != 3 or not all(math.isfinite(x) and abs(x) <= 10.0 for x in a):
        raise ConfigError(src, name, f"must be 3 finite numbers within ±10 m, got {v!r}")
    return (a[0], a[1], a[2])


def _check(src: str, name: str, v: float, lo: float, hi: float, lo_open: bool = False) -> None:
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and \
        v <= hi and (v > lo if lo_open else v >= lo)
    if not ok:
        left = "(" if lo_open else "["
        raise ConfigError(src, name, f"must be finite and in {left}{lo:g}, {hi:g}], got {v!r}")


def _onset(t: float) -> float:
    return min_jerk(t / ONSET_S)


class Pattern(abc.ABC):
    """A hand motion: a pure function of the time since its start."""

    #: The pattern's name (as :func:`parse_pattern` reads it).
    name: str = ""

    @property
    @abc.abstractmethod
    def duration_s(self) -> float:
        """The natural length [s]; ``math.inf`` for periodic patterns."""

    @abc.abstractmethod
    def __call__(self, t: float) -> PatternSample:
        """The hand at ``t`` [s] after the start (before 0: as at 0)."""


@dataclass(frozen=True)
class Circle(Pattern):
    """A circle in the vertical y-z plane, counter-clockwise seen from the arm.

    Attributes:
        centre: (3,) [m]. radius_m: (0, 0.2]. hz: revolutions per second, (0, 5].
    """

    centre: Vec3 = field(default_factory=_default_centre)
    radius_m: float = 0.04
    hz: float = 0.5
    name = "circle"

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _vec3(self.centre, "centre", self.name))
        _check(self.name, "radius_m", self.radius_m, 0.0, 0.2, lo_open=True)
        _check(self.name, "hz", self.hz, 0.0, 5.0, lo_open=True)

    @property
    def duration_s(self) -> float:
        """``math.inf``: the pattern is periodic."""
        return math.inf

    def __call__(self, t: float) -> PatternSample:
        """The hand at ``t`` [s]: from the centre, spiralling out onto the circle over the onset."""
        t = max(t, 0.0)
        r = self.radius_m * _onset(t)
        a = 2 * math.pi * self.hz * t
        cx, cy, cz = self.centre
        # Starts at the centre and spirals out onto the circle about it.
        pos = np.array([cx, cy + r * math.sin(a), cz - r * math.cos(a)])
        return PatternSample(pos, None, True, "move")


@dataclass(frozen=True)
class Line(Pattern):
    """Back and forth along y (the arm's left-right), a sinusoid.

    Attributes:
        centre: (3,) [m]. amp_m: half the stroke, (0, 0.2]. hz: strokes per second, (0, 5].
    """

    centre: Vec3 = field(default_factory=_default_centre)
    amp_m: float = 0.05
    hz: float = 0.5
    name = "line"

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _vec3(self.centre, "centre", self.name))
        _check(self.name, "amp_m", self.amp_m, 0.0, 0.2, lo_open=True)
        _check(self.name, "hz", self.hz, 0.0, 5.0, lo_open=True)

    @property
    def duration_s(self) -> float:
        """``math.inf``: the pattern is periodic."""
        return math.inf

    def __call__(self, t: float) -> PatternSample:
        """The hand at ``t`` [s], offset along y; the stroke grows from 0 over the onset."""
        t = max(t, 0.0)
        y = self.amp_m * _onset(t) * math.sin(2 * math.pi * self.hz * t)
        cx, cy, cz = self.centre
        return PatternSample(np.array([cx, cy + y, cz]), None, True, "move")


@dataclass(frozen=True)
class Shake(Pattern):
    """Up and down along z, a sinusoid: a handshake's stroke without the approach.

    Attributes:
        centre: (3,) [m]. amp_m: half the stroke, (0, 0.1]. hz: (0, 8].
    """

    centre: Vec3 = field(default_factory=_default_centre)
    amp_m: float = 0.02
    hz: float = 2.0
    name = "shake"

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _vec3(self.centre, "centre", self.name))
        _check(self.name, "amp_m", self.amp_m, 0.0, 0.1, lo_open=True)
        _check(self.name, "hz", self.hz, 0.0, SHAKE_HZ_RANGE[1], lo_open=True)

    @property
    def duration_s(self) -> float:
        """``math.inf``: the pattern is periodic."""
        return math.inf

    def __call__(self, t: float) -> PatternSample:
        """The hand at ``t`` [s], offset along z; the stroke grows from 0 over the onset."""
        t = max(t, 0.0)
        z = self.amp_m * _onset(t) * math.sin(2 * math.pi * self.hz * t)
        cx, cy, cz = self.centre
        return PatternSample(np.array([cx, cy, cz + z]), None, True, "move")


def _smoothstep_integral(u: float) -> float:
    """Integral of the smoothstep 3u^2 - 2u^3 from 0 to u (u clipped into [0, 1], linear after)."""
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 0.5 + (u - 1.0)
    return u ** 3 - 0.5 * u ** 4


@dataclass(frozen=True)
class HumanShake(Pattern):
    """A synthetic person shaking hands (issue 11 §3): a pure, seeded function of time.

    Timeline (person time ``tau = t - delay``): rest ``rest_s`` (0.5 s) at
    ``centre - reach/2 * direction``;
    reach 0.9 s (minimum jerk) to ``centre + reach/2 * direction``, the contact; grasp 0.3 s
    (grip closes); shake: vertical ``A(u) sin(phi(u))`` for ``cycles`` cycles, at ``hz`` for the
    first half, then the frequency moves smoothly over one cycle to ``hz * (1 + chirp)``; the
    amplitude grows over the first half cycle, decays exponentially to ``decay`` of ``amp_mm`` by
    the end and fades out over the last half cycle; release 0.35 s (grip opens); withdraw 0.75 s
    back to rest; rest 0.5 s. Timing after Frontiers in Robotics and AI 2022
    (doi 10.3389/frobt.2022.758519); shake frequencies after Melnyk et al. (IEEE/ASME AIM 2014).

    Noise: Gaussian, ``noise_mm`` standard deviation per axis at 10 ms knots, linearly
    interpolated, from ``seed``: the same parameters give the same motion. Delay: the output at
    ``t`` is the person at ``t - delay_ms`` (a camera-driven pose is 50-100 ms late); until then
    the person rests.

    Attributes:
        hz: shake frequency at the start [Hz], in [0.5, 8] (people: 1.5-5).
        amp_mm: shake amplitude (half the stroke) at the start [mm], in [0, 100].
        chirp: relative frequency change mid-shake, in [-0.9, 2]; the final frequency
            ``hz * (1 + chirp)`` must also be in [0.5, 8] Hz.
        noise_mm: position noise per axis [mm], in [0, 20].
        delay_ms: input delay [ms], in [0, 1000].
        seed: noise seed, >= 0.
        cycles: shake cycles, in [1, 50].
        decay: amplitude at the end of the shake relative to the start, in (0, 1].
        reach_mm: how far the hand travels forward [mm], in [0, 300].
        rest_s: how long the person rests before reaching [s], in [0, 30] (e.g. while a
            follower engages).
        centre: (3,) the middle of the reach [m].
        direction: (3,) the reach direction (normalised); default +x, toward the partner.
    """

    hz: float = 3.0
    amp_mm: float = 40.0
    chirp: float = 0.0
    noise_mm: float = 0.0
    delay_ms: float = 0.0
    seed: int = 0
    cycles: float = 6.0
    decay: float = 0.5
    reach_mm: float = 100.0
    rest_s: float = HUMAN_REST_S
    centre: Vec3 = field(default_factory=_default_centre)
    direction: Vec3 = (1.0, 0.0, 0.0)
    _noise: FloatArray = field(init=False, repr=False, compare=False)
    name = "human-shake"

    def __post_init__(self) -> None:
        src = self.name
        lo, hi = SHAKE_HZ_RANGE
        _check(src, "hz", self.hz, lo, hi)
        _check(src, "amp_mm", self.amp_mm, 0.0, 100.0)
        _check(src, "chirp", self.chirp, -0.9, 2.0)
        f2 = self.hz * (1.0 + self.chirp)
        if not lo <= f2 <= hi:
            raise ConfigError(src, "chirp", f"the final frequency hz * (1 + chirp) = {f2:.3g} Hz "
                              f"must be in [{lo:g}, {hi:g}] Hz")
        _check(src, "noise_mm", self.noise_mm, 0.0, 20.0)
        _check(src, "delay_ms", self.delay_ms, 0.0, 1000.0)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(src, "seed", f"must be an integer >= 0, got {self.seed!r}")
        _check(src, "cycles", self.cycles, 1.0, 50.0)
        _check(src, "decay", self.decay, 0.0, 1.0, lo_open=True)
        _check(src, "reach_mm", self.reach_mm, 0.0, 300.0)
        _check(src, "rest_s", self.rest_s, 0.0, 30.0)
        object.__setattr__(self, "centre", _vec3(self.centre, "centre", src))
        d = np.array(_vec3(self.direction, "direction", src))
        norm = float(np.linalg.norm(d))
        if norm < 1e-9:
            raise ConfigError(src, "direction", "must be a non-zero vector")
        object.__setattr__(self, "direction", tuple(float(c) for c in d / norm))
        knots = math.ceil((self.duration_s + 1.0) / _NOISE_KNOT_S) + 2
        noise = np.random.default_rng(self.seed).normal(0.0, self.noise_mm * 1e-3, (knots, 3))
        noise.setflags(write=False)
        object.__setattr__(self, "_noise", noise)

    # --- timeline (person time) ---------------------------------------------------------
    @property
    def final_hz(self) -> float:
        """The frequency after the change [Hz]."""
        return self.hz * (1.0 + self.chirp)

    @property
    def _chirp_start_s(self) -> float:
        return 0.5 * self.cycles / self.hz  # half the cycles at the first frequency

    def _cycles_at(self, u: float) -> float:
        """Cycles completed ``u`` s into the shake (the integral of the frequency)."""
        u1, w = self._chirp_start_s, 1.0 / self.hz
        return self.hz * u + (self.final_hz - self.hz) * w * _smoothstep_integral((u - u1) / w)

    @functools.cached_property
    def shake_duration_s(self) -> float:
        """How long the shake lasts [s] (until ``cycles`` cycles are done)."""
        lo, hi = 0.0, 4.0 * self.cycles / min(self.hz, self.final_hz) + 1.0
        for _ in range(80):  # bisection: the cycle count grows monotonically
            mid = 0.5 * (lo + hi)
            if self._cycles_at(mid) < self.cycles:
                lo = mid
            else:
                hi = mid
        return hi

    @functools.cached_property
    def segments(self) -> dict[str, tuple[float, float]]:
        """Phase -> (start, end) in output time [s] (delay included)."""
        d = self.delay_ms * 1e-3
        out: dict[str, tuple[float, float]] = {}
        t = d
        for phase, length in (("rest", self.rest_s), ("reach", HUMAN_REACH_S),
                              ("grasp", HUMAN_GRASP_S), ("shake", self.shake_duration_s),
                              ("release", HUMAN_RELEASE_S), ("withdraw", HUMAN_RETURN_S),
                              ("done", HUMAN_REST_S)):
            out[phase] = (t, t + length)
            t += length
        return out

    @property
    def duration_s(self) -> float:
        """The whole handshake [s]: delay, rest, reach, grasp, shake, release, withdraw, rest."""
        return self.segments["done"][1]

    def frequency_at(self, t: float) -> float:
        """The shake's instantaneous frequency at output time ``t`` [Hz] (0 outside the shake)."""
        s0, s1 = self.segments["shake"]
        if not s0 <= t <= s1:
            return 0.0
        u, u1, w = t - s0, self._chirp_start_s, 1.0 / self.hz
        x = min(max((u - u1) / w, 0.0), 1.0)
        return self.hz + (self.final_hz - self.hz) * (3 * x * x - 2 * x ** 3)

    def _shake_offset(self, u: float) -> float:
        """Vertical offset ``u`` s into the shake [m]."""
        t_end = self.shake_duration_s
        if u <= 0.0 or u >= t_end:
            return 0.0
        amp = self.amp_mm * 1e-3 * math.pow(self.decay, u / t_end)
        amp *= min_jerk(u * 2.0 * self.hz)  # grows over the first half cycle
        amp *= min_jerk((t_end - u) * 2.0 * self.final_hz)  # fades over the last
        return amp * math.sin(2 * math.pi * self._cycles_at(u))

    def _noise_at(self, t: float) -> FloatArray:
        x = max(t, 0.0) / _NOISE_KNOT_S
        i = min(int(x), self._noise.shape[0] - 2)
        f = min(x - i, 1.0)
        out: FloatArray = (1.0 - f) * self._noise[i] + f * self._noise[i + 1]
        return out

    def __call__(self, t: float) -> PatternSample:
        """The person's hand, grip and phase at ``t`` [s] (noise added when ``noise_mm`` > 0).

        Before the delay ends the hand is at rest; after the last phase it rests again.
        """
        seg = self.segments
        c = np.array(self.centre)
        half = 0.5 * self.reach_mm * 1e-3 * np.array(self.direction)
        rest, contact = c - half, c + half
        grip = 0.0
        dz = 0.0
        if t < seg["reach"][0]:
            phase, pos = "rest", rest
        elif t < seg["grasp"][0]:
            s0, s1 = seg["reach"]
            phase, pos = "reach", rest + min_jerk((t - s0) / (s1 - s0)) * (contact - rest)
        elif t < seg["shake"][0]:
            s0, s1 = seg["grasp"]
            phase, pos, grip = "grasp", contact, min_jerk((t - s0) / (s1 - s0))
        elif t < seg["release"][0]:
            phase, pos, grip = "shake", contact, 1.0
            dz = self._shake_offset(t - seg["shake"][0])
        elif t < seg["withdraw"][0]:
            s0, s1 = seg["release"]
            phase, pos, grip = "release", contact, 1.0 - min_jerk((t - s0) / (s1 - s0))
        elif t < seg["done"][0]:
            s0, s1 = seg["withdraw"]
            phase, pos = "withdraw", contact + min_jerk((t - s0) / (s1 - s0)) * (rest - contact)
        else:
            phase, pos = "done", rest
        out = pos + np.array([0.0, 0.0, dz])
        if self.noise_mm > 0.0:
            out = out + self._noise_at(t)
        # min_jerk may overshoot 1 by an ulp: a closure just below 0 is refused downstream.
        return PatternSample(out, min(max(grip, 0.0), 1.0), True, phase)


#: Spacing of the synthetic person's noise knots [s].
_NOISE_KNOT_S = 0.01


@dataclass(frozen=True)
class RecordedPath(Pattern):
    """A recorded hand path, played back by linear interpolation.

    Attributes:
        t: (F,) frame times [s], strictly increasing (played from the first).
        positions: (F, 3) hand positions [m].
        source: where it came from (for messages).
    """

    t: FloatArray
    positions: FloatArray
    source: str = "recording"
    name = "recording"

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=np.float64).reshape(-1)
        p = np.array(self.positions, dtype=np.float64)
        if t.shape[0] < 2:
            raise ConfigError(self.source, "t", f"needs at least 2 frames, got {t.shape[0]}")
        if p.shape != (t.shape[0], 3):
            raise ConfigError(self.source, "hand_m", f"must have shape ({t.shape[0]}, 3), got "
                              f"{p.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise ConfigError(self.source, "hand_m", "non-finite values")
        if not np.all(np.diff(t) > 0):
            raise ConfigError(self.source, "t", "must be strictly increasing")
        t = t - t[0]
        t.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "positions", p)

    @classmethod
    def from_recording(cls, data: Mapping[str, npt.NDArray[Any]], arm: str | None = None,
                       source: str = "recording") -> RecordedPath:
        """The measured hand path of one arm of a run's recording (``t``, ``<arm>/hand_m``).

        Args:
            data: the recording (:func:`hs_robot.recording.load_recording`).
            arm: which arm; None for the first in ``arms``.
            source: where the recording came from (for messages).

        Raises:
            ConfigError: naming ``source``, for a recording without that arm's hand path.
        """
        arms = [str(a) for a in np.asarray(data.get("arms", [])).tolist()]
        if not arms:
            raise ConfigError(source, "arms", "missing from recording")
        name = arms[0] if arm is None else arm
        if name not in arms:
            raise ConfigError(source, "--arm", f"no arm {name!r} in the recording; valid: {arms}")
        key = f"{name}/hand_m"
        if key not in data:
            raise ConfigError(source, key, "missing from recording")
        return cls(t=np.asarray(data["t"]), positions=np.asarray(data[key]), source=source)

    @property
    def duration_s(self) -> float:
        """The recording's length [s] (from its first frame)."""
        return float(self.t[-1])

    def __call__(self, t: float) -> PatternSample:
        """The hand at ``t`` [s], interpolated; before the start and after the end: held."""
        tt = min(max(t, 0.0), float(self.t[-1]))
        pos = np.array([np.interp(tt, self.t, self.positions[:, k]) for k in range(3)])
        return PatternSample(pos, None, True, "move")


_PATTERNS: dict[str, type[Pattern]] = {
    "circle": Circle, "line": Line, "shake": Shake, "human-shake": HumanShake,
}
_INT_PARAMS = {"seed"}
_VECTOR_PARAMS = {"centre", "direction"}  # not settable inside the brackets


def pattern_names() -> list[str]:
    """The names :func:`parse_pattern` knows."""
    return sorted(_PATTERNS)


def _params_of(cls: type[Pattern]) -> list[str]:
    return [p for p in inspect.signature(cls).parameters if p not in _VECTOR_PARAMS]


def split_spec(spec: str, source: str) -> tuple[str, dict[str, str]]:
    """``"NAME[k=v,...]"`` -> (``NAME``, {k: v}) with the values as text.

    Raises:
        ConfigError: not ``NAME`` or ``NAME[key=value,...]``, or an item without ``=``.
    """
    text = spec.strip()
    name, params_text = text, ""
    if "[" in text:
        if not text.endswith("]"):
            raise ConfigError(source, "value", f"must be NAME or NAME[key=value,...], got {spec!r}")
        name, params_text = text[:-1].split("[", 1)
    params: dict[str, str] = {}
    for item in (p.strip() for p in params_text.split(",") if p.strip()):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(source, item, "must be key=value")
        params[key.strip()] = value.strip()
    return name.strip(), params


def spec_numbers(name: str, params: Mapping[str, str], valid: list[str], source: str, *,
                 ints: frozenset[str] | set[str] = frozenset()) -> dict[str, int | float]:
    """The numeric values of a spec's parameters, refusing names not in ``valid``.

    Raises:
        ConfigError: an unknown parameter (naming the valid ones) or a value that is not a number.
    """
    out: dict[str, int | float] = {}
    for key, value in params.items():
        if key not in valid:
            raise ConfigError(source, key, f"unknown parameter of {name}; valid: {valid}")
        try:
            out[key] = int(value) if key in ints else float(value)
        except ValueError:
            raise ConfigError(source, key, f"{value!r} is not a number") from None
    return out


def parse_pattern(spec: str, *, centre: npt.ArrayLike | None = None,
                  hz: float | None = None, source: str = "--pattern") -> Pattern:
    """A pattern from ``"NAME"`` or ``"NAME[key=value,...]"``.

    Args:
        spec: e.g. ``"circle"``, ``"human-shake[hz=2,chirp=0.3,seed=4]"``.
        centre: (3,) overrides the default centre [m].
        hz: overrides the frequency (``--hz``); a ``hz=`` inside the brackets wins over it.
        source: what to name in errors.

    Raises:
        ConfigError: an unknown pattern or parameter, a value that is not a number, or a value
            out of its range (the message names the parameter and the range).
    """
    name, params = split_spec(spec, source)
    if name not in _PATTERNS:
        raise ConfigError(source, "name", f"unknown pattern {name!r}; valid: {pattern_names()}")
    cls = _PATTERNS[name]
    kwargs: dict[str, Any] = {}
    if hz is not None:
        kwargs["hz"] = hz
    kwargs.update(spec_numbers(name, params, _params_of(cls), source, ints=_INT_PARAMS))
    if centre is not None:
        kwargs["centre"] = tuple(float(c) for c in np.asarray(centre, dtype=np.float64)
                                 .reshape(-1))
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(source, f"{name}.{exc.field}", exc.problem) from None
