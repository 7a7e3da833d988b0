"""Offline phase analysis of recorded rhythmic motion: band-pass, Hilbert phase, synchrony.

:func:`analytic` band-passes a uniformly sampled signal (a zero-phase Butterworth filter,
``scipy.signal.sosfiltfilt``, so no lag is added) and takes its analytic signal
(``scipy.signal.hilbert``): the instantaneous phase, envelope and frequency. The phase of two
such signals gives their relative phase, and the phase-locking value
``PLV = |mean(exp(i (phi_a - phi_b)))|`` (1: a constant relative phase; 0: none).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class Analytic(NamedTuple):
    """A signal's analytic view, per sample.

    Attributes:
        phase: (F,) unwrapped instantaneous phase [rad] (cosine convention: the band-passed
            signal is ``envelope * cos(phase)``).
        envelope: (F,) instantaneous amplitude, in the signal's unit.
        frequency_hz: (F,) instantaneous frequency [Hz], the phase's derivative smoothed over
            ``smooth_s``.
        filtered: (F,) the band-passed signal.
    """

    phase: FloatArray
    envelope: FloatArray
    frequency_hz: FloatArray
    filtered: FloatArray


def dominant_hz(x: npt.ArrayLike, rate_hz: float, band: tuple[float, float] = (0.5, 10.0)
                ) -> float | None:
    """The frequency of the largest spectral peak of ``x`` inside ``band`` [Hz].

    None for a signal too short or without motion.
    """
    a = np.asarray(x, dtype=np.float64)
    if a.size < 8 or float(np.std(a)) == 0.0:
        return None
    a = (a - a.mean()) * np.hanning(a.size)
    n = int(2 ** math.ceil(math.log2(a.size * 8)))  # zero-padded: a finer frequency grid
    spec = np.abs(np.fft.rfft(a, n))
    f = np.fft.rfftfreq(n, 1.0 / rate_hz)
    inside = (f >= band[0]) & (f <= band[1])
    if not np.any(inside):
        return None
    return float(f[inside][int(np.argmax(spec[inside]))])


def analytic(x: npt.ArrayLike, rate_hz: float, band: tuple[float, float],
             smooth_s: float = 0.0) -> Analytic:
    """Band-pass ``x`` (sampled at ``rate_hz``) to ``band`` [Hz] and take its analytic signal.

    Raises:
        ValueError: a band that is not inside (0, rate/2), or fewer than 16 samples.
    """
    from scipy.signal import butter, hilbert, sosfiltfilt

    a = np.asarray(x, dtype=np.float64)
    lo, hi = band
    nyq = 0.5 * rate_hz
    if not (0.0 < lo < hi < nyq):
        raise ValueError(f"band {band} Hz must lie inside (0, {nyq:g}) Hz")
    if a.size < 16:
        raise ValueError(f"need at least 16 samples, got {a.size}")
    sos = butter(2, [lo / nyq, hi / nyq], btype="bandpass", output="sos")
    pad = min(a.size - 1, 3 * max(1, round(rate_hz / lo)))
    filtered = sosfiltfilt(sos, a - a.mean(), padlen=pad)
    z = hilbert(filtered)
    phase = np.unwrap(np.angle(z))
    freq = np.gradient(phase) * rate_hz / (2.0 * math.pi)
    k = max(1, round(smooth_s * rate_hz))
    if k > 1:
        freq = np.convolve(freq, np.ones(k) / k, mode="same")
    return Analytic(phase, np.abs(z), freq, filtered)


def wrap(angle: npt.ArrayLike) -> FloatArray:
    """Angles wrapped into [-pi, pi) [rad]."""
    out: FloatArray = (np.asarray(angle, dtype=np.float64) + math.pi) % (2.0 * math.pi) - math.pi
    return out


def plv(relative_phase: npt.ArrayLike) -> float | None:
    """The phase-locking value of a series of relative phases [rad] (None when empty)."""
    a = np.asarray(relative_phase, dtype=np.float64)
    if a.size == 0:
        return None
    return float(np.abs(np.mean(np.exp(1j * a))))


__all__ = ["Analytic", "analytic", "dominant_hz", "plv", "wrap"]
