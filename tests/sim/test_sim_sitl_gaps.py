"""Gaps a real MAVSDK / pymavlink user of PX4 or ArduPilot SITL hits (issue 13): the speed of
DO_REPOSITION without a speed (item 9). The in-process checks drive the swarm through its
MAVLink node; the client flows go against the stub process over loopback, and its output must
carry no traceback."""

from __future__ import annotations

import asyncio
import math
from typing import Any

import numpy as np
import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from sim.swarm import Swarm
from tests.sim.stub_process import StubProcess, stub_process
from tests.sim.test_sim_behaviour import guided_in_air, latlon
from tests.sim.test_sim_faults import run_s, stamp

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
