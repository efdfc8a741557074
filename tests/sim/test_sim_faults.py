"""Faults and refusals: PX4 offboard entry and loss, rejected commands that leave the state
unchanged, and the shared-port layout where each vehicle ignores other system ids.

Most tests drive the IO-free :class:`~sim.swarm.Swarm` with real MAVLink message objects through
the same node code the UDP server uses (fast and deterministic); the shared-port test runs over
loopback UDP with pymavlink."""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from mavswarm.mavlink.dialect import mavlink as mav
from sim.swarm import Swarm, SwarmConfig, specs_for
from tests.sim.sim_helpers import running_sim

GCS = (255, 190)
VEL_ONLY = 0b0000_1111_1100_0111


def stamp(msg: Any, src: tuple[int, int] = GCS) -> Any:
    """Give a message a sender, as the decoder would."""
    msg._header = mav.MAVLink_header(msg.id, 0, 0, 0, 0, src[0], src[1])
    return msg


def command(sw: Swarm, sysid: int, cmd: int, *params: float) -> int:
    """Send a COMMAND_LONG to vehicle ``sysid``; return the MAV_RESULT of its COMMAND_ACK."""
    p = [*params, *([0.0] * (7 - len(params)))]
    i = sw.index_of(sysid)
    assert i is not None
    sw.drain(i)
    sw.handle(i, stamp(mav.MAVLink_command_long_message(sysid, 1, cmd, 0, *p)))
    acks = [m for m in sw.drain(i) if m.get_type() == "COMMAND_ACK" and m.command == cmd]
    assert len(acks) == 1
    return int(acks[0].result)


def velocity(sw: Swarm, sysid: int, vn: float, ve: float, vd: float = 0.0) -> None:
    i = sw.index_of(sysid)
    assert i is not None
    sw.handle(
        i,
        stamp(
            mav.MAVLink_set_position_target_local_ned_message(
                sw.clock.time_boot_ms,
                sysid,
                1,
                mav.MAV_FRAME_LOCAL_NED,
                VEL_ONLY,
                0,
                0,
                0,
                vn,
                ve,
                vd,
                0,
                0,
                0,
                0,
                0,
            )
        ),
    )


def run_s(sw: Swarm, seconds: float, every_s: float = 0.0, action: Any = None) -> None:
    steps = round(seconds / sw.clock.dt_s)
    every = max(1, round(every_s / sw.clock.dt_s)) if every_s else 0
    for k in range(steps):
        if every and action is not None and k % every == 0:
            action()
        sw.step()


def px4_in_air(alt_m: float = 5.0) -> Swarm:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, "px4")))
    assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    amsl = sw.geo.alt0_m + alt_m
    assert command(sw, 1, mav.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), amsl) == 0
    run_s(sw, 10.0)
    v = sw.vehicles[0]
    assert v.mode.name == "AUTO.LOITER"
    assert v.alt_rel_m == pytest.approx(alt_m, abs=0.3)
    return sw


def offboard_mode_params() -> tuple[float, float, float]:
    return (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)


def test_px4_offboard_refused_without_a_fast_stream_and_state_unchanged() -> None:
    sw = px4_in_air()
    v = sw.vehicles[0]
    before = (v.mode.name, v.armed, v.est_pos.copy())
    # no setpoints at all
    result = command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *offboard_mode_params())
    assert result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    # a 1 Hz stream is too slow
    run_s(sw, 3.0, every_s=1.0, action=lambda: velocity(sw, 1, 1.0, 0.0))
    run_s(sw, 0.2)
    result = command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *offboard_mode_params())
    assert result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert (v.mode.name, v.armed) == before[:2]
    assert float(np.linalg.norm(v.est_pos - before[2])) < 0.2  # the setpoints did nothing
    # a 10 Hz stream is accepted
    run_s(sw, 1.0, every_s=0.1, action=lambda: velocity(sw, 1, 0.0, 0.0))
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *offboard_mode_params()) == 0
    assert v.mode.name == "OFFBOARD"


def test_px4_offboard_loss_falls_back_to_hold_after_com_of_loss_t() -> None:
    sw = px4_in_air()
    v = sw.vehicles[0]
    run_s(sw, 1.0, every_s=0.1, action=lambda: velocity(sw, 1, 2.0, 0.0))
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *offboard_mode_params()) == 0
    run_s(sw, 3.0, every_s=0.1, action=lambda: velocity(sw, 1, 2.0, 0.0))
    assert v.vel[0] == pytest.approx(2.0, abs=0.2)
    t_last = sw.clock.now_s
    run_s(sw, 0.8)  # COM_OF_LOSS_T = 1 s: still offboard, still flying the last setpoint
    assert v.mode.name == "OFFBOARD"
    run_s(sw, 0.4)
    assert v.mode.name == "AUTO.LOITER"
    lost = [t for t, name in v.mode_changes if name == "AUTO.LOITER" and t > t_last]
    assert lost[0] - t_last == pytest.approx(1.0, abs=0.1)
    run_s(sw, 4.0)
    p = v.est_pos.copy()
    assert float(np.linalg.norm(v.vel)) < 0.1
    run_s(sw, 3.0)
    assert float(np.linalg.norm(v.est_pos - p)) < 0.05  # holds position
    texts = [m.text for m in sw.drain(0) if m.get_type() == "STATUSTEXT"]
    assert any("offboard" in t.lower() for t in texts)


@pytest.mark.parametrize(
    ("autopilot", "refused"),
    [("ardupilot", mav.MAV_RESULT_FAILED), ("px4", mav.MAV_RESULT_TEMPORARILY_REJECTED)],
)
def test_rejected_commands_leave_the_state_unchanged(autopilot: str, refused: int) -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, autopilot)))
    v = sw.vehicles[0]
    run_s(sw, 1.0)

    def snapshot() -> tuple[Any, ...]:
        return (
            v.mode.name,
            v.armed,
            v.landed_state,
            tuple(np.round(v.est_pos, 3)),
            sw.targets.motors_on[0],
        )

    # no GPS fix in a position mode (ArduCopter arms without GPS in STABILIZE, as the real one
    # does): arming refused, announced, nothing changes
    hold = v.p.mode(v.p.hold_mode).custom_mode
    if autopilot == "ardupilot":
        assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, 1, hold) == 0  # LOITER
    sw.set_gps_fix(1, mav.GPS_FIX_TYPE_NO_FIX)
    before = snapshot()
    assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == refused
    run_s(sw, 1.0)
    assert snapshot() == before
    texts = [m.text for m in sw.drain(0) if m.get_type() == "STATUSTEXT"]
    assert any("fix" in t.lower() or "position" in t.lower() for t in texts)
    # modes that need a position are refused too
    if autopilot == "ardupilot":
        assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, 1, 4) == refused  # GUIDED
    else:
        assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, 1, 4, 4) == refused  # AUTO.MISSION
    assert snapshot() == before
    # fix back: arm, take off, then refusals in the air
    sw.set_gps_fix(1, mav.GPS_FIX_TYPE_3D_FIX)
    run_s(sw, 1.0)  # (an identical command within 0.5 s would be answered as a duplicate)
    if autopilot == "ardupilot":
        # NAV_TAKEOFF outside GUIDED is refused
        assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert command(sw, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == refused
        assert v.landed
        assert v.mode.name == "LOITER"
        assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, 1, 4) == 0
        run_s(sw, 0.6)
        assert command(sw, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == 0
    else:
        assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert command(sw, 1, mav.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == 0
    run_s(sw, 8.0)
    assert not v.landed
    # arming an armed vehicle is acknowledged (both autopilots do) and changes nothing
    before = snapshot()
    assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    # disarming in the air is refused without the force magic
    assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == refused
    # a second takeoff in the air is refused
    assert command(sw, 1, mav.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), 20.0) == refused
    # an unknown mode number is refused; an unknown command is unsupported
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, 1, 99, 0) in (
        refused,
        mav.MAV_RESULT_FAILED,
        mav.MAV_RESULT_UNSUPPORTED,
    )
    assert command(sw, 1, mav.MAV_CMD_DO_SET_SERVO, 1, 1500) == mav.MAV_RESULT_UNSUPPORTED
    run_s(sw, 1.0)
    after = snapshot()
    assert after[:3] == before[:3]
    assert np.allclose(after[3], before[3], atol=0.1)
    # forced disarm in the air: the vehicle falls, and arming in the air is refused
    assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == 0
    run_s(sw, 0.2)
    assert not v.armed
    assert not v.on_ground
    assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == refused
    run_s(sw, 3.0)
    assert v.on_ground
    assert not v.armed


def test_arducopter_auto_refused_on_the_ground_without_a_takeoff_item() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, "ardupilot")))
    v = sw.vehicles[0]
    node = sw.nodes[0]
    from mavswarm.mavlink.mission import MissionItem

    lat, lon, _ = sw.geo.to_geodetic(np.array([[10.0, 0.0, 0.0]]))
    wp = MissionItem(seq=1, x=round(lat[0] * 1e7), y=round(lon[0] * 1e7), z=5.0)
    node.mission = type(node.mission)(
        system_id=1, component_id=1, initial={0: [MissionItem(seq=0), wp]}
    )
    node.machines = (node.mission, node.commands, node.params)
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, 1, 4) == 0  # GUIDED
    assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, 1, 3) == mav.MAV_RESULT_FAILED
    assert v.mode.name == "GUIDED"
    assert v.armed


def test_auto_disarm_on_the_ground() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(2, ["ardupilot", "px4"])))
    for sysid in (1, 2):
        assert command(sw, sysid, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    run_s(sw, 9.5)
    assert all(v.armed for v in sw.vehicles)
    run_s(sw, 1.0)  # DISARM_DELAY = COM_DISARM_PRFLT = 10 s
    assert not any(v.armed for v in sw.vehicles)


def shared_port_session(port: int, local: int) -> dict[str, Any]:
    m = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
    )
    seen: set[int] = set()
    end = time.monotonic() + 10
    while len(seen) < 3 and time.monotonic() < end:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None:
            seen.add(hb.get_srcSystem())
    # arm vehicle 2 only (its COMMAND_ACK is the only one)
    m.mav.command_long_send(2, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    acks: list[tuple[int, int]] = []
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        a = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
        if a is not None:
            acks.append((a.get_srcSystem(), a.result))
    m.close()
    return {"seen": seen, "acks": acks}


@pytest.mark.timeout(30)
async def test_shared_port_vehicles_ignore_other_system_ids() -> None:
    # DISARM_DELAY 0: the armed vehicle stays armed however slowly the check comes
    async with running_sim(
        3, "ardupilot", speedup=5.0, shared=True, params={"DISARM_DELAY": 0.0}
    ) as sim:
        assert len(sim.server.sockets) == 1
        res = await asyncio.wait_for(
            asyncio.to_thread(shared_port_session, sim.gcs_port, sim.local_port(1)), 20
        )
        assert res["seen"] == {1, 2, 3}
        assert res["acks"] == [(2, 0)]
        assert [v.armed for v in sim.swarm.vehicles] == [False, True, False]


def api_port_session(api_base: int) -> set[int]:
    """Listen on vehicle 2's API port (api_base + 1): only system 2 sends there."""
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{api_base + 1}", source_system=255)
    seen: set[int] = set()
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
        if hb is not None:
            seen.add(hb.get_srcSystem())
    m.close()
    return seen


@pytest.mark.timeout(30)
async def test_default_layout_sends_each_vehicle_to_its_own_api_port() -> None:
    async with running_sim(3, "px4", speedup=5.0, api=True) as sim:
        assert len(sim.server.sockets) == 3
        assert sim.api_base is not None
        seen = await asyncio.wait_for(asyncio.to_thread(api_port_session, sim.api_base), 20)
        assert seen == {2}
        lines = sim.server.describe()
        assert f"127.0.0.1:{sim.api_base + 1}" in lines[1]
        assert f"127.0.0.1:{sim.gcs_port}" in lines[1]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_gps_cold_start_no_fix_no_home_then_armable(autopilot: str) -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, autopilot), gps_fix_delay_s=5.0))
    v = sw.vehicles[0]
    if autopilot == "ardupilot":
        assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_FAILED
    run_s(sw, 2.0)
    msgs = sw.drain(0)
    assert not any(m.get_type() == "HOME_POSITION" for m in msgs)
    gps = [m for m in msgs if m.get_type() == "GPS_RAW_INT"]
    assert gps
    assert all(m.fix_type == mav.GPS_FIX_TYPE_NO_FIX for m in gps)
    status = [m for m in msgs if m.get_type() == "SYS_STATUS"][-1]
    assert not status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_GPS
    assert (
        command(sw, 1, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION)
        == mav.MAV_RESULT_FAILED
    )
    if autopilot == "px4":  # boots in Hold, which needs a position
        assert (
            command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            == mav.MAV_RESULT_TEMPORARILY_REJECTED
        )
    run_s(sw, 3.5)
    msgs = sw.drain(0)
    assert [m for m in msgs if m.get_type() == "GPS_RAW_INT"][-1].fix_type == 3
    if autopilot == "ardupilot":
        assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, 1, 4) == 0
    assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert v.armed
    run_s(sw, 2.5)
    assert any(m.get_type() == "HOME_POSITION" for m in sw.drain(0))
