"""Controller configurations: the shared bases, their validators, and building one from keywords.

Every controller has a frozen dataclass config validated in ``__post_init__`` (errors name the
class, the field and the valid range); ``make_controller(name, arm, **params)`` overrides its
defaults through :func:`build_config`, which rejects unknown names.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, TypeVar

from hs_robot.config import check_float, check_int
from hs_robot.errors import ConfigError


def check_bool(value: object, source: str, field: str) -> bool:
    """A true/false flag, or ConfigError naming the field."""
    if not isinstance(value, bool):
        raise ConfigError(source, field, f"must be true or false, got {value!r}")
    return value


@dataclass(frozen=True)
class SolverConfig:
    """Parameters every controller shares.

    Attributes:
        tolerance_m: the solver stops iterating within a frame once the hand is this close to the
            target [m].
        reach_tolerance_m: the target counts as reached within this distance [m]; a hand
            resting farther from it, with no joint able to bring it closer, has stalled, and a
            target no posture brings the hand this close to is unreachable.
        global_reach: when the hand stalls short of a static target, search the joint space for
            a posture that reaches it and move there (:mod:`hs_robot.controllers.global_reach`).
            Without it ``reachable`` is False only beyond the reach sphere.
    """

    tolerance_m: float = 1e-5
    reach_tolerance_m: float = 1e-3
    global_reach: bool = True

    def __post_init__(self) -> None:
        """Validate the fields; ConfigError names the field and its valid range."""
        src = type(self).__name__
        check_float(self.tolerance_m, src, "tolerance_m", lo=0.0, hi=0.1, lo_open=True)
        check_float(self.reach_tolerance_m, src, "reach_tolerance_m", lo=0.0, hi=1.0,
                    lo_open=True)
        check_bool(self.global_reach, src, "global_reach")


@dataclass(frozen=True)
class JacobianSolverConfig(SolverConfig):
    """Parameters the Jacobian solvers (JT, DLS) share.

    Attributes:
        iterations: maximum iterations per frame.
        error_clamp_reach: the position error followed in one step is clamped to this fraction
            of the arm's reach, keeping each step where the linearisation holds.
        orientation_clamp: largest hand-direction error followed in one step (unit vectors'
            difference, 0.5 is about 29 degrees).
        predict: warm-start each frame from the last joint increment while the target moves.
        predict_curvature: how much of the change of the last increment the warm start carries
            on too (0: first-order prediction, 1: quadratic extrapolation).
        reach_margin: a target beyond the reach sphere is replaced by the sphere's nearest
            point pulled this fraction of the reach inside (the arm then stops just short of
            stretched, away from the singularity, where steps toward a point beyond it
            overshoot back and forth).
    """

    iterations: int = 1
    error_clamp_reach: float = 0.2
    orientation_clamp: float = 0.5
    predict: bool = False
    predict_curvature: float = 0.0
    reach_margin: float = 0.005

    def __post_init__(self) -> None:
        """Validate the fields; ConfigError names the field and its valid range."""
        super().__post_init__()
        src = type(self).__name__
        check_int(self.iterations, src, "iterations", lo=1, hi=1000)
        check_float(self.error_clamp_reach, src, "error_clamp_reach", lo=0.0, hi=10.0,
                    lo_open=True)
        check_float(self.orientation_clamp, src, "orientation_clamp", lo=0.0, hi=2.0,
                    lo_open=True)
        check_bool(self.predict, src, "predict")
        check_float(self.predict_curvature, src, "predict_curvature", lo=0.0, hi=1.0)
        check_float(self.reach_margin, src, "reach_margin", lo=0.0, hi=0.5)


C = TypeVar("C", bound=SolverConfig)


def build_config(cls: type[C], config: C | None, params: Mapping[str, Any], source: str) -> C:
    """``config`` (or the defaults) with ``params`` overriding fields; unknown names rejected.

    Raises:
        ConfigError: an unknown parameter (the message lists the valid ones) or an invalid value.
    """
    base = cls() if config is None else config
    known = {f.name for f in fields(cls)}
    for key in params:
        if key not in known:
            raise ConfigError(source, key, f"unknown parameter; valid: {', '.join(sorted(known))}")
    return replace(base, **params) if params else base
