"""The arbiter: asynchronous start and pose sharing between interacting characters (Fig. 5).

It knows nothing of handshakes or controllers. A character *invites* another to an interaction
of some kind; the other *accepts* or *refuses*. Once accepted, each side can read the other's
published data (its current measured pose). The arbiter also holds data both sides share (e.g. a
motion path both hands follow) and *gates*: a gate opens once every member has arrived at it, so
both sides can change state on the same frame.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


class InvitationState(enum.Enum):
    """Where an invitation stands: pending, accepted or refused."""
    PENDING = "pending"
    ACCEPTED = "accepted"
    REFUSED = "refused"


@dataclass
class Invitation:
    """One invitation from ``initiator`` to ``invitee`` for an interaction ``kind``."""

    kind: str
    initiator: str
    invitee: str
    t_sent: float
    state: InvitationState = InvitationState.PENDING
    t_answered: float | None = None

    @property
    def members(self) -> tuple[str, str]:
        """(initiator, invitee)."""
        return (self.initiator, self.invitee)


@dataclass
class _Session:
    invitation: Invitation
    shared: dict[str, Any] = field(default_factory=dict)
    arrived: dict[str, set[str]] = field(default_factory=dict)


class Arbiter:
    """Interaction- and controller-agnostic broker between characters."""

    def __init__(self) -> None:
        self._members: set[str] = set()
        self._published: dict[str, Mapping[str, Any]] = {}
        self._pending: dict[str, Invitation] = {}  # by invitee
        self._sessions: dict[str, _Session] = {}  # by member name
        self.log: list[tuple[float, str]] = []

    def join(self, name: str) -> None:
        """Register a character."""
        if name in self._members:
            raise ValueError(f"arbiter: {name!r} already joined")
        self._members.add(name)

    def _require(self, name: str) -> None:
        if name not in self._members:
            raise KeyError(f"arbiter: {name!r} has not joined")

    # --- asynchronous start ------------------------------------------------------------------
    def invite(self, initiator: str, invitee: str, kind: str, t: float) -> Invitation:
        """Send an invitation; the invitee sees it with :meth:`pending_for`."""
        self._require(initiator)
        self._require(invitee)
        if initiator == invitee:
            raise ValueError("arbiter: a character cannot invite itself")
        if invitee in self._pending or invitee in self._sessions or initiator in self._sessions:
            raise ValueError(f"arbiter: {initiator} or {invitee} is already engaged")
        inv = Invitation(kind, initiator, invitee, t)
        self._pending[invitee] = inv
        self.log.append((t, f"{initiator} invites {invitee} to {kind}"))
        return inv

    def pending_for(self, invitee: str) -> Invitation | None:
        """The invitation waiting for ``invitee``'s answer, if any."""
        return self._pending.get(invitee)

    def answer(self, invitee: str, accept: bool, t: float) -> Invitation:
        """The invitee accepts or refuses its pending invitation."""
        inv = self._pending.pop(invitee, None)
        if inv is None:
            raise ValueError(f"arbiter: no pending invitation for {invitee}")
        inv.state = InvitationState.ACCEPTED if accept else InvitationState.REFUSED
        inv.t_answered = t
        self.log.append((t, f"{invitee} {'accepts' if accept else 'refuses'} {inv.kind}"))
        if accept:
            session = _Session(inv)
            for m in inv.members:
                self._sessions[m] = session
        return inv

    def invitation_of(self, name: str) -> Invitation | None:
        """The invitation ``name`` is part of (pending or in a session)."""
        if name in self._sessions:
            return self._sessions[name].invitation
        for inv in self._pending.values():
            if name in inv.members:
                return inv
        return None

    def end(self, name: str, t: float) -> None:
        """Close the session ``name`` is in (both members leave)."""
        session = self._sessions.get(name)
        if session is None:
            return
        for m in session.invitation.members:
            self._sessions.pop(m, None)
        self.log.append((t, f"{session.invitation.kind} ends"))

    # --- pose sharing --------------------------------------------------------------------------
    def publish(self, name: str, data: Mapping[str, Any]) -> None:
        """Publish ``name``'s current data (its measured pose); replaces the previous one."""
        self._require(name)
        self._published[name] = data

    def partner(self, name: str) -> str | None:
        """The other member of ``name``'s session (None outside one)."""
        session = self._sessions.get(name)
        if session is None:
            return None
        a, b = session.invitation.members
        return b if a == name else a

    def partner_data(self, name: str) -> Mapping[str, Any] | None:
        """The partner's published data; only once the invitation was accepted."""
        p = self.partner(name)
        return None if p is None else self._published.get(p)

    # --- shared data and gates -----------------------------------------------------------------
    def share(self, name: str, key: str, value: Any) -> None:
        """Store ``value`` under ``key`` for the session ``name`` is in."""
        self._session(name).shared[key] = value

    def shared(self, name: str, key: str) -> Any | None:
        """The value stored under ``key`` in ``name``'s session (None if none)."""
        session = self._sessions.get(name)
        return None if session is None else session.shared.get(key)

    def arrive(self, name: str, gate: str) -> None:
        """Mark ``name`` as arrived at ``gate``."""
        self._session(name).arrived.setdefault(gate, set()).add(name)

    def gate_open(self, name: str, gate: str) -> bool:
        """True once every member of ``name``'s session has arrived at ``gate``."""
        session = self._sessions.get(name)
        if session is None:
            return False
        return session.arrived.get(gate, set()) >= set(session.invitation.members)

    def _session(self, name: str) -> _Session:
        session = self._sessions.get(name)
        if session is None:
            raise ValueError(f"arbiter: {name} is not in an accepted interaction")
        return session
