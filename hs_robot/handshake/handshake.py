"""The handshake interaction: two phase machines, their partial animations and the arbiter.

Each frame runs in three passes so that synchronized transitions happen on one frame: every
character first publishes its measured pose and marks arrivals with the arbiter, then every
character decides its transition, then every character samples its target.

The grippers follow the phases (:mod:`hs_robot.handshake.grip`): open for the reach, closed on the
partner's hand with the character's grip force once both hands have arrived (the grasp, the last
``grasp`` seconds of the approach, so the shake starts with the hands held), held through the
shake, opened when the return begins, closed to rest again half-way back.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from hs_robot.config import check_float, check_int
from hs_robot.controllers import HandTarget
from hs_robot.hal import SHAKE_TAG, GripCommand
from hs_robot.handshake.animation import PartialAnimation, PitchedShake, ShakePath, line, unit
from hs_robot.handshake.arbiter import Arbiter, InvitationState
from hs_robot.handshake.character import Character
from hs_robot.handshake.grip import RELEASING, GripSchedule
from hs_robot.handshake.metrics import design_angles_deg
from hs_robot.handshake.model import (
    HandshakeParams,
    HandshakePlan,
    grip_target,
    plan_handshake,
)
from hs_robot.handshake.phases import SHAKE_PHASES, Phase, PhaseMachine
from hs_robot.loop.interaction import FloatArray, Interaction, PoseView
from hs_robot.paths import StaticTarget

KIND = "handshake"
GATE_GRIP = "grip"
SHARED_PATH = "shake_path"
SHARED_PLAN = "plan"
SOURCE = "handshake timing"
#: How many shakes a handshake may have.
SHAKES_RANGE = (1, 50)
# Phase groups as module constants: looking members up on the Enum class costs ~0.2 us each,
# and the phase tests run for both characters on every frame.
_N1, _N2, _D = Phase.N1, Phase.N2, Phase.D
_APPROACH = (Phase.A1, Phase.A2)
_SHAKE = SHAKE_PHASES
_RETREAT = (Phase.R1, Phase.R2)
_SHAKE_TAGS = frozenset({SHAKE_TAG})
_NO_TAGS: frozenset[str] = frozenset()


@dataclass(frozen=True)
class HandshakeTiming:
    """Phase durations [s].

    Defaults follow measured human handshakes (Frontiers in Robotics and AI 2022,
    doi 10.3389/frobt.2022.758519): reach 0.92 s, contact 1.96 s of which the main shake is 1.31 s
    (the remaining 0.65 s of contact is split into a grip before and after the shake), return
    0.75 s. The shake itself lasts ``shakes / shake_hz`` (3 shakes at 2 Hz = 1.5 s), with
    ``shakes`` in :data:`SHAKES_RANGE` and ``shake_hz`` in [0.1, 10] Hz. Before the shake phase
    the arrived hands hold still for ``grasp`` seconds while the grippers close on each other
    (a jaw closing with a 2.5 N limit needs about 0.27 s on the twin: its rotor inertia).
    """

    start_delay: float = 0.2
    dummy: float = 0.5
    response_delay: float = 0.25
    approach: float = 0.92
    grasp: float = 0.30
    grip_before: float = 0.30
    grip_after: float = 0.35
    shakes: int = 3
    shake_hz: float = 2.0
    retreat: float = 0.75
    arrive_tolerance: float = 0.01  # [m] hand to approach target, to count as arrived
    arrive_timeout: float = 1.0  # [s] after the approach path ends, arrive anyway

    def __post_init__(self) -> None:
        for name in ("start_delay", "response_delay", "grasp", "grip_before", "grip_after"):
            check_float(getattr(self, name), SOURCE, name, lo=0.0, hi=60.0)
        for name in ("dummy", "approach", "retreat"):
            check_float(getattr(self, name), SOURCE, name, lo=0.0, hi=60.0, lo_open=True)
        check_float(self.shake_hz, SOURCE, "shake_hz", lo=0.1, hi=10.0)
        check_int(self.shakes, SOURCE, "shakes", lo=SHAKES_RANGE[0], hi=SHAKES_RANGE[1])
        check_float(self.arrive_tolerance, SOURCE, "arrive_tolerance", lo=0.0, hi=1.0,
                    lo_open=True)
        check_float(self.arrive_timeout, SOURCE, "arrive_timeout", lo=0.0, hi=60.0)


class _Participant:
    """One character's side of the handshake."""

    def __init__(self, character: Character, initiator: bool) -> None:
        self.character = character
        self.name = character.name
        self.initiator = initiator
        self.fsm = PhaseMachine(Phase.N1 if initiator else Phase.N2)
        arm = character.arm
        home = arm.chain(arm.home)
        self.neutral = np.array(home.hand, dtype=np.float64)
        n, f = arm.hand_rotation_axes(home.rotation)
        self.neutral_orientation = (np.array(n), np.array(f))
        self.anim = PartialAnimation(StaticTarget(self.neutral), self.neutral_orientation,
                                     label="neutral")
        self.t_phase = 0.0
        self.finished = False
        self.pose: PoseView | None = None
        self.grip = GripSchedule(arm)
        self.t_grasp: float | None = None  # when both hands had arrived and the jaws closed

    @property
    def phase(self) -> Phase:
        return self.fsm.state

    def enter(self, phase: Phase, t: float, anim: PartialAnimation) -> None:
        self.fsm.go(phase, t)
        self.anim = anim
        self.t_phase = t

    def local(self, t: float) -> float:
        return t - self.t_phase


class HandshakeInteraction(Interaction):
    """A dominance-weighted handshake between ``left`` (the initiator) and ``right``.

    Args:
        left, right: the characters; ``left`` invites, ``right`` accepts (or refuses).
        timing: phase durations.
        params: the handshake model's parameters.
        refuse: the invitee refuses; the initiator returns to neutral and no contact happens.
        arbiter: a shared arbiter (a new one by default).
    """

    def __init__(
        self,
        left: Character,
        right: Character,
        timing: HandshakeTiming | None = None,
        params: HandshakeParams | None = None,
        *,
        refuse: bool = False,
        arbiter: Arbiter | None = None,
    ) -> None:
        if left.name == right.name:
            raise ValueError("the two characters need distinct names")
        self.timing = timing or HandshakeTiming()
        self.params = params or HandshakeParams()
        self.refuse = refuse
        self.arbiter = arbiter or Arbiter()
        self.names = (left.name, right.name)
        self.characters = {left.name: left, right.name: right}
        self._p = {left.name: _Participant(left, True), right.name: _Participant(right, False)}
        for name in self.names:
            self.arbiter.join(name)
        self.outcome = "pending"
        self.plan: HandshakePlan | None = None
        self._plan_cache: tuple[Any, HandshakePlan] | None = None
        self.shake_path: ShakePath | None = None
        self.elbow_distance: float | None = None
        self.elbows_at_contact: tuple[FloatArray, FloatArray] | None = None
        self.t_shake: tuple[float, float] | None = None
        self._targets: dict[str, HandTarget] = {}
        self._t = 0.0

    # --- the character data may change between phases (positions, dimensions, personality) ---
    def replace_character(self, character: Character) -> None:
        """Swap in changed character data; it is picked up when the next phase starts."""
        if character.name not in self._p:
            raise KeyError(character.name)
        self.characters[character.name] = character
        self._p[character.name].character = character

    def feasibility(self) -> HandshakePlan:
        """Plan the handshake from the current characters; raises InteractionError if none.

        Planning solves IK for several candidate points (milliseconds), so a plan is reused as
        long as nothing it depends on (mountings, scales, dominance) has changed.
        """
        left, right = (self.characters[n] for n in self.names)
        key = tuple((ch.name, ch.arm.description, ch.dominance) for ch in (left, right))
        if self._plan_cache is None or self._plan_cache[0] != key:
            self._plan_cache = (key, plan_handshake(left, right, self.params,
                                                    shake_hz=self.timing.shake_hz))
        return self._plan_cache[1]

    # --- Interaction ----------------------------------------------------------------------------
    def update(self, t: float, q: Mapping[str, FloatArray]) -> dict[str, HandTarget]:
        """Sense, publish and advance each character's phase; return the hand targets."""
        ps = self._p
        for name, p in ps.items():  # pass 1: sense and publish
            p.pose = PoseView(p.character.arm, q[name])
            self.arbiter.publish(name, {"pose": p.pose, "character": p.character})
            if p.fsm.state in _APPROACH and p.anim.finished(p.local(t)):
                err = float(np.linalg.norm(p.pose.hand - p.anim.position(p.anim.duration)))
                late = p.local(t) >= p.anim.duration + self.timing.arrive_timeout
                if err <= self.timing.arrive_tolerance * p.character.scale or late:
                    self.arbiter.arrive(name, GATE_GRIP)
        for p in ps.values():  # pass 2: transitions
            self._decide(p, t)
        targets = {name: p.anim.target(p.local(t)) for name, p in ps.items()}  # pass 3
        self._targets = targets
        self._t = t
        return targets

    def grips(self) -> dict[str, GripCommand]:
        """Each character's gripper command at the last update's time."""
        return {name: p.grip.command(self._t) for name, p in self._p.items()}

    @property
    def done(self) -> bool:
        """True once both characters have finished."""
        return all(p.finished for p in self._p.values())

    @property
    def tags(self) -> frozenset[str]:
        """The shake tag while both characters shake, else none."""
        if all(p.fsm.state in _SHAKE for p in self._p.values()):
            return _SHAKE_TAGS
        return _NO_TAGS

    def phase_labels(self) -> dict[str, str]:
        """Each character's current phase (``N1`` ... ``R2``)."""
        # _value_ (the member's value, as Enum documents it) skips the property machinery.
        return {name: p.fsm.state._value_ for name, p in self._p.items()}

    def phase_history(self) -> dict[str, list[tuple[str, float]]]:
        """Each character's phases in order, as (phase, start time [s])."""
        return {name: [(ph.value, t) for ph, t in p.fsm.history] for name, p in self._p.items()}

    def summary(self) -> dict[str, Any]:
        """The outcome, contact point, elbow and shake distances and design angles."""
        return {
            "outcome": self.outcome,
            "contact_point_m": None if self.plan is None else self.plan.contact.tolist(),
            "elbow_distance_m": self.elbow_distance,
            "shake_distance_m": None if self.shake_path is None
            else float(np.linalg.norm(self.shake_path.shake)),
            "t_shake_s": self.t_shake,
            "design_angles_deg": None if self.shake_path is None or self.plan is None
            else design_angles_deg(self._design_elbows(self.plan), self.plan.shake),
            "design_shake_ratio": None if self.shake_path is None or self.plan is None
            else self.plan.shake_ratio,
        }

    def _design_elbows(self, plan: HandshakePlan) -> tuple[FloatArray, FloatArray]:
        return plan.elbows_low[self.names[0]], plan.elbows_low[self.names[1]]

    # --- the phase machine ----------------------------------------------------------------------
    def _decide(self, p: _Participant, t: float) -> None:
        tm = self.timing
        local = p.local(t)
        ph = p.phase
        arb = self.arbiter
        partner = self.names[1] if p.name == self.names[0] else self.names[0]
        if ph is _N1:
            if p.anim.label == "return":  # refused: back to neutral, then done
                if p.anim.finished(local):
                    p.anim = self._hold_neutral(p)
                    p.finished = True
            elif not p.finished and t >= tm.start_delay:
                p.enter(Phase.D, t, self._dummy(p))
                p.grip.open(t)  # the hand opens as it is offered
                arb.invite(p.name, partner, KIND, t)
        elif ph is _N2 and not p.finished:
            inv = arb.pending_for(p.name)
            if inv is not None and t >= inv.t_sent + tm.response_delay:
                arb.answer(p.name, not self.refuse, t)
                if self.refuse:
                    p.finished = True
                    self.outcome = "refused"
                else:
                    p.enter(Phase.A2, t, self._approach(p))
                    p.grip.open(t)
        elif ph is _D:
            inv = arb.invitation_of(p.name)
            if inv is None or inv.state is InvitationState.REFUSED:
                p.enter(Phase.N1, t, self._to_neutral(p, tm.retreat, "return"))
                p.grip.rest(t)
            elif inv.state is InvitationState.ACCEPTED and p.anim.finished(local):
                p.enter(Phase.A1, t, self._approach(p))
        elif ph in _APPROACH:
            if p.t_grasp is None and arb.gate_open(p.name, GATE_GRIP):
                p.t_grasp = t  # both have arrived: close on the partner's hand
                p.grip.close(t, p.character.grip_n)
            if p.t_grasp is not None and t >= p.t_grasp + tm.grasp - 1e-9:
                p.enter(Phase.S1 if p.initiator else Phase.S2, t, self._shake(p, t))
        elif ph in _SHAKE:
            if p.anim.finished(local):
                p.enter(Phase.R1 if p.initiator else Phase.R2, t,
                        self._to_neutral(p, tm.retreat, "retreat"))
                p.grip.release(t)
                if self.outcome == "pending":
                    self.outcome = "shook"
        elif ph in _RETREAT:
            if p.grip.state == RELEASING and local >= 0.5 * p.anim.duration:
                p.grip.rest(t)  # the hands are apart: close again on the way back
            if p.anim.finished(local):
                p.enter(Phase.N1 if p.initiator else Phase.N2, t, self._hold_neutral(p))
                p.grip.rest(t)
                p.finished = True
                arb.end(p.name, t)

    # --- partial animations, each built from the current state ----------------------------------
    def _current(self, p: _Participant) -> tuple[FloatArray, tuple[FloatArray, FloatArray]]:
        assert p.pose is not None
        return p.pose.hand, p.pose.orientation

    def _dummy(self, p: _Participant) -> PartialAnimation:
        """The initiator's hand moves a short way in front of it, turning toward a grip."""
        arm = p.character.arm
        start, orient = self._current(p)
        fwd = arm.forward_dir()
        s = arm.scale
        end = start + fwd * 0.04 * s + np.array([0.0, 0.0, 0.02 * s])
        grip = grip_target(arm, end + 0.5 * arm.palm_thickness * np.cross([0, 0, 1.0], fwd))
        assert grip.normal is not None and grip.finger is not None
        half = (unit(orient[0] + grip.normal), unit(orient[1] + grip.finger))
        return PartialAnimation(line(start, end, self.timing.dummy), orient, half, label="dummy")

    def _approach(self, p: _Participant) -> PartialAnimation:
        """From the current hand to the grip target at the point of contact."""
        if self.plan is None:
            # The first character to approach plans the contact from the current state of both
            # (positions, dimensions, dominance) and shares it; the second uses the same plan.
            self.plan = self.feasibility()
            self.arbiter.share(p.name, SHARED_PLAN, self.plan)
        plan = self.arbiter.shared(p.name, SHARED_PLAN)
        assert isinstance(plan, HandshakePlan)
        start, orient = self._current(p)
        tgt = plan.targets[p.name]  # the palm vertical; the finger level unless pitched
        assert tgt.normal is not None and tgt.finger is not None
        return PartialAnimation(line(start, tgt.position, self.timing.approach), orient,
                                (tgt.normal, tgt.finger), label="approach")

    def _shake(self, p: _Participant, t: float) -> PartialAnimation:
        """Follow the one shared shake path, offset by this hand's palm offset.

        The finger pitches as planned.
        """
        plan = self.arbiter.shared(p.name, SHARED_PLAN)
        assert isinstance(plan, HandshakePlan)
        path = self.arbiter.shared(p.name, SHARED_PATH)
        if path is None:
            # The planned shake (solved for the elbow line at its lowest point); the elbows as
            # measured now are kept for the report.
            me = p.pose
            other = self.arbiter.partner_data(p.name)
            assert me is not None and other is not None
            elbows = {p.name: me.elbow, self.arbiter.partner(p.name): other["pose"].elbow}
            self.elbows_at_contact = (elbows[self.names[0]].copy(), elbows[self.names[1]].copy())
            self.elbow_distance = plan.elbow_distance
            tm = self.timing
            path = ShakePath(plan.contact, plan.shake, tm.shakes, tm.shake_hz, tm.grip_before,
                             tm.grip_after)
            self.arbiter.share(p.name, SHARED_PATH, path)
            self.shake_path = path
            self.t_shake = (t + tm.grip_before, t + tm.grip_before + path.shake_time)
        assert isinstance(path, ShakePath)
        tgt = grip_target(p.character.arm, path.contact)
        assert tgt.normal is not None and tgt.finger is not None
        return PitchedShake(path, tgt.normal, tgt.finger, plan.shake_pitch[p.name],
                            offset=tgt.position - path.contact,
                            base=p.character.arm.base_position)

    def _to_neutral(self, p: _Participant, duration: float, label: str) -> PartialAnimation:
        start, orient = self._current(p)
        return PartialAnimation(line(start, p.neutral, duration), orient, p.neutral_orientation,
                                label=label)

    def _hold_neutral(self, p: _Participant) -> PartialAnimation:
        return PartialAnimation(StaticTarget(p.neutral), p.neutral_orientation, label="neutral")


__all__ = ["SHAKES_RANGE", "HandshakeInteraction", "HandshakeTiming"]
