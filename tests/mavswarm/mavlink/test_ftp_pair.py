"""FtpClient <-> FtpServer over the in-memory lossy link (fake clock): listing, burst and
plain downloads, CRC-32, at 0 %, 10 % and 30 % loss with duplication and reordering; gaps are
re-requested, a lost OpenFileRO ACK or terminate does not wedge the session, a silent server
ends in ProtocolTimeout, a NAK in FtpError."""

from __future__ import annotations

import random

import pytest

from mavswarm.mavlink.errors import ProtocolTimeout
from mavswarm.mavlink.ftp import (
    Crc32Complete,
    DirEntry,
    DownloadComplete,
    FtpBusy,
    FtpClient,
    FtpClientConfig,
    FtpError,
    FtpServer,
    FtpServerConfig,
    FtpTransferFailed,
    ListComplete,
    crc32,
)
from mavswarm.mavlink.ftp import protocol as p

from .lossy import LinkConfig, make_pair, pump
from .test_ftp_server import DictFS, ask, path_rq

BIG = random.Random(5).randbytes(20_000)
FILES = {f"/fs/microsd/log/2026-12-16/{i:02d}_00_00.ulg": bytes([i]) * (100 * i) for i in range(30)}
FILES["/fs/microsd/big.bin"] = BIG
FILES["/fs/microsd/empty"] = b""

LOSSY = [
    pytest.param(LinkConfig(), id="clean"),
    pytest.param(LinkConfig(loss=0.10, dup=0.05, reorder=0.05, seed=1), id="loss10"),
    pytest.param(LinkConfig(loss=0.30, dup=0.10, reorder=0.10, seed=2), id="loss30"),
]


def run(
    cfg: LinkConfig, start: str, path: str, rules: str = "px4", **kw: object
) -> tuple[object, FtpServer]:
    client = FtpClient(
        system_id=255, component_id=190, config=FtpClientConfig(timeout_s=0.3, retries=8)
    )
    server_cfg = FtpServerConfig(burst_packets=16, rules=rules)  # type: ignore[arg-type]
    server = FtpServer(DictFS(FILES), config=server_cfg)
    link, ground, _, clock = make_pair([client], [server], cfg)
    getattr(client, start)(path, target=(1, 1), now_s=0.0, **kw)
    pump(link, clock, until=lambda: not client.busy and link.in_flight() == 0)
    (event,) = ground.events
    return event, server


@pytest.mark.parametrize("cfg", LOSSY)
def test_list_directory(cfg: LinkConfig) -> None:
    event, _ = run(cfg, "start_list", "/fs/microsd/log/2026-12-16")
    assert isinstance(event, ListComplete)
    assert sorted(event.entries, key=lambda e: e.name) == [
        DirEntry(f"{i:02d}_00_00.ulg", False, 100 * i) for i in range(30)
    ]


@pytest.mark.parametrize("cfg", LOSSY)
@pytest.mark.parametrize("burst", [True, False], ids=["burst", "read"])
@pytest.mark.parametrize("rules", ["px4", "ardupilot"])
def test_download(cfg: LinkConfig, burst: bool, rules: str) -> None:
    event, server = run(cfg, "start_download", "/fs/microsd/big.bin", rules, burst=burst)
    assert isinstance(event, DownloadComplete), event
    assert event.data == BIG
    assert server.open_sessions == ()  # terminated (or reset by the next open)


def test_download_with_a_drop_pattern_fills_the_gaps_of_a_burst() -> None:
    # every 5th frame lost in both directions: bursts come back with holes
    cfg = LinkConfig(drop_pattern=(False, False, False, False, True))
    event, _ = run(cfg, "start_download", "/fs/microsd/big.bin")
    assert isinstance(event, DownloadComplete)
    assert event.data == BIG


def test_empty_file_crc_and_errors() -> None:
    event, _ = run(LinkConfig(), "start_download", "/fs/microsd/empty")
    assert isinstance(event, DownloadComplete)
    assert event.data == b""
    event, _ = run(LinkConfig(loss=0.2, seed=3), "start_crc32", "/fs/microsd/big.bin")
    assert isinstance(event, Crc32Complete)
    assert event.crc32 == crc32(BIG)
    event, _ = run(LinkConfig(), "start_download", "/fs/microsd/none")
    assert isinstance(event, FtpTransferFailed)
    assert isinstance(event.error, FtpError)
    assert event.error.error == p.ERR_FILE_NOT_FOUND
    event, _ = run(LinkConfig(), "start_list", "/nowhere")
    assert isinstance(event, FtpTransferFailed)
    assert event.operation == "list"


def test_silent_server_times_out_and_busy_is_refused() -> None:
    client = FtpClient(config=FtpClientConfig(timeout_s=0.5, retries=3))
    link, ground, _, clock = make_pair([client], [], LinkConfig())
    client.start_list("/", target=(1, 1), now_s=0.0)
    with pytest.raises(FtpBusy):
        client.start_download("/x", target=(1, 1), now_s=0.0)
    pump(link, clock)
    (event,) = ground.events
    assert isinstance(event, FtpTransferFailed)
    assert isinstance(event.error, ProtocolTimeout)
    assert clock[0] == pytest.approx(2.0)  # four sends, 0.5 s apart, then the failure
    assert not client.busy


@pytest.mark.parametrize("rules", ["px4", "ardupilot"])
def test_a_session_left_open_is_reset_once(rules: str) -> None:
    server = FtpServer(DictFS(FILES), config=FtpServerConfig(rules=rules))  # type: ignore[arg-type]
    ask(server, path_rq(0, p.OPEN_FILE_RO, "/fs/microsd/empty"), src=(250, 1))
    assert server.open_sessions == (0,)  # another station opened it and never terminated
    client = FtpClient(system_id=255, component_id=190)
    link, ground, _, clock = make_pair([client], [server], LinkConfig())
    client.start_download("/fs/microsd/big.bin", target=(1, 1), now_s=0.0)
    pump(link, clock, until=lambda: not client.busy and link.in_flight() == 0)
    (event,) = ground.events
    assert isinstance(event, DownloadComplete)
    assert event.data == BIG
