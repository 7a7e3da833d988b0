"""SCHED_FIFO asked for, granted or refused with a reason, and always given back."""

from __future__ import annotations

import os
import sys
import threading

import pytest

from hs_robot.errors import ConfigError
from hs_robot.realtime import GRANT_HINT, MAX_PRIORITY, Grant, check_priority, current, fifo

LINUX = sys.platform.startswith("linux")


@pytest.mark.parametrize("bad", [-1, MAX_PRIORITY + 1, 2.0, True, "20", None])
def test_priority_outside_its_range_is_refused_naming_the_field(bad: object) -> None:
    """A priority that is not an integer in [0, 99] is a ConfigError naming source and field."""
    with pytest.raises(ConfigError, match=r"opts: rt_priority: must be an integer in \[0, 99\]"):
        check_priority(bad, "opts", "rt_priority")
    assert check_priority(0, "opts", "rt_priority") == 0
    assert check_priority(MAX_PRIORITY, "opts", "rt_priority") == MAX_PRIORITY


def test_priority_zero_changes_nothing() -> None:
    """fifo(0) runs the block under the thread's own policy and asks for nothing."""
    before = current()
    with fifo(0) as s:
        assert s == before and s.requested == 0 and not s.granted and s.note == ""
    assert current() == before


@pytest.mark.skipif(not LINUX, reason="SCHED_FIFO is Linux's")
def test_fifo_is_granted_or_refused_with_the_way_to_grant_it_and_given_back() -> None:
    """Inside fifo(N) the thread is under SCHED_FIFO at N where the system allows it, else under
    its own policy with a note saying why and how to grant it; after the block it has its
    policy back either way."""
    before = current()
    with fifo(7) as s:
        assert s.requested == 7
        if s.granted:
            assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == (
                os.SCHED_FIFO, 7)
            assert s.describe() == "SCHED_FIFO priority 7" and s.note == ""
        else:
            assert s.policy == before.policy and GRANT_HINT in s.note
            assert "refused" in s.describe()
    assert current() == before


@pytest.mark.skipif(not LINUX, reason="SCHED_FIFO is Linux's")
def test_a_grant_is_released_once_and_only_by_its_thread() -> None:
    """A release from another thread leaves the asking thread's policy as it is (it cannot be
    given back from there) and the asking thread can still release it; release is idempotent."""
    before = current()
    grant = Grant(5)
    during = current()
    other = threading.Thread(target=grant.release)
    other.start()
    other.join()
    assert current() == during  # still what the grant gave (or the refusal left)
    grant.release()
    assert current() == before
    grant.release()
    assert current() == before


def test_report_entry_says_what_was_asked_and_got() -> None:
    """The report entry carries policy, priority, the request, whether it was granted and why
    not."""
    with fifo(3) as s:
        entry = s.as_report()
    assert entry == {"policy": s.policy, "priority": s.priority, "requested_priority": 3,
                     "granted": s.granted, "note": s.note}
