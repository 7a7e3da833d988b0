"""The one shared safety function: joint limits and per-step speed limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hs_robot.errors import SafetyError
from hs_robot.safety import feasible_box, limit_command

LIMITS = np.array([[-1.0, 1.0], [-0.5, 2.0], [0.0, 0.1]])
SPEED = np.array([2.0, 1.0, 10.0])
DT = 0.01


def test_admissible_command_passes_unchanged() -> None:
    """A command inside limits and within one step of the previous one is sent as is."""
    prev = np.array([0.0, 0.0, 0.05])
    cmd = prev + np.array([0.01, -0.005, 0.01])
    res = limit_command(cmd, prev, LIMITS, SPEED, DT)
    np.testing.assert_array_equal(res.q, cmd)
    assert not res.any_position_clamped and not res.any_speed_clamped


def test_clamps_to_joint_limits_and_flags_the_joint() -> None:
    """A target past a limit is clamped to it and only that joint is flagged."""
    prev = np.array([0.99, 0.0, 0.05])
    res = limit_command([5.0, 0.0, 0.05], prev, LIMITS, SPEED, DT)
    assert res.q[0] == pytest.approx(1.0)
    assert res.position_clamped.tolist() == [True, False, False]


def test_clamps_to_speed_limit() -> None:
    """A jump larger than max_speed*dt is cut to exactly that step."""
    prev = np.zeros(3)
    res = limit_command([0.5, -0.5, 0.0], prev, LIMITS, SPEED, DT)
    np.testing.assert_allclose(res.q, [0.02, -0.01, 0.0])
    assert res.speed_clamped.tolist() == [True, True, False]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_command_is_refused(bad: float) -> None:
    """NaN or infinite commands raise instead of being sent."""
    with pytest.raises(SafetyError, match="non-finite"):
        limit_command([bad, 0.0, 0.0], np.zeros(3), LIMITS, SPEED, DT)


def test_bad_shapes_and_dt_are_refused() -> None:
    """Mismatched shapes and a non-positive period are errors."""
    with pytest.raises(SafetyError, match="shape"):
        limit_command([0.0, 0.0], np.zeros(3), LIMITS, SPEED, DT)
    with pytest.raises(SafetyError, match="dt"):
        limit_command(np.zeros(3), np.zeros(3), LIMITS, SPEED, 0.0)


finite = st.floats(-10, 10, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(cmd=st.lists(finite, min_size=3, max_size=3), prev=st.lists(finite, min_size=3,
                                                                    max_size=3))
def test_output_always_inside_limits_and_step(cmd: list[float], prev: list[float]) -> None:
    """Whatever comes in, the result is inside the limits and within one step of the
    (limit-clipped) previous command."""
    res = limit_command(cmd, prev, LIMITS, SPEED, DT)
    assert np.all(res.q >= LIMITS[:, 0] - 1e-12) and np.all(res.q <= LIMITS[:, 1] + 1e-12)
    base = np.clip(prev, LIMITS[:, 0], LIMITS[:, 1])
    assert np.all(np.abs(res.q - base) <= SPEED * DT + 1e-12)


def test_feasible_box_is_limits_intersected_with_one_step() -> None:
    """The box is the joint limits intersected with max_speed*dt about the limit-clipped
    previous command, which it contains."""
    box = feasible_box([0.0, 2.5, 0.095], LIMITS.tolist(), SPEED.tolist(), DT)
    assert box.start == [0.0, 2.0, 0.095]  # the previous command inside the limits
    np.testing.assert_allclose(box.lower, [-0.02, 1.99, 0.0])
    np.testing.assert_allclose(box.upper, [0.02, 2.0, 0.1])


@settings(max_examples=200, deadline=None)
@given(cmd=st.lists(finite, min_size=3, max_size=3), prev=st.lists(finite, min_size=3,
                                                                    max_size=3))
def test_limit_command_projects_onto_the_feasible_box(cmd: list[float],
                                                       prev: list[float]) -> None:
    """limit_command's output is exactly the command clipped into feasible_box, and a command
    already inside the box passes unchanged."""
    box = feasible_box(prev, LIMITS.tolist(), SPEED.tolist(), DT)
    assert all(a <= s <= b for a, s, b in zip(box.lower, box.start, box.upper))
    res = limit_command(cmd, prev, LIMITS, SPEED, DT)
    assert res.q.tolist() == np.clip(cmd, box.lower, box.upper).tolist()
    inside = limit_command(res.q, prev, LIMITS, SPEED, DT)
    assert inside.q.tolist() == res.q.tolist()
    assert not inside.any_position_clamped and not inside.any_speed_clamped


def test_limit_floats_is_limit_command_on_converted_inputs() -> None:
    """limit_floats (the HAL's entry, inputs already float lists) returns what limit_command
    returns for the same values, clamped or not, and refuses what it refuses."""
    from hs_robot.safety import limit_floats

    rng = np.random.default_rng(3)
    limits = np.array([[-1.0, 1.0], [-0.5, 2.0], [0.0, 0.3]])
    speeds = np.array([2.0, 1.0, 0.5])
    for _ in range(200):
        q = rng.uniform(-1.5, 2.5, 3)
        prev = rng.uniform(-1.2, 2.2, 3)
        a = limit_command(q, prev, limits, speeds, 0.02)
        b = limit_floats(q.tolist(), prev.tolist(), limits.tolist(), speeds.tolist(), 0.02)
        assert a.q.tolist() == b.q.tolist()
        assert a.position_clamped.tolist() == b.position_clamped.tolist()
        assert a.speed_clamped.tolist() == b.speed_clamped.tolist()
    with pytest.raises(SafetyError, match="non-finite"):
        limit_floats([0.0, math.nan, 0.0], [0.0] * 3, limits.tolist(), speeds.tolist(), 0.02)
    with pytest.raises(SafetyError, match="dt"):
        limit_floats([0.0] * 3, [0.0] * 3, limits.tolist(), speeds.tolist(), 0.0)
    with pytest.raises(SafetyError, match="shape mismatch"):
        limit_floats([0.0] * 2, [0.0] * 3, limits.tolist(), speeds.tolist(), 0.02)
