"""Dominance-weighted coupling of the partner's shake to the person's, Kuramoto-style.

The partner's own shake has a phase ``theta``, driven toward the person's estimated phase
``phi`` (already predicted ahead by the latencies) like a Kuramoto oscillator::

    theta' = omega_n + K sin(phi - theta)
    omega_n = omega_person + pull (omega_own - omega_person),   K = K_max (1 - pull)

``pull`` in [0, 1] is the partner's dominance. A submissive partner (pull 0) takes the
person's frequency as its own and follows the phase tightly; a dominant one (pull 1) shakes at
its own preferred frequency, uncoupled. In between it stays locked to the person's frequency as
long as ``pull |omega_own - omega_person| <= K_max (1 - pull)``, leading or lagging by
``asin(pull (omega_own - omega_person) / (K_max (1 - pull)))`` (the way it pulls a person who
adapts), and beyond that it slips, its mean frequency moving continuously toward its own, so the
frequency it shakes at is monotone in its dominance. The amplitude blends the same way:
``(1 - pull) * amplitude_person + pull * amplitude_own``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from hs_robot.config import check_float, check_int

SOURCE = "coupling"
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class CouplingConfig:
    """The coupling's strength.

    Attributes:
        max_coupling_hz: ``K_max / 2 pi`` [Hz], in (0, 100]: how tightly a fully submissive
            partner follows the person's phase (its phase lag's bandwidth).
        substeps: integration steps per update, in [1, 64].
    """

    max_coupling_hz: float = 15.0
    substeps: int = 4

    def __post_init__(self) -> None:
        check_float(self.max_coupling_hz, SOURCE, "max_coupling_hz", lo=0.0, hi=100.0,
                    lo_open=True)
        check_int(self.substeps, SOURCE, "substeps", lo=1, hi=64)


class CoupledShake(NamedTuple):
    """The partner's shake after one update.

    Attributes:
        phase: its phase [rad] (unwrapped): the hand's offset along the shake line is
            ``amplitude * cos(phase)``.
        frequency_hz: its instantaneous frequency ``theta' / 2 pi`` [Hz].
        amplitude: its amplitude [m].
    """

    phase: float
    frequency_hz: float
    amplitude: float


class DominanceCoupling:
    """The partner's shake phase, coupled to the person's (see the module docstring).

    Args:
        pull: the partner's dominance in [0, 1].
        own_hz: its preferred shake frequency [Hz], > 0.
        own_amplitude: its preferred amplitude [m], >= 0.
        config: the coupling's strength.
    """

    def __init__(self, pull: float, own_hz: float, own_amplitude: float,
                 config: CouplingConfig | None = None) -> None:
        check_float(pull, SOURCE, "pull", lo=0.0, hi=1.0)
        check_float(own_hz, SOURCE, "own_hz", lo=0.0, hi=20.0, lo_open=True)
        check_float(own_amplitude, SOURCE, "own_amplitude", lo=0.0, hi=1.0)
        self.pull = pull
        self.own_hz = own_hz
        self.own_amplitude = own_amplitude
        self.config = config or CouplingConfig()
        self.phase = 0.0
        self.frequency_hz = own_hz

    def reset(self, phase: float, frequency_hz: float) -> None:
        """Start the partner's shake at ``phase`` [rad] and ``frequency_hz`` [Hz]."""
        self.phase = phase
        self.frequency_hz = frequency_hz

    def update(self, dt: float, person_phase: float, person_hz: float,
               person_amplitude: float, own_gain: float = 1.0) -> CoupledShake:
        """Advance ``dt`` [s] toward the person's phase, frequency and amplitude.

        Args:
            dt: the step [s].
            person_phase: the person's phase at the end of the step [rad] (it advances at
                ``person_hz`` within it).
            person_hz: the person's frequency [Hz].
            person_amplitude: the person's amplitude [m].
            own_gain: in [0, 1], scales the partner's own amplitude (it fades its own
                contribution as the person's shake fades).

        Returns:
            The partner's shake after the step.
        """
        pull = self.pull
        w_person = _TWO_PI * person_hz
        w_n = w_person + pull * (_TWO_PI * self.own_hz - w_person)
        k = _TWO_PI * self.config.max_coupling_hz * (1.0 - pull)
        n = self.config.substeps
        h = dt / n
        theta = self.phase
        rate = w_n
        for j in range(1, n + 1):
            phi = person_phase - w_person * (dt - j * h)
            # The coupling against where theta will be at the step's end (as phi is): an
            # explicit step would lead by one step's advance.
            rate = w_n + k * math.sin(phi - (theta + h * w_n))
            theta += h * rate
        self.phase = theta
        self.frequency_hz = rate / _TWO_PI
        gain = min(max(own_gain, 0.0), 1.0)
        amplitude = (1.0 - pull) * person_amplitude + pull * gain * self.own_amplitude
        return CoupledShake(theta, self.frequency_hz, amplitude)


__all__ = ["CoupledShake", "CouplingConfig", "DominanceCoupling"]
