"""Addressing ("is this message for me"): the autopilots' rules per microservice, the truncated
broadcast frame that used to wipe a mission (sans-IO and over UDP against the stub), and the
broadcasts each autopilot really takes."""

from __future__ import annotations

import socket
import struct

import pytest

from mavswarm.mavlink.client import connect
from mavswarm.mavlink.codec import Codec
from mavswarm.mavlink.command import CommandReply, CommandRequest, CommandServer
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MISSION, MissionItem, MissionServer
from mavswarm.mavlink.params import Param, ParamServer
from mavswarm.mavlink.targeting import (
    EXACT_SYSTEM,
    PX4_MISSION,
    ROUTING,
    addressed_to,
    for_me,
    rule_for,
    source_of,
    targeted,
    targets_answered_by,
)
from tests.sim.sim_helpers import running_sim, wait_until

from .lossy import wire

ARDU = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
PX4 = mav.MAV_AUTOPILOT_PX4
GCS = (246, 190)
STRANGER = (77, 77)


def truncated_frame(msgid: int, src: tuple[int, int] = STRANGER) -> bytes:
    """A valid MAVLink 2 frame whose payload was truncated to nothing: 10 header bytes and the
    CRC. Every field reads as 0, so targets are 0/0 (broadcast)."""
    header = struct.pack(
        "<BBBBBBBHB", 0xFD, 0, 0, 0, 0, src[0], src[1], msgid & 0xFFFF, msgid >> 16
    )
    crc = mav.x25crc(header[1:])
    crc.accumulate(bytes([mav.mavlink_map[msgid].crc_extra]))
    return header + struct.pack("<H", crc.crc)


def five_items(lat_deg: float = 47.0) -> list[MissionItem]:
    return [
        MissionItem(seq=i, x=round((lat_deg + i * 1e-5) * 1e7), y=85_000_000, z=10.0 + i)
        for i in range(5)
    ]


@pytest.mark.parametrize(
    "msgid", [mav.MAVLINK_MSG_ID_MISSION_COUNT, mav.MAVLINK_MSG_ID_MISSION_CLEAR_ALL]
)
@pytest.mark.parametrize("autopilot", [ARDU, PX4, None])
def test_truncated_broadcast_frame_leaves_the_mission(msgid: int, autopilot: int | None) -> None:
    frame = truncated_frame(msgid)
    assert len(frame) == 12
    (msg,) = Codec(1, 1).decode_datagram(frame)
    assert (msg.target_system, msg.target_component) == (0, 0)
    s = MissionServer(
        system_id=1, component_id=1, autopilot=autopilot, initial={MISSION: five_items()}
    )
    assert s.handle(msg, 0.0) == []
    assert s.drain() == []  # no answer either: the message was not for this vehicle
    assert len(s.items()) == 5
    # the same message naming the vehicle is served (an ACK, and the list is emptied)
    if msgid == mav.MAVLINK_MSG_ID_MISSION_COUNT:
        targeted = mav.MAVLink_mission_count_message(1, 1, 0, MISSION)
    else:
        targeted = mav.MAVLink_mission_clear_all_message(1, 1, MISSION)
    s.handle(wire(targeted, *GCS), 0.0)
    assert [m.get_type() for m in s.drain()] == ["MISSION_ACK"]
    assert s.items() == ()


@pytest.mark.parametrize("autopilot", [ARDU, PX4])
def test_truncated_set_current_does_not_restart_the_mission(autopilot: int) -> None:
    s = MissionServer(
        system_id=1, component_id=1, autopilot=autopilot, initial={MISSION: five_items()}
    )
    s.set_current(3)
    s.drain()
    (msg,) = Codec(1, 1).decode_datagram(truncated_frame(mav.MAVLINK_MSG_ID_MISSION_SET_CURRENT))
    assert s.handle(msg, 0.0) == []
    assert s.current_seq == 3
    assert s.drain() == []


def test_mission_components_per_autopilot() -> None:
    for autopilot, planner_ok in ((PX4, True), (ARDU, False)):
        s = MissionServer(system_id=3, component_id=1, autopilot=autopilot)
        s.handle(wire(mav.MAVLink_mission_request_list_message(3, 190, MISSION), *GCS), 0.0)
        assert bool(s.drain()) is planner_ok  # PX4 takes MAV_COMP_ID_MISSIONPLANNER too
        for target in ((3, 1), (3, 0)):
            s.handle(wire(mav.MAVLink_mission_request_list_message(*target, MISSION), *GCS), 0.0)
            assert [m.get_type() for m in s.drain()] == ["MISSION_COUNT"]
        for target in ((0, 0), (0, 1), (4, 1), (3, 2)):
            s.handle(wire(mav.MAVLink_mission_request_list_message(*target, MISSION), *GCS), 0.0)
            assert s.drain() == []


def test_rules_table() -> None:
    assert rule_for(ARDU, "mission") == rule_for(None, "mission") == EXACT_SYSTEM
    assert rule_for(PX4, "mission") == PX4_MISSION
    assert rule_for(ARDU, "param") == rule_for(None, "command") == ROUTING
    assert (
        rule_for(PX4, "param")
        == rule_for(PX4, "command", mav.MAV_CMD_COMPONENT_ARM_DISARM)
        == EXACT_SYSTEM
    )
    caps = rule_for(PX4, "command", mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)
    assert caps.accepts(0, 42, 1, 1)
    assert caps.accepts(1, 42, 1, 1)
    assert not caps.accepts(2, 1, 1, 1)
    hb = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    assert addressed_to(hb, 1, 1, EXACT_SYSTEM)  # no target fields: for everyone


def _params(autopilot: int) -> ParamServer:
    return ParamServer(
        [Param("WPNAV_SPEED", 500.0, mav.MAV_PARAM_TYPE_REAL32)],
        system_id=1,
        component_id=1,
        autopilot=autopilot,
        encoding="cast" if autopilot == ARDU else "bytewise",
    )


def test_broadcast_parameter_requests_follow_each_autopilot() -> None:
    for autopilot, served in ((ARDU, True), (PX4, False)):
        p = _params(autopilot)
        p.handle(wire(mav.MAVLink_param_request_list_message(0, 0), *GCS), 0.0)
        assert bool(p.drain()) is served
        p.handle(
            wire(
                mav.MAVLink_param_set_message(
                    0, 0, b"WPNAV_SPEED", 700.0, mav.MAV_PARAM_TYPE_REAL32
                ),
                *GCS,
            ),
            0.0,
        )
        assert (p.get("WPNAV_SPEED").value == 700.0) is served
        p.handle(wire(mav.MAVLink_param_request_read_message(1, 0, b"WPNAV_SPEED", -1), *GCS), 0.0)
        assert [m.get_type() for m in p.drain()][-1:] == ["PARAM_VALUE"]  # addressed: both
    p = _params(PX4)
    p.handle(wire(mav.MAVLink_param_request_list_message(1, 7), *GCS), 0.0)
    assert p.drain() == []  # another component of the vehicle


def _commands(autopilot: int) -> tuple[CommandServer, list[int]]:
    ran: list[int] = []

    def handler(r: CommandRequest) -> CommandReply:
        ran.append(r.command)
        return CommandReply(mav.MAV_RESULT_ACCEPTED)

    return CommandServer(handler, system_id=1, component_id=1, autopilot=autopilot), ran


def test_broadcast_commands_follow_each_autopilot() -> None:
    arm = mav.MAV_CMD_COMPONENT_ARM_DISARM
    caps = mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
    for autopilot, broadcast_arm in ((ARDU, True), (PX4, False)):
        s, ran = _commands(autopilot)
        s.handle(
            wire(mav.MAVLink_command_long_message(0, 0, arm, 0, 1, 0, 0, 0, 0, 0, 0), *GCS), 0.0
        )
        s.handle(
            wire(mav.MAVLink_command_int_message(0, 0, 0, arm, 0, 0, 1, 0, 0, 0, 0, 0, 0), *GCS),
            0.0,
        )
        assert ran == ([arm, arm] if broadcast_arm else [])
        ran.clear()
        s.handle(
            wire(mav.MAVLink_command_long_message(0, 0, caps, 0, 1, 0, 0, 0, 0, 0, 0), *GCS), 0.0
        )
        assert ran == [caps]  # both take this one as a broadcast
        ran.clear()
        s.handle(
            wire(mav.MAVLink_command_long_message(1, 1, arm, 0, 1, 0, 0, 0, 0, 0, 0), *GCS), 0.0
        )
        assert ran == [arm]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
async def test_truncated_frames_over_udp_leave_the_stubs_mission(autopilot: str) -> None:
    async with running_sim(1, autopilot, speedup=1.0) as sim:
        port = sim.local_port(1)
        async with connect(f"udpout:127.0.0.1:{port}") as conn:
            (v,) = await conn.wait_vehicles(1, timeout_s=10.0)
            await v.upload_mission(five_items())
            assert len(sim.swarm.nodes[0].mission.items()) == 5
            endpoint = next(ep for ep in sim.server.sockets if 0 in ep.indices)
            before = endpoint.rx_datagrams
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                for msgid in (
                    mav.MAVLINK_MSG_ID_MISSION_COUNT,
                    mav.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
                ):
                    s.sendto(truncated_frame(msgid), ("127.0.0.1", port))
                await wait_until(
                    lambda: endpoint.rx_datagrams >= before + 2, 5.0, "the stub reading both frames"
                )
            held = await v.download_mission()
            assert [(i.x, i.z) for i in held] == [(i.x, i.z) for i in five_items()]
            await v.clear_mission()  # the addressed clear still works
            assert sim.swarm.nodes[0].mission.items() == ()


class _Me:
    system_id = 3
    component_id = 1


def test_shared_address_helpers() -> None:
    msg = wire(
        targeted(mav.MAVLink_mission_count_message, (3, 1), count=2, mission_type=MISSION), *GCS
    )
    assert (msg.target_system, msg.target_component, msg.count) == (3, 1, 2)
    assert source_of(msg) == GCS
    assert for_me(msg, _Me(), EXACT_SYSTEM)
    other = wire(
        targeted(mav.MAVLink_mission_count_message, (4, 1), count=2, mission_type=MISSION), *GCS
    )
    assert not for_me(other, _Me(), ROUTING)
    assert for_me(wire(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), *GCS), _Me())
    assert targets_answered_by((3, 1)) == ((3, 1), (3, 0))
