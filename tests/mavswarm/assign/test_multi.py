"""Several drones: plug-and-play replication and the min-makespan split."""

from __future__ import annotations

import numpy as np
import pytest

from mavswarm.assign import multi
from mavswarm.assign.env import GridSetting, random_instances
from mavswarm.assign.problem import Instance, order_cost
from mavswarm.assign.solvers import get_solver


@pytest.fixture(scope="module")
def ls():
    return get_solver("local-search")


def covers(inst: Instance, a: multi.Assignment) -> bool:
    return sorted(i for o in a.orders for i in o) == list(range(inst.n_pois))


@pytest.mark.parametrize("m", [2, 4])
def test_both_methods_cover_every_poi_once_and_respect_priority(m, ls):
    for inst in random_instances(2, GridSetting(5, 25, 5, m), 10 + m):
        for a in (multi.plug_and_play(inst, ls), multi.min_makespan(inst, ls)):
            assert len(a.orders) == m
            assert covers(inst, a)
            assert a.priority_respecting
            assert 0 < a.high_done <= a.makespan <= a.steps


def test_min_makespan_beats_one_drone_and_plug_and_play_on_average(ls):
    insts = random_instances(3, GridSetting(5, 25, 5, 2), 3)
    one = np.mean([order_cost(i, ls.solve(i.with_starts(i.starts_xy[:1]))).steps for i in insts])
    pnp = np.mean([multi.plug_and_play(i, ls).makespan for i in insts])
    mm = np.mean([multi.min_makespan(i, ls).makespan for i in insts])
    assert mm < one
    assert mm <= pnp


def test_plug_and_play_skips_poi_mapped_by_the_other_drone():
    # two drones at opposite ends of a line of PoI; each drone's own order visits all
    pois = np.array([[float(x), 0.0] for x in range(6)])
    inst = Instance(np.array([[0.0, 0.0], [5.0, 0.0]]), pois, np.zeros(6, bool), grid=6)
    a = multi.plug_and_play(inst, get_solver("nearest"))
    assert a.orders == ((0, 1, 2), (5, 4, 3))
    assert a.makespan == 2.0
    assert a.steps == 4.0


def test_evaluate_rejects_incomplete_orders():
    inst = random_instances(1, GridSetting(3, 4, 1, 2), 0)[0]
    with pytest.raises(ValueError, match="exactly once"):
        multi.evaluate(inst, [[0, 1], [2]])


def test_min_makespan_on_hundreds_of_poi_splits_and_covers():
    # issue 10: the two-drone split of 1,000 PoI gave no answer in 300 s (O(n^3) Python
    # scoring); 300 PoI here keep the test quick, the scoring is the same code
    rng = np.random.default_rng(5)
    pois = rng.uniform(0, 100, (300, 2))
    inst = Instance(np.array([[0.0, 0.0], [50.0, 50.0]]), pois, rng.random(300) < 0.2, grid=None)
    greedy = multi.evaluate(
        inst,
        multi._greedy_split(
            inst,
            np.sqrt(
                (
                    (
                        np.vstack([inst.starts_xy, pois])[:, None]
                        - np.vstack([inst.starts_xy, pois])[None]
                    )
                    ** 2
                ).sum(-1)
            ),
        ),
    )
    a = multi.min_makespan(inst, get_solver("nearest"))
    assert covers(inst, a)
    assert a.priority_respecting
    assert a.makespan < greedy.makespan
    assert all(len(o) > 50 for o in a.orders)  # both drones work
