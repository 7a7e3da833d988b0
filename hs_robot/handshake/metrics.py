"""Measures of a recorded handshake: the paper's Table 3 shake errors and side-view angles.

The side-view angles are EF, SF and SE of section 4.1.2. Inputs are the recording's arrays (SI);
outputs in mm and degrees.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.handshake.phases import shake_mask

Arrays = Mapping[str, npt.NDArray[Any]]


def stats(x: npt.ArrayLike) -> dict[str, float | None]:
    """Mean, standard deviation and maximum of a series (None for an empty one)."""
    a = np.asarray(x, dtype=np.float64)
    if a.size == 0:
        return {"mean": None, "std": None, "max": None}
    return {"mean": float(a.mean()), "std": float(a.std()), "max": float(a.max())}


def quantiles(x: npt.ArrayLike) -> dict[str, float | None]:
    """Median and 99th percentile of a series (None for an empty one)."""
    a = np.asarray(x, dtype=np.float64)
    if a.size == 0:
        return {"median": None, "p99": None}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def shake_frames(rec: Arrays, left: str, right: str) -> npt.NDArray[np.intp]:
    """Indices of the shake frames: both characters in a shake phase.

    See :func:`~hs_robot.handshake.phases.shake_mask`.
    """
    return np.flatnonzero(shake_mask(rec[f"{left}/phase"], rec[f"{right}/phase"]))


def shake_errors_mm(rec: Arrays, left: str, right: str) -> dict[str, dict[str, float | None]]:
    """Table 3's three errors over the shake phase [mm].

    Frame k's command is judged by the pose it produced, measured at frame k+1: ``hand1``/``hand2``
    are each hand's distance to its target; ``complete`` is the distance between the two grip
    points after removing the designed palm offset (the targets' difference).
    """
    idx = shake_frames(rec, left, right)
    idx = idx[idx + 1 < len(rec["t"])]
    hl = rec[f"{left}/hand_m"][idx + 1]
    hr = rec[f"{right}/hand_m"][idx + 1]
    tl = rec[f"{left}/target_m"][idx]
    tr = rec[f"{right}/target_m"][idx]
    e1 = np.linalg.norm(hl - tl, axis=1) * 1e3
    e2 = np.linalg.norm(hr - tr, axis=1) * 1e3
    ec = np.linalg.norm((hl - hr) - (tl - tr), axis=1) * 1e3
    return {"complete": stats(ec), "hand1": stats(e1), "hand2": stats(e2)}


def side_view_angles_deg(rec: Arrays, left: str, right: str) -> dict[str, float | None]:
    """The paper's side view (4.1.2) of the recorded shake.

    It gives EF, SF, SE [deg], the shake distance and the elbow distance [mm] and their ratio.
    The frames of the lowest and the highest grip position during the shake (the grip midpoint
    of the two hands) make the quadrilateral; the elbow line joins the two elbows at the lowest
    frame (the paper takes the lowest point where the elbows move), the shake line joins the
    lowest and the highest grip. See :func:`line_angles_deg` for the angles.
    """
    keys = ("EF", "SF", "SE", "shake_distance_measured_mm", "elbow_distance_measured_mm",
            "shake_ratio")
    idx = shake_frames(rec, left, right)
    if idx.size < 2:
        return dict.fromkeys(keys)
    mid = 0.5 * (rec[f"{left}/hand_m"][idx] + rec[f"{right}/hand_m"][idx])
    lo, hi = int(np.argmin(mid[:, 2])), int(np.argmax(mid[:, 2]))
    shake = mid[hi] - mid[lo]
    k = idx[lo]
    elbow = rec[f"{right}/elbow_m"][k] - rec[f"{left}/elbow_m"][k]
    out: dict[str, float | None] = dict(line_angles_deg(elbow, shake))
    s, e = float(np.linalg.norm(shake)), float(np.linalg.norm(elbow))
    out["shake_distance_measured_mm"] = s * 1e3
    out["elbow_distance_measured_mm"] = e * 1e3
    out["shake_ratio"] = s / e if e > 0.0 else None
    return out


def design_angles_deg(elbows: tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]],
                      shake: npt.NDArray[np.float64]) -> dict[str, float]:
    """EF, SF, SE [deg] of the planned shake.

    The lines are the elbow line at the shake's lowest point as planned and the shake vector (SE
    is 90 by construction).
    """
    return line_angles_deg(elbows[1] - elbows[0], shake)


def line_angles_deg(elbow: npt.NDArray[np.float64], shake: npt.NDArray[np.float64]
                    ) -> dict[str, float]:
    """EF, SF, SE [deg] of an elbow line and a shake line, as the paper's side view shows them.

    The elbow line runs from the left to the right elbow, the shake line from the lowest to the
    highest grip.

    The view looks across the vertical plane of the elbow line, the left elbow on the left:
    EF is the elbow line's elevation (positive when the right elbow is higher), SF the shake
    line's angle from the floor measured from the same horizontal direction (90 is straight up,
    more when it leans toward the left), SE the angle between the two lines. For a shake in that
    plane SF = SE + EF, the superposition the paper notes; a shake out of the plane breaks it.
    """
    e = np.asarray(elbow, dtype=np.float64)
    s = np.asarray(shake, dtype=np.float64)
    h = math.hypot(float(e[0]), float(e[1]))
    ux, uy = (float(e[0]) / h, float(e[1]) / h) if h > 1e-12 else (1.0, 0.0)
    ef = math.degrees(math.atan2(float(e[2]), h))
    sf = math.degrees(math.atan2(float(s[2]), ux * float(s[0]) + uy * float(s[1])))
    c = float(e @ s) / max(float(np.linalg.norm(e) * np.linalg.norm(s)), 1e-12)
    se = math.degrees(math.acos(max(-1.0, min(1.0, c))))
    return {"EF": ef, "SF": sf, "SE": se}
