"""The operator's character and the responsive partner in one frame runner.

:class:`PersonHandshake` is the interaction: the operator's character (the person, through their
arm) and a :class:`~hs_robot.handshake.person.partner.ResponsivePartner` joined to one
:class:`~hs_robot.handshake.arbiter.Arbiter`. The person's character has the paper's phases of
the initiator, observed from what the arm does rather than played: N1 until the hand comes
forward toward the partner (:mod:`hs_robot.handshake.person.approach`), which is its invitation (D);
A1 once accepted, until the hand is within the contact distance of the partner's published
point of contact (both arrive at the grip gate) and the grasp is over (S1 and S2 on one
frame); R1 when the partner lets go; N1 when it is back in neutral. Each frame runs in the same
three passes as the procedural handshake: publish and arrive, decide, target.

:class:`HilSource` is the frame runner's command source: the operator's arm through its
teleoperation source (:class:`~.operator.OperatorArm`), the partner through its IK
controller and, near a person, a cap on its joint speeds (a fraction of each servo's no-load
speed, through :func:`hs_robot.safety.limit_command`; the HAL's clamp follows as for every
command). A lost operator makes the partner hold and retreat slowly; once it is back in neutral
the run ends with the operator's fault (the runner's safe stop).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from hs_robot.arm import ArmModel
from hs_robot.controllers import Controller
from hs_robot.hal import SHAKE_TAG
from hs_robot.handshake.arbiter import Arbiter, InvitationState
from hs_robot.handshake.character import Character
from hs_robot.handshake.model import HandshakePlan
from hs_robot.handshake.person.approach import ApproachReader
from hs_robot.handshake.person.operator import OperatorArm, OperatorFrame
from hs_robot.handshake.person.partner import (
    GATE_GRIP,
    KIND,
    LIVE,
    LOST,
    PartnerConfig,
    PartnerStep,
    ResponsivePartner,
)
from hs_robot.handshake.phases import SHAKE_PHASES, Phase, PhaseMachine
from hs_robot.loop import Command, CommandSource, Extras, Frame
from hs_robot.loop.interaction import PoseView
from hs_robot.safety import limit_command

log = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]
_SHAKE_TAGS = frozenset({SHAKE_TAG})
_NO_TAGS: frozenset[str] = frozenset()
#: After a refusal, the handshake is over once the hand has left the zone, or after this [s].
REFUSED_LINGER_S = 5.0
#: Synthetic input over and no handshake under way: end the run after this much more [s].
IDLE_GRACE_S = 1.0
#: Synthetic input over and the handshake still under way this much later [s]: the partner
#: never let go; end the run (aborted) rather than hold for ever.
STUCK_GRACE_S = 10.0


class PersonHandshake:
    """The person's character and the responsive partner (module docstring).

    Args:
        person: the operator's character.
        partner: the procedural partner.
        plan: the handshake planned between them (:func:`~hs_robot.handshake.plan_handshake`).
        dt: the frame period [s].
        config: the partner's settings.
        arbiter: a shared arbiter (a new one by default).
    """

    def __init__(self, person: Character, partner: Character, plan: HandshakePlan, dt: float,
                 config: PartnerConfig | None = None, *, arbiter: Arbiter | None = None) -> None:
        if person.name == partner.name:
            raise ValueError("the two characters need distinct names")
        self.arbiter = arbiter or Arbiter()
        self.person = person
        self.names = (person.name, partner.name)
        self.config = config or PartnerConfig()
        self.arbiter.join(person.name)
        self.partner = ResponsivePartner(partner, person, plan, self.arbiter, dt, self.config)
        self.fsm = PhaseMachine(Phase.N1)
        self.reader = ApproachReader(partner.arm.shoulder, self.config.approach,
                                     partner.arm.scale, targets=[self.partner.neutral])
        self.t_invite: float | None = None
        self.t_refused: float | None = None
        self.finished = False
        self.pose: PoseView | None = None
        self.plan = plan

    @property
    def outcome(self) -> str:
        """``pending``, ``shook``, ``refused``, ``no_contact``, ``operator_lost``."""
        return self.partner.outcome

    @property
    def engaged(self) -> bool:
        """True once the partner accepted, until it is back in neutral."""
        return self.partner.t_accept is not None and not self.partner.finished

    @property
    def done(self) -> bool:
        """True once the handshake is over (or refused and the hand has left)."""
        return self.finished

    @property
    def in_contact(self) -> bool:
        """True from the contact on (the grasp), until the partner lets go."""
        return self.partner.t_grasp is not None and self.partner.phase is not Phase.R2

    def update(self, t: float, q: Mapping[str, FloatArray], operator: OperatorFrame
               ) -> PartnerStep:
        """One frame: the measured poses [rad] and the operator's arm; the partner's step."""
        name, other = self.names
        arb = self.arbiter
        partner = self.partner
        person_arm = self.person.arm
        pose = self.pose = PoseView(person_arm, q[name])
        # Pass 1: publish and arrive. The person's data are the measured pose, as a
        # procedural character's, plus what a partner may use: the person's status (live,
        # stale, lost), grip and input latency.
        arb.publish(name, {"pose": pose, "character": self.person, "status": operator.status,
                           "grip": operator.grip,
                           "input_latency_s": operator.input_latency_s})
        if self.fsm.state is Phase.A1:
            data = arb.partner_data(name)
            if data is not None and operator.status == LIVE:
                contact = np.asarray(data["contact"], dtype=np.float64)
                gap = float(np.linalg.norm(self._palm(pose) - contact))
                if gap <= self.config.contact_distance_m * partner.scale:
                    arb.arrive(name, GATE_GRIP)
        partner.sense(t, PoseView(partner.character.arm, q[other]))
        # Pass 2: transitions (the person's first: an invitation is answered on its frame).
        self._decide(t, operator)
        partner.decide(t)
        if self.fsm.state is Phase.A1 and partner.phase is Phase.S2:
            self.fsm.go(Phase.S1, t)  # the grasp is over: both shake from this frame
        # Pass 3: the partner's target.
        return partner.target(t)

    def _palm(self, pose: PoseView) -> FloatArray:
        anchor = pose.hand
        to_partner = self.partner.character.arm.shoulder - anchor
        to_partner[2] = 0.0
        n = float(np.linalg.norm(to_partner))
        u = to_partner / n if n > 1e-9 else np.zeros(3)
        out: FloatArray = anchor + 0.5 * self.person.arm.palm_thickness * u
        return out

    def _decide(self, t: float, operator: OperatorFrame) -> None:
        ph = self.fsm.state
        arb = self.arbiter
        name, other = self.names
        partner = self.partner
        if ph is Phase.N1:
            if self.finished or operator.status == LOST:
                return
            if self.t_refused is not None:
                if t - self.t_refused >= REFUSED_LINGER_S or (
                        self.pose is not None and self.reader.update(t, self.pose.hand) is False
                        and self.reader.distance_m > (self.config.approach.zone_m + 0.05)
                        * partner.scale):
                    self.finished = True
                return
            if operator.status == LIVE and self.pose is not None:
                if self.reader.update(t, self.pose.hand):
                    self.fsm.go(Phase.D, t)
                    self.t_invite = t
                    arb.invite(name, other, KIND, t)
                    log.info("%s invites %s (hand %.0f mm from its shoulder, %.2f m/s)", name,
                             other, self.reader.distance_m * 1e3, self.reader.speed_mps)
            else:
                self.reader.reset()
        elif ph is Phase.D:
            inv = arb.invitation_of(name)
            if inv is None or inv.state is InvitationState.REFUSED:
                self.fsm.go(Phase.N1, t)
                self.t_refused = t
            elif inv.state is InvitationState.ACCEPTED:
                self.fsm.go(Phase.A1, t)
        elif ph is Phase.A1 or ph in SHAKE_PHASES:
            if partner.phase is Phase.R2:
                self.fsm.go(Phase.R1, t)
        elif ph is Phase.R1 and partner.finished:
            self.fsm.go(Phase.N1, t)
            self.finished = True
        if partner.finished and self.fsm.state is not Phase.R1:
            self.finished = True

    @property
    def tags(self) -> frozenset[str]:
        """The backend's tags of the moment: the shake tag while both are in a shake phase."""
        if self.fsm.state in SHAKE_PHASES and self.partner.phase in SHAKE_PHASES:
            return _SHAKE_TAGS
        return _NO_TAGS

    def phase_labels(self) -> dict[str, str]:
        """Each character's current phase label, for the recording."""
        return {self.names[0]: self.fsm.state.value, self.names[1]: self.partner.phase.value}

    def phase_history(self) -> dict[str, list[tuple[str, float]]]:
        """Each character's phases as (label, start time [s]), for the report."""
        return {self.names[0]: [(p.value, t) for p, t in self.fsm.history],
                self.names[1]: [(p.value, t) for p, t in self.partner.fsm.history]}

    def summary(self) -> dict[str, Any]:
        """What happened, for the report (SI)."""
        return {"outcome": self.outcome, "t_invite_s": self.t_invite,
                "approach_peak_speed_mps": self.reader.peak_speed_mps,
                "partner": self.partner.summary()}


class HilSource(CommandSource):
    """The frame runner's command source for a person and a partner (module docstring).

    Args:
        operator: the operator's arm.
        handshake: the interaction.
        controller: the partner's IK controller.
        arms: both arms by name (the operator's and the partner's).
        speed_cap: (n,) the partner's joint speed cap near a person [rad/s]; None: none
            beyond the HAL's.
        duration_s: end the run after this much loop time [s]; None: when the handshake is
            over (or a synthetic person's input ended with none under way).
    """

    def __init__(self, operator: OperatorArm, handshake: PersonHandshake, controller: Controller,
                 arms: Mapping[str, ArmModel], *, speed_cap: FloatArray | None = None,
                 duration_s: float | None = None) -> None:
        self.operator = operator
        self.handshake = handshake
        self.controller = controller
        self.arms = dict(arms)
        self.partner_name = handshake.names[1]
        self.speed_cap = speed_cap
        self.duration_s = duration_s
        self._last_sent: dict[str, FloatArray] = {}
        self._extras: dict[str, Any] = {}
        self._t = 0.0
        self._ended = False
        self.held_frames = 0
        self.capped_frames = 0
        self.partner_speed_rad_s: list[FloatArray] = []
        self.partner_modes: list[str] = []

    # --- CommandSource ----------------------------------------------------------------------
    def start_pose(self, arms: Mapping[str, ArmModel]) -> dict[str, FloatArray]:
        """Both arms start at their home pose."""
        return {name: arm.home for name, arm in arms.items()}

    @property
    def done(self) -> bool:
        """True once the run should end (the handshake is over, or the duration is up)."""
        return self._ended

    def step(self, frame: Frame) -> Command:
        """This frame's commands: the operator's arm, the partner's arm and both grippers."""
        t = frame.t
        self._t = t
        hs = self.handshake
        op_name, partner_name = hs.names
        op_arm = self.operator
        if op_arm.error is not None and not hs.engaged:
            # Lost with no handshake under way, or after the partner's slow retreat.
            raise op_arm.error
        op_arm.feel(hs.in_contact)  # a synthetic person closes its hand on the partner's
        # The prediction is wanted while the hands hold each other and shake (or are about
        # to: the grasp), not once the partner settles, pauses or holds a lost operator.
        op_arm.shaking(hs.in_contact and hs.partner.mode in ("grasp", "shake"))
        op = op_arm.step(frame)
        if op_arm.error is not None and not hs.engaged:
            raise op_arm.error
        step = hs.update(t, frame.q, op)
        s0 = time.perf_counter_ns()
        q_prev = self._last_sent.get(partner_name, frame.q[partner_name])
        q_p = self.controller.solve(frame.q[partner_name], step.target, frame.dt).q
        if self.speed_cap is not None:
            arm = self.arms[partner_name]
            limited = limit_command(q_p, q_prev, arm.limits, self.speed_cap, frame.dt)
            if limited.any_speed_clamped:
                self.capped_frames += 1
            q_p = limited.q
        partner_us = (time.perf_counter_ns() - s0) / 1e3
        q_op = op.q
        if q_op is None:
            self.held_frames += 1
            q_op = self._last_sent.get(op_name, frame.q[op_name])
        self.partner_modes.append(step.mode)
        ex = self._extras = {f"hil/{k}": v for k, v in step.signals.items()}
        ex["hil/partner_mode"] = step.mode
        ex["hil/operator_status"] = op.status
        ex["hil/operator_state"] = op.state
        ex["hil/input_age_s"] = op.input_age_s
        ex["hil/predict_weight"] = op.prediction_weight
        ex["hil/predict_offset_m"] = op.prediction_offset_m
        ex["hil/predict_horizon_s"] = op.prediction_horizon_s
        if self._finished(t):
            self._ended = True
        grips = {partner_name: step.grip_command}
        if op.grip_command is not None:  # else the person's gripper keeps its last command
            grips[op_name] = op.grip_command
        return Command({op_name: q_op, partner_name: q_p},
                       {op_name: op.hand_target, partner_name: step.target.position},
                       hs.phase_labels(), {op_name: op.step_us, partner_name: partner_us},
                       hs.tags, grips)

    def _finished(self, t: float) -> bool:
        hs = self.handshake
        if self.duration_s is not None and t + 1e-9 >= self.duration_s:
            return True
        if self.operator.error is not None:
            return False  # the next frame raises, after the partner is back in neutral
        if hs.done:
            return True
        end = self.operator.input_duration_s
        if not math.isfinite(end):
            return False
        if hs.engaged and t > end + STUCK_GRACE_S:
            log.warning("the person's input ended %.1f s ago and the partner has not let go: "
                        "ending the run", t - end)
            return True
        return t > end + IDLE_GRACE_S and not hs.engaged

    def sent(self, frame: Frame, sent: Mapping[str, FloatArray], sent_ns: int) -> None:
        """Keep what went out (the partner's speeds) and pass it on to the operator's arm."""
        prev = self._last_sent.get(self.partner_name)
        now = np.asarray(sent[self.partner_name], dtype=np.float64)
        if prev is not None:
            self.partner_speed_rad_s.append(np.abs(now - prev) / frame.dt)
        self._last_sent = {k: np.asarray(v, dtype=np.float64) for k, v in sent.items()}
        self.operator.sent(frame, dict(sent), sent_ns)

    def extras(self, frame: Frame) -> Extras:
        """The operator's ``operator/...`` and the partner's ``hil/...`` series for this frame."""
        return {**self.operator.extras(), **self._extras}


__all__ = ["IDLE_GRACE_S", "REFUSED_LINGER_S", "STUCK_GRACE_S", "HilSource", "PersonHandshake"]
