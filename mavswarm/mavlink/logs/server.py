"""The vehicle role of the MAVLink log protocol (LOG_*) as a sans-IO state machine.

Reference: the MAVLink developer guide, "Log (Onboard Log) Protocol"
(https://mavlink.io/en/services/log.html), and the two autopilots' handlers, whose rules this
follows per ``autopilot``:

* PX4 (``MavlinkLogHandler``, ``mavlink_log_handler.cpp``): log ids count from 0; a
  ``LOG_REQUEST_DATA`` for an id that does not exist is ignored (no answer) and a new request
  replaces the transfer in progress; ``LOG_ERASE`` deletes every log.
* ArduPilot (``AP_Logger::handle_log_message`` and the functions after it,
  ``AP_Logger_MAVLinkLogTransfer.cpp``): log ids count from 1; every LOG_* message is ignored
  while armed, the first one answered with STATUSTEXT ``Disarm for log download`` (ERROR); a
  request for a bad id ends the transfer without an answer; while a transfer runs, another
  ``LOG_REQUEST_DATA`` or ``LOG_REQUEST_LIST`` is dropped (the sender has to wait for its end).

Both: ``LOG_REQUEST_LIST(start, end)`` is answered with one ``LOG_ENTRY`` per log with an id in
``start..end`` (clamped to the logs held; ``last_log_num`` is the clamped end), or, with no log,
one ``LOG_ENTRY`` with id 0 and ``num_logs`` 0. ``LOG_REQUEST_DATA(id, ofs, count)`` streams
``LOG_DATA`` of 90 bytes from ``ofs`` until ``count`` bytes or the end of the log were sent; the
last one may be shorter, and a request at or beyond the end gets one ``LOG_DATA`` with count 0.
``LOG_REQUEST_END`` stops the transfer. The stream is paced: at most
``LogServerConfig.chunks_per_tick`` LOG_DATA per :meth:`LogServer.tick` (ArduPilot SITL sends 40
per call of ``handle_log_sending``; PX4 fills its link's transmit buffer), the first batch at
once. A log's bytes are taken from the store (``content``) at the first request for it after a
listing and kept while that log is downloaded, so a log still being written downloads as it
was then (the ranges of one download fit together); a new ``LOG_REQUEST_LIST`` takes fresh
ones.

Addressing: PX4 needs ``target_system`` to be the own id (as its parameter protocol), ArduPilot
also takes a broadcast (its routing rule, :mod:`mavswarm.mavlink.targeting`).

Simplification: a ``LOG_REQUEST_DATA`` without a listing before it (or after
``LOG_REQUEST_END``) is served from a fresh snapshot on both; PX4's ``MavlinkLogHandler``
ignores it until the next ``LOG_REQUEST_LIST`` (ArduPilot serves it).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.targeting import Address, Message, TargetRule, for_me, rule_for, source_of

CHUNK_BYTES = 90  # LOG_DATA.data
LOG_MESSAGES = frozenset({"LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE"})


class LogInfo(Protocol):
    """One log of a store: its id as the protocol numbers it, UTC start, size."""

    @property
    def log_id(self) -> int: ...

    @property
    def time_utc_s(self) -> int: ...

    @property
    def size_bytes(self) -> int: ...


class LogStore(Protocol):
    """The logs a vehicle holds (the server reads them, never writes)."""

    def entries(self) -> Sequence[LogInfo]:
        """Every log, by ascending id."""
        ...

    def content(self, log_id: int) -> bytes:
        """The bytes of log ``log_id`` (as far as written); KeyError if there is none."""
        ...

    def erase_all(self) -> None:
        """Delete every log (LOG_ERASE)."""
        ...


@dataclass(frozen=True)
class LogServerConfig:
    chunks_per_tick: int = 40  # LOG_DATA per tick (ArduPilot SITL: 40 per call)
    tick_interval_s: float = 0.0  # pacing of the stream: the next batch after this long


@dataclass(frozen=True)
class LogErased:
    """Vehicle: a LOG_ERASE deleted every log."""

    source: Address


@dataclass(frozen=True)
class LogTransferRefused:
    """Vehicle: a LOG_* message was not served (``reason``: "armed", "busy", "bad_id")."""

    reason: str
    source: Address


LogServerEvent = LogErased | LogTransferRefused


def _entry(log_id: int, num_logs: int, last: int, time_utc_s: int, size: int) -> Message:
    return mav.MAVLink_log_entry_message(
        id=log_id & 0xFFFF,
        num_logs=num_logs & 0xFFFF,
        last_log_num=last & 0xFFFF,
        time_utc=max(0, min(int(time_utc_s), 0xFFFFFFFF)),
        size=max(0, min(int(size), 0xFFFFFFFF)),
    )


class LogServer:
    """Vehicle role: serves the logs of ``store`` over LOG_*.

    ``first_id`` is the id of the first log (default: 1 for ArduPilot, 0 otherwise), ``armed``
    tells whether the vehicle is armed (ArduPilot serves nothing then; default never armed)."""

    def __init__(
        self,
        store: LogStore,
        *,
        system_id: int = 1,
        component_id: int = 1,
        autopilot: int | None = None,
        armed: Callable[[], bool] | None = None,
        config: LogServerConfig | None = None,
        target_rule: TargetRule | None = None,
    ) -> None:
        self.store = store
        self.system_id = system_id
        self.component_id = component_id
        self.autopilot = autopilot
        self.config = config or LogServerConfig()
        self.target_rule = target_rule or rule_for(autopilot, "param")
        self._ardupilot = autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        self._armed = armed or (lambda: False)
        self._warned_armed = False
        self._out: list[Message] = []
        self._entries: dict[int, LogInfo] = {}
        self._data: dict[int, bytes] = {}  # snapshots of the logs being downloaded
        self._sending: tuple[int, int, int] | None = None  # id, next offset, bytes left
        self._next_s = -float("inf")

    # -- machine interface -------------------------------------------------------------------

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_deadline(self) -> float | None:
        return self._next_s if self._sending is not None else None

    @property
    def sending(self) -> bool:
        return self._sending is not None

    def tick(self, now_s: float) -> list[LogServerEvent]:
        if self._sending is not None and now_s >= self._next_s:
            self._send_batch(now_s)
        return []

    def handle(self, msg: Message, now_s: float) -> list[LogServerEvent]:
        kind = msg.get_type()
        if kind not in LOG_MESSAGES or not for_me(msg, self, self.target_rule):
            return []
        source = source_of(msg)
        if self._ardupilot and self._armed():
            if not self._warned_armed:
                self._warned_armed = True
                self._out.append(
                    mav.MAVLink_statustext_message(
                        severity=mav.MAV_SEVERITY_ERROR, text=b"Disarm for log download"
                    )
                )
            return [LogTransferRefused("armed", source)]
        self._warned_armed = False
        if kind == "LOG_REQUEST_END":
            self._sending = None
            self._entries.clear()  # the next request takes a fresh snapshot
            self._data.clear()
            return []
        if kind == "LOG_ERASE":
            self._sending = None
            self._entries.clear()
            self._data.clear()
            self.store.erase_all()
            return [LogErased(source)]
        if self._ardupilot and self._sending is not None:
            return [LogTransferRefused("busy", source)]
        if kind == "LOG_REQUEST_LIST":
            self._list(int(msg.start), int(msg.end))
            return []
        return self._request_data(msg, now_s, source)

    # -- listing and sending -----------------------------------------------------------------

    def _snapshot(self) -> None:
        self._entries = {int(e.log_id): e for e in self.store.entries()}
        self._data.clear()

    def _list(self, start: int, end: int) -> None:
        self._snapshot()
        ids = sorted(self._entries)
        if not ids:
            self._out.append(_entry(0, 0, 0, 0, 0))
            return
        last = min(end, ids[-1])
        for i in ids:
            if start <= i <= last:
                e = self._entries[i]
                self._out.append(_entry(i, len(ids), last, e.time_utc_s, e.size_bytes))

    def _request_data(self, msg: Message, now_s: float, source: Address) -> list[LogServerEvent]:
        log_id = int(msg.id)
        if not self._entries:
            self._snapshot()
        if log_id not in self._entries:
            if self._ardupilot:
                self._sending = None  # ArduPilot: end_log_transfer(); PX4 keeps going
            return [LogTransferRefused("bad_id", source)]
        data = self._data.get(log_id)
        if data is None:
            try:
                data = bytes(self.store.content(log_id))
            except KeyError:
                return [LogTransferRefused("bad_id", source)]
            self._data = {log_id: data}  # one snapshot at a time (memory)
        ofs = max(0, int(msg.ofs))
        left = max(0, min(int(msg.count), len(data) - ofs))
        self._sending = (log_id, ofs, left)
        self._send_batch(now_s)
        return []

    def _send_batch(self, now_s: float) -> None:
        sending = self._sending
        if sending is None:
            return
        log_id, ofs, left = sending
        data = self._data.get(log_id, b"")
        for _ in range(max(1, self.config.chunks_per_tick)):
            n = min(CHUNK_BYTES, left, max(0, len(data) - ofs))
            chunk = data[ofs : ofs + n]
            self._out.append(
                mav.MAVLink_log_data_message(
                    id=log_id & 0xFFFF,
                    ofs=ofs & 0xFFFFFFFF,
                    count=n,
                    data=list(chunk.ljust(CHUNK_BYTES, b"\0")),
                )
            )
            ofs += n
            left -= n
            if n < CHUNK_BYTES or left == 0:
                self._sending = None
                return
        self._sending = (log_id, ofs, left)
        self._next_s = now_s + self.config.tick_interval_s
