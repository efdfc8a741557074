"""The improved planner: guaranteed separation, no obstacle collisions, near the bound."""

import numpy as np
import pytest

from mavswarm.planning.improved import ImprovedConfig
from mavswarm.planning.kinematic import SimConfig, simulate
from mavswarm.planning.order import optimal_orders, order_length_steps, split_and_order
from mavswarm.planning.potential import PFConfig
from mavswarm.planning.scenarios import WorldOptions, paper_2d, paper_3d
from mavswarm.scenario import parse_scenario


@pytest.mark.parametrize(("make", "seed"), [(paper_2d, 0), (paper_2d, 5), (paper_3d, 2)])
def test_keeps_separation_and_avoids_obstacles(make, seed):
    s = make(seed)
    orders = optimal_orders(s, split_and_order(s))
    cfg = ImprovedConfig(dims=s.dims)
    res = simulate(s, cfg, orders)
    assert res.complete
    assert res.obstacle_collisions == 0
    assert res.drone_collisions == 0
    assert res.min_separation_m >= cfg.safe_sep_m - 1e-9
    assert res.total_steps <= 1.3 * sum(order_length_steps(s, orders))


@pytest.mark.parametrize(("make", "seed"), [(paper_2d, 0), (paper_3d, 0), (paper_3d, 4)])
def test_hybrid_mode_is_safe_and_completes(make, seed):
    opt = WorldOptions(spawn_jitter_m=0.45)  # off-lattice start: the nominal field leaves it
    s = make(seed, opt)
    orders = optimal_orders(s, split_and_order(s))
    nominal = PFConfig(loss="huber", adaptive=(1.0, 1.0), dims=s.dims)
    cfg = ImprovedConfig(dims=s.dims, nominal=nominal)
    res = simulate(s, cfg, orders, seed=seed, cfg=SimConfig(max_ticks=600))
    assert res.complete
    assert res.obstacle_collisions == 0
    assert res.min_separation_m >= cfg.safe_sep_m - 1e-9
    # the paper's field alone crosses obstacles in these worlds
    plain = simulate(s, nominal, orders, seed=seed, cfg=SimConfig(max_ticks=600))
    assert plain.obstacle_collisions > 0


def test_four_drones_in_a_crowded_world_keep_separation():
    opt = WorldOptions(n_drones=4, n_obstacles=20)
    s = paper_2d(11, opt)
    orders = optimal_orders(s, split_and_order(s))
    res = simulate(s, ImprovedConfig(safe_sep_m=1.5), orders, cfg=SimConfig(max_ticks=600))
    assert res.obstacle_collisions == 0
    assert res.min_separation_m >= 1.5 - 1e-9
    assert res.complete


def test_head_on_swap_resolves_without_contact():
    s = parse_scenario(
        {
            "dims": 2,
            "area": {"min": [0, 0], "max": [14, 14]},
            "vehicles": [{"spawn": [0.5, 5.5]}, {"spawn": [12.5, 5.5]}],
            "pois": [{"position": [11.5, 5.5]}, {"position": [1.5, 5.5]}],
        }
    )
    res = simulate(s, ImprovedConfig(), [[0], [1]], cfg=SimConfig(record=True))
    assert res.complete
    assert res.min_separation_m >= 1.0 - 1e-9
    assert res.trajectory is not None
    d = np.linalg.norm(res.trajectory[:, 0] - res.trajectory[:, 1], axis=1)
    assert d.min() >= 1.0 - 1e-9
