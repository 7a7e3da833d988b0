"""Running sweep points: a full handshake each, or the planner's batch feasibility check.

A point's row holds its parameters and what the run measured, SI with the unit in every column
name (``_m``, ``_mm``, ``_deg``, ``_us``, ``_s``). The functions here are what the engines ship
to their workers: top-level, taking (spec, points) and returning rows, so any process can run
them. A point that fails is a row (``outcome`` and ``reason``), never an exception: a sweep of
thousands does not stop for one.

Outcomes: ``shook`` (the handshake completed), ``aborted`` (a fault stopped the run),
``infeasible`` (no common contact with room for the shake: nothing ran), ``error`` (an
unexpected exception; ``reason`` names it), and for feasibility-only sweeps ``feasible``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from typing import Any

from hs_robot.errors import HsRobotError, InteractionError
from hs_robot.sweep.grid import SweepPoint, SweepSpec
from hs_robot.sweep.params import PARAMS

log = logging.getLogger(__name__)
Row = dict[str, Any]

#: Outcomes that count as a working handshake (for maps and summaries).
GOOD_OUTCOMES = ("shook", "feasible")
#: Report keys turned into the named columns below (anything else numeric is carried through).
_MAPPED = frozenset({
    "schema", "outcome", "fault", "backend", "controllers", "characters", "phases",
    "contact_point_m", "contact_weight", "elbow_distance_mm", "shake_distance_mm",
    "shake_distance_measured_mm", "shake_ratio", "angles_deg", "design_angles_deg",
    "shake_errors_mm",
    "controller_step_us", "frame_us", "limit_violations", "speed_clamps", "frames",
    "homing_frames", "rate_hz", "realtime", "missed_deadlines", "sim_time_s", "wall_time_s",
    "timing_s", "shakes", "shake_hz", "seed", "python",
})
_UNITS = ("mm", "deg", "m", "s", "us", "hz", "n", "rad")
#: Columns whose values are wall-clock measurements: they differ between runs of one point.
TIMING_COLUMNS = ("frame_median_us", "frame_p99_us", "left_step_median_us",
                  "right_step_median_us", "duration_s", "realtime_factor")
#: Typed columns every row has, in file order (after the parameter columns).
FIGURE_COLUMNS: dict[str, str] = {
    "outcome": "string",
    "reason": "string",
    "feasible": "bool_",
    "contact_weight": "float64",
    "contact_x_m": "float64",
    "contact_y_m": "float64",
    "contact_z_m": "float64",
    "elbow_distance_mm": "float64",
    "shake_distance_mm": "float64",
    "shake_distance_measured_mm": "float64",
    "shake_ratio": "float64",
    "EF_deg": "float64",
    "SF_deg": "float64",
    "SE_deg": "float64",
    "complete_error_mm": "float64",
    "complete_error_std_mm": "float64",
    "complete_error_max_mm": "float64",
    "hand1_error_mm": "float64",
    "hand1_error_max_mm": "float64",
    "hand2_error_mm": "float64",
    "hand2_error_max_mm": "float64",
    "limit_violations": "int64",
    "speed_clamps": "int64",
    "frames": "int64",
    "frame_median_us": "float64",
    "frame_p99_us": "float64",
    "left_step_median_us": "float64",
    "right_step_median_us": "float64",
    "duration_s": "float64",
}


def key_columns() -> dict[str, str]:
    """The identifying columns, then one per parameter, with their types."""
    cols = {"point": "int64", "point_id": "string", "controllers": "string",
            "backend": "string"}
    for spec in PARAMS.values():
        cols[spec.column] = "int64" if spec.integer else "float64"
    return cols


def base_row(spec: SweepSpec, point: SweepPoint) -> Row:
    """A row with the point's identity and parameters and every figure empty."""
    row: Row = {"point": point.index, "point_id": spec.point_id(point),
                "controllers": "/".join(point.controllers), "backend": spec.backend}
    for name, p in PARAMS.items():
        row[p.column] = point.values[name]
    for col in FIGURE_COLUMNS:
        row[col] = None
    return row


# --- full runs ------------------------------------------------------------------------------------
def run_points(spec: SweepSpec, points: Sequence[SweepPoint]) -> list[Row]:
    """Run each point's full handshake (planning and run); one row per point."""
    return [run_point(spec, p) for p in points]


def run_point(spec: SweepSpec, point: SweepPoint) -> Row:
    """One point's full handshake and its row."""
    from hs_robot.handshake.run import run_handshake

    row = base_row(spec, point)
    t0 = time.perf_counter()
    try:
        report = run_handshake(spec.settings(point)).report
    except InteractionError as exc:
        row.update(outcome="infeasible", reason=str(exc), feasible=False)
    except HsRobotError as exc:
        row.update(outcome="error", reason=f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # a bug in one point must not end a sweep of thousands
        log.error("sweep point %d failed", point.index, exc_info=exc)
        row.update(outcome="error", reason=f"unexpected {type(exc).__name__}: {exc}")
    else:
        _reraise_stop(report["fault"])
        row.update(report_figures(report))
    row["duration_s"] = time.perf_counter() - t0
    return row


def _reraise_stop(fault: str | None) -> None:
    """Raise again the Ctrl-C or SIGTERM that ended a run with ``fault``.

    A run stopped so is no result: the run reports it as a fault (the arms were stopped
    safely), but the sweep must stop and leave the point for ``--resume``.
    """
    from hs_robot.loop.faults import fault_text
    from hs_robot.signals import Terminated

    if fault == fault_text(KeyboardInterrupt()):
        raise KeyboardInterrupt
    if fault == fault_text(Terminated()):
        raise Terminated()


def report_figures(r: Mapping[str, Any]) -> Row:
    """The columns of one handshake report: the named figures, then its other numeric keys.

    Other numeric report keys are carried through with nested keys joined by ``_`` and the unit
    suffix kept last.
    """
    errors = r["shake_errors_mm"]
    angles = r["angles_deg"] or {}
    contact = r["contact_point_m"] or [None, None, None]
    elbow = r["elbow_distance_mm"]
    measured = r["shake_distance_measured_mm"]
    steps = r["controller_step_us"]
    out: Row = {
        "outcome": r["outcome"],
        "reason": r["fault"] or "",
        "feasible": True,
        "contact_weight": r["contact_weight"],
        "contact_x_m": contact[0],
        "contact_y_m": contact[1],
        "contact_z_m": contact[2],
        "elbow_distance_mm": elbow,
        "shake_distance_mm": r["shake_distance_mm"],
        "shake_distance_measured_mm": measured,
        # The paper's ratio, measured its way: lowest to highest grip over the elbow distance
        # at the lowest point.
        "shake_ratio": r["shake_ratio"],
        "EF_deg": angles.get("EF"),
        "SF_deg": angles.get("SF"),
        "SE_deg": angles.get("SE"),
        "complete_error_mm": errors["complete"]["mean"],
        "complete_error_std_mm": errors["complete"]["std"],
        "complete_error_max_mm": errors["complete"]["max"],
        "hand1_error_mm": errors["hand1"]["mean"],
        "hand1_error_max_mm": errors["hand1"]["max"],
        "hand2_error_mm": errors["hand2"]["mean"],
        "hand2_error_max_mm": errors["hand2"]["max"],
        "limit_violations": r["limit_violations"],
        "speed_clamps": r["speed_clamps"],
        "frames": r["frames"],
        "frame_median_us": r["frame_us"]["median"],
        "frame_p99_us": r["frame_us"]["p99"],
        "left_step_median_us": steps.get("left", {}).get("median"),
        "right_step_median_us": steps.get("right", {}).get("median"),
    }
    for key, value in r.items():
        if key not in _MAPPED:
            _carry(key, value, out)
    return out


def _carry(key: str, value: Any, out: Row) -> None:
    """Add numeric report values to ``out`` as columns, nested keys joined, the unit kept last.

    ``grip: {normal_force_n: {mean: x}}`` -> ``grip_normal_force_mean_n``; booleans stay
    booleans, everything else is left out.
    """
    if isinstance(value, bool):
        out.setdefault(key, value)
    elif isinstance(value, (int, float)):
        out.setdefault(key, float(value))
    elif isinstance(value, Mapping):
        stem, unit = _split_unit(key)
        for sub, v in value.items():
            sstem, sunit = _split_unit(str(sub))
            u = sunit or unit
            _carry(f"{stem}_{sstem}" + (f"_{u}" if u else ""), v, out)


def _split_unit(key: str) -> tuple[str, str]:
    stem, _, unit = key.rpartition("_")
    if stem and unit.lower() in _UNITS:
        return stem, unit
    return key, ""


# --- feasibility only ---------------------------------------------------------------------------
def feasibility_points(spec: SweepSpec, points: Sequence[SweepPoint]) -> list[Row]:
    """Plan every point in one vectorised call (:func:`hs_robot.handshake.model.plan_batch`).

    Can both arms reach a contact with room for the shake? Nothing runs.
    """
    from hs_robot.handshake.model import HandshakePlan, plan_batch

    t0 = time.perf_counter()
    rows = [base_row(spec, p) for p in points]
    # One batch per shake frequency: the planner checks the joints' speed along the shake.
    by_hz: dict[float, list[int]] = {}
    pairs = []
    for i, p in enumerate(points):
        settings = spec.settings(p)
        pairs.append(settings.characters())
        by_hz.setdefault(float(settings.shake_hz), []).append(i)
    plans: list[HandshakePlan | InteractionError] = [InteractionError("not planned")] * len(points)
    for hz, idx in by_hz.items():
        for i, plan in zip(idx, plan_batch([pairs[i] for i in idx], shake_hz=hz)):
            plans[i] = plan
    share = (time.perf_counter() - t0) / max(len(points), 1)
    for row, plan in zip(rows, plans):
        if isinstance(plan, InteractionError):
            row.update(outcome="infeasible", reason=str(plan), feasible=False)
        else:
            row.update(
                outcome="feasible", reason="", feasible=True, contact_weight=plan.weight,
                contact_x_m=float(plan.contact[0]), contact_y_m=float(plan.contact[1]),
                contact_z_m=float(plan.contact[2]),
                elbow_distance_mm=plan.elbow_distance * 1e3,
                shake_distance_mm=float((plan.shake @ plan.shake) ** 0.5) * 1e3,
            )
        row["duration_s"] = share  # the batch's time, shared out
    return rows


def points_function(spec: SweepSpec) -> Any:
    """What a worker runs for ``spec``'s points."""
    return feasibility_points if spec.feasibility_only else run_points
