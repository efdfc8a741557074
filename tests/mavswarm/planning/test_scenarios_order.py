"""Scenario generators, committed missions, PoI split/order and the lower bound."""

import itertools
from pathlib import Path

import numpy as np
import pytest

from mavswarm.planning.order import (
    lattice_planner,
    lower_bound_steps,
    optimal_orders,
    order_length_steps,
    split_and_order,
)
from mavswarm.planning.scenarios import paper_2d, paper_3d, scenario_document
from mavswarm.routing import held_karp, mst_weight
from mavswarm.scenario import load_scenario, parse_scenario

MISSIONS = Path(__file__).resolve().parents[3] / "missions"


@pytest.mark.parametrize(("name", "make"), [("paper-2d", paper_2d), ("paper-3d", paper_3d)])
def test_committed_missions_are_the_seed_0_worlds(name, make):
    m = load_scenario(MISSIONS / f"{name}.json")
    g = make(0)
    assert m.obstacles == g.obstacles
    assert m.pois == g.pois
    assert m.vehicles == g.vehicles
    assert m.param("fov_m", 0) == 2.0


@pytest.mark.parametrize("seed", range(5))
def test_worlds_follow_the_documented_construction(seed):
    for s in (paper_2d(seed), paper_3d(seed)):
        pts = s.poi_array()
        assert len(pts) == 25
        assert s.priority_array().sum() == 5
        assert len(s.obstacles) == 10
        assert not s.inside_obstacle(pts).any()
        spawns = s.spawn_array()
        assert not s.inside_obstacle(spawns, margin_m=0.5).any()
        assert np.linalg.norm(spawns[0] - spawns[1]) >= 2.0
        # round trip through the JSON format
        again = parse_scenario(scenario_document(s))
        assert again.pois == s.pois
        assert again.obstacles == s.obstacles
    s3 = paper_3d(seed)
    alts = s3.poi_array()[:, 2]
    assert ((alts >= 5) & (alts <= 10)).all()
    heights = s3.box_array()[:, 1, 2]
    assert ((heights >= 1) & (heights <= 10)).all()


def brute_path(d, first=None):
    n = len(d) - 1
    best = np.inf
    for perm in itertools.permutations(range(1, n + 1)):
        if first is not None:
            flags = [first[k - 1] for k in perm]
            if flags != sorted(flags, reverse=True):
                continue
        seq = (0, *perm)
        best = min(best, sum(d[a, b] for a, b in itertools.pairwise(seq)))
    return best


@pytest.mark.parametrize("seed", range(6))
def test_held_karp_is_exact(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 7))
    d = rng.integers(1, 20, size=(n + 1, n + 1)).astype(float)
    length, order = held_karp(d)
    assert length == pytest.approx(brute_path(d))
    assert sorted(order) == list(range(1, n + 1))
    assert sum(d[a, b] for a, b in itertools.pairwise((0, *order))) == pytest.approx(length)
    first = rng.random(n) < 0.4
    lc, oc = held_karp(d, first)
    assert sorted(oc) == list(range(1, n + 1))
    assert lc == pytest.approx(brute_path(d, list(first)))
    assert lc >= length - 1e-9
    assert mst_weight(d) <= brute_path(np.minimum(d, d.T)) + 1e-9


def test_split_order_and_bounds():
    s = paper_2d(4)
    groups = split_and_order(s)
    assert sorted(i for g in groups for i in g) == list(range(25))
    assert {len(g) for g in groups} == {12, 13}
    prio = s.priority_array()
    for g in groups:  # high priority first
        flags = [bool(prio[i]) for i in g]
        assert flags == sorted(flags, reverse=True)
    wf = lattice_planner(s)
    opt = optimal_orders(s, groups, wf)
    for g, o in zip(groups, opt, strict=True):
        assert sorted(g) == sorted(o)
    lb = lower_bound_steps(s, groups, wf)
    ol = order_length_steps(s, opt, wf)
    nn = order_length_steps(s, groups, wf)
    for a, b, c in zip(lb, ol, nn, strict=True):
        assert a <= b <= c
