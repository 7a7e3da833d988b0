"""The handshake: characters, model, arbiter, phase machine, interaction, metrics and runs.

The model places the contact point, the shake and the grip; the interaction ties the parts
together; plots and the end-to-end run complete the package.

``run_handshake(HandshakeSettings(...))`` runs one on a backend and returns the report and the
recording; :class:`HandshakeInteraction` is the :class:`~hs_robot.loop.Interaction` itself.
``run_person_handshake(PersonSettings(...))`` runs one between a person (an operator) and a
:class:`ResponsivePartner` (:mod:`hs_robot.handshake.person`, docs/hil.md).
"""

from hs_robot.handshake.arbiter import Arbiter, Invitation, InvitationState
from hs_robot.handshake.character import Character, facing_pair
from hs_robot.handshake.handshake import SHAKES_RANGE, HandshakeInteraction, HandshakeTiming
from hs_robot.handshake.metrics import shake_errors_mm, shake_frames, side_view_angles_deg
from hs_robot.handshake.model import HandshakeParams, HandshakePlan, plan_handshake
from hs_robot.handshake.person import (
    HilSource,
    PartnerConfig,
    PersonHandshake,
    PersonRun,
    PersonSettings,
    ResponsivePartner,
    run_person_handshake,
)
from hs_robot.handshake.phases import SHAKE_PHASES, Phase, PhaseMachine, shake_mask
from hs_robot.handshake.run import HandshakeRun, HandshakeSettings, build_report, run_handshake

__all__ = [
    "SHAKES_RANGE",
    "SHAKE_PHASES",
    "Arbiter",
    "Character",
    "HandshakeInteraction",
    "HandshakeParams",
    "HandshakePlan",
    "HandshakeRun",
    "HandshakeSettings",
    "HandshakeTiming",
    "HilSource",
    "Invitation",
    "InvitationState",
    "PartnerConfig",
    "PersonHandshake",
    "PersonRun",
    "PersonSettings",
    "Phase",
    "PhaseMachine",
    "ResponsivePartner",
    "build_report",
    "facing_pair",
    "plan_handshake",
    "run_handshake",
    "run_person_handshake",
    "shake_errors_mm",
    "shake_frames",
    "shake_mask",
    "side_view_angles_deg",
]
