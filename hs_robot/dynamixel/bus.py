"""One Dynamixel bus: a serial port, its packet handler and the servos on it (Protocol 2.0).

Registers are addressed by *name* through the servos' control tables
(:mod:`hs_robot.dynamixel.tables`); nothing here spells an address. Values cross this module as
register values: signed registers are sign-extended on read and two's-complemented on write.

Group reads (sync read, fast sync read) and group writes are framed by our own protocol module
and sent through the SDK's port (:mod:`~hs_robot.dynamixel.reading`); single-servo access (ping,
read, write, reboot) goes through the SDK's packet handler. Reads never return a silent zero:
every group read checks each servo's reply, retries a bounded number of times, and then raises
:class:`~hs_robot.errors.HardwareFaultError` naming the bus, the IDs and what went wrong.

An adapter that disappears (unplugged, or the emulator behind a pseudo-terminal stopped) makes
the port raise ``OSError`` or ``termios.error`` (not an ``OSError``): either becomes a
:class:`~hs_robot.errors.HardwareFaultError` naming the bus and the port and saying that the
adapter stopped answering, and every later call on that bus fails the same way at once.

A :class:`DynamixelBus` is not thread-safe (the SDK's ``port.is_using`` flag is not a lock):
call it from one thread at a time. The backend runs connect and the safe stop on a worker thread
per bus and the control cycle in its caller's thread, never both at once.
"""

from __future__ import annotations

import logging
import os
import select
import struct
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hs_robot.dynamixel.config import BusConfig, ServoConfig
from hs_robot.dynamixel.latency import packet_timeout_s
from hs_robot.dynamixel.protocol import (
    ALERT_BIT,
    BROADCAST_ID,
    Instruction,
    PacketParser,
    build_instruction,
)
from hs_robot.dynamixel.reading import (
    PortLost,
    ReadPlan,
    ReplyCollector,
    plan_read,
    wait_for_replies,
)
from hs_robot.dynamixel.sdk import (
    COMM_PORT_BUSY,
    COMM_SUCCESS,
    COMM_TX_FAIL,
    PacketHandler,
    PortHandler,
    Sdk,
    load_sdk,
)
from hs_robot.dynamixel.tables import ControlTable, Register, table_for_model_number
from hs_robot.errors import BackendError, ConfigError, HardwareFaultError

try:  # termios.error is what tcflush/tcgetattr raise on a vanished device; POSIX only
    import termios

    PORT_ERRORS: tuple[type[BaseException], ...] = (OSError, termios.error)
except ImportError:  # pragma: no cover - not POSIX
    PORT_ERRORS = (OSError,)

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 2.0
#: Extra attempts after a failed read before it counts as a fault, and the most allowed (every
#: retry of a silent servo costs a packet timeout).
DEFAULT_RETRIES = 3
MAX_RETRIES = 20
#: Blocking read timeout given to the serial port [s]: the SDK's receive loop then sleeps in
#: ``select`` between bytes instead of spinning (its own packet timeout still applies).
READ_BLOCK_S = 0.001
#: Longest time spent draining late bytes after a failed exchange [s], and the longest quiet
#: interval that ends a drain [s]: retries must fit well inside a 100 ms Bus Watchdog.
_DRAIN_MAX_S = 0.03
_DRAIN_QUIET_MAX_S = 0.005


@dataclass
class BusStats:
    """Counts kept by one bus over its life.

    Attributes:
        reads: group reads attempted (each counts once however often it was retried).
        read_retries: extra attempts made after a failed group read.
        read_failures: group reads that still failed after every retry.
        writes: group writes sent.
        write_failures: group writes the port refused.
        last_error: the SDK's text for the most recent failed attempt ("" if none).
    """

    reads: int = 0
    read_retries: int = 0
    read_failures: int = 0
    writes: int = 0
    write_failures: int = 0
    last_error: str = ""

    def as_dict(self) -> dict[str, Any]:
        """The counts as a JSON-ready dict (one key per attribute)."""
        return {
            "reads": self.reads,
            "read_retries": self.read_retries,
            "read_failures": self.read_failures,
            "writes": self.writes,
            "write_failures": self.write_failures,
            "last_error": self.last_error,
        }


#: struct codes of an unsigned register value by size [bytes].
_UNSIGNED = {1: "B", 2: "H", 4: "I"}


@dataclass(frozen=True)
class _WritePlan:
    """A sync write of one register to a fixed list of servos, compiled once.

    Attributes:
        address, size: the register [bytes].
        mask: ``Register.encode`` as a mask (two's complement of signed values).
        params: packs ``address, size, (ID, value) * N`` into the instruction's parameters.
    """

    address: int
    size: int
    mask: int
    params: struct.Struct

    @classmethod
    def compile(cls, reg: Register, n: int) -> _WritePlan:
        """The plan for ``n`` servos."""
        return cls(reg.address, reg.size, (1 << (8 * reg.size)) - 1,
                   struct.Struct("<HH" + ("B" + _UNSIGNED[reg.size]) * n))


@dataclass(frozen=True)
class PingReply:
    """What one servo answered to a ping: model number and firmware version (None if unread)."""

    id: int
    model_number: int
    firmware_version: int | None = None

    @property
    def model(self) -> str | None:
        """Model name from the control tables, or None for a model without a table."""
        t = table_for_model_number(self.model_number)
        return None if t is None else t.model


@dataclass
class PendingRead:
    """A group read whose instruction is on the wire, waiting for its replies.

    The replies are collected by :func:`~hs_robot.dynamixel.reading.wait_for_replies`, then
    :meth:`DynamixelBus.finish_read` decodes them (retrying if they failed).
    """

    plan: ReadPlan
    collector: ReplyCollector
    fd: int
    deadline: float
    #: The OS error that ended the wait (the adapter is gone), else None.
    lost: BaseException | None = None


class DynamixelBus:
    """One serial bus and the servos configured on it.

    Args:
        config: port and baud rate.
        servos: the servos expected on this bus (their control tables give register layouts).
        sdk: SDK constructors (default: the installed ``dynamixel_sdk``).
        retries: extra attempts after a failed read, in [0, :data:`MAX_RETRIES`].

    Attributes:
        latency_ms: the USB latency timer [ms] the packet timeouts of this bus's group reads
            assume (None: what the SDK assumes, see :mod:`~hs_robot.dynamixel.latency`).
        lost: the fault once the adapter stopped answering, else None.
    """

    def __init__(
        self,
        config: BusConfig,
        servos: Sequence[ServoConfig],
        sdk: Sdk | None = None,
        *,
        retries: int = DEFAULT_RETRIES,
    ) -> None:
        if isinstance(retries, bool) or not isinstance(retries, int) or not (
                0 <= retries <= MAX_RETRIES):
            raise ConfigError(f"bus {config.name}", "retries",
                              f"must be an integer in [0, {MAX_RETRIES}], got {retries!r}")
        self.config = config
        self.name = config.name
        self.servos: dict[int, ServoConfig] = {}
        for s in servos:
            if s.id in self.servos:
                raise BackendError(f"bus {self.name}: ID {s.id} configured twice "
                                   f"({self.servos[s.id].joint}, {s.joint})")
            self.servos[s.id] = s
        self.retries = retries
        self.stats = BusStats()
        self.latency_ms: float | None = None
        self.lost: HardwareFaultError | None = None
        self._sdk = sdk
        self._port: PortHandler | None = None
        self._ph: PacketHandler | None = None
        self._fd = -1
        # True while nothing but our own group reads has used the port since one of them
        # ended with every byte consumed: the input is then known empty, and the next read
        # skips the flush (a syscall per bus per cycle).
        self._input_clean = False
        self._tables: dict[int, ControlTable] = {i: s.table for i, s in self.servos.items()}
        self._read_plans: dict[tuple[bool, tuple[tuple[int, tuple[str, ...]], ...]],
                               ReadPlan] = {}
        # (register name, IDs) -> the register, for sync writes already validated.
        self._write_plans: dict[tuple[str, tuple[int, ...]], _WritePlan] = {}

    # -- port ------------------------------------------------------------------------------

    @property
    def port_name(self) -> str:
        """The serial port's device path, as configured."""
        return self.config.port

    @property
    def baud(self) -> int:
        """The configured baud rate [bit/s]."""
        return self.config.baud

    @property
    def is_open(self) -> bool:
        """Whether :meth:`open` succeeded and :meth:`close` has not been called since."""
        return self._port is not None

    @property
    def sdk(self) -> Sdk:
        """The SDK constructors in use (the installed ``dynamixel_sdk`` unless injected)."""
        if self._sdk is None:
            self._sdk = load_sdk()
        return self._sdk

    def open(self) -> None:
        """Open the port at the configured baud rate.

        Raises:
            BackendError: the port cannot be opened or the SDK refuses the baud rate. There is
                no fallback: a bridge that drives real servos must fail loudly.
        """
        if self._port is not None:
            return
        port = self.sdk.port_handler(self.port_name)
        try:
            if not port.openPort():
                raise BackendError(f"bus {self.name}: cannot open {self.port_name}")
        except PORT_ERRORS as exc:  # serial.SerialException derives from OSError
            raise BackendError(f"bus {self.name}: cannot open {self.port_name}: {exc}") from None
        try:
            if not port.setBaudRate(self.baud):
                raise BackendError(
                    f"bus {self.name}: dynamixel-sdk cannot set {self.baud} bit/s on "
                    f"{self.port_name} (it supports up to 4 Mbit/s)"
                )
            # setBaudRate re-creates the pyserial port with timeout=0; block briefly instead.
            port.ser.timeout = READ_BLOCK_S
            fd = port.ser.fileno()
        except PORT_ERRORS as exc:
            port.closePort()
            raise BackendError(f"bus {self.name}: cannot set {self.baud} bit/s on "
                               f"{self.port_name}: {exc}") from None
        except BackendError:
            port.closePort()
            raise
        self._port = port
        self._fd = fd
        self._ph = self.sdk.packet_handler(PROTOCOL_VERSION)
        self.lost = None
        self._read_plans.clear()
        self._write_plans.clear()

    def close(self) -> None:
        """Close the port. Safe to call twice."""
        port, self._port = self._port, None
        self._ph = None
        self._fd = -1
        self._read_plans.clear()
        self._write_plans.clear()
        if port is not None:
            try:
                port.closePort()
            except PORT_ERRORS as exc:
                log.warning("bus %s: closing %s: %s", self.name, self.port_name, exc)

    def release_port(self) -> None:
        """Clear the SDK's busy flag, which an exception inside a packet exchange leaves set.

        Otherwise every later call would fail with "port is in use".
        """
        if self._port is not None:
            self._port.is_using = False

    def adapter_lost(self, what: str, exc: BaseException) -> HardwareFaultError:
        """The fault for a port that raised an OS-level error, remembered for later calls.

        Every later call on this bus then fails the same way at once (a vanished adapter does
        not come back).

        Args:
            what: the operation that failed, for the message.
            exc: the error the port raised.

        Returns:
            The bus's :attr:`lost` fault (the first one, if the adapter was already lost).
        """
        if self.lost is None:
            detail = _os_error_text(exc)
            self.lost = HardwareFaultError(
                f"{self._where()}: the adapter stopped answering ({what}: {detail}); check its "
                "USB cable and power")
            self.release_port()
        return self.lost

    def drain(self) -> int:
        """Discard bytes that arrive late, until the line has been quiet for a while.

        After a timed-out exchange the servo's reply may still be on its way; if it stayed in the
        input buffer, the next read of the same IDs would take it for its own (the SDK checks
        the replying ID, not the length or the request). Returns the bytes discarded.
        """
        port, _ = self._require()
        quiet = min(2e-3 * self._latency_ms() + 1e-3, _DRAIN_QUIET_MAX_S)
        start = last = time.monotonic()
        dropped = 0
        try:
            while True:
                now = time.monotonic()
                if now - start > _DRAIN_MAX_S:
                    break
                n = port.getBytesAvailable()
                if n:
                    dropped += len(port.readPort(n))
                    last = now
                elif now - last >= quiet:
                    break
                else:
                    time.sleep(2e-4)
        except PORT_ERRORS as exc:
            raise self.adapter_lost("draining the input", exc) from None
        if dropped:
            log.debug("%s: drained %d late bytes", self._where(), dropped)
        return dropped

    def _require(self, *, sdk_call: bool = True) -> tuple[PortHandler, PacketHandler]:
        """The open port and packet handler; raises if the bus is closed or lost.

        ``sdk_call``: the caller is about to exchange packets through the SDK (which may leave
        bytes behind: the next group read flushes).
        """
        if self.lost is not None:
            raise self.lost
        if sdk_call:
            self._input_clean = False
        if self._port is None or self._ph is None:
            raise BackendError(f"bus {self.name}: port {self.port_name} is not open")
        return self._port, self._ph

    def _where(self) -> str:
        return f"bus {self.name} ({self.port_name})"

    def _latency_ms(self) -> float:
        return self.sdk.get_latency_timer() if self.latency_ms is None else self.latency_ms

    def comm_text(self, result: int, error: int = 0) -> str:
        """The SDK's text for a communication result and a status error byte."""
        _, ph = self._require(sdk_call=False)
        parts = []
        if result != COMM_SUCCESS:
            parts.append(ph.getTxRxResult(result))
        if error:
            parts.append(ph.getRxPacketError(error))
        return " ".join(parts) or "ok"

    # -- register lookup -------------------------------------------------------------------

    def table(self, dxl_id: int) -> ControlTable:
        """The control table of a configured servo (or one learnt from a ping)."""
        try:
            return self._tables[dxl_id]
        except KeyError:
            raise BackendError(f"{self._where()}: no control table known for ID {dxl_id}; "
                               "ping it first") from None

    def learn_model(self, dxl_id: int, model_number: int) -> ControlTable | None:
        """Remember the control table for an unconfigured ID (scan); None for unknown models."""
        t = table_for_model_number(model_number)
        if t is not None and dxl_id not in self.servos:
            self._tables[dxl_id] = t
        return t

    def register(self, dxl_id: int, name: str) -> Register:
        """The register ``name`` in the control table of servo ``dxl_id``."""
        return self.table(dxl_id)[name]

    # -- single-servo access ---------------------------------------------------------------

    def try_ping(self, dxl_id: int) -> tuple[int | None, str]:
        """(model number or None, SDK text) for one ping attempt; never raises on silence."""
        port, ph = self._require()
        try:
            model, result, error = ph.ping(port, dxl_id)
        except PORT_ERRORS as exc:
            raise self.adapter_lost(f"ping ID {dxl_id}", exc) from None
        if result != COMM_SUCCESS:
            return None, self.comm_text(result)
        return model, self.comm_text(result, error & ~ALERT_BIT)

    def ping(self, dxl_id: int) -> int:
        """Model number of a servo, retrying; HardwareFaultError if it never answers."""
        text = ""
        for _ in range(self.retries + 1):
            model, text = self.try_ping(dxl_id)
            if model is not None:
                return model
        raise HardwareFaultError(f"{self._where()}: ID {dxl_id} does not answer a ping: {text}")

    def reply_time_s(self, dxl_id: int, timeout_s: float) -> float | None:
        """How long one ping of ``dxl_id`` takes to be answered [s], from write to full reply.

        Waits up to ``timeout_s``; returns None when no valid reply came. Framed and timed here
        rather than by the SDK, whose timeout would be the one being found out (see
        :func:`~hs_robot.dynamixel.latency.measured_latency_ms`).
        """
        port, _ = self._require()
        packet = build_instruction(dxl_id, Instruction.PING)
        parser = PacketParser()
        try:
            port.clearPort()
            t0 = time.monotonic()
            self._send(packet, f"ping ID {dxl_id}")
            # select and read as the group reads do: pyserial's read would wait out its own
            # timeout after the reply and add up to READ_BLOCK_S to the time measured.
            while (left := t0 + timeout_s - time.monotonic()) > 0:
                if not select.select([self._fd], [], [], left)[0]:
                    break
                try:
                    data = os.read(self._fd, 4096)
                except BlockingIOError:
                    continue
                if not data:
                    raise OSError("the device is readable but returned no data")
                for pkt in parser.feed(data):
                    if pkt.is_status and pkt.id == dxl_id and pkt.crc_ok:
                        return time.monotonic() - t0
        except PORT_ERRORS as exc:
            raise self.adapter_lost(f"ping ID {dxl_id}", exc) from None
        return None

    def broadcast_ping(self) -> dict[int, PingReply]:
        """Every servo that answers a broadcast ping at this baud rate: {id: reply}."""
        port, ph = self._require()
        try:
            found, result = ph.broadcastPing(port)
        except PORT_ERRORS as exc:
            raise self.adapter_lost("broadcast ping", exc) from None
        if result != COMM_SUCCESS and not found:
            return {}
        return {i: PingReply(i, v[0], v[1]) for i, v in sorted(found.items())}

    def read_raw(self, dxl_id: int, address: int, size: int) -> int:
        """Unsigned little-endian value at an address, retrying; raise after the last try."""
        port, ph = self._require()
        text = ""
        for attempt in range(self.retries + 1):
            try:
                data, result, error = ph.readTxRx(port, dxl_id, address, size)
            except PORT_ERRORS as exc:
                raise self.adapter_lost(f"read ID {dxl_id}", exc) from None
            if result == COMM_SUCCESS and len(data) == size and not error & ~ALERT_BIT:
                return int.from_bytes(bytes(data), "little")
            text = self.comm_text(result, error)
            if attempt < self.retries:
                log.debug("%s: read ID %d @%d failed (%s), retrying", self._where(), dxl_id,
                          address, text)
                if result != COMM_SUCCESS:
                    self.drain()
        raise HardwareFaultError(
            f"{self._where()}: reading {size} bytes at {address} from ID {dxl_id} failed after "
            f"{self.retries + 1} attempts: {text}"
        )

    def read(self, dxl_id: int, name: str) -> int:
        """A register value by name (sign-extended where the register is signed)."""
        reg = self.register(dxl_id, name)
        return reg.decode(self.read_raw(dxl_id, reg.address, reg.size))

    def read_registers(self, dxl_id: int, names: Sequence[str]) -> dict[str, int]:
        """Several registers of one servo with one read of the address range covering them.

        Per-servo reads are slower than a sync read but each has its own packet timeout, so
        they also work on servos still at the factory Return Delay Time (0.5 ms per reply)
        before the config's return delay has been written.
        """
        regs = [self.register(dxl_id, n) for n in names]
        start, length = self.span({dxl_id: regs})
        raw = self.read_raw(dxl_id, start, length).to_bytes(length, "little")
        return {r.name: r.decode(int.from_bytes(raw[r.address - start:r.end - start], "little"))
                for r in regs}

    def write(self, dxl_id: int, name: str, value: int) -> None:
        """Write a register by name and check the status packet.

        Raises:
            BackendError: the register is read-only.
            HardwareFaultError: no status packet after every retry, or the servo refused the
                value (e.g. EEPROM with torque on: access error; out of range: data range error;
                beyond a limit register: data limit error).
        """
        reg = self.register(dxl_id, name)
        if not reg.writable:
            raise BackendError(f"{self._where()}: register {name} is read-only")
        port, ph = self._require()
        raw = reg.encode(int(value))
        data = list(raw.to_bytes(reg.size, "little"))
        text = ""
        for _ in range(self.retries + 1):
            try:
                result, error = ph.writeTxRx(port, dxl_id, reg.address, reg.size, data)
            except PORT_ERRORS as exc:
                raise self.adapter_lost(f"write ID {dxl_id}", exc) from None
            if result == COMM_SUCCESS and not error & ~ALERT_BIT:
                return
            text = self.comm_text(result, error)
            if result == COMM_SUCCESS:
                break  # the servo answered and refused: retrying would not change its mind
            self.drain()
        raise HardwareFaultError(
            f"{self._where()}: writing {name} = {value} to ID {dxl_id} failed: {text}"
        )

    def reboot(self, dxl_id: int) -> None:
        """Reboot one servo (clears a latched hardware error; torque comes back off)."""
        port, ph = self._require()
        try:
            result, error = ph.reboot(port, dxl_id)
        except PORT_ERRORS as exc:
            raise self.adapter_lost(f"reboot ID {dxl_id}", exc) from None
        if result != COMM_SUCCESS:
            raise HardwareFaultError(f"{self._where()}: reboot ID {dxl_id}: "
                                     f"{self.comm_text(result, error)}")

    # -- group access ----------------------------------------------------------------------

    def span(self, regs: Mapping[int, Sequence[Register]]) -> tuple[int, int]:
        """(start address, length) covering every listed register of every servo."""
        all_regs = [r for rs in regs.values() for r in rs]
        if not all_regs:
            raise ValueError("no registers to read")
        start = min(r.address for r in all_regs)
        end = max(r.end for r in all_regs)
        return start, end - start

    def read_plan(self, regs: Mapping[int, Sequence[Register]], *,
                  fast: bool = False) -> ReadPlan:
        """The compiled group read of ``regs`` (cached per register layout and read mode)."""
        key = (fast, tuple((i, tuple(r.name for r in rs)) for i, rs in regs.items()))
        plan = self._read_plans.get(key)
        if plan is None:
            plan = self._read_plans[key] = plan_read(regs, fast)
        return plan

    def sync_read(
        self,
        regs: Mapping[int, Sequence[Register]],
        *,
        fast: bool = False,
    ) -> dict[int, dict[str, int]]:
        """Read registers from several servos with one (fast) sync read, retrying.

        Args:
            regs: {id: registers to read from it}; one contiguous address range covering all of
                them is read from every servo (so models may differ where the layout agrees).
            fast: use Fast Sync Read (one status packet for all servos; needs firmware support).

        Returns:
            {id: {register name: value}}, every requested ID and register present.

        Raises:
            HardwareFaultError: a reply was still missing or corrupt after every retry. The
                message names the bus, the IDs that did not answer a follow-up ping, and what
                went wrong; or the adapter stopped answering.
        """
        pending = self.send_read(self.read_plan(regs, fast=fast))
        wait(pending)
        return self.finish_read(pending)

    def send_read(self, plan: ReadPlan) -> PendingRead:
        """Put a group read's instruction on the wire, flushing the port's input first.

        The flush is what the SDK does too (skipped when the input is known empty).
        :func:`wait` (or :func:`wait_for_replies` for several buses) then collects the replies
        and :meth:`finish_read` decodes them.
        """
        port, _ = self._require(sdk_call=False)
        packet = plan.instruction
        if port.is_using:
            raise HardwareFaultError(f"{self._where()}: {plan.kind}: the port is in use")
        if not self._input_clean:
            try:
                port.clearPort()  # a stale reply must not pass for this one
            except PORT_ERRORS as exc:
                raise self.adapter_lost(plan.kind, exc) from None
        self._input_clean = False
        written = self._send(packet, plan.kind)
        collector = ReplyCollector(plan)
        if written != len(packet):
            collector.done = True
            collector.error = f"the port took {written} of {len(packet)} bytes"
        delay = sum(s.return_delay_s for i in plan.ids if (s := self.servos.get(i)) is not None)
        timeout = packet_timeout_s(len(packet) + plan.reply_bytes, self.baud,
                                   self._latency_ms(), delay)
        return PendingRead(plan, collector, self._fd, time.monotonic() + timeout)

    def _send(self, packet: bytes, what: str) -> int:
        """Write a packet to the port; the bytes written.

        Straight to the port's descriptor: the SDK's ``writePort`` (pyserial's ``write``)
        adds a ``select`` for writability to every packet. Only when the driver takes part of
        it (its buffer full) does the rest go through ``writePort``, which blocks until sent.
        """
        port, _ = self._require(sdk_call=False)
        try:
            try:
                n = os.write(self._fd, packet)
            except BlockingIOError:
                n = 0
            if n < len(packet):
                n += port.writePort(packet[n:])
        except PORT_ERRORS as exc:
            raise self.adapter_lost(what, exc) from None
        return n

    def finish_read(self, pending: PendingRead) -> dict[int, dict[str, int]]:
        """The values of a read :meth:`send_read` started, retrying it alone if it failed.

        Raises:
            HardwareFaultError: as :meth:`sync_read`.
        """
        if pending.lost is not None:
            raise self.adapter_lost(pending.plan.kind, pending.lost)
        self.stats.reads += 1
        collector = pending.collector
        attempt = 0
        while True:
            if collector.done and not collector.error:
                self._input_clean = collector.exact
                return collector.values
            self.stats.last_error = collector.error
            if attempt == self.retries:
                break
            attempt += 1
            self.stats.read_retries += 1
            log.debug("%s: %s failed (%s), retrying", self._where(), pending.plan.kind,
                      collector.error)
            self.drain()
            pending = self.send_read(pending.plan)
            wait(pending)
            if pending.lost is not None:
                raise self.adapter_lost(pending.plan.kind, pending.lost)
            collector = pending.collector
        self.stats.read_failures += 1
        plan = pending.plan
        ids = list(plan.ids)
        silent = self.silent_ids(ids)
        who = (f"IDs {silent} do not answer" if silent
               else f"IDs {ids} answer single pings but not the group read")
        raise HardwareFaultError(
            f"{self._where()}: {plan.kind} of {plan.length} bytes at {plan.start} from IDs {ids} "
            f"failed after {self.retries + 1} attempts ({who}): {collector.error}"
        )

    def silent_ids(self, ids: Sequence[int]) -> list[int]:
        """The IDs among ``ids`` that answer none of ``retries + 1`` pings (diagnosis)."""
        silent = []
        for i in ids:
            for _ in range(self.retries + 1):
                if self.try_ping(i)[0] is not None:
                    break
            else:
                silent.append(i)
        return silent

    def sync_read_register(self, name: str, ids: Sequence[int], *,
                           fast: bool = False) -> dict[int, int]:
        """One named register from several servos: {id: value}."""
        out = self.sync_read({i: (self.register(i, name),) for i in ids}, fast=fast)
        return {i: v[name] for i, v in out.items()}

    def sync_write(self, name: str, values: Mapping[int, int]) -> None:
        """Write one named register on several servos with one sync write (no replies).

        Every servo's register must sit at the same address with the same size. The packet is
        the one the SDK's ``GroupSyncWrite`` sends, byte for byte, built here by
        :mod:`~hs_robot.dynamixel.protocol` and written to the SDK's port (busy check, length
        checked; the input is flushed before the next read instead, which is where a stale
        byte would matter): this runs for every bus every cycle, and the SDK's per-byte
        stuffing and CRC loops cost ~25 us more per packet (two buses: 2.4 % of the loop
        rate). Where a value's bytes hold ``FF FF FD``
        the packet is stuffed as Protocol 2.0 requires (dynamixel-sdk 4.1.0 sends it
        unstuffed: its ``txPacket`` ignores what ``addStuffing`` returns).

        Raises:
            BackendError: the layouts differ between the servos' models.
            HardwareFaultError: the port refused the packet, or the adapter stopped answering.
        """
        if values:
            self.send_sync_write(name, tuple(values), self.sync_write_packet(name, values))

    def sync_write_packet(self, name: str, values: Mapping[int, int]) -> bytes:
        """The sync write :meth:`sync_write` sends for ``values`` (not empty), not yet sent.

        A cycle builds every bus's packet first and then writes them back to back
        (:func:`~hs_robot.dynamixel.cycle.write_all_goals`), so no bus's goals wait for
        another's encoding.

        Raises:
            BackendError: the layouts differ between the servos' models, or the register is
                read-only.
        """
        ids = tuple(values)
        plan = self._write_plans.get((name, ids))
        if plan is None:  # checked and compiled once per register and ID list
            regs = [self.register(i, name) for i in ids]
            reg = regs[0]
            if any(r.address != reg.address or r.size != reg.size for r in regs):
                raise BackendError(f"{self._where()}: {name} sits at different addresses on "
                                   f"IDs {list(ids)}; cannot sync write")
            if not reg.writable:
                raise BackendError(f"{self._where()}: register {name} is read-only")
            plan = self._write_plans[(name, ids)] = _WritePlan.compile(reg, len(ids))
        # One struct call packs the parameters (a goal write is on every cycle's critical path);
        # ``& mask`` is Register.encode (two's complement of a signed value).
        mask = plan.mask
        args = [plan.address, plan.size]
        for i, v in values.items():
            args += (i, int(v) & mask)
        return build_instruction(BROADCAST_ID, Instruction.SYNC_WRITE, plan.params.pack(*args))

    def send_sync_write(self, name: str, ids: Sequence[int], packet: bytes) -> None:
        """Write a packet of :meth:`sync_write_packet` to the port (no replies).

        Raises:
            HardwareFaultError: the port refused the packet, or the adapter stopped answering.
        """
        port, _ = self._require(sdk_call=False)
        self.stats.writes += 1
        if port.is_using:
            result = COMM_PORT_BUSY
        else:
            try:
                written = self._send(packet, f"sync write of {name}")
            except HardwareFaultError:
                self.stats.write_failures += 1
                raise
            result = COMM_SUCCESS if written == len(packet) else COMM_TX_FAIL
        if result != COMM_SUCCESS:
            self.stats.write_failures += 1
            text = self.comm_text(result)
            self.stats.last_error = text
            raise HardwareFaultError(f"{self._where()}: sync write of {name} to IDs {list(ids)} "
                                     f"failed: {text}")


def _os_error_text(exc: BaseException) -> str:
    """``Input/output error`` for OSError(5, ...) and termios.error(5, ...) alike."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    if len(exc.args) == 2 and isinstance(exc.args[1], str):  # termios.error(errno, text)
        return exc.args[1]
    return str(exc) or type(exc).__name__


def wait(*pending: PendingRead) -> None:
    """Collect the replies of group reads in flight, on one bus or several at once.

    One ``select`` in this thread serves every port; a port that fails marks its read ``lost``
    and the others are still collected.
    """
    left = list(pending)
    while left:
        try:
            wait_for_replies([(p.fd, p.collector, p.deadline) for p in left])
            return
        except PortLost as exc:
            gone = left.pop(exc.index)
            gone.lost = exc.error
            gone.collector.done = True


__all__ = [
    "DEFAULT_RETRIES",
    "MAX_RETRIES",
    "PORT_ERRORS",
    "READ_BLOCK_S",
    "BusStats",
    "DynamixelBus",
    "PendingRead",
    "PingReply",
    "wait",
]
