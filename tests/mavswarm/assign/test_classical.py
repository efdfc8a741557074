"""Exact DP against brute force; the classical solvers respect priority."""

from __future__ import annotations

import numpy as np
import pytest

from mavswarm.assign import classical
from mavswarm.assign.env import GridSetting, random_instances
from mavswarm.assign.problem import Instance, order_cost
from mavswarm.routing import or_opt_move


def continuous(seed: int, n: int, n_high: int) -> Instance:
    rng = np.random.default_rng(seed)
    high = np.zeros(n, dtype=bool)
    high[:n_high] = True
    return Instance(rng.uniform(0, 10, (1, 2)), rng.uniform(0, 10, (n, 2)), high, None, 0.7)


@pytest.mark.parametrize("seed", range(12))
def test_exact_matches_brute_force_on_grids(seed):
    inst = random_instances(1, GridSetting(4, 7, seed % 4), seed)[0]
    exact = classical.exact_order(inst)
    bf = classical.brute_force_order(inst)
    assert order_cost(inst, exact).steps == order_cost(inst, bf).steps
    assert order_cost(inst, exact).priority_respecting
    assert sorted(exact.tolist()) == list(range(7))


@pytest.mark.parametrize("seed", range(6))
def test_exact_matches_brute_force_continuous(seed):
    inst = continuous(seed, 7, [0, 2, 3, 7, 1, 4][seed])
    ex = order_cost(inst, classical.exact_order(inst)).steps
    bf = order_cost(inst, classical.brute_force_order(inst)).steps
    assert ex == pytest.approx(bf, rel=1e-5)


def test_pruned_and_dense_dp_agree():
    for inst in random_instances(3, GridSetting(5, 18, 3), 11):
        tight = order_cost(inst, classical.exact_order(inst)).steps
        loose = order_cost(inst, classical.nearest_order(inst)).steps
        assert order_cost(inst, classical.exact_order(inst, upper_bound=loose)).steps == tight
        # an infeasible bound leaves the sparse DP empty: the dense DP answers
        assert order_cost(inst, classical.exact_order(inst, upper_bound=-1.0)).steps == tight
        assert tight <= loose


def test_exact_rejects_too_large_classes():
    inst = random_instances(1, GridSetting(10, 50, 10), 0)[0]
    with pytest.raises(ValueError, match="at most"):
        classical.exact_order(inst)


@pytest.mark.parametrize("solver", [classical.nearest_order, classical.local_search_order])
def test_heuristics_are_respecting_permutations_and_not_below_optimum(solver):
    for inst in random_instances(4, GridSetting(5, 12, 4), 5):
        o = solver(inst)
        assert sorted(o.tolist()) == list(range(12))
        c = order_cost(inst, o)
        assert c.priority_respecting
        assert c.steps >= order_cost(inst, classical.exact_order(inst)).steps


def test_local_search_improves_on_nearest_neighbour():
    insts = random_instances(6, GridSetting(6, 20, 4), 2)
    nn = sum(order_cost(i, classical.nearest_order(i)).steps for i in insts)
    ls = sum(order_cost(i, classical.local_search_order(i)).steps for i in insts)
    assert ls < nn


def _or_opt_reference(p, dm, lo, hi):
    """The first-improving or-opt move, written as plain loops (the vectorised one must
    pick the same move)."""
    base = float(dm[p[:-1], p[1:]].sum())
    for seg_len in (1, 2, 3):
        for i in range(lo, hi - seg_len + 2):
            seg = p[i : i + seg_len]
            rest = np.concatenate([p[:i], p[i + seg_len :]])
            for s in (seg, seg[::-1]):
                best, best_q = np.inf, -1
                for q in range(lo - 1, hi - seg_len + 1):
                    if q == i - 1:
                        continue
                    cand = np.concatenate([rest[: q + 1], s, rest[q + 1 :]])
                    c = float(dm[cand[:-1], cand[1:]].sum())
                    if c < best:
                        best, best_q = c, q
                if best_q >= 0 and best < base - 1e-9:
                    return np.concatenate([rest[: best_q + 1], s, rest[best_q + 1 :]]), True
    return p, False


def test_vectorised_or_opt_picks_the_reference_move():
    rng = np.random.default_rng(3)
    moved = 0
    for trial in range(300):
        n = int(rng.integers(2, 12))
        pts = (
            rng.integers(0, 6, (n + 1, 2)).astype(float)
            if trial % 2
            else rng.uniform(0, 10, (n + 1, 2))
        )
        diff = np.abs(pts[:, None] - pts[None])
        dm = diff.max(-1) if trial % 2 else np.sqrt((diff**2).sum(-1))
        p = np.concatenate([[0], rng.permutation(np.arange(1, n + 1))]).astype(np.int64)
        split = int(rng.integers(0, n + 1))
        for lo, hi in ((1, split), (split + 1, n)):
            if hi - lo < 1:
                continue
            want, ok_want = _or_opt_reference(p, dm, lo, hi)
            got, ok_got = or_opt_move(p, dm, lo, hi)
            assert ok_got == ok_want
            assert got.tolist() == want.tolist()
            moved += ok_got
    assert moved > 100
