"""Group reads framed by our own protocol module, their replies collected as they arrive.

A (fast) sync read is compiled once into its instruction bytes and reply layout. The bus code
writes a :class:`ReadPlan`'s instruction through the SDK's port and feeds the bytes that come
back to a :class:`ReplyCollector`; :func:`wait_for_replies` waits for several buses at once, in
the calling thread, with one ``select`` over their ports. This replaces the SDK's
``GroupSyncRead`` on the hot path: its receive loop polls the port in 1 ms steps and checks CRCs
byte by byte in Python, and every cycle then needed a thread hand-off per bus.

Facts relied on (ROBOTIS e-Manual, Protocol 2.0, Sync Read and Fast Sync Read; see
``docs/reference/dynamixel-protocol-2.md``):

* Sync Read (0x82): one status packet per listed servo, in list order, each
  ``FF FF FD 00 ID LEN 55 ERR DATA CRC``.
* Fast Sync Read (0x8A): one status packet from ID 0xFE whose body is, per listed servo in list
  order, ``ERR ID DATA CRC``; the last servo's CRC is the packet CRC. Status packets are
  byte-stuffed like every packet (dynamixel-sdk 4.1.0 does not unstuff fast replies; we do).
"""

from __future__ import annotations

import os
import select
import struct
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from hs_robot.dynamixel.protocol import (
    ALERT_BIT,
    BROADCAST_ID,
    HEADER,
    STUFFED,
    ErrorCode,
    Instruction,
    PacketParser,
    build_instruction,
    crc16,
)
from hs_robot.dynamixel.tables import Register

_FORMATS = {(1, False): "<B", (1, True): "<b", (2, False): "<H", (2, True): "<h",
            (4, False): "<I", (4, True): "<i"}
#: Bytes of one plain status packet around its data: header, ID, LEN, INST, ERR and CRC.
STATUS_OVERHEAD = 11
#: Bytes of a fast status packet around its segments (header, ID, LEN, INST, packet CRC), and
#: per servo around its data (ERR, ID, CRC).
FAST_OVERHEAD, FAST_PER_SERVO = 10, 4


@dataclass(frozen=True)
class Field:
    """Where one register's value sits in a servo's data, and how to unpack it."""

    name: str
    offset: int
    unpack: struct.Struct


@dataclass(frozen=True)
class ReadPlan:
    """One (fast) sync read of an address range from several servos, compiled once.

    Attributes:
        ids: the servos, in the order they reply.
        start, length: the address range read from each [bytes].
        fast: Fast Sync Read (one status packet) rather than Sync Read.
        instruction: the instruction packet, byte for byte what ``GroupSyncRead`` sends.
        reply_bytes: bytes of the reply(ies) when nothing in them needs stuffing.
        fields: ID -> the registers decoded from its data.
        fast_layout: a fast read's reply body (``ERR ID DATA CRC`` per servo, the last
            without CRC) as one struct: per servo ERR, ID, its registers' values in
            ``fields`` order, then the CRC (skipped by the decoder).
        fast_slots: per servo in reply order (ID, register names, index of its ERR in the
            unpacked tuple).
    """

    ids: tuple[int, ...]
    start: int
    length: int
    fast: bool
    instruction: bytes
    reply_bytes: int
    fields: Mapping[int, tuple[Field, ...]]
    fast_layout: struct.Struct | None = None
    fast_slots: tuple[tuple[int, tuple[str, ...], int], ...] = ()

    @property
    def kind(self) -> str:
        """``"fast sync read"`` or ``"sync read"``, for messages."""
        return "fast sync read" if self.fast else "sync read"


def plan_read(regs: Mapping[int, Sequence[Register]], fast: bool) -> ReadPlan:
    """Compile a read of the registers listed per servo (one contiguous range covers them all).

    Raises:
        ValueError: no registers, or an ID outside 0..252.
    """
    all_regs = [r for rs in regs.values() for r in rs]
    if not all_regs:
        raise ValueError("no registers to read")
    ids = tuple(regs)
    if any(not 0 <= i <= 0xFC for i in ids):
        raise ValueError(f"servo IDs must be in 0..252, got {list(ids)}")
    start = min(r.address for r in all_regs)
    length = max(r.end for r in all_regs) - start
    params = bytes((start & 0xFF, start >> 8, length & 0xFF, length >> 8, *ids))
    inst = Instruction.FAST_SYNC_READ if fast else Instruction.SYNC_READ
    n = len(ids)
    reply = (FAST_OVERHEAD + n * (length + FAST_PER_SERVO) - 2 if fast
             else n * (STATUS_OVERHEAD + length))
    fields = {i: tuple(sorted((Field(r.name, r.address - start,
                                    struct.Struct(_FORMATS[(r.size, r.signed)])) for r in rs),
                              key=lambda f: f.offset))
              for i, rs in regs.items()}
    layout, slots = _fast_layout(ids, length, fields) if fast else (None, ())
    return ReadPlan(ids, start, length, fast, build_instruction(BROADCAST_ID, inst, params),
                    reply, fields, layout, slots)


def _fast_layout(ids: tuple[int, ...], length: int, fields: Mapping[int, tuple[Field, ...]]
                 ) -> tuple[struct.Struct | None, tuple[tuple[int, tuple[str, ...], int], ...]]:
    """The fast reply body as one struct (see :class:`ReadPlan`); None where fields overlap."""
    fmt = ["<"]
    slots = []
    index = 0
    for k, i in enumerate(ids):
        fmt.append("BB")
        at = 0
        for f in fields[i]:
            if f.offset < at:
                return None, ()
            fmt.append("x" * (f.offset - at) + f.unpack.format.lstrip("<"))
            at = f.offset + f.unpack.size
        fmt.append("x" * (length - at))
        if k < len(ids) - 1:
            fmt.append("H")  # the running CRC (the SDK does not check these either)
        slots.append((i, tuple(f.name for f in fields[i]), index))
        index += 2 + len(fields[i]) + (1 if k < len(ids) - 1 else 0)
    return struct.Struct("".join(fmt)), tuple(slots)


def _error_text(code: int) -> str:
    try:
        return ErrorCode(code).name.lower().replace("_", " ") + " error"
    except ValueError:
        return f"error 0x{code:02x}"


class ReplyCollector:
    """The replies to one :class:`ReadPlan`, fed as bytes arrive.

    ``done`` turns true once the read succeeded (``values`` holds every ID's registers) or
    failed for good (``error`` says why: a corrupt packet, a servo's error code, a reply from
    the wrong servo); :meth:`expire` ends it with a timeout. Status packets from IDs the plan
    does not expect next are skipped (a late reply to an earlier exchange).
    """

    __slots__ = ("_extra", "_next", "_parser", "done", "error", "plan", "received", "values")

    @property
    def exact(self) -> bool:
        """The bytes received were the reply and nothing else.

        No noise, no other packet, nothing pending: the port's input is then known empty.
        """
        p = self._parser
        return self.done and not self.error and not self._extra and not p.pending and (
            not p.discarded)

    def __init__(self, plan: ReadPlan) -> None:
        self.plan = plan
        self._parser = PacketParser()
        self._next = 0  # plain sync read: index of the next servo to reply
        self._extra = False  # a packet that was not part of the reply arrived
        self.received = 0
        self.done = False
        self.error = ""
        self.values: dict[int, dict[str, int]] = {}

    def feed(self, data: bytes) -> bool:
        """Add received bytes; True once the read is over (success or failure)."""
        self.received += len(data)
        plan = self.plan
        if (len(data) == plan.reply_bytes and plan.fast_layout is not None and not self.done
                and not self._parser.pending and data[:4] == HEADER
                and data[4] == BROADCAST_ID and data[7] == Instruction.STATUS
                and (data[5] | data[6] << 8) + 7 == len(data)
                and crc16(data[:-2]) == data[-2] | data[-1] << 8
                and STUFFED not in data):
            # The whole fast reply in one piece, intact and unstuffed (the usual case): decoded
            # in one struct call, without the parser (the general path gives the same values).
            return self._fast_values(plan.fast_layout.unpack_from(data, 8))
        for pkt in self._parser.feed(data):
            if self.done:
                self._extra = True  # bytes beyond the reply
            elif not pkt.crc_ok:
                self._fail("corrupt reply (CRC mismatch)")
            elif not pkt.is_status:
                self._extra = True  # our own instruction echoed by a half-duplex adapter
            elif self.plan.fast:
                if pkt.id == BROADCAST_ID:
                    self._fast(bytes((pkt.error or 0,)) + pkt.params)
                else:
                    self._extra = True
            else:
                self._plain(pkt.id, pkt.error or 0, pkt.params)
        return self.done

    def expire(self) -> None:
        """No more bytes will be waited for: a read still open timed out."""
        if self.done:
            return
        plan = self.plan
        if plan.fast or self._next == 0:
            got = "nothing" if not self.received else f"{self.received} of {plan.reply_bytes} bytes"
            self._fail(f"no complete reply ({got} received)")
        else:
            self._fail(f"no reply from IDs {list(plan.ids[self._next:])}")

    def _fail(self, text: str) -> bool:
        self.done = True
        self.error = text
        self.values = {}
        return True

    def _fast(self, body: bytes) -> bool:
        plan = self.plan
        step = plan.length + FAST_PER_SERVO
        if len(body) != len(plan.ids) * step - 2:
            return self._fail(f"fast reply of {len(body)} bytes for {len(plan.ids)} servos, "
                              f"expected {len(plan.ids) * step - 2}")
        if plan.fast_layout is not None:
            return self._fast_values(plan.fast_layout.unpack_from(body))
        out = self.values
        for k, i in enumerate(plan.ids):
            off = k * step
            err, sid = body[off], body[off + 1]
            if sid != i:
                return self._fail(f"fast reply slot {k} from ID {sid}, expected ID {i}")
            if err & ~ALERT_BIT:
                return self._fail(f"ID {i} answered with a {_error_text(err & ~ALERT_BIT)}")
            out[i] = {f.name: f.unpack.unpack_from(body, off + 2 + f.offset)[0]
                      for f in plan.fields[i]}
        self.done = True
        return True

    def _fast_values(self, values: tuple[int, ...]) -> bool:
        """Check and keep a fast reply unpacked by the plan's ``fast_layout``."""
        out = self.values
        for k, (i, names, j) in enumerate(self.plan.fast_slots):
            err, sid = values[j], values[j + 1]
            if sid != i:
                return self._fail(f"fast reply slot {k} from ID {sid}, expected ID {i}")
            if err & ~ALERT_BIT:
                return self._fail(f"ID {i} answered with a {_error_text(err & ~ALERT_BIT)}")
            out[i] = dict(zip(names, values[j + 2:j + 2 + len(names)]))
        self.done = True
        return True

    def _plain(self, sid: int, err: int, data: bytes) -> bool:
        plan = self.plan
        ids = plan.ids
        if sid not in ids[self._next:]:
            self._extra = True  # not one we still wait for: a late reply to something earlier
            return False
        k = ids.index(sid, self._next)
        if k != self._next:
            return self._fail(f"no reply from IDs {list(ids[self._next:k])}")
        if err & ~ALERT_BIT:
            return self._fail(f"ID {sid} answered with a {_error_text(err & ~ALERT_BIT)}")
        if len(data) != plan.length:
            return self._fail(f"ID {sid} sent {len(data)} bytes, expected {plan.length}")
        self.values[sid] = {f.name: f.unpack.unpack_from(data, f.offset)[0]
                            for f in plan.fields[sid]}
        self._next += 1
        if self._next == len(ids):
            self.done = True
        return self.done


class PortLost(Exception):  # noqa: N818 - carries the OS error out of the wait, not an error
    """Reading a port failed at the OS level (the adapter is gone).

    Raised by :func:`wait_for_replies` with the index of the port and the OS error.
    """

    def __init__(self, index: int, error: BaseException) -> None:
        super().__init__(index, error)
        self.index = index
        self.error = error


def wait_for_replies(waits: Sequence[tuple[int, ReplyCollector, float]]) -> None:
    """Read from every ``(file descriptor, collector, deadline)`` until each one is finished.

    A collector is finished when it is done, or when its deadline [s, ``time.monotonic``] has
    passed (it is then expired). The wait runs in this thread, one ``select`` over all ports.

    Raises:
        PortLost: a port could not be read (EIO, or readable without data: the device is gone).
    """
    open_ = {fd: (k, c, deadline) for k, (fd, c, deadline) in enumerate(waits) if not c.done}
    while open_:
        now = time.monotonic()
        first = min(d for _, _, d in open_.values())
        if first <= now:
            for fd, (_, c, d) in list(open_.items()):
                if d <= now:
                    c.expire()
                    del open_[fd]
            continue
        ready, _, _ = select.select(list(open_), [], [], first - now)
        for fd in ready:
            k, c, _ = open_[fd]
            try:
                data = os.read(fd, 4096)
            except BlockingIOError:
                continue
            except OSError as exc:
                raise PortLost(k, exc) from None
            if not data:
                raise PortLost(k, OSError("the device is readable but returned no data"))
            if c.feed(data):
                del open_[fd]


__all__ = ["Field", "PortLost", "ReadPlan", "ReplyCollector", "plan_read", "wait_for_replies"]
