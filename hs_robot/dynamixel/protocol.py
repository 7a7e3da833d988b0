"""Dynamixel Protocol 2.0, pure: CRC-16, byte stuffing, packet building and a streaming parser.

Packet layout (little-endian)::

    instruction: FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAMS... | CRC_L CRC_H
    status:      FF FF FD 00 | ID | LEN_L LEN_H | 55   | ERR | PARAMS... | CRC_L CRC_H

LEN counts INST through CRC after stuffing; the CRC covers header through the last parameter,
after stuffing. Stuffing inserts an ``FD`` after every ``FF FF FD`` from INST onward, so a
header never appears inside a packet. No I/O here. This is the one framer and parser of the
package: the emulator builds its replies and parses the host's bytes with it, and the bus code
builds the sync writes it sends itself.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

HEADER = b"\xff\xff\xfd\x00"
_MARK = b"\xff\xff\xfd"
_STUFFED = b"\xff\xff\xfd\xfd"
#: The stuffed form of a header mark inside a packet (a packet without it needs no unstuffing).
STUFFED = _STUFFED
BROADCAST_ID = 0xFE
MAX_ID = 0xFC
#: Longest packet the parser accepts (LEN field); longer ones are treated as line noise.
MAX_LENGTH = 1024
#: Bits a UART sends per byte (start bit, 8 data bits, stop bit; no parity).
BITS_PER_BYTE = 10.0
#: Offsets in a packet.
PKT_ID = 4
PKT_LENGTH = 5
PKT_INSTRUCTION = 7
PKT_ERROR = 8


class Instruction(enum.IntEnum):
    """Protocol 2.0 instruction codes."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    CONTROL_TABLE_BACKUP = 0x20
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93
    FAST_BULK_READ = 0x9A


class ErrorCode(enum.IntEnum):
    """Low 7 bits of a status packet's error byte."""

    NONE = 0
    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


#: Bit 7 of the error byte: the servo has a hardware error (read Hardware Error Status).
ALERT_BIT = 0x80


class HardwareError(enum.IntFlag):
    """Bits of the Hardware Error Status register (and of the Shutdown mask)."""

    INPUT_VOLTAGE = 0x01
    OVERHEATING = 0x04
    MOTOR_ENCODER = 0x08
    ELECTRICAL_SHOCK = 0x10
    OVERLOAD = 0x20


class FactoryReset(enum.IntEnum):
    """Factory Reset options."""

    ALL = 0xFF
    EXCEPT_ID = 0x01
    EXCEPT_ID_BAUD = 0x02


def _make_crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _make_crc_table()
#: The 65536-entry table of :func:`crc16`, built from the byte table at first use (~15 ms).
_crc_word_table: tuple[int, ...] | None = None
#: Big-endian word unpackers by word count (the packet sizes of a bus are few).
_WORDS: dict[int, struct.Struct] = {}


def prepare() -> None:
    """Build the CRC word table now, so the first packet does not pay for it (~15 ms).

    Called by the emulator before it serves; anything else builds it at its first CRC.
    """
    global _crc_word_table
    if _crc_word_table is None:
        t8 = _CRC_TABLE
        # One tuple assigned at once: a thread never sees a half-built table (two threads at
        # first use may both build it; both results are the same).
        _crc_word_table = tuple(((t8[w >> 8] << 8) & 0xFFFF) ^ t8[(t8[w >> 8] >> 8) ^ (w & 0xFF)]
                                for w in range(65536))


def crc16(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16 of Protocol 2.0 (poly 0x8005, init 0, not reflected); ``crc`` continues a run.

    Two bytes per table lookup: for a 16-bit CRC, feeding the next 16 message bits XORs them
    into the whole register, so one lookup per big-endian word does what two byte steps do
    (about 4x faster than byte steps; the tests check it against the SDK's byte loop).
    """
    table = _crc_word_table
    if table is None:
        prepare()
        table = _crc_word_table
        assert table is not None
    n = len(data)
    if n >= 2:
        words = _WORDS.get(n >> 1)
        if words is None:
            words = _WORDS[n >> 1] = struct.Struct(f">{n >> 1}H")
        for w in words.unpack_from(data):
            crc = table[crc ^ w]
    if n & 1:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[(crc >> 8) ^ data[-1]]
    return crc


def stuff(body: bytes | bytearray) -> bytes:
    """Insert ``FD`` after every ``FF FF FD`` (applied from INST to the last parameter)."""
    return bytes(body).replace(_MARK, _STUFFED)


def unstuff(body: bytes | bytearray) -> bytes:
    """Remove the ``FD`` that :func:`stuff` inserted."""
    return bytes(body).replace(_STUFFED, _MARK)


def _frame(packet_id: int, body: bytes | bytearray) -> bytes:
    """Header + ID + LEN + stuffed body + CRC."""
    sb = stuff(body)
    n = len(sb) + 2
    pkt = HEADER + bytes((packet_id & 0xFF, n & 0xFF, n >> 8)) + sb
    crc = crc16(pkt)
    return pkt + bytes((crc & 0xFF, crc >> 8))


def _bytes(params: bytes | bytearray | Sequence[int]) -> bytes:
    return params if isinstance(params, bytes) else bytes(params)


def build_instruction(packet_id: int, instruction: int,
                      params: bytes | bytearray | Sequence[int] = b"") -> bytes:
    """An instruction packet, stuffed and with its CRC."""
    return _frame(packet_id, bytes((instruction,)) + _bytes(params))


def build_status(packet_id: int, error: int,
                 params: bytes | bytearray | Sequence[int] = b"") -> bytes:
    """A status packet (instruction 0x55) with error byte and parameters."""
    return _frame(packet_id, bytes((Instruction.STATUS, error & 0xFF)) + _bytes(params))


def build_fast_status(segments: Sequence[tuple[int, int, bytes]]) -> bytes:
    """The one reply to Fast Sync/Bulk Read: per servo ``ERR ID DATA CRC``, from ID 0xFE.

    Args:
        segments: (error, id, data) per servo, in reply order.

    Returns:
        The packet. Each servo but the last appends the running CRC of the content so far
        (from INST, before stuffing; the SDK does not check these); the last servo's CRC is the
        packet CRC over the stuffed packet, as for any status packet.
    """
    t8 = _CRC_TABLE
    body = bytearray(b"\x55")  # INST: status
    crc = t8[0x55]  # crc16(b"\x55")
    last = len(segments) - 1
    for i, (err, sid, data) in enumerate(segments):
        chunk = bytes((err & 0xFF, sid & 0xFF)) + data
        body += chunk
        if i < last:
            # The running CRC is carried on, not recomputed from INST (the emulator's hot path).
            crc = crc16(chunk, crc)
            lo, hi = crc & 0xFF, crc >> 8
            body += bytes((lo, hi))
            # The CRC bytes are content for the next servo's CRC: two byte steps.
            crc = ((crc << 8) & 0xFFFF) ^ t8[(crc >> 8) ^ lo]
            crc = ((crc << 8) & 0xFFFF) ^ t8[(crc >> 8) ^ hi]
    return _frame(BROADCAST_ID, body)


@dataclass(frozen=True)
class Packet:
    """A parsed packet.

    Attributes:
        id: packet ID (0xFE broadcast).
        instruction: instruction code (0x55 for status packets).
        params: parameters after unstuffing (for status packets, after the error byte).
        error: the error byte of a status packet, else None.
        crc_ok: False when the CRC did not match (the fields are then best effort).
        raw: the packet bytes as received.
    """

    id: int
    instruction: int
    params: bytes
    error: int | None = None
    crc_ok: bool = True
    raw: bytes = b""

    @property
    def is_status(self) -> bool:
        """Whether this is a status packet (a servo's reply) rather than an instruction."""
        return self.instruction == Instruction.STATUS


def _decode(raw: bytes, crc_ok: bool, unstuff_params: bool = True) -> Packet | None:
    """The packet in ``raw``, whose header and length are already checked.

    None for a status packet too short to hold its error byte.
    """
    body = raw[7:-2]
    if unstuff_params and _STUFFED in body:
        body = body.replace(_STUFFED, _MARK)
    inst = body[0]
    if inst == Instruction.STATUS:
        if len(body) < 2:
            return None
        return Packet(raw[4], inst, body[2:], error=body[1], crc_ok=crc_ok, raw=raw)
    return Packet(raw[4], inst, body[1:], crc_ok=crc_ok, raw=raw)


def parse_packet(raw: bytes | bytearray, *, unstuff_params: bool = True) -> Packet:
    """Parse one complete packet (header first); raises ValueError on a malformed one.

    A CRC mismatch does not raise: the packet comes back with ``crc_ok=False``.
    """
    raw = bytes(raw)
    if len(raw) < 10 or raw[:4] != HEADER:
        raise ValueError("not a Protocol 2.0 packet (header FF FF FD 00, >= 10 bytes)")
    n = raw[5] | raw[6] << 8
    if len(raw) != n + 7 or n < 3:
        raise ValueError(f"length field {n} does not match {len(raw)} bytes")
    pkt = _decode(raw, crc16(raw[:-2]) == (raw[-2] | raw[-1] << 8), unstuff_params)
    if pkt is None:
        raise ValueError("status packet without error byte")
    return pkt


class PacketParser:
    """Streaming parser: feed bytes as they arrive, get whole packets out.

    It skips line noise before a header, waits for split packets, and reports a packet with a
    bad CRC (``crc_ok=False``) before resynchronising just after its header, so a corrupt length
    field cannot swallow the next good packet.

    Bytes that are whole, intact packets with nothing pending (every host write of an emulated
    cycle) take a short path; anything else (noise, a split or corrupt packet, a partial
    buffer) goes the general way from that point on, so the packets out are the same (a test
    feeds the same streams whole and byte by byte).
    """

    def __init__(self, max_length: int = MAX_LENGTH) -> None:
        self._buf = bytearray()
        self._max_length = max_length
        #: Bytes discarded as noise so far.
        self.discarded = 0

    @property
    def pending(self) -> int:
        """Bytes held waiting for the rest of a packet."""
        return len(self._buf)

    def clear(self) -> None:
        """Drop a partial packet (e.g. after an inter-byte timeout)."""
        self.discarded += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes | bytearray | Iterable[int]) -> list[Packet]:
        """Add received bytes; return every packet completed by them, in order."""
        if self._buf or not isinstance(data, (bytes, bytearray)):
            return self._feed(data)
        out: list[Packet] = []
        size = len(data)
        limit = self._max_length
        o = 0
        while size - o >= 10 and data[o:o + 4] == HEADER:
            n = data[o + 5] | data[o + 6] << 8
            end = o + n + 7
            if n < 3 or n > limit or end > size:
                break
            raw = bytes(data[o:end])
            if crc16(raw[:-2]) != (raw[-2] | raw[-1] << 8):
                break
            pkt = _decode(raw, True)
            if pkt is None:
                break
            out.append(pkt)
            o = end
        if o < size:
            out += self._feed(data[o:])
        return out

    def _feed(self, data: bytes | bytearray | Iterable[int]) -> list[Packet]:
        """The general path: buffer, resynchronise on noise, wait for split packets."""
        buf = self._buf
        buf += bytes(data)
        out: list[Packet] = []
        while True:
            i = buf.find(HEADER)
            if i < 0:
                # Keep a possible header prefix at the end.
                keep = 0
                for k in (3, 2, 1):
                    if len(buf) >= k and bytes(buf[-k:]) == HEADER[:k]:
                        keep = k
                        break
                self.discarded += len(buf) - keep
                del buf[: len(buf) - keep]
                return out
            if i:
                self.discarded += i
                del buf[:i]
            if len(buf) < 7:
                return out
            n = buf[5] | buf[6] << 8
            if n < 3 or n > self._max_length:
                self.discarded += 1
                del buf[:1]
                continue
            total = n + 7
            if len(buf) < total:
                return out
            raw = bytes(buf[:total])
            try:
                pkt = parse_packet(raw)
            except ValueError:
                self.discarded += 1
                del buf[:1]
                continue
            if pkt.crc_ok:
                del buf[:total]
            else:
                del buf[:4]  # resync after this header
            out.append(pkt)


def wire_time_s(n_bytes: int, baud: int) -> float:
    """Time to send ``n_bytes`` on a UART line at ``baud`` [s]."""
    return n_bytes * BITS_PER_BYTE / baud


def u8(v: int) -> bytes:
    return bytes((v & 0xFF,))


def u16(v: int) -> bytes:
    return (v & 0xFFFF).to_bytes(2, "little")


def u32(v: int) -> bytes:
    return (v & 0xFFFFFFFF).to_bytes(4, "little")


__all__ = [
    "ALERT_BIT",
    "BITS_PER_BYTE",
    "BROADCAST_ID",
    "HEADER",
    "MAX_ID",
    "MAX_LENGTH",
    "STUFFED",
    "ErrorCode",
    "FactoryReset",
    "HardwareError",
    "Instruction",
    "Packet",
    "PacketParser",
    "build_fast_status",
    "build_instruction",
    "build_status",
    "crc16",
    "parse_packet",
    "prepare",
    "stuff",
    "unstuff",
    "wire_time_s",
]
