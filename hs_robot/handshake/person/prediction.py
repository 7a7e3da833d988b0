"""Predicting the person's shake on the operator's side, over the input latency.

A camera-driven pose is 50-100 ms late, and the operator's arm follows it a little later
still: the hand the partner holds shows the person as they were that long ago. A partner that
synchronises with the person can predict over the latency with its own shake, but once the
hands are clasped it cannot lead the hand it holds without pushing the person's arm (docs/hil.md).
The prediction therefore happens where the delay is: :class:`PredictingSource` wraps the
operator source, learns the person's vertical shake from their input with its own
adaptive-frequency oscillator (:mod:`hs_robot.sync.oscillator`) and moves each command by
the shake's predicted change over the latency, so the operator's arm shows the person as they
are *now*::

    offset = clip(A (cos(phi + omega h_w) - cos phi), +-bound),   h_w = q w h

with ``phi``, ``omega``, ``A`` the oscillator's phase (at the command's time stamp),
smoothed frequency and amplitude; ``h`` the latency: the command's age (now minus its time
stamp, the capture time) plus the operator arm's lag behind its targets at the shake's
frequency (:class:`~hs_robot.sync.lag.HarmonicLag`, from :meth:`PredictingSource.observe`;
until it has a figure the delay :class:`~hs_robot.sync.lag.LagEstimator` measures), at most
``max_horizon_s``; ``bound`` at most
``max_offset_fraction`` of ``A`` and ``max_offset_m``; ``w`` the blend weight in [0, 1]; and
``q`` the confidence in the oscillator (:attr:`PredictingSource.confidence`), rising by at
most ``confidence_rate`` per second. The confidence shortens the horizon rather than scaling
the offset, for the same reason as the blend below.
The moved command is the person's input shifted in time along their own shake, within the
stroke their own hand covers; it goes through the same path as every operator command (the
watchdog, the relative Cartesian mapping and its workspace box, the IK controller, the HAL's
clamp :func:`hs_robot.safety.limit_command`).

The blend is in time, not in amplitude: the horizon actually predicted over, ``h_w``, grows
toward ``h`` while the prediction is *wanted* — both characters shake (the partner neither
settled, paused nor holding a lost operator), the oscillator explains the input (its
reconstruction error RMS at most ``lock_error`` of the amplitude) and the shake is at least
``min_amplitude_m`` — and shrinks back to 0 otherwise (a decaying shake, a lock lost), in
either direction by at most ``max_rate`` seconds per second: the arm's shake runs at most
that fraction faster (blending in) or slower (fading out) than the person's, and keeps the
person's amplitude throughout. (Blending the offset's amplitude instead cancels the shake
half-way when ``omega h`` nears pi — at 5 Hz and 90 ms the arm all but stopped, and the
partner took the shake for over.) While the arm does not follow the input (stale input, an
open clutch, a lost operator) the horizon is 0 at once: the arm holds, and the next engage
latches the mapping anew, so no offset ever jumps in.

The offset is the learnt shake's change, added to the input as it is, so an error in the
learnt amplitude comes through multiplied by ``|exp(i omega h) - 1| = 2 sin(omega h / 2)``,
about 2 at 5 Hz over 100 ms: the oscillator learns the amplitude within a sixth of a cycle
(``amplitude_rate`` 6; learnt over half a cycle it lagged the person's fade, and the command
swung wider than the person while they slowed down and kept shaking after they had stopped).
Started from rest far from the person's frequency, it would take one or two cycles to learn
it, slipping meanwhile; the person's first steady half cycle (:mod:`hs_robot.sync.halfcycle`)
seeds it when it is more than 20 % off (:meth:`PredictingSource._acquire`). See docs/hil.md
for what each contributes.

Only hand-pose commands are predicted (a pose stream, the synthetic person); a leader arm's
joint commands pass unchanged.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.config import check_float
from hs_robot.errors import ConfigError
from hs_robot.sync.halfcycle import HalfCycle, HalfCycleConfig
from hs_robot.sync.lag import HarmonicLag, HarmonicLagConfig
from hs_robot.sync.oscillator import (
    ASSIST_MISMATCH,
    ASSIST_WINDOW_S,
    AdaptiveOscillator,
    OscillatorConfig,
)
from hs_robot.teleop.command import OperatorCommand, OperatorSource, WrappedSource

SOURCE = "prediction"
FloatArray = npt.NDArray[np.float64]
_TWO_PI = 2.0 * math.pi
#: Full confidence below this fraction of ``lock_error`` (see
#: :attr:`PredictingSource.confidence`).
FULL_CONFIDENCE = 0.7
#: ``--predict-person`` values.
PREDICT_CHOICES = ("on", "off")


@dataclass(frozen=True)
class PredictionConfig:
    """How the person's shake is predicted over the input latency (SI; at arm scale 1).

    Attributes:
        enabled: predict (hand-pose operators only).
        max_offset_fraction: the offset is at most this fraction of the learned shake
            amplitude, in (0, 2] (2: the person's own stroke, peak to peak).
        max_offset_m: ... and at most this [m], in (0, 0.1].
        max_horizon_s: the latency predicted over is at most this [s], in (0, 0.5].
        max_rate: the horizon predicted over grows or shrinks by at most this many seconds
            per second, in (0, 1] (0.2: the arm's shake at most 20 % faster or slower than the
            person's while it blends in or out).
        lock_error: the prediction is wanted while the oscillator's reconstruction error RMS
            is at most this fraction of its amplitude, in (0, 1].
        min_amplitude_m: ... and the shake's amplitude is at least this [m], in [0, 0.05].
        confidence_rate: the confidence rises by at most this per second, in (0, 100] (it
            falls as the oscillator's error grows: continuously).
        follower_lag: how the operator arm's lag at the shake is measured.
        oscillator: the oscillator that learns the person's vertical input (its frequency
            smoothed over half a cycle: the prediction needs it early in a short shake; its
            amplitude within a sixth of one: the module docstring).
    """

    enabled: bool = True
    max_offset_fraction: float = 2.0
    max_offset_m: float = 0.06
    max_horizon_s: float = 0.25
    max_rate: float = 0.2
    lock_error: float = 0.35
    min_amplitude_m: float = 0.003
    confidence_rate: float = 10.0
    follower_lag: HarmonicLagConfig = field(default_factory=HarmonicLagConfig)
    oscillator: OscillatorConfig = field(default_factory=lambda: OscillatorConfig(
        initial_hz=3.0, smoothing_cycles=0.5, amplitude_rate=6.0))

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(SOURCE, "enabled", f"must be true or false, got {self.enabled!r}")
        check_float(self.max_offset_fraction, SOURCE, "max_offset_fraction", lo=0.0, hi=2.0,
                    lo_open=True)
        check_float(self.max_offset_m, SOURCE, "max_offset_m", lo=0.0, hi=0.1, lo_open=True)
        check_float(self.max_horizon_s, SOURCE, "max_horizon_s", lo=0.0, hi=0.5, lo_open=True)
        check_float(self.max_rate, SOURCE, "max_rate", lo=0.0, hi=1.0, lo_open=True)
        check_float(self.lock_error, SOURCE, "lock_error", lo=0.0, hi=1.0, lo_open=True)
        check_float(self.min_amplitude_m, SOURCE, "min_amplitude_m", lo=0.0, hi=0.05)
        check_float(self.confidence_rate, SOURCE, "confidence_rate", lo=0.0, hi=100.0,
                    lo_open=True)


def parse_predict(value: str, source: str = "--predict-person") -> bool:
    """``on`` or ``off`` as a bool.

    Raises:
        ConfigError: anything else.
    """
    v = value.strip().lower()
    if v not in PREDICT_CHOICES:
        raise ConfigError(source, "value", f"must be on or off, got {value!r}")
    return v == "on"


class PredictingSource(WrappedSource):
    """An operator source whose hand poses show the person's shake ahead by the latency.

    See the module docstring. The operator's arm (:class:`~.operator.OperatorArm`) tells it,
    before each poll, whether the hands are in contact (the oscillator learns from contact on,
    as the partner's), whether the prediction is wanted (both shake), whether the arm follows
    the input, and the arm's lag behind its targets by cross-correlation; after each frame it
    shows it the arm's vertical target and measured hand (:meth:`observe`: the lag at the
    shake).

    Args:
        inner: the operator source (hand poses; joint commands pass unchanged).
        vertical: (3,) the direction in the operator's frame that the mapping turns into the
            world's vertical (the mapping's rotation, transposed, applied to up).
        scale: follower metres per operator metre (the mapping's scale).
        config: the prediction's settings.
        arm_scale: the operator arm's scale (``max_offset_m`` and ``min_amplitude_m`` scale
            with it).
    """

    def __init__(self, inner: OperatorSource, vertical: npt.ArrayLike, scale: float,
                 config: PredictionConfig | None = None, arm_scale: float = 1.0) -> None:
        super().__init__(inner)
        self.config = config or PredictionConfig()
        u = np.asarray(vertical, dtype=np.float64).reshape(3)
        n = float(np.linalg.norm(u))
        if not (math.isfinite(n) and n > 1e-9) or not (math.isfinite(scale) and scale > 0):
            raise ConfigError(SOURCE, "mapping", "needs a vertical direction and a scale > 0")
        self.vertical = u / n
        self.scale = float(scale)
        self.arm_scale = float(arm_scale)
        self.oscillator = AdaptiveOscillator(self.config.oscillator)
        self._history: deque[float] = deque(maxlen=64)
        self._t_last: float | None = None  # the newest command's time stamp [s]
        self._now_last: float | None = None
        self._dt = 0.01
        self._contact = False
        self._wanted = False
        self._following = False
        self._extra_s = 0.0
        ocfg = self.config.oscillator
        #: The operator arm's lag behind its targets at the shake (:meth:`observe`).
        self.harmonic_lag = HarmonicLag(self.config.follower_lag)
        # A turn of the person's hand counts once it came back by the stroke of the smallest
        # shake the prediction acts on (twice ``min_amplitude_m``): above the input's noise.
        self.half_cycle = HalfCycle(HalfCycleConfig(
            min_hz=ocfg.min_hz, max_hz=ocfg.max_hz,
            min_reversal=2.0 * self.config.min_amplitude_m * self.arm_scale))
        #: How many times the first steady half cycle re-seeded the oscillator (0 or 1).
        self.seeds = 0
        self._hw = 0.0  # the blended horizon before the confidence [s]
        #: The blend weight of the newest command, in [0, 1]: the share of the latency it
        #: was predicted over.
        self.weight = 0.0
        #: The latency the newest command was predicted over, ``weight * horizon_s`` [s].
        self.predicted_s = 0.0
        #: The newest command's vertical offset in the world [m] (0 when not predicting).
        self.offset_m = 0.0
        #: The latency of the newest command (its age plus the arm's lag, bounded) [s].
        self.horizon_s = 0.0
        #: The offset before the blend and the bound [m], and the bound [m].
        self.raw_offset_m = 0.0
        self.bound_m = 0.0
        self.peak_abs_offset_m = 0.0
        self.confidence_last = 0.0
        self.bounded = 0
        self.predicted = 0

    def observe(self, target_m: float, measured_m: float) -> None:
        """The arm's vertical target this frame and its measured hand at the frame's start.

        World vertical [m]. While the prediction is wanted (the hands hold each other and
        shake) they give the arm's lag at the shake (:class:`~hs_robot.sync.lag.HarmonicLag`,
        demodulated with the oscillator's phase now).
        """
        osc = self.oscillator
        if not (self._wanted and osc.started) or self._t_last is None or self._now_last is None:
            return
        phase = osc.state.phase_at(self._now_last - self._t_last)
        self.harmonic_lag.add(target_m, measured_m, phase)

    @property
    def follower_lag_s(self) -> float:
        """The operator arm's lag behind its targets [s] that the prediction adds to the age.

        At the shake's frequency (:meth:`observe`) once there is a figure, else the delay
        measured by cross-correlation (:meth:`inform`).
        """
        lag = self.harmonic_lag.lag_s(self.oscillator.state.mean_hz)
        return self._extra_s if lag is None else max(lag, 0.0)

    def inform(self, *, contact: bool, wanted: bool, following: bool, lag_s: float) -> None:
        """This frame's circumstances, before the poll.

        Args:
            contact: the hands are in contact (the oscillator learns from the first contact).
            wanted: both characters shake (the partner neither settled, paused nor holding).
            following: the operator's arm follows the input (live, not stale, clutched, lost).
            lag_s: the operator arm's measured lag behind its targets [s].
        """
        self._contact = contact
        self._wanted = wanted
        self._following = following
        self._extra_s = lag_s if math.isfinite(lag_s) and lag_s > 0 else 0.0
        if not following:  # the arm holds; its next engage latches anew: no jump
            self.weight = 0.0
            self.predicted_s = 0.0
            self._hw = 0.0

    @property
    def locked(self) -> bool:
        """The oscillator explains the person's input (see :attr:`PredictionConfig.lock_error`)."""
        osc = self.oscillator
        if not osc.started:
            return False
        a = osc.state.amplitude
        return a >= self.config.min_amplitude_m * self.arm_scale and \
            osc.error_rms <= self.config.lock_error * a

    @property
    def confidence(self) -> float:
        """How far the oscillator's estimate is trusted, in [0, 1] (continuous in its state).

        1 while its reconstruction error RMS is at most :data:`FULL_CONFIDENCE` of
        ``lock_error`` of the amplitude and the amplitude at least twice ``min_amplitude_m``;
        0 at ``lock_error`` (at the default, where the acquisition aid may re-seed it: its
        phase jump is never applied) or at ``min_amplitude_m``; linear in between.
        """
        osc = self.oscillator
        if not osc.started:
            return 0.0
        cfg = self.config
        a = osc.state.amplitude
        floor = cfg.min_amplitude_m * self.arm_scale
        q_amp = 1.0 if floor <= 0.0 else (a - floor) / floor
        q_lock = 0.0 if a <= 0.0 else (cfg.lock_error - osc.error_rms / a) / (
            (1.0 - FULL_CONFIDENCE) * cfg.lock_error)
        return min(max(min(q_amp, q_lock), 0.0), 1.0)

    def poll(self, now: float) -> OperatorCommand | None:
        """The inner command, its hand moved by the predicted shake over the latency."""
        cmd = self.inner.poll(now)
        elapsed = 0.0 if self._now_last is None else max(now - self._now_last, 0.0)
        self._now_last = now
        if cmd is None or cmd.position is None:
            return cmd
        s = self.scale * float(self.vertical @ cmd.position)  # world vertical [m]
        if self._t_last is not None and cmd.t > self._t_last:
            self._dt = cmd.t - self._t_last
        new = self._t_last is None or cmd.t > self._t_last
        self._t_last = cmd.t if new else self._t_last
        osc = self.oscillator
        if new:
            size = max(8, round(ASSIST_WINDOW_S / self._dt) + 1)
            if self._history.maxlen != size:
                self._history = deque(self._history, maxlen=size)
            self._history.append(s)
            if self._contact:
                if not osc.started:  # a shake may be under way: start from what it was doing
                    osc.start(list(self._history), self._dt)
                else:
                    osc.update(s, self._dt)
                self._acquire(cmd.t, s)
        st = osc.state
        cfg = self.config
        h = min(max(now - cmd.t, 0.0) + self.follower_lag_s, cfg.max_horizon_s)
        self.horizon_s = h
        goal = h if (self._wanted and self._following) else 0.0
        step = cfg.max_rate * elapsed
        hw = self._hw + max(-step, min(step, goal - self._hw))
        hw = min(max(hw, 0.0), h) if self._following else 0.0
        self._hw = hw
        q = min(self.confidence, self.confidence_last + cfg.confidence_rate * elapsed)
        self.confidence_last = q
        # The confidence blends in time too: a half-trusted oscillator predicts over half the
        # horizon (blending the amplitude would cancel the shake half-way when omega h ~ pi).
        hq = q * hw
        self.predicted_s = hq
        self.weight = hq / h if h > 0.0 else 0.0
        raw = 0.0
        if hq > 0.0:
            raw = st.amplitude * (math.cos(st.phase_at(hq)) - math.cos(st.phase))
        self.raw_offset_m = raw
        self.bound_m = min(cfg.max_offset_fraction * st.amplitude,
                           cfg.max_offset_m * self.arm_scale)
        offset = max(-self.bound_m, min(self.bound_m, raw))
        if offset != raw:
            self.bounded += 1
        self.offset_m = offset
        if offset == 0.0:
            return cmd
        self.predicted += 1
        self.peak_abs_offset_m = max(self.peak_abs_offset_m, abs(offset))
        position = cmd.position + (offset / self.scale) * self.vertical
        return OperatorCommand(seq=cmd.seq, t=cmd.t, engaged=cmd.engaged, joints=cmd.joints,
                               position=position, palm_normal=cmd.palm_normal,
                               orientation=cmd.orientation, grip=cmd.grip)

    def _acquire(self, t: float, s: float) -> None:
        """The first steady half cycle of the shake seeds the oscillator if it is far off.

        Started from rest, the oscillator locks the phase within about half a cycle but learns
        a frequency far from its initial one over one or two more, slipping meanwhile; the
        person's first steady half cycle (:mod:`hs_robot.sync.halfcycle`, about 1.4 cycles
        into the shake) gives the frequency within a few per cent. It seeds the oscillator
        when the oscillator is more than the acquisition aid's mismatch (20 %) off it, once;
        after that the oscillator (and its aid) go on alone.
        """
        est = self.half_cycle.add(t, s)
        if est is None or est.half_cycles != 1:
            return
        osc = self.oscillator
        if abs(osc.state.frequency_hz - est.frequency_hz) > ASSIST_MISMATCH * est.frequency_hz:
            osc.seed(est.frequency_hz, est.phase, est.amplitude, est.offset)
            self.seeds += 1

    def summary(self) -> dict[str, Any]:
        """What the prediction did, for the report (SI)."""
        st = self.oscillator.state
        return {"predicted_commands": self.predicted, "bounded_commands": self.bounded,
                "peak_abs_offset_m": self.peak_abs_offset_m,
                "oscillator_hz": st.mean_hz if self.oscillator.started else None,
                "oscillator_amplitude_m": st.amplitude if self.oscillator.started else None,
                "reseeds": self.oscillator.reseeds, "half_cycle_seeds": self.seeds,
                "follower_lag_s": self.follower_lag_s,
                "follower_lag_at_shake_s": self.harmonic_lag.lag_s(st.mean_hz),
                "follower_gain_at_shake": self.harmonic_lag.gain}


def find_source(source: OperatorSource, kind: type[Any]) -> Any:
    """The first source of type ``kind`` in a chain of wrappers (``.inner``), or None."""
    s: Any = source
    for _ in range(16):
        if isinstance(s, kind):
            return s
        s = getattr(s, "inner", None)
        if s is None:
            return None
    return None


__all__ = ["PREDICT_CHOICES", "PredictingSource", "PredictionConfig", "find_source",
           "parse_predict"]
