"""The vehicle role of MAVLink FTP as a sans-IO state machine, serving a virtual file system
(written to only when it is a :class:`~.ramfs.WritableFileSystem`).

Reference: the MAVLink developer guide, "File Transfer Protocol (FTP)"
(https://mavlink.io/en/services/ftp.html); PX4's ``MavlinkFTP`` (mavlink_ftp.cpp) and
ArduPilot's ``GCS_FTP`` (GCS_FTP.cpp) for the details the guide leaves open:

* every reply carries ``seq_number`` = request's + 1 (a burst numbers its packets on from
  there), ``req_opcode`` = the request's opcode and the request's session;
* a request that repeats the previous one byte for byte from the same sender (its reply was
  lost and the client re-sent it) is answered with the stored last reply instead of running
  again (PX4: ``payload->seq_number + 1 == _last_reply_seq``), so a lost OpenFileRO ACK does
  not turn into ``NoSessionsAvailable``; for a burst only its last packet is re-sent, as PX4
  does, and the client fills the rest from its gaps;
* sessions, with ``rules="px4"`` (PX4's): ``max_sessions`` open files (PX4: one), numbered
  by the server from 0; OpenFileRO, CreateFile or OpenFileWO with none free is
  ``NoSessionsAvailable``, a read, write or terminate of a session that is not open (or of the
  other mode) ``InvalidSession``; ResetSessions closes all; an open file is a snapshot of its
  bytes. With ``rules="ardupilot"`` (``GCS_FTP::Session::handle_request``): one open file
  whatever the session number (the reply keeps the client's), an open while a file is open is
  ``Fail`` (an OpenFileRO first closes a file idle for 3 s), a read or write without an open
  file ``FileNotFound`` and in the wrong mode ``Fail``, TerminateSession always ACK, a burst
  that reaches the end is followed by a NAK ``EOF``, WriteFile's ACK carries no data and
  TruncateFile is ``Fail``;
* ListDirectory from entry ``offset``: as many ``F<name>\\t<size>`` / ``D<name>`` entries as
  fit in the 239 data bytes (an entry too long for one reply is sent as ``S``, skip), ``EOF``
  at or past the last entry, ``FileNotFound`` for a path that is not a directory;
* ReadFile / BurstReadFile: ``min(size, 239)`` bytes per packet (0 reads as 239), ``EOF`` at or
  past the end; a burst sends up to ``burst_packets`` packets and sets ``burst_complete`` on
  its last one (at the end of the file or of the burst; the client asks for the next burst);
* CalcFileCRC32: the CRC of :func:`.protocol.crc32` as a uint32;
* the write operations (CreateFile (truncates), OpenFileWO, WriteFile at ``offset`` in a write
  session, RemoveFile, CreateDirectory, RemoveDirectory, Rename (``old\\0new``), TruncateFile to
  ``offset``) go to a :class:`~.ramfs.WritableFileSystem`; its ``OSError`` is the NAK:
  ``FileExists`` (EEXIST), ``FileNotFound`` (ENOENT), ``FileProtected`` (EACCES, EPERM), else
  ``FailErrno`` with the errno. A file system without them is read-only: ``FailErrno`` with
  ``EROFS``, as a read-only mount answers. A read on a write session or a write on a read
  session is ``InvalidSession``. Any other opcode is ``UnknownCommand``; ``size`` above 239 is
  ``InvalidDataSize``. ACK and NAK frames (replies of other servers) are ignored.

Addressing: ``target_system`` own or 0 and ``target_component`` own or 0 (PX4
``MavlinkFTP::handle_message``, ArduPilot's routing), unless ``target_rule`` says otherwise.
Nothing a peer sends raises: a file system that raises is answered ``Fail``.
"""

from __future__ import annotations

import errno
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

import mavswarm.mavlink.ftp.protocol as p
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.ftp.ramfs import WritableFileSystem
from mavswarm.mavlink.targeting import ROUTING, Address, Message, TargetRule, for_me, source_of


class FileSystem(Protocol):
    """What the server serves: directory listings and whole-file reads (None: no such
    directory / file). Paths are the client's, e.g. ``/fs/microsd/log`` or ``@PARAM/param.pck``."""

    def list_dir(self, path: str) -> Sequence[p.DirEntry] | None: ...

    def read(self, path: str) -> bytes | None: ...


@dataclass(frozen=True)
class FtpServerConfig:
    """``max_sessions``: files open at once; ``burst_packets``: packets per BurstReadFile;
    ``rules``: whose session and error codes (``"px4"``, ``"ardupilot"``: see the module
    docstring)."""

    max_sessions: int = 1
    burst_packets: int = 64
    rules: Literal["px4", "ardupilot"] = "px4"


ARDUPILOT_SESSION_TIMEOUT_S = 3.0  # GCS_FTP's FTP_SESSION_TIMEOUT: an idle open file is closed


@dataclass(frozen=True)
class _Session:
    path: str
    content: bytes  # a read session's snapshot
    writable: bool = False


def ftp_message(payload: p.Payload, target: Address) -> Message:
    """The FILE_TRANSFER_PROTOCOL message carrying ``payload`` to ``target``."""
    return mav.MAVLink_file_transfer_protocol_message(
        target_network=0,
        target_system=target[0],
        target_component=target[1],
        payload=list(payload.pack()),
    )


class FtpServer:
    """Vehicle role: answers FILE_TRANSFER_PROTOCOL requests from ``files``."""

    def __init__(
        self,
        files: FileSystem,
        *,
        system_id: int = 1,
        component_id: int = 1,
        config: FtpServerConfig | None = None,
        target_rule: TargetRule | None = None,
    ) -> None:
        self.files = files
        self.system_id = system_id
        self.component_id = component_id
        self.config = config or FtpServerConfig()
        self.target_rule = target_rule or ROUTING
        self._sessions: dict[int, _Session] = {}
        self._ardupilot = self.config.rules == "ardupilot"
        self._now_s = 0.0
        self._last_send_s = 0.0
        self._last_request: tuple[Address, bytes] | None = None
        self._last_reply: p.Payload | None = None
        self._out: list[Message] = []

    # -- machine interface ---------------------------------------------------------------

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_deadline(self) -> float | None:
        return None

    def tick(self, now_s: float) -> list[object]:
        return []

    @property
    def open_sessions(self) -> tuple[int, ...]:
        return tuple(sorted(self._sessions))

    def handle(self, msg: Message, now_s: float) -> list[object]:
        if msg.get_type() != "FILE_TRANSFER_PROTOCOL" or not for_me(msg, self, self.target_rule):
            return []
        raw = bytes(msg.payload)
        request = p.Payload.unpack(raw)
        if request.opcode in (p.ACK, p.NAK):
            return []
        source = source_of(msg)
        key = (source, request.pack())
        if self._last_request == key and self._last_reply is not None:
            self._out.append(ftp_message(self._last_reply, source))
            return []
        self._now_s = now_s
        replies = self._serve(request)
        self._last_send_s = now_s
        self._last_request = key
        self._last_reply = replies[-1]
        self._out.extend(ftp_message(r, source) for r in replies)
        return []

    # -- the operations ------------------------------------------------------------------

    def _serve(self, rq: p.Payload) -> list[p.Payload]:
        seq = (rq.seq + 1) & 0xFFFF
        if rq.size > p.MAX_DATA:
            return [p.nak(rq, seq, p.ERR_INVALID_DATA_SIZE)]
        op = rq.opcode
        try:
            if op == p.NONE:
                return [p.ack(rq, seq)]
            if op == p.TERMINATE_SESSION:
                if self._ardupilot:  # Session::close(): ACK whether a file was open or not
                    self._sessions.clear()
                elif self._sessions.pop(rq.session, None) is None:
                    return [p.nak(rq, seq, p.ERR_INVALID_SESSION)]
                return [p.ack(rq, seq)]
            if op == p.RESET_SESSIONS:
                self._sessions.clear()
                return [p.ack(rq, seq)]
            if op == p.LIST_DIRECTORY:
                return [self._list(rq, seq)]
            if op == p.OPEN_FILE_RO:
                return [self._open(rq, seq)]
            if op in (p.READ_FILE, p.BURST_READ_FILE):
                return self._read(rq, seq)
            if op == p.CALC_FILE_CRC32:
                content = self.files.read(p.path_of(rq))
                if content is None:
                    return [p.nak(rq, seq, p.ERR_FILE_NOT_FOUND)]
                return [p.ack(rq, seq, struct.pack("<I", p.crc32(content)))]
            if op in p.WRITE_OPCODES:
                return [self._write(rq, seq)]
        except OSError as exc:  # a writable file system's refusal, with its errno
            return [_os_error(rq, seq, exc)]
        except Exception:  # a broken file system: the request fails, the server goes on
            return [p.nak(rq, seq, p.ERR_FAIL)]
        return [p.nak(rq, seq, p.ERR_UNKNOWN_COMMAND)]

    def _list(self, rq: p.Payload, seq: int) -> p.Payload:
        entries = self.files.list_dir(p.path_of(rq))
        if entries is None:
            return p.nak(rq, seq, p.ERR_FILE_NOT_FOUND)
        if rq.offset >= len(entries):
            return p.nak(rq, seq, p.ERR_EOF)
        data = b""
        for entry in entries[rq.offset :]:
            text = p.encode_entry(entry)
            if len(text) > p.MAX_DATA:
                text = b"S\0"
            if len(data) + len(text) > p.MAX_DATA:
                break
            data += text
        return p.ack(rq, seq, data, offset=rq.offset)

    def _open(self, rq: p.Payload, seq: int) -> p.Payload:
        content = self.files.read(p.path_of(rq))
        if content is None:
            return p.nak(rq, seq, p.ERR_FILE_NOT_FOUND)
        session = self._new_session(rq)
        if session is None:
            return p.nak(rq, seq, self._busy_error)
        self._sessions[session] = _Session(p.path_of(rq), bytes(content))
        return p.ack(rq, seq, struct.pack("<I", len(content)), session=session)

    @property
    def _busy_error(self) -> int:
        return p.ERR_FAIL if self._ardupilot else p.ERR_NO_SESSIONS_AVAILABLE

    def _new_session(self, rq: p.Payload, *, idle_close: bool = True) -> int | None:
        """A free session number (None: none): PX4 numbers them from 0; ArduPilot keeps the
        client's and (for OpenFileRO) closes a file left open and idle for 3 s."""
        if self._ardupilot:
            idle = self._now_s - self._last_send_s > ARDUPILOT_SESSION_TIMEOUT_S
            if self._sessions and idle and idle_close:
                self._sessions.clear()
            return None if self._sessions else rq.session
        free = [s for s in range(self.config.max_sessions) if s not in self._sessions]
        return free[0] if free else None

    def _session(self, rq: p.Payload, *, writable: bool) -> _Session | int:
        """The open session a read or write names, or the NAK code: PX4 ``InvalidSession``;
        ArduPilot (one open file, whatever the number) ``FileNotFound`` without a file and
        ``Fail`` in the wrong mode."""
        if self._ardupilot:
            s = next(iter(self._sessions.values()), None)
            if s is None:
                return p.ERR_FILE_NOT_FOUND
            return s if s.writable == writable else p.ERR_FAIL
        s = self._sessions.get(rq.session)
        return s if s is not None and s.writable == writable else p.ERR_INVALID_SESSION

    def _read(self, rq: p.Payload, seq: int) -> list[p.Payload]:
        s = self._session(rq, writable=False)
        if isinstance(s, int):
            return [p.nak(rq, seq, s)]
        content = s.content
        if rq.offset >= len(content):
            return [p.nak(rq, seq, p.ERR_EOF)]
        chunk = min(rq.size or p.MAX_DATA, p.MAX_DATA)
        if rq.opcode == p.READ_FILE:
            return [p.ack(rq, seq, content[rq.offset : rq.offset + chunk], offset=rq.offset)]
        out: list[p.Payload] = []
        offset = rq.offset
        n = max(1, self.config.burst_packets)
        for k in range(n):
            data = content[offset : offset + chunk]
            last = offset + len(data) >= len(content) or k == n - 1
            out.append(p.ack(rq, (seq + k) & 0xFFFF, data, offset=offset, burst_complete=int(last)))
            offset += len(data)
            if last:
                break
        if self._ardupilot and offset >= len(content):  # its next read returns 0: NAK EOF
            end = out[-1]
            eof = bytes([p.ERR_EOF])
            out.append(
                p.Payload(
                    (end.seq + 1) & 0xFFFF,
                    rq.session,
                    p.NAK,
                    1,
                    rq.opcode,
                    end.burst_complete,
                    offset,
                    eof,
                )
            )
        return out

    def _write(self, rq: p.Payload, seq: int) -> p.Payload:
        """The write operations (PX4 ``_workCreateFile``/``_workWrite``/``_workRemoveFile``/
        ``_workCreateDirectory``/``_workRemoveDirectory``/``_workRename``/``_workTruncateFile``):
        on a read-only file system ``FailErrno`` with ``EROFS``."""
        fs = self.files
        if not isinstance(fs, WritableFileSystem):
            return p.nak(rq, seq, p.ERR_FAIL_ERRNO, p.EROFS)
        op, path = rq.opcode, p.path_of(rq)
        if op in (p.CREATE_FILE, p.OPEN_FILE_WO):
            session = self._new_session(rq, idle_close=False)
            if session is None:
                return p.nak(rq, seq, self._busy_error)
            fs.create(path, truncate=op == p.CREATE_FILE)
            self._sessions[session] = _Session(path, b"", writable=True)
            return p.ack(rq, seq, session=session)
        if op == p.WRITE_FILE:
            s = self._session(rq, writable=True)
            if isinstance(s, int):
                return p.nak(rq, seq, s)
            fs.write(s.path, rq.offset, rq.data)
            if self._ardupilot:  # GCS_FTP acknowledges the offset, without data
                return p.ack(rq, seq, offset=rq.offset)
            return p.ack(rq, seq, struct.pack("<I", len(rq.data)))
        if op == p.TRUNCATE_FILE and self._ardupilot:
            return p.nak(rq, seq, p.ERR_FAIL)  # "Unsupported FTP" in GCS_FTP
        if op == p.REMOVE_FILE:
            fs.remove(path)
        elif op == p.CREATE_DIRECTORY:
            fs.mkdir(path)
        elif op == p.REMOVE_DIRECTORY:
            fs.rmdir(path)
        elif op == p.TRUNCATE_FILE:
            fs.truncate(path, rq.offset)
        else:  # RENAME: "old\0new"
            old, _, rest = rq.data.partition(b"\0")
            new = rest.split(b"\0", 1)[0]
            fs.rename(old.decode("utf-8", "replace"), new.decode("utf-8", "replace"))
        return p.ack(rq, seq)


def _os_error(rq: p.Payload, seq: int, exc: OSError) -> p.Payload:
    code = exc.errno or errno.EIO
    if code == errno.EEXIST:
        return p.nak(rq, seq, p.ERR_FILE_EXISTS)
    if code == errno.ENOENT:
        return p.nak(rq, seq, p.ERR_FILE_NOT_FOUND)
    if code in (errno.EACCES, errno.EPERM):
        return p.nak(rq, seq, p.ERR_FILE_PROTECTED)
    return p.nak(rq, seq, p.ERR_FAIL_ERRNO, code)
