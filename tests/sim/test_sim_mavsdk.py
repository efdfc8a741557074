"""MAVSDK-Python (4.x, the C-library based asyncio API) flies the stub: discovery of several
vehicles, telemetry, arming, takeoff, mission upload/download (mission and mission_raw plugins),
AUTO mission to the end, offboard velocity control, landing and disarming; once per personality
and once at 10x speedup."""

from __future__ import annotations

import asyncio
import math
from typing import Any

import numpy as np
import pytest

from tests.sim.sim_helpers import RunningSim, running_sim, wait_until
from tests.sim.stub_process import stub_process

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.mission import MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem as RawItem  # noqa: E402
from mavsdk.plugins.offboard import VelocityNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402

T = 20.0  # wall-clock bound of each step


async def first(gen, timeout_s: float = T):
    async def take():
        async for item in gen:
            return item
        return None

    return await asyncio.wait_for(take(), timeout_s)


async def systems_by_id(m: Mavsdk, n: int) -> dict[int, object]:
    loop = asyncio.get_running_loop()
    end = loop.time() + T
    while True:
        systems = await m.get_systems()
        found = {}
        for s in systems:
            if await s.has_autopilot():
                found[await s.get_system_id()] = s
        if len(found) >= n:
            return found
        if loop.time() > end:
            pytest.fail(f"MAVSDK discovered {sorted(found)} of {n} vehicles")
        await asyncio.sleep(0.05)


def offsets_to_latlon(sim: RunningSim, ne: list[tuple[float, float]]) -> list[tuple[float, float]]:
    geo = sim.swarm.geo
    lat, lon, _ = geo.to_geodetic(np.array([[n, e, 0.0] for n, e in ne]))
    return list(zip(lat.tolist(), lon.tolist(), strict=True))


async def conformance(autopilot: str, speedup: float, **kw: Any) -> None:
    async with running_sim(2, autopilot, speedup, **kw) as sim:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{sim.gcs_port}")
            systems = await systems_by_id(m, 2)
            assert set(systems) == {1, 2}
            system = systems[1]
            vehicle = sim.vehicle(1)
            tel, act = TelemetryAsync(system), ActionAsync(system)
            mission, raw, off = MissionAsync(system), MissionRawAsync(system), OffboardAsync(system)

            pos = await first(tel.subscribe_position())
            assert pos.latitude_deg == pytest.approx(sim.swarm.geo.lat0_deg, abs=1e-6)
            assert pos.relative_altitude_m == pytest.approx(0.0, abs=0.1)
            assert await first(tel.subscribe_armed()) is False
            mode = await first(tel.subscribe_flight_mode())
            assert mode == (FlightMode.STABILIZED if autopilot == "ardupilot" else FlightMode.HOLD)

            # arm and take off
            await asyncio.wait_for(act.set_takeoff_altitude(6.0), T)
            await asyncio.wait_for(act.arm(), T)
            await wait_until(lambda: vehicle.armed, T, "armed")
            await asyncio.wait_for(act.takeoff(), T)
            await wait_until(lambda: vehicle.alt_rel_m > 5.5, T, "takeoff to 6 m")
            assert await first(tel.subscribe_in_air()) is True
            assert vehicle.alt_rel_m == pytest.approx(6.0, abs=0.6)

            # mission plugin: upload, download, fly to the end
            wps = offsets_to_latlon(sim, [(15.0, 0.0), (15.0, 15.0), (0.0, 15.0)])
            items = [
                MissionItem(
                    latitude_deg=lat,
                    longitude_deg=lon,
                    relative_altitude_m=8.0,
                    speed_m_s=5.0,
                    is_fly_through=True,
                    acceptance_radius_m=1.0,
                    loiter_time_s=0.0,
                    yaw_deg=math.nan,
                )
                for lat, lon in wps
            ]
            if autopilot == "ardupilot":
                # ArduCopter keeps home in item 0 and never flies it; MAVSDK 4 does not add
                # that item itself, so a MAVSDK user prepends one (as QGC and MAVProxy do)
                home = offsets_to_latlon(sim, [(0.0, 0.0)])[0]
                items.insert(
                    0,
                    MissionItem(
                        latitude_deg=home[0],
                        longitude_deg=home[1],
                        relative_altitude_m=0.0,
                        speed_m_s=math.nan,
                        is_fly_through=True,
                        yaw_deg=math.nan,
                    ),
                )
            await asyncio.wait_for(mission.upload_mission(MissionPlan(items)), T)
            down = await asyncio.wait_for(mission.download_mission(), T)
            assert len(down.mission_items) == len(items)
            for a, b in zip(down.mission_items, items, strict=True):
                assert a.latitude_deg == pytest.approx(b.latitude_deg, abs=1e-6)
                assert a.longitude_deg == pytest.approx(b.longitude_deg, abs=1e-6)
                assert a.relative_altitude_m == pytest.approx(b.relative_altitude_m, abs=1e-3)
            await asyncio.wait_for(mission.start_mission(), T)
            await wait_until(lambda: vehicle.mission_finished, 3 * T, "mission finished")
            for _ in range(100):  # MAVSDK learns it from the last MISSION_ITEM_REACHED
                if await asyncio.wait_for(mission.is_mission_finished(), T):
                    break
                await asyncio.sleep(0.05)
            assert await asyncio.wait_for(mission.is_mission_finished(), T) is True
            last = sim.swarm.geo.to_ned(wps[-1][0], wps[-1][1], sim.swarm.geo.alt0_m)[0]
            est = vehicle.est_pos
            assert math.hypot(est[0] - last[0], est[1] - last[1]) < 2.5
            assert vehicle.alt_rel_m == pytest.approx(8.0, abs=0.8)
            reached = [
                e["value"]
                for e in sim.swarm.log.events
                if e["kind"] == "mission_reached" and e["system_id"] == 1
            ]
            stored = sim.swarm.nodes[0].mission.items()
            waypoints = [it.seq for it in stored if it.command == 16]
            if autopilot == "ardupilot":
                assert waypoints[0] == 0  # item 0 (home) is not flown
                waypoints = waypoints[1:]
            assert len(waypoints) == 3, [(it.seq, it.command, it.x, it.y, it.z) for it in stored]
            if autopilot == "ardupilot":
                assert reached == waypoints  # ArduCopter reports navigation items only
            else:
                assert reached == [it.seq for it in stored]  # PX4 reports every item

            # mission_raw: upload and download the same items raw
            raw_items = [
                RawItem(
                    seq=k,
                    frame=6,
                    command=16,
                    current=int(k == 0),
                    autocontinue=1,
                    param1=0.0,
                    param2=1.0,
                    param3=0.0,
                    param4=math.nan,
                    x=round(lat * 1e7),
                    y=round(lon * 1e7),
                    z=7.0,
                    mission_type=0,
                )
                for k, (lat, lon) in enumerate(wps[:2])
            ]
            await asyncio.wait_for(raw.upload_mission(raw_items), T)
            got = await asyncio.wait_for(raw.download_mission(), T)
            assert [(g.x, g.y, g.command) for g in got] == [(r.x, r.y, 16) for r in raw_items]
            assert len(sim.swarm.nodes[0].mission.items()) == 2

            # offboard velocity: 2 m/s east for 3 s moves the vehicle about 6 m east
            await wait_until(lambda: float(np.linalg.norm(vehicle.vel)) < 0.1, T, "settled")
            await asyncio.wait_for(off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)), T)
            await asyncio.wait_for(off.start(), T)
            await wait_until(
                lambda: vehicle.mode.name in ("GUIDED", "OFFBOARD"), T, "offboard/guided mode"
            )
            start = vehicle.est_pos.copy()
            t0 = sim.swarm.clock.now_s
            await asyncio.wait_for(off.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 0.0)), T)
            await wait_until(lambda: sim.swarm.clock.now_s - t0 >= 3.0, T, "3 s of offboard")
            await asyncio.wait_for(off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)), T)
            t1 = sim.swarm.clock.now_s
            await wait_until(lambda: sim.swarm.clock.now_s - t1 >= 3.0, T, "stop")
            moved = vehicle.est_pos - start
            commanded_s = t1 - t0  # 3 s, more when a loaded machine answers late
            assert commanded_s >= 3.0
            # 2 m/s for that long; the lag at the start and the stop roughly cancel. At 10x
            # MAVSDK paces its sender by the wall clock, so where in those simulated seconds
            # the last 2 m/s setpoint arrived is not known to the test: there it must not have
            # moved further than commanded (it moved 8.0 of 13 m in one run, 1.1 m in another
            # before GUID_TIMEOUT was raised to its maximum)
            if speedup <= 5.0:
                assert moved[1] == pytest.approx(2.0 * commanded_s, abs=1.5)
            else:
                assert moved[1] <= 2.0 * commanded_s + 1.5
            assert moved[1] > 4.5
            assert abs(moved[0]) < 1.0
            await asyncio.wait_for(off.stop(), T)

            # land and disarm
            await asyncio.wait_for(act.land(), T)
            await wait_until(lambda: not vehicle.armed, 4 * T, "landed and disarmed")
            assert vehicle.on_ground
            assert await first(tel.subscribe_armed()) is False
            # the other vehicle never moved
            assert sim.swarm.distance_m[1] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.timeout(90)
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
async def test_mavsdk_conformance(autopilot: str) -> None:
    await conformance(autopilot, speedup=5.0)


@pytest.mark.timeout(90)
async def test_mavsdk_conformance_at_10x() -> None:
    # MAVSDK streams offboard setpoints at 20 Hz of wall time, i.e. 2 Hz simulated at 10x:
    # exactly PX4's entry limit, and a 0.1 s hiccup of a loaded machine is a COM_OF_LOSS_T
    # failsafe (as it would be for PX4 SITL at 10x). ArduCopter's GUID_TIMEOUT leaves room,
    # so the 10x run uses that personality, with GUID_TIMEOUT at its maximum (5 s, 0.5 s of
    # wall time here): at the default 3 s a loaded machine that delays MAVSDK's sender by
    # 0.3 s stopped the vehicle mid-way (moved 1.1 m of the commanded 13 m).
    await conformance("ardupilot", speedup=10.0, params={"GUID_TIMEOUT": 5.0})


async def test_mavsdk_session_leaves_no_traceback_in_the_stub_output() -> None:
    """Issue 10, item 2: MAVSDK with timesync enabled sends TIMESYNC requests periodically; the
    stub used to print a traceback for each (and drop the rest of the datagram). A real session
    against the stub process: its stdout and stderr must hold no traceback, the summary no
    fault."""
    with stub_process(vehicles=1, api=True, speedup=2.0) as stub:
        assert stub.api_base is not None
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{stub.api_base}")
            system = await m.first_autopilot(timeout_s=T)
            await system.enable_timesync()  # MAVSDK 4 sends TIMESYNC requests once enabled
            tel, act = TelemetryAsync(system), ActionAsync(system)
            pos = await first(tel.subscribe_position())
            assert math.isfinite(pos.latitude_deg)
            await act.arm()
            await act.set_takeoff_altitude(3.0)
            await act.takeoff()
            loop = asyncio.get_running_loop()
            end = loop.time() + 6.0  # MAVSDK's timesync runs every few seconds
            highest = 0.0
            async for p in tel.subscribe_position():
                highest = max(highest, p.relative_altitude_m)
                if loop.time() > end:
                    break
            assert highest > 0.5
            assert stub.alive()
        stub.stop()
    assert stub.returncode == 0, stub.output
    assert "Traceback" not in stub.output
    assert "Error" not in stub.stderr
    assert stub.summary["faults"] == 0
    assert stub.summary["rx_datagrams"] > 0
