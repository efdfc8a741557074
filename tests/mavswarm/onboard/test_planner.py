"""The onboard planner adapter in a small kinematic loop (the command is flown exactly for one
control tick): drones converging head-on keep the minimum separation with the safety filter
(and do not without it), an obstacle between start and goal is avoided, goals are reached."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mavswarm.onboard import planner as pl
from mavswarm.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[3]


def fly(
    world: pl.PlannerWorld,
    cfg: pl.LocalPlannerConfig,
    starts: np.ndarray,
    goals: np.ndarray,
    *,
    max_ticks: int,
    seed: int = 0,
    sigma_m: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:
    """(trajectories (T, N, 3), reached (N,)): every drone plans for itself and sees the
    others as bus neighbours one tick old."""
    rng = np.random.default_rng(seed)
    n = len(starts)
    pos = np.array(starts, dtype=float)
    vel = np.zeros_like(pos)
    states = [pl.PlannerState() for _ in range(n)]
    traj = [pos.copy()]
    reached = np.zeros(n, dtype=bool)
    for _ in range(max_ticks):
        new_vel = np.zeros_like(vel)
        for i in range(n):
            nbs = tuple(
                pl.Neighbour(j + 1, pos[j].copy(), vel[j].copy(), sigma_m, cfg.dt_s)
                for j in range(n)
                if j != i
            )
            inp = pl.PlannerInputs(pos[i], vel[i], sigma_m, goals[i], np.zeros((0, 3)), nbs)
            states[i], v, _ = pl.plan_step(states[i], inp, world, cfg, rng)
            new_vel[i] = v
        vel = new_vel
        pos = pos + vel * cfg.dt_s
        traj.append(pos.copy())
        reached |= np.linalg.norm(pos - goals, axis=1) < 0.3
        if reached.all():
            break
    return np.array(traj), reached


def min_separation(traj: np.ndarray) -> float:
    """The smallest horizontal distance between any two drones over the trajectory."""
    n = traj.shape[1]
    return min(
        float(np.linalg.norm(traj[:, i, :2] - traj[:, j, :2], axis=1).min())
        for i in range(n)
        for j in range(i + 1, n)
    )


def test_head_on_drones_keep_the_minimum_separation_with_the_filter() -> None:
    cfg = pl.LocalPlannerConfig(min_separation_m=1.5)
    world = pl.PlannerWorld.empty(cfg)
    starts = np.array([[0.0, 0.0, -5.0], [16.0, 0.05, -5.0]])
    goals = np.array([[16.0, 0.0, -5.0], [0.0, 0.0, -5.0]])
    traj, reached = fly(world, cfg, starts, goals, max_ticks=900)
    assert min_separation(traj) >= cfg.min_separation_m
    assert reached.all()


def test_without_the_filter_head_on_drones_come_too_close() -> None:
    cfg = pl.LocalPlannerConfig(min_separation_m=1.5, use_safety_filter=False)
    world = pl.PlannerWorld.empty(cfg)
    starts = np.array([[0.0, 0.0, -5.0], [16.0, 0.05, -5.0]])
    goals = np.array([[16.0, 0.0, -5.0], [0.0, 0.0, -5.0]])
    traj, _ = fly(world, cfg, starts, goals, max_ticks=300)
    assert min_separation(traj) < cfg.min_separation_m


def _wall_world(cfg: pl.LocalPlannerConfig) -> pl.PlannerWorld:
    doc = {
        "name": "wall",
        "dims": 2,
        "area": {"min": [0, 0], "max": [20, 12]},
        "obstacles": [{"type": "box", "min": [8, 3], "max": [11, 9]}],
        "vehicles": [{"system_id": 1, "spawn": [2, 6, 0], "autopilot": "ardupilot"}],
        "pois": [{"position": [18, 6], "priority": "low"}],
        "params": {"cruise_alt_m": 5.0},
    }
    return pl.PlannerWorld.from_scenario(parse_scenario(doc), cfg)


def test_an_obstacle_between_start_and_goal_is_avoided() -> None:
    cfg = pl.LocalPlannerConfig()
    world = _wall_world(cfg)
    traj, reached = fly(
        world, cfg, np.array([[2.0, 6.0, -5.0]]), np.array([[18.0, 6.0, -5.0]]), max_ticks=600
    )
    assert reached.all()
    p = traj[:, 0, :2]
    lo, hi = np.array([8.0, 3.0]), np.array([11.0, 9.0])
    gap = np.linalg.norm(p - np.clip(p, lo, hi), axis=1)  # distance to the box
    assert gap.min() >= cfg.obstacle_clearance_m - 0.05


def test_the_straight_line_would_have_hit_the_obstacle() -> None:
    cfg = pl.LocalPlannerConfig(use_safety_filter=False)
    world = pl.PlannerWorld.empty(cfg)  # no map: straight at the goal
    traj, _ = fly(
        world, cfg, np.array([[2.0, 6.0, -5.0]]), np.array([[18.0, 6.0, -5.0]]), max_ticks=600
    )
    p = traj[:, 0, :2]
    assert np.any(np.all((p > [8.0, 3.0]) & (p < [11.0, 9.0]), axis=1))


def test_goals_in_the_paper_world_are_reached_without_touching_obstacles() -> None:
    s = load_scenario(ROOT / "missions" / "paper-2d.json")
    cfg = pl.LocalPlannerConfig()
    world = pl.PlannerWorld.from_scenario(s, cfg)
    starts = np.array([[20.5, 8.5, -5.0], [12.5, 12.5, -5.0]])
    goals = np.array([[2.5, 2.5, -5.0], [18.5, 18.5, -5.0]])
    traj, reached = fly(world, cfg, starts, goals, max_ticks=500)
    assert reached.all()
    flown = traj.reshape(-1, 3).copy()
    flown[:, 2] = 5.0  # (north, east, alt) for the scenario's test
    assert not s.inside_obstacle(flown, margin_m=0.3).any()


def test_the_filter_reports_what_it_did_and_climbs_in_2d() -> None:
    cfg = pl.LocalPlannerConfig()
    world = pl.PlannerWorld.empty(cfg)
    nb = pl.Neighbour(2, np.array([1.6, 0.0, -5.0]), np.zeros(3), 0.2, 0.05)
    inp = pl.PlannerInputs(
        np.array([0.0, 0.0, -3.0]),
        np.zeros(3),
        0.2,
        np.array([10.0, 0.0, -5.0]),
        np.zeros((0, 3)),
        (nb,),
    )
    _, v, info = pl.plan_step(pl.PlannerState(), inp, world, cfg, np.random.default_rng(0))
    assert info.filtered
    assert v[0] < info.v_desired_m_s[0]
    assert v[2] < 0  # 2 m below the goal's altitude: climb (NED down < 0)
    # the neighbour, one cell-sized box in the field of view, lowers the adaptive delta
    assert 0 < info.delta < cfg.fov_radius_m
    _, _, alone = pl.plan_step(
        pl.PlannerState(),
        pl.PlannerInputs(inp.pos_ned_m, inp.vel_ned_m_s, 0.2, inp.goal_ned_m, np.zeros((0, 3)), ()),
        world,
        cfg,
        np.random.default_rng(0),
    )
    assert alone.delta == pytest.approx(cfg.fov_radius_m)
    assert not alone.filtered


def test_bad_config_is_refused_with_the_field_named() -> None:
    with pytest.raises(ValueError, match="cost"):
        pl.LocalPlannerConfig(cost="huberish")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="gamma_per_s"):
        pl.LocalPlannerConfig(gamma_per_s=100.0)


def test_a_3d_goal_is_reached_in_the_paper_3d_world() -> None:
    s = load_scenario(ROOT / "missions" / "paper-3d.json")
    cfg = pl.LocalPlannerConfig()
    world = pl.PlannerWorld.from_scenario(s, cfg)
    spawn, poi = s.spawn_array()[0], s.poi_array()[5]
    start = np.array([[spawn[0], spawn[1], -1.0]])
    goal = np.array([[poi[0], poi[1], -poi[2]]])  # NED: down = -alt
    traj, reached = fly(world, cfg, start, goal, max_ticks=600)
    assert reached.all()
    neu = traj.reshape(-1, 3).copy()
    neu[:, 2] = -neu[:, 2]
    assert not s.inside_obstacle(neu, margin_m=0.3).any()


def test_a_start_inside_the_inflated_margin_leaves_through_the_nearest_free_cell() -> None:
    cfg = pl.LocalPlannerConfig()
    world = _wall_world(cfg)
    start = np.array([7.7, 6.0])  # 0.3 m from the wall's face: inside the 0.6 m inflation
    path = world.path(start, np.array([18.0, 6.0]))
    assert len(path) > 2
    assert np.linalg.norm(path[1] - start) < 1.0  # the first hop is out of the margin
    seg = np.linspace(path[1:-1], path[2:], 5).reshape(-1, 2)  # the wavefront part
    lo, hi = np.array([8.0, 3.0]), np.array([11.0, 9.0])
    assert np.linalg.norm(seg - np.clip(seg, lo, hi), axis=1).min() >= 0.3


def test_with_a_live_range_scan_a_large_sigma_does_not_block_the_paper_world() -> None:
    """With 1 m of position sigma the map's boxes inflated by it close the gaps between the
    paper world's obstacles; a scan measures them from the true vehicle instead."""
    from mavswarm.onboard import range_fusion as rf

    s = load_scenario(ROOT / "missions" / "paper-2d.json")
    cfg = pl.LocalPlannerConfig()
    world = pl.PlannerWorld.from_scenario(s, cfg)
    b = world.boxes_ned_m
    width = np.radians(5.0)
    bearings = np.arange(72) * width
    rays = (bearings[:, None] + np.array([-1.0, 0.0, 1.0]) * width / 3).reshape(-1)
    rng = np.random.default_rng(0)
    pos, goal = np.array([12.5, 12.5, -5.0]), np.array([2.5, 14.5, -5.0])
    st = pl.PlannerState()
    flown = [pos]
    for _ in range(600):
        r, _ = rf.raycast_boxes(pos[:2], rays, b[:, 0, :2], b[:, 1, :2])
        r = r.reshape(72, 3).min(axis=1)
        pts = rf.range_points_ned(pos, np.where(r <= 20.0, r, np.inf), bearings)
        inp = pl.PlannerInputs(pos, np.zeros(3), 1.0, goal, pts, ())
        st, v, _ = pl.plan_step(st, inp, world, cfg, rng)
        pos = pos + v * cfg.dt_s
        flown.append(pos)
        if np.linalg.norm(pos - goal) < 0.3:
            break
    assert np.linalg.norm(pos - goal) < 0.3
    neu = np.array(flown)
    neu[:, 2] = 5.0
    assert not s.inside_obstacle(neu, margin_m=0.3).any()


@pytest.mark.parametrize("dims", [2, 3])
def test_advance_on_segments_equals_the_reference(dims: int) -> None:
    """The subgoal search on the per-path segment cache gives the reference's numbers
    exactly (random paths with repeated points, positions on and off the path)."""
    rng = np.random.default_rng(dims)
    for _ in range(300):
        n = int(rng.integers(2, 12))
        path = np.cumsum(rng.normal(0.0, 1.0, (n, dims)) * rng.integers(0, 2, (n, 1)), axis=0)
        segs = pl._segments(path)
        p = path[int(rng.integers(0, n))] + rng.normal(0.0, rng.choice([0.01, 1.0, 5.0]), dims)
        idx = int(rng.integers(0, n - 1))
        look = float(rng.uniform(0.0, 6.0))
        k, sub, off2 = pl._advance(path, idx, p, look)
        k2, sub2, off22 = pl._advance_segments(segs, idx, p.tolist(), dims, look)
        assert (k, off2) == (k2, off22)
        assert sub.tolist() == sub2.tolist()


def test_nearest_points_equal_the_direct_formula() -> None:
    """The map's nearest surface points (precomputed extents, the scan-plane cut) against
    clip + norm on the boxes written out."""
    rng = np.random.default_rng(4)
    for _ in range(100):
        k = int(rng.integers(0, 10))
        lo = rng.uniform(-10, 10, (k, 3))
        boxes = np.stack([lo, lo + rng.uniform(0.5, 8.0, (k, 3))], axis=1)
        dims = int(rng.choice([2, 3]))
        world = pl.PlannerWorld(dims, boxes, None, None, pl.LocalPlannerConfig())
        pos = rng.uniform(-12, 12, dims)
        down = float(rng.uniform(-10, 10)) if rng.uniform() < 0.7 else None
        r = float(rng.uniform(0.5, 10.0))
        b = boxes[:, :, :dims]
        if down is not None:
            b = b[~((boxes[:, 0, 2] < down - 0.5) & (boxes[:, 1, 2] > down + 0.5))]
        q = np.clip(pos[None, :], b[:, 0], b[:, 1]) if len(b) else np.zeros((0, dims))
        want = q[np.linalg.norm(q - pos[None, :], axis=1) <= r]
        np.testing.assert_array_equal(world.nearest_points(pos, r, down), want)


def test_prepare_computes_each_goal_field_once() -> None:
    s = load_scenario(ROOT / "missions" / "demo-4.json")
    world = pl.PlannerWorld.from_scenario(s)
    goals = np.column_stack([s.poi_array()[:, :2], np.full(len(s.pois), -10.0)])
    assert world.wavefront is not None
    cells = {tuple(c) for c in world.wavefront.grid.cell_of(goals[:, :2]).tolist()}
    assert world.prepare(goals) == len(cells)
    assert world.prepare(goals) == 0  # cached
    assert pl.PlannerWorld.empty().prepare(goals) == 0


def test_a_state_with_another_path_does_not_use_the_old_segment_cache() -> None:
    """``dataclasses.replace(state, path_m=...)`` keeps the cache field; plan_step must not
    follow the old path's segments then."""
    from dataclasses import replace

    cfg = pl.LocalPlannerConfig(use_safety_filter=False, noise=0.0)
    world = pl.PlannerWorld.empty(cfg)
    goal = np.array([10.0, 0.0, -5.0])
    inp = pl.PlannerInputs(np.array([0.0, 0.0, -5.0]), np.zeros(3), 0.1, goal, np.zeros((0, 3)))
    st, _, _ = pl.plan_step(pl.PlannerState(), inp, world, cfg, np.random.default_rng(0))
    # the same goal, a path with a dog-leg through (0, 2): the subgoal must lie on it
    bent = replace(
        st, path_m=np.array([[0.0, 0.0], [0.0, 2.0], [10.0, 2.0], [10.0, 0.0]]), path_index=0
    )
    _, _, info = pl.plan_step(bent, inp, world, cfg, np.random.default_rng(0))
    assert info.subgoal_ned_m.tolist() == [0.5, 2.0]


def test_a_longer_hold_widens_the_filter_margin() -> None:
    c = pl.LocalPlannerConfig(dt_s=0.1).safety_config()
    assert pl.held_config(c, 0.0) is c  # no measured interval: the config's tick
    assert pl.held_config(c, 0.05) is c  # never tighter than one tick
    held = pl.held_config(c, 0.6)
    assert held.dt_s == 0.6
    # a wall 2 m ahead: at the config's tick the drone may still approach, with the command
    # held 0.6 s the rows stop it further out
    world = pl.PlannerWorld.empty(pl.LocalPlannerConfig(dt_s=0.1))
    wall = np.array([[2.0, y, -10.0] for y in np.linspace(-2.0, 2.0, 21)])

    def towards_wall(hold_s: float) -> float:
        inputs = pl.PlannerInputs(
            pos_ned_m=np.array([0.0, 0.0, -10.0]),
            vel_ned_m_s=np.zeros(3),
            pos_sigma_m=0.1,
            goal_ned_m=np.array([6.0, 0.0, -10.0]),
            range_points_ned_m=wall,
            hold_s=hold_s,
        )
        _, v, _ = pl.plan_step(
            pl.PlannerState(),
            inputs,
            world,
            pl.LocalPlannerConfig(dt_s=0.1, noise=0.0),
            np.random.default_rng(0),
        )
        return float(v[0])

    assert towards_wall(0.6) < towards_wall(0.1) - 0.2


@pytest.mark.parametrize("offset_m", [0.0, 0.1])
def test_the_right_hand_rule_breaks_the_head_on_deadlock(offset_m: float) -> None:
    """Exactly (or nearly) head on, each filter takes out the approach and both hover; with
    the deadlock breaker both sidestep to the right and pass, separation kept."""
    starts = np.array([[0.0, 0.0, -5.0], [16.0, offset_m, -5.0]])
    goals = np.array([[16.0, offset_m, -5.0], [0.0, 0.0, -5.0]])
    if offset_m == 0.0:  # exactly head on, nothing else breaks the symmetry
        stuck = pl.LocalPlannerConfig(deadlock_turn_rad=0.0, noise=0.0)
        _, reached = fly(pl.PlannerWorld.empty(stuck), stuck, starts, goals, max_ticks=900)
        assert not reached.any()
    cfg = pl.LocalPlannerConfig(noise=0.0)
    traj, reached = fly(pl.PlannerWorld.empty(cfg), cfg, starts, goals, max_ticks=900)
    assert reached.all()
    assert min_separation(traj) >= cfg.min_separation_m
    # they passed on the right: drone 0 (flying north) went east of the line, drone 1 west
    k = int(np.argmin(np.linalg.norm(traj[:, 0, :2] - traj[:, 1, :2], axis=1)))
    assert traj[k, 0, 1] > traj[k, 1, 1]


def test_a_turned_command_is_reported() -> None:
    cfg = pl.LocalPlannerConfig(noise=0.0)
    world = pl.PlannerWorld.empty(cfg)
    nb = pl.Neighbour(2, np.array([2.5, 0.0, -5.0]), np.zeros(3), 0.3, 0.05)
    inp = pl.PlannerInputs(
        np.array([0.0, 0.0, -5.0]),
        np.zeros(3),
        0.3,
        np.array([16.0, 0.0, -5.0]),
        np.zeros((0, 3)),
        (nb,),
    )
    _, v, info = pl.plan_step(pl.PlannerState(), inp, world, cfg, np.random.default_rng(0))
    assert info.turned
    assert v[1] > 0.2  # to the right of north: east
    off = replace(cfg, deadlock_turn_rad=0.0)
    _, v_off, info_off = pl.plan_step(pl.PlannerState(), inp, world, off, np.random.default_rng(0))
    assert not info_off.turned
    assert abs(v_off[1]) < 0.05


def test_two_drones_crossing_along_a_box_face_sidestep_and_pass() -> None:
    """The 4-drone bench's stall: two drones crossing each other squeezed between a box and
    open space, each filter blocking the other. Without the rule neither arrives; with it
    (the turn kept for a few ticks) both do."""
    doc = {
        "name": "face",
        "dims": 2,
        "area": {"min": [0, 0], "max": [34, 28]},
        "obstacles": [{"type": "box", "min": [15, 15], "max": [17, 17]}],
        "vehicles": [{"system_id": 1, "spawn": [1, 4, 0], "autopilot": "ardupilot"}],
        "pois": [{"position": [12, 4], "priority": "low"}],
        "params": {"cruise_alt_m": 10.0},
    }
    s = parse_scenario(doc)
    starts = np.array([[13.5, 17.5, -10.0], [13.5, 14.6, -10.0]])
    goals = np.array([[12.0, 12.0, -10.0], [12.0, 20.0, -10.0]])
    off = pl.LocalPlannerConfig(deadlock_turn_rad=0.0, detour_after_s=0.0)
    _, reached = fly(pl.PlannerWorld.from_scenario(s, off), off, starts, goals, max_ticks=600)
    assert not reached.any()
    cfg = pl.LocalPlannerConfig()
    traj, reached = fly(
        pl.PlannerWorld.from_scenario(s, cfg), cfg, starts, goals, max_ticks=600, sigma_m=1.0
    )
    assert reached.all()
    assert min_separation(traj) >= cfg.min_separation_m


def test_a_jam_between_two_boxes_is_left_by_a_detour_around_the_neighbours() -> None:
    """The 4-drone bench's jam (vehicle positions 20 s into a flight): one drone flying
    north-east through the gap between two boxes, two coming back west through it. With
    sigma 1 m two of them hold each other off for good (75 s) without the jam breaker; with
    it each plans round the neighbours that jam it and all arrive, separation kept."""
    from mavswarm.planning.scenarios import swarm_world_doc

    s = parse_scenario(swarm_world_doc(4, 0))
    starts = np.array([[25.7, 4.2, -10], [14.5, 12.7, -10], [26.4, 12.1, -10], [19.5, 12.2, -10]])
    goals = np.array([[1.0, 4.0, -10], [20.0, 20.0, -10], [1.0, 12.0, -10], [1.0, 16.0, -10]])
    off = pl.LocalPlannerConfig(detour_after_s=0.0)
    _, reached = fly(
        pl.PlannerWorld.from_scenario(s, off), off, starts, goals, max_ticks=1500, sigma_m=1.0
    )
    assert not reached.all()
    cfg = pl.LocalPlannerConfig()
    traj, reached = fly(
        pl.PlannerWorld.from_scenario(s, cfg), cfg, starts, goals, max_ticks=1500, sigma_m=1.0
    )
    assert reached.all()
    assert min_separation(traj) >= cfg.min_separation_m


def test_detour_blocks_the_discs_and_refuses_a_covered_goal() -> None:
    """The detour route keeps out of the discs (leaving one it starts in by the nearest free
    cell) and is None when a disc covers the goal or without a map."""
    cfg = pl.LocalPlannerConfig()
    world = _wall_world(cfg)
    start, goal = np.array([2.0, 6.0]), np.array([18.0, 6.0])  # round the box (8-11, 3-9)
    usual = world.path(start, goal)
    blocker = usual[len(usual) // 2]
    det = world.detour(start, goal, blocker[None, :], np.array([1.5]))
    assert det is not None
    assert np.allclose(det[0], start)
    assert np.allclose(det[-1], goal)
    inner = det[1:-1]
    clear = np.linalg.norm(inner - blocker[None, :], axis=1)
    assert (clear > 1.5 - 0.5 * cfg.grid_resolution_m).all()
    # the other side of the box
    assert np.sign(det[len(det) // 2, 1] - 6.0) != np.sign(blocker[1] - 6.0)
    # from inside the disc: out by the nearest free cell, then round
    inside = world.detour(blocker, goal, blocker[None, :] + 0.3, np.array([1.5]))
    assert inside is not None
    assert np.allclose(inside[0], blocker)
    assert world.detour(start, goal, goal[None, :], np.array([1.0])) is None
    assert pl.PlannerWorld.empty(cfg).detour(start, goal, blocker[None, :], np.array([1.0])) is None
