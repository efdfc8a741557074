"""Orders and costs of the classical solvers, the multi-drone split and the planning order on
seeded instances, pinned: moving the routing code must not change a single one of them.

The expected values were produced by the code before the routing library existed
(``mavswarm/assign/classical.py`` and the Held-Karp / 2-opt of ``mavswarm/planning/order.py``);
a change here is a change of behaviour, not a refactoring.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from mavswarm import routing
from mavswarm.assign import classical, multi
from mavswarm.assign.classical import ClassicalSolver
from mavswarm.assign.env import GridSetting, random_instances
from mavswarm.assign.problem import Instance, order_cost
from mavswarm.planning import order
from mavswarm.planning.scenarios import paper_2d, paper_3d


def continuous(seed: int, n: int, n_high: int) -> Instance:
    rng = np.random.default_rng(seed)
    high = np.zeros(n, dtype=bool)
    high[:n_high] = True
    return Instance(rng.uniform(0, 10, (1, 2)), rng.uniform(0, 10, (n, 2)), high, None, 0.7)


def single_instances() -> list[Instance]:
    # grids (int16 DP), a low class of 15 (> 12: the pruned DP with a local-search bound),
    # continuous instances (float32 DP)
    return [
        *random_instances(2, GridSetting(5, 14, 4), 7),
        *random_instances(1, GridSetting(5, 18, 3), 11),
        continuous(3, 12, 3),
        continuous(4, 15, 2),
    ]


SINGLE = {
    "exact": (
        [
            [8, 4, 11, 12, 7, 6, 0, 13, 2, 9, 5, 10, 3, 1],
            [6, 7, 1, 3, 11, 13, 9, 10, 8, 12, 5, 2, 4, 0],
            [17, 13, 9, 10, 1, 3, 16, 7, 14, 15, 12, 0, 5, 4, 11, 8, 6, 2],
            [1, 2, 0, 6, 11, 8, 3, 10, 4, 5, 7, 9],
            [0, 1, 11, 14, 5, 12, 9, 7, 3, 4, 6, 2, 10, 13, 8],
        ],
        [20.0, 18.0, 20.0, 55.556209817, 54.381230415],
    ),
    "nearest": (
        [
            [11, 12, 4, 8, 0, 5, 9, 2, 13, 6, 7, 3, 1, 10],
            [6, 1, 7, 3, 0, 2, 4, 5, 8, 10, 9, 11, 13, 12],
            [17, 9, 13, 10, 1, 3, 7, 14, 12, 0, 5, 4, 8, 2, 6, 11, 15, 16],
            [1, 2, 0, 11, 8, 3, 10, 4, 5, 7, 9, 6],
            [1, 0, 2, 10, 13, 11, 14, 5, 12, 9, 7, 3, 4, 6, 8],
        ],
        [23.0, 22.0, 23.0, 56.211192129, 60.489608194],
    ),
    "local-search": (
        [
            [11, 12, 4, 8, 6, 7, 3, 1, 10, 5, 9, 2, 13, 0],
            [3, 6, 7, 1, 9, 13, 11, 10, 8, 0, 4, 2, 5, 12],
            [17, 13, 9, 10, 1, 3, 16, 7, 14, 15, 0, 12, 5, 4, 8, 11, 2, 6],
            [1, 2, 0, 6, 11, 8, 3, 10, 4, 5, 7, 9],
            [1, 0, 2, 10, 13, 8, 11, 14, 5, 12, 9, 7, 3, 4, 6],
        ],
        [21.0, 18.0, 20.0, 55.556209817, 54.964256294],
    ),
}


@pytest.mark.parametrize("name", sorted(SINGLE))
def test_classical_solvers_give_the_pinned_orders(name):
    fn = {
        "exact": classical.exact_order,
        "nearest": classical.nearest_order,
        "local-search": classical.local_search_order,
    }[name]
    want_orders, want_steps = SINGLE[name]
    for inst, want, steps in zip(single_instances(), want_orders, want_steps, strict=True):
        got = fn(inst)
        assert got.tolist() == want
        assert round(order_cost(inst, got).steps, 9) == steps
        assert ClassicalSolver(name).solve(inst).tolist() == want


def test_min_makespan_and_plug_and_play_give_the_pinned_assignments():
    inst = random_instances(1, GridSetting(6, 30, 6, 3), 21)[0]
    assert multi.min_makespan(inst, ClassicalSolver("local-search")).to_dict() == {
        "orders": [
            [12, 1, 16, 22, 25, 15, 2, 21, 13, 8],
            [23, 3, 7, 10, 27, 9, 24, 4, 0, 14],
            [17, 19, 18, 6, 20, 29, 11, 28, 5, 26],
        ],
        "steps": 34.0,
        "high_done": 4.0,
        "makespan": 12.0,
        "priority_respecting": True,
    }
    assert multi.plug_and_play(inst, ClassicalSolver("nearest")).to_dict() == {
        "orders": [
            [12, 1, 23, 22, 18, 3, 6, 7, 10, 11, 27, 26, 28, 29, 24],
            [],
            [17, 19, 16, 2, 15, 5, 0, 4, 9, 14, 8, 13, 21, 25, 20],
        ],
        "steps": 74.0,
        "high_done": 3.0,
        "makespan": 24.0,
        "priority_respecting": True,
    }


def test_min_makespan_with_estimated_swaps_gives_the_pinned_assignment():
    # 75 x 75 swap pairs > exact_pairs: the estimated swap candidates are used
    inst = random_instances(1, GridSetting(20, 150, 20, 2), 5)[0]
    a = multi.min_makespan(inst, ClassicalSolver("nearest"))
    assert (a.steps, a.makespan, a.high_done) == (248.0, 124.0, 33.0)
    digest = hashlib.sha256(json.dumps([list(o) for o in a.orders]).encode()).hexdigest()
    assert digest[:16] == "92ff47e370e631bd"


HELD_KARP = [  # (any order), (high first), 2-opt of 1..n
    ((10.0, [3, 6, 2, 4, 5, 1]), (13.0, [3, 4, 5, 1, 6, 2]), [3, 6, 2, 4, 1, 5]),
    ((11.0, [5, 3, 2, 4, 1]), (11.0, [5, 3, 2, 4, 1]), [3, 4, 1, 5, 2]),
    ((12.0, [1, 4, 5, 8, 3, 6, 7, 2]), (16.0, [1, 3, 4, 5, 8, 6, 7, 2]), [1, 2, 5, 8, 3, 4, 6, 7]),
    ((9.0, [3, 2, 6, 1, 5, 4]), (9.0, [2, 1, 6, 3, 5, 4]), [5, 4, 6, 3, 2, 1]),
]


def test_planning_held_karp_and_two_opt_give_the_pinned_paths():
    # small integer distances: many ties, so the tie-breaking is pinned too
    rng = np.random.default_rng(1)
    for free, prio, two in HELD_KARP:
        n = int(rng.integers(4, 9))
        d = rng.integers(1, 6, size=(n + 1, n + 1)).astype(float)
        first = rng.random(n) < 0.4
        assert routing.held_karp(d) == free
        assert routing.held_karp(d, first) == prio
        assert routing.two_opt_first_improvement(list(range(n + 1)), d, 1, n)[1:] == two


PLANNING = {
    "paper_2d-0": (
        [
            [12, 6, 5, 0, 1, 2, 7, 11, 10, 15, 20, 21, 16],
            [13, 3, 23, 22, 17, 18, 19, 14, 9, 8, 4, 24],
        ],
        [
            [12, 6, 10, 16, 21, 20, 15, 11, 7, 2, 1, 0, 5],
            [23, 13, 3, 4, 8, 9, 14, 19, 24, 18, 17, 22],
        ],
        [
            [12, 6, 5, 0, 1, 2, 7, 11, 10, 15, 20, 21, 16],
            [13, 3, 23, 22, 17, 18, 24, 19, 14, 9, 8, 4],
        ],
        [50.0, 46.0],
        [50.0, 42.0],
    ),
    "paper_3d-1": (
        [
            [16, 7, 1, 6, 5, 0, 2, 12, 11, 10, 15, 20, 21],
            [13, 22, 23, 18, 17, 19, 14, 9, 8, 3, 4, 24],
        ],
        [
            [16, 7, 1, 2, 6, 10, 15, 21, 20, 12, 11, 5, 0],
            [22, 13, 8, 4, 3, 9, 14, 19, 24, 18, 17, 23],
        ],
        [
            [16, 7, 1, 0, 5, 6, 2, 12, 11, 10, 15, 20, 21],
            [13, 22, 17, 18, 24, 23, 19, 14, 9, 8, 3, 4],
        ],
        [53.0, 49.0],
        [53.0, 49.0],
    ),
}


@pytest.mark.parametrize("key", sorted(PLANNING))
def test_planning_split_orders_and_bounds_are_pinned(key):
    make = {"paper_2d": paper_2d, "paper_3d": paper_3d}[key.split("-")[0]]
    s = make(int(key.split("-")[1]))
    split, exact, two_opt, bound, bound_mst = PLANNING[key]
    wf = order.lattice_planner(s)
    groups = order.split_and_order(s)
    assert groups == split
    assert order.optimal_orders(s, groups, wf) == exact  # Held-Karp (<= 14 PoI a drone)
    assert order.optimal_orders(s, groups, wf, exact_max=5) == two_opt  # 2-opt per class
    assert order.lower_bound_steps(s, groups, wf) == bound  # Held-Karp, priorities ignored
    assert order.lower_bound_steps(s, groups, wf, exact_max=5) == bound_mst  # MST
