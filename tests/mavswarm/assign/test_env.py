"""The paper's step environment against hand-computed episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavswarm.assign.env import (
    PAPER_SETTING,
    World,
    follow_orders,
    random_arrays,
    random_instances,
    reset,
    step,
)
from mavswarm.assign.problem import order_cost

N, NE, E, S, NW = 0, 1, 2, 4, 7
# 3 x 3 grid: A (1,1) high, B (2,2) low, C (0,2) high; drone at (0,0)
WORLD = World(np.array([[[1, 1], [2, 2], [0, 2]]]), np.array([[True, False, True]]), 3)
START = np.array([[0, 0]])


def test_hand_computed_episode():
    st = reset(WORLD, START)
    assert not st.mapped.any()
    rewards = []
    for a in (NE, NW, E, E, N):
        st, r = step(st, np.array([a]), WORLD)
        rewards.append(float(r[0]))
    # NE -> (1,1) maps A: 2*5 - dist((1,1), C=(0,2)) - 1
    assert rewards[0] == pytest.approx(10 - math.sqrt(2) - 1)
    assert rewards[1] == pytest.approx(10 - 0 - 1)  # NW -> (0,2) maps C, no high left
    assert rewards[2] == pytest.approx(-1)  # E -> (1,2)
    assert rewards[3] == pytest.approx(5 - 1)  # E -> (2,2) maps B (low)
    assert rewards[4] == 0.0  # done: no reward, no move
    assert st.done.all()
    assert st.pos.tolist() == [[2, 2]]


def test_moves_are_clipped_and_penalised_by_nearest_high():
    st, r = step(reset(WORLD, START), np.array([S]), WORLD)
    assert st.pos.tolist() == [[0, 0]]
    assert float(r[0]) == pytest.approx(-math.sqrt(2) - 1)


def test_start_cell_is_mapped_at_reset():
    st = reset(WORLD, np.array([[1, 1]]))
    assert st.mapped.tolist() == [[True, False, False]]


def test_follow_order_matches_hand_episode_and_order_steps():
    ret, steps = follow_orders(WORLD, START, np.array([[0, 2, 1]]))
    assert float(ret[0]) == pytest.approx((10 - math.sqrt(2) - 1) + 9 - 1 + 4)
    assert int(steps[0]) == 4


def test_follow_order_never_needs_more_steps_than_the_order_objective():
    insts = random_instances(20, PAPER_SETTING, 3)
    world = World(
        np.stack([i.pois_xy for i in insts]).astype(np.int64), np.stack([i.high for i in insts]), 5
    )
    starts = np.stack([i.starts_xy[0] for i in insts]).astype(np.int64)
    rng = np.random.default_rng(0)
    orders = np.stack([rng.permutation(25) for _ in insts])
    _, steps = follow_orders(world, starts, orders)
    obj = [order_cost(i, o).steps for i, o in zip(insts, orders, strict=True)]
    assert (steps <= np.array(obj)).all()


def test_generators_are_seeded_and_well_formed():
    a = random_instances(5, PAPER_SETTING, 7)
    b = random_instances(5, PAPER_SETTING, 7)
    assert all(x.to_dict() == y.to_dict() for x, y in zip(a, b, strict=True))
    for inst in a:
        cells = {tuple(p) for p in inst.pois_xy.astype(int).tolist()}
        assert len(cells) == 25
        assert int(inst.high.sum()) == 5
    pois, high, starts = random_arrays(8, PAPER_SETTING, np.random.default_rng(1))
    assert pois.shape == (8, 25, 2)
    assert (high.sum(1) == 5).all()
    assert starts.shape == (8, 2)
