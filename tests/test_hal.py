"""The HAL: registry, typed options, the mock backend's invariants, and the Hal façade."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from hs_robot.arm import ArmModel
from hs_robot.errors import (
    BackendError,
    ConfigError,
    HardwareFaultError,
    NotConnectedError,
    SafetyError,
    TorqueDisabledError,
    UnknownNameError,
)
from hs_robot.hal import (
    Backend,
    BackendOptions,
    Hal,
    backend_class,
    backend_names,
    build_options,
    make_backend,
    make_options,
)
from hs_robot.hal.mock import MockBackend, MockOptions


@pytest.fixture
def arms() -> dict[str, ArmModel]:
    return {"left": ArmModel.default(), "right": ArmModel.default()}


def test_registry_knows_the_three_backends_and_rejects_others(arms: dict[str, ArmModel]) -> None:
    """mock, mujoco and dynamixel are registered; an unknown name lists the valid ones."""
    assert {"mock", "mujoco", "dynamixel"} <= set(backend_names())
    assert backend_class("mock") is MockBackend
    with pytest.raises(UnknownNameError, match=r"valid: .*mock"):
        make_backend("nope", arms)


def test_mock_enforces_connection_and_torque(arms: dict[str, ArmModel]) -> None:
    """The mock refuses reads before connect and motion with torque off, like real servos."""
    be = MockBackend(arms, MockOptions(torque_on_connect=False))
    with pytest.raises(NotConnectedError):
        be.read_positions()
    be.connect()
    with pytest.raises(TorqueDisabledError):
        be.write_targets({k: a.home for k, a in arms.items()})
    be.enable_torque()
    be.write_targets({k: a.home for k, a in arms.items()})


def test_mock_refuses_out_of_limit_goal(arms: dict[str, ArmModel]) -> None:
    """A goal outside the joint limits is an error in the mock (the HAL must clamp first)."""
    with MockBackend(arms) as be:
        bad = arms["left"].home.copy()
        bad[0] = 10.0
        with pytest.raises(SafetyError):
            be.write_targets({"left": bad, "right": arms["right"].home})


def test_mock_moves_within_speed_limit(arms: dict[str, ArmModel]) -> None:
    """The ideal servo moves toward its goal at no more than max_speed."""
    with MockBackend(arms) as be:
        goal = arms["left"].home + 0.5
        goal = np.clip(goal, arms["left"].limits[:, 0], arms["left"].limits[:, 1])
        be.write_targets({"left": goal, "right": arms["right"].home})
        q0 = be.read_positions()["left"]
        be.advance(0.01)
        q1 = be.read_positions()["left"]
        assert np.all(np.abs(q1 - q0) <= arms["left"].max_speed * 0.01 + 1e-12)


def test_hal_clamps_every_command_and_counts(arms: dict[str, ArmModel]) -> None:
    """The HAL sends only limited commands, returns them, and counts limit violations."""
    with MockBackend(arms) as be:
        hal = Hal(be, 1 / 60)
        hal.read()
        wild = {k: a.home + 100.0 for k, a in arms.items()}
        sent = hal.send(wild)
        for k, a in arms.items():
            assert a.within_limits(sent[k])
            assert np.all(np.abs(sent[k] - a.home) <= a.max_speed / 60 + 1e-12)
        # one clamped command per arm
        assert hal.stats.limit_violations == 2 and hal.stats.speed_clamps == 2
        assert hal.stats.per_arm_limit_violations == {"left": 1, "right": 1}


def test_hal_sends_nothing_when_one_arm_is_non_finite(arms: dict[str, ArmModel]) -> None:
    """A NaN for one arm stops the whole command: neither arm receives anything."""
    with MockBackend(arms) as be:
        hal = Hal(be, 1 / 60)
        before = dict(be._goal)
        with pytest.raises(SafetyError):
            hal.send({"left": arms["left"].home, "right": np.full(5, np.nan)})
        for k in arms:
            np.testing.assert_array_equal(be._goal[k], before[k])


def test_context_manager_safe_stops_on_exception(arms: dict[str, ArmModel]) -> None:
    """Leaving the backend's context with an exception safe-stops then disconnects."""
    be = MockBackend(arms)
    with pytest.raises(RuntimeError), be:
        raise RuntimeError("boom")
    assert be.safe_stops == 1 and not be.torque and not be.connected


def test_mock_fault_injection(arms: dict[str, ArmModel]) -> None:
    """The mock's fault_at option raises a hardware fault once its time passes."""
    with make_backend("mock", arms, fault_at=0.05) as be:
        be.read_positions()
        be.advance(0.1)
        with pytest.raises(HardwareFaultError):
            be.read_positions()


def test_backend_is_abstract() -> None:
    """The interface cannot be instantiated without the five methods."""
    with pytest.raises(TypeError):
        Backend({})  # type: ignore[abstract]


def test_a_misspelt_option_is_an_error_naming_it_and_the_valid_ones(
    arms: dict[str, ArmModel]
) -> None:
    """make_backend("mock", arms, fault_att=0.5) is refused: the fault would never fire."""
    with pytest.raises(ConfigError, match=r"backend mock: fault_att: unknown option; valid: "
                       r"fault_at, initial, torque_on_connect"):
        make_backend("mock", arms, fault_att=0.5)
    with pytest.raises(ConfigError, match="fault_att"):
        make_options("mock", fault_att=0.5)


@pytest.mark.parametrize(
    ("values", "field"),
    [
        ({"fault_at": -1.0}, "fault_at"),
        ({"fault_at": "soon"}, "fault_at"),
        ({"fault_at": float("nan")}, "fault_at"),
        ({"torque_on_connect": "yes"}, "torque_on_connect"),
        ({"initial": [0.0] * 5}, "initial"),
    ],
)
def test_mock_options_are_checked_by_their_type(values: dict[str, Any], field: str) -> None:
    """Bad option values are ConfigErrors naming the field, before any backend exists."""
    with pytest.raises(ConfigError, match=field):
        make_options("mock", **values)


def test_mock_checks_the_initial_pose_against_its_arms(arms: dict[str, ArmModel]) -> None:
    """An initial pose for an unknown arm or of the wrong length is refused naming the arm."""
    with pytest.raises(ConfigError, match="middle"):
        make_backend("mock", arms, initial={"middle": arms["left"].home})
    with pytest.raises(ConfigError, match=r"initial\.left"):
        make_backend("mock", arms, initial={"left": [0.0, 0.1]})


def test_options_are_typed_per_backend(arms: dict[str, ArmModel]) -> None:
    """make_backend builds the backend's own options type; defaults when none are given."""
    be = make_backend("mock", arms, fault_at=2.0)
    assert isinstance(be.options, MockOptions) and be.options.fault_at == 2.0
    assert MockBackend(arms).options == MockOptions()
    with pytest.raises(TypeError, match="MockOptions"):
        MockBackend(arms, BackendOptions())  # type: ignore[arg-type]


def test_build_options_refuses_unknown_keys_for_any_options_type() -> None:
    """The registry's builder lists a type's fields as the valid options, for every type."""

    @dataclass(frozen=True)
    class Demo(BackendOptions):
        gain: float = 1.0

    assert build_options(Demo, {"gain": 2.0}, "backend demo").gain == 2.0
    with pytest.raises(ConfigError, match=r"backend demo: gian: unknown option; valid: gain"):
        build_options(Demo, {"gian": 2.0}, "backend demo")
    with pytest.raises(ConfigError, match=r"valid: none"):
        build_options(BackendOptions, {"x": 1}, "backend bare")


def test_hal_is_a_context_manager_that_safe_stops_on_an_exception(
    arms: dict[str, ArmModel]
) -> None:
    """Leaving the Hal's block safe-stops once and disconnects, normally (the outcome kept in
    ``safe_stop_result``) and with an exception, which is the one that propagates."""
    be = MockBackend(arms)
    with Hal(be, 1 / 60) as hal:
        assert be.connected and be.torque
        hal.send({k: a.home for k, a in arms.items()})
    assert not be.connected and be.safe_stops == 1
    assert hal.safe_stop_result is not None and hal.safe_stop_result.confirmed
    be = MockBackend(arms)
    with pytest.raises(RuntimeError, match="boom"), Hal(be, 1 / 60):
        raise RuntimeError("boom")
    assert be.safe_stops == 1 and not be.connected


class _FailingConnect(MockBackend):
    """A mock whose connect dies half-way (some servos may already hold torque)."""

    def connect(self) -> None:
        super().connect()
        raise BackendError("servo 3 did not answer")


def test_a_failed_connect_safe_stops_and_releases(arms: dict[str, ArmModel]) -> None:
    """A connect that fails safe-stops and disconnects the backend, then raises its error."""
    be = _FailingConnect(arms)
    with pytest.raises(BackendError, match="servo 3"), Hal(be, 1 / 60):
        pytest.fail("the block must not run")  # pragma: no cover
    assert be.safe_stops == 1 and not be.connected and not be.torque


def test_hal_passes_the_frame_hooks_on(arms: dict[str, ArmModel]) -> None:
    """advance, on_frame, health and report reach the backend through the Hal."""
    seen: list[Any] = []

    class Spy(MockBackend):
        def on_frame(self, t: float, tags: frozenset[str]) -> None:
            seen.append((t, tags))

        def health(self) -> dict[str, Any]:
            return {"ok": True}

        def report(self) -> dict[str, Any]:
            return {"frames": len(seen)}

    with Hal(Spy(arms), 0.02) as hal:
        hal.advance()
        hal.on_frame(0.02, frozenset({"x"}))
        assert hal.backend.time == pytest.approx(0.02)  # type: ignore[attr-defined]
        assert hal.health() == {"ok": True} and hal.report() == {"frames": 1}
    assert seen == [(0.02, frozenset({"x"}))]


def test_a_backend_report_that_fails_gives_no_figures_and_is_logged(
        arms: dict[str, ArmModel], caplog: pytest.LogCaptureFixture) -> None:
    """Hal.report returns {} and logs the error when the backend's report raises."""

    class Broken(MockBackend):
        def report(self) -> dict[str, Any]:
            raise RuntimeError("no figures today")

    with Hal(Broken(arms), 0.02) as hal, caplog.at_level("ERROR"):
        assert hal.report() == {}
    assert "backend report failed: no figures today" in caplog.text
