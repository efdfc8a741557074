"""The wire format of MAVLink FTP: the payload carried in FILE_TRANSFER_PROTOCOL, its opcodes
and error codes, directory entries and the CRC-32 of ``CalcFileCRC32``. No state, no IO.

Reference: the MAVLink developer guide, "File Transfer Protocol (FTP)"
(https://mavlink.io/en/services/ftp.html), and the two implementations that define what the
guide leaves open: PX4's ``MavlinkFTP`` (src/modules/mavlink/mavlink_ftp.cpp) and ArduPilot's
``GCS_FTP`` (libraries/GCS_MAVLink/GCS_FTP.cpp).

The 251-byte payload (little-endian): ``seq_number`` uint16, ``session`` uint8, ``opcode``
uint8, ``size`` uint8 (bytes used in ``data``), ``req_opcode`` uint8 (the request a reply
answers), ``burst_complete`` uint8, a padding byte, ``offset`` uint32, ``data`` 239 bytes.
A NAK carries the error code in ``data[0]`` (and for ``FAIL_ERRNO`` the errno in ``data[1]``).
Directory listings are ``\\0``-separated entries: ``F<name>\\t<size>``, ``D<name>`` or ``S``
(skip).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

HEADER_LEN = 12
MAX_DATA = 239  # data bytes in one payload (251 - 12)
PAYLOAD_LEN = HEADER_LEN + MAX_DATA
_HEADER = struct.Struct("<HBBBBBxI")

# opcodes (the guide's table; PX4 ``Opcode``, ArduPilot ``FTP_OP``)
NONE = 0
TERMINATE_SESSION = 1
RESET_SESSIONS = 2
LIST_DIRECTORY = 3
OPEN_FILE_RO = 4
READ_FILE = 5
CREATE_FILE = 6
WRITE_FILE = 7
REMOVE_FILE = 8
CREATE_DIRECTORY = 9
REMOVE_DIRECTORY = 10
OPEN_FILE_WO = 11
TRUNCATE_FILE = 12
RENAME = 13
CALC_FILE_CRC32 = 14
BURST_READ_FILE = 15
ACK = 128
NAK = 129

WRITE_OPCODES = frozenset(
    {
        CREATE_FILE,
        WRITE_FILE,
        REMOVE_FILE,
        CREATE_DIRECTORY,
        REMOVE_DIRECTORY,
        OPEN_FILE_WO,
        TRUNCATE_FILE,
        RENAME,
    }
)

# NAK error codes (data[0])
ERR_NONE = 0
ERR_FAIL = 1
ERR_FAIL_ERRNO = 2
ERR_INVALID_DATA_SIZE = 3
ERR_INVALID_SESSION = 4
ERR_NO_SESSIONS_AVAILABLE = 5
ERR_EOF = 6
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_EXISTS = 8
ERR_FILE_PROTECTED = 9
ERR_FILE_NOT_FOUND = 10

ERROR_NAMES = {
    ERR_NONE: "None",
    ERR_FAIL: "Fail",
    ERR_FAIL_ERRNO: "FailErrno",
    ERR_INVALID_DATA_SIZE: "InvalidDataSize",
    ERR_INVALID_SESSION: "InvalidSession",
    ERR_NO_SESSIONS_AVAILABLE: "NoSessionsAvailable",
    ERR_EOF: "EOF",
    ERR_UNKNOWN_COMMAND: "UnknownCommand",
    ERR_FILE_EXISTS: "FileExists",
    ERR_FILE_PROTECTED: "FileProtected",
    ERR_FILE_NOT_FOUND: "FileNotFound",
}

EROFS = 30  # errno of a write to a read-only file system (POSIX)


@dataclass(frozen=True)
class Payload:
    """One decoded FILE_TRANSFER_PROTOCOL payload; ``data`` holds the ``size`` used bytes."""

    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int = 0
    burst_complete: int = 0
    offset: int = 0
    data: bytes = b""

    def pack(self) -> bytes:
        """The 251-byte payload; fields are masked to their widths, ``data`` cut to 239."""
        data = self.data[:MAX_DATA]
        head = _HEADER.pack(
            self.seq & 0xFFFF,
            self.session & 0xFF,
            self.opcode & 0xFF,
            self.size & 0xFF,
            self.req_opcode & 0xFF,
            self.burst_complete & 0xFF,
            self.offset & 0xFFFFFFFF,
        )
        return head + data + bytes(MAX_DATA - len(data))

    @classmethod
    def unpack(cls, raw: bytes | bytearray | list[int]) -> Payload:
        """Decode a payload of any length (MAVLink 2 strips trailing zeros: the rest reads as
        zero); ``data`` is the first ``min(size, 239)`` data bytes."""
        b = bytes(raw)[:PAYLOAD_LEN]
        b = b + bytes(PAYLOAD_LEN - len(b))
        seq, session, opcode, size, req, burst, offset = _HEADER.unpack_from(b)
        data = b[HEADER_LEN : HEADER_LEN + min(size, MAX_DATA)]
        return cls(seq, session, opcode, size, req, burst, offset, data)


@dataclass(frozen=True)
class DirEntry:
    """One entry of a directory: a file (with its size) or a directory."""

    name: str
    is_dir: bool
    size_bytes: int = 0


def encode_entry(entry: DirEntry) -> bytes:
    """The listing text of one entry with its terminating NUL (PX4 ``_workList``)."""
    if entry.is_dir:
        return b"D" + entry.name.encode("utf-8", "replace") + b"\0"
    return b"F" + entry.name.encode("utf-8", "replace") + f"\t{entry.size_bytes}".encode() + b"\0"


def decode_entries(data: bytes) -> list[DirEntry | None]:
    """The entries of one ListDirectory reply, in order; a skip entry (``S``) or one that
    cannot be read is None (it still counts for the next request's offset)."""
    out: list[DirEntry | None] = []
    for raw in data.split(b"\0"):
        if not raw:
            continue
        kind, body = raw[:1], raw[1:].decode("utf-8", "replace")
        if kind == b"D":
            out.append(DirEntry(body, True))
        elif kind == b"F":
            name, _, rest = body.partition("\t")
            size_text = rest.split("\t")[0]
            out.append(DirEntry(name, False, int(size_text) if size_text.isdigit() else 0))
        else:
            out.append(None)
    return out


def crc32(data: bytes) -> int:
    """The CRC-32 of ``CalcFileCRC32``: the reflected polynomial 0xEDB88320 from 0 with no final
    inversion (PX4 ``crc32part(buf, len, 0)``, ArduPilot ``crc_crc32(0, ...)``); zlib's CRC-32
    inverts before and after, so the two differ only by those inversions."""
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


def nak(
    request: Payload, seq: int, error: int, errno: int | None = None, session: int | None = None
) -> Payload:
    """The NAK answering ``request`` with ``error`` (and ``errno`` for FAIL_ERRNO)."""
    data = bytes([error]) if errno is None else bytes([error, errno & 0xFF])
    return Payload(
        seq,
        request.session if session is None else session,
        NAK,
        len(data),
        request.opcode,
        0,
        0,
        data,
    )


def ack(
    request: Payload,
    seq: int,
    data: bytes = b"",
    *,
    offset: int = 0,
    session: int | None = None,
    burst_complete: int = 0,
) -> Payload:
    """The ACK answering ``request``, carrying ``data``."""
    return Payload(
        seq,
        request.session if session is None else session,
        ACK,
        len(data),
        request.opcode,
        burst_complete,
        offset,
        data,
    )


def path_of(request: Payload) -> str:
    """The path a request names in ``data`` (up to the first NUL)."""
    return request.data.split(b"\0", 1)[0].decode("utf-8", "replace")
