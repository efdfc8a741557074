"""Router: discovery over several links, many systems per link, loss, routing rules."""

from __future__ import annotations

import pytest

from mavswarm.mavlink.codec import Codec
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.router import (
    Router,
    RouterConfig,
    SystemDiscovered,
    SystemLost,
    SystemMoved,
)


def wire(msg: mav.MAVLink_message, sysid: int, compid: int = 1) -> mav.MAVLink_message:
    """Give a message real source ids by passing it through a codec pair."""
    (m,) = Codec(255, 190).decode(Codec(sysid, compid).encode(msg))
    return m


def heartbeat(
    sysid: int,
    compid: int = 1,
    mav_type: int = mav.MAV_TYPE_QUADROTOR,
    autopilot: int = mav.MAV_AUTOPILOT_PX4,
) -> mav.MAVLink_message:
    return wire(mav.MAVLink_heartbeat_message(mav_type, autopilot, 0, 0, 4, 3), sysid, compid)


def command(target_system: int, target_component: int = 1) -> mav.MAVLink_message:
    return mav.MAVLink_command_long_message(
        target_system, target_component, 400, 0, 1, 0, 0, 0, 0, 0, 0
    )


def test_discovery_many_systems_many_links() -> None:
    r = Router()
    events = []
    for link in ("a", "b"):
        for s in range(1, 6):
            sysid = s if link == "a" else 10 + s
            events += r.handle(heartbeat(sysid), 0.0, link)
    events += r.handle(heartbeat(255, 190, mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID), 0.0, "c")
    assert len(events) == 11
    assert all(isinstance(e, SystemDiscovered) for e in events)
    assert [s.sysid for s in r.vehicles()] == [1, 2, 3, 4, 5, 11, 12, 13, 14, 15]
    assert r.system(12) is not None
    info = r.system(12)
    assert info is not None
    assert (info.link, info.mav_type, info.autopilot) == (
        "b",
        mav.MAV_TYPE_QUADROTOR,
        mav.MAV_AUTOPILOT_PX4,
    )
    assert r.links == ["a", "b", "c"]
    # a second heartbeat is not a new discovery
    assert r.handle(heartbeat(1), 0.5, "a") == []


def test_lost_after_configured_silence_and_rediscovered() -> None:
    r = Router(RouterConfig(lost_after_s=2.0))
    r.handle(heartbeat(1), 0.0, 0)
    r.handle(heartbeat(2), 0.0, 0)
    assert r.next_deadline() == 2.0
    r.handle(heartbeat(2), 1.5, 0)
    assert r.tick(1.9) == []
    lost = r.tick(2.0)
    assert lost == [SystemLost(1, 1, 0, 2.0)]
    assert [s.sysid for s in r.systems()] == [2]
    assert [s.sysid for s in r.systems(include_lost=True)] == [1, 2]
    (lost2,) = r.tick(3.6)
    assert isinstance(lost2, SystemLost)
    assert (lost2.sysid, lost2.silence_s) == (2, pytest.approx(2.1))
    assert r.next_deadline() is None
    again = r.handle(heartbeat(1), 5.0, 0)
    assert len(again) == 1
    assert isinstance(again[0], SystemDiscovered)


def test_non_heartbeat_traffic_does_not_keep_system_alive_but_updates_route() -> None:
    r = Router(RouterConfig(lost_after_s=1.0))
    r.handle(heartbeat(1), 0.0, "a")
    pos = wire(mav.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0), 1)
    r.handle(pos, 0.9, "b")
    assert r.link_of(1, 1) == "b"
    assert len(r.tick(1.0)) == 1


def test_routing_rules() -> None:
    r = Router()
    r.handle(heartbeat(1), 0.0, "a")
    r.handle(heartbeat(1, 100, mav.MAV_TYPE_CAMERA, mav.MAV_AUTOPILOT_INVALID), 0.0, "c")
    r.handle(heartbeat(2), 0.0, "b")
    r.handle(heartbeat(3), 0.0, "b")
    assert r.route(command(1, 1)) == ["a"]
    assert r.route(command(1, 100)) == ["c"]
    assert r.route(command(1, 0)) == ["a", "c"]  # whole system: all its links
    assert r.route(command(1, 42)) == ["a", "c"]  # unheard component of a known system
    assert r.route(command(3)) == ["b"]
    assert r.route(command(0, 0)) == ["a", "c", "b"]  # broadcast
    assert r.route(command(0, 0), from_link="b") == ["a", "c"]  # never back to the source
    assert r.route(command(3), from_link="b") == []
    hb = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)  # no target fields: broadcast
    assert r.route(hb) == ["a", "c", "b"]
    assert r.route(command(99)) == ["a", "c", "b"]  # unknown: flooded by default
    assert r.knows(3)
    assert not r.knows(99)
    strict = Router(RouterConfig(flood_unknown=False))
    strict.handle(heartbeat(1), 0.0, "a")
    assert strict.route(command(99)) == []


def test_system_moving_to_another_link_moves_its_routes() -> None:
    r = Router()
    r.handle(heartbeat(7), 0.0, ("127.0.0.1", 5000))
    events = r.handle(heartbeat(7), 1.0, ("127.0.0.1", 5001))
    assert events == [SystemMoved(7, 1, ("127.0.0.1", 5000), ("127.0.0.1", 5001))]
    assert r.route(command(7, 0)) == [("127.0.0.1", 5001)]
    assert r.route(command(7, 1)) == [("127.0.0.1", 5001)]


def test_remove_link_and_forget() -> None:
    r = Router(RouterConfig(flood_unknown=False))
    r.handle(heartbeat(1), 0.0, "a")
    r.handle(heartbeat(2), 0.0, "b")
    r.remove_link("a")
    assert r.route(command(1)) == []
    assert r.links == ["b"]
    r.forget(2, 1)
    assert r.route(command(2)) == []
    assert [s.sysid for s in r.systems()] == [1]


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="lost_after_s"):
        RouterConfig(lost_after_s=0)
