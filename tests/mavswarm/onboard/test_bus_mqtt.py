"""The MQTT bus against a real Mosquitto started by the test on a free loopback port."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable

import aiomqtt
import pytest

from mavswarm.onboard.bus import (
    BusError,
    MappedMsg,
    PoseMsg,
    StateMsg,
    encode_pose,
    open_bus,
    reset_swarm,
)
from mavswarm.onboard.bus_mqtt import MqttBus, open_mqtt, parse_mqtt_url
from tests.mavswarm.onboard.mqtt_broker import Broker, free_tcp_port, mqtt_broker

__all__ = ["mqtt_broker"]  # the fixture, used by name below

POI = (47.3977, 8.5456, 488.0)


def pose(sysid: int) -> PoseMsg:
    return PoseMsg(sysid, time.time(), 47.3977 + sysid * 1e-5, 8.5456, 498.0, (2.0, 0.0, -0.1), 0.7)


async def wait_until(pred: Callable[[], bool], timeout_s: float = 10.0) -> float:
    """Seconds until ``pred()`` holds; fails after ``timeout_s``."""
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            pytest.fail(f"condition not met within {timeout_s} s")
        await asyncio.sleep(0.02)
    return time.monotonic() - t0


async def test_three_vehicles_share_pose_state_and_mapped(mqtt_broker: Broker) -> None:
    url = mqtt_broker.url
    async with (
        open_bus(url, swarm="t", sysid=1) as a,
        open_bus(url, swarm="t", sysid=2) as b,
        open_bus(url, swarm="t", sysid=3) as c,
    ):
        await b.publish_state(StateMsg(2, time.time(), "flying", (POI,), (True,), POI))
        await c.publish_mapped(MappedMsg(3, time.time(), *POI))
        await b.publish_pose(pose(2))
        await c.publish_pose(pose(3))
        await wait_until(
            lambda: (
                len(a.neighbours(max_age_s=5)) == 2
                and 2 in a.states()
                and len(a.mapped()) == 1
                and len(b.mapped()) == 1
                and len(c.neighbours(max_age_s=5)) == 1
            )
        )
        assert a.neighbours(max_age_s=5)[0].vel_ned_m_s == (2.0, 0.0, pytest.approx(-0.1))
        st = a.states()[2]
        assert (st.status, st.pois, st.high, st.anchor) == ("flying", (POI,), (True,), POI)
        assert [m.sysid for m in b.mapped()] == [3]
        assert [p.sysid for p in c.neighbours(max_age_s=5)] == [2]  # not its own pose
        assert a.lost() == set()
        assert a.decode_errors == 0


async def test_late_joiner_and_clean_exit(mqtt_broker: Broker) -> None:
    url = mqtt_broker.url
    async with open_bus(url, swarm="t", sysid=1) as a:
        async with open_bus(url, swarm="t", sysid=2) as b:
            await b.publish_state(StateMsg(2, time.time(), "flying", (POI,)))
            await b.publish_mapped(MappedMsg(2, time.time(), 47.0, 8.0, 400.0))
            await b.publish_mapped(MappedMsg(2, time.time(), 47.1, 8.0, 400.0))
            await b.publish_state(StateMsg(2, time.time(), "done"))
            await wait_until(lambda: 2 in a.states() and a.states()[2].status == "done")
        await wait_until(lambda: 2 in a.left())
        assert a.lost() == set()
        # a late joiner learns the final state and the whole mapped history
        async with open_bus(url, swarm="t", sysid=3) as late:
            await wait_until(lambda: 2 in late.states() and len(late.mapped()) == 2)
            assert late.states()[2].status == "done"
            assert late.lost() == set()
    assert await reset_swarm(url, "t") == 2  # 2's state and mapped history
    async with open_bus(url, swarm="t", sysid=4) as fresh:
        await asyncio.sleep(0.3)
        assert fresh.states() == {}
        assert fresh.mapped() == []


CHILD = """
import asyncio, sys, time
from mavswarm.onboard.bus import open_bus, PoseMsg, StateMsg
async def main(url, sysid):
    async with open_bus(url, swarm="t", sysid=sysid, keepalive_s=1.0) as bus:
        await bus.publish_state(StateMsg(sysid, time.time(), "flying", ((47.0, 8.0, 400.0),)))
        print("ready", flush=True)
        while True:
            await bus.publish_pose(PoseMsg(sysid, time.time(), 47.0, 8.0, 410.0,
                                           (0.0, 0.0, 0.0), 0.5))
            await asyncio.sleep(0.1)
asyncio.run(main(sys.argv[1], int(sys.argv[2])))
"""


def spawn(url: str, sysid: int) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    p = subprocess.Popen(
        [sys.executable, "-c", CHILD, url, str(sysid)], stdout=subprocess.PIPE, text=True, env=env
    )
    assert p.stdout is not None
    if p.stdout.readline().strip() != "ready":
        p.kill()
        pytest.fail(f"bus child {sysid} did not start (exit {p.wait()})")
    return p


async def test_killed_and_frozen_vehicles_are_lost_by_their_will(mqtt_broker: Broker) -> None:
    """SIGKILL: the kernel closes the socket without DISCONNECT, the broker publishes the will
    at once. SIGSTOP: the socket stays open and silent; the broker gives up after 1.5 x
    keepalive (1 s here), but Mosquitto 2.0 checks keepalives only every 5-6 s (its
    keepalive.c), hence the bound. Observer ``a`` has pose age switched off (60 s) so the will
    is what counts; observer ``b`` notices the frozen one by pose age (1 s) first."""
    keepalive_s = 1.0
    mosquitto_check_s = 6.0
    killed = spawn(mqtt_broker.url, 7)
    frozen = spawn(mqtt_broker.url, 8)
    try:
        async with (
            open_bus(mqtt_broker.url, swarm="t", sysid=1, lost_after_s=60.0) as a,
            open_bus(mqtt_broker.url, swarm="t", sysid=2, lost_after_s=1.0) as b,
        ):
            await wait_until(
                lambda: all({7, 8} <= {p.sysid for p in x.neighbours(max_age_s=2)} for x in (a, b))
            )
            assert a.lost() == set()
            killed.send_signal(signal.SIGKILL)
            frozen.send_signal(signal.SIGSTOP)
            margin_s = 2.0  # a loaded machine
            await wait_until(lambda: 7 in a.lost(), timeout_s=margin_s)
            await wait_until(lambda: 8 in b.lost(), timeout_s=1.0 + margin_s)
            assert isinstance(b, MqttBus)
            assert 8 not in b.table.wills  # pose age, not the will yet
            await wait_until(
                lambda: 8 in a.lost(), timeout_s=1.5 * keepalive_s + mosquitto_check_s + margin_s
            )
            assert a.states()[7].pois == ((47.0, 8.0, 400.0),)  # their last states stay
            assert a.states()[8].status == "flying"
            async with open_bus(mqtt_broker.url, swarm="t", sysid=3) as late:
                await wait_until(lambda: {7, 8} <= late.lost())  # the will is retained
    finally:
        for p in (killed, frozen):
            p.kill()
            p.wait()


async def test_bus_survives_a_broker_restart(mqtt_broker: Broker) -> None:
    url = mqtt_broker.url
    async with (
        open_mqtt(parse_mqtt_url(url), swarm="t", sysid=1, keepalive_s=1.0, lost_after_s=1.0) as a,
        open_mqtt(parse_mqtt_url(url), swarm="t", sysid=2, keepalive_s=1.0, lost_after_s=1.0) as b,
    ):
        await b.publish_state(StateMsg(2, time.time(), "flying", (POI,)))
        await b.publish_mapped(MappedMsg(2, time.time(), *POI))
        await b.publish_pose(pose(2))
        await wait_until(lambda: bool(a.neighbours(max_age_s=5)))
        mqtt_broker.stop()
        await wait_until(lambda: not a.connected.is_set() and not b.connected.is_set())
        await b.publish_pose(pose(2))  # dropped, not an error
        await asyncio.sleep(1.5)
        assert a.lost() == set()  # blind while disconnected: nobody is lost by pose age
        mqtt_broker.start()  # same port, no persistence: retained messages are gone
        await wait_until(lambda: a.connects == 2 and b.connects == 2, timeout_s=15)
        await b.publish_pose(pose(2))
        await wait_until(
            lambda: any(p.t_unix_s > time.time() - 1 for p in a.neighbours(max_age_s=1))
        )
        assert b.poses_dropped >= 1
        # b published its state and mapped history again: a newcomer learns them
        async with open_bus(url, swarm="t", sysid=3) as late:
            await wait_until(lambda: 2 in late.states() and len(late.mapped()) == 1)


async def test_garbage_from_others_is_counted_and_dropped(mqtt_broker: Broker) -> None:
    u = parse_mqtt_url(mqtt_broker.url)
    async with (
        open_bus(mqtt_broker.url, swarm="t", sysid=1) as a,
        aiomqtt.Client(u.host, u.port) as raw,
    ):
        for topic, payload in [
            ("mavswarm/t/7/pose", b"xx"),
            ("mavswarm/t/7/state", b"{"),
            ("mavswarm/t/abc/state", b"{}"),
            ("mavswarm/t/7/mapped", b"[1]"),
            ("mavswarm/t/7/alive", b'{"v":1,"sysid":7,"t":0,"alive":3}'),
            ("mavswarm/t/8/pose", encode_pose(pose(7))),
            ("mavswarm/t/7/what", b"?"),
        ]:
            await raw.publish(topic, payload, qos=1)
        await raw.publish("mavswarm/t/7/pose", encode_pose(pose(7)), qos=1)
        await wait_until(lambda: bool(a.neighbours(max_age_s=5)))
        await wait_until(lambda: a.decode_errors == 7)
        assert [p.sysid for p in a.neighbours(max_age_s=5)] == [7]
        assert a.states() == {}
        assert a.lost() == set()


async def test_no_broker_is_a_clear_error() -> None:
    port = free_tcp_port()
    with pytest.raises(BusError, match=f"no MQTT broker answered at 127.0.0.1:{port}"):
        async with open_mqtt(
            parse_mqtt_url(f"mqtt://127.0.0.1:{port}"),
            swarm="t",
            sysid=1,
            keepalive_s=1.0,
            lost_after_s=3.0,
            connect_timeout_s=1.0,
        ):
            pass


def test_mqtt_bus_rounds_keepalive_up_to_whole_seconds() -> None:
    bus = MqttBus(parse_mqtt_url("mqtt://127.0.0.1:1"), "t", 1, 0.3, 1.0, time.monotonic)
    assert bus.keepalive_s == 1
    assert bus.topic("state") == "mavswarm/t/1/state"


def test_missing_mosquitto_fails_with_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    import tests.mavswarm.onboard.mqtt_broker as mb

    monkeypatch.setattr(mb.shutil, "which", lambda name: None)
    monkeypatch.setattr(mb, "SEARCH", ("/nonexistent/mosquitto",))
    with pytest.raises(pytest.fail.Exception, match="install the Debian package 'mosquitto'"):
        mb.mosquitto_binary()
