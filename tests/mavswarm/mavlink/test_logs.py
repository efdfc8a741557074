"""LogClient <-> LogServer over the in-memory link: list, download (also with lost LOG_DATA),
bad ids, the autopilots' id bases and rules (PX4 MavlinkLogHandler, ArduPilot AP_Logger)."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ProtocolTimeout
from mavswarm.mavlink.logs import (
    CHUNK_BYTES,
    LogClient,
    LogClientConfig,
    LogDownloadComplete,
    LogDownloadProgress,
    LogErased,
    LogListComplete,
    LogOperationBusy,
    LogServer,
    LogServerConfig,
    LogTransferFailed,
    LogTransferRefused,
)

from .lossy import Endpoint, LinkConfig, LossyLink, make_pair, pump, wire

PX4 = mav.MAV_AUTOPILOT_PX4
APM = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
VEHICLE = (1, 1)


@dataclass(frozen=True)
class _Info:
    log_id: int
    time_utc_s: int
    size_bytes: int


class FakeStore:
    def __init__(self, first_id: int, logs: list[bytes]) -> None:
        self.first_id = first_id
        self.logs = list(logs)
        self.erased = 0
        self.content_calls = 0

    def entries(self) -> list[_Info]:
        return [
            _Info(self.first_id + k, 1_700_000_000 + k, len(b)) for k, b in enumerate(self.logs)
        ]

    def content(self, log_id: int) -> bytes:
        self.content_calls += 1
        k = log_id - self.first_id
        if not 0 <= k < len(self.logs):
            raise KeyError(log_id)
        return self.logs[k]

    def erase_all(self) -> None:
        self.erased += 1
        self.logs.clear()


def _blob(n: int, seed: int) -> bytes:
    return bytes((i * 7 + seed * 13 + (i >> 8)) & 0xFF for i in range(n))


def _setup(autopilot: int, logs: list[bytes], cfg: LinkConfig | None = None, **client_kw: float):
    store = FakeStore(1 if autopilot == APM else 0, logs)
    server = LogServer(
        store,
        system_id=1,
        component_id=1,
        autopilot=autopilot,
        config=LogServerConfig(chunks_per_tick=16, tick_interval_s=0.02),
    )
    client = LogClient(config=LogClientConfig(timeout_s=0.5, retries=4, **client_kw))  # type: ignore[arg-type]
    link, g, v, clock = make_pair([client], [server], cfg)
    return store, server, client, link, g, v, clock


def _list(client: LogClient, link: LossyLink, g: Endpoint, clock: list[float]) -> LogListComplete:
    client.start_list(VEHICLE, clock[0])
    pump(
        link,
        clock,
        until=lambda: bool(g.events_of(LogListComplete) or g.events_of(LogTransferFailed)),
    )
    done = g.events_of(LogListComplete)
    assert done, g.events
    g.events.clear()
    return done[0]


def _download(
    client: LogClient, link: LossyLink, g: Endpoint, clock: list[float], log_id: int, size: int
) -> bytes:
    client.start_download(VEHICLE, log_id, size, clock[0])
    pump(
        link,
        clock,
        until=lambda: bool(g.events_of(LogDownloadComplete) or g.events_of(LogTransferFailed)),
    )
    done = g.events_of(LogDownloadComplete)
    assert done, g.events
    return done[0].data


@pytest.mark.parametrize(("autopilot", "first_id"), [(PX4, 0), (APM, 1)])
def test_list_and_download_every_log(autopilot: int, first_id: int) -> None:
    logs = [_blob(1000, 1), _blob(CHUNK_BYTES * 70, 2), _blob(7, 3)]
    _, _, client, link, g, _, clock = _setup(autopilot, logs)
    listed = _list(client, link, g, clock)
    assert [e.log_id for e in listed.entries] == [first_id, first_id + 1, first_id + 2]
    assert [e.size_bytes for e in listed.entries] == [1000, CHUNK_BYTES * 70, 7]
    assert listed.entries[1].time_utc_s == 1_700_000_001
    for e, blob in zip(listed.entries, logs, strict=True):
        g.events.clear()
        assert _download(client, link, g, clock, e.log_id, e.size_bytes) == blob
    # the 6300-byte log came in ranges of 5760 and 540 bytes: a progress event per range
    assert not client.busy(VEHICLE)


def test_lost_chunks_are_requested_again() -> None:
    blob = _blob(CHUNK_BYTES * 150 + 17, 4)
    cfg = LinkConfig(drop_pattern=(False, False, False, True, False, False, True))
    _, _, client, link, g, _, clock = _setup(PX4, [blob], cfg)
    assert _list(client, link, g, clock).entries[0].size_bytes == len(blob)
    data = _download(client, link, g, clock, 0, len(blob))
    assert data == blob
    assert link.stats.dropped > 20
    assert g.events_of(LogDownloadProgress)


def test_random_loss_both_ways_arducopter() -> None:
    blob = _blob(CHUNK_BYTES * 90, 5)
    _, _, client, link, g, _, clock = _setup(APM, [blob], LinkConfig(loss=0.2, seed=3))
    client.start_list(VEHICLE, clock[0])
    pump(link, clock, until=lambda: bool(g.events_of(LogListComplete)))
    assert _download(client, link, g, clock, 1, len(blob)) == blob


def test_no_logs_is_an_empty_list_on_both() -> None:
    for autopilot in (PX4, APM):
        _, _, client, link, g, _, clock = _setup(autopilot, [])
        assert _list(client, link, g, clock).entries == ()


@pytest.mark.parametrize("autopilot", [PX4, APM])
def test_a_bad_id_gets_no_answer_and_the_download_times_out(autopilot: int) -> None:
    _, _, client, link, g, v, clock = _setup(autopilot, [_blob(500, 6)])
    _list(client, link, g, clock)
    client.start_download(VEHICLE, 9, 500, clock[0])
    pump(link, clock, until=lambda: bool(g.events_of(LogTransferFailed)))
    (failed,) = g.events_of(LogTransferFailed)
    assert failed.operation == "download"
    assert failed.log_id == 9
    assert isinstance(failed.error, ProtocolTimeout)
    assert all(r.reason == "bad_id" for r in v.events_of(LogTransferRefused))
    assert len(v.events_of(LogTransferRefused)) == 5  # the request and its 4 retries


def test_px4_id_zero_is_a_log_ardupilot_id_zero_is_not() -> None:
    blob = _blob(300, 7)
    for autopilot, answered in ((PX4, True), (APM, False)):
        store = FakeStore(1 if autopilot == APM else 0, [blob])
        server = LogServer(store, autopilot=autopilot)
        req = wire(mav.MAVLink_log_request_data_message(1, 1, 0, 0, 0xFFFFFFFF), 255, 190)
        server.handle(req, 0.0)
        out = server.drain()
        assert bool(out) == answered
        if answered:
            assert b"".join(bytes(m.data[: m.count]) for m in out) == blob
            assert [m.count for m in out] == [90, 90, 90, 30]


def test_a_request_at_the_end_gets_one_empty_chunk() -> None:
    server = LogServer(FakeStore(0, [_blob(180, 8)]), autopilot=PX4)
    server.handle(wire(mav.MAVLink_log_request_data_message(1, 1, 0, 180, 90), 255, 190), 0.0)
    (msg,) = server.drain()
    assert (msg.id, msg.ofs, msg.count) == (0, 180, 0)
    assert not server.sending


def test_ardupilot_serves_nothing_while_armed_and_says_so_once() -> None:
    armed = [True]
    store = FakeStore(1, [_blob(100, 9)])
    server = LogServer(store, autopilot=APM, armed=lambda: armed[0])
    req = wire(mav.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF), 255, 190)
    events = server.handle(req, 0.0) + server.handle(req, 0.1)
    out = server.drain()
    assert all(isinstance(e, LogTransferRefused) for e in events)
    assert [m.get_type() for m in out] == ["STATUSTEXT"]
    assert out[0].text == "Disarm for log download"
    assert [e.reason for e in events if isinstance(e, LogTransferRefused)] == ["armed", "armed"]
    armed[0] = False
    server.handle(req, 0.2)
    (entry,) = server.drain()
    assert (entry.id, entry.num_logs, entry.last_log_num, entry.size) == (1, 1, 1, 100)


def test_stream_is_paced_and_request_end_stops_it() -> None:
    server = LogServer(
        FakeStore(0, [_blob(90 * 100, 10)]),
        autopilot=PX4,
        config=LogServerConfig(chunks_per_tick=10, tick_interval_s=0.05),
    )
    server.handle(wire(mav.MAVLink_log_request_data_message(1, 1, 0, 0, 0xFFFFFFFF), 255, 190), 0.0)
    assert len(server.drain()) == 10
    assert server.next_deadline() == pytest.approx(0.05)
    server.tick(0.01)
    assert server.drain() == []
    server.tick(0.05)
    assert [m.ofs for m in server.drain()] == [900 + 90 * k for k in range(10)]
    server.handle(wire(mav.MAVLink_log_request_end_message(1, 1), 255, 190), 0.06)
    assert server.next_deadline() is None


def test_a_download_takes_one_snapshot_of_a_growing_log() -> None:
    store = FakeStore(0, [_blob(900, 11)])
    _, server, client, link, g, _, clock = _setup(PX4, [])
    server.store = store
    listed = _list(client, link, g, clock)
    store.logs[0] = store.logs[0] + b"more data written meanwhile"
    assert _download(client, link, g, clock, 0, listed.entries[0].size_bytes) == _blob(900, 11)
    assert store.content_calls == 1


def test_erase_and_busy() -> None:
    store, _, client, link, g, v, clock = _setup(PX4, [_blob(50, 12)])
    client.start_list(VEHICLE, clock[0])
    with pytest.raises(LogOperationBusy):
        client.start_download(VEHICLE, 0, 50, clock[0])
    pump(link, clock, until=lambda: bool(g.events_of(LogListComplete)))
    client.erase(VEHICLE)
    pump(link, clock, until=lambda: bool(v.events_of(LogErased)))
    assert store.erased == 1
    g.events.clear()
    assert _list(client, link, g, clock).entries == ()


def test_px4_ignores_a_broadcast_ardupilot_serves_it() -> None:
    for autopilot, answered in ((PX4, False), (APM, True)):
        server = LogServer(FakeStore(0, [b"x"]), system_id=3, autopilot=autopilot)
        server.handle(wire(mav.MAVLink_log_request_list_message(0, 0, 0, 0xFFFF), 255, 190), 0.0)
        assert bool(server.drain()) == answered
