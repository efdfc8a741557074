"""Codec: round trips over the whole dialect, MAVLink 1 input, sequence numbers, bad bytes."""

from __future__ import annotations

import itertools

from hypothesis import given, settings
from hypothesis import strategies as st

from mavswarm.mavlink.codec import Codec
from mavswarm.mavlink.dialect import mavlink as mav

from .conftest import messages, same_fields


def heartbeat() -> mav.MAVLink_heartbeat_message:
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, mav.MAV_STATE_ACTIVE, 3
    )


@settings(max_examples=300, deadline=None)
@given(msg=messages, sysid=st.integers(1, 255), compid=st.integers(0, 255))
def test_round_trip_any_message(msg: mav.MAVLink_message, sysid: int, compid: int) -> None:
    tx, rx = Codec(sysid, compid), Codec(255, 190)
    frame = tx.encode(msg)
    assert frame[0] == mav.PROTOCOL_MARKER_V2
    out = rx.decode(frame)
    assert len(out) == 1
    got = out[0]
    assert same_fields(msg, got), (msg, got)
    assert (got.get_srcSystem(), got.get_srcComponent()) == (sysid, compid)
    assert rx.stats.frames_in == 1
    assert rx.stats.bad_frames == rx.stats.bad_bytes == 0


@settings(max_examples=50, deadline=None)
@given(msgs=st.lists(messages, min_size=1, max_size=8), cuts=st.lists(st.integers(0, 4000)))
def test_stream_split_anywhere(msgs: list[mav.MAVLink_message], cuts: list[int]) -> None:
    tx, rx = Codec(1, 1), Codec(2, 1)
    stream = b"".join(tx.encode(m) for m in msgs)
    points = sorted({c % (len(stream) + 1) for c in cuts} | {0, len(stream)})
    got: list[mav.MAVLink_message] = []
    for a, b in itertools.pairwise(points):
        got += rx.decode(stream[a:b])
    assert len(got) == len(msgs)
    assert all(same_fields(a, b) for a, b in zip(msgs, got, strict=True))
    assert [m.get_seq() for m in got] == list(range(len(msgs)))


def test_mavlink1_input_accepted() -> None:
    v1 = mav.MAVLink(None, srcSystem=9, srcComponent=1)
    frame = heartbeat().pack(v1, force_mavlink1=True)
    assert frame[0] == mav.PROTOCOL_MARKER_V1
    out = Codec(255, 190).decode(frame)
    assert [m.get_type() for m in out] == ["HEARTBEAT"]
    assert out[0].get_srcSystem() == 9
    assert out[0].type == mav.MAV_TYPE_QUADROTOR


def test_output_is_mavlink2_even_for_v1_messages() -> None:
    frame = Codec(1, 1).encode(heartbeat())
    assert frame[0] == mav.PROTOCOL_MARKER_V2


def test_sequence_numbers_per_source_system_wrap() -> None:
    tx, rx = Codec(1, 1), Codec(255, 190)
    seqs: dict[int, list[int]] = {1: [], 2: [], 3: []}
    for i in range(600):
        sysid = 1 + i % 3
        (m,) = rx.decode(tx.encode(heartbeat(), src_system=sysid))
        assert m.get_srcSystem() == sysid
        seqs[sysid].append(m.get_seq())
    for got in seqs.values():
        assert got == [i % 256 for i in range(200)]
    assert rx.stats.seq_gaps == 0


def test_sequence_gaps_counted() -> None:
    tx, rx = Codec(1, 1), Codec(255, 190)
    frames = [tx.encode(heartbeat()) for _ in range(10)]
    for i, f in enumerate(frames):
        if i not in (3, 4, 7):
            rx.decode(f)
    assert rx.stats.seq_gaps == 3
    assert rx.stats.frames_in == 7


def test_bad_crc_dropped_and_counted_then_resync() -> None:
    tx, rx = Codec(1, 1), Codec(255, 190)
    good = tx.encode(heartbeat())
    bad = bytearray(tx.encode(heartbeat()))
    bad[-1] ^= 0xFF
    out = rx.decode(b"\x01\x02\x03" + bytes(bad) + good)
    assert [m.get_type() for m in out] == ["HEARTBEAT"]
    assert rx.stats.bad_frames == 1
    assert rx.stats.bad_bytes == 3 + len(bad)


def test_unknown_message_id_counted_not_returned() -> None:
    # a well-formed MAVLink 2 frame with a message id not in the dialect (CRC unchecked then)
    frame = bytes([0xFD, 1, 0, 0, 0, 1, 1, 0x39, 0x30, 0x00, 0x2A, 0x00, 0x00])
    rx = Codec(255, 190)
    assert rx.decode(frame) == []
    assert rx.stats.unknown_msgid == 1


def test_encode_updates_message_header_and_stats() -> None:
    tx = Codec(5, 6)
    msg = heartbeat()
    frame = tx.encode(msg, src_system=7, src_component=8)
    assert (msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq()) == (7, 8, 0)
    assert tx.stats.frames_out == 1
    assert tx.stats.bytes_out == len(frame)


def test_bad_source_ids_rejected() -> None:
    import pytest

    with pytest.raises(ValueError, match=r"0\.\.255"):
        Codec(256, 1)


def test_decode_datagram_discards_a_trailing_partial_frame() -> None:
    tx = Codec(1, 1)
    good = tx.encode(heartbeat())
    stream, dgram = Codec(255, 190), Codec(255, 190)
    junk = b"\xfd\x01garbage"  # opens a frame that would swallow the next datagram
    assert stream.decode(junk) == []
    assert stream.decode(good) == []  # the stream parser lost it
    assert dgram.decode_datagram(junk) == []
    assert dgram.pending_bytes == 0
    assert dgram.stats.bad_bytes >= len(junk) - 1
    assert len(dgram.decode_datagram(good)) == 1
