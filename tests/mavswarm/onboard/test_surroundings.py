"""The surroundings of a vehicle as pure functions: scans decoded and placed, bus poses cut
and placed. (The loop's use of them, on a bus and with the scan cache, is in
``test_loop_units.py``.)"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mavswarm.onboard import estimator as est
from mavswarm.onboard import range_fusion as rf
from mavswarm.onboard import surroundings as around
from mavswarm.onboard.bus import PoseMsg
from mavswarm.onboard.loop_types import LoopConfig
from mavswarm.onboard.task import LocalFrame
from mavswarm.scenario import Home

HOME = Home(40.0, -74.0, 10.0)
FRAME = LocalFrame(HOME)
CFG = LoopConfig()


def pose(sysid: int, ned: tuple[float, float, float], t_unix_s: float, **kw: float) -> PoseMsg:
    lat, lon, alt = (float(c) for c in FRAME.to_geodetic(list(ned)))
    vel = (kw.get("vn", 0.0), kw.get("ve", 0.0), 0.0)
    return PoseMsg(sysid, t_unix_s, lat, lon, alt, vel, kw.get("sigma", 0.5))


def test_scan_rays_keep_only_returns_in_range() -> None:
    lay = rf.scan_layout(10, 0.0, 0.0, 12, 36)
    assert lay is not None
    dist = [1601] * 36
    dist[0], dist[9], dist[18], dist[27] = 500, 0xFFFF, 10, 1600  # 10 < min_distance 20
    m = SimpleNamespace(distances=dist, min_distance=20, max_distance=1600)
    rays = around.scan_rays(m, lay)
    assert rays is not None
    r, bearing = rays
    np.testing.assert_allclose(r, [5.0, 16.0])
    np.testing.assert_allclose(np.degrees(bearing), [0.0, 270.0])
    assert (
        around.scan_rays(
            SimpleNamespace(distances=[1601] * 36, **{"min_distance": 20, "max_distance": 1600}),
            lay,
        )
        is None
    )


def test_range_points_are_placed_where_the_scan_was_taken() -> None:
    """A return 5 m north seen 0.2 s ago at 2 m/s east: 0.4 m west of straight ahead; with a
    box there it is explained and stays, without one it is pulled in by the distance a drone
    could close (cruise speed x (age + a tick))."""
    rays = (np.array([5.0]), np.array([0.0]))
    pos, vel = np.array([0.0, 0.0, -10.0]), np.array([0.0, 2.0, 0.0])
    box = np.array([[[4.8, -1.0, -20.0], [6.0, 1.0, 0.0]]])
    pts, unexplained = around.range_points(rays, 0.0, pos, vel, 0.2, box, CFG)
    np.testing.assert_allclose(pts, [[5.0, -0.4, -10.0]])
    assert len(unexplained) == 0
    pts, unexplained = around.range_points(rays, 0.0, pos, vel, 0.2, np.zeros((0, 2, 3)), CFG)
    np.testing.assert_allclose(unexplained, [[5.0, -0.4, -10.0]])
    shift = CFG.planner.speed_m_s * (0.2 + CFG.planner.dt_s)
    assert math.hypot(*pts[0, :2]) == pytest.approx(math.hypot(5.0, 0.4) - shift)
    # turned by the heading: 90 degrees puts it east
    pts, _ = around.range_points(rays, math.pi / 2, pos, np.zeros(3), 0.0, box, CFG)
    np.testing.assert_allclose(
        pts[0, :2], [0.0, 5.0 - CFG.planner.speed_m_s * CFG.planner.dt_s], atol=1e-9
    )


def test_neighbours_are_cut_by_reach_and_placed_in_the_frame() -> None:
    now = 1000.0
    poses = [pose(2, (6.0, 0.0, -10.0), now - 0.5), pose(3, (400.0, 0.0, -10.0), now)]
    here = np.array([0.0, 0.0, -10.0])
    near, sep = around.neighbours(poses, FRAME, here, np.zeros(3), 0.5, 0.3, CFG, now)
    assert [n.sysid for n in near] == [2]
    np.testing.assert_allclose(near[0].pos_ned_m, [6.0, 0.0, -10.0], atol=1e-6)
    assert near[0].age_s == pytest.approx(0.8)  # its own age and the lead
    assert sep == pytest.approx(6.0, abs=1e-6)
    assert around.neighbours([], FRAME, here, np.zeros(3), 0.5, 0.3, CFG, now) == ([], math.inf)
    lost = around.placed(poses[1], FRAME, now + 2.0)
    np.testing.assert_allclose(lost.pos_ned_m, [400.0, 0.0, -10.0], atol=1e-6)
    assert lost.age_s == pytest.approx(2.0)


def test_occluders_need_a_locked_estimate_and_a_drone_in_the_scan_plane() -> None:
    now = 50.0
    P = np.eye(9) * 0.01
    locked = est.EstimatorState(0.0, np.r_[0.0, 0.0, -10.0, np.zeros(6)], P)
    poses = [pose(2, (4.0, 0.0, -10.0), now, vn=1.0), pose(3, (4.0, 0.0, -20.0), now)]
    c, r = around.occluders(poses, FRAME, locked, 10.0, CFG, now + 0.5)
    assert c is not None
    assert r is not None
    np.testing.assert_allclose(c, [[4.5, 0.0]], atol=1e-6)  # moved on for its age
    loose = est.EstimatorState(0.0, locked.x, np.eye(9) * 4.0)
    assert around.occluders(poses, FRAME, loose, 10.0, CFG, now) == (None, None)
    assert around.occluders([], FRAME, locked, 10.0, CFG, now) == (None, None)


def test_an_occupant_is_an_unexplained_return_or_a_lost_drone_s_drift() -> None:
    from mavswarm.onboard import planner as pl

    goal = np.array([10.0, 0.0, -10.0])
    reach = CFG.blocked_reach_m
    none = np.zeros((0, 3))
    assert around.occupant(goal, none, [], reach, CFG) is None
    ret = np.array([[10.0, reach - 0.1, -10.0]])
    assert around.occupant(goal, ret, [], reach, CFG) == "range returns no known box explains"
    # a lost drone last seen 5 m short of the PoI, flying towards it: its drift reaches it
    drift = CFG.lost_drift_s

    def lost(vn: float) -> pl.Neighbour:
        return pl.Neighbour(
            sysid=7,
            pos_ned_m=np.array([5.0, 0.0, -10.0]),
            vel_ned_m_s=np.array([vn, 0.0, 0.0]),
            sigma_m=0.5,
            age_s=1.0,
        )

    toward = lost(5.0 / drift)
    assert around.occupant(goal, none, [toward], reach, CFG) == "lost vehicle 7"
    away = lost(-5.0 / drift)  # 5 m from the PoI and drifting off: beyond reach + 1 m
    assert reach + 1.0 < 5.0
    assert around.occupant(goal, none, [away], reach, CFG) is None
