"""The neural min-makespan decoder (several drones, one model) and its training loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mavswarm.assign import multi
from mavswarm.assign.families import Family, family_instances, multi_family
from mavswarm.assign.policies.makespan import (
    MakespanNet,
    decode,
    from_transformer,
    load_makespan,
    make_multi_batch,
    neural_makespan,
    neural_makespan_batch,
    split_orders,
)
from mavswarm.assign.problem import Instance, is_priority_respecting
from mavswarm.assign.solvers import shipped_checkpoint
from mavswarm.assign.train_makespan import MakespanConfig, train_makespan


def _net(seed: int = 0) -> MakespanNet:
    torch.manual_seed(seed)
    return MakespanNet(hidden=32, blocks=1, heads=4, ff=64).eval()


def _instances(m: int, n: int, count: int, seed: int, grid: int | None = None) -> list[Instance]:
    return family_instances(Family("t", n, max(1, n // 4), n_agents=m, grid=grid), count, seed)


def test_decode_shapes_and_clock_is_evaluate() -> None:
    insts = _instances(3, 10, 2, 1)
    mb = make_multi_batch(
        np.stack([i.pois_xy for i in insts]),
        np.stack([i.high for i in insts]),
        np.stack([i.starts_xy for i in insts]),
        None,
        1.0,
        augment=2,
    )
    with torch.no_grad():
        dec = decode(_net(), mb, greedy=False, samples=3)
    assert dec.pois.shape == (12, 10)
    assert dec.drones.shape == (12, 10)
    assert dec.logp.shape == (12,)
    assert dec.clock.shape == (12, 3)
    for row in range(12):
        inst = insts[row // 6]
        a = multi.evaluate(inst, split_orders(dec, row, 3))  # raises unless each PoI once
        assert a.makespan == pytest.approx(float(dec.makespan[row]), rel=1e-4)
        assert a.steps == pytest.approx(float(dec.total[row]), rel=1e-4)


@pytest.mark.parametrize("grid", [None, 8])
def test_every_poi_once_and_priority_respected(grid: int | None) -> None:
    net = _net(1)
    for inst in _instances(4, 16, 3, 2, grid):
        for kw in ({}, {"samples": 4, "augment": 8}, {"polish": "2opt"}, {"polish": "search"}):
            a = neural_makespan(inst, net, **kw)
            assert sorted(j for o in a.orders for j in o) == list(range(inst.n_pois))
            assert a.priority_respecting
            assert all(is_priority_respecting(inst.high, o) for o in a.orders if o)


def test_greedy_is_deterministic_and_polish_does_not_worsen() -> None:
    net = _net(2)
    inst = _instances(3, 20, 1, 3)[0]
    a, b = neural_makespan(inst, net, augment=8), neural_makespan(inst, net, augment=8)
    assert a.orders == b.orders
    assert neural_makespan(inst, net, augment=8, polish="2opt").makespan <= a.makespan + 1e-9
    assert neural_makespan(inst, net, augment=8, polish="search").makespan <= a.makespan + 1e-9
    batch = neural_makespan_batch([inst, inst], net, augment=8)
    assert batch[0].orders == a.orders == batch[1].orders


def test_a_training_update_changes_the_weights() -> None:
    net = _net(3)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    cfg = MakespanConfig(
        m_min=2, m_max=3, n_min=6, n_max=8, tokens=64, augment=2, iterations=2, val_drones=()
    )
    res = train_makespan(cfg, net)
    assert res.iterations == 2
    assert res.instances_seen > 0
    changed = [k for k, v in net.state_dict().items() if not torch.equal(v, before[k])]
    assert "logit_feat.weight" in changed
    assert "encoder.layers.0.linear1.weight" in changed


def test_start_from_the_single_drone_transformer() -> None:
    net = from_transformer(shipped_checkpoint("transformer-mix"), lead_prior=5.0)
    assert float(net.logit_feat.weight[0, 2].detach()) == 5.0
    assert float(net.ctx_others.weight.detach().abs().sum()) == 0.0


def test_checkpoint_beats_a_random_policy() -> None:
    net = load_makespan()
    insts = family_instances(multi_family(4, n_pois=30, n_high=6), 4, 7)
    trained = np.mean([neural_makespan(i, net).makespan for i in insts])
    uniform = load_makespan()
    uniform.clip = 0.0  # every logit 0: a uniformly random feasible decoding
    rand = np.mean(
        [neural_makespan(i, uniform, samples=1, seed=s).makespan for s, i in enumerate(insts)]
    )
    assert trained < 0.8 * rand
