"""Gaps a real MAVSDK / pymavlink user of PX4 or ArduPilot SITL hits (issue 13): the speed of
DO_REPOSITION without a speed (item 9); IMU and pressure messages on request, capped at the
physics rate, and the answer for an id the vehicle cannot produce (item 6). The in-process checks drive the swarm through its
MAVLink node; the client flows go against the stub process over loopback, and its output must
carry no traceback."""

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
