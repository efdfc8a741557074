"""The asyncio side: mode helpers, the Node runner over loopback UDP, and the ground facade."""

from __future__ import annotations

import asyncio

import pytest

from mavswarm.mavlink import dialect
from mavswarm.mavlink.client import Node
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import (
    MissionClient,
    MissionItem,
    MissionServer,
    MissionTransferFailed,
    UploadComplete,
)
from mavswarm.mavlink.transport import LossConfig, open_transport

PX4 = mav.MAV_AUTOPILOT_PX4
ARDU = mav.MAV_AUTOPILOT_ARDUPILOTMEGA


# -- dialect helpers ---------------------------------------------------------------------------


def test_arducopter_modes() -> None:
    assert dialect.custom_mode_for(ARDU, "guided") == 4
    assert dialect.custom_mode_for(ARDU, "MISSION") == 3  # alias of AUTO
    assert dialect.set_mode_params(ARDU, "LAND") == (1.0, 9.0, 0.0)
    assert dialect.mode_name(ARDU, 6) == "RTL"
    assert dialect.mode_name(ARDU, 99) == "MODE(99)"
    with pytest.raises(KeyError, match="unknown ArduCopter mode 'fly'"):
        dialect.custom_mode_for(ARDU, "fly")


def test_px4_modes_pack_main_and_sub_mode() -> None:
    mission = dialect.custom_mode_for(PX4, "AUTO.MISSION")
    assert mission == (4 << 16) | (4 << 24)
    assert dialect.custom_mode_for(PX4, "mission") == mission
    assert dialect.set_mode_params(PX4, "offboard") == (1.0, 6.0, 0.0)
    assert dialect.set_mode_params(PX4, "hold") == (1.0, 4.0, 3.0)
    assert dialect.custom_mode_from_params(PX4, 4.0, 3.0) == dialect.custom_mode_for(PX4, "HOLD")
    assert dialect.mode_name(PX4, dialect.custom_mode_for(PX4, "RTL")) == "AUTO.RTL"
    assert dialect.mode_name(PX4, dialect.px4_custom_mode(3)) == "POSCTL"
    assert "AUTO.LAND" in dialect.mode_names(PX4)


def test_enum_and_message_helpers() -> None:
    assert dialect.enum_name("MAV_RESULT", 4) == "MAV_RESULT_FAILED"
    assert dialect.enum_name("MAV_RESULT", 250) == "250"
    assert dialect.enum_value("MAV_RESULT", "denied") == mav.MAV_RESULT_DENIED
    assert dialect.message_id("attitude") == mav.MAVLINK_MSG_ID_ATTITUDE
    assert dialect.message_id(0) == 0
    with pytest.raises(KeyError):
        dialect.message_id("NO_SUCH_MESSAGE")
    with pytest.raises(KeyError):
        dialect.enum_value("MAV_RESULT", "nope")


# -- Node ----------------------------------------------------------------------------------------


async def _pair(loss: float = 0.0) -> tuple[Node, Node, MissionServer, MissionClient]:
    server = MissionServer(system_id=1, component_id=1)
    client = MissionClient(system_id=255, component_id=190)
    vt = await open_transport("udpin:127.0.0.1:0")
    addr = vt.local_address
    assert addr is not None
    gt = await open_transport(
        f"udpout:127.0.0.1:{addr[1]}", loss=LossConfig(loss, seed=3) if loss else None
    )
    vehicle = Node(vt, system_id=1, component_id=1, machines=[server])
    ground = Node(gt, system_id=255, component_id=190, machines=[client])
    vehicle.start()
    ground.start()
    return vehicle, ground, server, client


async def test_node_runs_mission_upload_over_udp_with_loss() -> None:
    vehicle, ground, server, client = await _pair(loss=0.2)
    events: list[object] = []
    done = asyncio.Event()

    def on_event(ev: object) -> None:
        events.append(ev)
        if isinstance(ev, UploadComplete | MissionTransferFailed):
            done.set()

    ground.on_event(on_event)
    items = [MissionItem(seq=i, x=i, y=2 * i, z=5.0) for i in range(10)]
    try:
        client.start_upload(items, target_system=1, now_s=ground.now())
        ground.poke()
        await asyncio.wait_for(done.wait(), 60)
        assert isinstance(events[-1], UploadComplete)
        assert list(server.items()) == items
        assert ground.transport.stats.dropped_out + ground.transport.stats.dropped_in > 0
        # the vehicle learnt the ground station's address as a route
        assert vehicle.router.knows(255)
        assert ground.decode_stats.frames_in > 0
    finally:
        await ground.close()
        await vehicle.close()


async def test_node_survives_failing_callbacks_and_garbage() -> None:
    vehicle, ground, _server, _client = await _pair()

    def bad(msg: object, peer: object) -> None:
        raise RuntimeError("subscriber bug")

    vehicle.on_message(bad)
    seen = asyncio.Event()
    vehicle.on_message(lambda m, p: seen.set())
    try:
        ground.transport.send(b"\xfd\x01garbage-not-mavlink" * 3)
        ground.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        await asyncio.wait_for(seen.wait(), 10)
        assert vehicle.callback_errors == 1
        assert vehicle.decode_stats.bad_bytes > 0
    finally:
        await ground.close()
        await vehicle.close()
