"""Fuzz invariant of the codec: arbitrary bytes never raise, are counted, and never fake a frame."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from mavswarm.mavlink.codec import Codec
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.signing import EPOCH_2015_UNIX_S, SigningConfig

from .conftest import FakeClock, messages, same_fields

KEY = bytes(32)


@settings(max_examples=400, deadline=None)
@given(chunks=st.lists(st.binary(max_size=300), max_size=10))
def test_arbitrary_bytes_never_raise(chunks: list[bytes]) -> None:
    rx = Codec(255, 190)
    for c in chunks:
        for m in rx.decode(c):
            assert isinstance(m, mav.MAVLink_message)
            assert m.get_msgId() >= 0
    s = rx.stats
    assert s.bytes_in == sum(map(len, chunks))
    assert s.parser_resets == 0  # pymavlink's robust parser copes without our safety net


@settings(max_examples=200, deadline=None)
@given(
    chunks=st.lists(st.binary(max_size=200), max_size=6),
    marker=st.sampled_from([mav.PROTOCOL_MARKER_V1, mav.PROTOCOL_MARKER_V2]),
)
def test_marker_led_garbage_never_raises(chunks: list[bytes], marker: int) -> None:
    rx = Codec(255, 190)
    for c in chunks:
        rx.decode(bytes([marker]) + c)


@settings(max_examples=100, deadline=None)
@given(junk=st.binary(max_size=100), msg=messages)
def test_valid_frame_after_junk_and_a_flushing_gap_is_found(
    junk: bytes, msg: mav.MAVLink_message
) -> None:
    # junk may open a long partial frame; a valid frame sent later is still recovered once the
    # parser has resynchronised (a frame is at most 280 bytes; 300 zero bytes flush any partial)
    rx = Codec(255, 190)
    rx.decode(junk)
    rx.decode(bytes(300))
    out = rx.decode(Codec(1, 1).encode(msg))
    assert len(out) == 1
    assert same_fields(msg, out[0])


@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=600))
def test_signing_required_accepts_nothing_from_random_bytes(data: bytes) -> None:
    rx = Codec(255, 190, signing=SigningConfig(KEY, clock=FakeClock(EPOCH_2015_UNIX_S + 9.0)))
    assert rx.decode(data) == []


def test_mutated_real_traffic_never_raises() -> None:
    rnd = random.Random(1234)
    tx = Codec(1, 1)
    stream = bytearray()
    for i in range(300):
        stream += tx.encode(mav.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
        stream += tx.encode(
            mav.MAVLink_mission_item_int_message(
                1, 1, i, 6, 16, 0, 1, 0, 0, 0, 0, 473977420 + i, 85455940, 10.0, 0
            )
        )
    for _ in range(2000):
        stream[rnd.randrange(len(stream))] = rnd.getrandbits(8)
    rx = Codec(255, 190)
    got = 0
    pos = 0
    while pos < len(stream):
        n = rnd.randint(1, 64)
        got += len(rx.decode(bytes(stream[pos : pos + n])))
        pos += n
    assert 0 < got < 600
    assert rx.stats.bad_frames > 0


@settings(max_examples=200, deadline=None)
@given(
    msgs=st.lists(
        st.tuples(
            messages, st.integers(0, 255), st.integers(0, 255), st.sampled_from(["a", "b", 3])
        ),
        max_size=12,
    ),
    times=st.lists(st.floats(0, 100), min_size=1, max_size=5),
)
def test_arbitrary_decoded_messages_never_break_router_or_heartbeat(
    msgs: list[tuple[mav.MAVLink_message, int, int, object]], times: list[float]
) -> None:
    from mavswarm.mavlink.heartbeat import HeartbeatEmitter
    from mavswarm.mavlink.router import Router

    router, hb = Router(), HeartbeatEmitter()
    now = 0.0
    for msg, sysid, compid, link in msgs:
        (decoded,) = Codec(255, 190).decode(Codec(sysid, compid).encode(msg))
        router.handle(decoded, now, link)
        hb.handle(decoded, now)
        router.route(decoded, from_link=link)
        now += 0.01
    for t in sorted(times):
        router.tick(now + t)
        hb.tick(now + t)
    assert all(s.link in ("a", "b", 3) for s in router.systems(include_lost=True))
