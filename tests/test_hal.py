"""The HAL: registry, the mock backend's invariants, and the shared safe path."""

from __future__ import annotations

import numpy as np
import pytest

from hs_robot.arm import ArmModel
from hs_robot.errors import (
    HardwareFaultError,
    NotConnectedError,
    SafetyError,
    TorqueDisabledError,
    UnknownNameError,
)
from hs_robot.hal import Backend, Hal, backend_class, backend_names, make_backend
from hs_robot.hal.mock import MockBackend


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
    be = MockBackend(arms, torque_on_connect=False)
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
    with MockBackend(arms, fault_at=0.05) as be:
        be.read_positions()
        be.advance(0.1)
        with pytest.raises(HardwareFaultError):
            be.read_positions()


def test_backend_is_abstract() -> None:
    """The interface cannot be instantiated without the five methods."""
    with pytest.raises(TypeError):
        Backend({})  # type: ignore[abstract]
