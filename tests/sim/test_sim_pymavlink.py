"""pymavlink ``mavutil`` flies the stub the way a typical script does: heartbeat, GUIDED
velocity control on the ArduCopter personality (and the GUID_TIMEOUT fault: a velocity stream
that stops leaves the vehicle holding), and a mission uploaded from a ``QGC WPL 110`` file with
``mavwp`` (the float MISSION_ITEM replies most scripts send)."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil, mavwp

from tests.sim.sim_helpers import RunningSim, running_sim, wait_until

VEL_ONLY = 0b0000_1111_1100_0111  # ignore position, acceleration, yaw, yaw rate


def connect(sim: RunningSim) -> mavutil.mavfile:
    m = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{sim.gcs_port}",
        source_system=255,
        source_component=190,
        dialect="ardupilotmega",
    )
    hb = m.wait_heartbeat(timeout=10)
    assert hb is not None, "no HEARTBEAT"
    return m


def ack(m: mavutil.mavfile, command: int, timeout_s: float = 5.0) -> int:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        msg = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if msg is not None and msg.command == command:
            return int(msg.result)
    raise AssertionError(f"no COMMAND_ACK for {command}")


def guided_flight(sim: RunningSim) -> dict[str, Any]:
    """Blocking pymavlink session (run in a thread): GUIDED, arm, take off, velocity control."""
    m = connect(sim)
    out: dict[str, Any] = {}
    hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
    out["heartbeat"] = (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode)
    out["target"] = (m.target_system, m.target_component)
    m.set_mode("GUIDED")
    out["mode_ack"] = ack(m, mavutil.mavlink.MAV_CMD_DO_SET_MODE)
    m.arducopter_arm()
    out["arm_ack"] = ack(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    m.mav.command_long_send(
        m.target_system,
        m.target_component,
        mavutil.mavlink.MAV_CMD_NAV_TAKEOFF,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        5.0,
    )
    out["takeoff_ack"] = ack(m, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF)
    v = sim.vehicle(1)
    end = time.monotonic() + 15
    while v.alt_rel_m < 4.7 and time.monotonic() < end:
        time.sleep(0.05)
    out["alt_after_takeoff"] = v.alt_rel_m
    # 1.5 m/s north for 4 s of simulated time, streamed at about 4 Hz (sim time)
    clock = sim.swarm.clock
    start = v.est_pos.copy()
    t0 = clock.now_s
    while clock.now_s - t0 < 4.0:
        m.mav.set_position_target_local_ned_send(
            clock.time_boot_ms,
            m.target_system,
            m.target_component,
            mavutil.mavlink.MAV_FRAME_LOCAL_NED,
            VEL_ONLY,
            0,
            0,
            0,
            1.5,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        time.sleep(0.25 / clock.speedup)
    out["stream_stopped_s"] = clock.now_s
    out["moved_while_streaming"] = (v.est_pos - start).tolist()
    m.close()
    return out


@pytest.mark.timeout(60)
async def test_pymavlink_guided_velocity_and_guid_timeout() -> None:
    async with running_sim(1, "ardupilot", speedup=5.0) as sim:
        res = await asyncio.wait_for(asyncio.to_thread(guided_flight, sim), 40)
        mav = mavutil.mavlink
        typ, autopilot, base_mode, custom_mode = res["heartbeat"]
        assert (typ, autopilot) == (mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert custom_mode == 0  # STABILIZE at boot
        assert res["target"][0] == 1
        assert res["mode_ack"] == res["arm_ack"] == res["takeoff_ack"] == mav.MAV_RESULT_ACCEPTED
        assert res["alt_after_takeoff"] == pytest.approx(5.0, abs=0.4)
        moved = res["moved_while_streaming"]
        assert moved[0] > 3.0  # ~1.5 m/s for 4 s, minus the lag
        # GUID_TIMEOUT (3 s): the last command keeps the vehicle moving, then it stops and holds
        # (judged from the 10 Hz log of the true trajectory, so that a slow poll on a loaded
        # machine cannot blur the timing)
        v = sim.vehicle(1)
        stopped = float(res["stream_stopped_s"])
        clock = sim.swarm.clock
        await wait_until(lambda: clock.now_s > stopped + 9.5, 20, "GUID_TIMEOUT + 6 s")
        t = np.array(sim.swarm.log.t)
        north = np.array([p[0, 0] for p in sim.swarm.log.truth])

        def speed(t_from: float, t_to: float) -> float:
            a, b = np.minimum(np.searchsorted(t, [stopped + t_from, stopped + t_to]), len(t) - 1)
            return float((north[b] - north[a]) / (t[b] - t[a]))

        assert speed(0.5, 2.0) > 1.2  # still flying the last command (1.5 m/s)
        assert speed(5.0, 9.0) == pytest.approx(0.0, abs=0.05)  # stopped and holding
        assert float(np.linalg.norm(v.vel)) < 0.1
        assert v.mode.name == "GUIDED"
        assert v.armed


WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t{hlat:.7f}\t{hlon:.7f}\t488.000000\t1
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t6.000000\t1
2\t0\t3\t16\t0\t0\t0\t0\t{lat1:.7f}\t{lon1:.7f}\t6.000000\t1
3\t0\t3\t16\t2\t0\t0\t0\t{lat2:.7f}\t{lon2:.7f}\t7.000000\t1
4\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0.000000\t1
"""


def write_wpl(sim: RunningSim, path: Path) -> Path:
    geo = sim.swarm.geo
    lat, lon, _ = geo.to_geodetic(np.array([[0.0, 0.0, 0], [10.0, 0.0, 0], [10.0, 10.0, 0]]))
    path.write_text(
        WPL.format(hlat=lat[0], hlon=lon[0], lat1=lat[1], lon1=lon[1], lat2=lat[2], lon2=lon[2])
    )
    return path


def upload_with_mavwp(sim: RunningSim, wpl: Path) -> int:
    """The classic pymavlink upload: MISSION_COUNT, answer each request with wp(seq)."""
    m = connect(sim)
    loader = mavwp.MAVWPLoader(target_system=m.target_system, target_component=m.target_component)
    n = loader.load(str(wpl))
    m.waypoint_count_send(n)
    end = time.monotonic() + 15
    result = -1
    while time.monotonic() < end:
        msg = m.recv_match(
            type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
            blocking=True,
            timeout=0.5,
        )
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            result = int(msg.type)
            break
        m.mav.send(loader.wp(msg.seq))  # a float MISSION_ITEM, as most scripts send
    m.close()
    return result


@pytest.mark.timeout(60)
async def test_pymavlink_mavwp_upload_and_auto_flight(tmp_path: Path) -> None:
    async with running_sim(1, "ardupilot", speedup=10.0) as sim:
        wpl = write_wpl(sim, tmp_path / "mission.waypoints")
        result = await asyncio.wait_for(asyncio.to_thread(upload_with_mavwp, sim, wpl), 30)
        assert result == 0  # MAV_MISSION_ACCEPTED
        items = sim.swarm.nodes[0].mission.items()
        assert [it.command for it in items] == [16, 22, 16, 16, 21]
        geo = sim.swarm.geo
        wp1 = geo.to_ned(items[2].x / 1e7, items[2].y / 1e7, geo.alt0_m)[0]
        # float32 latitude/longitude of MISSION_ITEM: about 0.4 m resolution here
        assert wp1[0] == pytest.approx(10.0, abs=0.5)
        assert wp1[1] == pytest.approx(0, abs=0.5)
        assert items[3].param1 == 2.0
        assert items[3].z == pytest.approx(7.0)
        # fly it: AUTO, arm (the mission starts with a takeoff), land at the end, disarm
        v = sim.vehicle(1)
        assert v.try_mode(3) == 0
        assert v.arm() == 0
        await wait_until(lambda: not v.armed, 30, "mission flown to the landing")
        assert v.mission_finished
        reached = [e["value"] for e in sim.swarm.log.events if e["kind"] == "mission_reached"]
        assert reached == [1, 2, 3, 4]
        est = v.est_pos
        assert est[0] == pytest.approx(10.0, abs=2.5)
        assert est[1] == pytest.approx(10.0, abs=2.5)
        assert v.on_ground
