"""The routing library on plain distance matrices: exactness, deltas, priority blocks."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mavswarm import routing


def symmetric(rng: np.random.Generator, n: int, grid: bool) -> np.ndarray:
    pts = rng.integers(0, 6, (n + 1, 2)).astype(float) if grid else rng.uniform(0, 10, (n + 1, 2))
    diff = np.abs(pts[:, None] - pts[None])
    return diff.max(-1) if grid else np.sqrt((diff**2).sum(-1))


def brute(dm: np.ndarray, high: np.ndarray) -> float:
    hi = [int(i) + 1 for i in np.nonzero(high)[0]]
    lo = [int(i) + 1 for i in np.nonzero(~high)[0]]
    return min(
        routing.path_cost(np.array([0, *a, *b]), dm)
        for a in itertools.permutations(hi)
        for b in itertools.permutations(lo)
    )


def respecting(high: np.ndarray, order: np.ndarray) -> bool:
    flags = high[order].tolist()
    return flags == sorted(flags, reverse=True)


@pytest.mark.parametrize("seed", range(8))
def test_priority_held_karp_is_exact_in_every_table_dtype(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 8))
    dm = symmetric(rng, n, grid=seed % 2 == 0)
    high = rng.random(n) < 0.4
    best = brute(dm, high)
    for dtype in (None, np.float64):
        order, steps = routing.priority_held_karp(dm, high, dtype=dtype)
        assert sorted(order.tolist()) == list(range(n))
        assert respecting(high, order)
        assert routing.path_cost(np.concatenate([[0], order + 1]), dm) == pytest.approx(best)
        assert steps == pytest.approx(best, rel=1e-6)


def test_priority_held_karp_pruned_by_a_bound_finds_the_same_optimum():
    rng = np.random.default_rng(4)
    dm = symmetric(rng, 16, grid=True)
    high = np.zeros(16, dtype=bool)
    high[:2] = True
    dense, steps = routing.priority_held_karp(dm, high, bound_above=None)
    bound = routing.path_cost(np.concatenate([[0], routing.nearest_neighbour(dm, high) + 1]), dm)
    pruned, _ = routing.priority_held_karp(dm, high, upper_bound=bound)
    assert routing.path_cost(np.concatenate([[0], pruned + 1]), dm) == steps
    assert respecting(high, pruned)
    assert respecting(high, dense)


def test_insertion_and_removal_deltas_match_the_recomputed_path_costs():
    rng = np.random.default_rng(7)
    dm = symmetric(rng, 9, grid=False)
    path = np.array([0, 4, 2, 7, 1], dtype=np.int64)
    nodes = np.array([3, 5, 9], dtype=np.int64)
    base = routing.path_cost(path, dm)
    add = routing.insertion_costs(path, nodes, dm)
    for r, x in enumerate(nodes):
        for q in range(len(path)):
            longer = np.insert(path, q + 1, x)
            assert add[r, q] == pytest.approx(routing.path_cost(longer, dm) - base)
    saved = routing.removal_savings(path, dm)
    for i in range(1, len(path)):
        assert saved[i - 1] == pytest.approx(base - routing.path_cost(np.delete(path, i), dm))


def test_priority_insertion_keeps_high_nodes_in_the_high_block():
    dm = symmetric(np.random.default_rng(2), 7, grid=True)
    path = np.array([0, 1, 2, 5, 6], dtype=np.int64)  # positions 1..2 high
    add, pos = routing.priority_insertion(path, np.array([3, 4]), dm, np.array([True, False]), 2)
    assert pos[0] <= 2 <= pos[1]
    assert np.isfinite(add).all()


@pytest.mark.parametrize("seed", range(4))
def test_heuristics_give_priority_respecting_permutations_not_below_the_optimum(seed):
    rng = np.random.default_rng(seed)
    dm = symmetric(rng, 7, grid=seed % 2 == 1)
    high = rng.random(7) < 0.5
    _, best = routing.priority_held_karp(dm, high, dtype=np.float64)
    for order in (routing.nearest_neighbour(dm, high), routing.local_search(dm, high)):
        assert sorted(order.tolist()) == list(range(7))
        assert respecting(high, order)
        assert routing.path_cost(np.concatenate([[0], order + 1]), dm) >= best - 1e-9


def test_two_opt_first_improvement_only_shortens_and_stays_inside_its_stretch():
    rng = np.random.default_rng(5)
    for _ in range(20):
        dm = symmetric(rng, 9, grid=False)
        path = [0, *rng.permutation(np.arange(1, 10)).tolist()]
        out = routing.two_opt_first_improvement(path, dm, 3, 7)
        assert out[:3] == path[:3]
        assert out[8:] == path[8:]
        assert sorted(out[3:8]) == sorted(path[3:8])
        assert routing.path_cost(np.array(out), dm) <= routing.path_cost(np.array(path), dm) + 1e-9


def test_held_karp_reports_unreachable_legs_and_empty_paths():
    assert routing.held_karp(np.zeros((1, 1))) == (0.0, [])
    d = np.ones((3, 3))
    d[0, 2] = -1
    assert routing.held_karp(d) == (float("inf"), [1, 2])


def test_mst_weight_bounds_the_shortest_open_path():
    for seed in range(5):
        dm = symmetric(np.random.default_rng(seed), 6, grid=False)
        assert routing.mst_weight(dm) <= brute(dm, np.zeros(6, dtype=bool)) + 1e-9
