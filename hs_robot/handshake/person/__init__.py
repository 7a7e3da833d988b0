"""A person shakes hands with the robot: an operator's character and a responsive partner.

One character is a person driving its arm through the teleoperation path (:mod:`.operator`);
the other is a procedural partner (:mod:`.partner`) that reads the person's approach
(:mod:`.approach`), reacts with human timing (:mod:`.reaction`), phase-locks to the person's
shake (:mod:`hs_robot.sync`), grips and lets go. :mod:`.interaction` ties the two to one arbiter
and the frame runner; :mod:`.run` runs it end to end and writes the report, whose ``synchrony``
section :mod:`.synchrony` computes from the recording (docs/hil.md).

``run_person_handshake(PersonSettings(...))`` runs one and returns the report and the recording.
"""

from hs_robot.handshake.person.approach import ApproachConfig, ApproachReader
from hs_robot.handshake.person.interaction import HilSource, PersonHandshake
from hs_robot.handshake.person.operator import (
    GraspsOnContact,
    OperatorArm,
    OperatorFrame,
    OperatorSpec,
    is_operator,
    parse_operator,
    synthetic_source,
)
from hs_robot.handshake.person.partner import (
    PartnerConfig,
    PartnerStep,
    ResponsivePartner,
    no_load_speeds,
    openness,
    pull,
)
from hs_robot.handshake.person.reaction import Reaction, ReactionConfig
from hs_robot.handshake.person.run import PersonRun, PersonSettings, run_person_handshake
from hs_robot.handshake.person.synchrony import synchrony

__all__ = [
    "ApproachConfig",
    "ApproachReader",
    "GraspsOnContact",
    "HilSource",
    "OperatorArm",
    "OperatorFrame",
    "OperatorSpec",
    "PartnerConfig",
    "PartnerStep",
    "PersonHandshake",
    "PersonRun",
    "PersonSettings",
    "Reaction",
    "ReactionConfig",
    "ResponsivePartner",
    "is_operator",
    "no_load_speeds",
    "openness",
    "parse_operator",
    "pull",
    "run_person_handshake",
    "synchrony",
    "synthetic_source",
]
