"""The responsive partner: a procedural character that shakes hands with a person.

Where the procedural handshake plays a planned timeline (:mod:`hs_robot.handshake.handshake`),
the partner responds to what the person's hand does, as the arbiter shares it (the operator
arm's *measured* pose, exactly as between two procedural characters). Its phases are the
paper's for the character that is invited (N2 -> A2 -> S2 -> R2 -> N2):

- **N2, invitation.** The person's approach is the invitation (read from the hand:
  :mod:`hs_robot.handshake.person.approach`). The partner accepts when its ``openness`` trait (in
  [0, 1], default 1) is at least ``PartnerConfig.accept_openness``; a refusal keeps it in
  neutral.
- **A2, reaction and approach.** It starts to move after a human reaction delay, smoothly
  (:mod:`.reaction`: dead time plus a second-order lag), toward the point of contact,
  re-planned every frame as the person's hand moves: weighted by its dominance ``d``
  between its own planned contact ``P`` (the paper's model between the two characters) and the
  person's hand ``H``, ``c = (1 - d) H + d P``, always inside its reach with room for the shake.
  The weight ``d`` is its *pull* (:func:`pull`): its dominance over the person's, 0 for a
  partner no more dominant than the person. Contact is made (the arbiter's grip gate) when its
  palm is at ``c`` and the person's hand is within ``contact_distance_m`` of it: the grippers
  close on each other's hands while the hands hold for ``grasp_s`` (the grasp, as in the
  procedural handshake), then the shake begins. Without contact for ``contact_timeout_s`` it
  gives up and retreats.
- **S2, shake.** An adaptive-frequency oscillator (:mod:`hs_robot.sync.oscillator`) learns the
  person's vertical hand motion from the contact on, started on the hand's last 0.6 s (the
  person may already be shaking); the partner's own shake is coupled
  to it Kuramoto-style with the same pull (:mod:`hs_robot.sync.coupling`), predicted
  ahead by its measured loop latency (:mod:`hs_robot.sync.lag`: its hand targets against its
  measured hand) and, with ``sync_to = "person"``, the operator's input latency too, and moved
  along the vertical through the contact. When the person's shake decays the partner settles
  (its shake fades and it holds the grip).
- **R2, release and retreat.** When the person opens the grip or the hand withdraws, the
  partner releases and returns to neutral in the human return time. When the operator is lost
  (no input for the watchdog's stop time, or the operator source failed), it holds for
  ``lost_hold_s``, then releases and retreats slowly (``lost_retreat_s``).

Its gripper follows the procedural handshake's rules, through the same
:class:`~hs_robot.handshake.grip.GripSchedule`: closed at rest, open while it reaches, closed on
contact with its character's grip-force target (``grip_n``), held through the shake (and while
a lost operator is held), opened on release, and at rest again half-way back to neutral. Each
frame's :attr:`PartnerStep.grip_command` is its gripper's command; near a person the jaw moves
at no more than ``speed_fraction`` of the gripper servo's no-load speed, as the joints do.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.config import check_float
from hs_robot.controllers import HandTarget
from hs_robot.errors import ConfigError
from hs_robot.hal.gripper import GripCommand
from hs_robot.handshake.animation import PartialAnimation, line
from hs_robot.handshake.arbiter import Arbiter
from hs_robot.handshake.character import Character
from hs_robot.handshake.grip import OPENING, RELEASING, REST, SPEED_FRACTION, GripSchedule
from hs_robot.handshake.model import HandshakePlan, grip_target
from hs_robot.handshake.person.approach import ApproachConfig, ApproachReader
from hs_robot.handshake.person.reaction import Reaction, ReactionConfig
from hs_robot.handshake.phases import Phase, PhaseMachine
from hs_robot.loop.interaction import PoseView
from hs_robot.paths import min_jerk
from hs_robot.sync.coupling import CouplingConfig, DominanceCoupling
from hs_robot.sync.lag import LagConfig, LagEstimator
from hs_robot.sync.oscillator import ASSIST_WINDOW_S, AdaptiveOscillator, OscillatorConfig

if TYPE_CHECKING:
    from hs_robot.arm import ArmModel

SOURCE = "partner"
FloatArray = npt.NDArray[np.float64]
KIND = "handshake"
GATE_GRIP = "grip"
#: What the partner may synchronise with (see :class:`PartnerConfig`).
SYNC_TARGETS = ("hand", "person")
#: Operator statuses (published by the operator's character; see :mod:`.operator`).
LIVE, STALE, LOST = "live", "stale", "lost"
#: A withdrawal: the person's hand further than it was within this long [s].
WITHDRAW_WINDOW_S = 0.5
_Z = np.array([0.0, 0.0, 1.0])
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class PartnerConfig:
    """How the partner reads, reacts, shakes and ends (SI; distances at arm scale 1).

    Attributes:
        reaction: dead time and second-order lag of its motion toward the contact.
        oscillator: the adaptive oscillator that learns the person's shake (its initial
            frequency is the prior on people's: 3 Hz, inside their 2-4 Hz).
        coupling: the coupling's strength (the pull is the partner's dominance).
        lag: the online measurement of its own loop latency.
        sync_to: ``"hand"``: shake in phase with the hand it holds (the operator arm's measured
            hand; predict over its own loop latency); ``"person"``: in phase with the person
            (also predict over the operator's input latency: input age and follower lag).
        accept_openness: it accepts an invitation when its ``openness`` trait is at least this,
            in [0, 1].
        preferred_hz: its own shake frequency [Hz], in [0.5, 8] (people: about 2-4 Hz).
        preferred_amplitude_m: its own shake amplitude [m], in [0, 0.1]; None: half the
            paper's shake distance (35 % of the elbow distance) of the plan, or less so that
            its own shake's peak hand speed is at most ``max_shake_speed_mps``.
        max_shake_speed_mps: see ``preferred_amplitude_m`` [m/s], in (0, 5].
        contact_distance_m: contact when the person's hand is this close to the contact point
            [m], in (0, 0.2].
        arrive_m: its own hand counts as at the contact within this [m], in (0, 0.1].
        contact_timeout_s: no contact this long after accepting: give up [s], in (0, 60].
        grasp_s: after contact the hands hold this long while the grippers close, before the
            shake [s], in [0, 5] (a jaw closing with a 2.5 N limit needs about 0.27 s on the
            twin).
        onset_cycles: the shake grows over this many cycles after contact, in (0, 10].
        settle_fraction: the person's shake counts as decayed below this fraction of its
            peak amplitude, in (0, 1).
        settle_floor_m: ... or below this amplitude [m], in [0, 0.05].
        fade_cycles: a settling (or paused) shake fades with this time constant [cycles],
            in (0, 10].
        release_grip: the person opening the grip below this closure (after it was closed)
            is a release, in [0, 1).
        withdraw_speed_mps, withdraw_m: the person's hand leaving the partner faster than this
            [m/s], in (0, 5], and already this much further than it was at its closest within
            the last :data:`WITHDRAW_WINDOW_S` [m], in (0, 0.5], is a withdrawal.
        release_s: on a release (not a withdrawal) the hand holds still this long while the
            grip opens [s], in (0, 5].
        retreat_s: back to neutral in this [s], in (0, 10] (human return, 0.75 s).
        lost_hold_s: a lost operator: hold this long [s], in [0, 30].
        lost_retreat_s: then retreat this slowly [s], in (0, 30].
        speed_fraction: its joint speeds are capped at this fraction of each servo's no-load
            speed near a person, in (0, 1], and its gripper moves no faster; None: the arm's
            own speed limits only.
        approach: the thresholds that read the person's approach.
    """

    reaction: ReactionConfig = field(default_factory=ReactionConfig)
    oscillator: OscillatorConfig = field(default_factory=lambda: OscillatorConfig(
        initial_hz=3.0))
    coupling: CouplingConfig = field(default_factory=CouplingConfig)
    lag: LagConfig = field(default_factory=LagConfig)
    sync_to: str = "hand"
    accept_openness: float = 0.5
    preferred_hz: float = 2.0
    preferred_amplitude_m: float | None = None
    max_shake_speed_mps: float = 0.38
    contact_distance_m: float = 0.05
    arrive_m: float = 0.015
    contact_timeout_s: float = 4.0
    grasp_s: float = 0.3
    onset_cycles: float = 0.5
    settle_fraction: float = 0.3
    settle_floor_m: float = 0.003
    fade_cycles: float = 0.5
    release_grip: float = 0.3
    withdraw_speed_mps: float = 0.08
    withdraw_m: float = 0.03
    release_s: float = 0.35
    retreat_s: float = 0.75
    lost_hold_s: float = 1.0
    lost_retreat_s: float = 2.5
    speed_fraction: float | None = 0.5
    approach: ApproachConfig = field(default_factory=ApproachConfig)

    def __post_init__(self) -> None:
        if self.sync_to not in SYNC_TARGETS:
            raise ConfigError(SOURCE, "sync_to", f"must be one of {list(SYNC_TARGETS)}, got "
                              f"{self.sync_to!r}")
        check_float(self.accept_openness, SOURCE, "accept_openness", lo=0.0, hi=1.0)
        check_float(self.preferred_hz, SOURCE, "preferred_hz", lo=0.5, hi=8.0)
        if self.preferred_amplitude_m is not None:
            check_float(self.preferred_amplitude_m, SOURCE, "preferred_amplitude_m", lo=0.0,
                        hi=0.1)
        check_float(self.max_shake_speed_mps, SOURCE, "max_shake_speed_mps", lo=0.0, hi=5.0,
                    lo_open=True)
        check_float(self.contact_distance_m, SOURCE, "contact_distance_m", lo=0.0, hi=0.2,
                    lo_open=True)
        check_float(self.arrive_m, SOURCE, "arrive_m", lo=0.0, hi=0.1, lo_open=True)
        check_float(self.contact_timeout_s, SOURCE, "contact_timeout_s", lo=0.0, hi=60.0,
                    lo_open=True)
        check_float(self.release_s, SOURCE, "release_s", lo=0.0, hi=5.0, lo_open=True)
        check_float(self.grasp_s, SOURCE, "grasp_s", lo=0.0, hi=5.0)
        for name in ("onset_cycles", "fade_cycles"):
            check_float(getattr(self, name), SOURCE, name, lo=0.0, hi=10.0, lo_open=True)
        check_float(self.settle_fraction, SOURCE, "settle_fraction", lo=0.0, hi=1.0,
                    lo_open=True)
        if self.settle_fraction >= 1.0:
            raise ConfigError(SOURCE, "settle_fraction", "must be < 1")
        check_float(self.settle_floor_m, SOURCE, "settle_floor_m", lo=0.0, hi=0.05)
        check_float(self.release_grip, SOURCE, "release_grip", lo=0.0, hi=1.0)
        if self.release_grip >= 1.0:
            raise ConfigError(SOURCE, "release_grip", "must be < 1")
        check_float(self.withdraw_speed_mps, SOURCE, "withdraw_speed_mps", lo=0.0, hi=5.0,
                    lo_open=True)
        check_float(self.withdraw_m, SOURCE, "withdraw_m", lo=0.0, hi=0.5, lo_open=True)
        check_float(self.retreat_s, SOURCE, "retreat_s", lo=0.0, hi=10.0, lo_open=True)
        check_float(self.lost_hold_s, SOURCE, "lost_hold_s", lo=0.0, hi=30.0)
        check_float(self.lost_retreat_s, SOURCE, "lost_retreat_s", lo=0.0, hi=30.0,
                    lo_open=True)
        if self.speed_fraction is not None:
            check_float(self.speed_fraction, SOURCE, "speed_fraction", lo=0.0, hi=1.0,
                        lo_open=True)


def pull(partner_dominance: float, person_dominance: float) -> float:
    """How strongly the partner imposes its own shake and contact, in [0, 1].

    Its dominance over the person's, ``max(0, d_partner - d_person) / (1 - d_person)`` (0 when
    the person is fully dominant). A partner as dominant as the person, or less, follows the
    person's lead (the person invited); a fully dominant one ignores the person's shake and
    keeps its own plan.

    Args:
        partner_dominance: the partner's dominance, in [0, 1].
        person_dominance: the person's dominance, in [0, 1].

    Returns:
        The pull, in [0, 1].
    """
    if person_dominance >= 1.0:
        return 0.0
    return max(0.0, partner_dominance - person_dominance) / (1.0 - person_dominance)


def openness(character: Character) -> float:
    """A character's ``openness`` trait in [0, 1] (default 1: it accepts every invitation).

    Raises:
        ConfigError: a trait that is not a number in [0, 1].
    """
    v = character.traits.get("openness", 1.0)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"character {character.name}", "openness",
                          f"must be a number in [0, 1], got {v!r}")
    return check_float(float(v), f"character {character.name}", "openness", lo=0.0, hi=1.0)


def no_load_speeds(arm: ArmModel) -> FloatArray:
    """Each joint servo's no-load speed [rad/s], shape (n,).

    From the twin's servo data (``sim/actuators.toml``: ROBOTIS e-Manual figures).
    """
    from hs_robot.sim.actuators import TwinConfig

    twin = TwinConfig.default()
    return np.array([twin.servo_for(j).no_load_speed for j in arm.joint_names])


def gripper_speed_fraction(arm: ArmModel, speed_fraction: float | None) -> float:
    """The fraction of the gripper's speed limit the partner's jaw ramps at.

    Args:
        arm: the partner's arm.
        speed_fraction: its speed cap near a person, a fraction of the servo's no-load speed
            (None: none).

    Returns:
        The schedule's usual :data:`~hs_robot.handshake.grip.SPEED_FRACTION` of the arm's
        gripper speed limit, or less so that the jaw moves at most ``speed_fraction`` of the
        gripper servo's no-load speed.
    """
    if speed_fraction is None:
        return SPEED_FRACTION
    from hs_robot.sim.actuators import TwinConfig

    g = arm.description.gripper
    no_load = TwinConfig.default().servo_for(g.name).no_load_speed
    return min(SPEED_FRACTION, speed_fraction * no_load / g.max_speed)


class PartnerStep(NamedTuple):
    """The partner's frame.

    Attributes:
        target: its hand target.
        grip: its commanded grip closure, 0 (open) .. 1 (closed).
        grip_command: its gripper's command (angle and force target).
        mode: what it is doing: ``neutral``, ``refused``, ``waiting`` (its reaction's dead
            time), ``approach``, ``grasp`` (the grippers close), ``shake``, ``settled``,
            ``paused`` (the operator's input is stale), ``hold`` (the operator is lost),
            ``release``, ``retreat``, ``done``.
        signals: per-frame figures for the recording (see :meth:`ResponsivePartner.signals`).
    """

    target: HandTarget
    grip: float
    grip_command: GripCommand
    mode: str
    signals: Mapping[str, float]


class ResponsivePartner:
    """The partner's side of a handshake with a person (see the module docstring).

    Args:
        character: the partner.
        person: the person's character (the operator's arm).
        plan: the handshake planned between them (its contact and shake).
        arbiter: the shared arbiter (both characters joined).
        dt: the frame period [s].
        config: how it reads, reacts, shakes and ends.
    """

    def __init__(self, character: Character, person: Character, plan: HandshakePlan,
                 arbiter: Arbiter, dt: float, config: PartnerConfig | None = None) -> None:
        self.config = cfg = config or PartnerConfig()
        self.character = character
        self.name = character.name
        self.person = person.name
        self.arbiter = arbiter
        self.dt = dt
        self.plan = plan
        arm = character.arm
        self.scale = arm.scale
        self.pull = pull(character.dominance, person.dominance)
        self.openness = openness(character)
        self.fsm = PhaseMachine(Phase.N2)
        home = arm.chain(arm.home)
        self.neutral = np.array(home.hand, dtype=np.float64)
        n, f = arm.hand_rotation_axes(home.rotation)
        self.neutral_orientation = (np.array(n), np.array(f))
        self.planned_contact = np.array(plan.contact, dtype=np.float64)
        if cfg.preferred_amplitude_m is None:
            own_amp = min(float(np.linalg.norm(plan.shake)) / 2.0, cfg.max_shake_speed_mps
                          * self.scale / (_TWO_PI * cfg.preferred_hz))
        else:
            own_amp = cfg.preferred_amplitude_m * self.scale
        self.own_amplitude = own_amp
        self.oscillator = AdaptiveOscillator(cfg.oscillator)
        self.coupling = DominanceCoupling(self.pull, cfg.preferred_hz, own_amp, cfg.coupling)
        self.lag = LagEstimator(dt, LagConfig(**{**vars(cfg.lag), "initial_s": dt}))
        self.gripper = GripSchedule(arm, speed_fraction=gripper_speed_fraction(
            arm, cfg.speed_fraction))
        self.reaction = Reaction(self.neutral, cfg.reaction)  # filters the grip anchor
        self.watch = ApproachReader(arm.shoulder, cfg.approach, self.scale)
        self.pose: PoseView | None = None
        self.mode = "neutral"
        self.finished = False
        self.outcome = "pending"
        self.grip = 0.0
        self.contact: FloatArray = self.neutral.copy()
        self.contact_at_touch: FloatArray | None = None
        self.t_accept: float | None = None
        self.t_grasp: float | None = None
        self.t_contact: float | None = None
        self.t_release: float | None = None
        self.t_lost: float | None = None
        self.release_cause: str | None = None
        self.peak_amplitude = 0.0
        self.settled = False
        self._fade = 1.0
        self._pause = 1.0
        self._grip_closed_seen = False
        self._frozen_anchor: FloatArray | None = None
        self._anim: PartialAnimation | None = None
        self._t_anim = 0.0
        self._release_until = 0.0
        self._retreat_time = cfg.retreat_s
        self._last_target: FloatArray | None = None
        self._orient_start = self.neutral_orientation
        self._shake_phase = 0.0
        self._shake_amp = 0.0
        self._horizon = dt
        self._person_lag = 0.0
        self._status = LIVE
        self._person_grip: float | None = None
        self._person_contact: FloatArray | None = None
        self._person_z: float | None = None
        #: The person's hand height over the last ASSIST_WINDOW_S, to start the oscillator on.
        self._person_z_history: deque[float] = deque(
            maxlen=max(8, round(ASSIST_WINDOW_S / dt) + 1))
        self._distance = 0.0  # the person's hand from the partner's shoulder, horizontally [m]
        #: (t, distance) over the last WITHDRAW_WINDOW_S, to tell a withdrawal from a jiggle.
        self._distances: deque[tuple[float, float]] = deque()
        self._signals: dict[str, float] = {}
        self.arbiter.join(self.name)

    @property
    def phase(self) -> Phase:
        """Its current phase (N2, A2, S2 or R2)."""
        return self.fsm.state

    # --- pass 1: sense and publish ------------------------------------------------------------
    def sense(self, t: float, pose: PoseView) -> None:
        """Pass 1: publish the measured pose and read the person.

        Once accepted: read the person's hand, status, grip and latency; learn their shake
        (from contact on); measure the loop latency; arrive at the grip gate when the hand is
        at the contact.

        Args:
            t: the frame's time [s].
            pose: the partner's measured pose.
        """
        self.pose = pose
        hand = pose.hand
        self.arbiter.publish(self.name, {"pose": pose, "character": self.character,
                                         "contact": self.contact.copy()})
        data = self.arbiter.partner_data(self.name)
        if data is None:
            return
        self._status = str(data.get("status", LIVE))
        self._person_lag = float(data.get("input_latency_s", 0.0) or 0.0)
        grip = data.get("grip")
        self._person_grip = None if grip is None else float(grip)
        other: PoseView = data["pose"]
        self._person_contact = self._contact_of(other, data["character"])
        self._person_z = float(other.hand[2])
        if self._status == LIVE:
            self._person_z_history.append(self._person_z)
        live = self._status == LIVE
        if live:
            self.watch.update(t, self._person_contact)
            d = self.character.arm.shoulder - self._person_contact
            self._distance = math.hypot(float(d[0]), float(d[1]))
            window = self._distances
            window.append((t, self._distance))
            while window[0][0] < t - WITHDRAW_WINDOW_S - 1e-9:
                window.popleft()
        if self.t_grasp is not None and self.oscillator.started:
            # Learned from contact on: the approach's slow rise is not a shake.
            if live:
                self.oscillator.update(float(other.hand[2]), self.dt)
            else:
                self.oscillator.free_run(self.dt)
        if self.fsm.state is Phase.A2 and self.reaction.t_onset is not None \
                and t >= self.reaction.t_onset:
            tgt = grip_target(self.character.arm, self.contact)
            if float(np.linalg.norm(hand - tgt.position)) <= self.config.arrive_m * self.scale:
                self.arbiter.arrive(self.name, GATE_GRIP)

    def _contact_of(self, pose: PoseView, person: Character) -> FloatArray:
        """The person's palm surface, from their measured pose.

        Half a palm thickness from their grip anchor toward the partner (horizontally), as the
        model places palms that face each other.
        """
        anchor = pose.hand
        to_me = self.character.arm.shoulder - anchor
        to_me[2] = 0.0
        norm = float(np.linalg.norm(to_me))
        u = to_me / norm if norm > 1e-9 else np.zeros(3)
        out: FloatArray = anchor + 0.5 * person.arm.palm_thickness * u
        return out

    # --- pass 2: transitions ------------------------------------------------------------------
    def decide(self, t: float) -> None:
        """Take this frame's transition (after every character has sensed)."""
        cfg = self.config
        ph = self.fsm.state
        arb = self.arbiter
        if ph is Phase.N2 and not self.finished and self.outcome == "pending":
            inv = arb.pending_for(self.name)
            if inv is not None:
                accept = self.openness >= cfg.accept_openness
                arb.answer(self.name, accept, t)
                if accept:
                    self.t_accept = t
                    self.reaction.start(t)
                    self.gripper.open(t)  # the hand opens as it starts to reach
                    self._orient_start = self._current_orientation()
                    self.fsm.go(Phase.A2, t)
                    self.mode = "waiting"
                else:
                    self.outcome = "refused"
                    self.mode = "refused"
        elif ph in (Phase.A2, Phase.S2):
            if self._status == LOST and self.t_lost is None:
                self._lose(t)
            if self.t_lost is not None:
                if t - self.t_lost >= cfg.lost_hold_s:
                    self._retreat(t, cfg.lost_retreat_s, "operator_lost",
                                  release=self.t_grasp is not None)
            elif ph is Phase.A2:
                if self.t_grasp is None and arb.gate_open(self.name, GATE_GRIP):
                    self._grasp(t)
                if self.t_grasp is not None:
                    if t >= self.t_grasp + cfg.grasp_s - 1e-9:
                        self._touch(t)
                elif self.t_accept is not None and t - self.t_accept >= cfg.contact_timeout_s:
                    self.outcome = "no_contact"
                    self._retreat(t, cfg.retreat_s, "no_contact", release=False)
            else:
                cause = self._release_cause()
                if cause is not None:
                    if self.outcome == "pending":
                        self.outcome = "shook"
                    self._retreat(t, cfg.retreat_s, cause, release=True)
        elif ph is Phase.R2 and self._anim is not None and t >= self._release_until \
                and self._anim.finished(t - self._t_anim):
            self.fsm.go(Phase.N2, t)
            self.finished = True
            self.mode = "done"
            if self.gripper.state != REST:
                self.gripper.rest(t)
            arb.end(self.name, t)

    def _lose(self, t: float) -> None:
        """The operator is lost: hold where the hand is; retreat later (slowly)."""
        self.t_lost = t
        self._frozen_anchor = self.reaction.x.copy()
        if self.outcome == "pending":
            self.outcome = "operator_lost"
        self.mode = "hold"

    def _grasp(self, t: float) -> None:
        """Both hands have arrived: close on the person's hand and start learning its shake."""
        self.t_grasp = t
        self.gripper.close(t, self.character.grip_n)
        if self._person_z_history:  # a shake may be under way: start from what it was doing
            self.oscillator.start(list(self._person_z_history), self.dt)

    def _touch(self, t: float) -> None:
        """The grasp is over: shake, from what the oscillator has learned."""
        self.fsm.go(Phase.S2, t)
        self.t_contact = t
        self.contact_at_touch = self.contact.copy()
        self.mode = "shake"
        st = self.oscillator.state
        horizon = self._prediction_horizon()
        self.coupling.reset(st.phase_at(horizon), st.mean_hz)
        self.peak_amplitude = st.amplitude

    def _release_cause(self) -> str | None:
        """Why the partner should let go now (None: keep holding)."""
        cfg = self.config
        g = self._person_grip
        if g is not None:
            if g >= 0.7:
                self._grip_closed_seen = True
            elif self._grip_closed_seen and g <= cfg.release_grip:
                return "grip_opened"
        if self._status != LIVE or self._person_contact is None:
            return None
        # Moving away from the partner, and already further than it was (a jiggle is neither).
        away = -self.watch.speed_mps
        back = self._distance - min(d for _, d in self._distances)
        if away >= cfg.withdraw_speed_mps * self.scale and back >= cfg.withdraw_m * self.scale:
            return "withdrawal"
        return None

    def _retreat(self, t: float, duration: float, cause: str, *, release: bool) -> None:
        assert self.pose is not None
        self.fsm.go(Phase.R2, t)
        self.t_release = t
        self.release_cause = cause
        hold = self.config.release_s if release and cause != "withdrawal" else 0.0
        self._release_until = t + hold
        start = self._last_target if self._last_target is not None else self.pose.hand
        self._anim = PartialAnimation(line(start, self.neutral, duration),
                                      self._current_orientation(), self.neutral_orientation,
                                      label="retreat")
        self._t_anim = t + hold
        self._retreat_time = duration
        self.mode = "release" if hold > 0 else "retreat"
        if release:
            self.gripper.release(t)

    def _current_orientation(self) -> tuple[FloatArray, FloatArray]:
        if self.pose is None:
            return self.neutral_orientation
        return self.pose.orientation

    # --- pass 3: the target -------------------------------------------------------------------
    def target(self, t: float) -> PartnerStep:
        """The hand target and grip for this frame."""
        ph = self.fsm.state
        dt = self.dt
        sig = self._signals = {}
        if ph is Phase.N2:
            tgt = HandTarget(self.neutral, *self.neutral_orientation)
            self._shake_amp = 0.0
        elif ph is Phase.R2:
            tgt = self._retreat_target(t)
        else:
            self.contact = self._plan_contact()
            anchor = grip_target(self.character.arm, self.contact)
            assert anchor.normal is not None and anchor.finger is not None
            reference = anchor.position if self._frozen_anchor is None \
                else self._frozen_anchor
            base = self.reaction.update(t, reference, dt)
            offset = self._shake(t) if ph is Phase.S2 else 0.0
            pos = base + offset * _Z
            if ph is Phase.A2:
                onset = self.reaction.t_onset
                if onset is None or t <= onset:
                    self.mode = "waiting"
                else:
                    self.mode = "approach" if self.t_grasp is None else "grasp"
                if self.t_lost is not None:
                    self.mode = "hold"
                s = self._orientation_progress(t)
                f = _blend(self._orient_start[1], anchor.finger, s)
                n = _blend(self._orient_start[0], anchor.normal, s)
                n = n - float(n @ f) * f  # orthogonal to the finger, as an animation's
                tgt = HandTarget(pos, n / max(float(np.linalg.norm(n)), 1e-9), f)
            else:
                tgt = HandTarget(pos, anchor.normal)  # shaking: the wrist pitches freely
        grip_cmd = self._grip_command(t)
        self.grip = self.gripper.range.closure(grip_cmd.position_rad)
        self._last_target = np.array(tgt.position, dtype=np.float64)
        if self.pose is not None:  # this frame's target against this frame's measured hand
            x, y, z = self._last_target.tolist()
            hx, hy, hz = self.pose.hand.tolist()
            self.lag.add((x, y, z), (hx, hy, hz))
        st = self.oscillator.state
        sig.update({
            "phase_rad": st.phase if self.oscillator.started else math.nan,
            "person_hz": st.frequency_hz if self.oscillator.started else math.nan,
            "person_amplitude_m": st.amplitude if self.oscillator.started else math.nan,
            "shake_phase_rad": self._shake_phase if ph is Phase.S2 else math.nan,
            "shake_hz": self.coupling.frequency_hz if ph is Phase.S2 else math.nan,
            "shake_amplitude_m": self._shake_amp,
            "horizon_s": self._horizon,
            "loop_latency_s": self.lag.lag_s,
            "input_latency_s": self._person_lag,
            "grip": self.grip,
        })
        for i, v in enumerate(self.contact.tolist()):
            sig[f"contact_{'xyz'[i]}_m"] = v
        return PartnerStep(tgt, self.grip, grip_cmd, self.mode, sig)

    def _plan_contact(self) -> FloatArray:
        """The dominance-weighted contact, inside the partner's reach (with room to shake)."""
        if self._person_contact is None:
            return self.contact
        st = self.oscillator.state
        person = self._person_contact.copy()
        if self.oscillator.started and st.amplitude > self.config.oscillator.amplitude_floor_m:
            person[2] = st.offset  # the centre of the person's shake, not its instant
        c: FloatArray = (1.0 - self.pull) * person + self.pull * self.planned_contact
        return self._inside_reach(c)

    def _inside_reach(self, c: FloatArray) -> FloatArray:
        arm = self.character.arm
        room = self.own_amplitude + max(self._shake_amp, 0.0)
        limit = 0.97 * arm.reach - room - 0.5 * arm.palm_thickness
        shoulder = arm.shoulder
        d = c - shoulder
        dist = float(np.linalg.norm(d))
        if dist <= limit or dist < 1e-9:
            return c
        out: FloatArray = shoulder + d * (max(limit, 0.0) / dist)
        return out

    def _prediction_horizon(self) -> float:
        tau = self.lag.lag_s
        if self.config.sync_to == "person":
            tau += self._person_lag
        self._horizon = tau
        return tau

    def _shake(self, t: float) -> float:
        """The vertical offset of the partner's shake at ``t`` [m]."""
        cfg = self.config
        dt = self.dt
        st = self.oscillator.state
        horizon = self._prediction_horizon()
        self.peak_amplitude = max(self.peak_amplitude, st.amplitude)
        own_gain = min(1.0, st.amplitude / max(0.5 * self.peak_amplitude, 1e-9))
        # Its own amplitude is a speed: at a faster shake it shakes smaller.
        fast = cfg.max_shake_speed_mps * self.scale / (
            _TWO_PI * max(self.coupling.frequency_hz, cfg.oscillator.min_hz))
        own_gain *= min(1.0, fast / max(self.own_amplitude, 1e-9))
        shake = self.coupling.update(dt, st.phase_at(horizon), st.mean_hz, st.amplitude,
                                     own_gain)
        f = max(shake.frequency_hz, cfg.oscillator.min_hz)
        # Settling: the person's shake has decayed; paused: their input is stale or lost.
        decayed = st.amplitude < max(cfg.settle_fraction * self.peak_amplitude,
                                     cfg.settle_floor_m * self.scale)
        if decayed and not self.settled and self.peak_amplitude > cfg.settle_floor_m:
            self.settled = True
        elif self.settled and st.amplitude > 0.5 * self.peak_amplitude:
            self.settled = False
        fade_rate = dt * f / cfg.fade_cycles
        target_fade = 0.0 if self.settled else 1.0
        self._fade += max(-fade_rate, min(fade_rate, target_fade - self._fade))
        target_pause = 1.0 if self._status == LIVE and self.t_lost is None else 0.0
        self._pause += max(-fade_rate, min(fade_rate, target_pause - self._pause))
        assert self.t_contact is not None
        onset = min_jerk((t - self.t_contact) * f / cfg.onset_cycles)
        self._shake_phase = shake.phase
        self._shake_amp = shake.amplitude * onset * self._fade * self._pause
        if self.t_lost is not None:
            self.mode = "hold"
        elif self._status != LIVE:
            self.mode = "paused"
        elif self.settled:
            self.mode = "settled"
        else:
            self.mode = "shake"
        return self._shake_amp * math.cos(shake.phase)

    def _retreat_target(self, t: float) -> HandTarget:
        assert self._anim is not None
        if t < self._release_until:
            self.mode = "release"
            tgt = self._anim.target(0.0)
        else:
            self.mode = "retreat" if not self._anim.finished(t - self._t_anim) else "done"
            tgt = self._anim.target(t - self._t_anim)
        return tgt

    def _orientation_progress(self, t: float) -> float:
        onset = self.reaction.t_onset
        if onset is None or t <= onset:
            return 0.0
        wn = self.config.reaction.natural_rad_s
        a = wn * (t - onset)
        return 1.0 - (1.0 + a) * math.exp(-a)

    def _grip_command(self, t: float) -> GripCommand:
        """The gripper's command now; half-way back to neutral the hands are apart: rest."""
        g = self.gripper
        if (self.fsm.state is Phase.R2 and self._anim is not None
                and g.state in (OPENING, RELEASING)
                and t - self._t_anim >= 0.5 * self._anim.duration):
            g.rest(t)
        return g.command(t)

    # --- report -------------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """What the partner did, for the run's report (SI)."""
        return {
            "outcome": self.outcome,
            "openness": self.openness,
            "dominance": self.character.dominance,
            "pull": self.pull,
            "sync_to": self.config.sync_to,
            "preferred_hz": self.config.preferred_hz,
            "preferred_amplitude_m": self.own_amplitude,
            "planned_contact_m": self.planned_contact.tolist(),
            "contact_at_touch_m": None if self.contact_at_touch is None
            else self.contact_at_touch.tolist(),
            "t_accept_s": self.t_accept,
            "t_onset_s": self.reaction.t_onset,
            "t_grasp_s": self.t_grasp,
            "t_contact_s": self.t_contact,
            "t_release_s": self.t_release,
            "t_lost_s": self.t_lost,
            "release_cause": self.release_cause,
            "loop_latency_s": self.lag.lag_s,
            "loop_latency_figures": self.lag.figures,
        }


def _blend(a: FloatArray, b: FloatArray, s: float) -> FloatArray:
    v = (1.0 - s) * np.asarray(a, dtype=np.float64) + s * np.asarray(b, dtype=np.float64)
    n = float(np.linalg.norm(v))
    out: FloatArray = v / n if n > 1e-9 else np.asarray(b, dtype=np.float64)
    return out


__all__ = [
    "GATE_GRIP",
    "KIND",
    "LIVE",
    "LOST",
    "STALE",
    "SYNC_TARGETS",
    "PartnerConfig",
    "PartnerStep",
    "ResponsivePartner",
    "gripper_speed_fraction",
    "no_load_speeds",
    "openness",
    "pull",
]
