"""The neural min-makespan decoder (several drones, one model) and its training loop."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from mavswarm.assign import multi
from mavswarm.assign.families import Family, family_instances, multi_family
from mavswarm.assign.policies.makespan import (
    MakespanNet,
    decode,
    from_transformer,
    instances_batch,
    load_makespan,
    make_multi_batch,
    neural_makespan,
    neural_makespan_batch,
    save_makespan,
    split_orders,
    teacher_tensor,
)
from mavswarm.assign.problem import Instance, is_priority_respecting
from mavswarm.assign.solvers import shipped_checkpoint
from mavswarm.assign.train_makespan import MakespanConfig, MakespanProgress, train_makespan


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


# ---------------------------------------------------------------------------------------------
# the per-drone rule, its stops, and imitation of the min-max local search


def _per_drone_net(seed: int = 0, stop_bias: float | None = None) -> MakespanNet:
    torch.manual_seed(seed)
    net = MakespanNet(hidden=32, blocks=1, heads=4, ff=64, per_drone=True).eval()
    if stop_bias is not None:
        with torch.no_grad():
            net.stop.bias.fill_(stop_bias)
    return net


@pytest.mark.parametrize("stop_bias", [None, 10.0, -10.0])
@pytest.mark.parametrize("m", [1, 2, 4])
def test_per_drone_rule_covers_every_poi_and_respects_priority(
    stop_bias: float | None, m: int
) -> None:
    net = _per_drone_net(1, stop_bias)
    insts = _instances(m, 12, 3, 4)
    mb = instances_batch(insts, augment=2)
    with torch.no_grad():
        dec = decode(net, mb, greedy=False, samples=3, generator=torch.Generator().manual_seed(0))
    assert dec.pois.shape[1] <= 12 + m - 1
    stops = 0
    for row in range(mb.size * 3):
        inst = insts[row // 6]
        orders = split_orders(dec, row, m)
        a = multi.evaluate(inst, orders)  # raises unless every PoI once
        assert a.priority_respecting
        assert a.makespan == pytest.approx(float(dec.makespan[row]), rel=1e-4)
        assert torch.isfinite(dec.logp[row])
        pois, drones = dec.pois[row].tolist(), dec.drones[row].tolist()
        for t, (j, d) in enumerate(zip(pois, drones, strict=True)):
            if j >= 0 or d < 0:
                continue
            stops += 1
            if stop_bias == -10.0:  # only the stop of a drone that has nothing left to take
                mine = [k for k, e in zip(pois[:t], drones[:t], strict=True) if e == d]
                assert mine
                assert not inst.high[mine[-1]]
                assert any(k >= 0 and inst.high[k] for k in pois[t:])
    if stop_bias == 10.0 and m > 1:
        assert stops > 0  # a drone that wants to stop does, and the others finish the job
    if m == 1:
        assert stops == 0


def test_per_drone_rule_lets_a_drone_fly_only_low_poi() -> None:
    """Two drones, the high PoI beside the first one: under the global rule the second drone
    must fly to a high PoI first; under the per-drone rule a forced decoding may leave them
    to the first drone and send the second to the low PoI beside it."""
    inst = Instance(
        np.array([[0.0, 0.0], [100.0, 0.0]]),
        np.array([[1.0, 0.0], [2.0, 0.0], [99.0, 0.0], [98.0, 0.0]]),
        np.array([True, True, False, False]),
        None,
        1.0,
    )
    routes = ((0, 1), (2, 3))
    net = _per_drone_net(2)
    dec = decode(net, instances_batch([inst]), greedy=True, teacher=teacher_tensor([routes], 4))
    assert tuple(tuple(o) for o in split_orders(dec, 0, 2)) == routes
    assert float(dec.makespan[0]) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="per-drone rule"):  # a high PoI after a low one
        decode(
            net,
            instances_batch([inst]),
            greedy=True,
            teacher=teacher_tensor([((0,), (2, 1, 3))], 4),
        )
    with pytest.raises(ValueError, match="teacher"):
        decode(_net(), instances_batch([inst]), greedy=True, teacher=teacher_tensor([routes], 4))
    with pytest.raises(ValueError, match=r"outside 0\.\.3"):
        teacher_tensor([((0, 4), (2, 3))], 4)
    with pytest.raises(ValueError, match="drones"):
        teacher_tensor([((0, 1), (2,), (3,)), ((0,), (1, 2, 3))], 4)


def test_teacher_forcing_replays_the_local_search_with_a_gradient() -> None:
    from mavswarm.assign.train_makespan import teacher_routes

    insts = _instances(3, 14, 4, 6)
    pois = np.stack([i.pois_xy for i in insts])
    high = np.stack([i.high for i in insts])
    starts = np.stack([i.starts_xy for i in insts])
    routes = teacher_routes(pois, high, starts, 50)
    net = _per_drone_net(3).train()
    dec = decode(
        net,
        make_multi_batch(pois, high, starts, None, 1.0),
        greedy=True,
        teacher=teacher_tensor(routes, 14),
    )
    for row, r in enumerate(routes):
        assert tuple(tuple(o) for o in split_orders(dec, row, 3)) == r
        assert float(dec.makespan[row]) == pytest.approx(
            multi.evaluate(insts[row], r).makespan, rel=1e-4
        )
    assert bool(torch.isfinite(dec.logp).all())
    assert bool((dec.logp < 0).all())
    (-dec.logp.mean()).backward()
    assert net.stop.bias.grad is not None
    assert float(net.stop.bias.grad.abs()) > 0


def _recorder(costs: list[float]) -> Callable[[MakespanProgress], None]:
    return lambda p: costs.append(p.train_cost)


def test_imitation_training_with_a_worker_sees_the_serial_instances() -> None:
    runs = []
    for workers in (0, 1):
        net = _per_drone_net(4)
        before = net.stop.bias.detach().clone()
        cfg = MakespanConfig(
            m_min=2,
            m_max=3,
            n_min=6,
            n_max=8,
            tokens=64,
            augment=2,
            iterations=3,
            val_drones=(),
            imitation=True,
            teacher_workers=workers,
            seed=2,
        )
        costs: list[float] = []
        res = train_makespan(cfg, net, on_progress=_recorder(costs))
        assert res.iterations == 3
        assert not torch.equal(net.stop.bias.detach(), before)
        runs.append(costs)
        if workers:
            assert res.teacher_workers_cpu_s > 0
    assert runs[0] == pytest.approx(runs[1], rel=1e-5)
    with pytest.raises(ValueError, match="per-drone"):
        train_makespan(MakespanConfig(iterations=1, val_drones=(), imitation=True), _net())


def test_a_per_drone_checkpoint_keeps_its_rule(tmp_path: Path) -> None:
    net = _per_drone_net(5)
    save_makespan(net, tmp_path / "m.pt")
    back = load_makespan(tmp_path / "m.pt")
    assert back.per_drone
    assert back.config["per_drone"] is True
    inst = _instances(3, 10, 1, 8)[0]
    assert neural_makespan(inst, back).orders == neural_makespan(inst, net).orders
    assert load_makespan().per_drone  # the packaged decoder is of the per-drone rule
    glob = _net(5)  # one of the global rule (the packaged one until the tenth session)
    save_makespan(glob, tmp_path / "g.pt")
    assert not load_makespan(tmp_path / "g.pt").per_drone
    assert "per_drone" not in load_makespan(tmp_path / "g.pt").config
    made = from_transformer(shipped_checkpoint("transformer-mix"), per_drone=True)
    assert made.per_drone
    assert float(made.stop.weight.detach().abs().sum()) == 0.0


def test_validation_over_the_symmetries_keeps_the_best_copy() -> None:
    from mavswarm.assign.train_makespan import greedy_makespans

    net = _per_drone_net(6)
    insts = _instances(3, 12, 4, 9)
    one, eight = greedy_makespans(net, insts), greedy_makespans(net, insts, 8)
    assert eight.shape == one.shape == (4,)
    assert bool(np.all(eight <= one + 1e-9))
    best = [neural_makespan(i, net, augment=8).makespan for i in insts]
    assert eight == pytest.approx(best, rel=1e-4)
    with pytest.raises(ValueError, match="val_augment"):
        MakespanConfig(val_augment=9)


@pytest.mark.parametrize("m", [1, 2, 5])
def test_the_numpy_greedy_loop_gives_the_torch_routes(m: int) -> None:
    from mavswarm.assign.policies.makespan import fast_greedy

    for seed, bias in ((7, None), (8, 3.0)):  # 3.0: stops are chosen, not only forced
        net = _per_drone_net(seed, bias)
        with torch.no_grad():  # a trained-looking lead term, so that the features matter
            net.logit_feat.weight.copy_(torch.tensor([[-1.0, 0.5, 5.0]]))
        for inst in _instances(m, 15, 3, seed + m):
            mb = instances_batch([inst], augment=8)
            with torch.no_grad():
                ref = decode(net, mb, greedy=True)
            fast = fast_greedy(net, mb)
            assert fast.pois.tolist() == ref.pois.tolist()
            assert fast.drones.tolist() == ref.drones.tolist()
            assert torch.allclose(fast.clock, ref.clock, rtol=1e-5)
            best = neural_makespan(inst, net, augment=8)  # uses the numpy loop
            assert best.makespan == pytest.approx(float(ref.makespan.min()), rel=1e-5)
    with pytest.raises(ValueError, match="per-drone"):
        fast_greedy(_net(), instances_batch(_instances(2, 6, 1, 1)))
