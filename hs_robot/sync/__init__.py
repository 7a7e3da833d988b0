"""Synchrony: following a rhythm online and measuring it offline.

- :mod:`~hs_robot.sync.oscillator`: the adaptive-frequency oscillator (Righetti, Buchli and
  Ijspeert, Physica D 2006) that learns a person's shake online: phase, frequency, amplitude,
  offset; predicts the phase ahead.
- :mod:`~hs_robot.sync.halfcycle`: a shake read from its first steady half cycle (frequency,
  phase, amplitude), to seed an oscillator that starts far from it.
- :mod:`~hs_robot.sync.coupling`: the partner's own shake coupled to it Kuramoto-style, the
  coupling set by dominance.
- :mod:`~hs_robot.sync.lag`: how late an arm's measured hand follows its targets, measured
  online: a delay by cross-correlation (the latency the partner predicts over), and the phase
  lag at the shake's frequency (what the prediction on the operator's side leads by).
- :mod:`~hs_robot.sync.phase`: offline analysis of recordings: band-pass, Hilbert phase,
  envelope, instantaneous frequency, phase-locking value.
"""

from hs_robot.sync.coupling import CoupledShake, CouplingConfig, DominanceCoupling
from hs_robot.sync.halfcycle import Estimate, HalfCycle, HalfCycleConfig
from hs_robot.sync.lag import HarmonicLag, HarmonicLagConfig, LagConfig, LagEstimator
from hs_robot.sync.oscillator import AdaptiveOscillator, OscillatorConfig, OscillatorState
from hs_robot.sync.phase import Analytic, analytic, dominant_hz, plv

__all__ = [
    "AdaptiveOscillator",
    "Analytic",
    "CoupledShake",
    "CouplingConfig",
    "DominanceCoupling",
    "Estimate",
    "HalfCycle",
    "HalfCycleConfig",
    "HarmonicLag",
    "HarmonicLagConfig",
    "LagConfig",
    "LagEstimator",
    "OscillatorConfig",
    "OscillatorState",
    "analytic",
    "dominant_hz",
    "plv",
]
