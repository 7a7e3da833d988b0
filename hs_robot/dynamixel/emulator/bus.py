"""One emulated bus: a pseudo-terminal, a thread, and the servos on it.

The thread reads instruction packets from the pty master, lets every servo that hears them act,
and writes the replies back after the time real hardware would take: the instruction's and the
replies' wire time at the line's baud rate (10 bits per byte), each replying servo's Return Delay
Time, and the USB adapter's latency timer. That time counts from when the instruction's bytes
arrived, not from when the emulator has finished with them, so its own processing is absorbed in
the modelled delay (as a servo's is in its return delay) instead of added to it; the thread then
sleeps until the reply is due, with a 1 us timer slack. A sleep on a virtual machine still wakes
~40-160 us late (measured on the 2-core development VM: median 65 us), which a real adapter does
not add; with ``spin_wait`` the thread therefore sleeps until a margin before the reply is due
and spins the rest (the margin follows the 75th percentile of the sleeps' lateness), so replies
leave on time, never early. Every reply's lateness is counted in :class:`BusStats`. A servo only
hears the host when the host's line speed (set on the pty by the serial driver) equals the
servo's Baud Rate register.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import random
import select
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from hs_robot.dynamixel import protocol
from hs_robot.dynamixel.emulator.faults import Fault
from hs_robot.dynamixel.emulator.servo import EmulatedServo
from hs_robot.dynamixel.protocol import (
    BITS_PER_BYTE,
    BROADCAST_ID,
    ErrorCode,
    HardwareError,
    Instruction,
    Packet,
    PacketParser,
    build_fast_status,
    build_status,
)

log = logging.getLogger(__name__)

#: termios speed constant -> bit/s, for every speed this system's termios names (``B57600`` ...).
_SPEEDS = {getattr(termios, name): int(name[1:]) for name in dir(termios)
           if name[:1] == "B" and name[1:].isdigit() and int(name[1:]) > 0}
#: A partial packet older than this is dropped, as a servo's inter-byte timeout would.
_PARTIAL_TIMEOUT_S = 0.1
#: prctl option (linux/prctl.h) setting the calling thread's timer slack [ns].
_PR_SET_TIMERSLACK = 29
#: ``spin_wait``: the share of sleeps that should wake before the reply is due, the margin's
#: step per reply [s] and its bounds [s] (a loaded machine must not turn into a busy loop).
_SPIN_QUANTILE = 0.75
_SPIN_STEP_S = 4e-6
_SPIN_MARGIN_S = (0.0, 300e-6)


def fine_timer_slack() -> None:
    """Ask Linux to wake this thread within 1 us of its timers instead of the default 50 us.

    The reply to an instruction is written after a sleep until its modelled time; the default
    slack makes every reply ~50 us late. Per thread, and harmless where unsupported.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_TIMERSLACK, 1000, 0, 0, 0)
    except (OSError, AttributeError):
        pass


@dataclass
class BusStats:
    """Counters of what the bus saw and did."""

    packets: int = 0
    crc_errors: int = 0
    replies: int = 0
    dropped: int = 0
    corrupted: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    #: Replies written, and how late after their modelled time in total and at most [s].
    replies_written: int = 0
    reply_late_s: float = 0.0
    reply_late_max_s: float = 0.0
    extra: dict[str, int] = field(default_factory=dict)


@dataclass
class _Reply:
    """Bytes one servo puts on the wire; ``servo`` None marks a fast-read slot nobody fills.

    A whole fast-read reply is one item for ``count`` servos whose return delays add up to
    ``return_delay_s`` (None: the servo's own).
    """

    servo: EmulatedServo | None
    data: bytes
    return_delay_s: float | None = None
    count: int = 1


class EmulatedBus:
    """A pty with servos behind it.

    Args:
        name: bus name.
        baud: the configured line speed [bit/s], used when the host's speed cannot be read.
        servos: the servos on the bus.
        lock: shared with the servos.
        clock: monotonic time [s].
        t0: emulator start time on ``clock`` (fault times count from it).
        latency_s: modelled USB latency timer [s].
        faults: faults for this bus.
        rng: random source for the drop/crc faults.
        spin_wait: spin the last part of the wait for a reply's time (see the module
            docstring); for a bus with a process of its own (a spinning thread would hold the
            interpreter lock other threads need).
    """

    def __init__(self, name: str, baud: int, servos: Sequence[EmulatedServo], *,
                 lock: threading.RLock, clock: Callable[[], float], t0: float,
                 latency_s: float, faults: Sequence[Fault] = (),
                 rng: random.Random | None = None, spin_wait: bool = False) -> None:
        self.name = name
        self.baud = baud
        self.servos = list(servos)
        self.lock = lock
        self._clock = clock
        self._t0 = t0
        self.latency_s = latency_s
        self.faults = tuple(faults)
        self._rng = rng or random.Random()
        self.stats = BusStats()
        self._parser = PacketParser()
        self._bus_time = 0.0
        self._last_bytes = 0.0
        self._master = -1
        self._slave = -1
        self.port = ""
        self._wake_r, self._wake_w = -1, -1
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._applied: set[tuple[int, str, int]] = set()  # (fault index, kind, servo id)
        self._event_faults = any(f.kind in ("silent", "overload") for f in self.faults)
        self._rate_faults_on = any(f.kind in ("drop", "crc") for f in self.faults)
        self._fault_index = {id(f): i for i, f in enumerate(self.faults)}
        self.spin_wait = spin_wait
        self._margin_s = 50e-6  # how long before a reply is due the sleep ends (spin_wait)

    # -- lifecycle ---------------------------------------------------------------------------

    def open(self) -> str:
        """Create the pty (raw, no echo) and return the slave's path for the serial driver."""
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no newline translation: bytes pass as they are
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        return self.port

    def start(self) -> None:
        """Start answering the host on a daemon thread (after :meth:`open`)."""
        protocol.prepare()  # the CRC table: not on the first reply's time
        self._thread = threading.Thread(target=self._run, name=f"dxl-emulator-{self.name}",
                                        daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread (waiting up to 2 s) and close the pty. Safe to call twice."""
        self._stop.set()
        if self._wake_w >= 0:
            with contextlib.suppress(OSError):
                os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = self._wake_r = self._wake_w = -1

    # -- the loop ----------------------------------------------------------------------------

    def _host_baud(self) -> int:
        try:
            speed = termios.tcgetattr(self._slave)[5]
        except termios.error:
            return self.baud
        return _SPEEDS.get(speed, self.baud)

    def _run(self) -> None:
        fine_timer_slack()
        master, wake = self._master, self._wake_r
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([master, wake], [], [], 0.5)
            except (OSError, ValueError):
                return
            now = self._clock()  # the instruction's bytes are here: the modelled times count
            if wake in ready:
                return
            if master not in ready:
                continue
            # The times count from ``now``, so this thread's work can wait: where it was woken
            # on the core of a host still writing (its other buses' packets), the host goes on
            # first instead of waiting out this packet's processing.
            os.sched_yield()
            try:
                data = os.read(master, 4096)
            except BlockingIOError:
                continue
            except OSError:
                time.sleep(0.01)  # no reader yet on some kernels (EIO); keep serving
                continue
            if self._parser.pending and now - self._last_bytes > _PARTIAL_TIMEOUT_S:
                self._parser.clear()
            self._last_bytes = now
            self.stats.bytes_in += len(data)
            packets = self._parser.feed(data)
            if not packets:
                continue
            baud = self._host_baud()
            for pkt in packets:
                try:
                    self._serve(pkt, now, baud)
                except Exception:  # a bug must not kill the bus silently
                    log.exception("emulator bus %s: error serving %r", self.name, pkt)

    def _serve(self, pkt: Packet, now: float, baud: int) -> None:
        out, deliver = self.schedule(pkt, now, baud)
        if not out:
            return
        late = self._wait_until(deliver)
        self._write(out)
        st = self.stats
        st.replies_written += 1
        st.reply_late_s += late
        if late > st.reply_late_max_s:
            st.reply_late_max_s = late

    def _wait_until(self, deliver: float) -> float:
        """Return at ``deliver`` [s, on the clock], never before; how late it returned [s]."""
        clock = self._clock
        if not self.spin_wait:
            delay = deliver - clock()
            if delay > 0:
                time.sleep(delay)
            return max(clock() - deliver, 0.0)
        margin = self._margin_s
        wake = deliver - margin
        delay = wake - clock()
        if delay > 0:
            time.sleep(delay)
            # A stochastic quantile estimate of the sleep's lateness: the margin rises when the
            # sleep overslept the reply's time and falls a third as fast when it woke early.
            lo, hi = _SPIN_MARGIN_S
            if clock() - wake > margin:
                margin = min(margin + _SPIN_STEP_S * _SPIN_QUANTILE, hi)
            else:
                margin = max(margin - _SPIN_STEP_S * (1.0 - _SPIN_QUANTILE), lo)
            self._margin_s = margin
        while (t := clock()) < deliver:
            pass
        return t - deliver

    def schedule(self, pkt: Packet, now: float, baud: int) -> tuple[bytes, float]:
        """Act on one instruction whose bytes reached the emulator at ``now`` [s].

        Returns the reply bytes (empty: none) and when to hand them to the host [s, on the
        clock]. ``baud`` is the host's line speed [bit/s]: only servos set to it hear the
        instruction. The time is the model's, counted from ``now`` and not from when this
        returns, so the emulator's own processing is absorbed in it as a servo's is in its
        return delay: the instruction's wire time (behind whatever is still on the wire), each
        replying servo's Return Delay Time and its status packet's wire time, then the USB
        latency timer.
        """
        with self.lock:
            self.stats.packets += 1
            listeners = [s for s in self.servos if s.baud_bps == baud]
            if self._event_faults:
                self._apply_event_faults(now)
            listeners = [s for s in listeners if not s.silent]
            start = max(self._bus_time, now) + len(pkt.raw) * BITS_PER_BYTE / baud
            replies, fast = self._dispatch(pkt, listeners, now)
            out = bytearray()
            t = start
            corrupt_fast = False
            count = 0
            for r in replies:
                count += r.count
                if r.servo is None:
                    break  # the chain of a fast read stops at a servo that does not answer
                data = self._rate_faults(r, now) if self._rate_faults_on else r.data
                if data is None or r.servo is None:
                    if fast:
                        break  # the chain of a fast read breaks at a missing servo
                    continue
                if fast and data is not r.data:
                    corrupt_fast = True
                    data = r.data
                delay = r.servo.return_delay_s if r.return_delay_s is None else r.return_delay_s
                t += delay + len(data) * BITS_PER_BYTE / baud
                out += data
            if corrupt_fast and out:
                out[-2] ^= 0xFF  # a fast read has one packet CRC: the last servo's
            self._bus_time = t
            self.stats.replies += count
        return bytes(out), t + self.latency_s

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        for _ in range(100):
            try:
                n = os.write(self._master, view)
            except BlockingIOError:
                time.sleep(0.001)  # nobody reads the slave; do not spin
                continue
            except OSError:
                return
            self.stats.bytes_out += n
            view = view[n:]
            if not view:
                return

    # -- faults ------------------------------------------------------------------------------

    def _apply_event_faults(self, now: float) -> None:
        elapsed = now - self._t0
        for f in self.faults:
            if f.kind not in ("silent", "overload") or elapsed < f.at_s:
                continue
            for s in self.servos:
                key = (self._fault_index[id(f)], f.kind, id(s))
                if key in self._applied or not f.applies_to(self.name, s.id):
                    continue
                self._applied.add(key)
                if f.kind == "silent":
                    s.silent = True
                    log.info("emulator: %s goes silent at %.3f s", s.label, elapsed)
                else:
                    s.update(self._t0 + f.at_s)
                    s.raise_hardware_error(HardwareError.OVERLOAD)
                    log.info("emulator: %s overload at %.3f s", s.label, elapsed)

    def apply_due_faults(self) -> None:
        """Apply the time-triggered faults that are due (state reads call this too)."""
        with self.lock:
            self._apply_event_faults(self._clock())

    def _rate_faults(self, reply: _Reply, now: float) -> bytes | None:
        """The reply after the drop/crc faults: None when dropped."""
        elapsed = now - self._t0
        data = reply.data
        if reply.servo is None:
            return None
        sid = reply.servo.id
        for f in self.faults:
            if f.kind not in ("drop", "crc") or elapsed < f.at_s:
                continue
            if not f.applies_to(self.name, sid):
                continue
            if self._rng.random() >= (f.value or 0.0):
                continue
            if f.kind == "drop":
                self.stats.dropped += 1
                return None
            self.stats.corrupted += 1
            data = data[:-2] + bytes((data[-2] ^ 0xFF, data[-1] ^ 0x5A))
        return data

    # -- instructions ------------------------------------------------------------------------

    def _dispatch(self, pkt: Packet, servos: list[EmulatedServo],
                  now: float) -> tuple[list[_Reply], bool]:
        """Run one instruction; return the replies in wire order and whether it is a fast read."""
        if pkt.is_status:
            return [], False  # another servo's reply (or our own echo): not for us
        pid = pkt.id
        targets = servos if pid == BROADCAST_ID else [s for s in servos if s.id == pid]
        # Motion is advanced only where a servo is read or written; hearing a packet only
        # restarts (or first expires) the Bus Watchdog, and a corrupt one not even that.
        if not pkt.crc_ok:
            for s in targets:
                s.check_watchdog(now)
            self.stats.crc_errors += 1
            if pid == BROADCAST_ID:
                return [], False
            return [_Reply(s, build_status(s.id, s.error_byte(ErrorCode.CRC)))
                    for s in targets if s.status_return_level >= 2], False
        for s in targets:
            s.hear(now)
        inst, p = pkt.instruction, pkt.params
        handler = _HANDLERS.get(inst)
        if handler is None:
            if pid == BROADCAST_ID:
                return [], False
            return [_Reply(s, build_status(s.id, s.error_byte(ErrorCode.INSTRUCTION)))
                    for s in targets if s.status_return_level >= 2], False
        return handler(self, pkt, targets, p, now)

    @staticmethod
    def _status(s: EmulatedServo, err: int, data: bytes = b"", level: int = 2) -> list[_Reply]:
        if s.status_return_level < level:
            return []
        return [_Reply(s, build_status(s.id, s.error_byte(err), data))]

    def _ping(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
              now: float) -> tuple[list[_Reply], bool]:
        ordered = sorted(targets, key=lambda s: s.id)
        return [_Reply(s, build_status(s.id, s.error_byte(), s.ping_data()))
                for s in ordered], False

    def _read(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
              now: float) -> tuple[list[_Reply], bool]:
        if pkt.id == BROADCAST_ID:
            return [], False
        out: list[_Reply] = []
        for s in targets:
            if len(p) != 4:
                out += self._status(s, ErrorCode.DATA_LENGTH, level=1)
                continue
            s.update(now)
            err, data = s.read(p[0] | p[1] << 8, p[2] | p[3] << 8)
            out += self._status(s, err, data, level=1)
        return out, False

    def _write_inst(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
                    now: float) -> tuple[list[_Reply], bool]:
        out: list[_Reply] = []
        for s in targets:
            reply_id = s.id  # an ID write answers from the old ID
            level = s.status_return_level  # the level the instruction arrived under
            err = ErrorCode.DATA_LENGTH if len(p) < 3 else s.write(p[0] | p[1] << 8,
                                                                    bytes(p[2:]), now)
            if pkt.id != BROADCAST_ID and level >= 2:
                out.append(_Reply(s, build_status(reply_id, s.error_byte(err))))
        return out, False

    def _reg_write(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
                   now: float) -> tuple[list[_Reply], bool]:
        out: list[_Reply] = []
        for s in targets:
            err = ErrorCode.DATA_LENGTH if len(p) < 3 else s.reg_write(p[0] | p[1] << 8,
                                                                        bytes(p[2:]))
            if pkt.id != BROADCAST_ID:
                out += self._status(s, err)
        return out, False

    def _action(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
                now: float) -> tuple[list[_Reply], bool]:
        out: list[_Reply] = []
        for s in targets:
            err = s.action(now)
            if pkt.id != BROADCAST_ID:
                out += self._status(s, err)
        return out, False

    def _reboot(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
                now: float) -> tuple[list[_Reply], bool]:
        out: list[_Reply] = []
        for s in targets:
            if pkt.id != BROADCAST_ID:
                out += self._status(s, 0)
            s.update(now)  # goal := present, where the horn is now
            s.reboot()
        return out, False

    def _factory_reset(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
                       now: float) -> tuple[list[_Reply], bool]:
        out: list[_Reply] = []
        for s in targets:
            if len(p) != 1:
                out += self._status(s, ErrorCode.DATA_LENGTH)
                continue
            if pkt.id == BROADCAST_ID and p[0] == 0xFF:
                continue  # a broadcast reset of everything (IDs too) is refused by the servos
            reply_id = s.id
            s.update(now)
            err = s.factory_reset(p[0])
            if pkt.id != BROADCAST_ID and s.status_return_level >= 2:
                out.append(_Reply(s, build_status(reply_id, s.error_byte(err))))
        return out, False

    def _clear(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
               now: float) -> tuple[list[_Reply], bool]:
        out: list[_Reply] = []
        for s in targets:
            err = s.clear(bytes(p), now)
            if pkt.id != BROADCAST_ID:
                out += self._status(s, err)
        return out, False

    def _sync_read(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
                   now: float) -> tuple[list[_Reply], bool]:
        fast = pkt.instruction == Instruction.FAST_SYNC_READ
        if pkt.id != BROADCAST_ID or len(p) < 5:
            return [], fast
        address, length = p[0] | p[1] << 8, p[2] | p[3] << 8
        by_id = {s.id: s for s in targets}
        return self._read_list([(by_id.get(i), address, length) for i in p[4:]], fast,
                               now), fast

    def _bulk_read(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
                   now: float) -> tuple[list[_Reply], bool]:
        fast = pkt.instruction == Instruction.FAST_BULK_READ
        if pkt.id != BROADCAST_ID or len(p) < 5 or len(p) % 5:
            return [], fast
        by_id = {s.id: s for s in targets}
        items = [(by_id.get(p[k]), p[k + 1] | p[k + 2] << 8, p[k + 3] | p[k + 4] << 8)
                 for k in range(0, len(p), 5)]
        return self._read_list(items, fast, now), fast

    def _read_list(self, items: list[tuple[EmulatedServo | None, int, int]],
                   fast: bool, now: float) -> list[_Reply]:
        """Replies for sync/bulk reads, in list order; a fast read is one packet in pieces."""
        out: list[_Reply] = []
        if not fast:
            for s, address, length in items:
                if s is None:
                    continue
                s.update(now)
                err, data = s.read(address, length)
                out += self._status(s, err, data, level=1)
            return out
        # One packet whose length covers every listed servo; each servo sends its slot after the
        # previous one, so a servo that does not answer cuts the packet short there.
        segments: list[tuple[EmulatedServo | None, int, int, bytes]] = []
        for s, address, length in items:
            slot = None if s is None else s.read_slot(address, length, now)
            if slot is None:
                segments.append((None, 0, 0, bytes(length)))
            else:
                segments.append((s, *slot))
        if segments[0][0] is None:
            return []
        whole = build_fast_status([(e, i, d) for _s, e, i, d in segments])
        if not self._rate_faults_on and all(seg[0] is not None for seg in segments):
            # Every servo answers and no fault can touch a piece: one item, same timing.
            delays = sum(seg[0].return_delay_s for seg in segments if seg[0] is not None)
            return [_Reply(segments[0][0], whole, delays, len(segments))]
        pieces: list[_Reply] = []
        pos = 8  # after FF FF FD 00 FE LEN_L LEN_H 55
        for k, (s, _e, _i, d) in enumerate(segments):
            seg_len = 2 + len(d) + 2
            start = 0 if k == 0 else pos
            end = pos + seg_len if k < len(segments) - 1 else len(whole)
            pieces.append(_Reply(s, whole[start:end]))
            pos += seg_len
        return pieces

    def _sync_write(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
                    now: float) -> tuple[list[_Reply], bool]:
        if pkt.id != BROADCAST_ID or len(p) < 4:
            return [], False
        address, length = p[0] | p[1] << 8, p[2] | p[3] << 8
        if length == 0 or (len(p) - 4) % (length + 1):
            return [], False
        by_id = {s.id: s for s in targets}
        for k in range(4, len(p), length + 1):
            s = by_id.get(p[k])
            if s is not None:
                s.write(address, p[k + 1:k + 1 + length], now)
        return [], False

    def _bulk_write(self, pkt: Packet, targets: list[EmulatedServo], p: bytes,
                    now: float) -> tuple[list[_Reply], bool]:
        if pkt.id != BROADCAST_ID:
            return [], False
        by_id = {s.id: s for s in targets}
        k = 0
        while k + 5 <= len(p):
            sid, address, length = p[k], p[k + 1] | p[k + 2] << 8, p[k + 3] | p[k + 4] << 8
            data = bytes(p[k + 5:k + 5 + length])
            k += 5 + length
            s = by_id.get(sid)
            if s is not None and len(data) == length:
                s.write(address, data, now)
        return [], False


_Handler = Callable[[EmulatedBus, Packet, list[EmulatedServo], bytes, float],
                    tuple[list[_Reply], bool]]
_HANDLERS: dict[int, _Handler] = {
    Instruction.PING: EmulatedBus._ping,
    Instruction.READ: EmulatedBus._read,
    Instruction.WRITE: EmulatedBus._write_inst,
    Instruction.REG_WRITE: EmulatedBus._reg_write,
    Instruction.ACTION: EmulatedBus._action,
    Instruction.REBOOT: EmulatedBus._reboot,
    Instruction.FACTORY_RESET: EmulatedBus._factory_reset,
    Instruction.CLEAR: EmulatedBus._clear,
    Instruction.SYNC_READ: EmulatedBus._sync_read,
    Instruction.FAST_SYNC_READ: EmulatedBus._sync_read,
    Instruction.BULK_READ: EmulatedBus._bulk_read,
    Instruction.FAST_BULK_READ: EmulatedBus._bulk_read,
    Instruction.SYNC_WRITE: EmulatedBus._sync_write,
    Instruction.BULK_WRITE: EmulatedBus._bulk_write,
}
