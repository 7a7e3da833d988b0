"""Reading a person's approach: does the hand come forward toward the partner?

The person's (operator arm's) measured hand counts as an invitation to shake hands when, for
``hold_s`` on end, it is inside the *zone* — within ``zone_m`` of the partner's shoulder — and
comes toward the partner faster than ``speed_mps``: toward its shoulder or toward its hand
(where it rests), whichever it comes toward faster (a hand reaching straight forward, or
across). The speed is the slope of a least-squares line through the last ``window_s`` of hand
positions, projected on the horizontal direction to each, so position noise of a millimetre (a
camera, a shaking hand) does not trigger it and a vertical shake in place is not an approach.
Distances and speeds scale with the partner's arm.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hs_robot.config import check_float

SOURCE = "approach"
FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ApproachConfig:
    """The invitation's thresholds (at arm scale 1).

    Attributes:
        zone_m: the hand within this distance of the partner's shoulder [m], in (0, 5].
        speed_mps: approaching faster than this [m/s], in (0, 5].
        hold_s: both for this long on end [s], in [0, 2].
        window_s: the speed's regression window [s], in (0, 1].
    """

    zone_m: float = 0.32
    speed_mps: float = 0.05
    hold_s: float = 0.05
    window_s: float = 0.1

    def __post_init__(self) -> None:
        check_float(self.zone_m, SOURCE, "zone_m", lo=0.0, hi=5.0, lo_open=True)
        check_float(self.speed_mps, SOURCE, "speed_mps", lo=0.0, hi=5.0, lo_open=True)
        check_float(self.hold_s, SOURCE, "hold_s", lo=0.0, hi=2.0)
        check_float(self.window_s, SOURCE, "window_s", lo=0.0, hi=1.0, lo_open=True)


class ApproachReader:
    """Watches one hand approach a point (see the module docstring).

    Args:
        zone_centre: (3,) the zone's centre, the partner's shoulder [m]; the hand may come
            toward it.
        config: thresholds.
        scale: the partner's arm scale (distances and speeds scale with it).
        targets: (k, 3) more points the hand may come toward (the partner's resting hand) [m].
    """

    def __init__(self, zone_centre: npt.ArrayLike, config: ApproachConfig | None = None,
                 scale: float = 1.0, targets: npt.ArrayLike | None = None) -> None:
        self.config = config or ApproachConfig()
        self.zone_centre = np.array(zone_centre, dtype=np.float64).reshape(3)
        extra = np.zeros((0, 3)) if targets is None else \
            np.array(targets, dtype=np.float64).reshape(-1, 3)
        self.targets = np.vstack([self.zone_centre[None], extra])
        self.scale = scale
        self._t: deque[float] = deque()
        self._p: deque[FloatArray] = deque()
        self._since: float | None = None
        self.speed_mps = 0.0
        self.distance_m = float("inf")  # from the zone's centre
        self.peak_speed_mps = 0.0

    def reset(self) -> None:
        """Forget the hand's history (after an operator's clutch or a hold)."""
        self._t.clear()
        self._p.clear()
        self._since = None
        self.speed_mps = 0.0

    def update(self, t: float, hand: npt.ArrayLike) -> bool:
        """Take the hand (3,) [m] at ``t`` [s]; True while it counts as an invitation."""
        cfg = self.config
        p = np.array(hand, dtype=np.float64).reshape(3)
        self._t.append(t)
        self._p.append(p)
        while self._t and self._t[0] < t - cfg.window_s - 1e-9:
            self._t.popleft()
            self._p.popleft()
        self.distance_m = float(np.linalg.norm(self.zone_centre - p))
        to_targets = self.targets - p
        to_targets[:, 2] = 0.0  # horizontal: a vertical shake in place is no approach
        norms = np.maximum(np.linalg.norm(to_targets, axis=1), 1e-9)
        self.speed_mps = 0.0
        if len(self._t) >= 3:
            ts = np.array(self._t) - t
            ps = np.array(self._p)
            tc = ts - ts.mean()
            den = float(tc @ tc)
            if den > 0.0:
                velocity = (tc @ (ps - ps.mean(axis=0))) / den
                toward = (to_targets @ velocity) / norms
                self.speed_mps = float(toward.max())  # negative: leaving every target
        inside = self.distance_m <= cfg.zone_m * self.scale
        coming = self.speed_mps >= cfg.speed_mps * self.scale
        if inside and coming:
            self.peak_speed_mps = max(self.peak_speed_mps, self.speed_mps)
            if self._since is None:
                self._since = t
            return t - self._since >= cfg.hold_s - 1e-9
        self._since = None
        return False


__all__ = ["ApproachConfig", "ApproachReader"]
