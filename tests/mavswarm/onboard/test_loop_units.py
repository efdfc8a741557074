"""Pure pieces of the onboard loop: the mission -> task reading, the vehicle clock, the setpoint
sender and its message, frames, mapped-PoI counting, the arrival rule (no simulator)."""

from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.missions import build_mission
from mavswarm.onboard import axis_filter as af
from mavswarm.onboard.bus import LocalBus, LocalHub, MappedMsg
from mavswarm.onboard.fly import count_mapped
from mavswarm.onboard.loop import LocalFrame, PreflightRefused, VehicleLoop, task_from_mission
from mavswarm.onboard.loop_types import LoopConfig, LoopEvent, LoopState
from mavswarm.onboard.messages import PoseMsg, StateMsg
from mavswarm.onboard.planner import PlannerWorld
from mavswarm.onboard.setpoints import (
    VELOCITY_ONLY_MASK,
    SetpointSender,
    VehicleClock,
    velocity_sender,
)
from mavswarm.onboard.task import arrival_radius_m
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
    # one point as floats (the position messages' path) gives the same as the arrays
    one = f.to_ned(float(lat[0]), float(lon[0]), float(alt[0]))
    assert one.shape == (3,)
    np.testing.assert_allclose(one, ned[0], atol=1e-6)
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


def test_arrival_radius_leaves_room_for_the_estimate_error() -> None:
    # a small sigma: gamma less k times the 3D radius
    assert arrival_radius_m(1.0, 0.3, 0.4, sigma_k=1.0, max_frac=0.5) == pytest.approx(0.5)
    assert arrival_radius_m(1.0, 0.06, 0.08, sigma_k=1.0, max_frac=0.5) == pytest.approx(0.9)
    assert arrival_radius_m(2.0, 0.06, 0.08, sigma_k=2.0, max_frac=0.5) == pytest.approx(1.8)
    # a poor estimate asks for a closer approach, never an impossible one
    assert arrival_radius_m(1.0, 1.5, 2.0, sigma_k=1.0, max_frac=0.5) == pytest.approx(0.5)
    assert arrival_radius_m(1.0, math.inf, 0.1, sigma_k=1.0, max_frac=0.3) == pytest.approx(0.7)
    assert arrival_radius_m(1.0, math.nan, 0.1, sigma_k=1.0, max_frac=0.3) == pytest.approx(0.7)
    # k = 0: the plain gamma rule
    assert arrival_radius_m(1.0, 0.5, 0.5, sigma_k=0.0, max_frac=0.5) == 1.0
    with pytest.raises(ValueError, match="max_frac"):
        arrival_radius_m(1.0, 0.1, 0.1, sigma_k=1.0, max_frac=1.0)
    with pytest.raises(ValueError, match="sigma_k"):
        arrival_radius_m(1.0, 0.1, 0.1, sigma_k=-1.0, max_frac=0.5)
    with pytest.raises(ValueError, match="arrival_margin_max_frac"):
        LoopConfig(arrival_margin_max_frac=1.5)
    with pytest.raises(ValueError, match="arrival_sigma_k"):
        LoopConfig(arrival_sigma_k=-0.5)


def _arrival_loop(pois: list[tuple[float, float, float]]) -> tuple[VehicleLoop, list[LoopEvent]]:
    """A loop with a fake vehicle (no link) and a task of ``pois`` (NED), on the raw fix so
    that the test sets the sigma it arrives with."""
    vehicle = SimpleNamespace(
        sysid=1,
        compid=1,
        autopilot=mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        conn=SimpleNamespace(node=SimpleNamespace(send=lambda *a, **k: None)),
    )
    events: list[LoopEvent] = []
    loop = VehicleLoop(
        vehicle,  # type: ignore[arg-type]
        LocalBus(LocalHub(), "test", 1, lost_after_s=3.0),
        cfg=LoopConfig(use_filter=False),
        frame=LocalFrame(HOME),
        on_event=events.append,
    )
    loop._task = [np.array(p, dtype=float) for p in pois]
    loop._task_geo = [(float(k), 0.0, 0.0) for k in range(len(pois))]  # labels only
    return loop, events


def _set_sigma(loop: VehicleLoop, h_m: float, v_m: float) -> None:
    loop._sigma = loop._raw_sigma = h_m
    loop._v_acc_m = v_m


def test_check_arrival_maps_only_within_the_sigma_margin() -> None:
    loop, _ = _arrival_loop([(0.0, 0.0, -10.0), (8.0, 0.0, -10.0)])
    _set_sigma(loop, 0.18, 0.24)  # a 3D radius of 0.3 m: map within 0.7 m
    assert loop._check_arrival(np.array([0.8, 0.0, -10.0]), 1.0) == []
    assert len(loop._task) == 2
    assert loop._check_arrival(np.array([0.65, 0.0, -10.0]), 2.0) == [(0.0, 0.0, 0.0)]
    assert [tuple(p) for p in loop._task] == [(8.0, 0.0, -10.0)]
    assert loop.result.mapped == [(2.0, (0.0, 0.0, -10.0))]


def test_check_arrival_defers_a_poi_the_estimate_cannot_judge_once() -> None:
    loop, events = _arrival_loop([(0.0, 0.0, -10.0), (8.0, 0.0, -10.0)])
    _set_sigma(loop, 1.5, 2.0)  # the GPS alone: a 3D radius of 2.5 m > gamma
    at_first = np.array([0.2, 0.0, -10.0])
    assert loop._check_arrival(at_first, 1.0) == []
    assert [g[0] for g in loop._task_geo] == [1.0, 0.0]  # behind the next one
    assert [tuple(p) for p in loop._task] == [(8.0, 0.0, -10.0), (0.0, 0.0, -10.0)]
    assert [e.kind for e in events] == ["deferred"]
    # the next one, still with a poor estimate: deferred in turn (a PoI only once)
    assert loop._check_arrival(np.array([8.1, 0.0, -10.0]), 2.0) == []
    assert [g[0] for g in loop._task_geo] == [0.0, 1.0]
    # back at the first: it was deferred already, so it is mapped (within the bounded margin)
    assert loop._check_arrival(np.array([0.6, 0.0, -10.0]), 3.0) == []
    assert loop._check_arrival(at_first, 4.0) == [(0.0, 0.0, 0.0)]
    # the last PoI is never deferred
    assert loop._check_arrival(np.array([8.1, 0.0, -10.0]), 5.0) == [(1.0, 0.0, 0.0)]
    assert loop._task == []
    assert len(loop.result.mapped) == 2
    assert [e.kind for e in events] == ["deferred", "deferred", "mapped", "mapped"]


def test_check_arrival_maps_at_once_with_a_good_estimate() -> None:
    loop, events = _arrival_loop([(0.0, 0.0, -10.0), (8.0, 0.0, -10.0), (16.0, 0.0, -10.0)])
    _set_sigma(loop, 0.06, 0.08)  # range-aided: map within 0.9 m, nothing deferred
    assert loop._check_arrival(np.array([0.85, 0.0, -10.0]), 1.0) == [(0.0, 0.0, 0.0)]
    assert [e.kind for e in events] == ["mapped"]
    # a poor vertical sigma alone asks for the closer approach but defers nothing (nothing
    # on the way improves it)
    _set_sigma(loop, 0.06, 1.5)
    assert loop._check_arrival(np.array([8.6, 0.0, -10.0]), 2.0) == []
    assert loop._check_arrival(np.array([8.45, 0.0, -10.0]), 3.0) == [(1.0, 0.0, 0.0)]
    assert [e.kind for e in events] == ["mapped", "mapped"]


def test_the_loop_descends_itself_before_handing_over_to_land() -> None:
    loop, events = _arrival_loop([])
    h = loop.cfg.land_handover_alt_m
    assert 0 < h < 3
    loop.state = LoopState.RETURNING
    loop._home_ned = np.array([4.0, 2.0, 0.0])
    loop._cruise_down_m = -10.0
    # on the way home: home at cruise altitude
    loop._pos = np.array([20.0, 2.0, -10.0])
    goal = loop._current_goal()
    assert goal is not None
    assert np.allclose(goal, [4.0, 2.0, -10.0])
    # over home: the goal drops to land_handover_alt_m over the point reached
    loop._pos = np.array([4.5, 2.2, -10.0])
    goal = loop._current_goal()
    assert goal is not None
    assert np.allclose(goal, [4.0, 2.0, -h])
    assert loop.state is LoopState.RETURNING
    assert events[-1].kind == "state"
    assert "descending" in events[-1].text
    # still high, pushed aside: the descent goal stays
    loop._pos = np.array([6.0, 2.0, -6.0])
    goal = loop._current_goal()
    assert goal is not None
    assert np.allclose(goal, [4.0, 2.0, -h])
    # at the height but pushed 2 m aside (a neighbour landing next door): it waits there
    loop._pos = np.array([4.0, 4.0, -h - 0.2])
    goal = loop._current_goal()
    assert goal is not None
    assert np.allclose(goal, [4.0, 2.0, -h])
    # within 0.5 m of the hand-over height and over the point: the autopilot's LAND
    loop._pos = np.array([4.2, 2.0, -h - 0.4])
    assert loop._current_goal() is None
    assert loop.state is LoopState.LANDING


def test_a_vehicle_held_off_its_landing_point_hands_over_after_the_wait() -> None:
    loop, _ = _arrival_loop([])
    loop.state = LoopState.RETURNING
    loop._home_ned = np.array([0.0, 0.0, 0.0])
    loop._descent_goal = np.array([0.0, 0.0, -3.0])
    loop.clock.observe(50.0)
    loop._pos = np.array([0.0, 2.5, -3.1])
    assert loop._current_goal() is not None  # the wait starts
    assert loop._at_handover_since is not None
    loop._at_handover_since -= loop.cfg.land_handover_wait_s + 1.0
    assert loop._current_goal() is None
    assert loop.state is LoopState.LANDING


def test_a_land_finish_descends_where_the_last_poi_was_mapped() -> None:
    loop, _ = _arrival_loop([])
    loop.state = LoopState.FLYING
    loop._finish = "land"
    loop._home_ned = np.array([0.0, 0.0, 0.0])
    loop._pos = np.array([12.0, -3.0, -10.0])
    goal = loop._current_goal()
    assert goal is not None
    h = loop.cfg.land_handover_alt_m
    assert np.allclose(goal, [12.0, -3.0, -h])
    loop._pos = np.array([12.0, -3.0, -h + 0.1])
    assert loop._current_goal() is None
    assert loop.state is LoopState.LANDING


def test_land_handover_zero_lands_from_cruise_as_before() -> None:
    loop, _ = _arrival_loop([])
    loop.cfg = replace(loop.cfg, land_handover_alt_m=0.0)
    loop.state = LoopState.RETURNING
    loop._home_ned = np.array([4.0, 2.0, 0.0])
    loop._cruise_down_m = -10.0
    loop._pos = np.array([4.5, 2.2, -10.0])
    assert loop._current_goal() is None
    assert loop.state is LoopState.LANDING
    with pytest.raises(ValueError, match="land_handover_alt_m"):
        LoopConfig(land_handover_alt_m=-1.0)


def _loop_on_a_hub() -> tuple[VehicleLoop, LocalHub]:
    """A loop (vehicle 1) on a local bus of its own hub, for others to publish on."""
    hub = LocalHub()
    loop, _ = _arrival_loop([(0.0, 0.0, -10.0)])
    loop.bus = LocalBus(hub, "test", 1, lost_after_s=3.0)
    hub._join(loop.bus)
    return loop, hub


def _publish_pose(
    hub: LocalHub,
    sysid: int,
    ned_m: tuple[float, float, float],
    vel: tuple[float, float, float],
    sigma_m: float,
    t_unix_s: float,
) -> None:
    """Vehicle ``sysid``'s pose at ``ned_m`` (about HOME) on the hub, from a bus of its own."""
    lat, lon, alt = (float(c) for c in LocalFrame(HOME).to_geodetic(list(ned_m)))
    other = LocalBus(hub, "test", sysid, lost_after_s=3.0)
    hub._join(other)
    asyncio.run(other.publish_pose(PoseMsg(sysid, t_unix_s, lat, lon, alt, vel, sigma_m)))


def test_neighbours_beyond_their_reach_are_left_out_but_remembered() -> None:
    loop, hub = _loop_on_a_hub()
    now = time.time()
    for sysid, north_m in ((2, 5.0), (3, 300.0)):
        _publish_pose(hub, sysid, (north_m, 0.0, -10.0), (0.0, 0.0, 0.0), 1.0, now)
    here = np.array([0.0, 0.0, -10.0])
    near, sep = loop._neighbours(here, np.zeros(3), 1.0, 0.3)
    assert [n.sysid for n in near] == [2]
    np.testing.assert_allclose(near[0].pos_ned_m, [5.0, 0.0, -10.0], atol=1e-6)
    assert 0.3 <= near[0].age_s < 1.3  # aged by the lead
    assert abs(sep - 5.0) < 1e-6
    far = loop._last_seen(3)
    assert far is not None
    np.testing.assert_allclose(far.pos_ned_m, [300.0, 0.0, -10.0], atol=1e-6)
    # from 300 m away the far one is the near one
    near, sep = loop._neighbours(np.array([290.0, 0.0, -10.0]), np.zeros(3), 1.0, 0.3)
    assert [n.sysid for n in near] == [3]
    assert abs(sep - 10.0) < 1e-6


def test_the_neighbour_cut_keeps_every_neighbour_within_reach_far_from_home() -> None:
    """The first cut on floats (equirectangular) keeps at least the neighbours the exact
    projection puts within reach, 3 km from the frame's origin at latitude 70."""
    from mavswarm.onboard import navfield

    home = Home(70.0, 20.0, 100.0)
    hub = LocalHub()
    loop, _ = _arrival_loop([(0.0, 0.0, -10.0)])
    loop.frame = LocalFrame(home)
    loop.bus = LocalBus(hub, "test", 1, lost_after_s=3.0)
    hub._join(loop.bus)
    rng = np.random.default_rng(5)
    here = np.array([2500.0, -1700.0, -10.0])
    now = time.time()
    truth = {}
    for sysid in range(2, 60):
        ned = here + np.array([*rng.uniform(-60, 60, 2), rng.uniform(-5, 5)])
        lat, lon, alt = (float(c) for c in loop.frame.to_geodetic(ned))
        vx, vy, vz = (float(v) for v in rng.normal(0, 1.5, 3))
        vel = (vx, vy, vz)
        sig = float(rng.uniform(0.2, 2.0))
        other = LocalBus(hub, "test", sysid, lost_after_s=3.0)
        hub._join(other)
        asyncio.run(other.publish_pose(PoseMsg(sysid, now, lat, lon, alt, vel, sig)))
        truth[sysid] = (ned, float(np.linalg.norm(vel)), sig)
    near, _ = loop._neighbours(here, np.zeros(3), 1.0, 0.3)
    kept = {n.sysid for n in near}
    cfg = loop.cfg
    lead_max = cfg.actuation_lag_s + cfg.stale_pose_s
    must = set()
    for sysid, (ned, speed, sig) in truth.items():
        reach = navfield.neighbour_reach_m(
            cfg.planner, 1.0, sig, speed, lead_max + 0.05, 0.0, cfg.stale_pose_s
        )
        d = float(np.hypot(*(ned - here)[:2]))
        if d <= reach - 0.05:
            must.add(sysid)
        if d > reach + 12.0:  # the cut's margin here: 2 x 3 km^2 (1 + tan 70 deg) / R
            assert sysid not in kept
    assert must <= kept
    assert 0 < len(must) <= len(kept) < len(truth)  # some are left out
    for n in near:  # kept ones are placed exactly
        np.testing.assert_allclose(n.pos_ned_m, truth[n.sysid][0], atol=1e-6)


def _range_points_reference(
    loop: VehicleLoop,
    m: SimpleNamespace,
    pos: np.ndarray,
    vel: np.ndarray,
    age: float,
    sigma: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The returns as world points, written out plainly (the loop's code before it decoded
    each scan once): placed about where the scan was taken, unexplained ones pulled in."""
    at = pos - vel * max(age, 0.0)
    inc = m.increment_f if m.increment_f != 0 else float(m.increment)  # < 0: anticlockwise
    d = np.asarray(m.distances[: min(72, round(360 / abs(inc)))], dtype=float)
    ok = (d >= m.min_distance) & (d <= m.max_distance) & (d != 0xFFFF)
    if not ok.any():
        return np.zeros((0, 3)), np.zeros((0, 3))
    heading = loop._yaw_rad if m.frame == mav.MAV_FRAME_BODY_FRD else 0.0  # else from north
    ang = heading + np.radians(m.angle_offset + inc * np.arange(len(d)))[ok]
    r = d[ok] / 100.0
    pts = np.column_stack(
        [at[0] + r * np.cos(ang), at[1] + r * np.sin(ang), np.full(len(r), pos[2])]
    )
    boxes = loop.world.boxes_ned_m
    moving = np.ones(len(pts), dtype=bool)
    if len(boxes):
        q = np.clip(pts[:, None, :2], boxes[None, :, 0, :2], boxes[None, :, 1, :2])
        gap = np.linalg.norm(q - pts[:, None, :2], axis=2).min(axis=1)
        moving = gap > loop.cfg.planner.grid_resolution_m + sigma
    unexplained = pts[moving].copy()
    if moving.any():
        shift = loop.cfg.planner.speed_m_s * (max(age, 0.0) + loop.cfg.planner.dt_s)
        off = pts[moving, :2] - pos[None, :2]
        dist = np.linalg.norm(off, axis=1)
        keep = np.maximum(dist - shift, 0.05) / np.maximum(dist, 1e-9)
        pts[moving, :2] = pos[None, :2] + off * keep[:, None]
    return pts, unexplained


def test_range_points_decode_each_scan_once_and_equal_the_plain_formula() -> None:
    """Random scans against a map with boxes (and without), from the heading and from north,
    clockwise and anticlockwise: the same points and unexplained returns as the plain
    formula, with the scan decoded once and reused while it is the newest (the yaw and the
    pose still change per tick)."""
    from mavswarm.onboard import planner as pl
    from mavswarm.onboard import range_fusion as rf

    rng = np.random.default_rng(3)
    demo = Path(__file__).resolve().parents[3] / "missions" / "demo-4.json"
    s = parse_scenario(json.loads(demo.read_text()))
    for world in (pl.PlannerWorld.from_scenario(s), pl.PlannerWorld.empty()):
        loop, _ = _arrival_loop([(0.0, 0.0, -10.0)])
        loop.world = world
        seen = {"explained": 0, "unexplained": 0}
        for k in range(60):
            if k % 2 == 0:  # a new scan every other tick, as at 5 Hz against 10 Hz ticks
                dist = rng.integers(20, 1500, size=72).astype(float)
                dist[rng.random(72) < 0.6] = 1601.0  # out of range: no return
                dist[rng.random(72) < 0.05] = 0xFFFF
                m = SimpleNamespace(
                    distances=[int(x) for x in dist],
                    increment=5,
                    increment_f=[0.0, 5.0, -5.0, 10.0][(k // 2) % 4],
                    angle_offset=float(rng.uniform(-5.0, 5.0)),
                    min_distance=20,
                    max_distance=1600,
                    frame=[
                        mav.MAV_FRAME_BODY_FRD,
                        mav.MAV_FRAME_GLOBAL,
                        mav.MAV_FRAME_LOCAL_NED,
                    ][(k // 2) % 3],
                )
                lay = rf.scan_layout(m.increment, m.increment_f, m.angle_offset, m.frame)
                assert lay is not None
                loop._ranges, loop._ranges_layout = m, lay
                loop._ranges_t_s = 10.0 + 0.1 * k
            loop._yaw_rad = float(rng.uniform(-math.pi, math.pi))
            pos = np.array([*rng.uniform(14.0, 26.0, 2), -10.0])  # among the boxes
            vel = rng.normal(0.0, 1.5, 3)
            sigma = float(rng.uniform(0.0, 1.5))
            t = 10.0 + 0.1 * k + float(rng.uniform(0.0, 0.15))
            got = loop._range_points(pos, vel, t, sigma)
            ref, unexplained = _range_points_reference(
                loop, m, pos, vel, t - loop._ranges_t_s, sigma
            )
            np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
            np.testing.assert_allclose(loop._unexplained, unexplained, rtol=0, atol=1e-12)
            seen["unexplained"] += len(unexplained)
            seen["explained"] += len(ref) - len(unexplained)
        assert seen["unexplained"] > 0
        if len(world.boxes_m):
            assert seen["explained"] > 0, seen
    loop._ranges_t_s = -100.0  # a stale scan gives nothing
    assert len(loop._range_points(pos, vel, 10.0, 0.5)) == 0


def test_a_north_referenced_scan_is_not_turned_by_the_heading() -> None:
    """OBSTACLE_DISTANCE's ``frame`` (common.xml): sectors from the heading in
    MAV_FRAME_BODY_FRD, from north in MAV_FRAME_GLOBAL (the field's default) and
    MAV_FRAME_LOCAL_NED. A body scan at heading psi is the north scan offset by psi: the same
    obstacle points and the same fused estimate. A scan in any other frame is counted and
    left out, and the newest usable one stays in use."""
    from mavswarm.onboard import estimator as est
    from mavswarm.onboard import planner as pl
    from mavswarm.onboard import range_fusion as rf

    demo = Path(__file__).resolve().parents[3] / "missions" / "demo-4.json"
    world = pl.PlannerWorld.from_scenario(parse_scenario(json.loads(demo.read_text())))
    yaw_deg = 63.0
    # what the sensor sees from the true position (20, 19), 1 m from the estimate
    north_deg = yaw_deg + 2.5 + 5.0 * np.arange(72)
    boxes = world.boxes_ned_m
    r_m, _ = rf.raycast_boxes(
        np.array([20.0, 19.0]), np.radians(north_deg), boxes[:, 0, :2], boxes[:, 1, :2]
    )
    dist = np.where(r_m <= 16.0, np.round(r_m * 100.0), 1601).astype(int)
    points, states = [], []
    for frame, offset in (
        (mav.MAV_FRAME_BODY_FRD, 2.5),
        (mav.MAV_FRAME_GLOBAL, 2.5 + yaw_deg),
        (mav.MAV_FRAME_LOCAL_NED, 2.5 + yaw_deg - 360.0),
    ):
        loop, events = _arrival_loop([(0.0, 0.0, -10.0)])
        loop.world = world
        loop.clock.observe(10.0)
        loop._est = est.init(10.0, [20.0, 18.0, -10.0], [0.0, 0.0, 0.0], loop.cfg.estimator)
        loop._absorb(mav.MAVLink_attitude_message(10_000, 0.0, 0.0, math.radians(yaw_deg), 0, 0, 0))
        scan = mav.MAVLink_obstacle_distance_message(
            10_000_000, 0, [int(x) for x in dist], 5, 20, 1600, 5.0, offset, frame
        )
        loop._absorb(scan)
        assert loop._ranges is scan
        points.append(loop._range_points(np.array([20.0, 18.0, -10.0]), np.zeros(3), 10.0))
        states.append(loop._est)
        # another frame (MAV_FRAME_BODY_NED): counted, named once, not used
        other = mav.MAVLink_obstacle_distance_message(
            10_100_000, 0, [int(x) for x in dist], 5, 20, 1600, 5.0, 0.0, 8
        )
        loop._absorb(other)
        loop._absorb(other)
        assert loop._ranges is scan
        assert loop.result.scans_ignored == 2
        assert sum("OBSTACLE_DISTANCE ignored" in e.text for e in events) == 1
    assert len(points[0]) > 10
    unfused = est.init(10.0, [20.0, 18.0, -10.0], [0.0, 0.0, 0.0], LoopConfig().estimator)
    assert est.position_sigma_m(states[0]) < 0.5 * est.position_sigma_m(unfused)  # fused
    np.testing.assert_allclose(states[0].x[:2], [20.0, 19.0], atol=0.1)  # onto the truth
    for p, st in zip(points[1:], states[1:], strict=True):
        np.testing.assert_allclose(p, points[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(st.x, states[0].x, rtol=0, atol=1e-9)


def test_occluders_are_the_bus_drones_in_range_at_the_scan_plane() -> None:
    """The discs the locked range fusion leaves out: each live neighbour within the scan's
    range and 2 m (plus its radius) of this altitude, moved on by its velocity, grown by 3
    sigmas of both estimates; none while the fusion will scan-match instead."""
    from mavswarm.onboard import estimator as est

    loop, hub = _loop_on_a_hub()
    now = time.time()
    _publish_pose(hub, 2, (5.0, 1.0, -10.0), (1.0, 0.0, 0.0), 0.2, now)
    _publish_pose(hub, 3, (0.0, 30.0, -10.0), (0.0, 0.0, 0.0), 0.2, now)  # beyond the scan
    _publish_pose(hub, 4, (-3.0, 0.0, -16.0), (0.0, 0.0, 0.0), 0.2, now)  # 6 m below
    ecfg = loop.cfg.estimator
    P = np.eye(9) * 0.01
    P[0, 0] = P[1, 1] = 0.15**2
    s = est.EstimatorState(0.0, np.r_[0.0, 0.0, -10.0, np.zeros(6)], P)
    c, r = loop._occluders(s, 10.0)
    assert c is not None
    assert r is not None
    assert len(c) == 1
    age = time.time() - now
    np.testing.assert_allclose(c[0], [5.0 + age, 1.0], atol=0.02)
    want = ecfg.occluder_radius_m + ecfg.occluder_sigma_k * np.hypot(est.position_sigma_m(s), 0.2)
    assert r[0] == pytest.approx(want, abs=1e-3)
    # a GPS-level estimate is scan-matched: no discs are needed
    s_gps = est.EstimatorState(0.0, s.x, np.eye(9) * 1.5**2)
    assert loop._occluders(s_gps, 10.0) == (None, None)


def test_the_take_over_rule_runs_again_only_when_the_dropped_set_changes() -> None:
    """``_absorb_lost`` decides from the others' states and who is lost; the rule runs when
    the set of dropped-out vehicles changes, and nothing else is worked out while neither
    input changed."""
    loop, hub = _loop_on_a_hub()
    loop.state = LoopState.FLYING
    calls: list[frozenset[int]] = []

    def rule(dropped: dict[int, StateMsg], *args: object, **kwargs: object) -> dict[int, list]:
        calls.append(frozenset(dropped))
        return {1: [tuple(g) for st in dropped.values() for g in st.pois]}

    loop._takeover = rule  # type: ignore[assignment]
    others = {}
    for sysid in (2, 3):
        others[sysid] = LocalBus(hub, "test", sysid, lost_after_s=3.0)
        hub._join(others[sysid])

    def state(sysid: int, status: str, k: int) -> None:
        poi = (HOME.lat_deg + k * 1e-4, HOME.lon_deg, HOME.alt_m + 10.0)
        asyncio.run(others[sysid].publish_state(StateMsg(sysid, time.time(), status, (poi,))))

    state(2, "failed", 1)
    state(3, "flying", 2)
    assert loop._absorb_lost()
    assert calls == [frozenset({2})]
    assert len(loop._task) == 2  # its PoI was added
    seen = loop._lost_inputs
    for _ in range(3):  # nothing changed: nothing worked out again
        assert not loop._absorb_lost()
        assert loop._lost_inputs is seen
    state(3, "flying", 3)  # a survivor's new state: worked out again, the same dropped set
    assert not loop._absorb_lost()
    assert loop._lost_inputs is not seen
    assert len(calls) == 1
    state(3, "failed", 3)  # another one dropped out: the rule runs again
    assert loop._absorb_lost()
    assert calls[-1] == frozenset({2, 3})


def test_a_position_source_that_jumps_for_good_is_followed_after_the_gate_gives_up() -> None:
    """An autopilot's EKF that resets its position by 15 m: the loop's filter drops those
    fixes, and at the ``max_rejections``-th (velocity fixes in between) restarts on them,
    counted in ``fix_restarts``; steady fixes never restart it."""
    loop, _ = _arrival_loop([(0.0, 0.0, -10.0)])
    loop.cfg = replace(loop.cfg, use_filter=True)
    frame = LocalFrame(HOME)
    loop._absorb(
        mav.MAVLink_gps_raw_int_message(
            0,
            3,
            0,
            0,
            0,
            100,
            100,
            0,
            0,
            10,
            alt_ellipsoid=0,
            h_acc=1500,
            v_acc=2200,
            vel_acc=200,
            hdg_acc=0,
            yaw=0,
        )
    )

    def fix(t_ms: int, north_m: float) -> None:
        lat, lon, alt = (float(c) for c in frame.to_geodetic([north_m, 0.0, -10.0]))
        loop._absorb(
            mav.MAVLink_global_position_int_message(
                t_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1000), 10_000, 0, 0, 0, 0
            )
        )

    t_ms = 1000
    for _ in range(100):  # 10 s at one place
        t_ms += 100
        fix(t_ms, 0.0)
    assert loop.result.fix_restarts == 0
    n = loop.cfg.estimator.max_rejections
    for k in range(n + 5):
        t_ms += 100
        fix(t_ms, 15.0)
        assert loop._est is not None
        north = float(loop._est.x[0])
        assert (north < 1.0) if k < n - 1 else (abs(north - 15.0) < 0.5), (k, north)
    assert loop.result.fix_restarts == 1


def _baro_run(use_baro: bool, baro_until_k: int = 10**9) -> tuple[VehicleLoop, list[float]]:
    """A loop on a fake vehicle that stands on its home (down 0) for 2 s, then climbs to
    10 m and holds there 40 s. Its GPS altitude carries the stub's vertical error model
    (Gauss-Markov, 2.25 m, tau 5 s), its vertical velocity 0.1 m/s of white noise, and its
    barometer reads the weather's pressure (the ISA altitude 37 m above the home's) plus the
    true climb, until message ``baro_until_k`` (a barometer that fails). Returns the loop
    and its down errors in the hold."""
    vehicle = SimpleNamespace(
        sysid=1,
        compid=1,
        autopilot=mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        armed=False,
        conn=SimpleNamespace(node=SimpleNamespace(send=lambda *a, **k: None)),
    )
    loop = VehicleLoop(
        vehicle,  # type: ignore[arg-type]
        LocalBus(LocalHub(), "test", 1, lost_after_s=3.0),
        cfg=LoopConfig(use_baro=use_baro),
        frame=LocalFrame(HOME),
        ground_down_m=0.0,
    )
    frame = LocalFrame(HOME)
    loop._absorb(
        mav.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 100, 100, 0, 0, 10, 0, 1500, 2250, 200, 0, 0)
    )
    rng = np.random.default_rng(7)
    a = math.exp(-0.1 / 5.0)
    bias = float(rng.normal(0.0, 2.25))
    errs = []
    t_ms, down, vd = 1000, 0.0, 0.0
    for k in range(420):
        t_ms += 100
        if k == 0:
            loop._absorb(mav.MAVLink_extended_sys_state_message(0, 1))  # ON_GROUND
        elif k == 20:
            vehicle.armed = True
            loop._absorb(mav.MAVLink_extended_sys_state_message(0, 2))  # IN_AIR
        vd = -1.0 if k >= 20 and down > -10.0 else 0.0
        down += vd * 0.1
        bias = a * bias + float(rng.normal(0.0, 2.25 * math.sqrt(1 - a * a)))
        alt_isa = HOME.alt_m + 37.0 - down
        press = 1013.25 * (1 - 2.25577e-5 * alt_isa) ** 5.25588
        if k < baro_until_k:
            loop._absorb(mav.MAVLink_scaled_pressure_message(t_ms - 20, press, 0.0, 3500))
        lat, lon, alt = (float(c) for c in frame.to_geodetic([0.0, 0.0, down + bias]))
        loop._absorb(
            mav.MAVLink_global_position_int_message(
                t_ms,
                round(lat * 1e7),
                round(lon * 1e7),
                round(alt * 1000),
                round(-down * 1000),
                0,
                0,
                round((vd + float(rng.normal(0.0, 0.1))) * 100),
                0,
            )
        )
        assert loop._est is not None
        if k >= 120:
            errs.append(float(loop._est.x[2]) - down)
    return loop, errs


def test_the_barometer_holds_the_height_the_gps_altitude_gets_wrong() -> None:
    """Without the barometer the vertical estimate drifts with the GPS's vertical error once
    the ground fix is behind; with it, the change of pressure altitude since the ground gives
    the height, whatever the weather's offset."""
    plain, e_plain = _baro_run(False)
    baro, e_baro = _baro_run(True)
    assert plain.result.baro_fused == 0
    assert baro.result.baro_fused > 350  # one per position message in the air
    assert baro.result.baro_rejected == 0
    rms_plain = float(np.sqrt(np.mean(np.square(e_plain))))
    rms_baro = float(np.sqrt(np.mean(np.square(e_baro))))
    assert rms_baro < 0.3 * rms_plain, (rms_baro, rms_plain)
    assert rms_baro < 0.15
    # on the ground it only took the reference (37 m of weather offset included)
    assert baro._baro.ref_m == pytest.approx(HOME.alt_m + 37.0, abs=0.01)


def test_a_barometer_that_stops_in_flight_leaves_the_gps_height() -> None:
    """SCALED_PRESSURE stops (a failed sensor): the last sample is not fused again, the
    vertical sigma grows back from the barometer's, and the loop flies on."""
    loop, errs = _baro_run(True, baro_until_k=250)
    assert 200 < loop.result.baro_fused <= 230  # in the air from message 20 to 249
    assert loop._est is not None
    sigma_v = math.sqrt(float(loop._est.P[2, 2]))
    assert sigma_v > loop.cfg.estimator.baro_sigma_m
    assert all(math.isfinite(e) for e in errs)


def test_a_barometer_without_a_ground_reference_or_a_pressure_is_not_fused() -> None:
    loop, _ = _arrival_loop([(0.0, 0.0, -10.0)])  # ground_down_m unknown
    loop._absorb(mav.MAVLink_scaled_pressure_message(1000, 950.0, 0.0, 3500))
    assert not math.isfinite(loop._baro.down_m)
    loop._ground_down_m = 0.0
    loop.v.armed = False  # type: ignore[misc]
    loop._landed_state = mav.MAV_LANDED_STATE_ON_GROUND
    for bad in (0.0, math.nan, math.inf, 5000.0, -1.0):
        loop._absorb(mav.MAVLink_scaled_pressure_message(1000, bad, 0.0, 3500))
        assert not math.isfinite(loop._baro.ref_m)
    loop._absorb(mav.MAVLink_scaled_pressure_message(1000, 950.0, 0.0, 3500))
    assert math.isfinite(loop._baro.ref_m)


def test_the_filter_starts_with_the_accuracy_the_receiver_reports() -> None:
    """A receiver that reports 0.6 m (h_acc) and 0.9 m (v_acc): the filter's first
    covariance carries those, not the defaults for a receiver that reports nothing."""
    loop, _ = _arrival_loop([(0.0, 0.0, -10.0)])
    loop.cfg = replace(loop.cfg, use_filter=True, integrity_check=True)
    box = np.array([[[20.0, 20.0, -20.0], [21.0, 21.0, 0.0]]])  # the integrity filter runs
    loop.world = PlannerWorld(2, box, None, None, loop.cfg.planner)
    loop._absorb(
        mav.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 100, 100, 0, 0, 10, 0, 600, 900, 200, 0, 0)
    )
    lat, lon, alt = (float(c) for c in LocalFrame(HOME).to_geodetic([0.0, 0.0, -10.0]))
    loop._absorb(
        mav.MAVLink_global_position_int_message(
            1000, round(lat * 1e7), round(lon * 1e7), round(alt * 1000), 10_000, 0, 0, 0, 0
        )
    )
    assert loop._est is not None
    np.testing.assert_allclose(loop._est.bias_sigma_m, [0.6, 0.6, 0.9])
    np.testing.assert_allclose(np.diag(loop._est.P)[6:9], [0.36, 0.36, 0.81])
    assert loop._gps_est is not None
    np.testing.assert_allclose(af.to_state(loop._gps_est).P, loop._est.P, atol=1e-12)
