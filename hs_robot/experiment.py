"""The paper's experiment (section 7): Table 3 and the adaptation cases of Figs. 10-12.

Table 3 is run for the four controller configurations of Table 2; the adaptation cases
(position, scale, personality) are drawn as hand-path plots.

Everything runs on the mock backend. The library part only: :func:`run_paper_experiment` runs the
handshakes, writes ``report.md``, ``experiment.json`` and the PNGs into a folder and returns the
JSON data; the ``hs-robot experiment paper`` command (:mod:`hs_robot.cli.experiment`) prints it.

Units. The paper measures in engine units (about 1 cm) on human-size characters; we measure in mm
on a 0.35 m desk arm. For a fair comparison both are also given in percent of arm reach: ours of
each arm's reach, the paper's of a ~0.65 m human reach (shoulder to grip).
"""

from __future__ import annotations

import importlib
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.errors import ConfigError, InteractionError
from hs_robot.handshake.metrics import shake_frames
from hs_robot.handshake.run import HandshakeRun, HandshakeSettings, run_handshake
from hs_robot.outputs import machine_info, write_json, write_text

log = logging.getLogger(__name__)
SCHEMA = "hs_robot.experiment/1"
Pair = tuple[str, str]
Recording = Mapping[str, npt.NDArray[Any]]
#: Called after each run with (runs done, runs in all, a one-line description).
Progress = Callable[[int, int, str], None]

#: Table 2: the four configurations (controller of character 1 = left, of character 2 = right).
PAPER_CONFIGS: tuple[Pair, ...] = (("jt", "jt"), ("ccd", "ccd"), ("fuzzy", "fuzzy"),
                                   ("ccd", "fuzzy"))
PAPER_CONFIG_NAMES = {"jt/jt": "Jacob. Transpose (1)", "ccd/ccd": "CCD (2)",
                      "fuzzy/fuzzy": "Fuzzy logic (3)", "ccd/fuzzy": "Hybrid (4)"}
#: Table 3 of the paper: (mean, std) of each error in engine units (~cm), and CPU ticks per frame
#: on an Intel i7-2600 at 3.40 GHz (None: not given).
PAPER_TABLE3: dict[str, dict[str, Any]] = {
    "jt/jt": {"complete": (0.53, 0.10), "hand1": (0.58, 0.05), "hand2": (0.50, 0.06),
              "ticks_per_frame": 1250},
    "ccd/ccd": {"complete": (0.72, 0.46), "hand1": (0.73, 0.40), "hand2": (1.35, 0.55),
                "ticks_per_frame": 300},
    "fuzzy/fuzzy": {"complete": (1.70, 0.61), "hand1": (1.13, 0.56), "hand2": (1.06, 0.57),
                    "ticks_per_frame": 800},
    "ccd/fuzzy": {"complete": (1.14, 0.40), "hand1": (0.78, 0.37), "hand2": (1.09, 0.57),
                  "ticks_per_frame": None},
}
#: Table 1 of the paper (section 4.1.2, side view of the shake): (mean, std) [deg] of EF, SF and
#: SE per group of people; group 1 (male-male, single shakes) is the one the model follows.
PAPER_TABLE1: dict[str, dict[str, tuple[float, float]]] = {
    "group 1 (male-male)": {"EF": (3.2, 1.2), "SF": (92.5, 2.9), "SE": (89.4, 2.2)},
    "group 2 (female-female)": {"EF": (0.5, 3.0), "SF": (77.2, 11.5), "SE": (76.7, 14.2)},
    "group 3 (male-female)": {"EF": (3.9, 2.2), "SF": (86.2, 3.5), "SE": (82.3, 3.9)},
}
#: Section 4.1.2: shake distance / elbow distance, on average over all cases.
PAPER_SHAKE_RATIO = 0.35
ANGLES = ("EF", "SF", "SE")
#: One engine unit of the paper [m] and the reach of its human-size arms [m].
PAPER_UNIT_M = 0.01
PAPER_REACH_M = 0.65
METRICS = ("complete", "hand1", "hand2")
METRIC_LABELS = {"complete": "Complete", "hand1": "Hand 1", "hand2": "Hand 2"}
FIGURES = ("fig10", "fig11", "fig12")


def config_key(pair: Sequence[str]) -> str:
    """``("ccd", "fuzzy")`` -> ``"ccd/fuzzy"``."""
    return "/".join(pair)


# --- what to run ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One handshake of an adaptation figure.

    Attributes:
        label: short legend text.
        settings: the run's settings.
    """

    label: str
    settings: HandshakeSettings


@dataclass(frozen=True)
class FigureSpec:
    """An adaptation figure: several cases drawn together, shifts measured from ``reference``."""

    key: str
    title: str
    file: str
    reference: str
    cases: tuple[Case, ...]

    def __post_init__(self) -> None:
        if self.reference not in [c.label for c in self.cases]:
            raise ValueError(f"{self.key}: reference {self.reference!r} is not one of its cases")


@dataclass(frozen=True)
class ExperimentConfig:
    """What :func:`run_paper_experiment` runs.

    Attributes:
        configs: controller pairs for Table 3 (default: Table 2's four).
        figures: which adaptation figures to render (``fig10``, ``fig11``, ``fig12``).
        figure_controllers: the controller pair used for the adaptation figures.
        shakes, shake_hz: shakes per handshake and their frequency [Hz].
        rate_hz: control rate [Hz].
        twin_images: also render a MuJoCo still of each adaptation case at its contact frame.
        fig9_plots: write a Fig. 9-style error plot for each configuration.
        backend_options: the mock backend's options.

    The handshake values are checked by :class:`HandshakeSettings` (through :meth:`base`).
    """

    configs: tuple[Pair, ...] = PAPER_CONFIGS
    figures: tuple[str, ...] = FIGURES
    figure_controllers: Pair = ("jt", "jt")
    shakes: int = 3
    shake_hz: float = 2.0
    rate_hz: float = 60.0
    twin_images: bool = False
    fig9_plots: bool = True
    backend_options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for f in self.figures:
            if f not in FIGURES:
                raise ConfigError("experiment", "figures", f"unknown figure {f!r}; valid: "
                                  f"{', '.join(FIGURES)}")
        for pair in (*self.configs, self.figure_controllers):
            if len(pair) != 2:
                raise ConfigError("experiment", "configs", f"controller pairs take 2 names, "
                                  f"got {pair!r}")
        self.base()
        if self.twin_images:
            _twin_renderer()  # a missing renderer fails here, before anything runs

    def base(self) -> HandshakeSettings:
        """The default scene on the mock backend with this experiment's timing and rate."""
        return HandshakeSettings(backend="mock", controllers=self.figure_controllers,
                                 shakes=self.shakes, shake_hz=self.shake_hz,
                                 rate_hz=self.rate_hz, backend_options=self.backend_options)


def figure_specs(base: HandshakeSettings) -> dict[str, FigureSpec]:
    """The adaptation cases of Figs. 10-12, each built on ``base`` (the default scene)."""
    half = base.separation / 2
    # Right arm moved 80 mm to its side and turned 20 degrees away from facing the left arm.
    aside = (((-half, 0.0, 0.0), 0.0), ((half, 0.08, 0.0), math.pi - math.radians(20.0)))
    # Right arm standing 50 mm higher (e.g. on a riser).
    raised = (((-half, 0.0, 0.0), 0.0), ((half, 0.0, 0.05), math.pi))
    # Closer than 0.36 m the default arms cannot fold enough for a common contact with room for
    # the shake; 0.36 m is the nearest valid position.
    return {
        "fig10": FigureSpec(
            "fig10", "Fig. 10: character position", "fig10_position.png",
            f"{base.separation:.2f} m apart",
            (
                Case("0.36 m apart", replace(base, separation=0.36)),
                Case(f"{base.separation:.2f} m apart", base),
                Case("0.48 m apart", replace(base, separation=0.48)),
                Case("right 80 mm aside, turned 20°", replace(base, mountings=aside)),
                Case("right 50 mm higher", replace(base, mountings=raised)),
            ),
        ),
        "fig11": FigureSpec(
            "fig11", "Fig. 11: character scale", "fig11_scale.png", "scale 1.0 / 1.0",
            (
                Case("scale 1.0 / 1.0", base),
                Case("scale 0.8 / 1.2", replace(base, scale=(0.8, 1.2))),
            ),
        ),
        "fig12": FigureSpec(
            "fig12", "Fig. 12: personality (dominance)", "fig12_dominance.png",
            "dominance 0.5 / 0.5",
            (
                Case("dominance 0.5 / 0.5", base),
                Case("dominance 0.8 / 0.2", replace(base, dominance=(0.8, 0.2))),
                Case("dominance 0.2 / 0.8", replace(base, dominance=(0.2, 0.8))),
            ),
        ),
    }


def _run_key(s: HandshakeSettings) -> tuple[Any, ...]:
    """Identity of a run, so the same scene is run once even if several tables use it."""
    mount = None if s.mountings is None else tuple((tuple(p), y) for p, y in s.mountings)
    return (s.controllers, s.dominance, s.scale, s.separation, mount, s.shakes, s.shake_hz,
            s.rate_hz, s.refuse)


# --- running --------------------------------------------------------------------------------------
def run_paper_experiment(
    out_dir: str | Path,
    config: ExperimentConfig | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run Table 3's configurations and the adaptation figures; write the report into ``out_dir``.

    Writes ``report.md``, ``experiment.json``, ``fig09_<config>.png`` (errors over the shake),
    ``fig10_position.png``, ``fig11_scale.png``, ``fig12_dominance.png`` and, with
    ``twin_images``, ``twin_<figure>_<n>.png``. Returns the JSON data.

    Raises:
        ConfigError: ``twin_images`` without the MuJoCo renderer (before anything runs);
            UnknownNameError for an unknown controller.
    """
    cfg = config or ExperimentConfig()
    out = Path(out_dir)
    render_still = _twin_renderer() if cfg.twin_images else None
    base = cfg.base()
    specs = {k: v for k, v in figure_specs(base).items() if k in cfg.figures}

    # Every distinct run once, in order: Table 3 first, then the figures.
    plan: dict[tuple[Any, ...], tuple[str, HandshakeSettings]] = {}
    for pair in cfg.configs:
        s = replace(base, controllers=pair)
        plan.setdefault(_run_key(s), (f"table 3: {config_key(pair)}", s))
    for spec in specs.values():
        for case in spec.cases:
            plan.setdefault(_run_key(case.settings),
                            (f"{spec.key}: {case.label} ({config_key(case.settings.controllers)})",
                             case.settings))
    runs: dict[tuple[Any, ...], HandshakeRun | InteractionError] = {}
    out.mkdir(parents=True, exist_ok=True)
    for i, (key, (label, settings)) in enumerate(plan.items(), start=1):
        try:
            run = run_handshake(settings)
        except InteractionError as exc:  # an infeasible scene is a result, not a crash
            runs[key] = exc
            line = f"{label}: no handshake ({exc})"
        else:
            runs[key] = run
            r = run.report
            c = r["shake_errors_mm"]["complete"]["mean"]
            line = (f"{label}: {r['outcome']}, complete error "
                    f"{'-' if c is None else format(c, '.2f')} mm, {r['frames']} frames, "
                    f"{r['wall_time_s']:.1f} s")
        if progress is not None:
            progress(i, len(plan), line)

    table3: dict[str, Any] = {}
    for pair in cfg.configs:
        ckey = config_key(pair)
        run_or_err = runs[_run_key(replace(base, controllers=pair))]
        entry = _table3_entry(ckey, run_or_err)
        if cfg.fig9_plots and isinstance(run_or_err, HandshakeRun):
            from hs_robot.handshake.plots import plot_run

            name = f"fig09_{ckey.replace('/', '-')}.png"
            plot_run(run_or_err.recording, run_or_err.report, out / name)
            entry["plot"] = name
        table3[ckey] = entry

    figures: dict[str, Any] = {}
    for spec in specs.values():
        figures[spec.key] = _figure(spec, runs, out, render_still)
    side_view = {label: _side_view_entry(runs[key]) for key, (label, _) in plan.items()}

    data: dict[str, Any] = {
        "schema": SCHEMA,
        "backend": "mock",
        "settings": {"shakes": cfg.shakes, "shake_hz": cfg.shake_hz, "rate_hz": cfg.rate_hz,
                     "figure_controllers": list(cfg.figure_controllers)},
        "units": {
            "ours": "mm, on a desk arm (reach given per configuration)",
            "paper": "engine units, about 1 cm, on human-size characters",
            "pct_reach": f"error as % of arm reach (ours: each arm's reach; paper: "
                         f"{PAPER_REACH_M:g} m human reach, 1 unit = {PAPER_UNIT_M:g} m)",
            "performance": "ours: controller cost per frame [µs] (both controllers, medians); "
                           "paper: CPU ticks per frame on an i7-2600, not comparable in units",
        },
        "paper": {"reach_m": PAPER_REACH_M, "unit_m": PAPER_UNIT_M,
                  "table3": {k: {m: list(v) if isinstance(v, tuple) else v
                                 for m, v in row.items()} for k, row in PAPER_TABLE3.items()}},
        "table3": table3,
        "table1": {"paper": {g: {a: list(v) for a, v in row.items()}
                             for g, row in PAPER_TABLE1.items()},
                   "paper_shake_ratio": PAPER_SHAKE_RATIO, "ours": side_view},
        "figures": figures,
        "runs": len(plan),
        "machine": machine_info(),
    }
    write_json(out / "experiment.json", data)
    write_text(out / "report.md", markdown_report(data))
    return data


def _twin_renderer() -> Callable[..., Any]:
    """``hs_robot.sim.render.render_still``, or a clear error if the MuJoCo renderer is absent."""
    try:
        module = importlib.import_module("hs_robot.sim.render")
    except ImportError as exc:
        raise ConfigError("experiment", "twin_images", f"needs the MuJoCo renderer "
                          f"hs_robot.sim.render, which is not available ({exc})") from None
    fn = getattr(module, "render_still", None)
    if not callable(fn):
        raise ConfigError("experiment", "twin_images", "needs hs_robot.sim.render.render_still, "
                          "which is not there")
    return fn  # type: ignore[no-any-return]


def _table3_entry(key: str, run: HandshakeRun | InteractionError) -> dict[str, Any]:
    """Our row of Table 3 (mm, % of reach, µs) beside the paper's."""
    paper = PAPER_TABLE3.get(key)
    paper_out: dict[str, Any] | None = None
    if paper is not None:
        paper_out = {m: {"mean": paper[m][0], "std": paper[m][1],
                         "mean_pct_reach": 100 * paper[m][0] * PAPER_UNIT_M / PAPER_REACH_M,
                         "std_pct_reach": 100 * paper[m][1] * PAPER_UNIT_M / PAPER_REACH_M}
                     for m in METRICS}
        paper_out["ticks_per_frame"] = paper["ticks_per_frame"]
    if isinstance(run, InteractionError):
        return {"ours": {"outcome": "infeasible", "error": str(run)}, "paper": paper_out}
    r = run.report
    reach_mm = 1e3 * float(np.mean([c["reach_m"] for c in r["characters"]]))
    errors = r["shake_errors_mm"]
    pct = {m: {k: None if errors[m][k] is None else 100 * errors[m][k] / reach_mm
               for k in ("mean", "std")} for m in METRICS}
    steps = r["controller_step_us"]
    medians = [steps[n]["median"] for n in steps]
    ctl_frame = None if any(v is None for v in medians) else float(sum(medians))
    ours = {
        "outcome": r["outcome"],
        "shake_errors_mm": errors,
        "shake_errors_pct_reach": pct,
        "reach_mm": reach_mm,
        "controller_step_us": steps,
        "controller_frame_us": ctl_frame,
        "frame_us": r["frame_us"],
        "limit_violations": r["limit_violations"],
        "frames": r["frames"],
    }
    return {"ours": ours, "paper": paper_out}


def _side_view_entry(run: HandshakeRun | InteractionError) -> dict[str, Any]:
    """One run's side view (4.1.2): angles and shake ratio as measured and as planned.

    The measured figures come from the recording, taken the paper's way.
    """
    if isinstance(run, InteractionError):
        return {"outcome": "infeasible", "error": str(run)}
    r = run.report
    return {"outcome": r["outcome"], "angles_deg": r["angles_deg"],
            "design_angles_deg": r["design_angles_deg"], "shake_ratio": r["shake_ratio"],
            "design_shake_ratio": r["design_shake_ratio"],
            "shake_distance_measured_mm": r["shake_distance_measured_mm"],
            "elbow_distance_measured_mm": r["elbow_distance_measured_mm"]}


def _figure(spec: FigureSpec, runs: Mapping[tuple[Any, ...], HandshakeRun | InteractionError],
            out: Path, render_still: Callable[..., Any] | None) -> dict[str, Any]:
    """Plot one adaptation figure and measure each case's contact point and its shift."""
    from hs_robot.handshake.plots import plot_hand_paths

    ref = runs[_run_key(next(c for c in spec.cases if c.label == spec.reference).settings)]
    ref_contact = (np.asarray(ref.report["contact_point_m"]) if isinstance(ref, HandshakeRun)
                   else None)
    cases: list[dict[str, Any]] = []
    drawn: list[tuple[str, Recording]] = []
    for n, case in enumerate(spec.cases):
        s = case.settings
        run = runs[_run_key(s)]
        left, right = s.characters()
        entry: dict[str, Any] = {
            "label": case.label,
            "reference": case.label == spec.reference,
            "dominance": list(s.dominance),
            "scale": list(s.scale),
            "base_position_m": [left.arm.base_position.tolist(), right.arm.base_position.tolist()],
            "yaw_deg": [math.degrees(left.arm.yaw), math.degrees(right.arm.yaw)],
        }
        if isinstance(run, InteractionError):
            entry.update(outcome="infeasible", error=str(run))
            cases.append(entry)
            continue
        r = run.report
        contact = np.asarray(r["contact_point_m"], dtype=np.float64)
        sl, sr = left.arm.shoulder, right.arm.shoulder
        across = (sr - sl) / max(float(np.linalg.norm(sr - sl)), 1e-12)  # unit, left -> right
        entry.update(
            outcome=r["outcome"],
            contact_point_mm=(contact * 1e3).tolist(),
            contact_weight=r["contact_weight"],
            # Where the grip lies relative to the midpoint between the shoulders, along the line
            # from left to right (> 0: toward the right character).
            from_midpoint_toward_right_mm=float((contact - 0.5 * (sl + sr)) @ across) * 1e3,
            shift_from_reference_mm=None if ref_contact is None
            else ((contact - ref_contact) * 1e3).tolist(),
            shift_toward_right_mm=None if ref_contact is None
            else float((contact - ref_contact) @ across) * 1e3,
            shake_distance_mm=r["shake_distance_mm"],
            elbow_distance_mm=r["elbow_distance_mm"],
            angles_deg=r["angles_deg"],
            complete_error_mean_mm=r["shake_errors_mm"]["complete"]["mean"],
        )
        if render_still is not None:
            k = contact_frame(run.recording, contact)
            if k is not None:
                name = f"twin_{spec.key}_{n}.png"
                qs = {a: run.recording[f"{a}/q_meas"][k] for a in (left.name, right.name)}
                render_still({left.name: left.arm, right.name: right.arm}, qs, out / name,
                             size=(640, 480))
                entry["twin_image"] = name
                entry["twin_frame"] = k
        cases.append(entry)
        drawn.append((case.label, run.recording))
    image = None
    if drawn:
        plot_hand_paths(drawn, out / spec.file, spec.title)
        image = spec.file
    return {"title": spec.title, "image": image, "reference": spec.reference, "cases": cases}


def contact_frame(rec: Recording, contact: npt.ArrayLike) -> int | None:
    """The shake-phase frame whose grip midpoint is nearest the point of contact (or None)."""
    left, right = (str(a) for a in rec["arms"][:2])
    idx = shake_frames(rec, left, right)
    if idx.size == 0:
        return None
    mid = 0.5 * (rec[f"{left}/hand_m"][idx] + rec[f"{right}/hand_m"][idx])
    d = np.linalg.norm(mid - np.asarray(contact, dtype=np.float64), axis=1)
    return int(idx[int(np.argmin(d))])


# --- presenting -----------------------------------------------------------------------------------
def _f(v: Any, spec: str = ".2f") -> str:
    return "–" if v is None else format(v, spec)


def table3_markdown(table3: Mapping[str, Any]) -> str:
    """Our Table 3 beside the paper's: errors in mm and in % of reach, and per-frame cost."""
    head = ("| Configuration | Error | Ours mean ± std [mm] | Ours [% reach] | "
            "Paper mean ± std [units ≈ cm] | Paper [% reach] |")
    lines = [head, "|---|---|---:|---:|---:|---:|"]
    for key, row in table3.items():
        name = f"{key} — {PAPER_CONFIG_NAMES[key]}" if key in PAPER_CONFIG_NAMES else key
        ours, paper = row["ours"], row["paper"]
        for m in METRICS:
            if "shake_errors_mm" in ours:
                e, p = ours["shake_errors_mm"][m], ours["shake_errors_pct_reach"][m]
                o_mm = f"{_f(e['mean'])} ± {_f(e['std'])}"
                o_pct = f"{_f(p['mean'], '.2f')} ± {_f(p['std'], '.2f')}"
            else:
                o_mm = o_pct = ours["outcome"]
            if paper is not None:
                pm = paper[m]
                p_u = f"{pm['mean']:.2f} ± {pm['std']:.2f}"
                p_pct = f"{pm['mean_pct_reach']:.2f} ± {pm['std_pct_reach']:.2f}"
            else:
                p_u = p_pct = "–"
            lines.append(f"| {name if m == 'complete' else ''} | {METRIC_LABELS[m]} | {o_mm} | "
                         f"{o_pct} | {p_u} | {p_pct} |")
    lines += ["", "| Configuration | Controllers per frame [µs] (left + right) | Whole frame "
              "median / p99 [µs] | Limit violations | Paper [CPU ticks / frame] |",
              "|---|---:|---:|---:|---:|"]
    for key, row in table3.items():
        ours, paper = row["ours"], row["paper"]
        if "controller_step_us" not in ours:
            lines.append(f"| {key} | {ours['outcome']} | – | – | – |")
            continue
        st = ours["controller_step_us"]
        names = list(st)
        ctl = (f"{_f(ours['controller_frame_us'], '.0f')} ("
               + " + ".join(_f(st[n]["median"], ".0f") for n in names) + ")")
        fr = f"{_f(ours['frame_us']['median'], '.0f')} / {_f(ours['frame_us']['p99'], '.0f')}"
        ticks = "–" if paper is None or paper["ticks_per_frame"] is None else str(
            paper["ticks_per_frame"])
        if paper is not None and paper["ticks_per_frame"] is None:
            ticks = "N/A"
        lines.append(f"| {key} | {ctl} | {fr} | {ours['limit_violations']} | {ticks} |")
    return "\n".join(lines)


def table1_markdown(table1: Mapping[str, Any]) -> str:
    """A markdown table of our side-view angles and shake ratio beside the paper's Table 1.

    Ours are measured the paper's way, the design values in brackets; the paper's shake ratio
    is its 35 %.
    """
    lines = ["| Run | EF [deg] | SF [deg] | SE [deg] | Shake / elbow distance |",
             "|---|---:|---:|---:|---:|"]
    for group, row in table1["paper"].items():
        cells = " | ".join(f"{row[a][0]:.1f} ± {row[a][1]:.1f}" for a in ANGLES)
        ratio = f"{100 * table1['paper_shake_ratio']:.0f} % (all groups)"
        lines.append(f"| paper, {group} | {cells} | {ratio} |")
    for label, e in table1["ours"].items():
        if e.get("angles_deg") is None or e["angles_deg"].get("SE") is None:
            lines.append(f"| {label} | {e['outcome']} | | | |")
            continue
        design = e.get("design_angles_deg") or {}
        cells = " | ".join(f"{_f(e['angles_deg'][a], '.1f')} [{_f(design.get(a), '.1f')}]"
                           for a in ANGLES)
        ratio = f"{_f(e['shake_ratio'], '.3f')} [{_f(e['design_shake_ratio'], '.3f')}]"
        lines.append(f"| {label} | {cells} | {ratio} |")
    return "\n".join(lines)


def figure_markdown(fig: Mapping[str, Any]) -> str:
    """One adaptation figure's cases: contact point and its shift."""
    lines = [
        "| Case | Outcome | Contact point x, y, z [mm] | From shoulder midpoint toward right [mm] "
        "| Shift from reference [mm] | Toward right [mm] | Weight (0 = left, 1 = right) |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for c in fig["cases"]:
        label = c["label"] + (" (reference)" if c["reference"] else "")
        if "contact_point_mm" not in c:
            lines.append(f"| {label} | {c['outcome']}: {c.get('error', '')} | | | | | |")
            continue
        cp = ", ".join(f"{v:.1f}" for v in c["contact_point_mm"])
        sh = ("–" if c["shift_from_reference_mm"] is None
              else ", ".join(f"{v:.1f}" for v in c["shift_from_reference_mm"]))
        lines.append(f"| {label} | {c['outcome']} | {cp} | "
                     f"{c['from_midpoint_toward_right_mm']:.1f} | {sh} | "
                     f"{_f(c['shift_toward_right_mm'], '.1f')} | "
                     f"{_f(c['contact_weight'], '.3f')} |")
    return "\n".join(lines)


def markdown_report(data: Mapping[str, Any]) -> str:
    """``report.md``: Table 3 beside the paper's, Fig. 9-style plots and Figs. 10-12."""
    s = data["settings"]
    m = data["machine"]
    parts = [
        "# The paper's experiment on the mock backend",
        "",
        f"{data['runs']} handshakes on the mock backend at {s['rate_hz']:g} Hz, {s['shakes']} "
        f"shakes at {s['shake_hz']:g} Hz; {m['cpu']}, {m['cores']} cores, Python "
        f"{m['python']}.",
        "",
        "## Table 3: controller configurations",
        "",
        "The paper measures in engine units (≈ 1 cm) on human-size characters; we measure in mm on "
        "a desk arm of 0.35 m reach. The % of reach columns compare like with like: ours relative "
        f"to each arm's reach, the paper's relative to a ~{PAPER_REACH_M:g} m human reach. "
        "The paper's performance is CPU ticks per frame on an i7-2600; ours is microseconds, so "
        "only the ranking compares.",
        "",
        table3_markdown(data["table3"]),
        "",
    ]
    parts += [
        "## Table 1: the side view of the shake (section 4.1.2)",
        "",
        "Measured on each recording as the paper measured its videos: the frames of the lowest "
        "and the highest grip position make the quadrilateral, the elbow line is taken at the "
        "lowest frame; EF is the elbow line's elevation (positive: the right elbow higher), SF "
        "the shake line's angle from the floor, SE the angle between them (SF = SE + EF). The "
        "plan's values in brackets. The paper's people stood as they liked; our EF is the tilt "
        "the arms' geometry gives (arms of different size, the contact shifted by dominance).",
        "",
        table1_markdown(data["table1"]),
        "",
    ]
    plots = [(k, r["plot"]) for k, r in data["table3"].items() if r.get("plot")]
    if plots:
        parts += ["### Errors over the shake phase (like Fig. 9)", ""]
        parts += [f"![{k}]({p})" for k, p in plots]
        parts.append("")
    for fig in data["figures"].values():
        parts += [f"## {fig['title']}", ""]
        if fig["image"]:
            parts += [f"![{fig['title']}]({fig['image']})", ""]
        parts += [figure_markdown(fig), ""]
        twins = [c for c in fig["cases"] if c.get("twin_image")]
        if twins:
            parts += ["MuJoCo twin at the contact frame:", ""]
            parts += [f"![{c['label']}]({c['twin_image']})" for c in twins]
            parts.append("")
    return "\n".join(parts)


__all__ = [
    "FIGURES",
    "PAPER_CONFIGS",
    "PAPER_REACH_M",
    "PAPER_SHAKE_RATIO",
    "PAPER_TABLE1",
    "PAPER_TABLE3",
    "PAPER_UNIT_M",
    "Case",
    "ExperimentConfig",
    "FigureSpec",
    "config_key",
    "contact_frame",
    "figure_specs",
    "markdown_report",
    "run_paper_experiment",
    "table1_markdown",
    "table3_markdown",
]
