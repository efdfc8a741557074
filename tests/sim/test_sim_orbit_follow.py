"""PX4 Orbit (MAV_CMD_DO_ORBIT, ORBIT_EXECUTION_STATUS) and the follow modes (PX4
AUTO.FOLLOW_TARGET fed by FOLLOW_TARGET, ArduCopter FOLLOW of another vehicle of the swarm):
MAVSDK-Python's ``action.do_orbit`` and ``follow_me`` against the running stub, the refusals and
the containment of odd parameters on the in-process swarm (the node code the UDP server uses)."""

from __future__ import annotations

import asyncio
import math
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from mavswarm.mavlink.dialect import mavlink as mav
from sim.swarm import Swarm, SwarmConfig, specs_for
from tests.sim.sim_helpers import RunningSim, running_sim, wait_until
from tests.sim.test_sim_faults import command, stamp

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.follow_me import FollowMeAsync  # noqa: E402
from mavsdk.plugins.action import OrbitYawBehavior  # noqa: E402
from mavsdk.plugins.follow_me import (  # noqa: E402
    Config,
    FollowMeError,
    FollowMeResult,
    TargetLocation,
)

T = 20.0  # wall-clock bound of each step
ACCEPTED = mav.MAV_RESULT_ACCEPTED


def latlon(sw: Swarm, north_m: float, east_m: float) -> tuple[float, float]:
    lat, lon, _ = sw.geo.to_geodetic(np.array([[north_m, east_m, 0.0]]))
    return float(lat[0]), float(lon[0])


def truth(sw: Swarm, sysid: int) -> np.ndarray:
    i = sw.index_of(sysid)
    assert i is not None
    return np.asarray(sw.state.pos_ned_m[i])


async def mavsdk_system(sim: RunningSim, m: Mavsdk) -> Any:
    """MAVSDK on the vehicle's API port (the ground-station port is left to pymavlink)."""
    assert sim.api_base is not None
    await m.add_any_connection(f"udpin://127.0.0.1:{sim.api_base}")
    return await m.first_autopilot(timeout_s=T)


async def take_off(sim: RunningSim, act: ActionAsync, alt_m: float) -> None:
    v = sim.vehicle(1)
    await asyncio.wait_for(act.set_takeoff_altitude(alt_m), T)
    await asyncio.wait_for(act.arm(), T)
    await asyncio.wait_for(act.takeoff(), T)
    await wait_until(lambda: v.alt_rel_m > alt_m - 0.5, T, f"takeoff to {alt_m} m")


def airborne(autopilots: list[str], alt_m: float = 10.0, **kw: Any) -> Swarm:
    sw = Swarm(SwarmConfig(vehicles=specs_for(len(autopilots), autopilots, spacing_m=5.0), **kw))
    for v in sw.vehicles:
        if v.is_ardupilot:
            assert v.try_mode(v.p.mode("GUIDED").custom_mode) == ACCEPTED
        assert v.arm() == ACCEPTED
        assert v.takeoff(alt_m) == ACCEPTED
    sw.run_steps(1200)
    assert all(v.alt_rel_m > alt_m - 0.5 for v in sw.vehicles)
    return sw


# -- PX4 Orbit ------------------------------------------------------------------------------


async def test_mavsdk_do_orbit_on_px4_rounds_the_centre_and_reports_it() -> None:
    async with running_sim(1, "px4", 10.0, api=True) as sim:
        sw = sim.swarm
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sim.gcs_port}")
        statuses: list[Any] = []

        def listen() -> None:
            while (
                msg := gcs.recv_match(type="ORBIT_EXECUTION_STATUS", blocking=False)
            ) is not None:
                statuses.append(msg)

        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        try:
            async with Mavsdk(cfg) as m:
                act = ActionAsync(await mavsdk_system(sim, m))
                await take_off(sim, act, 10.0)
                lat, lon = latlon(sw, 25.0, 5.0)
                amsl = sw.geo.alt0_m - float(sim.vehicle(1).home_ned[2]) + 12.0
                await asyncio.wait_for(
                    act.do_orbit(
                        -15.0, 3.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat, lon, amsl
                    ),
                    T,
                )
                v = sim.vehicle(1)
                assert v.mode.name == "ORBIT"
                await wait_until(lambda: not v.orbit_approach, T, "on the circle")
                t_on = sw.clock.now_s
                radii: list[float] = []
                bearings: list[float] = []

                def sample() -> bool:
                    listen()
                    p = truth(sw, 1)
                    radii.append(math.hypot(p[0] - 25.0, p[1] - 5.0))
                    bearings.append(math.atan2(p[1] - 5.0, p[0] - 25.0))
                    return sw.clock.now_s > t_on + 10.0 and bool(statuses)

                await wait_until(sample, T, "10 s on the circle and ORBIT_EXECUTION_STATUS")
        finally:
            gcs.close()
        st = statuses[-1]
        assert st.get_srcSystem() == 1
        assert st.radius == pytest.approx(-15.0)  # counter-clockwise: negative
        assert st.x / 1e7 == pytest.approx(lat, abs=1e-6)
        assert st.y / 1e7 == pytest.approx(lon, abs=1e-6)
        assert st.z == pytest.approx(amsl, abs=0.01)
        assert st.frame == mav.MAV_FRAME_GLOBAL
        r = np.array(radii[len(radii) // 4 :])  # measured on the truth, GPS error included
        assert abs(float(r.mean()) - 15.0) < 0.3
        assert float(np.ptp(r)) < 0.5
        assert truth(sw, 1)[2] == pytest.approx(float(v.home_ned[2]) - 12.0, abs=0.3)
        # counter-clockwise seen from above: the bearing from the centre decreases
        swept = np.unwrap(np.array(bearings))
        assert float(swept[-1] - swept[0]) < -1.0  # 3 m/s on 15 m for 10 s: about -2 rad


def command_int(sw: Swarm, sysid: int, cmd: int, frame: int, *p: float, x: int, y: int) -> int:
    """Send a COMMAND_INT (param1..4, x, y, z) to ``sysid``; the MAV_RESULT of its ACK."""
    i = sw.index_of(sysid)
    assert i is not None
    sw.drain(i)
    params = [*p, *([0.0] * (5 - len(p)))]
    msg = mav.MAVLink_command_int_message(sysid, 1, frame, cmd, 0, 0, *params[:4], x, y, params[4])
    sw.handle(i, stamp(msg))
    acks = [m for m in sw.drain(i) if m.get_type() == "COMMAND_ACK" and m.command == cmd]
    assert len(acks) == 1
    return int(acks[0].result)


def texts(sw: Swarm, sysid: int) -> list[str]:
    return [t for _, t in sw.vehicles[sw.index_of(sysid) or 0].events]


def test_do_orbit_unsupported_on_arducopter_and_refused_where_px4_refuses_it() -> None:
    nan = math.nan
    orbit = (mav.MAV_CMD_DO_ORBIT, 10.0, 2.0, 0.0, 0.0, nan, nan, nan)
    sw = airborne(["ardupilot"])
    assert command(sw, 1, *orbit) == mav.MAV_RESULT_UNSUPPORTED  # no handler in Copter 4.5
    assert sw.vehicles[0].mode.name == "GUIDED"
    # PX4 airborne without a position: the switch to Orbit is refused
    sw = airborne(["px4"])
    v = sw.vehicles[0]
    sw.inject(1, "gps_off")
    assert command(sw, 1, *orbit) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Orbit command rejected" in texts(sw, 1)
    assert v.mode.name == "AUTO.LOITER"
    # PX4 disarmed on the ground: mode changes are always allowed disarmed (UserModeIntention),
    # so Orbit is entered; Orbit prevents arming (mode_req_prevent_arming), and a landed
    # vehicle does not take off in it
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, "px4")))
    v = sw.vehicles[0]
    assert command(sw, 1, *orbit) == ACCEPTED
    assert v.mode.name == "ORBIT"
    assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == (
        mav.MAV_RESULT_TEMPORARILY_REJECTED
    )
    assert not v.armed
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, 1, 4, 3) == ACCEPTED  # back to Hold
    assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert command(sw, 1, *orbit) == ACCEPTED  # armed on the ground: it stays there
    sw.run_steps(300)
    assert v.on_ground
    assert np.hypot(*truth(sw, 1)[:2]) < 0.1


def test_orbit_parameters_are_sanitized_and_odd_ones_contained() -> None:
    sw = airborne(["px4"])
    v = sw.vehicles[0]
    nan, inf = math.nan, math.inf
    orbit = mav.MAV_CMD_DO_ORBIT
    # FlightTaskOrbit::_sanitizeParams: radius 1..1000 m, speed <= 10 m/s and sqrt(2 r)
    assert command(sw, 1, orbit, 1e9, 1e9, 7.0, 0, nan, nan, nan) == ACCEPTED
    assert (v.circle_radius_m, v.circle_speed_m_s) == (1000.0, 10.0)
    assert command(sw, 1, orbit, 0.01, 5.0, nan, 0, nan, nan, nan) == ACCEPTED
    assert v.circle_radius_m == 1.0
    assert v.circle_speed_m_s == pytest.approx(math.sqrt(2.0))
    # the radius's sign is the direction; PX4 multiplies a negative speed by it as well
    assert command(sw, 1, orbit, -20.0, -3.0, nan, 0, nan, nan, nan) == ACCEPTED
    assert (v.circle_radius_m, v.circle_speed_m_s) == (20.0, 3.0)
    # non-finite values keep what the orbit had; a yaw behaviour out of any range is ignored
    assert command(sw, 1, orbit, inf, nan, 1e30, 0, nan, nan, -inf) == ACCEPTED
    assert (v.circle_radius_m, v.circle_speed_m_s) == (20.0, 3.0)
    assert v.circle_centre is not None
    centre = v.circle_centre.copy()
    # a centre off the globe or 50 km away, an absurd altitude, a NaN sent as an int: DENIED
    denied = mav.MAV_RESULT_DENIED
    assert command(sw, 1, orbit, 10.0, 2.0, 0, 0, 91.0, 8.5, nan) == denied
    assert command(sw, 1, orbit, 10.0, 2.0, 0, 0, 48.0, 8.5, nan) == denied
    assert command(sw, 1, orbit, 10.0, 2.0, 0, 0, nan, nan, 1e6) == denied
    nan_int = 0x7FF80000
    frame = mav.MAV_FRAME_GLOBAL
    assert command_int(sw, 1, orbit, frame, 10, 2, 0, 0, 0, x=nan_int, y=nan_int) == denied
    assert np.array_equal(np.asarray(v.circle_centre), centre)
    # x/y INT32_MAX: no centre; z is AMSL whatever the frame (as PX4's MavlinkReceiver)
    top = 2**31 - 1
    amsl = sw.geo.alt0_m - float(v.home_ned[2]) + 15.0
    rel = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert command_int(sw, 1, orbit, rel, 12, 2, 0, 0, amsl, x=top, y=top) == ACCEPTED
    moved = np.asarray(v.circle_centre)
    assert np.allclose(moved[:2], centre[:2])
    assert moved[2] == pytest.approx(float(v.home_ned[2]) - 15.0)
    sw.run_steps(2000)
    assert v.mode.name == "ORBIT"
    assert not sw.fault_counts
    p = truth(sw, 1)
    assert np.isfinite(p).all()
    assert abs(np.hypot(*(p[:2] - centre[:2])) - 12.0) < 2.0


# -- follow-me ----------------------------------------------------------------------------


async def test_mavsdk_follow_me_on_px4_trails_a_moving_target() -> None:
    async with running_sim(1, "px4", 10.0, api=True) as sim:
        sw = sim.swarm
        v = sim.vehicle(1)
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            system = await mavsdk_system(sim, m)
            act, follow = ActionAsync(system), FollowMeAsync(system)
            config = Config(
                follow_height_m=12.0,
                follow_distance_m=6.0,
                responsiveness=0.1,
                altitude_mode=Config.FollowAltitudeMode.CONSTANT,
                max_tangential_vel_m_s=5.0,
                follow_angle_deg=180.0,
            )
            await asyncio.wait_for(follow.set_config(config), T)  # raises on SET_CONFIG_FAILED
            assert (v.param("FLW_TGT_HT"), v.param("FLW_TGT_DST")) == (12.0, 6.0)
            await take_off(sim, act, 10.0)
            t0 = sw.clock.now_s

            def target() -> tuple[float, float]:  # 3 m/s east from 15 m north of home
                return 15.0, 3.0 * (sw.clock.now_s - t0)

            refused: set[FollowMeResult] = set()

            async def send() -> None:
                lat, lon = latlon(sw, *target())
                try:
                    await follow.set_target_location(
                        TargetLocation(lat, lon, sw.geo.alt0_m, 0.0, 3.0, 0.0)
                    )
                except FollowMeError as exc:  # kept, sent once MAVSDK sees the mode
                    refused.add(exc.result)

            await send()
            await asyncio.wait_for(follow.start(), T)
            assert v.mode.name == "AUTO.FOLLOW_TARGET"
            t_start = sw.clock.now_s
            gaps: list[tuple[float, float, float]] = []
            while sw.clock.now_s < t_start + 20.0:
                await send()  # MAVSDK sends each new location at once (and then every second)
                await asyncio.sleep(0.1)
                if sw.clock.now_s > t_start + 10.0:
                    n, e = target()
                    p = truth(sw, 1)
                    gaps.append((p[0] - n, p[1] - e, float(v.home_ned[2] - p[2])))
            await asyncio.wait_for(follow.stop(), T)
            assert v.mode.name == "AUTO.LOITER"
            assert refused <= {FollowMeResult.NOT_ACTIVE}
    g = np.array(gaps)
    assert len(g) > 5
    # behind the target's course (east): 6 m to the west, level with it, 12 m above home (the
    # target's position reaches the stub a few wall milliseconds late: tenths of a metre at 10x)
    assert np.all(np.abs(g[:, 0]) < 0.5)
    assert np.all(np.abs(g[:, 1] + 6.0) < 0.7)
    assert np.all(np.abs(g[:, 2] - 12.0) < 0.3)


def test_arducopter_follows_another_vehicle_of_the_swarm() -> None:
    sw = airborne(["px4", "ardupilot"])  # the lead is system 1, the follower system 2
    lead, f = sw.vehicles
    follow = f.p.mode("FOLLOW").custom_mode
    assert f.try_mode(follow) == mav.MAV_RESULT_FAILED  # ModeFollow::init: FOLL_ENABLE is 0
    assert "Set FOLL_ENABLE = 1" in texts(sw, 2)
    for name, value in (("FOLL_ENABLE", 1), ("FOLL_OFS_X", -6), ("FOLL_OFS_Y", 2)):
        assert f.set_param(name, value)
    assert f.set_param("FOLL_OFS_Z", -3)  # 3 m above the lead
    assert f.try_mode(follow) == ACCEPTED
    lat, lon = latlon(sw, 40.0, 10.0)
    assert lead.reposition(lat, lon, math.nan, 4.0, math.nan) == ACCEPTED
    sw.run_steps(5000)  # 50 s: the lead flies there, the follower settles (FOLL_POS_P 0.1)
    assert f.follow_sysid == 1  # FOLL_SYSID 0: the first system heard
    offset = truth(sw, 2) - truth(sw, 1)
    assert np.allclose(offset, [-6.0, 2.0, -3.0], atol=0.5)
    # the lead's link is lost: its positions stop, the follower stops within the 3 s timeout
    sw.inject(1, "link_loss", 30.0)
    lat, lon = latlon(sw, 80.0, 10.0)
    assert lead.reposition(lat, lon, math.nan, 4.0, math.nan) == ACCEPTED
    sw.run_steps(1500)
    still = truth(sw, 2).copy()
    sw.run_steps(500)
    assert np.linalg.norm(truth(sw, 2) - still) < 0.5
    assert truth(sw, 1)[0] > still[0] + 20.0


def test_follow_targets_from_a_ground_station_and_odd_values_contained() -> None:
    """FOLLOW_TARGET reaches both modes through the node; positions out of the globe, NaN
    velocities and heights at the range limits neither move the target nor break a vehicle."""
    sw = airborne(["px4", "ardupilot"])
    px, ap = sw.vehicles
    assert ap.set_param("FOLL_ENABLE", 1)
    assert ap.set_param("FOLL_SYSID", 200)
    assert px.set_param("FLW_TGT_HT", 3.4e38)  # published min only: any larger height
    for v, mode in ((px, "AUTO.FOLLOW_TARGET"), (ap, "FOLLOW")):
        assert v.try_mode(v.p.mode(mode).custom_mode) == ACCEPTED

    def follow_target(
        i: int, src: int, lat_e7: int, lon_e7: int, alt: float, vel: list[float], caps: int = 3
    ) -> None:
        msg = mav.MAVLink_follow_target_message(
            0, caps, lat_e7, lon_e7, alt, vel, [0.0] * 3, [1.0, 0, 0, 0], [0.0] * 3, [0.0] * 3, 0
        )
        sw.handle(i, stamp(msg, (src, 1)))

    lat, lon = latlon(sw, 20.0, -10.0)
    good = (round(lat * 1e7), round(lon * 1e7))
    for src, vel in ((200, [0.0, 0.0, 0.0]), (200, [math.nan, math.inf, -math.inf])):
        for i in (0, 1):
            follow_target(i, src, *good, sw.geo.alt0_m + 10.0, vel)
    fixes = [v.follow_fix for v in (px, ap)]
    assert all(
        fx is not None and np.allclose(fx.pos_ned_m[:2], [20.0, -10.0], atol=0.05) for fx in fixes
    )
    assert all(np.array_equal(fx.vel_ned_m_s, np.zeros(3)) for fx in fixes if fx is not None)
    for lat_e7, lon_e7 in ((0, 0), (2**31 - 1, 2**31 - 1), (-(2**31), 900_000_000)):
        for i in (0, 1):
            follow_target(i, 200, lat_e7, lon_e7, 1e30, [1e30] * 3)
    elsewhere = sw.geo.alt0_m + 30.0
    follow_target(1, 201, *good, elsewhere, [1.0] * 3)  # not FOLL_SYSID: ignored
    follow_target(1, 200, *good, elsewhere, [1.0] * 3, caps=0)  # ArduCopter: no position bit
    assert [v.follow_fix for v in (px, ap)] == fixes
    follow_target(0, 200, *good, elsewhere, [0.5, 0.0, 0.0], caps=0)  # PX4 reads it anyway
    assert px.follow_fix is not None
    assert px.follow_fix.pos_ned_m[2] == pytest.approx(float(px.home_ned[2]) - 30.0)
    assert np.array_equal(px.follow_fix.vel_ned_m_s, [0.5, 0.0, 0.0])
    sw.run_steps(1500)
    assert not sw.fault_counts
    assert not sw.failed_vehicles
    assert np.isfinite(sw.state.pos_ned_m).all()
    # PX4 heads for its set point above the target; the height is capped at 10 km
    assert px.goal.pos is not None
    assert px.goal.pos[2] >= px.home_ned[2] - 10_000.0
