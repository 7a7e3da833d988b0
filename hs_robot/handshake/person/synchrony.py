"""How well the partner shook with the person: the report's ``synchrony`` section.

Computed from the recording, offline, with Hilbert phases.
Both hands' vertical motion (the measured grip anchors, ``<arm>/hand_m``) is band-passed around
the person's shake frequency (the spectral peak over the shake, the band from half to twice it,
zero-phase) and turned into instantaneous phase, envelope and frequency
(:func:`hs_robot.sync.phase.analytic`). The figures:

- the **shake** is the frames in which both characters are in a shake phase (contact); the
  **main shake** is the part of it in which both hands' envelopes are at least 30 % of their
  peaks (without the onset and the fade-out), less half the frequencies' averaging window at
  each end;
- **lock**: from the later of the contact and the person's shake onset (envelope at 25 % of
  its peak), the first instant from which the relative phase stays within
  :data:`LOCK_TOLERANCE_DEG` for one whole cycle of the person's; ``lock_s`` is the time to it,
  ``lock_cycles`` the person's cycles meanwhile (None: no lock);
- over the main shake from the lock on (``locked``; without a lock, over the whole main
  shake, so a partner that does not lock shows how far it drifts): ``phase_rms_deg`` (the
  relative phase's RMS about zero: in phase is the aim, so a constant lead or lag counts),
  ``plv`` (the phase-locking value),
  ``freq_error_hz`` (mean absolute difference of the instantaneous frequencies, each averaged
  over :data:`FREQUENCY_WINDOW_CYCLES` of the person's cycles: a chirp's change is tracked at
  that resolution), ``person_hz`` and ``partner_hz`` (each phase's least-squares slope over
  the stretch: the locked frequencies), ``separation_mm`` {mean, max}
  (how far the partner's hand moves from where it sits relative to the person's: the
  deviation of the vector between the hands from its mean, so the partner moving *with* the
  person scores 0 whatever the palm offset);
- ``reaction_ms``: from the invitation to the partner's hand having moved 2 mm;
- ``duration_s``: from the invitation until the partner is back in neutral.

The phase figures are against what the partner synchronised with (``reference``, its
``sync_to``): the hand it holds (the operator arm's measured hand), or the person's own input
(the operator's hand targets less the prediction's offset, each placed at the time the person
did it: the frame's time less the input's age), which differs from the hand by the operator
path's latency (an input delay, the follower's lag) less what the prediction on the operator's
side made up for. ``versus`` gives the relative phase's RMS, PLV and mean lag against both;
the separation is always between the hands.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.handshake.phases import shake_mask
from hs_robot.sync.phase import Analytic, analytic, dominant_hz, plv, wrap

Arrays = Mapping[str, npt.NDArray[Any]]
FloatArray = npt.NDArray[np.float64]
#: The relative phase must stay within this for a cycle to count as locked [deg].
LOCK_TOLERANCE_DEG = 30.0
#: The main shake: the person's envelope at least this fraction of its peak.
MAIN_FRACTION = 0.3
#: The person's shake onset: the envelope reaches this fraction of its peak.
ONSET_FRACTION = 0.25
#: Instantaneous frequencies are averaged over this many of the person's cycles.
FREQUENCY_WINDOW_CYCLES = 2.0
#: The partner's hand counts as moving once this far from where it was [m] (at scale 1).
REACTION_MOVE_M = 0.002
#: What the partner may synchronise with: the hand it holds, or the person's own input.
REFERENCES = ("hand", "person")
KEYS = ("lock_cycles", "lock_s", "freq_error_hz", "phase_rms_deg", "plv", "separation_mm",
        "reaction_ms", "duration_s", "person_hz", "partner_hz")


def empty_synchrony(reference: str = "hand") -> dict[str, Any]:
    """Every key, with no figure (no shake happened)."""
    out: dict[str, Any] = {k: None for k in KEYS}
    out["separation_mm"] = {"mean": None, "max": None}
    out["reference"] = reference
    out["versus"] = {r: {"phase_rms_deg": None, "plv": None, "lag_ms": None}
                     for r in REFERENCES}
    out["shake_s"] = 0.0
    out["locked"] = False
    out["lock_tolerance_deg"] = LOCK_TOLERANCE_DEG
    return out


def synchrony(rec: Arrays, person: str, partner: str, *, t_invite: float | None,
              t_neutral: float | None, scale: float = 1.0, reference: str = "hand"
              ) -> dict[str, Any]:
    """The ``synchrony`` section of a person-and-partner run (see the module docstring).

    Args:
        rec: the recording.
        person: the person's arm's name.
        partner: the partner's arm's name.
        t_invite: when the person's approach was read as an invitation [s] (None: never).
        t_neutral: when the partner was back in neutral [s] (None: never).
        scale: the partner's arm scale (the reaction's 2 mm scale with it).
        reference: what the partner synchronised with, ``hand`` or ``person``: the main
            figures are against it.
    """
    if reference not in REFERENCES:
        raise ValueError(f"reference must be one of {REFERENCES}, got {reference!r}")
    out = empty_synchrony(reference)
    t = np.asarray(rec["t"], dtype=np.float64)
    if t.size < 2:
        return out
    dt = float(np.median(np.diff(t)))
    rate = 1.0 / dt
    hp = np.asarray(rec[f"{partner}/hand_m"], dtype=np.float64)
    ho = np.asarray(rec[f"{person}/hand_m"], dtype=np.float64)
    out["reaction_ms"] = _reaction_ms(t, hp, t_invite, REACTION_MOVE_M * scale)
    if t_invite is not None:
        end = t_neutral if t_neutral is not None else float(t[-1])
        out["duration_s"] = end - t_invite
    shake = shake_mask(rec[f"{person}/phase"], rec[f"{partner}/phase"])
    idx = np.flatnonzero(shake)
    out["shake_s"] = idx.size * dt
    zo, zp = ho[:, 2], hp[:, 2]
    f0 = dominant_hz(zo[idx], rate) if idx.size else None
    if f0 is None or idx.size * dt * f0 < 1.5 or t.size < 32:
        return out
    band = (0.5 * f0, min(2.0 * f0, 0.45 * rate))
    smooth = FREQUENCY_WINDOW_CYCLES / f0
    refs = {"hand": analytic(zo, rate, band, smooth)}
    zi = _person_input(rec, t)
    if zi is not None:
        refs["person"] = analytic(zi, rate, band, smooth)
    ap = analytic(zp, rate, band, smooth)
    ao = refs.get(reference)
    if ao is None:
        return out
    rel = wrap(ap.phase - ao.phase)
    env = refs["hand"].envelope
    peak = float(env[idx].max())
    main = shake & (env >= MAIN_FRACTION * peak) \
        & (ap.envelope >= MAIN_FRACTION * float(ap.envelope[idx].max()))
    main = _erode(main, round(0.5 * smooth * rate))  # the frequencies' window inside it
    onset = np.flatnonzero(env >= ONSET_FRACTION * peak)
    k0 = int(idx[0])
    if onset.size:
        k0 = max(k0, int(onset[0]))
    lock = _lock_index(rel, ao.frequency_hz, shake, k0, rate)
    after = main.copy()
    if lock is not None:
        out["lock_s"] = float(t[lock] - t[k0])
        out["lock_cycles"] = float((ao.phase[lock] - ao.phase[k0]) / (2.0 * math.pi))
        after[:lock] = False
    sel = np.flatnonzero(after)
    if sel.size < 2:
        return out
    for name, ref in refs.items():
        out["versus"][name] = _versus(ap, ref, sel)
    out["locked"] = lock is not None
    out["phase_rms_deg"] = out["versus"][reference]["phase_rms_deg"]
    out["plv"] = out["versus"][reference]["plv"]
    out["freq_error_hz"] = float(np.mean(np.abs(ap.frequency_hz[sel] - ao.frequency_hz[sel])))
    if float(t[sel[-1]] - t[sel[0]]) > 0:
        out["person_hz"] = _slope_hz(t[sel], ao.phase[sel])
        out["partner_hz"] = _slope_hz(t[sel], ap.phase[sel])
    r = hp[sel] - ho[sel]
    sep = np.linalg.norm(r - r.mean(axis=0), axis=1) * 1e3
    out["separation_mm"] = {"mean": float(sep.mean()), "max": float(sep.max())}
    return out


def _erode(mask: npt.NDArray[np.bool_], k: int) -> npt.NDArray[np.bool_]:
    """``mask`` less ``k`` samples at both ends of each of its runs."""
    if k <= 0:
        return mask
    width = 2 * k + 1
    full = np.convolve(mask.astype(np.float64), np.ones(width), mode="same")
    out: npt.NDArray[np.bool_] = mask & (full >= width - 0.5)
    return out


def _slope_hz(t: FloatArray, phase: FloatArray) -> float:
    """The frequency of a phase over a stretch [Hz]: its least-squares slope over 2 pi."""
    tc = t - t.mean()
    return float(tc @ (phase - phase.mean()) / (tc @ tc)) / (2.0 * math.pi)


def _reaction_ms(t: FloatArray, hand: FloatArray, t_invite: float | None, move: float
                 ) -> float | None:
    if t_invite is None:
        return None
    k = int(np.searchsorted(t, t_invite - 1e-9))
    if k >= len(t):
        return None
    moved = np.linalg.norm(hand[k:] - hand[k], axis=1) > move
    hit = np.flatnonzero(moved)
    return None if hit.size == 0 else float(t[k + hit[0]] - t_invite) * 1e3


def _lock_index(rel: FloatArray, freq: FloatArray, shake: npt.NDArray[np.bool_], k0: int,
                rate: float) -> int | None:
    """The first frame from ``k0`` whose next cycle stays within the tolerance, in the shake."""
    ok = (np.abs(rel) <= math.radians(LOCK_TOLERANCE_DEG)) & shake
    n = len(rel)
    for k in range(k0, n):
        if not ok[k]:
            continue
        f = float(freq[k]) if math.isfinite(float(freq[k])) and freq[k] > 0 else 1.0
        m = max(2, round(rate / f))
        if k + m > n:
            return None
        if ok[k:k + m].all():
            return k
    return None


def _person_input(rec: Arrays, t: FloatArray) -> FloatArray | None:
    """The person's own vertical hand motion, on the frames' grid.

    The operator's hand targets less the prediction's offset (:mod:`.prediction`), each placed
    at the time the person did it (the frame's time less the input's age).
    """
    target = rec.get("operator/hand_target_m")
    age = rec.get("hil/input_age_s")
    if target is None or age is None:
        return None
    z = np.asarray(target, dtype=np.float64)[:, 2]
    offset = rec.get("hil/predict_offset_m")
    if offset is not None:  # the person's own input, without the prediction's offset
        z = z - np.nan_to_num(np.asarray(offset, dtype=np.float64))
    a = np.asarray(age, dtype=np.float64)
    good = np.isfinite(z) & np.isfinite(a)
    if good.sum() < 32:
        return None
    when = t[good] - a[good]
    order = np.argsort(when, kind="stable")
    when, zs = when[order], z[good][order]
    keep = np.concatenate([[True], np.diff(when) > 0])
    if keep.sum() < 32:
        return None
    out: FloatArray = np.interp(t, when[keep], zs[keep])
    return out


def _versus(partner: Analytic, ref: Analytic, sel: npt.NDArray[np.intp]) -> dict[str, Any]:
    """The partner's relative phase to ``ref`` over ``sel``: RMS, PLV, and the mean lag."""
    rel = wrap(partner.phase - ref.phase)[sel]
    out: dict[str, Any] = {"phase_rms_deg": math.degrees(math.sqrt(float(np.mean(rel ** 2)))),
                           "plv": plv(rel), "lag_ms": None}
    f = float(np.mean(ref.frequency_hz[sel]))
    if f > 0:
        mean_rel = float(np.angle(np.mean(np.exp(1j * rel))))
        out["lag_ms"] = -mean_rel / (2.0 * math.pi * f) * 1e3
    return out


__all__ = ["KEYS", "LOCK_TOLERANCE_DEG", "REFERENCES", "empty_synchrony", "synchrony"]
