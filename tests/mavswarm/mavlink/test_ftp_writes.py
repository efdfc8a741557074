"""FtpServer's write operations over RamFileSystem: create, write at offsets, read back,
truncate, rename, remove, directories, and the errno NAKs (FileExists, FileNotFound, the
errno of ENOTEMPTY, InvalidSession for a write on a read session)."""

from __future__ import annotations

import errno
import struct

import pytest

from mavswarm.mavlink.ftp import DirEntry, FtpServer, Payload, RamFileSystem
from mavswarm.mavlink.ftp import protocol as p

from .test_ftp_server import ask, path_rq


def write_rq(seq: int, session: int, offset: int, data: bytes) -> Payload:
    return Payload(seq, session, p.WRITE_FILE, len(data), offset=offset, data=data)


def test_create_write_read_truncate_rename_remove() -> None:
    fs = RamFileSystem(["/fs/microsd"])
    s = FtpServer(fs)
    (r,) = ask(s, path_rq(0, p.CREATE_FILE, "/fs/microsd/up.bin"))
    assert r.opcode == p.ACK
    session = r.session
    (r,) = ask(s, write_rq(1, session, 0, b"hello "))
    assert struct.unpack("<I", r.data) == (6,)
    ask(s, write_rq(2, session, 10, b"world"))  # a gap is zero-filled
    (r,) = ask(s, Payload(3, session, p.READ_FILE, 10))
    assert r.data == bytes([p.ERR_INVALID_SESSION])  # no reads on a write session
    (r,) = ask(s, Payload(4, session, p.TERMINATE_SESSION, 0))
    assert r.opcode == p.ACK
    assert fs.read("fs/microsd/up.bin") == b"hello \0\0\0\0world"
    (r,) = ask(s, Payload(5, 0, p.TRUNCATE_FILE, 19, offset=5, data=b"/fs/microsd/up.bin\0"))
    assert r.opcode == p.ACK
    assert fs.read("/fs/microsd/up.bin") == b"hello"
    rename = b"/fs/microsd/up.bin\0/fs/microsd/new.bin\0"
    (r,) = ask(s, Payload(6, 0, p.RENAME, len(rename), data=rename))
    assert r.opcode == p.ACK
    assert fs.list_dir("/fs/microsd") == [DirEntry("new.bin", False, 5)]
    (r,) = ask(s, path_rq(7, p.CALC_FILE_CRC32, "/fs/microsd/new.bin"))
    assert struct.unpack("<I", r.data) == (p.crc32(b"hello"),)
    (r,) = ask(s, path_rq(8, p.REMOVE_FILE, "/fs/microsd/new.bin"))
    assert r.opcode == p.ACK
    (r,) = ask(s, path_rq(9, p.REMOVE_FILE, "/fs/microsd/new.bin"))
    assert r.data == bytes([p.ERR_FILE_NOT_FOUND])


def test_directories_and_their_errors() -> None:
    fs = RamFileSystem()
    s = FtpServer(fs)
    (r,) = ask(s, path_rq(0, p.CREATE_DIRECTORY, "/a"))
    assert r.opcode == p.ACK
    (r,) = ask(s, path_rq(1, p.CREATE_DIRECTORY, "/a"))
    assert r.data == bytes([p.ERR_FILE_EXISTS])
    (r,) = ask(s, path_rq(2, p.CREATE_DIRECTORY, "/x/y"))
    assert r.data == bytes([p.ERR_FILE_NOT_FOUND])
    ask(s, path_rq(3, p.CREATE_FILE, "/a/f"))
    ask(s, Payload(4, 0, p.TERMINATE_SESSION, 0))
    (r,) = ask(s, path_rq(5, p.REMOVE_DIRECTORY, "/a"))
    assert r.data == bytes([p.ERR_FAIL_ERRNO, errno.ENOTEMPTY])
    (r,) = ask(s, path_rq(6, p.OPEN_FILE_WO, "/a/f"))  # an existing file, not truncated
    ask(s, write_rq(7, r.session, 0, b"abc"))
    ask(s, Payload(8, r.session, p.TERMINATE_SESSION, 0))
    rename = b"/a\0/b\0"
    ask(s, Payload(9, 0, p.RENAME, len(rename), data=rename))
    assert fs.read("/b/f") == b"abc"
    assert fs.list_dir("/") == [DirEntry("b", True)]
    ask(s, path_rq(10, p.REMOVE_FILE, "/b/f"))
    (r,) = ask(s, path_rq(11, p.REMOVE_DIRECTORY, "/b"))
    assert r.opcode == p.ACK
    assert fs.list_dir("/") == []
    (r,) = ask(s, path_rq(12, p.CREATE_FILE, "/../etc"))
    assert r.data == bytes([p.ERR_FAIL_ERRNO, errno.EINVAL])
    (r,) = ask(s, write_rq(13, 0, 0, b"x"))
    assert r.data == bytes([p.ERR_INVALID_SESSION])


def test_ramfs_refusals_are_oserrors() -> None:
    fs = RamFileSystem(["d"])
    with pytest.raises(IsADirectoryError):
        fs.create("d", truncate=True)
    with pytest.raises(FileNotFoundError):
        fs.write("d/none", 0, b"x")
    with pytest.raises(OSError, match="invalid target"):
        fs.rename("d", "d/inside")
    fs.create("d/f", truncate=False)
    fs.truncate("d/f", 3)
    assert fs.read("d/f") == b"\0\0\0"
    with pytest.raises(OSError, match="too large"):
        fs.write("d/f", 2**40, b"x")


def test_capacity_bounds_what_clients_can_store() -> None:
    fs = RamFileSystem(capacity_bytes=1000)
    s = FtpServer(fs)
    (r,) = ask(s, path_rq(0, p.CREATE_FILE, "/big"))
    (r,) = ask(s, write_rq(1, r.session, 2**20, b"x"))  # a megabyte of zeros: refused
    assert r.data == bytes([p.ERR_FAIL_ERRNO, errno.ENOSPC])
    (r,) = ask(s, write_rq(2, 0, 0, b"y" * 200))
    assert r.opcode == p.ACK
    ask(s, Payload(3, 0, p.TERMINATE_SESSION, 0))
    for i in range(20):
        ask(s, path_rq(4 + i, p.CREATE_DIRECTORY, f"/d{i}"))
    assert fs.used_bytes <= 1000
    assert len(fs.dirs) < 20
