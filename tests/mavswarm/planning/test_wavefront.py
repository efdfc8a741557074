"""Wavefront distances against a brute-force BFS; unreachable goals; re-planning."""

import itertools
from collections import deque

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mavswarm.planning.wavefront import (
    Grid,
    WavefrontPlanner,
    distance_transform,
    grid_from_boxes,
    next_hop,
    paper_values,
)


def brute_force(blocked, goal):
    """Plain queue BFS, neighbours by explicit coordinate loops."""
    dist = np.full(blocked.shape, -1)
    if blocked[goal]:
        return dist
    dist[goal] = 0
    q = deque([goal])
    deltas = [d for d in itertools.product((-1, 0, 1), repeat=blocked.ndim) if any(d)]
    while q:
        c = q.popleft()
        for d in deltas:
            nb = tuple(a + b for a, b in zip(c, d, strict=True))
            if (
                all(0 <= v < n for v, n in zip(nb, blocked.shape, strict=True))
                and not blocked[nb]
                and dist[nb] < 0
            ):
                dist[nb] = dist[c] + 1
                q.append(nb)
    return dist


@st.composite
def grids(draw):
    dims = draw(st.sampled_from([2, 3]))
    shape = tuple(draw(st.integers(1, 9 if dims == 2 else 4)) for _ in range(dims))
    cells = int(np.prod(shape))
    flat = draw(st.lists(st.booleans(), min_size=cells, max_size=cells))
    blocked = np.array(flat, dtype=bool).reshape(shape)
    goal = tuple(draw(st.integers(0, n - 1)) for n in shape)
    return blocked, goal


@settings(max_examples=150, deadline=None)
@given(grids())
def test_distance_transform_matches_brute_force(case):
    blocked, goal = case
    d = distance_transform(blocked, goal)
    np.testing.assert_array_equal(d, brute_force(blocked, goal))
    # the lowest-neighbour walk from any reachable cell takes exactly dist steps
    hop = next_hop(d)
    flat_d = d.ravel()
    for start in np.nonzero(flat_d > 0)[0][:5]:
        cell, n = int(start), 0
        while flat_d[cell] > 0:
            nxt = int(hop.ravel()[cell])
            a = np.array(np.unravel_index(cell, d.shape))
            b = np.array(np.unravel_index(nxt, d.shape))
            assert np.abs(a - b).max() == 1
            assert flat_d[nxt] == flat_d[cell] - 1
            cell, n = nxt, n + 1
        assert n == flat_d[start]


def test_paper_numbering():
    blocked = np.zeros((3, 4), dtype=bool)
    blocked[1, 1] = True
    v = paper_values(distance_transform(blocked, (0, 0)), blocked)
    assert v[0, 0] == 2
    assert v[1, 1] == 1
    assert v[0, 1] == 3
    assert v[2, 3] == 5


def test_unreachable_goal_is_a_clear_result():
    # a wall splits the 2D world in two
    g = grid_from_boxes((0, 0), (10, 10), np.array([[[4, 0], [5, 10]]]), dims=2)
    p = WavefrontPlanner(g)
    r = p.plan((1.5, 1.5), (8.5, 8.5))
    assert not r.reachable
    assert r.steps == -1
    assert len(r.cells) == 0
    # a goal inside an obstacle: every distance is -1
    assert (distance_transform(g.blocked, (4, 3)) == -1).all()


def test_plan_and_replan_after_map_change():
    g = grid_from_boxes((0, 0), (10, 10), np.zeros((0, 2, 2)), dims=2)
    p = WavefrontPlanner(g)
    assert p.plan((0.5, 4.5), (9.5, 4.5)).steps == 9
    wall = np.array([[[5, 0], [6, 9]]])  # leaves a gap at the top row
    p.update_map(grid_from_boxes((0, 0), (10, 10), wall, dims=2))
    r = p.plan((0.5, 4.5), (9.5, 4.5))
    assert r.reachable
    assert r.steps > 9
    assert not p.grid.blocked[tuple(r.cells.T)].any()
    np.testing.assert_allclose(r.waypoints_m[0], [0.5, 4.5])
    np.testing.assert_allclose(r.waypoints_m[-1], [9.5, 4.5])


def test_resolution_and_touching_boxes():
    box = np.array([[[2.0, 2.0], [3.0, 3.0]]])
    g1 = grid_from_boxes((0, 0), (10, 10), box, resolution_m=1.0, dims=2)
    assert g1.blocked.shape == (10, 10)
    assert g1.blocked.sum() == 1  # touching the neighbouring cells does not block them
    g2 = grid_from_boxes((0, 0), (10, 10), box, resolution_m=0.5, dims=2)
    assert g2.blocked.shape == (20, 20)
    assert g2.blocked.sum() == 4
    g3 = grid_from_boxes((0, 0, 0), (4, 4, 4), np.array([[[0, 0, 0], [1, 1, 2]]]), dims=3)
    assert g3.blocked.sum() == 2
    # 26-connected: a 3D diagonal is one step
    p = WavefrontPlanner(grid_from_boxes((0, 0, 0), (4, 4, 4), np.zeros((0, 2, 3)), dims=3))
    assert p.plan((0.5, 0.5, 0.5), (3.5, 3.5, 3.5)).steps == 3


def test_no_corner_cutting_keeps_clear_of_corners() -> None:
    blocked = np.zeros((3, 3), dtype=bool)
    blocked[1, 0] = True  # the diagonal (0,0)->(1,1) passes this cell's corner
    cut = distance_transform(blocked, (1, 1))
    safe = distance_transform(blocked, (1, 1), corner_cutting=False)
    assert cut[0, 0] == 1
    assert safe[0, 0] == 2  # around via (0, 1)
    assert safe[2, 2] == 1  # a diagonal with free axis-neighbours stays allowed
    hop = next_hop(safe, blocked)
    assert np.unravel_index(int(hop[0, 0]), blocked.shape) == (0, 1)


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=30, deadline=None)
def test_no_corner_cutting_paths_never_touch_obstacles(seed: int) -> None:
    rng = np.random.default_rng(seed)
    blocked = rng.random((7, 7)) < 0.3
    blocked[0, 0] = blocked[6, 6] = False
    planner = WavefrontPlanner(Grid(blocked, (0.0, 0.0), 1.0), corner_cutting=False)
    plan = planner.plan((0.5, 0.5), (6.5, 6.5))
    if not plan.reachable:
        return
    boxes = np.array(
        [[[i, j], [i + 1, j + 1]] for i, j in zip(*np.nonzero(blocked), strict=True)], dtype=float
    )
    w = plan.waypoints_m
    for a, b in itertools.pairwise(w):
        # axis moves pass obstacle faces 0.5 cell away, diagonals past free corners ~0.71:
        # no point of any segment lies inside a box inflated by 0.49
        lo, hi = boxes[:, 0] - 0.49, boxes[:, 1] + 0.49
        for t in np.linspace(0.0, 1.0, 11):
            p = a + t * (b - a)
            assert not np.any(np.all((p > lo) & (p < hi), axis=1))
