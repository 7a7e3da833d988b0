"""The paper experiment: Table 3 beside the paper's, the adaptation figures, report and JSON."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hs_robot.cli import main
from hs_robot.errors import HsRobotError
from hs_robot.experiment import (
    PAPER_REACH_M,
    ExperimentConfig,
    contact_frame,
    figure_specs,
    run_paper_experiment,
    table3_markdown,
)
from hs_robot.handshake.model import plan_handshake


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any],
                                                                    list[tuple[int, int, str]]]:
    """A reduced experiment: one configuration and Fig. 12, one shake per handshake."""
    out = tmp_path_factory.mktemp("experiment")
    calls: list[tuple[int, int, str]] = []
    cfg = ExperimentConfig(configs=(("ccd", "ccd"),), figures=("fig12",),
                           figure_controllers=("ccd", "ccd"), shakes=1)
    data = run_paper_experiment(out, cfg, progress=lambda i, n, s: calls.append((i, n, s)))
    return out, data, calls


def test_reduced_experiment_writes_report_images_and_json(
    experiment: tuple[Path, dict[str, Any], list[tuple[int, int, str]]]
) -> None:
    """report.md, the Fig. 9 and Fig. 12 PNGs and experiment.json with its keys are written."""
    out, data, _ = experiment
    saved = json.loads((out / "experiment.json").read_text())
    assert saved == json.loads(json.dumps(data))
    for key in ("schema", "table3", "figures", "units", "paper", "machine", "runs", "settings"):
        assert key in saved
    assert list(saved["table3"]) == ["ccd/ccd"] and list(saved["figures"]) == ["fig12"]
    for png in ("fig09_ccd-ccd.png", "fig12_dominance.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (out / "report.md").read_text()
    assert "Table 3" in report and "![" in report
    assert "(fig12_dominance.png)" in report and "(fig09_ccd-ccd.png)" in report
    assert "0.72 ± 0.46" in report  # the paper's CCD complete error beside ours


def test_side_view_is_reported_beside_the_papers_table1(
    experiment: tuple[Path, dict[str, Any], list[tuple[int, int, str]]]
) -> None:
    """Every run's EF/SF/SE and shake ratio, measured the paper's way and planned, stand in
    experiment.json and report.md beside the paper's Table 1 (group 1: EF 3.2 +- 1.2 deg)."""
    out, data, _ = experiment
    t1 = data["table1"]
    assert t1["paper"]["group 1 (male-male)"]["SE"] == [89.4, 2.2]
    assert t1["paper_shake_ratio"] == 0.35
    assert len(t1["ours"]) == data["runs"]
    for entry in t1["ours"].values():
        assert entry["outcome"] == "shook"
        assert entry["shake_ratio"] == pytest.approx(0.35, abs=0.01)
        assert entry["angles_deg"]["SE"] == pytest.approx(90.0, abs=1.0)
        assert entry["design_shake_ratio"] == pytest.approx(0.35, rel=1e-3)
    report = (out / "report.md").read_text()
    assert "Table 1" in report and "3.2 ± 1.2" in report and "89.4 ± 2.2" in report


def test_shared_scene_runs_once_and_progress_counts_runs(
    experiment: tuple[Path, dict[str, Any], list[tuple[int, int, str]]]
) -> None:
    """The ccd/ccd default scene serves Table 3 and Fig. 12's reference: 3 runs, counted 1..3."""
    _, data, calls = experiment
    assert data["runs"] == 3
    assert [(i, n) for i, n, _ in calls] == [(1, 3), (2, 3), (3, 3)]


def test_dominance_shifts_the_grip_toward_the_less_dominant(
    experiment: tuple[Path, dict[str, Any], list[tuple[int, int, str]]]
) -> None:
    """Fig. 12: 0.8/0.2 moves the contact toward right, 0.2/0.8 toward left, equal stays put."""
    _, data, _ = experiment
    cases = {c["label"]: c for c in data["figures"]["fig12"]["cases"]}
    assert cases["dominance 0.5 / 0.5"]["shift_toward_right_mm"] == pytest.approx(0.0)
    assert cases["dominance 0.5 / 0.5"]["from_midpoint_toward_right_mm"] == pytest.approx(
        0.0, abs=1e-6)
    toward_right = cases["dominance 0.8 / 0.2"]["shift_toward_right_mm"]
    toward_left = cases["dominance 0.2 / 0.8"]["shift_toward_right_mm"]
    assert toward_right > 1.0 and toward_left < -1.0
    assert toward_right == pytest.approx(-toward_left, rel=1e-6)  # mirror-symmetric scene
    for c in cases.values():
        assert c["outcome"] == "shook" and len(c["contact_point_mm"]) == 3


def test_percent_of_reach_uses_each_side_reach(
    experiment: tuple[Path, dict[str, Any], list[tuple[int, int, str]]]
) -> None:
    """Ours in % of our arm's reach, the paper's in % of a 0.65 m human reach (1 unit = 1 cm)."""
    _, data, _ = experiment
    row = data["table3"]["ccd/ccd"]
    ours, paper = row["ours"], row["paper"]
    e = ours["shake_errors_mm"]["complete"]["mean"]
    assert ours["shake_errors_pct_reach"]["complete"]["mean"] == pytest.approx(
        100 * e / ours["reach_mm"])
    assert paper["complete"]["mean_pct_reach"] == pytest.approx(100 * 0.0072 / PAPER_REACH_M)
    assert paper["ticks_per_frame"] == 300
    assert ours["limit_violations"] == 0


def test_table3_markdown_lists_every_metric_and_the_cost_rows(
    experiment: tuple[Path, dict[str, Any], list[tuple[int, int, str]]]
) -> None:
    """The table has Complete, Hand 1 and Hand 2 rows and a per-frame cost row per config."""
    _, data, _ = experiment
    md = table3_markdown(data["table3"])
    for label in ("Complete", "Hand 1", "Hand 2", "CCD (2)", "CPU ticks"):
        assert label in md
    assert "| ccd/ccd |" in md


def test_every_adaptation_case_has_a_common_contact() -> None:
    """All Figs. 10-12 scenes are feasible handshakes (planned before anything moves)."""
    specs = figure_specs(ExperimentConfig().base())
    assert set(specs) == {"fig10", "fig11", "fig12"}
    for spec in specs.values():
        for case in spec.cases:
            left, right = case.settings.characters()
            plan = plan_handshake(left, right)
            assert np.isfinite(plan.contact).all(), case.label


def test_contact_frame_is_the_shake_frame_nearest_the_contact() -> None:
    """contact_frame picks, among frames where both shake, the grip midpoint nearest contact."""
    t = np.arange(6) / 60.0
    hands = np.array([[0.0, 0, 0.3], [0, 0, 0.2], [0, 0, 0.11], [0, 0, 0.1], [0, 0, 0.12],
                      [0, 0, 0.1]])
    phase = np.array(["A1", "S1", "S1", "R1", "S1", "N1"])
    rec = {"t": t, "arms": np.array(["left", "right"]),
           "left/hand_m": hands, "right/hand_m": hands,
           "left/phase": phase, "right/phase": np.char.replace(phase, "1", "2")}
    assert contact_frame(rec, [0.0, 0.0, 0.1]) == 2  # frame 3 is nearer but not a shake frame
    none = {**rec, "left/phase": np.array(["N1"] * 6)}
    assert contact_frame(none, [0.0, 0.0, 0.1]) is None


def test_twin_images_without_renderer_fail_before_running(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--twin-images with no hs_robot.sim.render raises a clear error and runs nothing."""
    monkeypatch.setitem(sys.modules, "hs_robot.sim.render", None)  # import now fails
    calls: list[int] = []
    with pytest.raises(HsRobotError, match=r"hs_robot\.sim\.render"):
        run_paper_experiment(tmp_path, ExperimentConfig(twin_images=True),
                             progress=lambda i, n, s: calls.append(i))
    assert calls == []


def test_cli_twin_images_without_renderer_exit_2_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The command turns the missing renderer into one line on stderr and exit status 2."""
    monkeypatch.setitem(sys.modules, "hs_robot.sim.render", None)
    assert main(["experiment", "paper", "--twin-images", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--twin-images" in err


def test_twin_images_render_the_contact_frame(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With a renderer present, each adaptation case gets a still at its contact frame."""
    import types

    stills: list[tuple[list[str], Path, tuple[int, int]]] = []

    def render_still(arms: Any, qs: Any, path: Path, size: tuple[int, int] = (640, 480)) -> Path:
        assert set(arms) == set(qs)
        stills.append((sorted(qs), Path(path), size))
        Path(path).write_bytes(b"\x89PNG\r\n\x1a\n")
        return Path(path)

    fake = types.ModuleType("hs_robot.sim.render")
    fake.render_still = render_still  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "hs_robot.sim.render", fake)
    cfg = ExperimentConfig(configs=(), figures=("fig11",), figure_controllers=("ccd", "ccd"),
                           shakes=1, twin_images=True, fig9_plots=False)
    data = run_paper_experiment(tmp_path, cfg)
    cases = data["figures"]["fig11"]["cases"]
    assert [c["twin_image"] for c in cases] == ["twin_fig11_0.png", "twin_fig11_1.png"]
    assert [s[2] for s in stills] == [(640, 480)] * 2
    assert all(s[0] == ["left", "right"] for s in stills)
    assert "twin_fig11_1.png" in (tmp_path / "report.md").read_text()
