"""Group reads framed by our protocol module: the instruction bytes against the SDK's, and the
reply collector against whole, split, stuffed, corrupt, short and stale replies."""

from __future__ import annotations

import os
import time

import dynamixel_sdk
import pytest

from hs_robot.dynamixel.protocol import (
    BROADCAST_ID,
    ErrorCode,
    build_fast_status,
    build_status,
)
from hs_robot.dynamixel.reading import ReadPlan, ReplyCollector, plan_read, wait_for_replies
from hs_robot.dynamixel.tables import get_table

XL330 = get_table("XL330-M288")
POS = XL330["present_position"]
IDS = (3, 4, 5)


def _plan(fast: bool) -> ReadPlan:
    return plan_read({i: (POS,) for i in IDS}, fast)


def _fast_reply(values: dict[int, int], errors: dict[int, int] | None = None) -> bytes:
    errors = errors or {}
    return build_fast_status([(errors.get(i, 0), i, POS.encode(v).to_bytes(4, "little"))
                              for i, v in values.items()])


def _plain_reply(sid: int, value: int, error: int = 0) -> bytes:
    return build_status(sid, error, POS.encode(value).to_bytes(4, "little"))


@pytest.mark.parametrize("fast", [False, True])
def test_read_instruction_is_the_sdk_group_sync_read_packet(fast: bool) -> None:
    """The compiled (fast) sync read instruction is byte for byte what dynamixel-sdk's
    GroupSyncRead puts on the line for the same range and IDs."""
    plan = plan_read({i: (POS,) for i in IDS}, fast)
    master, slave = os.openpty()
    try:
        os.set_blocking(master, False)
        port = dynamixel_sdk.PortHandler(os.ttyname(slave))
        assert port.openPort() and port.setBaudRate(1_000_000)
        group = dynamixel_sdk.GroupSyncRead(port, dynamixel_sdk.PacketHandler(2.0),
                                            POS.address, 4)
        for i in IDS:
            group.addParam(i)
        assert (group.fastSyncReadTxPacket() if fast else group.txPacket()) == 0
        time.sleep(0.05)
        theirs = os.read(master, 4096)
        port.closePort()
    finally:
        os.close(master)
        os.close(slave)
    assert plan.instruction == theirs


@pytest.mark.parametrize("fast", [False, True])
def test_replies_decode_whole_or_byte_by_byte_with_signs(fast: bool) -> None:
    """Every servo's value comes out sign-extended, whether the reply arrives at once or one
    byte at a time; a value whose bytes hold FF FF FD is unstuffed."""
    values = {3: 2048, 4: -1, 5: -131073}  # -131073 is FF FF FD FF: stuffed on the wire
    raw = (_fast_reply(values) if fast
           else b"".join(_plain_reply(i, v) for i, v in values.items()))
    assert b"\xff\xff\xfd\xfd" in raw
    for chunks in ([raw], [raw[k:k + 1] for k in range(len(raw))]):
        c = ReplyCollector(_plan(fast))
        done = [c.feed(ch) for ch in chunks]
        assert done[-1] and not any(done[:-1]) and not c.error
        assert c.values == {i: {"present_position": v} for i, v in values.items()}


def test_fast_reply_in_one_piece_decodes_as_the_general_path() -> None:
    """A whole, unstuffed fast reply (decoded in one struct call) gives the same values as
    the same bytes fed one at a time through the packet parser, for servos reading different
    registers of one range, with gaps and signs."""
    cur = XL330["present_current"]
    regs = {3: (POS,), 4: (cur, POS), 5: (POS, cur)}
    plan = plan_read(regs, True)
    assert plan.fast_layout is not None and plan.start == cur.address
    data = {3: (None, 4000), 4: (-17, 12), 5: (300, -2)}
    segments = []
    for i, (c, p) in data.items():
        raw = bytearray(plan.length)
        raw[POS.address - plan.start:POS.end - plan.start] = POS.encode(p).to_bytes(4, "little")
        if c is not None:
            raw[0:2] = cur.encode(c).to_bytes(2, "little")
        segments.append((0, i, bytes(raw)))
    reply = build_fast_status(segments)
    assert b"\xff\xff\xfd\xfd" not in reply and len(reply) == plan.reply_bytes
    whole, split = ReplyCollector(plan), ReplyCollector(plan)
    assert whole.feed(reply) and whole.exact
    assert [split.feed(reply[k:k + 1]) for k in range(len(reply))][-1] and split.exact
    expected = {3: {"present_position": 4000},
                4: {"present_current": -17, "present_position": 12},
                5: {"present_current": 300, "present_position": -2}}
    assert whole.values == split.values == expected


def test_fast_reply_failures_are_named() -> None:
    """A fast reply with a bad CRC, a slot from the wrong servo, a servo's error code or the
    wrong length fails the read with a message saying which; the alert bit alone does not."""
    plan = _plan(True)
    good = bytearray(_fast_reply({3: 1, 4: 2, 5: 3}))
    bad_crc = bytes(good[:-1]) + bytes(((good[-1] ^ 0xFF),))
    cases = [
        (bad_crc, "CRC"),
        (_fast_reply({3: 1, 5: 2, 4: 3}), "slot 1 from ID 5, expected ID 4"),
        (_fast_reply({3: 1, 4: 2, 5: 3}, {4: ErrorCode.DATA_RANGE}),
         "ID 4 answered with a data range error"),
        (_fast_reply({3: 1, 4: 2}), "fast reply of"),
    ]
    for raw, text in cases:
        c = ReplyCollector(plan)
        assert c.feed(raw)
        assert text in c.error and not c.values
    alert = ReplyCollector(plan)
    assert alert.feed(_fast_reply({3: 1, 4: 2, 5: 3}, {4: 0x80}))
    assert not alert.error and alert.values[4] == {"present_position": 2}


def test_plain_reply_gaps_stale_packets_and_timeouts() -> None:
    """Plain sync read: a stale reply from an ID not awaited is skipped, a missing servo in the
    middle fails naming it, and a reply cut short times out naming the silent IDs."""
    plan = _plan(False)
    c = ReplyCollector(plan)
    assert not c.feed(_plain_reply(9, 7))  # late reply to something else: skipped
    assert not c.feed(_plain_reply(3, 1))
    assert c.feed(_plain_reply(5, 3))
    assert c.error == "no reply from IDs [4]"
    cut = ReplyCollector(plan)
    assert not cut.feed(_plain_reply(3, 1))
    cut.expire()
    assert cut.done and cut.error == "no reply from IDs [4, 5]"
    fast = ReplyCollector(_plan(True))
    raw = _fast_reply({3: 1, 4: 2, 5: 3})
    assert not fast.feed(raw[:20])
    fast.expire()
    assert f"20 of {len(raw)} bytes" in fast.error


def test_wait_for_replies_reads_several_ports_and_expires_the_silent_one() -> None:
    """One wait collects the replies of two ports as they arrive and expires a read whose
    reply never comes at its own deadline, not before."""
    pipes = [os.pipe() for _ in range(2)]
    try:
        for r, _ in pipes:
            os.set_blocking(r, False)
        ok = ReplyCollector(_plan(True))
        silent = ReplyCollector(_plan(True))
        os.write(pipes[0][1], _fast_reply({3: 10, 4: 20, 5: 30}))
        t0 = time.monotonic()
        wait_for_replies([(pipes[0][0], ok, t0 + 5.0), (pipes[1][0], silent, t0 + 0.05)])
        assert time.monotonic() - t0 >= 0.05
        assert ok.values[5] == {"present_position": 30} and not ok.error
        assert silent.done and "nothing received" in silent.error
    finally:
        for r, w in pipes:
            os.close(r)
            os.close(w)


def test_plan_reads_one_range_covering_every_register() -> None:
    """A plan over several registers reads the range from the lowest to the end of the highest
    and decodes each at its offset; the expected reply length counts the protocol's bytes."""
    regs = (XL330["present_velocity"], XL330["present_position"])
    plan = plan_read({3: regs, 4: regs}, fast=True)
    assert (plan.start, plan.length) == (XL330["present_velocity"].address, 8)
    assert plan.reply_bytes == 10 + 2 * (8 + 4) - 2
    assert plan_read({3: regs}, fast=False).reply_bytes == 11 + 8
    assert plan.instruction[4] == BROADCAST_ID
    with pytest.raises(ValueError):
        plan_read({3: ()}, fast=True)


def test_exact_only_when_the_reply_came_alone() -> None:
    """A read counts as exact (the bus may then skip flushing the input before its next read)
    only when nothing but its reply arrived: noise, a stale packet, a packet after the reply or
    a partial packet make it inexact."""
    reply = _fast_reply({3: 1, 4: 2, 5: 3})
    stale = _plain_reply(4, 9)
    cases = {b"": True, b"\x00\x13": False, stale: False}
    for before, exact in cases.items():
        c = ReplyCollector(_plan(True))
        assert c.feed(before + reply) and c.exact is exact, before
    after = ReplyCollector(_plan(True))
    assert after.feed(reply + stale) and not after.exact
    partial = ReplyCollector(_plan(True))
    assert partial.feed(reply + reply[:9]) and not partial.exact
    failed = ReplyCollector(_plan(True))
    failed.expire()
    assert not failed.exact
