"""Tests of the parameter machines: value encodings, unit cases, and pairs over the lossy link."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ParamError, ProtocolError, ProtocolTimeout
from mavswarm.mavlink.params import (
    REAL32,
    InvalidParam,
    Param,
    ParamChanged,
    ParamClient,
    ParamConfig,
    ParamListComplete,
    ParamReadComplete,
    ParamRejected,
    ParamServer,
    ParamSetComplete,
    ParamSetRefused,
    ParamTransferFailed,
    decode_value,
    encodable,
    encode_value,
)

from .lossy import LinkConfig, make_pair, pump, wire

GCS = (255, 190)
VEH = (1, 1)
U8, I8, U16, I16, U32, I32 = (
    mav.MAV_PARAM_TYPE_UINT8,
    mav.MAV_PARAM_TYPE_INT8,
    mav.MAV_PARAM_TYPE_UINT16,
    mav.MAV_PARAM_TYPE_INT16,
    mav.MAV_PARAM_TYPE_UINT32,
    mav.MAV_PARAM_TYPE_INT32,
)
RANGES = {
    U8: (0, 255),
    I8: (-128, 127),
    U16: (0, 65535),
    I16: (-32768, 32767),
    U32: (0, 2**32 - 1),
    I32: (-(2**31), 2**31 - 1),
}


def bits(f: float) -> int:
    return int(struct.unpack("<I", struct.pack("<f", f))[0])


def through_wire(p: Param, encoding: str) -> float:
    m = wire(
        mav.MAVLink_param_value_message(
            p.name.encode(),
            encode_value(p.value, p.type, encoding),  # type: ignore[arg-type]
            p.type,
            1,
            0,
        ),
        *VEH,
    )
    return float(m.param_value)


def test_known_encodings() -> None:
    # bytewise, as MAVSDK's ParamValue and PX4 do it: the int's bytes in the float's bytes
    assert bits(encode_value(1, I32, "bytewise")) == 0x00000001
    assert bits(encode_value(255, U8, "bytewise")) == 0x000000FF
    assert bits(encode_value(-1, I8, "bytewise")) == 0x000000FF
    assert bits(encode_value(-2, I16, "bytewise")) == 0x0000FFFE
    assert bits(encode_value(-1, I32, "bytewise")) == 0xFFFFFFFF
    assert decode_value(struct.unpack("<f", b"\xff\x00\x00\x00")[0], I8, "bytewise") == -1
    # cast, as ArduPilot does it
    assert encode_value(300, U16, "cast") == 300.0
    assert encode_value(-7, I32, "cast") == -7.0
    assert decode_value(299.6, U16, "cast") == 300
    assert decode_value(256.0, U8, "cast") is None
    assert decode_value(math.inf, I32, "cast") is None
    assert encode_value(0.1, REAL32, "cast") == struct.unpack("<f", struct.pack("<f", 0.1))[0]


@settings(max_examples=300, deadline=None)
@given(
    data=st.data(),
    ptype=st.sampled_from(sorted(RANGES)),
    encoding=st.sampled_from(["bytewise", "cast"]),
)
def test_integer_round_trip_through_the_wire(data, ptype: int, encoding: str) -> None:
    lo, hi = RANGES[ptype]
    value = data.draw(st.integers(lo, hi))
    p = Param("X", value, ptype)
    ok = encodable(value, ptype, encoding)  # type: ignore[arg-type]
    if not ok:
        with pytest.raises(InvalidParam):
            p.check(encoding)  # type: ignore[arg-type]
        return
    assert decode_value(through_wire(p, encoding), ptype, encoding) == value  # type: ignore[arg-type]


def test_bytewise_snan_values_are_really_unsafe() -> None:
    """The refused int32 values are exactly those pymavlink's float field would change."""
    for value in (-4194305, -8388607, 2139095041, 2143289343):
        assert not encodable(value, I32, "bytewise")
        wire_f = through_wire(Param("X", 0, I32), "bytewise")  # a safe one for contrast
        assert decode_value(wire_f, I32, "bytewise") == 0
        raw = struct.unpack("<f", struct.pack("<i", value))[0]
        m = wire(mav.MAVLink_param_value_message(b"X", raw, I32, 1, 0), *VEH)
        assert decode_value(m.param_value, I32, "bytewise") != value
    for value in (-1, -2, -4194304, 2143289344, 0, 2**31 - 1):
        assert encodable(value, I32, "bytewise")


@settings(max_examples=100, deadline=None)
@given(x=st.floats(width=32))
def test_real32_round_trip(x: float) -> None:
    p = Param("F", x, REAL32)
    got = decode_value(through_wire(p, "bytewise"), REAL32, "bytewise")
    assert got == x or (math.isnan(x) and math.isnan(got))  # type: ignore[arg-type]


def test_param_validation() -> None:
    for bad in (
        Param("", 1.0),
        Param("X" * 17, 1.0),
        Param("É", 1.0),
        Param("A", 1.5, U8),
        Param("A", 300, U8),
        Param("A", 1, mav.MAV_PARAM_TYPE_INT64),
        Param("A", True, U8),
    ):
        with pytest.raises(InvalidParam):
            bad.check("bytewise")
    with pytest.raises(InvalidParam):
        ParamServer([Param("A", 1.0), Param("A", 2.0)])
    with pytest.raises(InvalidParam):
        ParamServer([], encoding="other")  # type: ignore[arg-type]
    assert issubclass(InvalidParam, ProtocolError)


def make_params(n: int) -> list[Param]:
    out = []
    types = [REAL32, U8, I8, U16, I16, U32, I32]
    for i in range(n):
        t = types[i % len(types)]
        value: float | int = (
            i * 0.5 if t == REAL32 else (i % 100) - (50 if t in (I8, I16, I32) else 0)
        )
        out.append(Param(f"P{i:04d}_X", value, t))
    return out


def read(name: str | None = None, index: int = -1, target=(1, 1)):
    return wire(mav.MAVLink_param_request_read_message(*target, (name or "").encode(), index), *GCS)


def test_server_list_read_and_unknown() -> None:
    params = make_params(5)
    s = ParamServer(params)
    s.handle(wire(mav.MAVLink_param_request_list_message(1, 1), *GCS), 0.0)
    out = s.drain()
    assert [(m.param_id, m.param_index, m.param_count) for m in out] == [
        (p.name, i, 5) for i, p in enumerate(params)
    ]
    s.handle(read("P0003_X"), 0.0)
    s.handle(read(index=2), 0.0)
    s.handle(read("NOPE"), 0.0)
    s.handle(read(index=9), 0.0)
    s.handle(read("P0001_X", target=(2, 1)), 0.0)  # not for us
    out = s.drain()
    assert [(m.param_id, m.param_index) for m in out] == [("P0003_X", 3), ("P0002_X", 2)]
    assert decode_value(out[0].param_value, out[0].param_type, "bytewise") == params[3].value


@pytest.mark.parametrize("encoding", ["bytewise", "cast"])
def test_server_set_accepts_and_refuses(encoding: str) -> None:
    vetoed: list[tuple[str, float | int]] = []

    def on_set(name: str, value: float | int) -> bool:
        vetoed.append((name, value))
        return not (name == "RATE" and value > 100)

    s = ParamServer(
        [Param("RATE", 50, U16), Param("GAIN", 0.5)],
        encoding=encoding,  # type: ignore[arg-type]
        on_set=on_set,
    )

    def set_msg(name: str, value: float, ptype: int):
        return wire(mav.MAVLink_param_set_message(1, 1, name.encode(), value, ptype), *GCS)

    events = s.handle(set_msg("RATE", encode_value(80, U16, encoding), U16), 0.0)  # type: ignore[arg-type]
    assert events == [ParamChanged(Param("RATE", 80, U16), 0, 50, GCS)]
    (ans,) = s.drain()
    assert decode_value(ans.param_value, U16, encoding) == 80  # type: ignore[arg-type]
    # veto: the current value is answered
    events = s.handle(set_msg("RATE", encode_value(200, U16, encoding), U16), 0.0)  # type: ignore[arg-type]
    assert events == [ParamSetRefused("RATE", "veto", GCS)]
    assert decode_value(s.drain()[0].param_value, U16, encoding) == 80  # type: ignore[arg-type]
    # wrong type
    events = s.handle(set_msg("RATE", 90.0, REAL32), 0.0)
    assert events == [ParamSetRefused("RATE", "type", GCS)]
    assert decode_value(s.drain()[0].param_value, U16, encoding) == 80  # type: ignore[arg-type]
    if encoding == "cast":
        events = s.handle(set_msg("RATE", 70000.0, U16), 0.0)
        assert events == [ParamSetRefused("RATE", "range", GCS)]
        s.drain()
    # unknown name: no answer
    assert s.handle(set_msg("NOPE", 1.0, REAL32), 0.0) == []
    assert s.drain() == []
    assert s.get("RATE").value == 80
    s.handle(set_msg("GAIN", 0.25, REAL32), 0.0)
    assert s.get("GAIN").value == 0.25
    s.set_local("GAIN", 0.75)
    assert s.drain()[-1].param_value == 0.75
    with pytest.raises(InvalidParam):
        s.set_local("RATE", 1.5)
    with pytest.raises(InvalidParam):
        s.get("NOPE")


def test_client_set_read_and_failures() -> None:
    c = ParamClient()
    c.start_set("RATE", 80, U16, target_system=1, now_s=0.0)
    (m,) = c.drain()
    assert (m.get_type(), m.param_id, m.param_type) == ("PARAM_SET", "RATE", U16)
    assert decode_value(m.param_value, U16, "bytewise") == 80
    with pytest.raises(ParamError):
        c.start_set("RATE", 81, U16, target_system=1, now_s=0.0)
    with pytest.raises(InvalidParam):
        c.start_set("R", 70000, U16, target_system=1, now_s=0.0)
    ok = wire(
        mav.MAVLink_param_value_message(b"RATE", encode_value(80, U16, "bytewise"), U16, 10, 3),
        *VEH,
    )
    assert c.handle(ok, 0.1) == [ParamSetComplete(1, 1, Param("RATE", 80, U16))]
    c.start_set("RATE", 200, U16, target_system=1, now_s=0.2)
    events = c.handle(ok, 0.3)
    assert len(events) == 1
    ev = events[0]
    assert isinstance(ev, ParamTransferFailed)
    assert isinstance(ev.error, ParamRejected)
    assert (ev.error.requested, ev.error.current, ev.error.name) == (200, 80, "RATE")
    c.start_read(3, target_system=1, now_s=0.0)
    (m,) = c.drain()[-1:]
    assert (m.param_index, m.param_id) == (3, "")
    assert c.handle(ok, 0.1) == [ParamReadComplete(1, 1, Param("RATE", 80, U16), 3, 10)]
    c.start_read("GAIN", target_system=1, now_s=0.0)
    c.drain()
    events = []
    while (d := c.next_deadline()) is not None:
        events += c.tick(d)
    assert len(c.drain()) == 3  # retries
    assert len(events) == 1
    assert isinstance(events[0], ParamTransferFailed)
    assert isinstance(events[0].error, ProtocolTimeout)
    # a value from another system does not answer our read
    c.start_read("RATE", target_system=2, now_s=10.0)
    assert c.handle(ok, 10.1) == []
    assert c.cancel("read", "RATE", target_system=2)
    assert not c.cancel("read", "RATE", target_system=2)
    assert not c.busy()
    c.start_read("RATE", target_system=2, now_s=11.0)  # may start again once cancelled


LOSSY = [
    pytest.param(LinkConfig(), id="clean"),
    pytest.param(LinkConfig(loss=0.10, dup=0.05, reorder=0.05, seed=21), id="loss10"),
    pytest.param(LinkConfig(loss=0.30, dup=0.10, reorder=0.10, seed=22), id="loss30"),
]


@pytest.mark.parametrize("encoding", ["bytewise", "cast"])
@pytest.mark.parametrize("cfg", LOSSY)
def test_pair_list_set_read(cfg: LinkConfig, encoding: str) -> None:
    params = make_params(400)
    server = ParamServer(params, encoding=encoding)  # type: ignore[arg-type]
    client = ParamClient(encoding=encoding)  # type: ignore[arg-type]
    link, g, _v, clock = make_pair([client], [server], cfg)
    client.start_list(target_system=1, now_s=0.0)
    pump(link, clock)
    (done,) = [e for e in g.events if isinstance(e, ParamListComplete | ParamTransferFailed)]
    if isinstance(done, ParamTransferFailed):
        assert cfg.loss > 0
        assert isinstance(done.error, ProtocolTimeout)
    else:
        assert done.params == server.params()
    for i in (0, 3, 6):  # a float, a uint16, an int32
        g.events.clear()
        p = params[i]
        new_value = p.value + 1
        client.start_set(p.name, new_value, p.type, target_system=1, now_s=clock[0])
        pump(link, clock)
        (ev,) = [e for e in g.events if isinstance(e, ParamSetComplete | ParamTransferFailed)]
        if isinstance(ev, ParamSetComplete):
            assert server.get(p.name).value == new_value
            assert ev.param == server.get(p.name)
        else:
            assert cfg.loss > 0
            assert isinstance(ev.error, ProtocolTimeout)
        g.events.clear()
        client.start_read(p.name, target_system=1, now_s=clock[0])
        pump(link, clock)
        (rev,) = [e for e in g.events if isinstance(e, ParamReadComplete | ParamTransferFailed)]
        if isinstance(rev, ParamReadComplete):
            assert rev.param == server.get(p.name)
            assert rev.index == i
            assert rev.count == 400
        else:
            assert cfg.loss > 0


def test_list_survives_heavy_loss_by_gap_requests() -> None:
    params = make_params(300)
    server = ParamServer(params)
    client = ParamClient(config=ParamConfig(retries=6))
    link, g, _v, clock = make_pair([client], [server], LinkConfig(loss=0.3, seed=5))
    client.start_list(target_system=1, now_s=0.0)
    pump(link, clock)
    (done,) = g.events
    assert isinstance(done, ParamListComplete)
    assert done.params == server.params()
    assert link.stats.dropped > 80  # the stream itself lost many: the gaps were re-requested


@pytest.mark.parametrize(
    ("autopilot", "taken"),
    [(mav.MAV_AUTOPILOT_ARDUPILOTMEGA, True), (mav.MAV_AUTOPILOT_PX4, False)],
)
def test_server_param_type_mismatch_per_autopilot(autopilot: int, taken: bool) -> None:
    """ArduPilot sets a parameter with its stored type whatever PARAM_SET's param_type says
    (a script sending REAL32 for an INT8 parameter works); PX4 refuses the mismatch."""
    encoding = "cast" if autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA else "bytewise"
    s = ParamServer(
        [Param("RATE", 50, U16)],
        encoding=encoding,  # type: ignore[arg-type]
        autopilot=autopilot,
    )
    msg = wire(mav.MAVLink_param_set_message(1, 1, b"RATE", 90.0, REAL32), *GCS)
    events = s.handle(msg, 0.0)
    (ans,) = s.drain()
    if taken:
        assert events == [ParamChanged(Param("RATE", 90, U16), 0, 50, GCS)]
        assert (ans.param_value, ans.param_type) == (90.0, U16)
    else:
        assert events == [ParamSetRefused("RATE", "type", GCS)]
        assert decode_value(ans.param_value, U16, "bytewise") == 50
