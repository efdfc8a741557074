"""The fast MAVLink 2 packer gives pymavlink's bytes for every message of the dialect."""

from __future__ import annotations

import binascii
import random
import struct
from typing import Any

import pytest

from mavswarm.mavlink import fastpack
from mavswarm.mavlink.codec import Codec
from mavswarm.mavlink.dialect import mavlink as mav

_INT_BITS = {"int8_t": 8, "int16_t": 16, "int32_t": 32, "int64_t": 64}
_UINT_BITS = {"uint8_t": 8, "uint16_t": 16, "uint32_t": 32, "uint64_t": 64}


def _value(rng: random.Random, wire: str, zero: bool) -> Any:
    if wire in _UINT_BITS:
        return 0 if zero else rng.randrange(0, 1 << _UINT_BITS[wire])
    if wire in _INT_BITS:
        half = 1 << (_INT_BITS[wire] - 1)
        return 0 if zero else rng.randrange(-half, half)
    return 0.0 if zero else rng.uniform(-1e6, 1e6)


def _random_message(cls: Any, rng: random.Random) -> Any:
    """An instance of ``cls`` with random field values; some fields (often the trailing ones)
    zero, so that MAVLink 2's trailing-zero truncation is exercised."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    zero_from = rng.randrange(len(cls.fieldnames) + 1)
    values: list[Any] = []
    for k, (name, wire) in enumerate(zip(cls.fieldnames, cls.fieldtypes, strict=True)):
        zero = k >= zero_from
        n = lengths[name]
        if wire == "char":
            size = 0 if zero else rng.randrange(0, n + 1)
            values.append(bytes(rng.randrange(32, 127) for _ in range(size)))
        elif n:
            values.append([_value(rng, wire, zero) for _ in range(n)])
        else:
            values.append(_value(rng, wire, zero))
    return cls(*values)


def _pymavlink_frame(msg: Any, seq: int, sysid: int, compid: int) -> bytes:
    link = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    link.seq = seq
    return bytes(msg.pack(link))


def test_every_message_class_packs_as_pymavlink() -> None:
    rng = random.Random(7)
    classes = sorted(set(mav.mavlink_map.values()), key=lambda c: c.id)
    assert len(classes) > 200
    for cls in classes:
        assert fastpack.packer_for(cls) is not None, cls.__name__
        for _ in range(3):
            msg = _random_message(cls, rng)
            seq, sysid, compid = rng.randrange(256), rng.randrange(1, 256), rng.randrange(256)
            expected = _pymavlink_frame(msg, seq, sysid, compid)
            assert fastpack.pack_v2(msg, seq, sysid, compid) == expected, cls.__name__


def test_the_fallback_crc_equals_the_c_crc() -> None:
    rng = random.Random(3)
    for size in (0, 1, 2, 17, 280):
        data = bytes(rng.randrange(256) for _ in range(size))
        reference = mav.x25crc(data).crc
        assert fastpack._crc_x25_hqx(data) == reference
        assert fastpack.crc_x25(data) == reference
    assert binascii.crc_hqx(b"", 0xFFFF) == 0xFFFF


def test_an_all_zero_payload_keeps_one_byte() -> None:
    msg = mav.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0)
    frame = fastpack.pack_v2(msg, 0, 1, 1)
    assert frame is not None
    assert frame[1] == 1
    assert frame == _pymavlink_frame(msg, 0, 1, 1)


def test_a_value_outside_its_field_raises_as_pymavlink_does() -> None:
    msg = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    msg.type = 300  # bypassing the stub's saturating builder
    with pytest.raises(struct.error):
        fastpack.pack_v2(msg, 0, 1, 1)
    with pytest.raises(struct.error):
        _pymavlink_frame(msg, 0, 1, 1)


def test_codec_encode_keeps_sequence_header_and_stats() -> None:
    fast, slow = Codec(5, 1), Codec(5, 1)
    slow_link = slow._out
    total = 0
    for k in range(300):
        msg = mav.MAVLink_system_time_message(10**15 + k, k)
        ref = mav.MAVLink_system_time_message(10**15 + k, k)
        sysid = 5 if k % 3 else 9
        frame = fast.encode(msg, src_system=sysid, src_component=1)
        slow._switch_sender(sysid, 1)
        expected = bytes(ref.pack(slow_link))
        slow_link.seq = (slow_link.seq + 1) & 0xFF
        assert frame == expected
        assert msg.get_seq() == ref.get_seq()
        assert msg.get_srcSystem() == sysid
        assert bytes(msg.get_msgbuf()) == expected
        total += len(expected)
    assert (fast.stats.frames_out, fast.stats.bytes_out) == (300, total)


def test_encode_frame_leaves_the_message_alone() -> None:
    codec = Codec(5, 1)
    msg = mav.MAVLink_system_time_message(1, 2)
    first = codec.encode_frame(msg, src_system=7, src_component=1)
    second = codec.encode_frame(msg, src_system=7, src_component=1)
    assert msg.get_seq() == 0
    assert msg.get_srcSystem() == 0
    assert (first[4], second[4], first[5]) == (0, 1, 7)
