"""The kinematic simulation: collision counting on constructed cases, honest mapping."""

import numpy as np
import pytest

from mavswarm.planning.kinematic import SimConfig, WavefrontSpec, simulate
from mavswarm.planning.order import optimal_orders, split_and_order
from mavswarm.planning.potential import PFConfig
from mavswarm.planning.scenarios import paper_2d, paper_3d
from mavswarm.scenario import parse_scenario


def world(vehicles, pois, boxes=()):
    return parse_scenario(
        {
            "dims": 2,
            "area": {"min": [0, 0], "max": [14, 14]},
            "obstacles": [{"type": "box", "min": list(lo), "max": list(hi)} for lo, hi in boxes],
            "vehicles": [{"spawn": list(v)} for v in vehicles],
            "pois": [{"position": list(p)} for p in pois],
        }
    )


def test_drone_flying_through_an_obstacle_counts_one_collision():
    # Huber delta = 1 heads straight along y = 2.5; the surface repulsion has no sideways
    # component, so the drone crosses the box [4, 5] x [2, 3] in one tick.
    s = world([(0.5, 2.5)], [(8.5, 2.5)], [((4, 2), (5, 3))])
    res = simulate(s, PFConfig(loss="huber", noise_m=0.0), [[0]], cfg=SimConfig(record=True))
    assert res.complete
    assert res.obstacle_collisions == 1
    # the wavefront planner goes around (touching the box corner is not a collision)
    wf = simulate(s, WavefrontSpec(), [[0]])
    assert wf.complete
    assert wf.obstacle_collisions == 0
    assert wf.steps == [8]


def test_head_on_drones_count_one_drone_collision():
    s = world([(0.5, 5.5), (12.5, 5.5)], [(11.5, 5.5), (1.5, 5.5)])
    res = simulate(s, WavefrontSpec(), [[0], [1]])
    assert res.complete
    assert res.drone_collisions == 1
    assert res.min_separation_m == pytest.approx(0.0, abs=1e-9)
    assert res.obstacle_collisions == 0
    assert res.steps == [11, 11]
    assert res.total_steps == 22
    assert res.makespan == 11


def test_unreachable_poi_is_never_mapped_and_the_run_stops():
    walls = [((6, 6), (9, 7)), ((6, 8), (9, 9)), ((6, 6), (7, 9)), ((8, 6), (9, 9))]
    s = world([(0.5, 0.5)], [(2.5, 2.5), (7.5, 7.5)], walls)
    res = simulate(s, WavefrontSpec(), [[0, 1]], cfg=SimConfig(max_ticks=50))
    assert not res.complete
    assert res.makespan == 50
    assert [e.poi for e in res.events] == [0]
    assert res.steps == [-1]


@pytest.mark.parametrize("make", [paper_2d, paper_3d])
@pytest.mark.parametrize("spec", ["l1", "adaptive"])
def test_a_drone_never_reports_a_poi_it_did_not_reach(make, spec):
    s = make(1)
    orders = optimal_orders(s, split_and_order(s))
    dims = s.dims
    cfg = (
        PFConfig(loss="l1", dims=dims)
        if spec == "l1"
        else PFConfig(loss="huber", adaptive=(4.0, 1.0), dims=dims)
    )
    res = simulate(s, cfg, orders, seed=3, cfg=SimConfig(record=True, max_ticks=800))
    traj = res.trajectory
    assert traj is not None
    pois = s.poi_array()[:, :dims]
    seen = set()
    next_idx = [0] * len(orders)
    for e in res.events:
        assert np.linalg.norm(traj[e.tick, e.drone] - pois[e.poi]) < 0.5
        np.testing.assert_allclose(e.pos_m, traj[e.tick, e.drone])
        assert e.poi == orders[e.drone][next_idx[e.drone]]  # only its own current goal
        next_idx[e.drone] += 1
        assert e.poi not in seen
        seen.add(e.poi)
    assert len(seen) == (25 if res.complete else len(seen))


def test_dimension_mismatch_is_rejected():
    with pytest.raises(ValueError, match="3D"):
        simulate(paper_2d(0), PFConfig(dims=3), [[0]])
