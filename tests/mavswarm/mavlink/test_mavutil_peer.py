"""A real peer: pymavlink's own ``mavutil`` talks to the core over loopback UDP.

mavutil as ground station against the core's vehicle roles (heartbeats, COMMAND_LONG ->
COMMAND_ACK, mission upload and download, legacy MISSION_REQUEST), and mavutil as a minimal
vehicle against the core's ground facade. mavutil is blocking, so it runs in a worker thread
while the core runs on the event loop. (Tests may use mavutil; library code never does.)
"""

from __future__ import annotations

import asyncio
import os
import threading
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # mavutil speaks MAVLink 2, like the core

from pymavlink import mavutil

from mavswarm.mavlink.client import ConnectionConfig, connect
from mavswarm.mavlink.command import CommandConfig
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MissionConfig, MissionItem
from mavswarm.ports import free_udp_port

from .test_client import ARDU, TinyVehicle

N_ITEMS = 12


def _items() -> list[MissionItem]:
    return [
        MissionItem(seq=i, x=473977420 + 10 * i, y=85455940 - 7 * i, z=5.0 + i)
        for i in range(N_ITEMS)
    ]


def _recv(conn: Any, types: list[str], timeout_s: float = 5.0) -> Any:
    msg = conn.recv_match(type=types, blocking=True, timeout=timeout_s)
    assert msg is not None, f"mavutil: no {types} within {timeout_s} s"
    return msg


def mavutil_gcs(port: int) -> dict[str, Any]:
    """The ground station side, written the way a pymavlink script would be."""
    gcs = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{port}", source_system=255, source_component=190, dialect="ardupilotmega"
    )
    out: dict[str, Any] = {}
    try:
        gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = gcs.wait_heartbeat(timeout=5)
        assert hb is not None
        out["heartbeat"] = (hb.get_srcSystem(), hb.type, hb.autopilot)

        gcs.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = _recv(gcs, ["COMMAND_ACK"])
        out["arm_ack"] = (ack.command, ack.result)
        gcs.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)  # nobody handles it
        ack = _recv(gcs, ["COMMAND_ACK"])
        out["unknown_ack"] = (ack.command, ack.result)

        # mission upload: COUNT -> REQUEST_INT(seq) ... -> ACK
        items = _items()
        gcs.mav.mission_count_send(1, 1, len(items), mav.MAV_MISSION_TYPE_MISSION)
        requested = []
        while True:
            m = _recv(gcs, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"])
            if m.get_type() == "MISSION_ACK":
                out["upload_ack"] = m.type
                break
            requested.append(m.seq)
            it = items[m.seq]
            gcs.mav.mission_item_int_send(
                1,
                1,
                it.seq,
                it.frame,
                it.command,
                it.current,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                it.x,
                it.y,
                it.z,
                it.mission_type,
            )
        out["requested"] = requested

        # mission download, the new way (REQUEST_INT) for even items, legacy REQUEST for odd
        gcs.mav.mission_request_list_send(1, 1, mav.MAV_MISSION_TYPE_MISSION)
        count = _recv(gcs, ["MISSION_COUNT"]).count
        got = []
        for seq in range(count):
            if seq % 2:
                gcs.mav.mission_request_send(1, 1, seq, mav.MAV_MISSION_TYPE_MISSION)
            else:
                gcs.mav.mission_request_int_send(1, 1, seq, mav.MAV_MISSION_TYPE_MISSION)
            m = _recv(gcs, ["MISSION_ITEM_INT", "MISSION_ITEM"])
            got.append(
                (
                    m.get_type(),
                    MissionItem.from_message(m) if m.get_type() == "MISSION_ITEM_INT" else None,
                )
            )
        gcs.mav.mission_ack_send(1, 1, mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION)
        out["downloaded"] = got
        return out
    finally:
        gcs.close()


async def test_mavutil_gcs_against_core_vehicle_roles() -> None:
    v = TinyVehicle(1, ARDU)
    await v.start(0, url="udpin:127.0.0.1:0")
    assert v.node is not None
    addr = v.node.transport.local_address
    assert addr is not None
    try:
        out = await asyncio.wait_for(asyncio.to_thread(mavutil_gcs, addr[1]), 60)
    finally:
        await v.stop()
    assert out["heartbeat"] == (1, mav.MAV_TYPE_QUADROTOR, ARDU)
    assert out["arm_ack"] == (mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_RESULT_ACCEPTED)
    assert v.armed
    assert out["unknown_ack"] == (31999, mav.MAV_RESULT_UNSUPPORTED)
    assert out["upload_ack"] == mav.MAV_MISSION_ACCEPTED
    assert out["requested"] == list(range(N_ITEMS))
    assert list(v.mission_server.items()) == _items()
    # every item comes back as MISSION_ITEM_INT, also to the legacy MISSION_REQUEST
    assert [t for t, _ in out["downloaded"]] == ["MISSION_ITEM_INT"] * N_ITEMS
    assert [it for _, it in out["downloaded"]] == _items()


def mavutil_vehicle(port: int, stop: threading.Event, log: dict[str, Any]) -> None:
    """A minimal vehicle in pymavlink: heartbeats, acks every command, accepts uploads."""
    veh = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=7, source_component=1, dialect="ardupilotmega"
    )
    log["commands"] = []
    stored: list[Any] = []
    upload: dict[str, Any] = {}
    next_hb = 0.0
    try:
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_hb:  # (mavutil's udpin sends nothing until it heard a peer)
                next_hb = now + 0.1
                veh.mav.heartbeat_send(
                    mav.MAV_TYPE_QUADROTOR,
                    mav.MAV_AUTOPILOT_PX4,
                    mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    0,
                    mav.MAV_STATE_STANDBY,
                )
            m = veh.recv_match(blocking=True, timeout=0.02)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "COMMAND_LONG" and m.target_system == 7:
                log["commands"].append((m.command, m.param1, m.param2, m.param3))
                veh.mav.command_ack_send(
                    m.command,
                    mav.MAV_RESULT_ACCEPTED,
                    0,
                    0,
                    m.get_srcSystem(),
                    m.get_srcComponent(),
                )
            elif kind == "MISSION_COUNT" and m.target_system == 7:
                upload = {"count": m.count, "items": [], "src": m.get_srcSystem()}
                veh.mav.mission_request_int_send(m.get_srcSystem(), m.get_srcComponent(), 0, 0)
            elif kind == "MISSION_ITEM_INT" and m.target_system == 7 and upload:
                if m.seq == len(upload["items"]):
                    upload["items"].append(MissionItem.from_message(m))
                if len(upload["items"]) < upload["count"]:
                    veh.mav.mission_request_int_send(
                        m.get_srcSystem(), m.get_srcComponent(), len(upload["items"]), 0
                    )
                else:
                    stored = upload["items"]
                    veh.mav.mission_ack_send(
                        m.get_srcSystem(), m.get_srcComponent(), mav.MAV_MISSION_ACCEPTED, 0
                    )
    finally:
        log["stored"] = stored
        veh.close()


async def test_core_ground_facade_against_a_mavutil_vehicle() -> None:
    port = free_udp_port()
    stop = threading.Event()
    log: dict[str, Any] = {}
    thread = asyncio.ensure_future(asyncio.to_thread(mavutil_vehicle, port, stop, log))
    await asyncio.sleep(0.2)  # let it bind
    cfg = ConnectionConfig(
        heartbeat_interval_s=0.1,
        command=CommandConfig(timeout_s=0.5),
        mission=MissionConfig(timeout_s=0.5, item_timeout_s=0.2),
    )
    try:
        async with connect(f"udpout:127.0.0.1:{port}", config=cfg) as conn:
            (h,) = await conn.wait_vehicles(1, timeout_s=10)
            assert (h.sysid, h.autopilot) == (7, mav.MAV_AUTOPILOT_PX4)
            await h.arm()
            await h.set_mode("AUTO.MISSION")
            await h.upload_mission(_items(), verify=False)  # this vehicle cannot download
    finally:
        stop.set()
        await asyncio.wait_for(thread, 10)
    assert log["commands"][0] == (mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0)
    assert log["commands"][1] == (mav.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 4.0)
    assert log["stored"] == _items()
