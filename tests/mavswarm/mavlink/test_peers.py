"""PeerDecoders: one codec per admitted peer, fresh codecs for peers not admitted (kept only on
admission), streams of different peers never mixed, counters summed over every codec used."""

from __future__ import annotations

import pytest

from mavswarm.mavlink.codec import Codec, CodecStats
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.peers import PeerDecoders
from mavswarm.mavlink.signing import SigningConfig

A, B, C = ("127.0.0.1", 1), ("127.0.0.1", 2), ("127.0.0.1", 3)


def heartbeat() -> mav.MAVLink_heartbeat_message:
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
    )


def frames(n: int, sysid: int = 9) -> list[bytes]:
    tx = Codec(sysid, 1)
    return [tx.encode(heartbeat()) for _ in range(n)]


def test_peers_not_admitted_do_not_grow_the_table() -> None:
    table: PeerDecoders[tuple[str, int]] = PeerDecoders(1, 1)
    (frame,) = frames(1)
    for port in range(100):
        msgs = table.decode(("127.0.0.1", 1000 + port), frame)
        assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert len(table) == 0
    assert list(table.peers) == []
    assert table.stats.frames_in == 100  # counted, though no codec was kept


def test_admit_keeps_the_codec_that_decoded_the_peer() -> None:
    table: PeerDecoders[tuple[str, int]] = PeerDecoders(1, 1)
    f0, f1 = frames(2)
    table.decode(A, f0)
    codec = table.admit(A)
    assert A in table
    assert table.codec(A) is codec
    assert codec.stats.frames_in == 1  # the codec of the first datagram, not a fresh one
    table.decode(A, f1)
    assert codec.stats.frames_in == 2
    assert codec.stats.seq_gaps == 0  # seq 0 then 1, in one codec
    assert table.admit(A) is codec  # admitting again changes nothing


def test_admit_after_another_peer_decoded_gives_a_fresh_codec() -> None:
    table: PeerDecoders[tuple[str, int]] = PeerDecoders(1, 1)
    f0, f1 = frames(2)
    table.decode(A, f0)
    table.decode(B, f1)  # A's trial codec is dropped here
    codec = table.admit(A)
    assert codec.stats.frames_in == 0
    assert table.admit(B).stats.frames_in == 1
    assert list(table.peers) == [A, B]
    assert table.stats.frames_in == 2  # the dropped trial still counts


def test_admit_all_keeps_every_peer_heard() -> None:
    table: PeerDecoders[tuple[str, int]] = PeerDecoders(1, 1, admit_all=True)
    (frame,) = frames(1)
    table.decode(A, frame)
    table.decode(B, b"\x00junk")
    assert list(table.peers) == [A, B]
    assert table.stats.frames_in == 1
    assert table.stats.bad_bytes > 0


def test_forget_drops_the_codec_but_keeps_its_counters() -> None:
    table: PeerDecoders[tuple[str, int]] = PeerDecoders(1, 1, admit_all=True)
    for f in frames(3):
        table.decode(A, f)
    table.decode(B, frames(1, sysid=2)[0])
    table.forget(A)
    table.forget(C)  # never admitted: nothing happens
    assert list(table.peers) == [B]
    assert table.codec(A) is None
    assert table.stats.frames_in == 4
    table.decode(A, frames(1)[0])
    assert table.codecs[A].stats.frames_in == 1  # a fresh codec


def test_streams_of_two_peers_never_mix() -> None:
    """A frame split across two peers' data is no frame; each peer's own halves are."""
    table: PeerDecoders[str] = PeerDecoders(1, 1, datagram=False, admit_all=True)
    fa, fb = frames(1, sysid=3)[0], frames(1, sysid=4)[0]
    cut = len(fa) // 2
    assert table.decode("a", fa[:cut]) == []
    assert table.decode("b", fb[:cut]) == []
    (ma,) = table.decode("a", fa[cut:])
    (mb,) = table.decode("b", fb[cut:])
    assert (ma.get_srcSystem(), mb.get_srcSystem()) == (3, 4)
    assert table.stats.bad_bytes == 0


def test_datagram_mode_drops_a_trailing_partial_frame() -> None:
    table: PeerDecoders[str] = PeerDecoders(1, 1, datagram=True, admit_all=True)
    f0, f1 = frames(2)
    assert table.decode("a", f0[:5]) == []
    assert table.stats.bad_bytes == 5
    assert [m.get_seq() for m in table.decode("a", f1)] == [1]
    assert table.codecs["a"].pending_bytes == 0


def test_sequence_gaps_are_per_peer() -> None:
    """Two peers relaying the same sender: each peer's stream is contiguous, no gap counted."""
    table: PeerDecoders[str] = PeerDecoders(1, 1, admit_all=True)
    fs = frames(4)
    for f in fs[:2]:
        table.decode("a", f)
    for f in fs[2:]:
        table.decode("b", f)
    assert table.stats.seq_gaps == 0
    table.decode("a", fs[3])  # a: seq 0, 1, then 3
    assert table.stats.seq_gaps == 1


def test_stats_sum_every_field_and_are_a_new_object() -> None:
    table: PeerDecoders[str] = PeerDecoders(1, 1, admit_all=True)
    table.decode("a", frames(1)[0])
    table.decode("b", frames(1)[0] + b"\xfd\x00garbage")
    total = table.stats
    assert isinstance(total, CodecStats)
    expected = CodecStats()
    for codec in table.codecs.values():
        for name, value in codec.stats.as_dict().items():
            setattr(expected, name, getattr(expected, name) + value)
    assert total == expected
    total.frames_in += 100
    assert table.stats == expected


def test_signing_applies_to_every_peer() -> None:
    key = bytes(range(32))
    table: PeerDecoders[str] = PeerDecoders(1, 1, signing=SigningConfig(key), admit_all=True)
    signed = Codec(5, 1, signing=SigningConfig(key, link_id=1)).encode(heartbeat())
    assert [m.get_type() for m in table.decode("a", signed)] == ["HEARTBEAT"]
    assert table.decode("b", frames(1)[0]) == []  # unsigned: rejected
    assert table.stats.unsigned_rejected == 1


def test_codecs_view_is_read_only() -> None:
    table: PeerDecoders[str] = PeerDecoders(1, 1, admit_all=True)
    table.decode("a", frames(1)[0])
    view = table.codecs
    with pytest.raises(TypeError):
        view["b"] = Codec(1, 1)  # type: ignore[index]
    table.decode("b", frames(1)[0])
    assert view.keys() == {"a", "b"}  # live


def test_bad_source_ids_rejected() -> None:
    with pytest.raises(ValueError, match=r"0\.\.255"):
        PeerDecoders(256, 1)
