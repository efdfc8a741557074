"""OR-Tools as the best-known reference: optimal on small instances, priority-respecting."""

from __future__ import annotations

import itertools
import sys

import numpy as np
import pytest

from mavswarm.assign import classical, ortools_ref
from mavswarm.assign.multi import evaluate, ortools_makespan
from mavswarm.assign.problem import Instance, order_cost


def continuous(seed: int, n_pois: int, n_high: int, n_agents: int = 1) -> Instance:
    rng = np.random.default_rng(seed)
    pois = rng.uniform(0.0, 100.0, (n_pois, 2))
    high = np.zeros(n_pois, dtype=bool)
    high[rng.choice(n_pois, n_high, replace=False)] = True
    starts = rng.uniform(0.0, 100.0, (n_agents, 2))
    return Instance(starts, pois, high, grid=None, step=5.0)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_single_drone_order_is_the_exact_optimum_on_small_instances(seed: int) -> None:
    inst = continuous(seed, n_pois=9, n_high=3)
    got = ortools_ref.ortools_order(inst, time_limit_s=0.3)
    best = order_cost(inst, classical.exact_order(inst))
    cost = order_cost(inst, got)
    assert sorted(got.tolist()) == list(range(inst.n_pois))
    assert cost.priority_respecting
    assert cost.steps == pytest.approx(best.steps, rel=1e-3)  # integer costs: 1e-3 step units


def test_the_classical_solver_name_runs_it() -> None:
    inst = continuous(4, n_pois=8, n_high=2)
    order = classical.ClassicalSolver("ortools").solve(inst)
    assert order_cost(inst, order).priority_respecting
    assert classical.ortools_available()


def brute_force_makespan(inst: Instance) -> float:
    """Every split of the PoI among the drones, each part ordered optimally."""
    best = np.inf
    for owners in itertools.product(range(inst.n_agents), repeat=inst.n_pois):
        parts = [[i for i in range(inst.n_pois) if owners[i] == d] for d in range(inst.n_agents)]
        span = 0.0
        for d, part in enumerate(parts):
            if part:
                sub = inst.subset(part, start=d)
                span = max(span, order_cost(sub, classical.exact_order(sub)).steps)
        best = min(best, span)
    return float(best)


def test_min_makespan_is_optimal_on_most_tiny_instances() -> None:
    """The routing solver's span objective is its weak side (docs/assign.md): on tiny
    instances it misses the optimum now and then, never by being below it."""
    hits = 0
    for seed in range(12):
        inst = continuous(100 + seed, n_pois=7, n_high=2, n_agents=2)
        got = ortools_makespan(inst, time_limit_s=0.2)
        best = brute_force_makespan(inst)
        assert got.priority_respecting
        assert sorted(i for o in got.orders for i in o) == list(range(inst.n_pois))
        assert got.makespan >= best - 1e-9
        hits += got.makespan <= best * (1 + 1e-3)
    assert hits >= 8


def test_makespan_orders_keep_high_before_low_on_every_drone() -> None:
    inst = continuous(7, n_pois=30, n_high=8, n_agents=4)
    got = ortools_makespan(inst, time_limit_s=0.5)
    again = evaluate(inst, got.orders)
    assert again.priority_respecting
    assert again.makespan == got.makespan
    for d, order in enumerate(got.orders):
        hi = inst.high[list(order)] if order else np.zeros(0, bool)
        assert not (hi[1:] & ~hi[:-1]).any(), f"drone {d}: a high PoI after a low one"


def test_empty_instance_and_missing_package_are_clear(monkeypatch: pytest.MonkeyPatch) -> None:
    empty = Instance(np.zeros((2, 2)), np.zeros((0, 2)), np.zeros(0, bool), grid=None)
    assert ortools_makespan(empty).orders == ((), ())
    assert ortools_ref.ortools_order(empty.subset([])).size == 0
    for name in ("ortools.constraint_solver", "ortools.constraint_solver.pywrapcp"):
        monkeypatch.setitem(sys.modules, name, None)  # the import fails
    assert not ortools_ref.ortools_available()
    with pytest.raises(ortools_ref.OrToolsUnavailable, match=r"mavswarm\[ortools\]"):
        ortools_ref.ortools_order(continuous(8, 5, 1))
