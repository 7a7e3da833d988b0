"""The bridge loop's pacing and rates."""

from __future__ import annotations

import time

import pytest

from hs_robot.bridge import BridgeConfig, _Pacer
from hs_robot.errors import ConfigError
from hs_robot.handshake.run import HandshakeSettings, run_handshake


def test_realtime_pacer_never_runs_ahead_of_the_clock() -> None:
    """Paced frames take at least their period each (sleeping can only make them later)."""
    pacer = _Pacer(0.005, realtime=True)
    t0 = time.perf_counter()
    for _ in range(10):
        pacer.wait()
    assert time.perf_counter() - t0 >= 10 * 0.005 - 1e-3


def test_overrunning_frames_count_as_missed_deadlines() -> None:
    """A frame whose work exceeds the period is counted as a missed deadline."""
    pacer = _Pacer(0.001, realtime=True)
    for _ in range(3):
        time.sleep(0.003)
        pacer.wait()
    assert pacer.missed == 3


def test_simulated_time_does_not_sleep() -> None:
    """Without realtime the pacer never waits and never misses."""
    pacer = _Pacer(10.0, realtime=False)
    t0 = time.perf_counter()
    pacer.wait()
    assert time.perf_counter() - t0 < 1.0 and pacer.missed == 0


def test_rate_bounds_are_validated() -> None:
    """The control rate must be within 1..1000 Hz."""
    with pytest.raises(ConfigError, match=r"\[1, 1000\]"):
        BridgeConfig(rate_hz=2000)
    BridgeConfig(rate_hz=1000)


@pytest.mark.parametrize("rate", [30.0, 1000.0])
def test_handshake_at_other_rates(rate: float) -> None:
    """The handshake completes at 30 Hz and at 1 kHz, with frame counts matching the rate."""
    run = run_handshake(HandshakeSettings(rate_hz=rate, shakes=1, controllers=("dls", "dls")))
    assert run.outcome == "shook"
    assert run.report["frames"] == pytest.approx(run.report["sim_time_s"] * rate)
    assert run.report["limit_violations"] == 0
