"""The MuJoCo twin backend through the HAL: holding, lag, sag, the backend's invariants, a
controller on the twin, a full handshake with grip contact, and --view without a display."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest

from hs_robot.controllers import HandTarget, make_controller
from hs_robot.errors import ConfigError, NotConnectedError, SafetyError, TorqueDisabledError
from hs_robot.hal import Hal, make_backend
from hs_robot.sim.actuators import actuator_file
from hs_robot.sim.backend import MujocoBackend, MujocoOptions
from hs_robot.sim.scene import default_arms

DT = 1.0 / 60.0


@pytest.fixture(scope="module")
def no_gravity(tmp_path_factory: pytest.TempPathFactory) -> MujocoOptions:
    """The twin with gravity compensated: for the tests about lag, holding and convergence,
    which the (default) gravity sag would otherwise blur; the sag has its own tests."""
    p = tmp_path_factory.mktemp("gravcomp") / "gravcomp.toml"
    p.write_text(actuator_file().read_text().replace("gravcomp = false", "gravcomp = true"))
    return MujocoOptions(actuators=str(p))


def _run(hal: Hal, backend: MujocoBackend, targets: dict[str, np.ndarray], frames: int) -> None:
    for _ in range(frames):
        hal.send(targets)
        hal.advance()


def test_registry_builds_the_twin() -> None:
    """make_backend("mujoco") returns the twin with both arms in one model."""
    be = make_backend("mujoco", default_arms())
    assert isinstance(be, MujocoBackend)
    assert be.model.nu == 12


def _held_home(actuators: str | None = None) -> tuple[dict[str, np.ndarray], dict, dict]:
    """Connect the twin, hold home for 2 s of physics; (sag per arm [rad], the report's
    sag_deg, friction band per joint [rad])."""
    arms = default_arms()
    opts = {} if actuators is None else {"actuators": actuators}
    with make_backend("mujoco", arms, **opts) as be:
        assert isinstance(be, MujocoBackend)
        q0 = be.read_positions()
        for n, a in arms.items():
            assert np.allclose(q0[n], a.home)
        for _ in range(120):
            be.advance(DT)
        q = be.read_positions()
        report = be.report()
        band = {n: np.array([be.config.servo_for(j).friction_loss / be.config.servo_for(j).kp
                             for j in a.joint_names]) for n, a in arms.items()}
    return {n: q[n] - a.home for n, a in arms.items()}, report, band


def test_connect_starts_at_home_and_sags_as_reported() -> None:
    """By default the twin does not compensate gravity (the bridge sends no feed-forward on any
    backend): held at home for 2 s each joint gives way by the sag the report gives, gravity
    torque / position gain, within the servo's friction band; the elbow folds down."""
    sag, report, band = _held_home()
    assert report["twin"]["gravcomp"] is False
    for arm, dq in sag.items():
        names = default_arms()[arm].joint_names
        want = np.radians([report["sag_deg"][arm][j]["max"] for j in names])
        assert np.all(np.abs(np.abs(dq) - want) <= band[arm] + 2e-4), (dq, want)
        elbow = names.index("elbow_flex")
        assert 0.005 < dq[elbow] < 0.05  # positive elbow_flex folds the forearm down
        assert report["sag_deg"][arm]["elbow_flex"]["mean"] > 0.3
        assert report["sag_deg"][arm]["shoulder_pan"]["max"] == 0.0


def test_with_gravity_compensation_the_arm_holds_and_nothing_sags(tmp_path: Path) -> None:
    """With gravcomp on (a feed-forward standing in for gravity) home is held within 1 mrad
    and the report's sag is 0 on every joint."""
    p = tmp_path / "gravcomp.toml"
    p.write_text(actuator_file().read_text().replace("gravcomp = false", "gravcomp = true"))
    sag, report, _ = _held_home(str(p))
    assert report["twin"]["gravcomp"] is True
    for arm, dq in sag.items():
        assert np.max(np.abs(dq)) < 1e-3
        assert all(v == {"mean": 0.0, "max": 0.0} for v in report["sag_deg"][arm].values())


def test_positions_are_read_back_from_the_physics(no_gravity: MujocoOptions) -> None:
    """A written target is not a measured position: the joint lags, then converges."""
    arms = default_arms()
    with MujocoBackend(arms, no_gravity) as be:
        hal = Hal(be, DT)
        # Panned outward: the closed jaws' pads (in front of the palms) stay clear of each other.
        goal = {n: a.home + np.array([-0.3, -0.2, -0.3, 0.2, 0.3]) for n, a in arms.items()}
        hal.send(goal)
        assert np.allclose(be.read_positions()["left"], arms["left"].home)  # no time passed
        be.advance(DT)
        q1 = be.read_positions()["left"]
        sent = hal.last_sent("left")
        assert sent is not None
        assert np.max(np.abs(q1 - sent)) > 1e-3  # one frame is not enough: the servo lags
        _run(hal, be, goal, 90)
        q = be.read_positions()
        for n in arms:
            assert np.max(np.abs(q[n] - goal[n])) < 5e-3


def test_advance_splits_the_period_into_short_steps() -> None:
    """advance(1/60) integrates exactly 1/60 s in steps no longer than 2 ms."""
    with MujocoBackend(default_arms()) as be:
        be.advance(DT)
        assert be.model.opt.timestep <= 0.002 + 1e-12
        assert be.data.time == pytest.approx(DT, abs=1e-12)
        assert be.report()["twin"]["physics_steps_per_frame"] == math.ceil(DT / 0.002)
        with pytest.raises(ValueError):
            be.advance(0.0)


def test_backend_invariants(no_gravity: MujocoOptions) -> None:
    """Goals need a connection, finite values inside the limits, and no safe stop before."""
    arms = default_arms()
    be = MujocoBackend(arms, no_gravity)
    with pytest.raises(NotConnectedError):
        be.read_positions()
    be.connect()
    bad = arms["left"].home.copy()
    bad[0] = 5.0
    with pytest.raises(SafetyError, match="outside joint limits"):
        be.write_targets({"left": bad})
    with pytest.raises(SafetyError):
        be.write_targets({"left": np.full(5, np.nan)})
    be.advance(DT)
    held = be.read_positions()
    be.safe_stop()
    with pytest.raises(TorqueDisabledError):
        be.write_targets({n: a.home for n, a in arms.items()})
    for _ in range(30):
        be.advance(DT)
    after = be.read_positions()
    for n in arms:  # holding: the arms stay where the stop caught them
        assert np.max(np.abs(after[n] - held[n])) < 2e-3
    be.disconnect()
    be.disconnect()  # safe twice


def test_options_are_checked() -> None:
    """Unknown options and bad initial poses or video names are refused with ConfigError."""
    arms = default_arms()
    with pytest.raises(ConfigError, match="unknown option"):
        make_backend("mujoco", arms, port="/dev/ttyUSB0")
    with pytest.raises(ConfigError, match="unknown option"):
        make_backend("mujoco", arms, seed=3)  # nothing in the twin is random
    with pytest.raises(ConfigError, match="initial"):
        make_backend("mujoco", arms, initial={"left": [0.0, 9.0, 0.0, 0.0, 0.0]})
    with pytest.raises(ConfigError, match="video"):
        make_backend("mujoco", arms, video="out.avi")
    with pytest.raises(ConfigError, match="video_fps"):
        MujocoOptions(video_fps=0.5)
    with pytest.raises(ConfigError, match="video_size"):
        MujocoOptions(video_size=(640, 0))
    be = make_backend("mujoco", arms, initial={"left": [0.0, 0.5, 0.5, 0.0, 0.0]})
    be.connect()
    assert np.allclose(be.read_positions()["left"], [0.0, 0.5, 0.5, 0.0, 0.0])


def test_a_controller_reaches_a_static_target_on_the_twin(no_gravity: MujocoOptions) -> None:
    """The DLS controller, closing the loop on simulated positions, brings the hand within 2 mm
    of a reachable static target."""
    arms = default_arms()
    arm = arms["left"]
    ctl = make_controller("dls", arm)
    target = HandTarget(position=arm.neutral_hand() + np.array([0.05, 0.04, 0.05]))
    with MujocoBackend(arms, no_gravity) as be:
        hal = Hal(be, DT)
        for _ in range(150):
            q = hal.read()
            cmd = {"left": ctl.step(q["left"], target, DT), "right": arms["right"].home}
            hal.send(cmd)
            be.advance(DT)
        hand = arm.fk(be.read_positions()["left"]).hand
    assert np.linalg.norm(hand - target.position) < 2e-3


def test_full_handshake_on_the_twin_grips_and_view_without_display_continues(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:
    """`hs-robot handshake --backend mujoco --view` with no display warns once, runs the whole
    handshake headless, and the report shows the hands gripping through the shake (the jaws at
    the 2.5 N target, the palms in contact, barely pressed in, not sliding) and the arms
    otherwise apart."""
    from hs_robot.cli import main

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    report = tmp_path / "r.json"
    with caplog.at_level(logging.WARNING, logger="hs_robot.sim.viewer"):
        code = main(["handshake", "--backend", "mujoco", "--controllers", "jt,jt", "--view",
                     "--report", str(report)])
    assert code == 0
    warnings = [r for r in caplog.records if r.name == "hs_robot.sim.viewer"]
    assert len(warnings) == 1 and "no display" in warnings[0].getMessage()
    r = json.loads(report.read_text())
    assert r["outcome"] == "shook" and r["backend"] == "mujoco"
    grip = r["grip"]
    assert grip["shake_frames"] > 0
    assert grip["contact_fraction"] >= 0.95
    assert grip["force_target_n"] == pytest.approx(2.5)
    force = grip["force_n"]
    assert force["p10"] <= force["median"] <= force["p90"]
    assert abs(force["median"] - 2.5) <= 0.5
    for side in ("left", "right"):
        assert abs(grip["arms"][side]["force_n"]["median"] - 2.5) <= 0.5
    assert grip["palm_force_n"]["median"] > 2.5  # both jaws press the palms together
    assert grip["slip_mm"] <= 2.0
    gap = grip["palm_gap_mm"]
    assert -1.0 < gap["min"] <= gap["mean"] <= gap["max"] < 1.0
    assert r["min_link_distance_mm"] > 0.0
    assert r["realtime_factor"] > 1.0
    assert r["twin"]["arm_contact_frames"] == 0


def test_bench_twin_writes_its_figures(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """`hs-robot bench twin` runs the twin, times a 5 s video and reports every target, the
    grip's included."""
    from hs_robot.bench import twin
    from hs_robot.cli import main

    out = tmp_path / "twin.json"
    monkeypatch.setattr(twin, "BENCH_CONFIGS", (("jt", "jt"),))  # one configuration: short
    assert main(["bench", "twin", "--repeats", "1", "--shakes", "1", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["schema"] == "hs_robot.bench.twin/1"
    jt = data["configs"]["jt/jt"]
    assert jt["outcome"] == "shook"
    assert jt["twin"]["complete"]["mean"] > 0 and jt["mock"]["complete"]["mean"] > 0
    assert data["video"]["frames"] == 150 and data["video"]["size_px"] == [640, 480]
    assert set(data["targets_met"]) == {"realtime_factor", "render_seconds", "jt_complete_mean",
                                        "contact_fraction", "min_link_distance", "grip_force",
                                        "slip"}
    grip = jt["grip"]
    assert grip["force_target_n"] == pytest.approx(2.5) and grip["slip_mm"] is not None
    assert "targets:" in capsys.readouterr().out


def test_view_with_a_display_that_cannot_open_continues_headless(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """A DISPLAY naming no X server makes GLFW fail; the backend warns and runs headless."""
    import warnings

    monkeypatch.setenv("DISPLAY", ":97")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # glfw's own warning about the display
        with caplog.at_level(logging.WARNING, logger="hs_robot.sim.viewer"), \
                MujocoBackend(default_arms(), MujocoOptions(view=True)) as be:
            be.advance(DT)
            assert not be.viewing
    assert any("continuing headless" in r.getMessage() for r in caplog.records)
