"""The swarm bus: the local hub, the payload codecs (round trip and fuzz), URL parsing."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavswarm.onboard.bus import (
    POSE_FORMAT,
    BusError,
    DecodeError,
    LocalHub,
    MappedMsg,
    PoseMsg,
    StateMsg,
    decode_alive,
    decode_mapped,
    decode_pose,
    decode_state,
    encode_alive,
    encode_mapped,
    encode_pose,
    encode_state,
    open_bus,
    reset_swarm,
)
from mavswarm.onboard.bus_mqtt import MqttBus, MqttUrl, parse_mqtt_url


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def pose(sysid: int, t: float = 0.0) -> PoseMsg:
    return PoseMsg(sysid, t, 47.39 + sysid * 1e-5, 8.54, 420.0, (1.0, -0.5, 0.0), 0.6)


# ---------------------------------------------------------------------------------------------
# local hub


async def test_three_vehicles_see_each_other_not_themselves() -> None:
    hub = LocalHub(FakeClock())
    async with (
        open_bus("local", swarm="s", sysid=1, hub=hub) as a,
        open_bus("local", swarm="s", sysid=2, hub=hub) as b,
        open_bus("local", swarm="s", sysid=3, hub=hub) as c,
    ):
        await a.publish_pose(pose(1))
        await b.publish_pose(pose(2))
        await c.publish_state(StateMsg(3, 1.0, "flying", ((47.4, 8.5, 430.0),)))
        await a.publish_mapped(MappedMsg(1, 2.0, 47.41, 8.51, 430.0))
        assert [p.sysid for p in a.neighbours(max_age_s=1.0)] == [2]
        assert [p.sysid for p in c.neighbours(max_age_s=1.0)] == [1, 2]
        assert c.neighbours(max_age_s=1.0)[0] == pose(1)
        assert set(a.states()) == {3}
        assert a.states()[3].pois == ((47.4, 8.5, 430.0),)
        assert c.states() == {}
        # mapped: everyone's, this vehicle's own included
        assert [m.sysid for m in a.mapped()] == [1]
        assert [m.sysid for m in b.mapped()] == [1]
        assert a.lost() == b.lost() == c.lost() == set()


async def test_swarms_on_one_hub_are_separate() -> None:
    hub = LocalHub(FakeClock())
    async with (
        open_bus("local", swarm="red", sysid=1, hub=hub) as a,
        open_bus("local", swarm="blue", sysid=2, hub=hub) as b,
    ):
        await b.publish_pose(pose(2))
        await b.publish_state(StateMsg(2, 0.0, "flying"))
        assert a.neighbours(max_age_s=10) == []
        assert a.states() == {}


async def test_late_joiner_gets_retained_state_and_mapped_history() -> None:
    hub = LocalHub(FakeClock())
    async with open_bus("local", swarm="s", sysid=1, hub=hub) as a:
        await a.publish_state(StateMsg(1, 1.0, "flying", ((47.0, 8.0, 400.0),), (True,)))
        await a.publish_mapped(MappedMsg(1, 2.0, 47.1, 8.0, 400.0))
        await a.publish_mapped(MappedMsg(1, 3.0, 47.2, 8.0, 400.0))
        await a.publish_pose(pose(1))
        async with open_bus("local", swarm="s", sysid=2, hub=hub) as late:
            assert late.states()[1].high == (True,)
            assert [m.lat_deg for m in late.mapped()] == [47.1, 47.2]
            assert late.neighbours(max_age_s=10) == []  # poses are not retained


async def test_reset_swarm_forgets_the_last_flight() -> None:
    hub = LocalHub(FakeClock())

    async def last_flight() -> None:
        async with open_bus("local", swarm="s", sysid=1, hub=hub) as a:
            await a.publish_state(StateMsg(1, 1.0, "flying", ((47.0, 8.0, 400.0),)))
            await a.publish_mapped(MappedMsg(1, 2.0, 47.1, 8.0, 400.0))
            raise RuntimeError("crash")

    with pytest.raises(RuntimeError):
        await last_flight()
    async with open_bus("local", swarm="other", sysid=1, hub=hub) as o:
        await o.publish_state(StateMsg(1, 1.0, "flying"))
    assert await reset_swarm("local", "s", hub=hub) == 3  # state, mapped, will
    async with open_bus("local", swarm="s", sysid=2, hub=hub) as b:
        assert b.states() == {}
        assert b.mapped() == []
        assert b.lost() == set()
    async with open_bus("local", swarm="other", sysid=2, hub=hub) as o2:
        assert set(o2.states()) == {1}  # another swarm keeps its own


async def test_neighbours_expire_by_age_and_silent_vehicles_become_lost() -> None:
    clock = FakeClock()
    hub = LocalHub(clock)
    async with (
        open_bus("local", swarm="s", sysid=1, hub=hub, lost_after_s=3.0) as a,
        open_bus("local", swarm="s", sysid=2, hub=hub) as b,
        open_bus("local", swarm="s", sysid=3, hub=hub) as c,
    ):
        await b.publish_pose(pose(2))
        await c.publish_pose(pose(3))
        await c.publish_state(StateMsg(3, 0.0, "done"))
        clock.t += 0.5
        assert [p.sysid for p in a.neighbours(max_age_s=1.0)] == [2, 3]
        assert [p.sysid for p in a.neighbours(max_age_s=0.4)] == []
        clock.t += 3.0  # 3.5 s since the last poses
        assert a.lost() == {2}  # 3 is done: silence is expected
        assert a.neighbours(max_age_s=10.0) == [p for p in [pose(3)]]
        await b.publish_pose(pose(2))  # heard again: no longer lost
        assert a.lost() == set()


async def test_flying_vehicle_that_never_sends_a_pose_is_lost() -> None:
    clock = FakeClock()
    hub = LocalHub(clock)
    async with (
        open_bus("local", swarm="s", sysid=2, hub=hub) as b,
        open_bus("local", swarm="s", sysid=3, hub=hub) as c,
    ):
        await b.publish_state(StateMsg(2, 0.0, "flying", ((47.0, 8.0, 400.0),)))
        await c.publish_state(StateMsg(3, 0.0, "starting"))
        async with open_bus("local", swarm="s", sysid=1, hub=hub, lost_after_s=3.0) as a:
            clock.t += 2.0
            assert a.lost() == set()
            clock.t += 2.0  # 4 s since a joined: 2 says it flies but sends nothing
            assert a.lost() == {2}  # 3 is still starting: no pose expected yet


async def test_crash_publishes_the_last_will_clean_exit_says_goodbye() -> None:
    hub = LocalHub(FakeClock())
    async with open_bus("local", swarm="s", sysid=1, hub=hub) as a:
        async with open_bus("local", swarm="s", sysid=2, hub=hub) as b:
            await b.publish_state(StateMsg(2, 0.0, "done"))
        assert a.left() == {2}
        assert a.lost() == set()

        async def crashing_loop() -> None:
            async with open_bus("local", swarm="s", sysid=3, hub=hub) as c:
                await c.publish_state(StateMsg(3, 0.0, "flying", ((47.0, 8.0, 400.0),)))
                raise RuntimeError("boom")

        with pytest.raises(RuntimeError, match="boom"):
            await crashing_loop()
        assert a.lost() == {3}
        assert a.states()[3].pois == ((47.0, 8.0, 400.0),)  # its last state stays known
        async with open_bus("local", swarm="s", sysid=4, hub=hub) as late:
            assert late.lost() == {3}  # the will is retained


async def test_cancelled_loop_counts_as_lost() -> None:
    hub = LocalHub(FakeClock())
    started = asyncio.Event()

    async def loop() -> None:
        async with open_bus("local", swarm="s", sysid=5, hub=hub):
            started.set()
            await asyncio.sleep(3600)

    async with open_bus("local", swarm="s", sysid=1, hub=hub) as a:
        task = asyncio.create_task(loop())
        await started.wait()
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        assert a.lost() == {5}
        # the same vehicle coming back clears the will
        async with open_bus("local", swarm="s", sysid=5, hub=hub):
            assert a.lost() == set()


async def test_local_bus_refuses_bad_use() -> None:
    hub = LocalHub(FakeClock())
    async with open_bus("local", swarm="s", sysid=1, hub=hub) as a:
        with pytest.raises(ValueError, match="cannot publish for 2"):
            await a.publish_pose(pose(2))
        with pytest.raises(BusError, match="already on swarm"):
            async with open_bus("local", swarm="s", sysid=1, hub=hub):
                pass
    with pytest.raises(BusError, match="closed"):
        await a.publish_pose(pose(1))
    with pytest.raises(BusError, match="swarm name"):
        open_bus("local", swarm="a/b", sysid=1)
    with pytest.raises(BusError, match="sysid"):
        open_bus("local", swarm="s", sysid=0)
    with pytest.raises(BusError, match="bus URL"):
        open_bus("zmq://x", swarm="s", sysid=1)


def test_state_checks_its_fields() -> None:
    with pytest.raises(ValueError, match="status"):
        StateMsg(1, 0.0, "hovering")
    with pytest.raises(ValueError, match="high"):
        StateMsg(1, 0.0, "flying", ((47.0, 8.0, 1.0),), (True, False))


# ---------------------------------------------------------------------------------------------
# payloads

finite = st.floats(allow_nan=False, allow_infinity=False, width=32, min_value=-1e6, max_value=1e6)
lat = st.floats(-90, 90, allow_nan=False)
lon = st.floats(-180, 180, allow_nan=False)
alt = st.floats(-500, 9000, allow_nan=False)
geo = st.tuples(lat, lon, alt)
sysids = st.integers(1, 255)


@given(
    sysids,
    st.floats(0, 2e9),
    lat,
    lon,
    alt,
    st.tuples(finite, finite, finite),
    st.floats(0, 1e3, width=32),
)
def test_pose_round_trip(
    sysid: int,
    t: float,
    la: float,
    lo: float,
    al: float,
    vel: tuple[float, float, float],
    sigma: float,
) -> None:
    m = PoseMsg(sysid, t, la, lo, al, vel, sigma)
    raw = encode_pose(m)
    assert len(raw) == POSE_FORMAT.size == 50
    assert decode_pose(raw) == m


@given(
    sysids,
    st.floats(0, 2e9),
    st.sampled_from(["starting", "flying", "returning", "done", "failed", "lost"]),
    st.lists(st.tuples(geo, st.booleans()), max_size=30),
    st.booleans(),
    st.none() | geo,
)
def test_state_round_trip(
    sysid: int,
    t: float,
    status: str,
    pois: list[tuple[tuple[float, float, float], bool]],
    with_high: bool,
    anchor: tuple[float, float, float] | None,
) -> None:
    m = StateMsg(
        sysid,
        t,
        status,
        tuple(p for p, _ in pois),
        tuple(h for _, h in pois) if with_high and pois else (),
        anchor,
    )
    assert decode_state(encode_state(m)) == m


@given(sysids, st.lists(st.tuples(st.floats(0, 2e9), geo), max_size=30))
def test_mapped_history_round_trip(
    sysid: int, entries: list[tuple[float, tuple[float, float, float]]]
) -> None:
    hist = [MappedMsg(sysid, t, *g) for t, g in entries]
    assert decode_mapped(encode_mapped(hist)) == hist


def test_alive_round_trip_and_versions() -> None:
    assert decode_alive(encode_alive(7, 12.5, False)) == (7, 12.5, False)
    with pytest.raises(DecodeError, match="version"):
        decode_state(json.dumps({"v": 2, "sysid": 1, "t": 0, "status": "done"}).encode())
    bad = bytearray(encode_pose(pose(1)))
    bad[0] = 9
    with pytest.raises(DecodeError, match="version"):
        decode_pose(bytes(bad))


@pytest.mark.parametrize(
    "doc",
    [
        {"v": 1, "sysid": 1, "t": 0, "status": "flying", "pois": [[91, 0, 0]]},
        {"v": 1, "sysid": 1, "t": 0, "status": "flying", "pois": [[1, 2]]},
        {"v": 1, "sysid": 1, "t": 0, "status": "flying", "pois": [[1, 2, 3]], "high": [1, 0]},
        {"v": 1, "sysid": 1, "t": 0, "status": "flying", "pois": "x"},
        {"v": 1, "sysid": 0, "t": 0, "status": "flying"},
        {"v": 1, "sysid": True, "t": 0, "status": "flying"},
        {"v": 1, "sysid": 1, "t": "now", "status": "flying"},
        {"v": 1, "sysid": 1, "t": 0, "status": "bored"},
    ],
)
def test_bad_states_are_decode_errors(doc: dict[str, object]) -> None:
    with pytest.raises(DecodeError):
        decode_state(json.dumps(doc).encode())


def test_non_finite_pose_is_refused() -> None:
    raw = POSE_FORMAT.pack(1, 3, 0.0, math.nan, 8.0, 400.0, 0.0, 0.0, 0.0, 0.5)
    with pytest.raises(DecodeError, match="position"):
        decode_pose(raw)


scalars = (
    st.none()
    | st.booleans()
    | st.integers(-300, 300)
    | st.floats()
    | st.sampled_from(["flying", "done", ""])
)
json_values = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(
            st.sampled_from(
                ["v", "sysid", "t", "status", "pois", "high", "anchor", "mapped", "alive", "x"]
            ),
            inner,
            max_size=6,
        )
    ),
    max_leaves=12,
)
keys = st.sampled_from(["sysid", "t", "status", "pois", "high", "anchor", "mapped", "alive"])
versioned = st.dictionaries(keys, json_values, max_size=6).map(
    lambda d: json.dumps({"v": 1, **d}).encode()
)


@settings(max_examples=100)
@given(st.binary(max_size=120) | json_values.map(lambda v: json.dumps(v).encode()) | versioned)
def test_fuzz_decoders_raise_only_decode_errors(payload: bytes) -> None:
    for decode in (decode_pose, decode_state, decode_mapped, decode_alive):
        with contextlib.suppress(DecodeError):
            decode(payload)


@settings(max_examples=100)
@given(
    st.sampled_from(["pose", "state", "mapped", "alive", "junk", "pose/extra"]),
    st.sampled_from(["2", "0", "999", "x", "1", ""]),
    st.binary(max_size=80) | versioned,
)
def test_fuzz_mqtt_dispatch_never_raises(kind: str, sid: str, payload: bytes) -> None:
    bus = MqttBus(MqttUrl("127.0.0.1", 1), "s", 1, 1.0, 3.0, FakeClock())
    bus.dispatch(f"mavswarm/s/{sid}/{kind}", payload)
    errors = bus.decode_errors
    bus.dispatch("mavswarm/s/9/pose", encode_pose(pose(9)))  # still works afterwards
    assert [p.sysid for p in bus.neighbours(max_age_s=1.0)] == [9]
    assert bus.decode_errors == errors


def test_mqtt_dispatch_counts_mismatched_sysid() -> None:
    bus = MqttBus(MqttUrl("127.0.0.1", 1), "s", 1, 1.0, 3.0, FakeClock())
    bus.dispatch("mavswarm/s/3/pose", encode_pose(pose(2)))
    bus.dispatch("mavswarm/s/3/pose", b"\x01" * 10)
    bus.dispatch("mavswarm/other/3/pose", b"ignored: another swarm")
    assert bus.decode_errors == 2
    assert bus.neighbours(max_age_s=1.0) == []


@pytest.mark.parametrize(
    ("url", "expect"),
    [
        ("mqtt://127.0.0.1:1883", MqttUrl("127.0.0.1", 1883)),
        ("mqtt://broker.local", MqttUrl("broker.local", 1883)),
        ("mqtt://drone:s%40cret@10.0.0.2:11883", MqttUrl("10.0.0.2", 11883, "drone", "s@cret")),
    ],
)
def test_parse_mqtt_url(url: str, expect: MqttUrl) -> None:
    assert parse_mqtt_url(url) == expect


@pytest.mark.parametrize("url", ["mqtt://", "mqtt://h:99999", "mqtt://h:1/topic", "tcp://h:1"])
def test_parse_mqtt_url_refuses(url: str) -> None:
    with pytest.raises(BusError, match="URL"):
        parse_mqtt_url(url)
