"""Operator commands: what a valid command is, and what is refused with a clear error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hs_robot.errors import ConfigError
from hs_robot.teleop.command import SEQ_MAX, OperatorCommand, OperatorSource


def test_pose_command_is_stored_read_only_and_normalised() -> None:
    """A pose command keeps float64 read-only copies; the palm normal is made a unit vector."""
    pos = [0.2, 0.0, 0.1]
    cmd = OperatorCommand(seq=3, t=10.0, engaged=True, position=pos, palm_normal=[0, 2.0, 0],
                          grip=0.25)
    assert cmd.kind == "pose"
    np.testing.assert_array_equal(cmd.position, pos)
    np.testing.assert_allclose(cmd.palm_normal, [0.0, 1.0, 0.0])
    assert cmd.grip == 0.25 and cmd.seq == 3 and cmd.engaged is True
    with pytest.raises(ValueError):
        cmd.position[0] = 1.0  # type: ignore[index]


def test_joint_command() -> None:
    """A joint command carries n angles and no orientation."""
    cmd = OperatorCommand(seq=0, t=0.0, engaged=False, joints=np.zeros(5))
    assert cmd.kind == "joints" and cmd.joints is not None and cmd.joints.shape == (5,)
    with pytest.raises(ConfigError, match="only a hand pose"):
        OperatorCommand(seq=0, t=0.0, engaged=True, joints=np.zeros(5), palm_normal=[0, 1, 0])


def test_quaternion_is_normalised_and_non_unit_refused() -> None:
    """An almost-unit quaternion is normalised; one far from unit length is refused."""
    cmd = OperatorCommand(seq=1, t=0.0, engaged=True, position=[0, 0, 0],
                          orientation=[1.005, 0, 0, 0])
    assert cmd.orientation is not None
    assert float(np.linalg.norm(cmd.orientation)) == pytest.approx(1.0)
    with pytest.raises(ConfigError, match="unit quaternion"):
        OperatorCommand(seq=1, t=0.0, engaged=True, position=[0, 0, 0], orientation=[2, 0, 0, 0])


@pytest.mark.parametrize(("fields", "field"), [
    ({"position": [0.1, math.nan, 0.0]}, "position"),
    ({"position": [0.1, math.inf, 0.0]}, "position"),
    ({"joints": [0.0, math.nan]}, "joints"),
    ({"position": [0.1, 0.2]}, "position"),
    ({"position": [[0.1, 0.2, 0.3]]}, "position"),
    ({"position": [100.0, 0.0, 0.0]}, "position"),
    ({"position": [0, 0, 0], "grip": 1.5}, "grip"),
    ({"position": [0, 0, 0], "grip": -0.1}, "grip"),
    ({"position": [0, 0, 0], "grip": math.nan}, "grip"),
    ({"position": [0, 0, 0], "palm_normal": [0, 0, 0]}, "palm_normal"),
    ({"position": [0, 0, 0], "palm_normal": [0, 1, 0], "orientation": [1, 0, 0, 0]},
     "palm_normal/orientation"),
    ({}, "joints/position"),
    ({"position": [0, 0, 0], "joints": [0.0]}, "joints/position"),
    ({"joints": []}, "joints"),
    ({"joints": [0.0] * 17}, "joints"),
    ({"position": ["a", 0, 0]}, "position"),
])
def test_invalid_fields_are_refused_naming_the_field(fields: dict[str, object],
                                                     field: str) -> None:
    """Non-finite values, bad shapes, out-of-range grips and ambiguous poses are refused."""
    with pytest.raises(ConfigError) as info:
        OperatorCommand(seq=1, t=1.0, engaged=True, **fields)  # type: ignore[arg-type]
    assert info.value.field == field


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"seq": -1}, "seq"), ({"seq": SEQ_MAX + 1}, "seq"), ({"seq": True}, "seq"),
    ({"seq": 1.0}, "seq"), ({"t": math.nan}, "t"), ({"t": "now"}, "t"),
    ({"engaged": 1}, "engaged"),
])
def test_bad_header_fields_are_refused(kwargs: dict[str, object], field: str) -> None:
    """Sequence numbers outside uint64, non-finite times and non-boolean clutches are refused."""
    base: dict[str, object] = {"seq": 1, "t": 1.0, "engaged": True, "position": [0, 0, 0]}
    base.update(kwargs)
    with pytest.raises(ConfigError) as info:
        OperatorCommand(**base)  # type: ignore[arg-type]
    assert info.value.field == field


def test_source_is_a_context_manager_with_a_narrow_interface() -> None:
    """A source needs only poll(); close() runs on leaving the with block."""

    class Counting(OperatorSource):
        closed = False

        def poll(self, now: float) -> OperatorCommand | None:
            return OperatorCommand(seq=int(now), t=now, engaged=True, position=[0, 0, 0])

        def close(self) -> None:
            self.closed = True

    with Counting() as src:
        cmd = src.poll(4.0)
        assert cmd is not None and cmd.seq == 4
        assert src.stats() == {}
    assert src.closed  # type: ignore[attr-defined]
    with pytest.raises(TypeError):
        OperatorSource()  # type: ignore[abstract]


def test_a_wrapped_source_delegates_wait_duration_close_and_stats() -> None:
    """A WrappedSource keeps the inner source's kind, waiting, duration, counters and close."""
    from hs_robot.teleop.command import OperatorSource, WrappedSource

    class Inner(OperatorSource):
        kind = "joints"
        closed = False

        def poll(self, now: float) -> None:
            return None

        def wait(self, timeout_s: float) -> bool:
            return True

        @property
        def duration_s(self) -> float:
            return 4.0

        def close(self) -> None:
            self.closed = True

        def stats(self) -> dict[str, int]:
            return {"dropped": 2}

    class Upper(WrappedSource):
        def poll(self, now: float) -> None:
            return self.inner.poll(now)

    inner = Inner()
    with Upper(inner) as w:
        assert w.kind == "joints" and w.wait(0.1) and w.duration_s == 4.0
        assert w.stats() == {"dropped": 2}
    assert inner.closed
