"""The onboard improved planner (``navfield``) in a small kinematic loop (each command is
flown exactly for one control tick): it gets out of a U-shaped trap where the paper's field
stalls, its barrier pushes away from neighbours, its command stays inside the speed limit,
the safety filter is applied to it, head-on drones pass, and ``navfield.plan`` dispatches to it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mavswarm.onboard import navfield as nf
from mavswarm.onboard import planner as pl
from mavswarm.onboard import safety
from mavswarm.onboard.demo import _demo_parser
from mavswarm.onboard.fly import _fly_parser, loop_config
from mavswarm.scenario import load_scenario
from tests.mavswarm.onboard.stub_process import small_world

NAV = pl.LocalPlannerConfig(planner="navfield")


def _box(n0: float, e0: float, n1: float, e1: float) -> list[list[float]]:
    return [[n0, e0, -50.0], [n1, e1, 0.0]]


# a U open to the south, its base between the drone and the goal (docs/planning.md: the
# paper's attraction plus local repulsion has a minimum in front of the base)
U_BOXES = np.array([_box(18, 10, 19, 20), _box(10, 10, 19, 11), _box(10, 19, 19, 20)])
AREA = (np.array([0.0, 0.0, -30.0]), np.array([30.0, 30.0, 0.0]))
START = np.array([12.0, 15.0, -5.0])
GOAL = np.array([25.0, 15.0, -5.0])


def fly(
    world: pl.PlannerWorld,
    cfg: pl.LocalPlannerConfig,
    starts: np.ndarray,
    goals: np.ndarray,
    *,
    max_ticks: int,
    ranges: np.ndarray | None = None,
    sigma_m: float = 0.3,
) -> tuple[np.ndarray, np.ndarray, list[pl.PlanInfo]]:
    """(trajectories (T, N, 3), reached (N,), drone 0's infos): every drone plans for itself
    and sees the others as bus neighbours one tick old."""
    rng = np.random.default_rng(0)
    n = len(starts)
    pos = np.array(starts, dtype=float)
    vel = np.zeros_like(pos)
    states = [pl.PlannerState() for _ in range(n)]
    traj = [pos.copy()]
    reached = np.zeros(n, dtype=bool)
    infos: list[pl.PlanInfo] = []
    rp = np.zeros((0, 3)) if ranges is None else ranges
    for _ in range(max_ticks):
        new_vel = np.zeros_like(vel)
        for i in range(n):
            if reached[i]:
                continue
            nbs = tuple(
                pl.Neighbour(j + 1, pos[j].copy(), vel[j].copy(), sigma_m, cfg.dt_s)
                for j in range(n)
                if j != i
            )
            inp = pl.PlannerInputs(pos[i], vel[i], sigma_m, goals[i], rp, nbs)
            states[i], new_vel[i], info = nf.plan(states[i], inp, world, cfg, rng)
            if i == 0:
                infos.append(info)
        vel = new_vel
        pos = pos + vel * cfg.dt_s
        traj.append(pos.copy())
        reached |= np.linalg.norm(pos[:, :2] - goals[:, :2], axis=1) < 0.3
        if reached.all():
            break
    return np.array(traj), reached, infos


def box_clearance_m(points: np.ndarray, boxes: np.ndarray) -> float:
    """Smallest distance from the points (T, 2) to the boxes (K, 2, >=2), 0 inside one."""
    lo, hi = boxes[None, :, 0, :2], boxes[None, :, 1, :2]
    q = np.clip(points[:, None, :], lo, hi)
    return float(np.linalg.norm(points[:, None, :] - q, axis=2).min())


def test_reaches_the_goal_behind_a_u_trap_where_the_papers_field_stalls() -> None:
    world = pl.PlannerWorld(2, U_BOXES, *AREA, NAV)
    traj, reached, infos = fly(world, NAV, START[None], GOAL[None], max_ticks=600)
    assert reached.all(), traj[-1]
    assert box_clearance_m(traj[:, 0, :2], U_BOXES) > 0.3  # never near, let alone inside
    modes = {i.mode for i in infos if isinstance(i, nf.NavInfo)}
    assert "gradient" in modes
    assert "direct" in modes
    # the paper's field towards the goal (no wavefront subgoal), behind the same filter
    paper = pl.LocalPlannerConfig()
    no_wavefront = pl.PlannerWorld(2, U_BOXES, None, None, paper)
    traj_p, reached_p, _ = fly(no_wavefront, paper, START[None], GOAL[None], max_ticks=600)
    assert not reached_p.any()
    end = traj_p[-1, 0]
    assert 10.0 < end[0] < 18.0
    assert 11.0 < end[1] < 19.0
    assert np.linalg.norm(traj_p[-200:, 0, :2] - end[:2], axis=1).max() < 0.5  # stalled


def test_barrier_pushes_away_from_a_neighbour_in_range_only() -> None:
    cfg = pl.LocalPlannerConfig(planner="navfield", use_safety_filter=False)
    world = pl.PlannerWorld.empty(cfg)
    p = np.array([0.0, 0.0, -5.0])
    goal = np.array([10.0, 0.0, -5.0])
    rng = np.random.default_rng(0)

    def v_with(nb_east_m: float | None) -> np.ndarray:
        nbs: tuple[pl.Neighbour, ...] = ()
        if nb_east_m is not None:
            nbs = (pl.Neighbour(2, np.array([0.0, nb_east_m, -5.0]), np.zeros(3), 0.2, 0.0),)
        inp = pl.PlannerInputs(p, np.zeros(3), 0.2, goal, np.zeros((0, 3)), nbs)
        return nf.step(pl.PlannerState(), inp, world, cfg, rng)[1]

    alone = v_with(None)
    assert alone[1] == pytest.approx(0.0, abs=1e-9)
    assert alone[0] == pytest.approx(cfg.speed_m_s)
    near = v_with(2.0)  # inside the barrier's range, east of the drone
    assert near[1] < -0.2  # pushed west, away from it
    nearer = v_with(1.6)
    assert nearer[1] < near[1]  # harder the closer it is
    far = v_with(nf.DEFAULT.neighbour_barrier_range_m + 0.5)
    np.testing.assert_allclose(far, alone)


def test_unexplained_range_returns_repel_but_mapped_ones_do_not() -> None:
    cfg = pl.LocalPlannerConfig(planner="navfield", use_safety_filter=False)
    box = np.array([_box(4.0, 3.0, 6.0, 5.0)])
    world = pl.PlannerWorld(2, box, *AREA, cfg)
    p = np.array([5.0, 1.8, -5.0])
    goal = np.array([5.0 + 8.0, 1.8, -5.0])
    rng = np.random.default_rng(0)
    mapped = np.array([[5.0, 3.0, -5.0]])  # on the known box's face
    unknown = np.array([[5.0, 0.6, -5.0]])  # west of the drone, nothing on the map
    none = nf.step(
        pl.PlannerState(),
        pl.PlannerInputs(p, np.zeros(3), 0.2, goal, np.zeros((0, 3))),
        world,
        cfg,
        rng,
    )[1]
    with_mapped = nf.step(
        pl.PlannerState(), pl.PlannerInputs(p, np.zeros(3), 0.2, goal, mapped), world, cfg, rng
    )[1]
    with_unknown = nf.step(
        pl.PlannerState(), pl.PlannerInputs(p, np.zeros(3), 0.2, goal, unknown), world, cfg, rng
    )[1]
    np.testing.assert_allclose(with_mapped, none)
    assert with_unknown[1] > none[1] + 0.2  # pushed east, away from the return


def test_command_stays_inside_the_speed_limit() -> None:
    rng = np.random.default_rng(3)
    for use_filter in (False, True):
        cfg = pl.LocalPlannerConfig(planner="navfield", use_safety_filter=use_filter)
        world = pl.PlannerWorld(2, U_BOXES, *AREA, cfg)
        goals = [GOAL, START, np.array([14.0, 5.0, -5.0])]  # few goals: few wavefronts
        for k in range(120):
            p = np.array([*rng.uniform(-2.0, 32.0, 2), -5.0 + rng.normal(0.0, 3.0)])
            goal = goals[k % 3]
            nbs = tuple(
                pl.Neighbour(k + 2, p + rng.normal(0.0, 1.5, 3), rng.normal(0.0, 2.0, 3), 0.3, 0.1)
                for k in range(int(rng.integers(0, 5)))
            )
            rp = p + rng.normal(0.0, 1.5, (int(rng.integers(0, 6)), 3))
            inp = pl.PlannerInputs(p, np.zeros(3), float(rng.uniform(0.0, 1.0)), goal, rp, nbs)
            _, v, info = nf.step(pl.PlannerState(), inp, world, cfg, rng)
            assert np.all(np.isfinite(v))
            assert np.linalg.norm(v) <= pl.speed_limit_m_s(cfg) + 1e-9
            assert np.linalg.norm(info.v_desired_m_s[:2]) <= cfg.speed_m_s + 1e-9
            assert abs(v[2]) <= max(cfg.speed_m_s, cfg.climb_max_m_s) + 1e-9


def test_safety_filter_is_applied_to_the_command() -> None:
    p = np.array([0.0, 0.0, -5.0])
    goal = np.array([10.0, 0.0, -5.0])
    nb = pl.Neighbour(2, np.array([2.2, 0.0, -5.0]), np.array([-2.0, 0.0, 0.0]), 0.3, 0.1)
    inp = pl.PlannerInputs(p, np.zeros(3), 0.3, goal, np.zeros((0, 3)), (nb,))
    rng = np.random.default_rng(0)
    off = pl.LocalPlannerConfig(planner="navfield", use_safety_filter=False)
    world = pl.PlannerWorld.empty(off)
    _, v_off, info_off = nf.step(pl.PlannerState(), inp, world, off, rng)
    np.testing.assert_array_equal(v_off, info_off.v_desired_m_s)
    assert not info_off.filtered
    _, v_on, info_on = nf.step(pl.PlannerState(), inp, world, NAV, rng)
    assert info_on.filtered
    assert info_on.n_constraints >= 1
    # the filter's own rows, built independently: the command meets them, the wish does not
    A, b = safety.constraints(
        p[:2],
        0.3,
        nb.pos_ned_m[None, :2],
        nb.vel_ned_m_s[None, :2],
        np.array([0.3]),
        np.array([0.1]),
        np.zeros((0, 2)),
        np.zeros(0),
        NAV.safety_config(),
    )
    assert np.all(A @ v_on[:2] >= b - 1e-9)
    assert np.any(A @ info_on.v_desired_m_s[:2] < b - 1e-9)
    np.testing.assert_allclose(info_on.v_desired_m_s, info_off.v_desired_m_s)


def test_head_on_drones_pass_each_other_and_keep_the_separation() -> None:
    world = pl.PlannerWorld.empty(NAV)
    starts = np.array([[0.0, 0.0, -5.0], [16.0, 0.0, -5.0]])  # exactly head-on
    goals = np.array([[16.0, 0.0, -5.0], [0.0, 0.0, -5.0]])
    traj, reached, _ = fly(world, NAV, starts, goals, max_ticks=500)
    assert reached.all()
    sep = np.linalg.norm(traj[:, 0, :2] - traj[:, 1, :2], axis=1).min()
    assert sep >= NAV.min_separation_m


def test_stall_breaker_gets_round_an_obstacle_known_only_from_range_returns() -> None:
    # no map: the field is the straight line, a 4 m wall of returns blocks it
    world = pl.PlannerWorld.empty(NAV)
    wall = np.array([[8.0, e, -5.0] for e in np.arange(-2.0, 2.01, 0.25)])
    start, goal = np.array([[0.0, 0.3, -5.0]]), np.array([[16.0, 0.3, -5.0]])
    traj, reached, infos = fly(world, NAV, start, goal, max_ticks=900, ranges=wall)
    assert reached.all()
    assert any(isinstance(i, nf.NavInfo) and i.escaping for i in infos)
    assert np.linalg.norm(traj[:, 0, None, :2] - wall[None, :, :2], axis=2).min() > 0.5


def test_3d_world_goal_behind_a_box() -> None:
    cfg = pl.LocalPlannerConfig(planner="navfield")
    box = np.array([[[6.0, 2.0, -9.0], [8.0, 10.0, 0.0]]])  # 9 m tall, 8 m wide
    world = pl.PlannerWorld(3, box, np.array([0.0, 0.0, -14.0]), np.array([14.0, 12.0, 0.0]), cfg)
    start, goal = np.array([[2.0, 6.0, -5.0]]), np.array([[12.0, 6.0, -5.0]])
    traj, reached, _ = fly(world, cfg, start, goal, max_ticks=500)
    assert reached.all()
    inside = np.all((traj[:, 0] > box[0, 0]) & (traj[:, 0] < box[0, 1]), axis=1)
    assert not inside.any()


def test_plan_dispatches_on_the_planner_name() -> None:
    world = pl.PlannerWorld(2, U_BOXES, *AREA, NAV)
    inp = pl.PlannerInputs(START, np.zeros(3), 0.3, GOAL, np.zeros((0, 3)))
    st, v, info = nf.plan(pl.PlannerState(), inp, world, NAV, np.random.default_rng(0))
    st2, v2, info2 = nf.step(pl.PlannerState(), inp, world, NAV)
    assert isinstance(st, nf.NavState)
    assert isinstance(info, nf.NavInfo)
    np.testing.assert_array_equal(v, v2)
    assert (st.best_m, st.since_progress, st.stalls) == (st2.best_m, st2.since_progress, 0)
    assert info.mode == info2.mode == "gradient"
    rng = np.random.default_rng(0)
    _, _, pot = nf.plan(pl.PlannerState(), inp, world, pl.LocalPlannerConfig(), rng)
    assert not isinstance(pot, nf.NavInfo)
    with pytest.raises(ValueError, match="planner"):
        pl.LocalPlannerConfig(planner="lattice")  # type: ignore[arg-type]


def test_a_new_goal_starts_a_new_leg() -> None:
    world = pl.PlannerWorld.empty(NAV)
    stalled = nf.NavState(goal_m=np.array([5.0, 0.0]), best_m=1.0, since_progress=1000, stalls=3)
    inp = pl.PlannerInputs(
        np.zeros(3), np.zeros(3), 0.3, np.array([0.0, 5.0, 0.0]), np.zeros((0, 3))
    )
    st, _, info = nf.step(stalled, inp, world, NAV)
    assert isinstance(info, nf.NavInfo)
    assert not info.escaping
    assert st.stalls == 0
    assert st.since_progress == 0
    same_goal = pl.PlannerInputs(
        np.zeros(3), np.zeros(3), 0.3, np.array([5.0, 0.0, 0.0]), np.zeros((0, 3))
    )
    st, _, info = nf.step(stalled, same_goal, world, NAV)
    assert info.escaping
    assert st.stalls == 4


def test_fly_and_demo_cli_planner_option(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    path.write_text(json.dumps(small_world()))
    s = load_scenario(path)
    args = _fly_parser().parse_args([str(path), "--connect", "udpin:127.0.0.1:9"])
    assert loop_config(s, args).planner.planner == "potential"
    args = _fly_parser().parse_args(
        [str(path), "--connect", "udpin:127.0.0.1:9", "--planner", "navfield"]
    )
    assert loop_config(s, args).planner.planner == "navfield"
    with pytest.raises(SystemExit):
        _fly_parser().parse_args([str(path), "--connect", "x", "--planner", "lattice"])
    assert _demo_parser().parse_args([]).planner == "potential"
    assert _demo_parser().parse_args(["--planner", "navfield"]).planner == "navfield"


def test_neighbour_reach_bounds_where_a_neighbour_can_change_a_command() -> None:
    """Beyond ``neighbour_reach_m`` the safety filter's row for the neighbour holds for every
    velocity up to the speed limit (so leaving it out changes nothing), and the fields' terms
    (view, barrier) do not reach; inside, near the bound, some rows do bind."""
    cfg = pl.LocalPlannerConfig()
    rng = np.random.default_rng(7)
    binding_near_bound = 0
    for _ in range(400):
        sigma = float(rng.uniform(0.1, 3.0))
        nb_sigma = float(rng.uniform(0.1, 3.0))
        u = rng.normal(0, 2.0, 3)
        age = float(rng.uniform(0, 1.5))
        v_self = rng.normal(0, 2.0, 3)
        hold = float(rng.uniform(0.05, 1.0))
        lead = float(rng.uniform(0.0, 1.3))
        reach = nf.neighbour_reach_m(
            cfg,
            sigma,
            nb_sigma,
            float(np.linalg.norm(u)),
            age + lead,
            float(np.linalg.norm(v_self)) * lead,
            hold,
        )
        # the loop measures the horizontal distance: the 2D filter sees every altitude
        direction = np.array([*rng.normal(0, 1, 2), 0.0])
        direction /= np.linalg.norm(direction)
        for scale, outside in ((1.0 + 1e-6, True), (0.55, False)):
            p = np.zeros(3)
            q = direction * reach * scale
            # what the loop hands the filter: the ego at its lead point, the neighbour aged
            sf = pl.held_config(cfg.safety_config(), hold)
            A, b = safety.constraints(
                (p + v_self * lead)[:2],
                sigma,
                q[None, :2],
                u[None, :2],
                np.array([nb_sigma]),
                np.array([age + lead]),
                np.zeros((0, 2)),
                np.zeros(0),
                sf,
            )
            slack = b[0] <= -np.linalg.norm(A[0]) * sf.speed_max_m_s
            if outside:
                assert slack, (reach, sigma, nb_sigma, u, age, lead)
                assert reach * scale > cfg.fov_radius_m * np.sqrt(3)
            else:
                binding_near_bound += not slack
    assert binding_near_bound > 0  # the bound is not vacuous
