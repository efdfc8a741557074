"""The ground role of MAVLink FTP as a sans-IO state machine: list a directory, download a file
(burst reads, gaps re-requested), compute a remote CRC-32.

Reference: the MAVLink developer guide, "File Transfer Protocol (FTP)"
(https://mavlink.io/en/services/ftp.html); MAVSDK's ``MavlinkFtpClient`` and QGroundControl's
``FTPManager`` for the client's habits that the guide only sketches.

One operation at a time (``start_*`` raises :class:`FtpBusy` while one runs):

* ``start_list(path)``: ListDirectory from entry 0, then from the count of entries received so
  far, until ``EOF``: :class:`ListComplete` with the entries (skip entries dropped);
* ``start_download(path, burst=True)``: OpenFileRO (its ACK gives the session and the size),
  then BurstReadFile from the first missing byte; data is placed by each packet's ``offset``,
  so lost, duplicated and reordered packets only leave gaps: a gap before data already held
  is re-read with ReadFile, a gap at the end with a new burst; ``EOF`` before the announced
  size ends the file there (ArduPilot announces estimates for its generated files); then
  TerminateSession and :class:`DownloadComplete`. ``burst=False`` reads with ReadFile only.
  A ``NoSessionsAvailable`` (PX4) or ``Fail`` (ArduPilot) answer to the open (a session left
  open by a lost terminate) is followed by one ResetSessions and a new open;
* ``start_crc32(path)``: :class:`Crc32Complete`.

A reply is taken when it answers the request in flight: ACK/NAK with ``req_opcode`` = its
opcode and ``seq_number`` = its + 1 (burst data packets: any sequence number, matched by
session). Without one for ``timeout_s`` the request is re-sent unchanged (the server answers a
repeated request with its stored reply), a stalled burst is resumed from the first gap; after
``retries`` silent timeouts in a row the operation fails with ``ProtocolTimeout``
(:class:`FtpTransferFailed`); a NAK fails it with :class:`FtpError` (except as said above).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Literal

import mavswarm.mavlink.ftp.protocol as p
from mavswarm.mavlink.errors import ProtocolError, ProtocolTimeout
from mavswarm.mavlink.ftp.server import ftp_message
from mavswarm.mavlink.targeting import Address, Message, for_me, source_of, targets_answered_by

Operation = Literal["list", "download", "crc32"]


class FtpError(ProtocolError):
    """The server refused a request with a NAK (``error``: its code, ``errno`` for FAIL_ERRNO)."""

    def __init__(self, opcode: int, error: int, errno: int = 0, path: str = "") -> None:
        self.opcode = opcode
        self.error = error
        self.errno = errno
        self.path = path
        name = p.ERROR_NAMES.get(error, str(error))
        extra = f" (errno {errno})" if error == p.ERR_FAIL_ERRNO else ""
        super().__init__(f"FTP opcode {opcode} for {path!r} refused: {name}{extra}")


class FtpBusy(ProtocolError):
    """``start_*`` while another operation runs (caller misuse)."""


@dataclass(frozen=True)
class FtpClientConfig:
    timeout_s: float = 0.5
    retries: int = 5
    burst: bool = True


@dataclass(frozen=True)
class ListComplete:
    target_system: int
    target_component: int
    path: str
    entries: tuple[p.DirEntry, ...]


@dataclass(frozen=True)
class DownloadComplete:
    target_system: int
    target_component: int
    path: str
    data: bytes


@dataclass(frozen=True)
class Crc32Complete:
    target_system: int
    target_component: int
    path: str
    crc32: int


@dataclass(frozen=True)
class FtpTransferFailed:
    target_system: int
    target_component: int
    operation: Operation
    path: str
    error: ProtocolError


FtpEvent = ListComplete | DownloadComplete | Crc32Complete | FtpTransferFailed


@dataclass
class _Op:
    operation: Operation
    target: Address
    path: str
    burst: bool
    request: p.Payload
    deadline_s: float
    retries_left: int
    entries: list[p.DirEntry] = field(default_factory=list)
    listed: int = 0
    session: int = -1
    size: int = 0
    data: bytearray = field(default_factory=bytearray)
    got: bytearray = field(default_factory=bytearray)
    reset_done: bool = False
    done: bool = False  # download: all data held, the terminate is in flight


class FtpClient:
    """Ground role: one FTP operation at a time against ``target``."""

    def __init__(
        self,
        *,
        system_id: int = 246,
        component_id: int = 190,
        config: FtpClientConfig | None = None,
    ) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.config = config or FtpClientConfig()
        self._op: _Op | None = None
        self._seq = 0
        self._out: list[Message] = []

    # -- starting ------------------------------------------------------------------------

    @property
    def busy(self) -> bool:
        return self._op is not None

    def _start(
        self,
        operation: Operation,
        opcode: int,
        path: str,
        target: Address,
        now_s: float,
        burst: bool,
    ) -> None:
        if self._op is not None:
            raise FtpBusy(f"an FTP {self._op.operation} of {self._op.path!r} is running")
        name = path.encode("utf-8")
        if len(name) >= p.MAX_DATA:
            raise ProtocolError(f"FTP path too long ({len(name)} bytes): {path!r}")
        rq = p.Payload(0, 0, opcode, len(name) + 1, data=name + b"\0")
        self._op = _Op(operation, target, path, burst, rq, now_s, self.config.retries)
        self._send(rq, now_s)

    def start_list(self, path: str, *, target: Address = (1, 1), now_s: float) -> None:
        self._start("list", p.LIST_DIRECTORY, path, target, now_s, False)

    def start_download(
        self, path: str, *, target: Address = (1, 1), now_s: float, burst: bool | None = None
    ) -> None:
        use_burst = self.config.burst if burst is None else burst
        self._start("download", p.OPEN_FILE_RO, path, target, now_s, use_burst)

    def start_crc32(self, path: str, *, target: Address = (1, 1), now_s: float) -> None:
        self._start("crc32", p.CALC_FILE_CRC32, path, target, now_s, False)

    # -- machine interface ---------------------------------------------------------------

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_deadline(self) -> float | None:
        return None if self._op is None else self._op.deadline_s

    def _send(self, rq: p.Payload, now_s: float, *, new: bool = True) -> None:
        op = self._op
        assert op is not None
        if new:
            rq = p.Payload(self._seq, rq.session, rq.opcode, rq.size, 0, 0, rq.offset, rq.data)
            self._seq = (self._seq + 1) & 0xFFFF
        op.request = rq
        op.deadline_s = now_s + self.config.timeout_s
        self._out.append(ftp_message(rq, op.target))

    def tick(self, now_s: float) -> list[FtpEvent]:
        op = self._op
        if op is None or now_s < op.deadline_s:
            return []
        if op.retries_left <= 0:
            if op.done:  # the data is complete; only the terminate's answer went missing
                return self._finish_download(op)
            return self._fail(op, ProtocolTimeout(f"FTP {op.operation} of {op.path!r}"))
        op.retries_left -= 1
        if op.request.opcode == p.BURST_READ_FILE:
            return self._next_read(op, now_s)  # resume from the first gap
        self._send(op.request, now_s, new=False)
        return []

    def handle(self, msg: Message, now_s: float) -> list[FtpEvent]:
        op = self._op
        if op is None or msg.get_type() != "FILE_TRANSFER_PROTOCOL" or not for_me(msg, self):
            return []
        if op.target not in targets_answered_by(source_of(msg)):
            return []
        reply = p.Payload.unpack(bytes(msg.payload))
        if reply.opcode not in (p.ACK, p.NAK):
            return []
        rq = op.request
        if reply.opcode == p.ACK and reply.req_opcode in (p.READ_FILE, p.BURST_READ_FILE):
            if op.operation == "download" and reply.session == op.session and not op.done:
                return self._on_data(op, reply, now_s)
            return []
        if reply.req_opcode != rq.opcode or reply.seq != (rq.seq + 1) & 0xFFFF:
            return []
        op.retries_left = self.config.retries
        if reply.opcode == p.NAK:
            return self._on_nak(op, reply, now_s)
        if op.operation == "list":
            entries = p.decode_entries(reply.data)
            if not entries:
                return self._done(op, ListComplete(*op.target, op.path, tuple(op.entries)))
            op.listed += len(entries)
            op.entries.extend(e for e in entries if e is not None)
            self._send(p.Payload(0, 0, p.LIST_DIRECTORY, rq.size, 0, 0, op.listed, rq.data), now_s)
            return []
        if op.operation == "crc32":
            (crc,) = struct.unpack("<I", (reply.data + bytes(4))[:4])
            return self._done(op, Crc32Complete(*op.target, op.path, crc))
        if rq.opcode == p.OPEN_FILE_RO:
            (size,) = struct.unpack("<I", (reply.data + bytes(4))[:4])
            op.session, op.size = reply.session, size
            op.data, op.got = bytearray(size), bytearray(size)
            return self._next_read(op, now_s)
        if rq.opcode in (p.TERMINATE_SESSION, p.RESET_SESSIONS):
            return self._after_session_op(op, now_s)
        return []

    # -- download steps ------------------------------------------------------------------

    def _on_data(self, op: _Op, reply: p.Payload, now_s: float) -> list[FtpEvent]:
        start = min(reply.offset, op.size)
        data = reply.data[: max(0, op.size - start)]
        op.data[start : start + len(data)] = data
        op.got[start : start + len(data)] = b"\1" * len(data)
        burst_packet = reply.req_opcode == p.BURST_READ_FILE
        answers_seq = reply.seq == (op.request.seq + 1) & 0xFFFF
        is_answer = reply.req_opcode == op.request.opcode and (burst_packet or answers_seq)
        if not is_answer:
            return []
        op.retries_left = self.config.retries
        op.deadline_s = now_s + self.config.timeout_s
        if reply.req_opcode == p.BURST_READ_FILE and not (
            reply.burst_complete or start + len(data) >= op.size
        ):
            return []  # the burst goes on
        return self._next_read(op, now_s)

    def _next_read(self, op: _Op, now_s: float) -> list[FtpEvent]:
        gap = op.got.find(0)
        if gap < 0:
            op.done = True
            self._send(p.Payload(0, op.session, p.TERMINATE_SESSION, 0), now_s)
            return []
        end = op.got.find(1, gap)
        tail = end < 0
        if op.burst and tail:
            rq = p.Payload(0, op.session, p.BURST_READ_FILE, p.MAX_DATA, offset=gap)
        else:
            length = (op.size if tail else end) - gap
            rq = p.Payload(0, op.session, p.READ_FILE, min(length, p.MAX_DATA), offset=gap)
        self._send(rq, now_s)
        return []

    def _on_nak(self, op: _Op, reply: p.Payload, now_s: float) -> list[FtpEvent]:
        error = reply.data[0] if reply.data else p.ERR_FAIL
        errno = reply.data[1] if len(reply.data) > 1 else 0
        rq = op.request
        if op.operation == "list" and error == p.ERR_EOF:
            return self._done(op, ListComplete(*op.target, op.path, tuple(op.entries)))
        if op.operation == "download":
            if rq.opcode in (p.READ_FILE, p.BURST_READ_FILE) and error == p.ERR_EOF:
                op.size = min(op.size, rq.offset)  # the file ends before the announced size
                del op.data[op.size :], op.got[op.size :]
                return self._next_read(op, now_s)
            if rq.opcode == p.TERMINATE_SESSION:
                return self._finish_download(op)
            if (  # PX4 says NoSessionsAvailable, ArduPilot Fail
                rq.opcode == p.OPEN_FILE_RO
                and error in (p.ERR_NO_SESSIONS_AVAILABLE, p.ERR_FAIL)
                and not op.reset_done
            ):
                op.reset_done = True
                self._send(p.Payload(0, 0, p.RESET_SESSIONS, 0), now_s)
                return []
        return self._fail(op, FtpError(rq.opcode, error, errno, op.path))

    def _after_session_op(self, op: _Op, now_s: float) -> list[FtpEvent]:
        if op.request.opcode == p.TERMINATE_SESSION:
            return self._finish_download(op)
        name = op.path.encode("utf-8")
        self._send(p.Payload(0, 0, p.OPEN_FILE_RO, len(name) + 1, data=name + b"\0"), now_s)
        return []

    def _finish_download(self, op: _Op) -> list[FtpEvent]:
        return self._done(op, DownloadComplete(*op.target, op.path, bytes(op.data)))

    def _done(self, op: _Op, event: FtpEvent) -> list[FtpEvent]:
        self._op = None
        return [event]

    def _fail(self, op: _Op, error: ProtocolError) -> list[FtpEvent]:
        self._op = None
        return [FtpTransferFailed(*op.target, op.operation, op.path, error)]
