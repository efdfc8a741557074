"""MAVLink 2 signing: exactly what was signed with the right key is accepted."""

from __future__ import annotations

import hashlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavswarm.mavlink.codec import Codec
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import SigningError
from mavswarm.mavlink.signing import (
    EPOCH_2015_UNIX_S,
    SigningConfig,
    SigningState,
    key_from_passphrase,
    timestamp_from_unix,
)

from .conftest import FakeClock, messages, same_fields

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def hb() -> mav.MAVLink_message:
    return mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)


def test_config_validation() -> None:
    with pytest.raises(SigningError, match="32 bytes"):
        SigningConfig(b"short")
    with pytest.raises(SigningError, match="link_id"):
        SigningConfig(KEY, link_id=256)
    assert len(key_from_passphrase("swarm")) == 32


def test_timestamp_units() -> None:
    assert timestamp_from_unix(EPOCH_2015_UNIX_S) == 0
    assert timestamp_from_unix(EPOCH_2015_UNIX_S + 1.5) == 150_000
    assert timestamp_from_unix(0) == 0


def test_outgoing_timestamps_monotonic_even_if_clock_stands_still() -> None:
    clock = FakeClock(EPOCH_2015_UNIX_S + 100.0)
    state = SigningState(SigningConfig(KEY, clock=clock))
    ts = [state.next_timestamp() for _ in range(5)]
    assert ts == list(range(ts[0], ts[0] + 5))
    clock.advance(-50.0)  # clock stepping back never makes timestamps go back
    assert state.next_timestamp() == ts[-1] + 1


def test_signed_frame_layout_and_pymavlink_agrees() -> None:
    clock = FakeClock(EPOCH_2015_UNIX_S + 1000.0)
    tx = Codec(1, 1, signing=SigningConfig(KEY, link_id=7, clock=clock))
    frame = tx.encode(hb())
    assert frame[2] & mav.MAVLINK_IFLAG_SIGNED
    assert frame[-13] == 7
    assert int.from_bytes(frame[-12:-6], "little") == 100_000_000
    assert frame[-6:] == hashlib.sha256(KEY + frame[:-6]).digest()[:6]
    # pymavlink's own verifier accepts it
    ref = mav.MAVLink(None)
    ref.signing.secret_key = KEY
    (m,) = ref.parse_buffer(frame) or []
    assert m.get_signed()
    assert m.get_link_id() == 7


@settings(max_examples=150, deadline=None)
@given(
    msg=messages,
    key=st.binary(min_size=32, max_size=32),
    rx_key=st.binary(min_size=32, max_size=32),
    link_id=st.integers(0, 255),
    flip=st.one_of(st.none(), st.integers(0, 10_000)),
)
def test_accepts_exactly_what_was_signed_with_the_right_key(
    msg: mav.MAVLink_message, key: bytes, rx_key: bytes, link_id: int, flip: int | None
) -> None:
    clock = FakeClock(EPOCH_2015_UNIX_S + 3600.0)
    tx = Codec(3, 1, signing=SigningConfig(key, link_id=link_id, clock=clock))
    rx = Codec(255, 190, signing=SigningConfig(rx_key, clock=clock))
    frame = bytearray(tx.encode(msg))
    if flip is not None:
        frame[flip % len(frame)] ^= 1 << (flip % 8)
    out = rx.decode(bytes(frame))
    if key == rx_key and flip is None:
        assert len(out) == 1
        assert same_fields(msg, out[0])
        assert out[0].get_signed()
        assert out[0].get_link_id() == link_id
    else:
        assert out == []
        s = rx.stats
        # either dropped and counted, or (a flipped length byte) still waiting for more bytes
        assert s.bad_signature + s.bad_frames + s.unknown_msgid + s.bad_bytes > 0 or (
            rx.pending_bytes > 0
        )
    # replaying any frame never gets it accepted again
    assert rx.decode(bytes(frame)) == []


def test_unsigned_and_wrong_key_dropped_and_counted_when_required() -> None:
    clock = FakeClock(EPOCH_2015_UNIX_S + 10.0)
    rx = Codec(255, 190, signing=SigningConfig(KEY, clock=clock))
    assert rx.decode(Codec(1, 1).encode(hb())) == []
    assert rx.stats.unsigned_rejected == 1
    wrong = Codec(1, 1, signing=SigningConfig(OTHER, clock=clock))
    assert rx.decode(wrong.encode(hb())) == []
    assert rx.stats.bad_signature == 1
    v1 = mav.MAVLink(None, 1, 1)
    assert rx.decode(hb().pack(v1, force_mavlink1=True)) == []
    assert rx.stats.unsigned_rejected == 2
    assert rx.stats.frames_in == 0
    assert rx.stats.rejected_signing == 3


def test_not_required_accepts_unsigned_but_not_bad_signatures() -> None:
    clock = FakeClock(EPOCH_2015_UNIX_S + 10.0)
    rx = Codec(255, 190, signing=SigningConfig(KEY, require=False, clock=clock))
    (m,) = rx.decode(Codec(1, 1).encode(hb()))
    assert not m.get_signed()
    wrong = Codec(1, 1, signing=SigningConfig(OTHER, clock=clock))
    assert rx.decode(wrong.encode(hb())) == []
    assert rx.stats.bad_signature == 1


def test_accept_unsigned_msgids_whitelist() -> None:
    clock = FakeClock(EPOCH_2015_UNIX_S + 10.0)
    cfg = SigningConfig(
        KEY, clock=clock, accept_unsigned_msgids=frozenset({mav.MAVLINK_MSG_ID_RADIO_STATUS})
    )
    rx = Codec(255, 190, signing=cfg)
    radio = mav.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7)
    assert len(rx.decode(Codec(1, 1).encode(radio))) == 1
    assert rx.decode(Codec(1, 1).encode(hb())) == []


def test_replay_and_old_new_stream_rejected() -> None:
    clock = FakeClock(EPOCH_2015_UNIX_S + 1000.0)
    tx = Codec(1, 1, signing=SigningConfig(KEY, link_id=1, clock=clock))
    rx = Codec(255, 190, signing=SigningConfig(KEY, clock=clock))
    f1, f2 = tx.encode(hb()), tx.encode(hb())
    assert len(rx.decode(f2)) == 1
    assert rx.decode(f1) == []  # older than the stream's last timestamp
    assert rx.decode(f2) == []  # exact replay
    assert rx.stats.replayed == 2
    # a new stream (other link id) whose timestamp is over a minute old is refused
    old_clock = FakeClock(EPOCH_2015_UNIX_S + 1000.0 - 61.0)
    stale = Codec(1, 1, signing=SigningConfig(KEY, link_id=2, clock=old_clock))
    assert rx.decode(stale.encode(hb())) == []
    assert rx.stats.replayed == 3
    recent = Codec(1, 1, signing=SigningConfig(KEY, link_id=3, clock=FakeClock(clock() - 30)))
    assert len(rx.decode(recent.encode(hb()))) == 1


def test_signing_many_source_systems_one_link() -> None:
    clock = FakeClock(EPOCH_2015_UNIX_S + 5.0)
    tx = Codec(1, 1, signing=SigningConfig(KEY, clock=clock))
    rx = Codec(255, 190, signing=SigningConfig(KEY, clock=clock))
    frames = [tx.encode(hb(), src_system=s) for s in range(1, 21)]
    got = [m.get_srcSystem() for f in frames for m in rx.decode(f)]
    assert got == list(range(1, 21))


def test_pymavlink_signed_frames_accepted() -> None:
    clock = FakeClock(EPOCH_2015_UNIX_S + 500.0)
    ref = mav.MAVLink(None, 4, 1)
    ref.signing.secret_key = KEY
    ref.signing.link_id = 9
    ref.signing.sign_outgoing = True
    ref.signing.timestamp = timestamp_from_unix(clock())
    rx = Codec(255, 190, signing=SigningConfig(KEY, clock=clock))
    (m,) = rx.decode(hb().pack(ref))
    assert m.get_signed()
    assert m.get_link_id() == 9
