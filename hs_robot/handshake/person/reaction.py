"""Human reaction timing for a responsive partner: dead time plus a second-order lag.

Jindai and Watanabe generate a robot's handshake approach from the trajectory of the person's
hand through a *dead time element and a second-order lag element*, which people rated as the
emotionally acceptable response (IEEE/ASME AIM 2007, *Development of a handshake robot system
based on a handshake approaching motion model*); Vigni et al. find that a sensorimotor delay
mimicking the central nervous system's reaction time makes a robot's handshake more human-like
(IEEE RA-L 2019, *The role of closed-loop hand control in handshaking interactions*); a robot
that answers instantly reads as less human.

:class:`Reaction` is that element for a moving 3-D reference (the partner's re-planned point of
contact): its output rests where it started until ``dead_time_s`` after :meth:`Reaction.start`,
then follows the reference through ``x'' = wn^2 (r - x) - 2 zeta wn x'``. With the default
critical damping a step is covered to 95 % in ``rise_s`` (``wn = 4.744 / rise_s``), starting
with zero speed: a smooth onset. Integration is exact for a reference held over a frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hs_robot.config import check_float

SOURCE = "reaction"
FloatArray = npt.NDArray[np.float64]
#: A critically damped second-order lag reaches 95 % of a step at wn t = 4.744.
_T95 = 4.7439


@dataclass(frozen=True)
class ReactionConfig:
    """A reaction's timing: dead time, then a second-order lag.

    Attributes:
        dead_time_s: from the stimulus to the first motion [s], in [0, 2].
        rise_s: a step covered to 95 % in this time, critically damped [s], in (0, 10]
            (default: the human reach, 0.92 s; Frontiers in Robotics and AI 2022,
            doi 10.3389/frobt.2022.758519).
        damping: the lag's damping ratio, in [0.5, 2].
    """

    dead_time_s: float = 0.25
    rise_s: float = 0.92
    damping: float = 1.0

    def __post_init__(self) -> None:
        check_float(self.dead_time_s, SOURCE, "dead_time_s", lo=0.0, hi=2.0)
        check_float(self.rise_s, SOURCE, "rise_s", lo=0.0, hi=10.0, lo_open=True)
        check_float(self.damping, SOURCE, "damping", lo=0.5, hi=2.0)

    @property
    def natural_rad_s(self) -> float:
        """The lag's natural frequency [rad/s] (95 % rise in ``rise_s``, critically damped)."""
        return _T95 / self.rise_s


class Reaction:
    """Dead time, then a second-order lag toward a moving reference (module docstring).

    Args:
        position: (3,) where the output starts [m].
        config: dead time and lag.
    """

    def __init__(self, position: npt.ArrayLike, config: ReactionConfig | None = None) -> None:
        self.config = config or ReactionConfig()
        self.x = np.array(position, dtype=np.float64).reshape(3)
        self.v = np.zeros(3)
        self.t_stimulus: float | None = None

    def start(self, t: float) -> None:
        """The stimulus came at ``t`` [s]; motion begins ``dead_time_s`` later."""
        if self.t_stimulus is None:
            self.t_stimulus = t

    @property
    def t_onset(self) -> float | None:
        """When the output starts to move [s] (None before the stimulus)."""
        return None if self.t_stimulus is None else self.t_stimulus + self.config.dead_time_s

    def update(self, t: float, reference: npt.ArrayLike, dt: float) -> FloatArray:
        """The output at ``t`` [s] for ``reference`` (3,) [m], held over the last ``dt`` [s]."""
        r = np.asarray(reference, dtype=np.float64).reshape(3)
        onset = self.t_onset
        if onset is None or t <= onset:
            return self.x.copy()
        h = min(dt, t - onset)
        self.x, self.v = _lag_step(self.x, self.v, r, h, self.config.natural_rad_s,
                                   self.config.damping)
        return self.x.copy()

    def jump_to(self, position: npt.ArrayLike) -> None:
        """Put the output at ``position`` (3,) [m], at rest (a new phase takes over)."""
        self.x = np.array(position, dtype=np.float64).reshape(3)
        self.v = np.zeros(3)


def _lag_step(x: FloatArray, v: FloatArray, r: FloatArray, h: float, wn: float, zeta: float
              ) -> tuple[FloatArray, FloatArray]:
    """The exact step of ``x'' = wn^2 (r - x) - 2 zeta wn x'`` over ``h`` with ``r`` held."""
    e0, v0 = x - r, v
    if abs(zeta - 1.0) < 1e-9:
        ex = math.exp(-wn * h)
        e = (e0 + (v0 + wn * e0) * h) * ex
        ve = (v0 - (v0 + wn * e0) * wn * h) * ex
        return r + e, ve
    if zeta > 1.0:
        s = wn * math.sqrt(zeta * zeta - 1.0)
        l1, l2 = -zeta * wn + s, -zeta * wn - s
        c2 = (v0 - l1 * e0) / (l2 - l1)
        c1 = e0 - c2
        ex1, ex2 = math.exp(l1 * h), math.exp(l2 * h)
        return r + c1 * ex1 + c2 * ex2, c1 * l1 * ex1 + c2 * l2 * ex2
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    a = zeta * wn
    ex = math.exp(-a * h)
    c, s = math.cos(wd * h), math.sin(wd * h)
    b = (v0 + a * e0) / wd
    e = ex * (e0 * c + b * s)
    ve = ex * ((-a) * (e0 * c + b * s) + (-e0 * wd * s + b * wd * c))
    return r + e, ve


__all__ = ["Reaction", "ReactionConfig"]
