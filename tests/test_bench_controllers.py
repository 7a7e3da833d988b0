"""The controller benchmark at a reduced size: its figures' structure, not their values."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hs_robot.bench import controllers as bench
from hs_robot.bench import mink_peer
from hs_robot.cli import main
from hs_robot.errors import ConfigError

NAMES = ["jt", "ccd", "fuzzy", "dls"]
TINY = {"settle_s": 0.2, "measure_s": 0.5, "static_targets": 3, "static_s": 0.5, "repeats": 1}
MINK = pytest.mark.skipif(not mink_peer.available(),
                          reason=mink_peer.missing_reason() or "mink available")


@pytest.fixture(scope="module")
def data() -> dict:  # type: ignore[type-arg]
    return bench.measure(NAMES, **TINY)  # type: ignore[arg-type]


def _check_entry(entry: dict, static_targets: int) -> None:  # type: ignore[type-arg]
    assert set(entry) == {"track_2hz", "track_4hz", "shake", "static"}
    for case in bench.TIMED_CASES:
        t = entry[case]
        assert {"error_mm", "cost_us"} <= set(t)
        assert set(t["error_mm"]) == {"mean", "std", "max"}
        assert set(t["cost_us"]) == {"median", "p99"}
        values = [*t["error_mm"].values(), *t["cost_us"].values()]
        assert all(isinstance(v, float) and math.isfinite(v) for v in values)
        assert 0.0 <= t["error_mm"]["mean"] <= t["error_mm"]["max"]
    for case in ("track_2hz", "track_4hz"):
        assert math.isfinite(entry[case]["lag_ms"])
    normal = entry["shake"]["normal_error_deg"]
    assert 0.0 <= normal["mean"] <= normal["max"] <= 180.0
    s = entry["static"]
    assert {"success_rate", "median_iterations", "median_time_to_converge_ms",
            "flagged_unreachable", "failures_stalled", "joint_space_paths",
            "max_step_fraction_of_cap"} <= set(s)
    assert 0.0 <= s["success_rate"] <= 1.0
    assert s["targets"] == static_targets
    assert 0.0 <= s["max_step_fraction_of_cap"] <= 1.0 + 1e-9


def test_json_keys(data: dict) -> None:  # type: ignore[type-arg]
    """The figures have the keys the issues ask for, with finite numbers; no peers unasked."""
    assert set(data) == {"controllers", "machine"}
    assert list(data["controllers"]) == NAMES
    for entry in data["controllers"].values():
        _check_entry(entry, 3)
    m = data["machine"]
    assert {"cpu", "cores", "python", "numpy"} <= set(m)
    json.dumps(data)  # serialisable as is


def test_table_lists_every_controller(data: dict) -> None:  # type: ignore[type-arg]
    """The printed table has a section per controller, the three timed cases and the goals."""
    text = bench.table(data)
    for name in NAMES:
        assert f"== {name} ==" in text
    assert "2 Hz" in text and "4 Hz" in text and "shake" in text
    assert "goals (issue 13):" in text and "run with --peers" in text


def test_shake_case_is_the_handshake_shake() -> None:
    """The shake case holds the grip, then travels the shake vector up and down (its length
    apart, 3 shakes at 2 Hz), with one horizontal palm normal throughout, starting on target."""
    from hs_robot.arm import ArmModel

    arm = ArmModel.default()
    case = bench.shake_case(arm)
    pos = np.array([t.position for t in case.targets])
    assert case.first == round(0.3 * bench.RATE_HZ)
    np.testing.assert_allclose(pos[: case.first] - pos[0], 0.0, atol=1e-12)  # the grip before
    travel = float(np.ptp(pos[:, 2]))
    assert 0.05 < travel < 0.2
    normals = np.array([t.normal for t in case.targets])
    np.testing.assert_allclose(normals - normals[0], 0.0, atol=1e-12)
    assert abs(normals[0][2]) < 1e-12
    assert float(np.linalg.norm(arm.fk(case.q0).hand - pos[0])) < 1e-6


def test_lag_of_a_delayed_sine() -> None:
    """The cross-correlation lag recovers a known delay, including a fraction of a frame."""
    dt = 1.0 / 60.0
    t = np.arange(180) * dt
    ref = np.sin(2 * math.pi * 2.0 * t)
    for delay in (0.0, 0.010, 0.025):
        sig = np.sin(2 * math.pi * 2.0 * (t - delay))
        assert bench.lag_s(ref, sig, dt, 0.5) == pytest.approx(delay, abs=1.5e-3)


def test_peers_skip_cleanly_without_mink(monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """`--peers` without mink installed runs our controllers, says why the peer was skipped
    (table and JSON) and exits 0."""
    monkeypatch.setattr(mink_peer, "missing_reason",
                        lambda: "mink not installed (pip install 'hs_robot[peers]')")
    data = bench.measure(["dls"], peers=True, **TINY)  # type: ignore[arg-type]
    assert data["peers"] == {"name": "mink",
                             "skipped": "mink not installed (pip install 'hs_robot[peers]')"}
    assert "vs_mink" not in data["controllers"]["dls"]["track_2hz"]
    assert "peers: mink skipped: mink not installed" in bench.table(data)
    assert main(["bench", "controllers", "--controllers", "dls", "--targets", "1",
                 "--repeats", "1", "--peers"]) == 0
    captured = capsys.readouterr()
    assert "peers: mink skipped" in captured.out
    assert "peers skipped: mink not installed" in captured.err


def test_missing_reason_names_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without mink or daqp importable the reason names the missing module and the extra."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "daqp" else real(name, *a))
    reason = mink_peer.missing_reason()
    assert reason is not None and "daqp" in reason and "hs_robot[peers]" in reason
    assert not mink_peer.available()
    with pytest.raises(ModuleNotFoundError, match="daqp"):
        mink_peer.MinkController(__import__("hs_robot.arm", fromlist=["ArmModel"])
                                 .ArmModel.default())


@MINK
def test_peers_compare_with_mink_on_a_tiny_task() -> None:
    """With mink installed, `peers` runs it on the same cases and adds our ratios to its
    figures; mink's hand follows the tracking target as closely as a QP per frame allows."""
    data = bench.measure(["dls"], peers=True, **TINY)  # type: ignore[arg-type]
    peer = data["peers"]
    assert peer["name"] == "mink" and peer["qp_solver"] == "daqp" and "skipped" not in peer
    _check_entry({k: v for k, v in peer.items()
                  if k in {"track_2hz", "track_4hz", "shake", "static"}}, 3)
    assert peer["track_2hz"]["error_mm"]["mean"] < 0.1
    for case in bench.TIMED_CASES:
        r = data["controllers"]["dls"][case]["vs_mink"]
        ours = data["controllers"]["dls"][case]
        assert r["error"] == pytest.approx(ours["error_mm"]["mean"]
                                           / peer[case]["error_mm"]["mean"])
        assert r["cost"] == pytest.approx(ours["cost_us"]["median"]
                                          / peer[case]["cost_us"]["median"])
    assert "mink_success_rate" in data["controllers"]["dls"]["static"]
    text = bench.table(data)
    assert "== mink " in text and "cost xmink" in text


@MINK
def test_mink_hand_site_is_our_hand() -> None:
    """The scene mink runs on puts its hand site where ArmModel puts the grip anchor."""
    import mujoco

    from hs_robot.arm import ArmModel

    arm = ArmModel.default()
    peer = mink_peer.MinkController(arm)
    rng = np.random.default_rng(4)
    for q in rng.uniform(arm.limits[:, 0], arm.limits[:, 1], size=(5, arm.n)):
        data = mujoco.MjData(peer.model)
        data.qpos[peer._adr] = q
        mujoco.mj_kinematics(peer.model, data)
        site = data.site("arm/hand").xpos
        np.testing.assert_allclose(site, arm.fk(q).hand, atol=1e-12)


def test_cli_run_writes_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`hs-robot bench controllers` for one controller prints the table and writes the JSON."""
    out = tmp_path / "bench.json"
    assert main(["bench", "controllers", "--controllers", "dls", "--targets", "2",
                 "--repeats", "1", "--json", str(out)]) == 0
    assert "== dls ==" in capsys.readouterr().out
    assert list(json.loads(out.read_text())["controllers"]) == ["dls"]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--controllers", "nope"], "--controllers: value: unknown controller 'nope'"),
        (["--targets", "0"], "--targets: value: must be in [1, 100000], got 0"),
        (["--repeats", "x"], "--repeats: value: 'x' is not an integer"),
    ],
)
def test_cli_rejects_bad_options(args: list[str], needle: str,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    """Unknown controllers and out-of-range sizes are one line naming the flag, exit 2."""
    assert main(["bench", "controllers", *args]) == 2
    assert needle in capsys.readouterr().err


def test_measure_checks_its_arguments_before_running() -> None:
    """The library names the field (never a flag) and refuses before any controller runs."""
    with pytest.raises(ConfigError, match=r"bench controllers: static_targets: must be in"):
        bench.measure(["dls"], static_targets=0)
