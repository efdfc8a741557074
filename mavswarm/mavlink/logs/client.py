"""The ground role of the MAVLink log protocol (LOG_*) as a sans-IO state machine.

Reference: the MAVLink developer guide, "Log (Onboard Log) Protocol"
(https://mavlink.io/en/services/log.html); the download strategy is that of MAVSDK's
``LogFilesImpl`` (request a range, track which 90-byte bins arrived, re-request the first
missing range after a silence) and QGroundControl's log downloader (``LOG_REQUEST_END`` when
done).

:class:`LogClient`: ``start_list(target)`` sends ``LOG_REQUEST_LIST(0, 0xFFFF)`` and collects
``LOG_ENTRY`` until ``num_logs`` distinct entries arrived (:class:`LogListComplete`; an entry
with ``num_logs`` 0 is an empty list); a silence of ``timeout_s`` re-sends the request, up to
``retries`` times. ``start_download(target, log_id, size_bytes)`` requests the log in ranges of
at most ``request_bytes``, marks every ``LOG_DATA`` bin received, and asks for the first
missing range when the current one is complete, when the vehicle signals its end (a short
``LOG_DATA``) or after ``timeout_s`` without data; it fails (:class:`LogTransferFailed` with a
:class:`~mavswarm.mavlink.errors.ProtocolTimeout`) after ``retries`` silences in a row. It
emits :class:`LogDownloadProgress` per completed range and :class:`LogDownloadComplete` with
the bytes. One operation per vehicle at a time; ``erase(target)`` and ``end(target)`` queue
``LOG_ERASE`` / ``LOG_REQUEST_END``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ProtocolError, ProtocolTimeout
from mavswarm.mavlink.logs.server import CHUNK_BYTES
from mavswarm.mavlink.targeting import Address, Message, source_of, targeted


class LogOperationBusy(ProtocolError):
    """A log operation was started for a vehicle that already has one."""


@dataclass(frozen=True)
class LogClientConfig:
    timeout_s: float = 1.0  # silence before a re-request
    retries: int = 5  # silences in a row before the operation fails
    request_bytes: int = 90 * 64  # at most this much per LOG_REQUEST_DATA


@dataclass(frozen=True)
class LogEntry:
    log_id: int
    time_utc_s: int
    size_bytes: int


@dataclass(frozen=True)
class LogListComplete:
    target_system: int
    target_component: int
    entries: tuple[LogEntry, ...]  # by id


@dataclass(frozen=True)
class LogDownloadProgress:
    target_system: int
    target_component: int
    log_id: int
    received_bytes: int
    size_bytes: int


@dataclass(frozen=True)
class LogDownloadComplete:
    target_system: int
    target_component: int
    log_id: int
    data: bytes


@dataclass(frozen=True)
class LogTransferFailed:
    target_system: int
    target_component: int
    operation: str  # "list" | "download"
    log_id: int  # -1 for a list
    error: ProtocolError


LogClientEvent = LogListComplete | LogDownloadProgress | LogDownloadComplete | LogTransferFailed


@dataclass
class _Op:
    operation: str
    target: Address
    deadline_s: float
    retries_left: int
    log_id: int = -1
    size: int = 0
    data: bytearray = field(default_factory=bytearray)
    have: bytearray = field(default_factory=bytearray)  # one flag per 90-byte bin
    missing: int = 0  # bins not yet received
    request_end: int = 0  # end offset of the range asked for
    entries: dict[int, LogEntry] = field(default_factory=dict)
    num_logs: int = -1


class LogClient:
    """Ground role: list and download the logs of any number of vehicles."""

    def __init__(
        self,
        *,
        system_id: int = 255,
        component_id: int = 190,
        config: LogClientConfig | None = None,
    ) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.config = config or LogClientConfig()
        self._ops: dict[Address, _Op] = {}
        self._out: list[Message] = []

    # -- starting operations -----------------------------------------------------------------

    def _new(self, op: _Op) -> None:
        if op.target in self._ops:
            raise LogOperationBusy(f"a log {self._ops[op.target].operation} is running")
        self._ops[op.target] = op

    def start_list(self, target: Address, now_s: float) -> None:
        self._new(_Op("list", target, now_s + self.config.timeout_s, self.config.retries))
        self._send_list(target)

    def start_download(self, target: Address, log_id: int, size_bytes: int, now_s: float) -> None:
        """Download log ``log_id`` of ``size_bytes`` (from its LOG_ENTRY)."""
        bins = -(-max(0, size_bytes) // CHUNK_BYTES)
        op = _Op(
            "download",
            target,
            now_s + self.config.timeout_s,
            self.config.retries,
            log_id=log_id,
            size=max(0, size_bytes),
            data=bytearray(max(0, size_bytes)),
            have=bytearray(bins),
            missing=bins,
        )
        self._new(op)
        if bins == 0:
            self._ops.pop(target)
            self._out.append(targeted(mav.MAVLink_log_request_end_message, target))
            return
        self._request_missing(op)

    def erase(self, target: Address) -> None:
        self._out.append(targeted(mav.MAVLink_log_erase_message, target))

    def end(self, target: Address) -> None:
        self._ops.pop(target, None)
        self._out.append(targeted(mav.MAVLink_log_request_end_message, target))

    def busy(self, target: Address) -> bool:
        return target in self._ops

    # -- machine interface -------------------------------------------------------------------

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_deadline(self) -> float | None:
        return min((op.deadline_s for op in self._ops.values()), default=None)

    def tick(self, now_s: float) -> list[LogClientEvent]:
        events: list[LogClientEvent] = []
        for target, op in list(self._ops.items()):
            if now_s < op.deadline_s:
                continue
            if op.retries_left <= 0:
                del self._ops[target]
                what = "log list" if op.operation == "list" else f"log {op.log_id} download"
                error = ProtocolTimeout(what, retries=self.config.retries)
                events.append(LogTransferFailed(*target, op.operation, op.log_id, error))
                continue
            op.retries_left -= 1
            op.deadline_s = now_s + self.config.timeout_s
            if op.operation == "list":
                self._send_list(target)
            else:
                self._request_missing(op)
        return events

    def handle(self, msg: Message, now_s: float) -> list[LogClientEvent]:
        kind = msg.get_type()
        if kind not in ("LOG_ENTRY", "LOG_DATA"):
            return []
        source = source_of(msg)
        op = self._ops.get(source) or self._ops.get((source[0], 0))
        if op is None:
            return []
        if kind == "LOG_ENTRY" and op.operation == "list":
            return self._on_entry(op, msg, now_s)
        if kind == "LOG_DATA" and op.operation == "download" and int(msg.id) == op.log_id:
            return self._on_data(op, msg, now_s)
        return []

    # -- list --------------------------------------------------------------------------------

    def _send_list(self, target: Address) -> None:
        self._out.append(
            targeted(mav.MAVLink_log_request_list_message, target, start=0, end=0xFFFF)
        )

    def _on_entry(self, op: _Op, msg: Message, now_s: float) -> list[LogClientEvent]:
        op.deadline_s = now_s + self.config.timeout_s
        op.retries_left = self.config.retries
        if int(msg.num_logs) == 0:
            del self._ops[op.target]
            return [LogListComplete(*op.target, ())]
        op.num_logs = int(msg.num_logs)
        log_id = int(msg.id)
        op.entries[log_id] = LogEntry(log_id, int(msg.time_utc), int(msg.size))
        if len(op.entries) < op.num_logs:
            return []
        del self._ops[op.target]
        return [LogListComplete(*op.target, tuple(op.entries[k] for k in sorted(op.entries)))]

    # -- download ----------------------------------------------------------------------------

    def _request_missing(self, op: _Op) -> None:
        """Ask for the first run of missing bins (at most ``request_bytes``)."""
        first = op.have.find(0)
        if first < 0:
            return
        max_bins = max(1, self.config.request_bytes // CHUNK_BYTES)
        end = first
        while end < len(op.have) and end - first < max_bins and not op.have[end]:
            end += 1
        ofs = first * CHUNK_BYTES
        op.request_end = min(op.size, end * CHUNK_BYTES)
        self._out.append(
            targeted(
                mav.MAVLink_log_request_data_message,
                op.target,
                id=op.log_id,
                ofs=ofs,
                count=op.request_end - ofs,
            )
        )

    def _on_data(self, op: _Op, msg: Message, now_s: float) -> list[LogClientEvent]:
        ofs, count = int(msg.ofs), int(msg.count)
        if count > CHUNK_BYTES or ofs % CHUNK_BYTES or ofs > op.size:
            return []
        op.deadline_s = now_s + self.config.timeout_s
        b = ofs // CHUNK_BYTES
        if count and b < len(op.have):
            n = min(count, op.size - ofs)
            op.data[ofs : ofs + n] = bytes(msg.data[:n])
            op.retries_left = self.config.retries
            if not op.have[b]:
                op.have[b] = 1
                op.missing -= 1
        if op.missing == 0:
            del self._ops[op.target]
            self._out.append(targeted(mav.MAVLink_log_request_end_message, op.target))
            return [LogDownloadComplete(*op.target, op.log_id, bytes(op.data))]
        events: list[LogClientEvent] = []
        if count < CHUNK_BYTES or ofs + count >= op.request_end:  # that range has ended
            received = (len(op.have) - op.missing) * CHUNK_BYTES
            events.append(
                LogDownloadProgress(*op.target, op.log_id, min(received, op.size), op.size)
            )
            self._request_missing(op)
        return events
