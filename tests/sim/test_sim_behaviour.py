"""Flight behaviour through the MAVLink node path (IO-free, fast): RTL, LAND speeds, mission
DO_CHANGE_SPEED and hold times, SET_POSITION_TARGET frames and type masks, the message-interval
service, REQUEST_MESSAGE and the simulation clock in ``time_boot_ms``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MissionItem
from sim.swarm import Swarm, SwarmConfig, specs_for
from tests.sim.test_sim_faults import command, run_s, stamp

POS_ONLY = 0b0000_1111_1111_1000
VEL_ONLY = 0b0000_1111_1100_0111


def guided_in_air(
    autopilot: str = "ardupilot", alt_m: float = 5.0, params: dict[str, float] | None = None
) -> Swarm:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, autopilot), params=params or {}))
    v = sw.vehicles[0]
    if autopilot == "ardupilot":
        assert v.try_mode(4) == 0
        assert v.arm() == 0
        assert v.takeoff(alt_m) == 0
    else:
        v.params["MIS_TAKEOFF_ALT"] = alt_m
        assert v.arm() == 0
        assert v.takeoff(math.nan) == 0
    run_s(sw, 8.0)
    assert v.alt_rel_m == pytest.approx(alt_m, abs=0.3)
    return sw


def load_mission(sw: Swarm, items: list[MissionItem]) -> None:
    node = sw.nodes[0]
    node.mission = type(node.mission)(system_id=1, component_id=1, initial={0: items})
    node.machines = (node.mission, node.commands, node.params)
    sw.vehicles[0].mission_replaced()


def latlon(sw: Swarm, north: float, east: float) -> tuple[int, int]:
    lat, lon, _ = sw.geo.to_geodetic(np.array([[north, east, 0.0]]))
    return round(lat[0] * 1e7), round(lon[0] * 1e7)


def test_arducopter_rtl_climbs_returns_loiters_lands_and_disarms() -> None:
    sw = guided_in_air("ardupilot", 5.0)
    v = sw.vehicles[0]
    lat, lon = latlon(sw, 20.0, 0.0)
    assert v.reposition(lat / 1e7, lon / 1e7, sw.geo.alt0_m + 5.0, 0, math.nan) == 0
    run_s(sw, 10.0)
    assert command(sw, 1, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == 0
    assert v.mode.name == "RTL"
    alts, norths = [], []
    for _ in range(600):
        run_s(sw, 0.1)
        alts.append(v.alt_rel_m)
        norths.append(float(v.est_pos[0]))
        if not v.armed:
            break
    assert not v.armed
    assert v.on_ground
    assert max(alts) == pytest.approx(15.0, abs=0.5)  # RTL_ALT 1500 cm
    k = next(j for j, a in enumerate(alts) if a >= 14.5)
    assert norths[k] > 15.0  # climbed before returning
    assert abs(v.est_pos[0]) < 0.6
    assert abs(v.est_pos[1]) < 0.6


def test_px4_rtl_and_land_speed() -> None:
    sw = guided_in_air("px4", 8.0, params={"RTL_RETURN_ALT": 12.0, "RTL_DESCEND_ALT": 6.0})
    v = sw.vehicles[0]
    assert command(sw, 1, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == 0
    assert v.mode.name == "AUTO.RTL"
    # close to home: PX4 returns at the current altitude, descends to RTL_DESCEND_ALT, lands
    descent = []
    for _ in range(400):
        run_s(sw, 0.1)
        descent.append(-float(v.vel[2]))
        if v.landed:
            break
    assert v.landed
    assert v.alt_rel_m < 0.1
    low = descent[-15:-5]
    assert np.mean(low) == pytest.approx(-0.7, abs=0.1)  # MPC_LAND_SPEED near the ground
    run_s(sw, 2.5)
    assert not v.armed  # COM_DISARM_LAND 2 s


def test_mission_speed_hold_time_and_reached_order() -> None:
    sw = guided_in_air("ardupilot", 5.0)
    v = sw.vehicles[0]
    x1, y1 = latlon(sw, 30.0, 0.0)
    x2, y2 = latlon(sw, 30.0, 30.0)
    load_mission(
        sw,
        [
            MissionItem(seq=0),  # home
            MissionItem(seq=1, command=mav.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=3.0),
            MissionItem(seq=2, x=x1, y=y1, z=5.0, param1=4.0),  # hold 4 s
            MissionItem(seq=3, command=mav.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=8.0),
            MissionItem(seq=4, x=x2, y=y2, z=5.0),
        ],
    )
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, 1, 3) == 0
    speeds: list[tuple[int, float]] = []
    t_reached: dict[int, float] = {}
    for _ in range(800):
        run_s(sw, 0.05)
        speeds.append((v.mission_seq, float(np.hypot(*v.vel[:2]))))
        for e in sw.log.events:
            if e["kind"] == "mission_reached":
                t_reached.setdefault(e["value"], e["t_s"])
        if v.mission_finished:
            break
    assert v.mission_finished
    assert v.mode.name == "AUTO"
    assert sorted(t_reached) == [2, 4]
    leg1 = max(s for seq, s in speeds if seq == 2)
    leg2 = max(s for seq, s in speeds if seq == 4)
    assert leg1 == pytest.approx(3.0, abs=0.1)
    assert leg2 == pytest.approx(8.0, abs=0.2)
    currents = [e["value"] for e in sw.log.events if e["kind"] == "mission_current"]
    assert currents[:4] == [1, 2, 3, 4]
    # the hold: item 3 became current 4 s after item 2 was reached
    t_cur3 = next(
        e["t_s"] for e in sw.log.events if e["kind"] == "mission_current" and e["value"] == 3
    )
    assert t_cur3 - t_reached[2] == pytest.approx(4.0, abs=0.1)


def target_local(
    sw: Swarm,
    frame: int,
    mask: int,
    pos: tuple[float, float, float],
    vel: tuple[float, float, float] = (0, 0, 0),
    yaw: float = 0.0,
) -> None:
    sw.handle(
        0,
        stamp(
            mav.MAVLink_set_position_target_local_ned_message(
                sw.clock.time_boot_ms, 1, 1, frame, mask, *pos, *vel, 0, 0, 0, yaw, 0
            )
        ),
    )


def test_position_targets_in_local_and_body_frames_and_global_int() -> None:
    sw = guided_in_air("ardupilot", 5.0)
    v = sw.vehicles[0]
    target_local(sw, mav.MAV_FRAME_LOCAL_NED, POS_ONLY, (10.0, 5.0, -8.0))
    run_s(sw, 15.0)
    assert v.est_pos == pytest.approx([10.0, 5.0, -8.0], abs=0.1)
    # yaw to east, then a BODY_NED offset of 4 m forward goes 4 m east
    target_local(sw, mav.MAV_FRAME_LOCAL_NED, POS_ONLY & ~1024, (10.0, 5.0, -8.0), yaw=math.pi / 2)
    run_s(sw, 5.0)
    assert v.yaw == pytest.approx(math.pi / 2, abs=0.02)
    target_local(sw, mav.MAV_FRAME_BODY_NED, POS_ONLY & ~1024, (4.0, 0.0, 0.0), yaw=math.pi / 2)
    run_s(sw, 8.0)
    assert v.est_pos == pytest.approx([10.0, 9.0, -8.0], abs=0.15)
    # BODY_NED velocity 1 m/s forward (east while facing east) for 3 s
    start = v.est_pos.copy()
    for _ in range(6):
        target_local(
            sw, mav.MAV_FRAME_BODY_NED, VEL_ONLY & ~1024, (0, 0, 0), (1.0, 0, 0), yaw=math.pi / 2
        )
        run_s(sw, 0.5)
    moved = v.est_pos - start
    assert moved[1] > 2.0
    assert abs(moved[0]) < 0.2
    # mixed mask: velocity north with the altitude held by position
    mixed = 1 | 2 | 16 | 32 | 64 | 128 | 256 | 1024 | 2048  # use z and vx only
    target_local(sw, mav.MAV_FRAME_LOCAL_NED, mixed, (0, 0, -6.0), (1.5, 0, 0))
    run_s(sw, 2.5)
    assert v.vel[0] == pytest.approx(1.5, abs=0.1)
    run_s(sw, 2.0)
    assert v.est_pos[2] == pytest.approx(-6.0, abs=0.2)
    # SET_POSITION_TARGET_GLOBAL_INT, relative altitude
    lat, lon = latlon(sw, -5.0, -5.0)
    sw.handle(
        0,
        stamp(
            mav.MAVLink_set_position_target_global_int_message(
                sw.clock.time_boot_ms,
                1,
                1,
                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                POS_ONLY,
                lat,
                lon,
                3.0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )
        ),
    )
    run_s(sw, 15.0)
    assert v.est_pos == pytest.approx([-5.0, -5.0, -3.0], abs=0.15)
    # targets for another system id are ignored
    sw.handle(
        0,
        stamp(
            mav.MAVLink_set_position_target_local_ned_message(
                0, 7, 1, mav.MAV_FRAME_LOCAL_NED, POS_ONLY, 50, 50, -5, 0, 0, 0, 0, 0, 0, 0, 0
            )
        ),
    )
    run_s(sw, 3.0)
    assert v.est_pos == pytest.approx([-5.0, -5.0, -3.0], abs=0.15)


def count(msgs: list, kind: str) -> int:
    return sum(m.get_type() == kind for m in msgs)


def test_message_intervals_request_message_and_time_boot_ms() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, "px4")))
    sw.drain(0)
    run_s(sw, 10.0)
    msgs = sw.drain(0)
    assert count(msgs, "HEARTBEAT") == 10
    assert count(msgs, "GLOBAL_POSITION_INT") == 100  # 10 Hz default
    gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    assert gpi[-1].time_boot_ms == pytest.approx(10_000, abs=100)  # the simulation clock
    interval = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert command(sw, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, interval, 500_000) == 0  # 2 Hz
    run_s(sw, 10.0)
    assert count(sw.drain(0), "GLOBAL_POSITION_INT") == pytest.approx(20, abs=1)
    assert command(sw, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, interval, -1) == 0  # off
    run_s(sw, 3.0)
    assert count(sw.drain(0), "GLOBAL_POSITION_INT") == 0
    assert command(sw, 1, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    run_s(sw, 0.05)
    av = [m for m in sw.drain(0) if m.get_type() == "AUTOPILOT_VERSION"]
    assert len(av) == 1
    assert av[0].capabilities & mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    sw.handle(
        0,
        stamp(
            mav.MAVLink_command_long_message(
                1, 1, mav.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0
            )
        ),
    )
    home = [m for m in sw.drain(0) if m.get_type() == "HOME_POSITION"]
    assert home
    assert home[0].latitude == round(sw.geo.lat0_deg * 1e7)
    # an unknown message id is refused as an invalid parameter
    assert command(sw, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 60000, 100000) == mav.MAV_RESULT_DENIED
