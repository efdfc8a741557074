"""Pure pieces of the onboard loop: the mission -> task reading, the vehicle clock, the setpoint
sender and its message, frames, mapped-PoI counting (no simulator)."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.missions import build_mission
from mavswarm.onboard.bus import MappedMsg
from mavswarm.onboard.fly import count_mapped
from mavswarm.onboard.loop import LocalFrame, PreflightRefused, task_from_mission
from mavswarm.onboard.setpoints import (
    VELOCITY_ONLY_MASK,
    SetpointSender,
    VehicleClock,
    velocity_sender,
)
from mavswarm.scenario import Home, parse_scenario

HOME = Home(47.397742, 8.545594, 488.0)


@pytest.mark.parametrize(("autopilot", "finish"), [("ardupilot", "rtl"), ("px4", "land")])
def test_task_from_mission_reads_waypoints_in_order(autopilot: str, finish: str) -> None:
    pts = np.array([[10.0, 0.0, 6.0], [0.0, 10.0, 7.0]])
    items = build_mission(
        pts,
        home=HOME,
        takeoff_alt_m=6.0,
        autopilot=autopilot,  # type: ignore[arg-type]
        speed_m_s=2.0,
        finish=finish,  # type: ignore[arg-type]
    )
    ap = mav.MAV_AUTOPILOT_PX4 if autopilot == "px4" else mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    task = task_from_mission(items, home_alt_amsl_m=490.0, autopilot=ap)
    assert task.finish == finish
    assert task.takeoff_alt_m == 6.0
    ned = LocalFrame(HOME).to_ned(*np.array(task.pois).T)
    # relative altitudes are above the vehicle's home (490 m), the frame's origin is 488 m
    np.testing.assert_allclose(ned, [[10.0, 0.0, -8.0], [0.0, 10.0, -9.0]], atol=0.02)


def test_task_from_mission_refuses_missions_it_cannot_fly() -> None:
    items = build_mission(np.zeros((0, 3)), home=HOME, takeoff_alt_m=5.0, autopilot="px4")
    with pytest.raises(PreflightRefused) as info:
        task_from_mission(items, home_alt_amsl_m=488.0, autopilot=mav.MAV_AUTOPILOT_PX4, sysid=7)
    assert info.value.reason == "no-mission"
    assert info.value.sysid == 7
    local = [
        item
        for item in build_mission(np.ones((1, 3)), home=HOME, takeoff_alt_m=5.0, autopilot="px4")
    ]
    local[1] = type(local[1])(
        seq=1, frame=mav.MAV_FRAME_LOCAL_NED, command=mav.MAV_CMD_NAV_WAYPOINT
    )
    with pytest.raises(PreflightRefused, match="frame"):
        task_from_mission(local, home_alt_amsl_m=488.0, autopilot=mav.MAV_AUTOPILOT_PX4)


def test_vehicle_clock_measures_the_simulator_speed() -> None:
    clock = VehicleClock(wall=lambda: 0.0)
    assert math.isnan(clock.now(0.0))
    for k in range(40):  # a vehicle at 4x real time, sampled every 0.05 s of wall time
        clock.observe(10.0 + 0.2 * k, wall_s=0.05 * k)
    assert clock.rate == pytest.approx(4.0)
    assert clock.now(wall_s=0.05 * 39 + 0.5) == pytest.approx(10.0 + 0.2 * 39 + 2.0)
    assert clock.wall_delay(1.0) == pytest.approx(0.25)
    clock.observe(0.5, wall_s=3.0)  # a reboot: time went backwards
    assert clock.rate == 1.0
    assert clock.now(3.0) == 0.5


async def test_sender_repeats_the_latest_command_and_stops_for_good() -> None:
    sent: list[tuple[float, float, float]] = []
    clock = VehicleClock()
    clock.rate = 50.0  # 20 Hz of vehicle time = 1 ms of wall time: quick
    clock.observe(1.0)
    sender = SetpointSender(lambda a, b, c: sent.append((a, b, c)), clock, rate_hz=20.0)
    await asyncio.sleep(0.01)
    assert sent == []  # nothing before the first command
    sender.set_velocity((1.0, 2.0, 0.0))
    assert sent == [(1.0, 2.0, 0.0)]  # the first one goes out at once
    sender.set_velocity((0.5, 0.0, -1.0))
    for _ in range(500):
        if len(sent) >= 4:
            break
        await asyncio.sleep(0.01)
    assert len(sent) >= 4
    assert sent[-1] == (0.5, 0.0, -1.0)
    await sender.stop()
    n = len(sent)
    sender.set_velocity((9.0, 9.0, 9.0))
    await asyncio.sleep(0.05)
    assert len(sent) == n
    with pytest.raises(ValueError, match="finite"):
        SetpointSender(lambda a, b, c: None, clock).set_velocity((math.nan, 0.0, 0.0))


def test_velocity_setpoint_message_is_local_ned_velocity_only() -> None:
    out: list[object] = []
    send = velocity_sender(out.append, target_system=3, target_component=1, boot_ms=lambda: 1234)
    send(1.0, -2.0, 0.5)
    (msg,) = out
    assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"  # type: ignore[attr-defined]
    assert msg.coordinate_frame == mav.MAV_FRAME_LOCAL_NED  # type: ignore[attr-defined]
    assert msg.type_mask == VELOCITY_ONLY_MASK  # type: ignore[attr-defined]
    # bits: ignore x y z (1|2|4), accelerations (64|128|256), yaw (1024), yaw rate (2048)
    assert VELOCITY_ONLY_MASK == 1 | 2 | 4 | 64 | 128 | 256 | 1024 | 2048
    assert (msg.vx, msg.vy, msg.vz, msg.target_system) == (1.0, -2.0, 0.5, 3)  # type: ignore[attr-defined]


def test_frame_round_trip_and_mapped_counting() -> None:
    f = LocalFrame(HOME)
    ned = np.array([[12.0, -7.0, -5.0], [0.0, 0.0, 0.0]])
    lat, lon, alt = f.to_geodetic(ned)
    np.testing.assert_allclose(f.to_ned(lat, lon, alt), ned, atol=1e-6)
    s = parse_scenario(
        {
            "dims": 2,
            "area": {"min": [0, 0], "max": [20, 20]},
            "vehicles": [{"spawn": [0, 0]}],
            "pois": [{"position": [5, 5]}, {"position": [15, 15]}],
        }
    )
    la, lo, al = f.to_geodetic(np.array([5.4, 5.3, -5.0]))
    near = MappedMsg(1, 0.0, float(la), float(lo), float(al))
    assert count_mapped(s, [near], gamma_m=1.0) == 1
    assert count_mapped(s, [near], gamma_m=0.2) == 0
    assert count_mapped(s, [], gamma_m=1.0) == 0
