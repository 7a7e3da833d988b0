"""Running sweeps: results files, resume, determinism across worker counts, lost workers,
progress, maps and the command line. Sweeps here are a handful of points."""

from __future__ import annotations

import functools
import io
import json
import math
import sys
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("pyarrow", reason="sweeps need the optional extra hs_robot[sweep]")

import sweep_fixtures
from sweep_fixtures import comparable

from hs_robot.cli import main
from hs_robot.errors import ConfigError, HsRobotError
from hs_robot.sweep import (
    LocalEngine,
    SweepSpec,
    parse_param,
    read_points,
    run_sweep,
)
from hs_robot.sweep.engines import batches_of
from hs_robot.sweep.point import report_figures, run_points
from hs_robot.sweep.progress import Progress, format_duration
from hs_robot.sweep.store import ResultStore

#: 4 points: two infeasible (arms 0.20 m apart are too close), two that shake.
SMALL = SweepSpec(axes=(parse_param("separation=0.20,0.40"),
                        parse_param("right_yaw_deg=0,20")))
FEAS = SweepSpec(axes=(parse_param("separation=0.2:0.8:0.2"),
                       parse_param("right_yaw_deg=-60,0,60")), feasibility_only=True)


@pytest.fixture(scope="module")
def small_serial(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """SMALL run in this process, once for the module."""
    d = tmp_path_factory.mktemp("small")
    return d, run_sweep(SMALL, d, engine=LocalEngine(1), quiet=True)


def test_sweep_writes_points_summary_and_grid(small_serial: tuple[Path, dict[str, Any]]
                                              ) -> None:
    """points.parquet has one row a point with unit-suffixed columns; summary.json counts."""
    d, summary = small_serial
    rows = read_points(d).to_pylist()
    assert [r["point"] for r in rows] == [0, 1, 2, 3]
    assert {"separation_m", "right_yaw_deg", "outcome", "reason", "complete_error_mm",
            "hand1_error_mm", "hand2_error_mm", "EF_deg", "SF_deg", "SE_deg", "shake_ratio",
            "frame_median_us", "duration_s", "elbow_distance_mm"} <= set(rows[0])
    by = {(r["separation_m"], r["right_yaw_deg"]): r for r in rows}
    bad = by[(0.20, 0.0)]
    assert bad["outcome"] == "infeasible" and "no contact point" in bad["reason"]
    assert bad["complete_error_mm"] is None and bad["feasible"] is False
    good = by[(0.40, 0.0)]
    assert good["outcome"] == "shook" and good["reason"] == ""
    assert 0.0 < good["complete_error_mm"] < 2.0
    assert good["shake_ratio"] == pytest.approx(0.35, abs=0.01)  # the paper's 35 %
    assert good["SE_deg"] == pytest.approx(90.0, abs=1.0)
    assert good["duration_s"] > 0 and good["frames"] > 100
    s = json.loads((d / "summary.json").read_text())
    assert s == json.loads(json.dumps(summary))
    assert {k: s[k] for k in ("points", "shook", "failed", "engine", "workers")} == {
        "points": 4, "shook": 2, "failed": 2, "engine": "local", "workers": 1}
    assert s["wall_s"] > 0 and s["outcomes"] == {"infeasible": 2, "shook": 2}
    grid = json.loads((d / "sweep.json").read_text())
    assert grid["axes"] == {"separation": [0.2, 0.4], "right_yaw_deg": [0.0, 20.0]}


def test_same_points_same_numbers_with_two_workers(
        small_serial: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    """Two worker processes give every point exactly the numbers of the in-process run."""
    d, _ = small_serial
    s = run_sweep(SMALL, tmp_path, engine=LocalEngine(2), quiet=True)
    assert s["workers"] == 2 and s["points"] == 4
    assert comparable(read_points(tmp_path).to_pylist()) == comparable(
        read_points(d).to_pylist())


def test_feasibility_map_is_the_same_on_one_and_two_workers(tmp_path: Path) -> None:
    """The vectorised feasibility check gives the same rows in process and on two workers,
    and agrees with full planning point by point."""
    from hs_robot.handshake.model import plan_handshake

    a = run_sweep(FEAS, tmp_path / "one", engine=LocalEngine(1), quiet=True)
    b = run_sweep(FEAS, tmp_path / "two", engine=LocalEngine(2), quiet=True)
    ra = read_points(tmp_path / "one").to_pylist()
    assert comparable(ra) == comparable(read_points(tmp_path / "two").to_pylist())
    assert a["mode"] == b["mode"] == "feasibility"
    assert {r["outcome"] for r in ra} == {"feasible", "infeasible"}
    for p, r in zip(FEAS.points(), ra):
        left, right = FEAS.settings(p).characters()
        try:
            plan = plan_handshake(left, right)
        except HsRobotError:
            assert r["outcome"] == "infeasible"
        else:
            assert r["outcome"] == "feasible" and r["contact_weight"] == plan.weight


def test_resume_skips_finished_points(small_serial: tuple[Path, dict[str, Any]],
                                      tmp_path: Path) -> None:
    """A wider grid resumed on a finished sweep computes only the new points and keeps the old
    rows as they were (renumbered to the new grid); without --resume an existing sweep is
    refused."""
    d, _ = small_serial
    first = SweepSpec(axes=(parse_param("separation=0.40"), parse_param("right_yaw_deg=0,20")))
    run_sweep(first, tmp_path, engine=LocalEngine(1), quiet=True)
    before = read_points(tmp_path).to_pylist()
    with pytest.raises(ConfigError, match="already holds a sweep; pass --resume"):
        run_sweep(SMALL, tmp_path, engine=LocalEngine(1), quiet=True)
    s = run_sweep(SMALL, tmp_path, engine=LocalEngine(1), quiet=True, resume=True)
    assert (s["computed"], s["skipped"], s["points"]) == (2, 2, 4)
    after = read_points(tmp_path).to_pylist()
    ids = [r["point_id"] for r in after]
    assert len(set(ids)) == len(ids) == 4
    old = {r["point_id"]: r for r in before}
    for r in after:
        if r["point_id"] in old:  # untouched, timing included; numbered as in the new grid
            assert {**r, "point": None} == {**old[r["point_id"]], "point": None}
    assert comparable(after) == comparable(read_points(d).to_pylist())
    again = run_sweep(SMALL, tmp_path, engine=LocalEngine(1), quiet=True, resume=True)
    assert again["computed"] == 0 and again["points"] == 4


def test_rows_flushed_before_a_crash_count_on_resume(tmp_path: Path) -> None:
    """Part files written while a sweep ran are found by --resume even if the sweep never got
    to merge them, and a point is never stored twice."""
    points = list(SMALL.points())
    rows = run_points(SMALL, points[2:3])
    store = ResultStore(tmp_path, flush_rows=1)
    store.add(rows)  # flushed to a part at once; no close(): the process "died" here
    assert not (tmp_path / "points.parquet").exists()
    with pytest.raises(ConfigError):
        ResultStore(tmp_path)
    again = ResultStore(tmp_path, resume=True)
    assert again.recorded == {rows[0]["point_id"]}
    assert again.add(rows) == [] and again.duplicates == 1
    s = run_sweep(SMALL, tmp_path, engine=LocalEngine(1), quiet=True, resume=True)
    assert (s["computed"], s["points"], s["duplicates_dropped"]) == (3, 4, 0)
    assert not (tmp_path / "parts").exists()  # merged into points.parquet


def test_killed_worker_points_rerun_and_nothing_is_recorded_twice(
        small_serial: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    """A worker that dies mid-batch loses nothing: its points run again on a new worker, every
    point is recorded once, with the numbers of an undisturbed run."""
    d, _ = small_serial
    marker = tmp_path / "died"
    work = functools.partial(sweep_fixtures.die_once, str(marker), 2)
    points = list(SMALL.points())
    rows: list[dict[str, Any]] = []
    stats = LocalEngine(2).run(work, SMALL, batches_of(points, 1), rows.extend)
    assert marker.exists()  # the worker did die
    assert stats.lost_workers >= 1 and stats.reruns >= 1 and stats.failed_batches == 0
    assert sorted(r["point"] for r in rows) == [0, 1, 2, 3]
    assert comparable(rows) == comparable(read_points(d).to_pylist())


def test_batch_that_keeps_killing_workers_becomes_error_rows(tmp_path: Path) -> None:
    """A batch whose worker dies every time is given up after max_attempts and recorded as
    'error' rows; the other points are unaffected."""
    counter = tmp_path / "deaths"
    work = functools.partial(sweep_fixtures.die_always, 1, str(counter))
    points = list(SMALL.points())[:3]
    rows: list[dict[str, Any]] = []
    stats = LocalEngine(2, max_attempts=2).run(work, SMALL, batches_of(points, 1),
                                               rows.extend)
    assert counter.read_text() == "xx"  # two attempts, then given up
    assert stats.failed_batches == 1
    by = {r["point"]: r for r in rows}
    assert sorted(by) == [0, 1, 2]
    assert by[1]["outcome"] == "error" and "worker lost 2 times" in by[1]["reason"]
    assert by[2]["outcome"] == "shook"


def test_progress_shows_rate_eta_and_outcomes() -> None:
    """The progress line counts points, their rate and the time left, on an injected clock."""
    now = [100.0]
    out = io.StringIO()
    p = Progress(10, skipped=2, stream=out, clock=lambda: now[0], tty=False, log_interval_s=0.0)
    now[0] = 102.0
    p.update([{"outcome": "shook"}, {"outcome": "infeasible"}])
    line = out.getvalue().strip()
    assert line.startswith("sweep 2/10  20% [####................]")
    assert "1.0 points/s" in line and "ETA 0:08" in line and "ok 1 failed 1" in line
    assert "(2 done before)" in line
    assert format_duration(3725) == "1:02:05" and format_duration(59.6) == "1:00"


def test_report_keys_are_carried_through_as_columns() -> None:
    """Report figures beyond the named ones become columns, unit suffix kept last."""
    from hs_robot.handshake.run import HandshakeSettings, run_handshake

    r = dict(run_handshake(HandshakeSettings(shakes=1)).report)
    r["paper_errors_mm"] = {"complete": {"mean": 1.5}, "hand1": 2}
    r["grip"] = {"contact_fraction": 0.9, "normal_force_n": {"mean": 3.0}}
    r["min_link_distance_mm"] = 12.0
    row = report_figures(r)
    assert row["paper_errors_complete_mean_mm"] == 1.5 and row["paper_errors_hand1_mm"] == 2.0
    assert row["grip_contact_fraction"] == 0.9 and row["grip_normal_force_mean_n"] == 3.0
    assert row["min_link_distance_mm"] == 12.0
    assert row["shake_ratio"] == r["shake_ratio"]  # measured the paper's way
    assert row["shake_ratio"] == pytest.approx(r["shake_distance_measured_mm"]
                                               / r["elbow_distance_measured_mm"])


def test_map_plot_of_a_sweep(small_serial: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    """`sweep plot` draws both panels to a PNG; a sweep varying one parameter is refused."""
    from hs_robot.sweep.plot import _cells, plot_map

    d, _ = small_serial
    out = plot_map(d, path=tmp_path / "map.png")
    assert out.stat().st_size > 5000
    rows = read_points(d).to_pylist()
    frac, mean = _cells(rows, "separation_m", "right_yaw_deg", [0.2, 0.4], [0.0, 20.0],
                        "complete_error_mm")
    assert frac.tolist() == [[0.0, 1.0], [0.0, 1.0]]
    assert math.isnan(mean[0][0]) and mean[0][1] > 0
    one = SweepSpec(axes=(parse_param("separation=0.4"),))
    run_sweep(one, tmp_path / "one", engine=LocalEngine(1), quiet=True)
    with pytest.raises(ConfigError, match="needs two parameters"):
        plot_map(tmp_path / "one")
    with pytest.raises(ConfigError, match="no such parameter"):
        plot_map(d, x="separation", y="elbow")


def test_cli_sweep_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`hs-robot sweep` runs a grid and `sweep plot` maps it; bad input exits 2 naming the
    parameter and its range."""
    out = tmp_path / "s"
    assert main(["sweep", "--param", "separation=0.4,0.44", "--param",
                 "left_dominance=0.3,0.7", "--workers", "1", "--quiet", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "4 points: 4 shook" in text and "points.parquet" in text
    assert main(["sweep", "plot", str(out), "--out", str(tmp_path / "m.png")]) == 0
    assert (tmp_path / "m.png").exists()
    assert main(["sweep", "--param", "left_scale=-1", "--out", str(tmp_path / "x")]) == 2
    assert "--param: left_scale: must be in (0, 10], got -1" in capsys.readouterr().err
    assert main(["sweep", "--param", "shakes=1", "--backend", "dynamixel",
                 "--out", str(tmp_path / "x")]) == 2
    assert main(["sweep", "--param", "shakes=1"]) == 2
    assert "--out" in capsys.readouterr().err


def test_missing_extras_are_one_clear_error(monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str],
                                            tmp_path: Path) -> None:
    """Without ray, --ray says which extra to install (exit 2); without pyarrow, so does
    sweep."""
    monkeypatch.setitem(sys.modules, "ray", None)
    assert main(["sweep", "--param", "shakes=1", "--ray", "--out", str(tmp_path / "r")]) == 2
    assert ("--ray needs the optional extra: pip install 'hs_robot[ray]'"
            in capsys.readouterr().err)
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    assert main(["sweep", "--param", "shakes=1", "--out", str(tmp_path / "p")]) == 2
    assert "pip install 'hs_robot[sweep]'" in capsys.readouterr().err


def test_ctrl_c_stops_the_sweep_and_leaves_the_point_for_resume(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C during a point's run (the bridge stops the arms safely and reports a fault) stops
    the sweep: that point is not recorded as 'aborted', the finished ones are kept, and
    --resume computes the rest."""
    from hs_robot.hal.mock import MockBackend

    spec = SweepSpec(axes=(parse_param("separation=0.38,0.40,0.42"),))
    real = MockBackend.advance
    calls = {"n": 0}

    def advance(self: MockBackend, dt: float) -> None:
        calls["n"] += 1
        if calls["n"] == 400:  # inside the second point's run
            raise KeyboardInterrupt
        real(self, dt)

    monkeypatch.setattr(MockBackend, "advance", advance)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path, engine=LocalEngine(1), quiet=True)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["interrupted"] is True and s["points"] == 1 and s["outcomes"] == {"shook": 1}
    monkeypatch.setattr(MockBackend, "advance", real)
    again = run_sweep(spec, tmp_path, engine=LocalEngine(1), quiet=True, resume=True)
    assert (again["computed"], again["points"], again["shook"]) == (2, 3, 3)


def test_feasibility_only_plans_at_each_points_shake_frequency() -> None:
    """A pair too fast to shake at 2 Hz (scale 0.6 facing 1.5) is feasible at 1 Hz in a
    feasibility-only sweep: each point is planned at its own ``shake_hz``."""
    from hs_robot.sweep.point import feasibility_points

    spec = SweepSpec(axes=(parse_param("shake_hz=1,2"), parse_param("left_scale=0.6"),
                           parse_param("right_scale=1.5"), parse_param("separation=0.42")),
                     feasibility_only=True)
    rows = feasibility_points(spec, list(spec.points()))
    by = {r["shake_hz"]: r for r in rows}
    assert by[1.0]["feasible"] and not by[2.0]["feasible"]
    assert "faster than its speed limit" in by[2.0]["reason"]
