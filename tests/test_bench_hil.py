"""The person-handshake benchmark (``hs-robot bench hil``): its rows, summary and table, on a
reduced plan (mock, one frequency, two dominances). Figures only: nothing here asserts how
well or how fast anything ran, only that every figure is there and consistent."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from hs_robot.bench import hil as bench
from hs_robot.cli import main
from hs_robot.errors import ConfigError


@pytest.fixture(scope="module")
def data() -> dict[str, Any]:
    return bench.measure(backends=("mock",), frequencies=(3.0,), dominance=(0.0, 1.0))


def test_the_plan_has_a_grid_a_delay_and_a_sweep_row_for_each_setting(data: dict[str, Any]
                                                                      ) -> None:
    """Steady, +30 % and -30 % people; the 60 ms delay with the prediction (synchronised with
    the hand), without it (synchronised with the person) and with neither; one sweep row per
    dominance, with its pull and its contact between the shoulders; every row with its grip."""
    assert [r["label"] for r in data["grid"]] == ["grid mock 3 Hz chirp +0",
                                                  "grid mock 3 Hz chirp +0.3",
                                                  "grid mock 3 Hz chirp -0.3"]
    assert [(r["sync_to"], r["predict"]) for r in data["delay"]] == [
        ("hand", True), ("person", False), ("hand", False)]
    assert [r["prediction"]["active"] for r in data["delay"]] == [True, False, False]
    assert data["summary"]["delay_rows"] == 1
    assert all(set(r["meets"]) == {"phase_rms_deg"} for r in data["delay"])
    assert all("delay_ms=60" in r["person"] for r in data["delay"])
    rows = data["dominance"]["rows"]
    assert [r["dominance"] for r in rows] == [0.0, 1.0] and rows[1]["pull"] == 1.0
    assert all(0.0 < r["contact_fraction"] < 1.0 for r in rows)
    for r in data["grid"] + data["delay"] + rows:
        assert r["outcome"] == "shook"
        assert set(r["joint_fraction_of_no_load"]) >= {"shoulder_pan", "wrist_roll"}
        assert r["grip"]["force_target_n"] == pytest.approx(2.5)  # the mock measures no force
        assert r["grip"]["force_median_n"] is None
    for r in data["grid"]:
        assert set(r["meets"]) == {"lock_cycles", "freq_error_hz", "phase_rms_deg", "plv",
                                   "separation_mm", "joint_speed"}
    assert data["summary"]["grid_rows"] == 3
    assert set(data["dominance"]["monotone"]) == {"frequency", "contact"}


def test_the_delay_rows_with_the_prediction_are_run_over_more_noise_seeds(
        data: dict[str, Any]) -> None:
    """The row with the prediction again at seeds 1-4: one cell per backend and frequency with
    a figure per seed, its worst and mean, and the counts in the summary."""
    ds = data["delay_seeds"]
    assert ds["seeds"] == [0, 1, 2, 3, 4] and ds["runs"] == 5
    (cell,) = ds["cells"]
    assert (cell["backend"], cell["hz"], cell["runs"]) == ("mock", 3.0, 5)
    figures = list(cell["phase_rms_deg"].values())
    assert cell["phase_rms_deg"]["0"] == \
        data["delay"][0]["synchrony"]["versus"]["person"]["phase_rms_deg"]
    assert cell["worst_deg"] == max(figures) == ds["worst_deg"]
    assert cell["mean_deg"] == pytest.approx(sum(figures) / 5)
    assert cell["meeting_target"] == sum(v <= bench.TARGETS["delay_phase_rms_deg_max"]
                                         for v in figures) == ds["meeting_target"]
    assert data["summary"]["delay_seed_runs"] == 5
    assert data["summary"]["delay_seeds_phase_rms_deg_max"] == ds["worst_deg"]


def test_the_table_shows_every_row_and_its_targets(data: dict[str, Any]) -> None:
    """The text has the grid with its targets, the delay rows, the sweep and the speeds."""
    text = bench.table(data)
    for needle in ("grid (partner follows", "60 ms input delay", "over noise seeds 0,1,2,3,4",
                   "dominance sweep",
                   "partner joint speeds", "monotone:", "grid rows meeting every target"):
        assert needle in text, needle
    assert text.count("mock ") >= 5


def test_the_bench_amplitudes_keep_the_peak_hand_speed() -> None:
    """40 mm at 1.5 Hz; faster people shake smaller, at the same peak hand speed."""
    assert bench.amplitude_mm(1.5) == pytest.approx(40.0)
    for hz in (2.0, 3.0, 5.0):
        assert bench.amplitude_mm(hz) * 1e-3 * 2 * 3.141592653589793 * hz == pytest.approx(
            bench.PEAK_SPEED_MPS)


def test_bad_arguments_are_refused_before_anything_runs(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    """An unknown backend or a frequency out of range is one line naming the flag, exit 2."""
    with pytest.raises(ConfigError, match="backends"):
        bench.measure(backends=("dynamixel",))
    with pytest.raises(ConfigError, match="delay_seeds"):
        bench.measure(delay_seeds=-1)
    assert main(["bench", "hil", "--backends", "gazebo"]) == 2
    assert "--backends" in capsys.readouterr().err
    assert main(["bench", "hil", "--frequencies", "12"]) == 2
    assert "--frequencies" in capsys.readouterr().err
    assert main(["bench", "hil", "--json", str(tmp_path)]) == 2
