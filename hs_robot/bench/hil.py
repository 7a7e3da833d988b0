"""A person shaking hands with the partner: lock, phase, frequency, separation, latency, speed.

Synthetic people (``operator:synthetic``, :class:`~hs_robot.teleop.patterns.HumanShake`) shake
hands with the responsive partner through the whole path of ``hs-robot handshake --left
operator:...`` (the teleoperation source for the person's arm, the arbiter, the partner's
oscillator and coupling, both controllers, the HAL), in simulated time at 100 Hz (figures, not
tests; issue 11 section 5):

- **grid**: at 1.5, 2, 3, 4 and 5 Hz, each steady and with a +30 % and a -30 % frequency change
  mid-shake, 1 mm noise, on the mock and on the MuJoCo twin; the partner as dominant as the
  person (it follows), synchronising with the hand it holds. The shake's amplitude is 40 mm or
  less, for a peak hand speed of at most :data:`PEAK_SPEED_MPS` (people shake smaller the
  faster they shake; a 40 mm shake at 5 Hz would ask 1.3 m/s of a desk arm);
- **delay**: the same people at every frequency with a 60 ms input delay (a camera-driven pose;
  the synthetic person stamps its commands with the capture time), on both backends: with the
  prediction on the operator's side (the default; :mod:`hs_robot.handshake.person.prediction`)
  and the partner synchronising with the hand it holds, and without it, the partner
  synchronising with the person (predicting over the input latency with its own shake); and at
  3 Hz with neither, for contrast. Each is judged against the person's own input. The rows with
  the prediction are run again with :data:`DELAY_SEEDS` more noise seeds: one seed's noise
  decides where a short shake's first cycles fall, and a figure from one seed can be luck;
- **dominance**: a person at 3 Hz with dominance 0.5, the partner preferring 2 Hz and sweeping its
  dominance 0 -> 1 (mock): its locked frequency and its point of contact;
- **speed**: every run's partner joint speeds against 50 % of each servo's no-load speed;
- **grip**: every run's grip over the shake (the twin's measured jaw force, contact fraction,
  slip and palm force; the mock measures no force).

Targets (issue 11): lock within 2 cycles, |df| <= 0.15 Hz after lock, relative phase RMS <= 20
deg, PLV >= 0.9, separation <= 10 mm mean; with 60 ms delay, phase RMS <= 30 deg against the
person (with the default settings: the prediction on); dominance monotone; partner joints
<= 50 % of no-load. The operator arm's joint speeds are reported too (the prediction moves it).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.config import check_float
from hs_robot.errors import ConfigError

SOURCE = "bench hil"
FREQUENCIES_HZ = (1.5, 2.0, 3.0, 4.0, 5.0)
CHIRPS = (0.0, 0.3, -0.3)
BACKENDS = ("mock", "mujoco")
NOISE_MM = 1.0
DELAY_MS = 60.0
#: The delay rows with the prediction are run with this many more noise seeds (seed + 1 ...).
DELAY_SEEDS = 4
RATE_HZ = 100.0
#: The largest shake amplitude [mm], and the peak hand speed no shake exceeds [m/s].
AMPLITUDE_MM = 40.0
PEAK_SPEED_MPS = 0.38
#: The dominance sweep: the person's dominance, the partner's preferred frequency, the person's
#: frequency, and the partner's dominances.
SWEEP_PERSON_DOMINANCE = 0.5
SWEEP_PREFERRED_HZ = 2.0
SWEEP_PERSON_HZ = 3.0
SWEEP_DOMINANCE = (0.0, 0.25, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0)
TARGETS = {"lock_cycles_max": 2.0, "freq_error_hz_max": 0.15, "phase_rms_deg_max": 20.0,
           "plv_min": 0.9, "separation_mean_mm_max": 10.0, "delay_phase_rms_deg_max": 30.0,
           "joint_fraction_of_no_load_max": 0.5}
#: How closely a locked frequency is measured over a couple of seconds of shaking [Hz]: the
#: sweep's steps must not go back by more.
FREQUENCY_RESOLUTION_HZ = 0.05
#: Called after each run with (runs done, runs in all, a one-line description).
Progress = Callable[[int, int, str], None]


def amplitude_mm(hz: float) -> float:
    """The bench's shake amplitude at ``hz`` [mm].

    40 mm, or less for a peak hand speed of at most :data:`PEAK_SPEED_MPS`.
    """
    return min(AMPLITUDE_MM, PEAK_SPEED_MPS / (2.0 * math.pi * hz) * 1e3)


def person_spec(hz: float, *, chirp: float = 0.0, delay_ms: float = 0.0, seed: int = 0) -> str:
    """The synthetic person of one row."""
    return (f"operator:synthetic[hz={hz:g},amp_mm={amplitude_mm(hz):.1f},chirp={chirp:g},"
            f"noise_mm={NOISE_MM:g},delay_ms={delay_ms:g},seed={seed}]")


def _run(backend: str, spec: str, *, sync_to: str = "hand", predict: bool = True,
         dominance: tuple[float, float] = (0.5, 0.5), preferred_hz: float = 2.0,
         rate_hz: float = RATE_HZ) -> dict[str, Any]:
    from dataclasses import replace

    from hs_robot.handshake.person.partner import PartnerConfig
    from hs_robot.handshake.person.prediction import PredictionConfig
    from hs_robot.handshake.person.run import PersonSettings, run_person_handshake
    from hs_robot.handshake.run import HandshakeSettings

    scene = HandshakeSettings(backend=backend, controllers=("dls", "dls"), rate_hz=rate_hz,
                              dominance=dominance, shake_hz=preferred_hz)
    partner = replace(PartnerConfig(), sync_to=sync_to, preferred_hz=preferred_hz)
    t0 = time.perf_counter()
    prediction = replace(PredictionConfig(), enabled=predict)
    run = run_person_handshake(PersonSettings(scene=scene, operator=spec, partner=partner,
                                              prediction=prediction))
    r = run.report
    s = r["synchrony"]
    speeds = r["partner"]["speeds"]
    g = r["grip"]
    return {
        "backend": backend, "person": spec, "sync_to": sync_to, "predict": predict,
        "prediction": r["operator"]["prediction"], "outcome": r["outcome"],
        "fault": r["fault"], "synchrony": s, "contact_point_m": r["contact_point_m"],
        "pull": r["partner"]["pull"], "reaction_ms": s["reaction_ms"],
        "loop_latency_ms": r["partner"]["loop_latency_s"] * 1e3,
        "joint_fraction_of_no_load": {k: v["fraction_of_no_load"]
                                      for k, v in speeds["joints"].items()},
        "max_joint_fraction_of_no_load": speeds["max_fraction_of_no_load"],
        "operator_max_joint_fraction_of_no_load":
            r["operator"]["speeds"]["max_fraction_of_no_load"],
        "grip": {"force_median_n": g["force_n"]["median"], "force_target_n": g["force_target_n"],
                 "contact_fraction": g.get("contact_fraction"), "slip_mm": g.get("slip_mm"),
                 "palm_force_median_n": (g.get("palm_force_n") or {}).get("median")},
        "wall_s": time.perf_counter() - t0,
    }


def _meets(row: dict[str, Any], *, delay: bool = False) -> dict[str, bool]:
    s = row["synchrony"]
    ok: dict[str, bool] = {}

    def le(v: Any, limit: float) -> bool:
        return v is not None and v <= limit

    if delay:  # against the person, whatever the partner synchronised with
        ok["phase_rms_deg"] = le(s["versus"]["person"]["phase_rms_deg"],
                                 TARGETS["delay_phase_rms_deg_max"])
        return ok
    ok["lock_cycles"] = le(s["lock_cycles"], TARGETS["lock_cycles_max"])
    ok["freq_error_hz"] = le(s["freq_error_hz"], TARGETS["freq_error_hz_max"])
    ok["phase_rms_deg"] = le(s["phase_rms_deg"], TARGETS["phase_rms_deg_max"])
    ok["plv"] = s["plv"] is not None and s["plv"] >= TARGETS["plv_min"]
    ok["separation_mm"] = le(s["separation_mm"]["mean"], TARGETS["separation_mean_mm_max"])
    ok["joint_speed"] = row["max_joint_fraction_of_no_load"] <= \
        TARGETS["joint_fraction_of_no_load_max"] + 1e-9
    return ok


def contact_fraction(contact: npt.ArrayLike, person_shoulder: npt.ArrayLike,
                     partner_shoulder: npt.ArrayLike) -> float:
    """Where a contact lies between the shoulders: 0 at the person's, 1 at the partner's.

    The contact is projected on the line between the shoulders.
    """
    a, b, c = (np.asarray(v, dtype=np.float64) for v in (person_shoulder, partner_shoulder,
                                                          contact))
    d = b - a
    return float((c - a) @ d / (d @ d))


def measure(*, backends: Sequence[str] = BACKENDS,
            frequencies: Sequence[float] = FREQUENCIES_HZ, rate_hz: float = RATE_HZ,
            seed: int = 0, dominance: Sequence[float] = SWEEP_DOMINANCE,
            delay_seeds: int = DELAY_SEEDS, progress: Progress | None = None
            ) -> dict[str, Any]:
    """Every row of the module docstring; the benchmark's JSON data.

    Raises (before anything runs): ConfigError for an unknown backend, a frequency outside
    [0.5, 8] Hz, a rate outside [20, 1000] Hz, a sweep dominance outside [0, 1] or more
    than 20 extra delay seeds.
    """
    from hs_robot.handshake.character import facing_pair
    from hs_robot.outputs import machine_info

    for b in backends:
        if b not in BACKENDS:
            raise ConfigError(SOURCE, "backends", f"{b!r} is not one of {list(BACKENDS)}")
    for f in frequencies:
        check_float(float(f), SOURCE, "frequencies", lo=0.5, hi=8.0)
    check_float(rate_hz, SOURCE, "rate_hz", lo=20.0, hi=1000.0)
    for d in dominance:
        check_float(float(d), SOURCE, "dominance", lo=0.0, hi=1.0)
    if isinstance(delay_seeds, bool) or not isinstance(delay_seeds, int) or \
            not 0 <= delay_seeds <= 20:
        raise ConfigError(SOURCE, "delay_seeds", f"must be an integer in [0, 20], got "
                          f"{delay_seeds!r}")
    plan: list[tuple[str, dict[str, Any]]] = []  # (label, arguments of _run)
    grid: list[dict[str, Any]] = []
    delay: list[dict[str, Any]] = []
    seeded: list[dict[str, Any]] = []
    sweep: list[dict[str, Any]] = []
    for b in backends:
        for hz in frequencies:
            for chirp in CHIRPS:
                if not 0.5 <= hz * (1 + chirp) <= 8.0:
                    continue
                plan.append((f"grid {b} {hz:g} Hz chirp {chirp:+g}",
                             {"backend": b, "spec": person_spec(hz, chirp=chirp, seed=seed)}))
    for b in backends:
        for hz in frequencies:
            spec = person_spec(hz, delay_ms=DELAY_MS, seed=seed)
            plan.append((f"delay {b} {hz:g} Hz sync to hand, predict on",
                         {"backend": b, "sync_to": "hand", "predict": True, "spec": spec}))
            plan.append((f"delay {b} {hz:g} Hz sync to person, predict off",
                         {"backend": b, "sync_to": "person", "predict": False, "spec": spec}))
        plan.append((f"delay {b} 3 Hz sync to hand, predict off",
                     {"backend": b, "sync_to": "hand", "predict": False,
                      "spec": person_spec(3.0, delay_ms=DELAY_MS, seed=seed)}))
    for b in backends:
        for hz in frequencies:
            for extra in range(seed + 1, seed + 1 + delay_seeds):
                plan.append((f"seeds {b} {hz:g} Hz seed {extra}",
                             {"backend": b, "sync_to": "hand", "predict": True,
                              "spec": person_spec(hz, delay_ms=DELAY_MS, seed=extra)}))
    for d in dominance:
        plan.append((f"dominance {d:g}",
                     {"backend": "mock", "spec": person_spec(SWEEP_PERSON_HZ, seed=seed),
                      "dominance": (SWEEP_PERSON_DOMINANCE, d),
                      "preferred_hz": SWEEP_PREFERRED_HZ}))
    left, right = facing_pair()
    for i, (label, kwargs) in enumerate(plan, 1):
        row = _run(rate_hz=rate_hz, **kwargs)
        row["label"] = label
        if label.startswith("grid"):
            row["meets"] = _meets(row)
            grid.append(row)
        elif label.startswith("delay"):
            row["meets"] = _meets(row, delay=True)
            delay.append(row)
        elif label.startswith("seeds"):
            row["meets"] = _meets(row, delay=True)
            row["seed"] = int(label.split()[-1])
            seeded.append(row)
        else:
            row["dominance"] = float(label.split()[1])
            row["contact_fraction"] = contact_fraction(row["contact_point_m"],
                                                       left.arm.shoulder, right.arm.shoulder)
            sweep.append(row)
        if progress is not None:
            s = row["synchrony"]
            progress(i, len(plan), f"{label}: {row['outcome']}, phase RMS "
                     f"{_f(s['phase_rms_deg'], '.1f')} deg, separation "
                     f"{_f(s['separation_mm']['mean'], '.1f')} mm, {row['wall_s']:.1f} s")
    return {
        "schema": "hs_robot.bench.hil/1",
        "rate_hz": rate_hz,
        "noise_mm": NOISE_MM,
        "peak_speed_mps": PEAK_SPEED_MPS,
        "grid": grid,
        "delay": delay,
        "dominance": {"person_dominance": SWEEP_PERSON_DOMINANCE,
                      "person_hz": SWEEP_PERSON_HZ, "preferred_hz": SWEEP_PREFERRED_HZ,
                      "rows": sweep, "monotone": _monotone(sweep)},
        "delay_seeds": (over := _over_seeds(delay, seeded, seed)),
        "speed": _speed_summary(grid + delay + seeded + sweep),
        "summary": {**_summary(grid, delay), "delay_seed_runs": over["runs"],
                    "delay_seed_runs_meeting_target": over["meeting_target"],
                    "delay_seeds_phase_rms_deg_max": over["worst_deg"]},
        "targets": dict(TARGETS),
        "machine": machine_info(),
    }


def _over_seeds(delay: list[dict[str, Any]], seeded: list[dict[str, Any]], seed: int
                ) -> dict[str, Any]:
    """The delay rows with the prediction over every noise seed.

    Per backend and frequency: the worst and the mean phase RMS against the person, and how
    many runs meet the target.
    """
    rows = [{**r, "seed": seed} for r in delay if r["predict"]] + seeded
    cells: dict[str, dict[str, Any]] = {}
    for r in rows:
        hz = r["label"].split()[2]
        c = cells.setdefault(f"{r['backend']} {hz} Hz", {"backend": r["backend"],
                                                          "hz": float(hz), "phase_rms_deg": {}})
        c["phase_rms_deg"][str(r["seed"])] = r["synchrony"]["versus"]["person"]["phase_rms_deg"]
    for c in cells.values():
        vals = [v for v in c["phase_rms_deg"].values() if v is not None]
        c["worst_deg"] = max(vals) if len(vals) == len(c["phase_rms_deg"]) else None
        c["mean_deg"] = float(np.mean(vals)) if vals else None
        c["meeting_target"] = sum(v <= TARGETS["delay_phase_rms_deg_max"] for v in vals)
        c["runs"] = len(c["phase_rms_deg"])
    worst = [c["worst_deg"] for c in cells.values()]
    return {"seeds": sorted({r["seed"] for r in rows}), "cells": list(cells.values()),
            "runs": len(rows), "meeting_target": sum(c["meeting_target"] for c in cells.values()),
            "worst_deg": None if None in worst or not worst else max(worst),
            "mean_deg": float(np.mean([c["mean_deg"] for c in cells.values()
                                       if c["mean_deg"] is not None])) if cells else None}


def _monotone(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Whether the sweep moves the partner's frequency and contact monotonically.

    The frequency toward its own, the contact toward the person, never back (within
    :data:`FREQUENCY_RESOLUTION_HZ` and 1 mm of the shoulder line).
    """
    hz = [r["synchrony"]["partner_hz"] for r in rows]
    frac = [r["contact_fraction"] for r in rows]
    span = 0.40  # the shoulders' distance in the default scene [m]
    freq_ok = None not in hz and all(b <= a + FREQUENCY_RESOLUTION_HZ
                                     for a, b in itertools.pairwise(hz))
    contact_ok = all(b <= a + 1e-3 / span for a, b in itertools.pairwise(frac))
    return {"frequency": freq_ok, "contact": contact_ok}


def _speed_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    worst: dict[str, float] = {}
    for r in rows:
        for k, v in r["joint_fraction_of_no_load"].items():
            worst[k] = max(worst.get(k, 0.0), v)
    top = max(worst.values(), default=0.0)
    return {"max_fraction_of_no_load": worst, "overall": top,
            "within_target": top <= TARGETS["joint_fraction_of_no_load_max"] + 1e-9}


def _summary(grid: list[dict[str, Any]], delay: list[dict[str, Any]]) -> dict[str, Any]:
    def worst(rows: list[dict[str, Any]], key: str, best: Callable[..., Any] = max) -> Any:
        vals = [r["synchrony"][key] for r in rows if r["synchrony"][key] is not None]
        return best(vals) if vals else None

    def vs_person(rows: list[dict[str, Any]]) -> Any:
        vals = [v for r in rows
                if (v := r["synchrony"]["versus"]["person"]["phase_rms_deg"]) is not None]
        return max(vals) if vals else None

    seps = [r["synchrony"]["separation_mm"]["mean"] for r in grid
            if r["synchrony"]["separation_mm"]["mean"] is not None]
    predicted = [r for r in delay if r["predict"]]
    partner_only = [r for r in delay if not r["predict"] and r["sync_to"] == "person"]
    return {
        "grid_rows": len(grid),
        "grid_rows_meeting_every_target": sum(all(r["meets"].values()) for r in grid),
        "lock_cycles_max": worst(grid, "lock_cycles"),
        "freq_error_hz_max": worst(grid, "freq_error_hz"),
        "phase_rms_deg_max": worst(grid, "phase_rms_deg"),
        "plv_min": worst(grid, "plv", min),
        "separation_mean_mm_max": max(seps) if seps else None,
        "delay_phase_rms_deg_max": vs_person(predicted),
        "delay_rows_meeting_target": sum(r["meets"]["phase_rms_deg"] for r in predicted),
        "delay_rows": len(predicted),
        "delay_phase_rms_deg_max_without_prediction": vs_person(partner_only),
        "operator_joint_fraction_of_no_load_max": max(
            (r["operator_max_joint_fraction_of_no_load"] for r in grid + delay), default=None),
        "grip_force_median_n": _span([r["grip"]["force_median_n"] for r in grid]),
        "grip_contact_fraction_min": min(
            (c for r in grid if (c := r["grip"]["contact_fraction"]) is not None), default=None),
    }


def _span(values: list[Any]) -> list[float] | None:
    """[lowest, highest] of the values that are not None (None: there are none)."""
    v = [x for x in values if x is not None]
    return [min(v), max(v)] if v else None


def _f(v: Any, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def _mark(ok: bool | None) -> str:
    return "✓" if ok else "✗"


def table(data: dict[str, Any]) -> str:
    """The figures as text tables."""
    lines = ["grid (partner follows, synchronised with the hand it holds; 1 mm noise)",
             f"{'backend':<7} {'person':>15} {'lock [cyc]':>10} {'|df| [Hz]':>9} "
             f"{'phase [deg]':>11} {'PLV':>6} {'sep mean/max [mm]':>17} {'react [ms]':>10} "
             f"{'joints/no-load':>14} {'grip [N] / contact':>18}  targets"]
    for r in data["grid"]:
        s = r["synchrony"]
        sep = s["separation_mm"]
        hz_label = r["label"].split()[2] + " Hz " + r["label"].split()[-1]
        lines.append(
            f"{r['backend']:<7} {hz_label:>15} {_f(s['lock_cycles']):>10} "
            f"{_f(s['freq_error_hz'], '.3f'):>9} {_f(s['phase_rms_deg'], '.1f'):>11} "
            f"{_f(s['plv'], '.3f'):>6} "
            f"{_f(sep['mean'], '.1f') + ' / ' + _f(sep['max'], '.1f'):>17} "
            f"{_f(s['reaction_ms'], '.0f'):>10} "
            f"{_f(r['max_joint_fraction_of_no_load'] * 100, '.0f') + ' %':>14} "
            f"{_f(r['grip']['force_median_n']) + ' / ' + _f(r['grip']['contact_fraction']):>18}  "
            + ("all ✓" if all(r["meets"].values()) else
               " ".join(f"{k} ✗" for k, v in r["meets"].items() if not v)))
    lines += ["", f"{DELAY_MS:g} ms input delay (target: phase vs person <= "
              f"{TARGETS['delay_phase_rms_deg_max']:g} deg with the prediction on)",
              f"{'backend':<7} {'person':>8} {'sync to':>8} {'predict':>7} "
              f"{'phase vs ref [deg]':>18} "
              f"{'vs hand [deg]':>13} {'vs person [deg]':>15} {'lag vs person [ms]':>18} "
              f"{'sep mean [mm]':>13}"]
    for r in data["delay"]:
        s = r["synchrony"]
        v = s["versus"]
        lines.append(
            f"{r['backend']:<7} {r['label'].split()[2] + ' Hz':>8} {r['sync_to']:>8} "
            f"{'on' if r['predict'] else 'off':>7} {_f(s['phase_rms_deg'], '.1f'):>18} "
            f"{_f(v['hand']['phase_rms_deg'], '.1f'):>13} "
            f"{_f(v['person']['phase_rms_deg'], '.1f'):>15} "
            f"{_f(v['person']['lag_ms'], '.1f'):>18} {_f(s['separation_mm']['mean'], '.1f'):>13}"
            + f"  {_mark(r['meets']['phase_rms_deg'])}")
    ds = data["delay_seeds"]
    lines += ["", f"{DELAY_MS:g} ms input delay, prediction on, over noise seeds "
              + ",".join(str(x) for x in ds["seeds"])
              + ": phase vs person [deg], worst / mean (runs within "
              f"{TARGETS['delay_phase_rms_deg_max']:g} deg)"]
    for c in ds["cells"]:
        lines.append(f"{c['backend']:<7} {_f(c['hz'], 'g') + ' Hz':>8} "
                     f"{_f(c['worst_deg'], '.1f'):>6} / {_f(c['mean_deg'], '.1f'):<5} "
                     f"({c['meeting_target']} of {c['runs']})")
    lines.append(f"over seeds: {ds['meeting_target']} of {ds['runs']} runs within "
                 f"{TARGETS['delay_phase_rms_deg_max']:g} deg, worst {_f(ds['worst_deg'], '.1f')}"
                 f" deg, mean {_f(ds['mean_deg'], '.1f')} deg")
    d = data["dominance"]
    lines += ["", f"dominance sweep (person {d['person_hz']:g} Hz, dominance "
              f"{d['person_dominance']:g}; partner prefers {d['preferred_hz']:g} Hz)",
              f"{'partner dominance':>17} {'pull':>5} {'partner [Hz]':>12} {'phase [deg]':>11} "
              f"{'PLV':>6} {'contact (0 person .. 1 partner)':>32}"]
    for r in d["rows"]:
        s = r["synchrony"]
        lines.append(f"{r['dominance']:>17.2f} {r['pull']:>5.2f} {_f(s['partner_hz']):>12} "
                     f"{_f(s['phase_rms_deg'], '.1f'):>11} {_f(s['plv'], '.3f'):>6} "
                     f"{r['contact_fraction']:>32.3f}")
    mono = d["monotone"]
    lines.append(f"monotone: frequency toward its own {_mark(mono['frequency'])}, contact "
                 f"toward the person {_mark(mono['contact'])}")
    sp = data["speed"]
    lines += ["", "partner joint speeds, peak over every run / no-load speed: "
              + ", ".join(f"{k} {v * 100:.0f} %" for k, v in sp["max_fraction_of_no_load"].items())
              + f" (target <= 50 % {_mark(sp['within_target'])})"]
    sm = data["summary"]
    lines.append(f"grid rows meeting every target: {sm['grid_rows_meeting_every_target']} of "
                 f"{sm['grid_rows']}; delay rows (prediction on) within "
                 f"{TARGETS['delay_phase_rms_deg_max']:g} deg of the person: "
                 f"{sm['delay_rows_meeting_target']} of {sm['delay_rows']}; operator joints "
                 f"peak {_f((sm['operator_joint_fraction_of_no_load_max'] or 0) * 100, '.0f')} "
                 "% of no-load")
    return "\n".join(lines)


__all__ = ["BACKENDS", "DELAY_SEEDS", "FREQUENCIES_HZ", "TARGETS", "amplitude_mm",
           "contact_fraction", "measure", "person_spec", "table"]
