"""Characters: an arm plus personality traits (section 5 of the paper).

Traits are key -> value pairs; ``dominance`` in [0, 1] is the one the handshake model uses and
``grip_n`` in [0.5, 5] N how hard the character's hand squeezes (default 2.5 N, the average
human handshake grip; :mod:`hs_robot.handshake.grip`); any others are kept and ignored.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from hs_robot.arm import ArmDescription, ArmModel
from hs_robot.config import check_float
from hs_robot.handshake.grip import DEFAULT_GRIP_N, GRIP_N_RANGE


@dataclass(frozen=True)
class Character:
    """A named arm with personality traits.

    Attributes:
        name: ``left`` or ``right`` in a two-arm scene (any string elsewhere).
        arm: the mounted, scaled arm.
        traits: personality traits; ``dominance`` in [0, 1] (default 0.5), ``grip_n`` the grip
            force [N] in :data:`~hs_robot.handshake.grip.GRIP_N_RANGE` (default 2.5).
    """

    name: str
    arm: ArmModel
    traits: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        traits = dict(self.traits)
        traits.setdefault("dominance", 0.5)
        d = traits["dominance"]
        if isinstance(d, bool) or not isinstance(d, (int, float)):
            raise ValueError(f"character {self.name}: dominance must be a number in [0, 1], "
                             f"got {d!r}")
        check_float(float(d), f"character {self.name}", "dominance", lo=0.0, hi=1.0)
        traits.setdefault("grip_n", DEFAULT_GRIP_N)
        g = traits["grip_n"]
        lo, hi = GRIP_N_RANGE
        if isinstance(g, bool) or not isinstance(g, (int, float)):
            raise ValueError(f"character {self.name}: grip_n must be a force in [{lo:g}, {hi:g}] "
                             f"N, got {g!r}")
        check_float(float(g), f"character {self.name}", "grip_n", lo=lo, hi=hi)
        traits["grip_n"] = float(g)
        object.__setattr__(self, "traits", MappingProxyType(traits))

    @property
    def dominance(self) -> float:
        """The character's dominance trait in [0, 1]."""
        return float(self.traits["dominance"])

    @property
    def grip_n(self) -> float:
        """How hard the hand squeezes in a grip [N]."""
        return float(self.traits["grip_n"])

    @property
    def scale(self) -> float:
        """The factor on every length of the character's arm."""
        return self.arm.scale

    @classmethod
    def build(
        cls,
        name: str,
        position: tuple[float, float, float],
        yaw: float,
        *,
        scale: float = 1.0,
        dominance: float = 0.5,
        description: ArmDescription | None = None,
        **traits: Any,
    ) -> Character:
        """A character standing at ``position`` [m] facing ``yaw`` [rad]."""
        if isinstance(scale, bool) or not math.isfinite(scale) or scale <= 0:
            raise ValueError(f"character {name}: scale must be > 0, got {scale}")
        desc = (description or ArmDescription.default()).with_mounting(position, yaw)
        return cls(name, ArmModel(desc.with_scale(scale)), {"dominance": dominance, **traits})


def facing_pair(
    separation: float = 0.40,
    *,
    scales: tuple[float, float] = (1.0, 1.0),
    dominance: tuple[float, float] = (0.5, 0.5),
    description: ArmDescription | None = None,
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> tuple[Character, Character]:
    """The default scene: two characters facing each other across ``separation`` [m].

    ``left`` stands at -separation/2 facing +x, ``right`` at +separation/2 facing -x, both on
    the x axis, shifted by ``offset`` [m].
    """
    if not math.isfinite(separation) or separation <= 0:
        raise ValueError(f"separation must be > 0 m, got {separation}")
    ox, oy, oz = offset
    left = Character.build("left", (ox - separation / 2, oy, oz), 0.0, scale=scales[0],
                           dominance=dominance[0], description=description)
    right = Character.build("right", (ox + separation / 2, oy, oz), math.pi, scale=scales[1],
                            dominance=dominance[1], description=description)
    return left, right
