"""FtpServer alone: each operation and error code, the sequence numbers, the re-sent last reply
on a duplicated request, sessions, and a fuzz of random payloads (nothing may raise, every
reply encodes)."""

from __future__ import annotations

import struct
from collections.abc import Sequence

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.ftp import (
    DirEntry,
    FtpServer,
    FtpServerConfig,
    Payload,
    RamFileSystem,
    crc32,
)
from mavswarm.mavlink.ftp import protocol as p
from mavswarm.mavlink.ftp.server import ftp_message

from .lossy import wire

GCS = (255, 190)


class DictFS:
    """A tiny in-memory file system: ``files`` maps full paths to contents."""

    def __init__(self, files: dict[str, bytes]) -> None:
        self.files = files

    def list_dir(self, path: str) -> Sequence[DirEntry] | None:
        prefix = path.rstrip("/") + "/"
        names: dict[str, DirEntry] = {}
        for full, content in self.files.items():
            if not full.startswith(prefix):
                continue
            head, _, rest = full[len(prefix) :].partition("/")
            names[head] = DirEntry(head, True) if rest else DirEntry(head, False, len(content))
        return list(names.values()) if names else None

    def read(self, path: str) -> bytes | None:
        return self.files.get(path)


def bitwise_crc32(data: bytes) -> int:
    crc = 0
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc


CONTENT = bytes(range(256)) * 3 + b"tail"  # 772 bytes: 3 full packets and a partial one
FS = DictFS({"/log/a.ulg": CONTENT, "/log/sub/b.txt": b"hello", "/etc/x": b""})


def ask(server: FtpServer, rq: Payload, src: tuple[int, int] = GCS) -> list[Payload]:
    msg = wire(ftp_message(rq, (1, 1)), *src)
    server.handle(msg, 0.0)
    out = []
    for m in server.drain():
        assert (m.target_system, m.target_component) == src
        out.append(Payload.unpack(bytes(wire(m, 1, 1).payload)))
    return out


def path_rq(seq: int, opcode: int, path: str, offset: int = 0) -> Payload:
    data = path.encode() + b"\0"
    return Payload(seq, 0, opcode, len(data), offset=offset, data=data)


def test_list_directory_entries_offsets_and_eof() -> None:
    s = FtpServer(FS)
    (r,) = ask(s, path_rq(7, p.LIST_DIRECTORY, "/log"))
    assert (r.opcode, r.req_opcode, r.seq) == (p.ACK, p.LIST_DIRECTORY, 8)
    assert r.data == b"Fa.ulg\t772\0Dsub\0"
    assert p.decode_entries(r.data) == [DirEntry("a.ulg", False, 772), DirEntry("sub", True)]
    (r,) = ask(s, path_rq(8, p.LIST_DIRECTORY, "/log", offset=1))
    assert r.data == b"Dsub\0"
    (r,) = ask(s, path_rq(9, p.LIST_DIRECTORY, "/log", offset=2))
    assert (r.opcode, r.data) == (p.NAK, bytes([p.ERR_EOF]))
    (r,) = ask(s, path_rq(10, p.LIST_DIRECTORY, "/nope"))
    assert (r.opcode, r.data) == (p.NAK, bytes([p.ERR_FILE_NOT_FOUND]))


def test_long_listing_is_split_and_overlong_names_are_skipped() -> None:
    files = {f"/d/file{i:03d}.bin": bytes(i) for i in range(40)}
    files["/d/" + "x" * 300] = b"1"
    s = FtpServer(DictFS(files))
    offset, seen, seq = 0, [], 0
    while True:
        (r,) = ask(s, path_rq(seq, p.LIST_DIRECTORY, "/d", offset))
        seq += 1
        if r.opcode == p.NAK:
            assert r.data == bytes([p.ERR_EOF])
            break
        assert r.size <= p.MAX_DATA
        entries = p.decode_entries(r.data)
        offset += len(entries)
        seen.extend(entries)
    assert len(seen) == 41
    assert seen.count(None) == 1  # the 300-character name went as "S"
    assert {e.name for e in seen if e is not None} == {f"file{i:03d}.bin" for i in range(40)}


def test_open_read_eof_terminate_and_sessions() -> None:
    s = FtpServer(FS)
    (r,) = ask(s, path_rq(0, p.OPEN_FILE_RO, "/log/a.ulg"))
    assert r.opcode == p.ACK
    assert struct.unpack("<I", r.data) == (772,)
    session = r.session
    (r,) = ask(s, path_rq(1, p.OPEN_FILE_RO, "/log/sub/b.txt"))
    assert r.data == bytes([p.ERR_NO_SESSIONS_AVAILABLE])  # PX4: one session
    (r,) = ask(s, Payload(2, session, p.READ_FILE, 239, offset=700))
    assert (r.opcode, r.offset, r.data) == (p.ACK, 700, CONTENT[700:])
    (r,) = ask(s, Payload(3, session, p.READ_FILE, 10, offset=5))
    assert r.data == CONTENT[5:15]
    (r,) = ask(s, Payload(4, session, p.READ_FILE, 239, offset=772))
    assert r.data == bytes([p.ERR_EOF])
    (r,) = ask(s, Payload(5, session + 1, p.READ_FILE, 239))
    assert r.data == bytes([p.ERR_INVALID_SESSION])
    (r,) = ask(s, Payload(6, session, p.TERMINATE_SESSION, 0))
    assert r.opcode == p.ACK
    assert s.open_sessions == ()
    (r,) = ask(s, Payload(7, session, p.TERMINATE_SESSION, 0))
    assert r.data == bytes([p.ERR_INVALID_SESSION])
    (r,) = ask(s, path_rq(8, p.OPEN_FILE_RO, "/missing"))
    assert r.data == bytes([p.ERR_FILE_NOT_FOUND])
    ask(s, path_rq(9, p.OPEN_FILE_RO, "/etc/x"))
    assert s.open_sessions == (0,)
    (r,) = ask(s, Payload(10, 0, p.RESET_SESSIONS, 0))
    assert r.opcode == p.ACK
    assert s.open_sessions == ()


def test_burst_numbers_its_packets_and_completes_at_eof_or_its_length() -> None:
    s = FtpServer(FS, config=FtpServerConfig(burst_packets=2))
    ask(s, path_rq(0, p.OPEN_FILE_RO, "/log/a.ulg"))
    rs = ask(s, Payload(1, 0, p.BURST_READ_FILE, 239, offset=0))
    assert [(r.seq, r.offset, r.size, r.burst_complete) for r in rs] == [
        (2, 0, 239, 0),
        (3, 239, 239, 1),
    ]
    rs = ask(s, Payload(4, 0, p.BURST_READ_FILE, 239, offset=478))
    assert [(r.offset, r.size, r.burst_complete) for r in rs] == [(478, 239, 0), (717, 55, 1)]
    assert b"".join(r.data for r in rs) == CONTENT[478:]


def test_duplicate_request_gets_the_stored_reply_not_a_second_run() -> None:
    s = FtpServer(FS)
    open_rq = path_rq(41, p.OPEN_FILE_RO, "/log/a.ulg")
    (first,) = ask(s, open_rq)
    (again,) = ask(s, open_rq)  # the ACK was lost: same bytes again
    assert again == first
    assert again.opcode == p.ACK
    (other,) = ask(s, open_rq, src=(250, 1))  # another station: a new request
    assert other.data == bytes([p.ERR_NO_SESSIONS_AVAILABLE])
    (term,) = ask(s, Payload(42, 0, p.TERMINATE_SESSION, 0))
    (term2,) = ask(s, Payload(42, 0, p.TERMINATE_SESSION, 0))
    assert term2 == term
    assert term.opcode == p.ACK


def test_crc32_writes_refused_unknown_opcodes_and_sizes() -> None:
    s = FtpServer(FS)
    (r,) = ask(s, path_rq(0, p.CALC_FILE_CRC32, "/log/a.ulg"))
    assert struct.unpack("<I", r.data) == (bitwise_crc32(CONTENT),) == (crc32(CONTENT),)
    for i, op in enumerate(sorted(p.WRITE_OPCODES)):
        (r,) = ask(s, path_rq(10 + i, op, "/log/new"))
        assert (r.opcode, r.req_opcode, r.data) == (p.NAK, op, bytes([p.ERR_FAIL_ERRNO, p.EROFS]))
    (r,) = ask(s, Payload(30, 0, 16, 0))  # ListDirectoryWithTime: MAVSDK falls back on this
    assert r.data == bytes([p.ERR_UNKNOWN_COMMAND])
    raw = bytearray(Payload(31, 0, p.READ_FILE, 0).pack())
    raw[4] = 240  # size beyond the 239 data bytes
    msg = mav.MAVLink_file_transfer_protocol_message(0, 1, 1, list(raw))
    s.handle(wire(msg, *GCS), 0.0)
    (r,) = [Payload.unpack(bytes(m.payload)) for m in s.drain()]
    assert r.data == bytes([p.ERR_INVALID_DATA_SIZE])
    (r,) = ask(s, Payload(32, 0, p.NONE, 0))
    assert r.opcode == p.ACK


def test_addressing_and_replies_of_other_servers_are_ignored() -> None:
    s = FtpServer(FS, system_id=1, component_id=1)
    for target in ((2, 1), (1, 5)):
        s.handle(wire(ftp_message(path_rq(0, p.LIST_DIRECTORY, "/log"), target), *GCS), 0.0)
    s.handle(wire(ftp_message(Payload(0, 0, p.ACK, 0), (1, 1)), *GCS), 0.0)
    assert s.drain() == []
    s.handle(wire(ftp_message(path_rq(0, p.LIST_DIRECTORY, "/log"), (0, 0)), *GCS), 0.0)
    assert len(s.drain()) == 1


def test_ardupilot_rules_for_sessions_and_bursts() -> None:
    s = FtpServer(FS, config=FtpServerConfig(rules="ardupilot", burst_packets=8))
    (r,) = ask(s, Payload(0, 7, p.READ_FILE, 10))
    assert r.data == bytes([p.ERR_FILE_NOT_FOUND])  # no open file
    (r,) = ask(s, Payload(1, 7, p.OPEN_FILE_RO, 11, data=b"/log/a.ulg\0"))
    assert (r.opcode, r.session) == (p.ACK, 7)  # the client's session number
    (r,) = ask(s, Payload(2, 7, p.OPEN_FILE_RO, 15, data=b"/log/sub/b.txt\0"))
    assert r.data == bytes([p.ERR_FAIL])  # one open file
    rs = ask(s, Payload(3, 7, p.BURST_READ_FILE, 239, offset=500))
    assert [(x.opcode, x.seq, x.offset) for x in rs] == [
        (p.ACK, 4, 500),
        (p.ACK, 5, 739),
        (p.NAK, 6, 772),
    ]
    assert rs[-1].data == bytes([p.ERR_EOF])
    (r,) = ask(s, Payload(4, 9, p.TERMINATE_SESSION, 0))
    assert r.opcode == p.ACK
    (r,) = ask(s, Payload(5, 9, p.TERMINATE_SESSION, 0))
    assert r.opcode == p.ACK  # nothing open: still ACK
    ask(s, Payload(6, 3, p.OPEN_FILE_RO, 11, data=b"/log/a.ulg\0"))
    msg = wire(
        ftp_message(Payload(7, 3, p.OPEN_FILE_RO, 15, data=b"/log/sub/b.txt\0"), (1, 1)), *GCS
    )
    s.handle(msg, 10.0)  # the first file was left idle for more than 3 s: it is closed
    (r,) = [Payload.unpack(bytes(m.payload)) for m in s.drain()]
    assert (r.opcode, r.data) == (p.ACK, struct.pack("<I", 5))


def test_ardupilot_rules_for_writes() -> None:
    fs = RamFileSystem(["/APM"])
    s = FtpServer(fs, config=FtpServerConfig(rules="ardupilot"))
    (r,) = ask(s, Payload(0, 4, p.CREATE_FILE, 10, data=b"/APM/x.lua"))
    assert (r.opcode, r.session) == (p.ACK, 4)
    (r,) = ask(s, Payload(1, 4, p.WRITE_FILE, 3, offset=0, data=b"abc"))
    assert (r.opcode, r.size, r.offset) == (p.ACK, 0, 0)
    (r,) = ask(s, Payload(2, 4, p.READ_FILE, 3))
    assert r.data == bytes([p.ERR_FAIL])  # a write session
    ask(s, Payload(3, 4, p.TERMINATE_SESSION, 0))
    (r,) = ask(s, Payload(4, 4, p.TRUNCATE_FILE, 10, data=b"/APM/x.lua"))
    assert r.data == bytes([p.ERR_FAIL])
    assert fs.read("/APM/x.lua") == b"abc"


class BrokenFS:
    def list_dir(self, path: str) -> Sequence[DirEntry] | None:
        raise RuntimeError("disk on fire")

    def read(self, path: str) -> bytes | None:
        raise RuntimeError("disk on fire")


def test_a_failing_file_system_is_answered_fail() -> None:
    s = FtpServer(BrokenFS())
    for op in (p.LIST_DIRECTORY, p.OPEN_FILE_RO, p.CALC_FILE_CRC32):
        (r,) = ask(s, path_rq(op, op, "/x"))
        assert r.data == bytes([p.ERR_FAIL])


FRAMES = st.lists(
    st.tuples(
        st.binary(min_size=0, max_size=251),
        st.sampled_from([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 128, 129, 200]),
        st.integers(0, 0xFFFF),
    ),
    min_size=1,
    max_size=12,
)


def fuzz_server(s: FtpServer, frames: list[tuple[bytes, int, int]]) -> None:
    packer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    for raw, opcode, seq in frames:
        b = bytearray(raw.ljust(251, b"\0"))
        if len(raw) < 4:  # biased: a valid opcode and a known path half of the time
            b[3] = opcode
            b[0:2] = seq.to_bytes(2, "little")
            path = b"/log/a.ulg\0"
            b[4] = len(path)
            b[12 : 12 + len(path)] = path
        msg = mav.MAVLink_file_transfer_protocol_message(0, 1, 1, list(b))
        s.handle(wire(msg, *GCS), 0.0)
        for out in s.drain():
            out.pack(packer)
            reply = Payload.unpack(bytes(out.payload))
            assert reply.opcode in (p.ACK, p.NAK)
            assert reply.size <= p.MAX_DATA


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames=FRAMES)
def test_fuzz_random_payloads_never_raise_and_replies_encode(
    frames: list[tuple[bytes, int, int]],
) -> None:
    fuzz_server(FtpServer(FS, config=FtpServerConfig(burst_packets=3)), frames)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames=FRAMES, rules=st.sampled_from(["px4", "ardupilot"]))
def test_fuzz_a_writable_server(frames: list[tuple[bytes, int, int]], rules: str) -> None:
    fs = RamFileSystem(["/log"], capacity_bytes=100_000)
    fs.create("/log/a.ulg", truncate=True)
    fs.write("/log/a.ulg", 0, CONTENT)
    cfg = FtpServerConfig(burst_packets=3, rules=rules)  # type: ignore[arg-type]
    fuzz_server(FtpServer(fs, config=cfg), frames)
    assert fs.used_bytes <= 100_000
