"""Unit tests of the world: collisions (vehicle-obstacle, vehicle-vehicle, counted once per
contact) and the 72-sector range sensor behind OBSTACLE_DISTANCE."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.scenario import parse_scenario
from sim import world
from sim.swarm import Swarm, config_from_scenario

CFG = world.WorldConfig(collision_radius_m=0.5, range_min_m=0.2, range_max_m=20.0)


def obstacles() -> world.Obstacles:
    scenario = parse_scenario(
        {
            "dims": 3,
            "area": {"min": [-50, -50, 0], "max": [50, 50, 30]},
            "obstacles": [
                {"type": "box", "min": [10, -2, 0], "max": [12, 2, 5]},
                {"type": "column", "center": [0, 10], "radius_m": 1.0, "height_m": 8},
            ],
            "vehicles": [{"spawn": [0, 0]}],
            "pois": [],
        }
    )
    return world.Obstacles.from_scenario(scenario)


def test_obstacle_contacts_boxes_and_columns() -> None:
    obs = obstacles()
    pts = np.array(
        [
            [9.6, 0.0, 3.0],  # 0.4 m from the box face: contact
            [9.4, 0.0, 3.0],  # 0.6 m: clear
            [11.0, 0.0, 5.4],  # just above the box top, within the radius: contact
            [11.0, 0.0, 6.0],  # above: clear
            [0.0, 8.6, 4.0],  # 1.4 m from the column axis: contact (1.0 + 0.5)
            [0.0, 10.0, 9.0],  # above the column (height 8 + 0.5): clear
        ]
    )
    hit = world.obstacle_contacts(pts, obs, 0.5)
    assert hit.shape == (6, 2)
    assert hit.any(axis=1).tolist() == [True, False, True, False, True, False]
    assert hit[0].tolist() == [True, False]
    assert hit[4].tolist() == [False, True]


def test_collisions_count_once_per_contact_and_need_an_airborne_vehicle() -> None:
    obs = world.Obstacles.empty()
    tracker = world.CollisionTracker()
    pos = np.array([[0.0, 0.0, 5.0], [0.0, 0.8, 5.0], [30.0, 0.0, 0.0], [30.0, 0.5, 0.0]])
    airborne = np.array([True, True, False, False])
    ev = tracker.update(0.0, pos, airborne, obs, CFG)
    assert sorted((e.vehicle, e.other) for e in ev) == [(0, "vehicle 1"), (1, "vehicle 0")]
    assert tracker.update(0.1, pos, airborne, obs, CFG) == []  # still touching: not again
    pos[1, 1] = 3.0
    assert tracker.update(0.2, pos, airborne, obs, CFG) == []
    pos[1, 1] = 0.5
    assert len(tracker.update(0.3, pos, airborne, obs, CFG)) == 2  # a new contact
    assert len(tracker.events) == 4


def test_range_sensor_sectors_distances_and_heading() -> None:
    obs = obstacles()
    pos = np.array([[0.0, 0.0, 3.0]])
    r = world.range_scan(pos, np.array([0.0]), obs, CFG)
    assert r.shape == (1, 72)
    assert r[0, 0] == pytest.approx(10.0, abs=1e-6)  # box face 10 m ahead (north)
    assert r[0, 18] == pytest.approx(9.0, abs=1e-6)  # column 9 m to the right (east)
    assert math.isinf(r[0, 36])
    assert math.isinf(r[0, 54])
    cm = world.ranges_to_cm(r, CFG)
    assert cm.dtype == np.uint16
    assert cm[0, 0] == 1000
    assert cm[0, 18] == 900
    assert cm[0, 36] == 2001  # max_distance + 1: no obstacle (MAVLink definition)
    # heading east: the box is now 90 deg to the left (sector 54), BODY_FRD
    r = world.range_scan(pos, np.array([math.pi / 2]), obs, CFG)
    assert r[0, 54] == pytest.approx(10.0, abs=1e-6)
    assert r[0, 0] == pytest.approx(9.0)
    # above the box (alt 6 > 5): the box is out of the scan plane
    r = world.range_scan(np.array([[0.0, 0.0, 6.0]]), np.array([0.0]), obs, CFG)
    assert math.isinf(r[0, 0])
    assert r[0, 18] == pytest.approx(9.0)


def test_range_sensor_sees_other_vehicles_at_similar_altitude_only() -> None:
    pos = np.array([[0.0, 0.0, 5.0], [0.0, -6.0, 5.5], [6.0, 0.0, 9.0]])
    r = world.range_scan(pos, np.zeros(3), world.Obstacles.empty(), CFG, rows=np.array([0]))
    assert r.shape == (1, 72)
    assert r[0, 54] == pytest.approx(5.5, abs=1e-6)  # 6 m west minus the 0.5 m radius
    assert np.isinf(np.delete(r[0], [53, 54, 55])).all()  # vehicle 2 is 4 m higher: unseen


def test_swarm_streams_obstacle_distance_and_announces_collisions() -> None:
    scenario = parse_scenario(
        {
            "dims": 2,
            "area": {"min": [-20, -20], "max": [20, 20]},
            "obstacles": [{"type": "box", "min": [3, -1], "max": [4, 1]}],
            "vehicles": [{"spawn": [0, 0]}],
            "pois": [{"position": [2.0, 0.0]}],
            "params": {"cruise_alt_m": 3.0},
        }
    )
    sw = Swarm(config_from_scenario(scenario), scenario)
    sw.run_steps(50)
    msgs = sw.drain(0)
    od = [m for m in msgs if m.get_type() == "OBSTACLE_DISTANCE"]
    assert od, "OBSTACLE_DISTANCE is streamed"
    m = od[-1]
    assert m.frame == mav.MAV_FRAME_BODY_FRD
    assert m.increment_f == 5.0
    assert len(m.distances) == 72
    assert m.max_distance == 2000
    # on the ground at alt 0 the 2D box spans the full height: 3 m ahead
    assert m.distances[0] == 300
    # push the vehicle into the box: one collision, a STATUSTEXT, a log event
    v = sw.vehicles[0]
    sw.state.pos_ned_m[0] = [3.2, 0.0, -3.0]
    sw.targets.motors_on[0] = True
    v.armed = True
    sw.run_steps(10)
    texts = [m.text for m in sw.drain(0) if m.get_type() == "STATUSTEXT"]
    assert any("Collision with box 0" in t for t in texts)
    assert sw.summary()["collisions"] == 1
    assert [e["value"] for e in sw.log.events if e["kind"] == "collision"] == ["box 0"]


def test_poi_reached_counts_in_the_summary() -> None:
    scenario = parse_scenario(
        {
            "dims": 2,
            "area": {"min": [-20, -20], "max": [20, 20]},
            "vehicles": [{"spawn": [0, 0]}],
            "pois": [{"position": [6.0, 0.0]}, {"position": [-10.0, 10.0]}],
            "params": {"cruise_alt_m": 4.0, "poi_radius_m": 1.0},
        }
    )
    sw = Swarm(config_from_scenario(scenario), scenario)
    v = sw.vehicles[0]
    assert v.try_mode(4) == 0
    assert v.arm() == 0
    assert v.takeoff(4.0) == 0
    sw.run_steps(600)
    assert sw.summary()["poi_reached"] == 0
    lat, lon, _ = sw.geo.to_geodetic(np.array([[6.0, 0.0, 0.0]]))
    assert v.reposition(float(lat[0]), float(lon[0]), sw.geo.alt0_m + 4.0, 0, math.nan) == 0
    sw.run_steps(1500)
    summary = sw.summary()
    assert summary["poi_reached"] == 1
    assert summary["poi_total"] == 2
    assert summary["distance_flown_m"][1] == pytest.approx(4.0 + 6.0, abs=0.5)
