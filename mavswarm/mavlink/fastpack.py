"""A fast MAVLink 2 frame packer for pymavlink message objects, byte-identical to pymavlink's
generated ``pack`` for unsigned frames.

Reference: the MAVLink developer guide, "Serialization" (https://mavlink.io/en/guide/
serialization.html): a MAVLink 2 frame is ``0xFD``, payload length, incompat flags, compat
flags, sequence, system id, component id, 24-bit message id, the payload (fields ordered by
size, trailing zero bytes stripped, at least one byte kept), and the X.25 CRC
(CRC-16/MCRF4XX) over everything after the magic byte plus the message's CRC_EXTRA byte.

pymavlink builds a header object and a bytearray per frame; here each message class gets one
precompiled :class:`struct.Struct` and an attribute getter generated from the class's own
metadata (``ordered_fieldnames``, ``array_lengths``, ``fieldtypes``; char arrays travel as the
``_<name>_raw`` bytes pymavlink keeps), and the CRC is computed in C: ``fastcrc``'s
``mcrf4xx`` where it is installed, else :func:`binascii.crc_hqx` (the same polynomial,
unreflected) on bit-reversed bytes. A class the generator cannot handle returns ``None`` from
:func:`packer_for`, and the caller falls back to pymavlink's ``pack``.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Callable
from typing import Any

MAGIC_V2 = 0xFD
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_REVERSE = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))


def _crc_x25_hqx(data: bytes) -> int:
    """CRC-16/MCRF4XX (init 0xFFFF, reflected) through the unreflected CCITT CRC in C: a
    reflected CRC equals the bit-reversed unreflected CRC of the bit-reversed bytes."""
    c = binascii.crc_hqx(data.translate(_REVERSE), 0xFFFF)
    return _REVERSE[c & 0xFF] << 8 | _REVERSE[c >> 8]


def _fastcrc() -> Callable[[bytes], int] | None:
    try:
        from fastcrc import crc16  # type: ignore[import-not-found,unused-ignore]
    except ImportError:  # optional: pymavlink uses it too when it is installed
        return None
    mcrf4xx = crc16.mcrf4xx

    def crc(data: bytes) -> int:
        return int(mcrf4xx(data, 0xFFFF))

    return crc


crc_x25: Callable[[bytes], int] = _fastcrc() or _crc_x25_hqx
"""CRC-16/MCRF4XX of ``data`` from 0xFFFF (the MAVLink checksum, CRC_EXTRA included by the
caller)."""

Packer = Callable[[Any, int, int, int], bytes]  # (msg, seq, sysid, compid) -> frame
_PACKERS: dict[type, Packer | None] = {}


def _payload_getter(cls: Any) -> Callable[[Any], bytes] | None:
    """``msg -> packed payload`` (full length) for a pymavlink message class, or None."""
    names = list(cls.ordered_fieldnames)
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    lengths = list(cls.array_lengths)
    if len(lengths) != len(names):
        return None
    # array_lengths follow the wire (ordered) order in pymavlink's generated classes
    args: list[str] = []
    for name, n in zip(names, lengths, strict=True):
        if not name.isidentifier():
            return None
        if types.get(name) == "char":
            args.append(f"m._{name}_raw")
        elif n:
            args.extend(f"m.{name}[{k}]" for k in range(n))
        else:
            args.append(f"m.{name}")
    src = f"def get(m):\n    return pack({', '.join(args)})\n"
    scope: dict[str, Any] = {"pack": cls.unpacker.pack}
    exec(compile(src, f"<fastpack {cls.__name__}>", "exec"), scope)  # generated from metadata
    getter: Callable[[Any], bytes] = scope["get"]
    return getter


def _make_packer(cls: Any) -> Packer | None:
    try:
        getter = _payload_getter(cls)
        msgid = int(cls.id)
        extra = bytes([int(cls.crc_extra)])
    except (AttributeError, TypeError, ValueError, SyntaxError):
        return None
    if getter is None:
        return None
    header = _HEADER.pack
    crc_pack = _CRC.pack
    crc = crc_x25
    id_lo, id_hi = msgid & 0xFFFF, msgid >> 16

    def pack(msg: Any, seq: int, sysid: int, compid: int) -> bytes:
        payload = getter(msg).rstrip(b"\x00") or b"\x00"
        body = header(MAGIC_V2, len(payload), 0, 0, seq, sysid, compid, id_lo, id_hi) + payload
        return body + crc_pack(crc(body[1:] + extra))

    return pack


def packer_for(cls: type) -> Packer | None:
    """The fast packer of a pymavlink message class (cached), None where there is none."""
    try:
        return _PACKERS[cls]
    except KeyError:
        p = _PACKERS[cls] = _make_packer(cls)
        return p


def pack_v2(msg: Any, seq: int, sysid: int, compid: int) -> bytes | None:
    """The unsigned MAVLink 2 frame of ``msg`` (None where the class has no fast packer);
    raises what pymavlink would raise for a value its field cannot carry."""
    p = packer_for(type(msg))
    return None if p is None else p(msg, seq, sysid, compid)
