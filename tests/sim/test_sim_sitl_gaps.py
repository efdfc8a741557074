"""Gaps a real MAVSDK / pymavlink user of PX4 or ArduPilot SITL hits (issue 13): the speed of
DO_REPOSITION without a speed (item 9); IMU and pressure messages on request, capped at the
physics rate, and the answer for an id the vehicle cannot produce (item 6); SET_ATTITUDE_TARGET
as PX4's offboard signal and in ArduCopter's GUIDED (item 5); ArduCopter's CIRCLE mode and its
DO_ORBIT answer (item 3). The in-process checks drive the
swarm through its MAVLink node; the client flows go against the stub process over loopback,
and its output must carry no traceback."""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from mavswarm.mavlink.dialect import mavlink as mav
from sim import telemetry as tm
from sim.gps import BaroNoiseConfig, GpsNoiseConfig
from sim.swarm import Swarm, SwarmConfig, specs_for
from tests.sim.stub_process import StubProcess, stub_process, wait_heartbeat
from tests.sim.test_sim_behaviour import guided_in_air, latlon
from tests.sim.test_sim_faults import command, run_s, stamp

T = 20.0  # wall-clock bound of each step


def _finished_cleanly(stub: StubProcess) -> None:
    stub.stop()
    assert stub.returncode == 0, stub.output
    assert "Traceback" not in stub.output
    assert stub.summary.get("faults", 0) == 0, stub.output


# -- item 9: DO_REPOSITION speed ---------------------------------------------------------------


def _reposition(sw: Swarm, north_m: float, speed: float) -> int:
    """COMMAND_INT DO_REPOSITION to ``north_m`` north of home at 5 m, param1 ``speed``."""
    lat, lon = latlon(sw, north_m, 0.0)
    sw.drain(0)
    frame, cmd = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_DO_REPOSITION
    params = (speed, 1, 0, math.nan, lat, lon, 5.0)
    sw.handle(0, stamp(mav.MAVLink_command_int_message(1, 1, frame, cmd, 0, 0, *params)))
    acks = [m for m in sw.drain(0) if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1
    return int(acks[0].result)


def _top_speed(sw: Swarm, seconds: float) -> float:
    top = 0.0
    for _ in range(round(seconds / 0.1)):
        run_s(sw, 0.1)
        top = max(top, float(np.hypot(*sw.vehicles[0].vel[:2])))
    return top


@pytest.mark.parametrize("speed", [math.nan, -1.0, 0.0])
def test_px4_reposition_without_a_speed_flies_at_mpc_xy_cruise(speed: float) -> None:
    sw = guided_in_air("px4")
    assert _reposition(sw, 150.0, speed) == mav.MAV_RESULT_ACCEPTED
    assert _top_speed(sw, 12.0) == pytest.approx(5.0, abs=0.3)  # MPC_XY_CRUISE, not 12


def test_px4_reposition_with_a_speed_flies_at_it() -> None:
    sw = guided_in_air("px4")
    assert _reposition(sw, 150.0, 3.0) == mav.MAV_RESULT_ACCEPTED
    assert _top_speed(sw, 12.0) == pytest.approx(3.0, abs=0.3)


@pytest.mark.parametrize("speed", [math.nan, 3.0])
def test_arducopter_reposition_ignores_param1_and_flies_at_wpnav_speed(speed: float) -> None:
    sw = guided_in_air("ardupilot", params={"WPNAV_SPEED": 600.0})
    assert _reposition(sw, 150.0, speed) == mav.MAV_RESULT_ACCEPTED
    assert _top_speed(sw, 12.0) == pytest.approx(6.0, abs=0.3)


mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402


async def _connect(port: int) -> tuple[Mavsdk, object]:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    m = Mavsdk(cfg)
    await m.__aenter__()
    await m.add_any_connection(f"udpin://127.0.0.1:{port}")
    return m, await m.first_autopilot(timeout_s=T)


async def _airborne(system: object, alt_m: float = 5.0) -> tuple[TelemetryAsync, ActionAsync]:
    tel, act = TelemetryAsync(system), ActionAsync(system)

    async def healthy() -> None:
        async for h in tel.subscribe_health():
            if h.is_global_position_ok and h.is_home_position_ok:
                return

    await asyncio.wait_for(healthy(), T)
    await asyncio.wait_for(act.set_takeoff_altitude(alt_m), T)
    await asyncio.wait_for(act.arm(), T)
    await asyncio.wait_for(act.takeoff(), T)

    async def up() -> None:
        async for p in tel.subscribe_position():
            if p.relative_altitude_m > alt_m - 0.5:
                return

    await asyncio.wait_for(up(), T)
    return tel, act


async def _mavsdk_goto_speed(port: int) -> float:
    m, system = await _connect(port)
    try:
        tel, act = await _airborne(system)
        home = await asyncio.wait_for(_first(tel.subscribe_home()), T)
        lat = home.latitude_deg + 120.0 / 111_320.0  # 120 m north
        await asyncio.wait_for(
            act.goto_location(lat, home.longitude_deg, home.absolute_altitude_m + 5.0, math.nan),
            T,
        )
        top, after = 0.0, 0

        async def fly() -> None:
            nonlocal top, after
            async for v in tel.subscribe_velocity_ned():
                top = max(top, math.hypot(v.north_m_s, v.east_m_s))
                after += top > 4.5  # 20 samples once near the cruise speed
                if after >= 20:
                    return

        await asyncio.wait_for(fly(), T)
        return top
    finally:
        await m.__aexit__(None, None, None)


async def _first(gen: Any) -> Any:
    async for item in gen:
        return item
    return None


def test_mavsdk_goto_location_flies_at_the_cruise_speed_on_px4() -> None:
    with stub_process("--autopilot", "px4", vehicles=1, speedup=5) as stub:
        top = asyncio.run(_mavsdk_goto_speed(stub.gcs_port))
        assert 4.5 < top < 5.5  # MPC_XY_CRUISE 5 m/s; MPC_XY_VEL_MAX would be 12
        _finished_cleanly(stub)


# -- item 6: every message the vehicle produces can be requested -------------------------------


def _request(sw: Swarm, cmd: int, *params: float) -> int:
    return command(sw, 1, cmd, *params)


@pytest.mark.parametrize(
    ("autopilot", "unknown"),
    [("px4", mav.MAV_RESULT_DENIED), ("ardupilot", mav.MAV_RESULT_FAILED)],
)
def test_imu_and_pressure_streams_on_request_capped_at_the_physics_rate(
    autopilot: str, unknown: int
) -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, autopilot)))
    set_interval = mav.MAV_CMD_SET_MESSAGE_INTERVAL
    assert _request(sw, set_interval, mav.MAVLINK_MSG_ID_HIGHRES_IMU, 5_000) == 0  # 200 Hz
    for msgid in (
        mav.MAVLINK_MSG_ID_SCALED_IMU,
        mav.MAVLINK_MSG_ID_RAW_IMU,
        mav.MAVLINK_MSG_ID_SCALED_PRESSURE,
    ):
        assert _request(sw, set_interval, msgid, 100_000) == 0  # 10 Hz
    sw.drain(0)
    run_s(sw, 2.0)
    msgs = sw.drain(0)
    by_kind: dict[str, list[Any]] = {}
    for m in msgs:
        by_kind.setdefault(m.get_type(), []).append(m)
    assert len(by_kind["HIGHRES_IMU"]) == pytest.approx(200, abs=2)  # the 100 Hz physics
    for kind in ("SCALED_IMU", "RAW_IMU", "SCALED_PRESSURE"):
        assert len(by_kind[kind]) == pytest.approx(20, abs=1)
    imu = by_kind["HIGHRES_IMU"][-1]
    assert imu.zacc == pytest.approx(-9.80665, abs=0.05)  # at rest: the specific force is -g
    assert imu.fields_updated == 0x1FFF
    assert imu.abs_pressure == pytest.approx(1013.25 * (1 - 2.25577e-5 * sw.geo.alt0_m) ** 5.25588)
    assert by_kind["RAW_IMU"][-1].zacc == -1000  # mG
    # one sample on request; an id the vehicle cannot produce, as each autopilot answers it
    assert _request(sw, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_SCALED_IMU) == 0
    assert _request(sw, mav.MAV_CMD_REQUEST_MESSAGE, 12345) == unknown
    if autopilot == "ardupilot":
        assert _request(sw, set_interval, 12345, 100_000) == unknown


def test_a_noisy_barometer_drifts_by_its_sigma_and_leaves_the_gps_draws_alone() -> None:
    """``--baro-noise-m``: the pressure altitude's error is a Gauss-Markov process of that
    sigma (tau 30 s) from a generator of its own, so the GPS error a seed gives is the same
    with and without it."""
    specs = specs_for(2, "ardupilot")
    exact = Swarm(SwarmConfig(vehicles=specs, gps=GpsNoiseConfig(sigma_m=1.5), seed=3))
    noisy = Swarm(
        SwarmConfig(
            vehicles=specs,
            gps=GpsNoiseConfig(sigma_m=1.5),
            baro=BaroNoiseConfig(sigma_m=0.3),
            seed=3,
        )
    )
    errs = []
    for _ in range(300):  # 30 s at 10 Hz of telemetry
        run_s(exact, 0.1)
        run_s(noisy, 0.1)
        np.testing.assert_array_equal(exact.gps_err_m, noisy.gps_err_m)
        alt = [tm.imu_sample(v, noisy)[4] for v in noisy.vehicles]
        true = noisy.geo.alt0_m - noisy.state.pos_ned_m[:, 2]
        errs.append(np.asarray(alt) - true)
        assert tm.imu_sample(exact.vehicles[0], exact)[4] == pytest.approx(
            exact.geo.alt0_m - float(exact.state.pos_ned_m[0, 2]), abs=1e-9
        )
    e = np.array(errs)
    assert 0.05 < float(np.std(e)) < 0.8  # of the order of its sigma over 30 s
    # correlated: a tenth of a second changes it by a small part of its size
    assert float(np.std(np.diff(e, axis=0))) < 0.1 * 0.3
    press = tm.scaled_pressure(noisy.vehicles[0], noisy)
    assert press is not None
    alt_isa = (1.0 - (press.press_abs / 1013.25) ** (1 / 5.25588)) / 2.25577e-5
    assert alt_isa == pytest.approx(float(e[-1, 0] + true[0]), abs=0.02)


def test_tilted_accelerating_vehicle_reads_its_specific_force_in_the_body_frame() -> None:
    sw = guided_in_air("px4")
    assert _reposition(sw, 150.0, math.nan) == mav.MAV_RESULT_ACCEPTED
    run_s(sw, 0.5)  # accelerating north at about MPC_ACC_HOR, pitched forward
    f, _, mag, _, _ = tm.imu_sample(sw.vehicles[0], sw)
    acc_n = float(sw.state.acc_ned_m_s2[0, 0])
    assert acc_n > 1.0
    # thrust only: along the body's -z, |f| = |a - g|, no forward component in FRD
    assert float(np.linalg.norm(f)) == pytest.approx(math.hypot(acc_n, 9.80665), rel=0.02)
    assert abs(float(f[0])) < 0.05 * float(np.linalg.norm(f))
    assert float(np.linalg.norm(mag)) == pytest.approx(
        float(np.linalg.norm(tm.EARTH_FIELD_NED_GAUSS))
    )


async def _imu_rate(tel: TelemetryAsync, n: int = 60) -> tuple[float, Any]:
    """Rate (Hz) of ``n`` IMU samples from their own timestamps (the simulation clock, so the
    speedup does not matter), and the last sample."""
    stamps: list[int] = []
    last: Any = None

    async def take() -> None:
        nonlocal last
        async for imu in tel.subscribe_imu():
            stamps.append(int(imu.timestamp_us))
            last = imu
            if len(stamps) >= n:
                return

    await asyncio.wait_for(take(), T)
    return (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-6), last


async def _mavsdk_imu(port: int) -> tuple[float, float, Any]:
    m, system = await _connect(port)
    try:
        tel = TelemetryAsync(system)
        await asyncio.wait_for(tel.set_rate_imu(50.0), T)
        await _imu_rate(tel, 5)  # the samples of the rate before
        at_50, _ = await _imu_rate(tel)
        await asyncio.wait_for(tel.set_rate_imu(200.0), T)  # above the physics rate: capped
        await _imu_rate(tel, 5)
        at_200, last = await _imu_rate(tel)
        return at_50, at_200, last
    finally:
        await m.__aexit__(None, None, None)


def test_mavsdk_imu_subscription_at_the_requested_rate_on_px4() -> None:
    with stub_process("--autopilot", "px4", vehicles=1, speedup=2) as stub:
        at_50, at_200, imu = asyncio.run(_mavsdk_imu(stub.gcs_port))
        assert 40.0 < at_50 < 60.0
        assert 80.0 < at_200 < 110.0  # 100 Hz physics
        assert imu.acceleration_frd.down_m_s2 == pytest.approx(-9.81, abs=0.1)
        _finished_cleanly(stub)


def test_pymavlink_arducopter_highres_imu_raw_sensors_and_an_unknown_id() -> None:
    with stub_process("--autopilot", "ardupilot", vehicles=1, speedup=2) as stub:
        c = stub.client()
        wait_heartbeat(c)
        c.target_system = 1

        def ack(cmd: int, *params: float) -> int:
            p = [*params, *([0.0] * (7 - len(params)))]
            c.mav.command_long_send(1, 1, cmd, 0, *p)
            msg = c.recv_match(
                type="COMMAND_ACK",
                blocking=True,
                timeout=5,
                condition=f"COMMAND_ACK.command=={cmd}",
            )
            assert msg is not None
            return int(msg.result)

        set_interval = mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        assert ack(set_interval, mavutil.mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 20_000) == 0
        assert ack(mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 12345) == mav.MAV_RESULT_FAILED
        c.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_RAW_SENSORS, 5, 1)
        stamps: list[int] = []
        seen: set[str] = set()
        end = time.monotonic() + T
        while len(stamps) < 60 or not {"RAW_IMU", "SCALED_PRESSURE"} <= seen:
            assert time.monotonic() < end, f"{len(stamps)} HIGHRES_IMU, {sorted(seen)}"
            msg = c.recv_match(
                type=["HIGHRES_IMU", "RAW_IMU", "SCALED_PRESSURE"], blocking=True, timeout=1
            )
            if msg is None:
                continue
            seen.add(msg.get_type())
            if msg.get_type() == "HIGHRES_IMU":
                stamps.append(int(msg.time_usec))
        rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-6)
        assert 40.0 < rate < 60.0
        c.close()
        _finished_cleanly(stub)


# -- item 5: attitude setpoints ----------------------------------------------------------------


def _attitude_msg(roll_deg: float, pitch_deg: float, yaw_deg: float, thrust: float) -> Any:
    r, p, y = (math.radians(a) / 2 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = (f(a) for a in (r, p, y) for f in (math.cos, math.sin))
    q = [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
    return mav.MAVLink_set_attitude_target_message(0, 1, 1, 0b0000_0111, q, 0, 0, 0, thrust)


def _fly_attitude(sw: Swarm, seconds: float, *att: float) -> None:
    run_s(sw, seconds, 0.05, lambda: sw.handle(0, stamp(_attitude_msg(*att))))


def test_px4_attitude_target_is_an_offboard_signal_and_tilts_the_vehicle() -> None:
    sw = guided_in_air("px4")
    v = sw.vehicles[0]
    offboard = v.p.mode("OFFBOARD").custom_mode
    assert v.try_mode(offboard) != 0  # no signal yet
    sw.handle(0, stamp(_attitude_msg(0, 0, 0, 0.5)))
    assert v.try_mode(offboard) == 0
    alt = v.alt_rel_m
    _fly_attitude(sw, 3.0, 0, -10, 0, 0.5)  # nose down 10 deg at hover thrust
    assert float(v.vel[0]) == pytest.approx(3 * 9.80665 * math.tan(math.radians(10)), rel=0.25)
    assert abs(float(v.vel[1])) < 0.3
    assert v.alt_rel_m == pytest.approx(alt, abs=0.3)  # hover thrust holds height
    assert float(sw.pitch_rad[0]) < -0.05  # the reported attitude follows the acceleration
    _fly_attitude(sw, 2.0, 0, 0, 0, 0.6)  # level, more thrust: climbs
    assert v.alt_rel_m > alt + 1.0
    run_s(sw, 1.5)  # the signal stops: COM_OF_LOSS_T, the offboard failsafe
    assert v.mode.name == "AUTO.LOITER"


def test_arducopter_guided_attitude_target_thrust_as_climb_rate() -> None:
    sw = guided_in_air("ardupilot")
    v = sw.vehicles[0]
    alt = v.alt_rel_m
    _fly_attitude(sw, 3.0, 10, 0, 0, 0.5)  # roll right 10 deg: east, height held
    assert float(v.vel[1]) > 2.0
    assert v.alt_rel_m == pytest.approx(alt, abs=0.3)
    _fly_attitude(sw, 4.0, 0, 0, 0, 1.0)  # full thrust: WPNAV_SPEED_UP 2.5 m/s
    assert -float(v.vel[2]) == pytest.approx(2.5, abs=0.2)
    assert v.mode.name == "GUIDED"


from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.plugins.offboard import Attitude  # noqa: E402


async def _mavsdk_offboard_attitude(port: int) -> tuple[float, float]:
    """Arm, take off, pitch -10 deg at hover thrust in offboard: (north m, height change m)."""
    m, system = await _connect(port)
    try:
        tel, _ = await _airborne(system)
        off = OffboardAsync(system)

        async def settled() -> Any:  # the takeoff has ended: no vertical speed left
            async for pv in tel.subscribe_position_velocity_ned():
                if pv.position.down_m < -4.8 and abs(pv.velocity.down_m_s) < 0.05:
                    return pv

        start = await asyncio.wait_for(settled(), T)
        await asyncio.wait_for(off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5)), T)
        await asyncio.wait_for(off.start(), T)
        await asyncio.wait_for(off.set_attitude(Attitude(0.0, -10.0, 0.0, 0.5)), T)
        last: Any = None

        async def north() -> None:
            nonlocal last
            async for pv in tel.subscribe_position_velocity_ned():
                last = pv
                if pv.position.north_m - start.position.north_m > 8.0:
                    return

        await asyncio.wait_for(north(), T)
        await asyncio.wait_for(off.stop(), T)
        return (
            last.position.north_m - start.position.north_m,
            last.position.down_m - start.position.down_m,
        )
    finally:
        await m.__aexit__(None, None, None)


def test_mavsdk_offboard_attitude_moves_north_on_px4() -> None:
    with stub_process("--autopilot", "px4", vehicles=1, speedup=5) as stub:
        north, down = asyncio.run(_mavsdk_offboard_attitude(stub.gcs_port))
        assert north > 8.0
        assert abs(down) < 1.0  # hover thrust holds height
        _finished_cleanly(stub)


def test_pymavlink_arducopter_guided_attitude_target_moves_east() -> None:
    with stub_process("--autopilot", "ardupilot", vehicles=1, speedup=5) as stub:
        c = stub.client()
        wait_heartbeat(c)
        c.target_system = 1
        c.set_mode("GUIDED")
        c.arducopter_arm()
        c.motors_armed_wait()
        c.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 5)
        end = time.monotonic() + T
        start: Any = None
        while True:
            assert time.monotonic() < end, "the attitude target did not move the vehicle east"
            pos = c.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if pos is None:
                continue
            if start is None:
                if pos.z < -4.5:
                    start = pos
                continue
            att = _attitude_msg(10.0, 0.0, 0.0, 0.5)  # roll right 10 deg, hold height
            c.mav.set_attitude_target_send(0, 1, 1, att.type_mask, att.q, 0, 0, 0, 0.5)
            if pos.y - start.y > 5.0:
                assert abs(pos.z - start.z) < 1.0
                break
        c.close()
        _finished_cleanly(stub)


# -- item 3: orbit / CIRCLE ----------------------------------------------------------------------


def test_arducopter_circle_mode_rounds_a_point_ahead_at_circle_radius_and_rate() -> None:
    sw = guided_in_air("ardupilot", params={"CIRCLE_RADIUS": 800.0, "CIRCLE_RATE": 15.0})
    v = sw.vehicles[0]
    assert command(sw, 1, mav.MAV_CMD_DO_ORBIT, 10, 2, 0, 0, 0, 0, math.nan) == (
        mav.MAV_RESULT_UNSUPPORTED  # Copter has no DO_ORBIT handler; CIRCLE is a mode
    )
    start = v.est_pos.copy()
    heading = v.yaw
    assert v.try_mode(v.p.mode("CIRCLE").custom_mode) == 0
    assert v.mode.name == "CIRCLE"
    centre = v.circle_centre
    assert centre is not None
    ahead = np.array([math.cos(heading), math.sin(heading)]) * 8.0
    assert np.allclose(centre[:2], start[:2] + ahead, atol=0.3)
    run_s(sw, 6.0)  # onto the circle
    radii, angles = [], []
    for _ in range(100):
        run_s(sw, 0.1)
        d = sw.vehicles[0].est_pos[:2] - centre[:2]
        radii.append(float(np.hypot(d[0], d[1])))
        angles.append(math.atan2(float(d[1]), float(d[0])))
    assert min(radii) > 7.5
    assert max(radii) < 8.5
    turned = float(np.sum(np.diff(np.unwrap(angles))))
    assert math.degrees(turned) == pytest.approx(15.0 * 9.9, rel=0.15)  # clockwise, 15 deg/s
    assert v.alt_rel_m == pytest.approx(5.0, abs=0.3)


def test_pymavlink_arducopter_circle_by_mode_change() -> None:
    with stub_process("--autopilot", "ardupilot", vehicles=1, speedup=8) as stub:
        c = stub.client()
        wait_heartbeat(c)
        c.target_system = 1
        c.set_mode("GUIDED")
        c.arducopter_arm()
        c.motors_armed_wait()
        c.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 5)
        end = time.monotonic() + T
        start: Any = None
        while start is None:
            assert time.monotonic() < end, "no takeoff"
            pos = c.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if pos is not None and pos.z < -4.8:
                start = pos
        c.set_mode("CIRCLE")  # CIRCLE_RADIUS 1000 cm ahead (north: the heading is 0)
        radii: list[float] = []
        angles: list[float] = []
        samples = 0  # LOCAL_POSITION_NED at 10 Hz: 80 of them (8 s) to settle, then 40
        while len(radii) < 40:
            assert time.monotonic() < end, "CIRCLE did not fly"
            pos = c.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if pos is None or c.flightmode != "CIRCLE":
                continue
            samples += 1
            if samples > 80:
                dn, de = pos.x - (start.x + 10.0), pos.y - start.y
                radii.append(math.hypot(dn, de))
                angles.append(math.atan2(de, dn))
        assert min(radii) > 9.0
        assert max(radii) < 11.0
        turned = math.degrees(float(np.sum(np.diff(np.unwrap(angles)))))
        assert 40.0 < turned < 100.0  # 20 deg/s clockwise for about 3.9 s
        c.close()
        _finished_cleanly(stub)
