"""The handshake phases as a finite-state machine per character (Fig. 6).

States: N1/N2 neutral (initiator/other), D dummy, A1/A2 approach, S1/S2 shake, R1/R2 retreat.
The transition table is data; :class:`PhaseMachine` refuses anything else. A *shake frame* is
one in which every character is in a shake phase (:data:`SHAKE_PHASES`): the interaction tags
those frames for the backends, the metrics measure over them, a replay finds them again in a
recording (:func:`shake_mask`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt


class Phase(enum.Enum):
    """A handshake phase (Fig. 6); the value is its label in recordings.

    N1/N2 neutral (initiator/other), D dummy, A1/A2 approach, S1/S2 shake, R1/R2 retreat.
    """
    N1 = "N1"
    N2 = "N2"
    D = "D"
    A1 = "A1"
    A2 = "A2"
    S1 = "S1"
    S2 = "S2"
    R1 = "R1"
    R2 = "R2"

    @property
    def kind(self) -> str:
        """``neutral``, ``dummy``, ``approach``, ``shake`` or ``retreat``."""
        return _KIND[self.value[0]]


_KIND = {"N": "neutral", "D": "dummy", "A": "approach", "S": "shake", "R": "retreat"}

#: The phases in which a character shakes.
SHAKE_PHASES: frozenset[Phase] = frozenset(p for p in Phase if p.kind == "shake")
_SHAKE_LABELS = sorted(p.value for p in SHAKE_PHASES)


def shake_mask(*labels: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """Per frame, whether every character is in a shake phase (a shake frame).

    Args:
        labels: one (F,) series of recorded phase labels per character.
    """
    mask: npt.NDArray[np.bool_] | None = None
    for series in labels:
        m = np.isin(np.asarray(series).astype(str), _SHAKE_LABELS)
        mask = m if mask is None else mask & m
    if mask is None:
        raise ValueError("shake_mask needs the phase labels of at least one character")
    return mask

#: Allowed transitions. The initiator returns from D to neutral on refusal; A -> S is the one
#: synchronized transition (both characters take it on the same frame); A -> R abandons an
#: approach that found no contact (a responsive partner whose person never came, or was lost).
TRANSITIONS: dict[Phase, frozenset[Phase]] = {
    Phase.N1: frozenset({Phase.D}),
    Phase.D: frozenset({Phase.A1, Phase.N1}),
    Phase.A1: frozenset({Phase.S1, Phase.R1}),
    Phase.S1: frozenset({Phase.R1}),
    Phase.R1: frozenset({Phase.N1}),
    Phase.N2: frozenset({Phase.A2}),
    Phase.A2: frozenset({Phase.S2, Phase.R2}),
    Phase.S2: frozenset({Phase.R2}),
    Phase.R2: frozenset({Phase.N2}),
}


@dataclass
class PhaseMachine:
    """One character's phase state and its history of (state, start time [s])."""

    state: Phase
    history: list[tuple[Phase, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.history:
            self.history.append((self.state, 0.0))

    def go(self, to: Phase, t: float) -> None:
        """Enter phase ``to`` at time ``t`` [s].

        Raises:
            ValueError: :data:`TRANSITIONS` does not allow the step.
        """
        if to not in TRANSITIONS[self.state]:
            raise ValueError(f"illegal phase transition {self.state.value} -> {to.value}")
        self.state = to
        self.history.append((to, t))

    @property
    def t_entered(self) -> float:
        """When the current phase started [s]."""
        return self.history[-1][1]
