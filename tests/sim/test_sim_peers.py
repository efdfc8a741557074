"""sim.server.PeerTable without sockets: admission on valid MAVLink only, one decoder per
answered sender, eviction of one-shot senders first, expiry after silence (the socket-level
behaviour is tested over UDP in test_sim_robustness.py)."""

from __future__ import annotations

from mavswarm.mavlink.codec import Codec
from mavswarm.mavlink.dialect import mavlink as mav
from sim.server import PeerTable


def heartbeat() -> bytes:
    msg = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    return Codec(255, 190).encode(msg)


def test_junk_adds_no_peer_and_valid_mavlink_does() -> None:
    table = PeerTable(1, max_peers=4, timeout_s=10.0)
    assert table.decode(("127.0.0.1", 1), b"\x00garbage\xff", 0.0) == []
    assert table.heard_s == {}
    msgs = table.decode(("127.0.0.1", 2), heartbeat(), 0.0)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert set(table.heard_s) == {("127.0.0.1", 2)}
    assert table.decoders.keys() == table.heard_s.keys()


def test_a_new_sender_evicts_one_shot_senders_before_established_ones() -> None:
    table = PeerTable(1, max_peers=2, timeout_s=100.0)
    live, once, new = ("h", 1), ("h", 2), ("h", 3)
    table.decode(live, heartbeat(), 0.0)
    table.decode(live, heartbeat(), 1.0)  # heard twice: established
    table.decode(once, heartbeat(), 2.0)  # heard once, and more recently than live
    table.decode(new, heartbeat(), 3.0)
    assert set(table.heard_s) == {live, new}
    assert table.evicted == 1


def test_silent_senders_expire() -> None:
    table = PeerTable(1, max_peers=8, timeout_s=10.0)
    table.decode(("h", 1), heartbeat(), 0.0)
    table.decode(("h", 2), heartbeat(), 8.0)
    table.expire(12.0)
    assert set(table.heard_s) == {("h", 2)}
    assert table.expired == 1
    assert table.decoders.keys() == table.heard_s.keys()


def test_the_codec_that_admitted_a_sender_is_the_one_kept() -> None:
    table = PeerTable(1, max_peers=4, timeout_s=10.0)
    tx = Codec(255, 190)
    hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    peer = ("h", 1)
    table.decode(peer, tx.encode(hb), 0.0)
    table.decode(peer, tx.encode(hb), 1.0)
    codec = table.decoders[peer]
    assert codec.stats.frames_in == 2  # the first datagram's codec, not a fresh one
    assert codec.stats.seq_gaps == 0
    assert table.peer_decoders.peers == table.heard_s.keys()


def test_junk_senders_are_counted_but_not_kept() -> None:
    table = PeerTable(1, max_peers=4, timeout_s=10.0)
    for port in range(50):
        table.decode(("h", port), b"\x00garbage\xff", 0.0)
    assert len(table.peer_decoders) == 0
    assert table.peer_decoders.stats.bad_bytes == 50 * len(b"\x00garbage\xff")


def test_max_peers_zero_answers_no_sender() -> None:
    """``--max-peers 0``: a port answers only its configured destinations, so no sender is
    remembered, however often it sends (its messages are still decoded and handled)."""
    table = PeerTable(1, max_peers=0, timeout_s=10.0)
    for t in range(3):
        msgs = table.decode(("h", 1), heartbeat(), float(t))
        assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert table.heard_s == {}
    assert len(table.peer_decoders) == 0
