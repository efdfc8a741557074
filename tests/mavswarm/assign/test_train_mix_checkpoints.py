"""The mixture-trained checkpoints load beside the shipped ones, their numpy fast path gives the
torch path's orders, every order is priority-respecting, and on continuous instances they beat
the checkpoints trained on the 5 x 5 grid alone."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mavswarm.assign.families import Family, family_instances
from mavswarm.assign.policies.base import make_batch, rollout
from mavswarm.assign.policies.fast import fast_decoder
from mavswarm.assign.problem import is_priority_respecting, order_cost
from mavswarm.assign.solvers import load_policy, shipped_checkpoint

torch.set_num_threads(1)
MIXED = {"transformer-mix": "transformer", "pointer-mix": "pointer"}


def arrays(family: Family, count: int, seed: int):
    insts = family_instances(family, count, seed)
    return (
        insts,
        np.stack([i.pois_xy for i in insts]),
        np.stack([i.high for i in insts]),
        np.stack([i.starts_xy[0] for i in insts]),
    )


@pytest.mark.parametrize("name", sorted(MIXED))
def test_mixture_checkpoint_loads_and_decodes_priority_respecting_orders(name: str) -> None:
    path = shipped_checkpoint(name)
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["policy"] == MIXED[name]
    assert meta["iterations"] > 0
    net = load_policy(MIXED[name], path)
    fast = fast_decoder(net)
    for family in (Family("c", 30, 6), Family("g", 40, 8, grid=9)):
        insts, pois, high, starts = arrays(family, 6, 5)
        with torch.inference_mode():
            orders = rollout(net, make_batch(pois, high, starts), greedy=True).orders.numpy()
        for k, inst in enumerate(insts):
            assert sorted(orders[k].tolist()) == list(range(inst.n_pois))
            assert is_priority_respecting(inst.high, orders[k])
            assert fast.greedy(pois[k], high[k], starts[k]).tolist() == orders[k].tolist()


@pytest.mark.parametrize("name", sorted(MIXED))
def test_mixture_checkpoint_beats_the_grid_only_one_on_continuous_instances(name: str) -> None:
    insts, pois, high, starts = arrays(Family("c", 20, 4), 40, 123)
    means = {}
    for label, path in ((name, shipped_checkpoint(name)), ("shipped", None)):
        net = load_policy(MIXED[name], path)
        with torch.inference_mode():
            orders = rollout(net, make_batch(pois, high, starts), greedy=True).orders.numpy()
        means[label] = np.mean([order_cost(i, o).steps for i, o in zip(insts, orders, strict=True)])
    assert means[name] < means["shipped"]
