"""Real-time scheduling for a loop that talks to servos: SCHED_FIFO, asked for, never assumed.

A bus cycle is a chain of wake-ups: the host sleeps until a reply arrives, wakes, computes, writes.
Under the normal policy (``SCHED_OTHER``) a wake-up can wait behind whatever else runs on the
core; under ``SCHED_FIFO`` it preempts it. Robot control stacks run their loop threads with a
fixed real-time priority for this reason (ros2_control's controller manager asks for SCHED_FIFO
priority 50 and falls back with a warning). It is there so that other work cannot delay the
loop's wake-ups, not for speed: on the 2-core development VM ``hs-robot bench bus
--rt-priority 20`` measured no better than ``--rt-priority 0`` (idle the same within the
run-to-run spread, with a busy loop on one core a little worse; ``docs/benchmarks.md``).

:func:`fifo` gives the calling thread ``SCHED_FIFO`` at a priority for the duration of a block;
threads and processes it starts meanwhile inherit the policy (the bus threads; the emulator
processes a benchmark starts). Linux keeps 5 % of every second for normal tasks whatever the
real-time ones do (``/proc/sys/kernel/sched_rt_runtime_us``), so a real-time loop cannot lock a
machine up. Where the policy is refused (no ``CAP_SYS_NICE`` and no ``rtprio`` limit, or not
Linux) the block runs under the normal policy and :attr:`Scheduling.note` says why and how to
grant it; nothing fails.

Stdlib only.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from hs_robot.errors import ConfigError

log = logging.getLogger(__name__)

#: The highest SCHED_FIFO priority Linux accepts (``sched_get_priority_max``).
MAX_PRIORITY = 99
#: The priority the help texts suggest for a bus loop: below the kernel's threaded interrupt
#: handlers (50 under PREEMPT_RT), so the USB adapter's interrupts still come first.
DEFAULT_PRIORITY = 20
#: How to grant the policy to a user, for the note of a refusal.
GRANT_HINT = ("run as root, give the interpreter CAP_SYS_NICE (sudo setcap cap_sys_nice+ep "
              "$(readlink -f $(which python3))), or allow it an rtprio in "
              "/etc/security/limits.conf (@realtime - rtprio 99)")


@dataclass(frozen=True)
class Scheduling:
    """How the calling thread is scheduled.

    Attributes:
        policy: ``"SCHED_FIFO"``, ``"SCHED_OTHER"``, ... (``"unknown"`` where unreadable).
        priority: its real-time priority (0 under the normal policy).
        requested: the SCHED_FIFO priority asked for (0: none asked).
        note: why the request was not granted ("" when it was, or none was made).
    """

    policy: str
    priority: int
    requested: int = 0
    note: str = ""

    @property
    def granted(self) -> bool:
        """A request was made and the thread runs under SCHED_FIFO."""
        return self.requested > 0 and self.policy == "SCHED_FIFO"

    def as_report(self) -> dict[str, Any]:
        """The report's ``scheduling`` entry."""
        return {"policy": self.policy, "priority": self.priority,
                "requested_priority": self.requested, "granted": self.granted,
                "note": self.note}

    def describe(self) -> str:
        """One line for a summary: ``SCHED_FIFO priority 20`` or why not."""
        if self.granted:
            return f"SCHED_FIFO priority {self.priority}"
        if self.requested:
            return f"{self.policy} (SCHED_FIFO {self.requested} refused: {self.note})"
        return self.policy


def check_priority(value: object, source: str, field: str) -> int:
    """A SCHED_FIFO priority: an integer in [0, MAX_PRIORITY], 0 meaning none.

    Raises:
        ConfigError: anything else, naming ``source`` and ``field``.
    """
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_PRIORITY:
        raise ConfigError(source, field, f"must be an integer in [0, {MAX_PRIORITY}] (0: normal "
                          f"scheduling), got {value!r}")
    return value


def _policy_name(policy: int) -> str:
    for name in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE"):
        if getattr(os, name, None) == policy:
            return name
    return f"policy {policy}"


def current(requested: int = 0, note: str = "") -> Scheduling:
    """The calling thread's scheduling (``requested`` and ``note`` are carried along)."""
    if not hasattr(os, "sched_getscheduler"):
        return Scheduling("unknown", 0, requested, note)
    try:
        policy = os.sched_getscheduler(0)
        priority = os.sched_getparam(0).sched_priority
    except OSError:
        return Scheduling("unknown", 0, requested, note)
    return Scheduling(_policy_name(policy), priority, requested, note)


class Grant:
    """SCHED_FIFO at ``priority`` for the calling thread until :meth:`release` (0: unchanged).

    For a policy held across calls (a backend's connect to its disconnect); :func:`fifo` is the
    block form. On a refusal the thread keeps its policy and :attr:`scheduling` says why.

    Raises:
        ConfigError: ``priority`` outside [0, MAX_PRIORITY] (before anything changes).
    """

    def __init__(self, priority: int) -> None:
        check_priority(priority, "realtime", "priority")
        self._thread = threading.get_ident()
        self._before: tuple[int, Any] | None = None
        if priority == 0:
            self.scheduling = current()
            return
        if not sys.platform.startswith("linux") or not hasattr(os, "sched_setscheduler"):
            self.scheduling = current(priority, "SCHED_FIFO needs Linux")
            return
        before = (os.sched_getscheduler(0), os.sched_getparam(0))
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as exc:
            self.scheduling = current(priority, f"{exc.strerror or exc}; {GRANT_HINT}")
            return
        self._before = before
        self.scheduling = current(priority)

    def release(self) -> None:
        """Give the thread its policy back (idempotent; only the thread that asked can)."""
        if self._before is None:
            return
        if threading.get_ident() != self._thread:
            log.warning("realtime: released from another thread; the policy of the thread "
                        "that asked is left as it is (it can still release it)")
            return
        before, self._before = self._before, None
        try:
            os.sched_setscheduler(0, before[0], before[1])
        except OSError as exc:  # lowering one's own priority is allowed; say so if not
            log.warning("realtime: could not restore the scheduling policy: %s", exc)


@contextmanager
def fifo(priority: int) -> Iterator[Scheduling]:
    """Run the block with the calling thread under SCHED_FIFO at ``priority`` (0: unchanged).

    Yields:
        The scheduling the block runs under; on a refusal the normal one, with the reason.

    Raises:
        ConfigError: ``priority`` outside [0, MAX_PRIORITY] (before anything changes).
    """
    grant = Grant(priority)
    try:
        yield grant.scheduling
    finally:
        grant.release()


__all__ = ["DEFAULT_PRIORITY", "GRANT_HINT", "MAX_PRIORITY", "Grant", "Scheduling",
           "check_priority", "current", "fifo"]
