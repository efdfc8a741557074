"""Every network and decoding strategy yields permutations; masks hold; fast path agrees."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mavswarm.assign.env import PAPER_SETTING, GridSetting, random_arrays
from mavswarm.assign.policies.base import (
    SYMMETRIES,
    ForcedSteps,
    augmented_batch,
    beam_search,
    forced_logp,
    make_batch,
    rollout,
)
from mavswarm.assign.policies.fast import FastTransformer, fast_decoder
from mavswarm.assign.policies.networks import NETWORKS, Transformer, build
from mavswarm.assign.problem import batch_steps, is_priority_respecting

torch.set_num_threads(1)


def arrays(count: int = 6, setting: GridSetting = PAPER_SETTING, seed: int = 0):
    return random_arrays(count, setting, np.random.default_rng(seed))


def is_perm(orders: np.ndarray, n: int) -> bool:
    return bool((np.sort(orders, axis=-1) == np.arange(n)).all())


@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_decodes_are_priority_respecting_permutations(name):
    torch.manual_seed(0)
    net = build(name, hidden=32).eval()
    pois, high, starts = arrays()
    batch = make_batch(pois, high, starts)
    with torch.inference_mode():
        g = rollout(net, batch, greedy=True).orders.numpy()
        s = rollout(net, batch, greedy=False, samples=3).orders.numpy()
        b = beam_search(net, batch, 4).numpy()
    for orders, hi in (
        (g, high),
        (s, np.repeat(high, 3, 0)),
        (b.reshape(-1, 25), np.repeat(high, 4, 0)),
    ):
        assert is_perm(orders, 25)
        assert all(is_priority_respecting(h, o) for h, o in zip(hi, orders, strict=True))


def test_without_priority_mask_orders_are_permutations_and_can_break_priority():
    torch.manual_seed(1)
    net = build("pointer", hidden=32).eval()
    pois, high, starts = arrays(16)
    with torch.inference_mode():
        o = rollout(
            net, make_batch(pois, high, starts), greedy=False, samples=4, priority_mask=False
        ).orders.numpy()
    assert is_perm(o, 25)
    assert not all(
        is_priority_respecting(h, x) for h, x in zip(np.repeat(high, 4, 0), o, strict=True)
    )


def test_log_probabilities_are_finite_and_gradients_flow():
    net = build("transformer", hidden=32, ff=64, heads=4)
    pois, high, starts = arrays(4)
    dec = rollout(net, make_batch(pois, high, starts), greedy=False, samples=2)
    assert torch.isfinite(dec.logp).all()
    dec.logp.sum().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())


@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_a_forced_first_poi_starts_the_order_and_its_log_probability_stands_apart(name):
    """POMO's multiple starts: ``first`` forces each row's first choice; greedy from the
    greedy first choice is the plain greedy decoding, its logp split in two."""
    torch.manual_seed(2)
    net = build(name, hidden=32).eval()
    pois, high, starts = arrays(5)
    batch = make_batch(pois, high, starts)
    with torch.inference_mode():
        plain = rollout(net, batch, greedy=True)
        forced = rollout(net, batch, greedy=True, first=plain.orders[:, 0])
        assert plain.logp_first is None
        assert forced.logp_first is not None
        assert torch.equal(forced.orders, plain.orders)
        torch.testing.assert_close(forced.logp + forced.logp_first, plain.logp)
        # every high PoI as a start, three rows each: each row starts where it was told
        hi = [np.flatnonzero(h)[:3] for h in high]
        first = torch.as_tensor(np.concatenate(hi))
        dec = rollout(net, batch, greedy=False, samples=3, first=first)
        assert torch.equal(dec.orders[:, 0], first)
        o = dec.orders.numpy()
        assert is_perm(o, 25)
        assert all(
            is_priority_respecting(h, x) for h, x in zip(np.repeat(high, 3, 0), o, strict=True)
        )
        low = torch.as_tensor([int(np.flatnonzero(~h)[0]) for h in high])
        with pytest.raises(ValueError, match="priority mask forbids"):
            rollout(net, batch, greedy=True, first=low)


@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_forced_logp_of_a_decoded_order_is_the_decoding_s_own(name):
    """Teacher forcing a sampled order gives back that sampling's log-probability; the greedy
    order is the one of largest forced log-probability among those tried; a forced order that
    breaks the priority mask, or of the wrong shape, is refused."""
    torch.manual_seed(4)
    net = build(name, hidden=32).eval()
    pois, high, starts = arrays(4)
    batch = make_batch(pois, high, starts)
    with torch.inference_mode():
        dec = rollout(net, batch, greedy=False)
        torch.testing.assert_close(forced_logp(net, batch, dec.orders), dec.logp)
        greedy = rollout(net, batch, greedy=True)
        g = forced_logp(net, batch, greedy.orders)
        torch.testing.assert_close(g, greedy.logp)
        for k in range(5):
            other = rollout(net, batch, greedy=False, generator=torch.Generator().manual_seed(k))
            assert bool((forced_logp(net, batch, other.orders) <= g + 1e-5).all())
        bad = greedy.orders.clone()
        lo = int(np.flatnonzero(~high[0])[0])
        bad[0] = torch.as_tensor([lo] + [i for i in range(25) if i != lo])
        with pytest.raises(ValueError, match="breaks the mask at step 0"):
            forced_logp(net, batch, bad)
        with pytest.raises(ValueError, match="orders must be"):
            forced_logp(net, batch, greedy.orders[:, :5])


@pytest.mark.parametrize("name", ["pointer", "transformer"])
@pytest.mark.parametrize("beta", [0.0, 1.5])
def test_forced_logp_at_once_equals_stepping_with_its_gradient(name, beta, monkeypatch):
    """The networks that score every step of a forced order at once give the stepping
    decoder's log-probabilities and gradients (with the distance prior, and without the
    priority mask on orders that break it); an order that is no permutation still gets the
    stepping decoder's error."""
    torch.manual_seed(5)
    net = build(name, hidden=32, **({"offsets": True} if name == "transformer" else {}))
    net.set_distance_prior(beta)
    pois, high, starts = random_arrays(
        5, GridSetting(grid=6, n_pois=14, n_high=3), np.random.default_rng(2)
    )
    batch = augmented_batch(pois, high, starts, 2)
    rng = np.random.default_rng(3)
    orders = torch.as_tensor(np.stack([rng.permutation(14) for _ in range(10)]))

    def run(at_once: bool) -> tuple[torch.Tensor, list[torch.Tensor]]:
        net.zero_grad()
        with monkeypatch.context() as m:
            if not at_once:
                m.setattr(type(net), "forced_at_once", False)
            lp = forced_logp(net, batch, orders, priority_mask=False)
        lp.sum().backward()
        return lp.detach(), [q.grad.clone() for q in net.parameters() if q.grad is not None]

    assert net.forced_at_once
    enc = net.encode(batch)
    assert net.forced_step_logits(enc, ForcedSteps.of(enc, orders)).shape == (10, 14, 14)
    lp_once, g_once = run(True)
    lp_step, g_step = run(False)
    torch.testing.assert_close(lp_once, lp_step, rtol=1e-5, atol=1e-5)
    assert len(g_once) == len(g_step) > 0
    for a, b in zip(g_once, g_step, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="breaks the mask at step"):
        forced_logp(net, batch, orders)  # random orders break the priority rule
    repeated = orders.clone()
    repeated[0, 5] = repeated[0, 4]
    with pytest.raises(ValueError, match="breaks the mask at step 5"):
        forced_logp(net, batch, repeated, priority_mask=False)


def test_symmetries_preserve_distances():
    pois, high, starts = arrays(3)
    base = make_batch(pois, high, starts, 0)
    aug = augmented_batch(pois, high, starts, 8)
    assert aug.size == 24
    assert len(SYMMETRIES) == 8
    order = np.stack([np.random.default_rng(i).permutation(25) for i in range(3)])
    ref = batch_steps(base.pois.numpy(), base.start.numpy(), order, 1)
    for a in range(8):
        got = batch_steps(aug.pois.numpy()[a::8], aug.start.numpy()[a::8], order, 1)
        assert np.allclose(got, ref, atol=1e-6)
    assert not torch.equal(aug.pois[0], aug.pois[1])


@pytest.mark.parametrize(
    ("name", "extra"), [(n, {}) for n in sorted(NETWORKS)] + [("transformer", {"offsets": True})]
)
def test_fast_numpy_decoders_match_torch_greedy(name, extra):
    torch.manual_seed(3)
    net = build(name, hidden=32, **extra).eval()
    fast = fast_decoder(net)
    assert isinstance(fast, FastTransformer) == isinstance(net, Transformer)
    pois, high, starts = arrays(8, GridSetting(6, 30, 6), 4)
    with torch.inference_mode():
        ref = rollout(net, make_batch(pois, high, starts), greedy=True).orders.numpy()
    got = np.stack([fast.greedy(pois[i], high[i], starts[i]) for i in range(8)])
    assert (got == ref).all()


@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_fast_decoders_match_torch_greedy_with_the_distance_prior(name):
    torch.manual_seed(3)
    net = build(name, hidden=32, distance_prior=0.7).eval()
    assert net.distance_prior == 0.7
    fast = fast_decoder(net)
    pois, high, starts = arrays(8, GridSetting(6, 30, 6), 4)
    batch = make_batch(pois, high, starts)
    with torch.inference_mode():
        ref = rollout(net, batch, greedy=True).orders.numpy()
        net.set_distance_prior(0.0)
        plain = rollout(net, batch, greedy=True).orders.numpy()
    got = np.stack([fast.greedy(pois[i], high[i], starts[i]) for i in range(8)])
    assert (got == ref).all()
    assert (plain != ref).any()  # the prior changed some choice


def nearest_allowed_order(pois: np.ndarray, high: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Nearest PoI first (Euclidean), high ones while any is left."""
    left, cur, order = set(range(len(pois))), start, []
    while left:
        pool = [j for j in left if high[j]] or sorted(left)
        j = min(pool, key=lambda k: (float(np.hypot(*(pois[k] - cur))), k))
        order.append(j)
        left.remove(j)
        cur = pois[j]
    return np.array(order)


@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_a_dominant_distance_prior_decodes_nearest_allowed_first(name):
    """With the prior far above the clipped logits (10), every choice is the nearest allowed
    PoI: the prior measures distance from the current position, whichever network."""
    torch.manual_seed(4)
    net = build(name, hidden=32, distance_prior=1e4).eval()
    rng = np.random.default_rng(8)
    pois = rng.uniform(0.0, 100.0, (4, 12, 2))
    high = rng.random((4, 12)) < 0.3
    starts = rng.uniform(0.0, 100.0, (4, 2))
    with torch.inference_mode():
        got = rollout(net, make_batch(pois, high, starts), greedy=True).orders.numpy()
    fast = fast_decoder(net)
    for i in range(4):
        want = nearest_allowed_order(pois[i], high[i], starts[i])
        assert (got[i] == want).all()
        assert (fast.greedy(pois[i], high[i], starts[i]) == want).all()


def test_the_distance_prior_is_kept_in_the_checkpoint_and_checked(tmp_path):
    from mavswarm.assign.policies.checkpoint import load_checkpoint, save_weights

    net = build("pointer", hidden=16)
    assert net.distance_prior == 0.0
    assert "distance_prior" not in net.config
    net.set_distance_prior(1.25)
    save_weights(net, tmp_path / "p.pt")
    assert load_checkpoint(tmp_path / "p.pt").distance_prior == 1.25
    net.set_distance_prior(0.0)
    assert "distance_prior" not in net.config  # a checkpoint without one reads as before
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="distance_prior"):
            net.set_distance_prior(bad)
    with pytest.raises(ValueError, match="distance_prior"):
        build("transformer", hidden=16, distance_prior=-1.0)


def test_solver_small_and_large_batches_agree_with_augmentation():
    from mavswarm.assign.env import random_instances
    from mavswarm.assign.solvers import NeuralSolver

    torch.manual_seed(5)
    net = build("transformer", hidden=32, offsets=True).eval()
    insts = random_instances(10, GridSetting(5, 20, 4), 8)
    solver = NeuralSolver(net, augment=True, fast_below=8)
    batched = solver.solve_many(insts)  # 10 >= fast_below: torch, all 8 copies batched
    single = [solver.solve(i) for i in insts]  # numpy path, copy by copy
    assert all((a == b).all() for a, b in zip(batched, single, strict=True))


def test_inference_does_not_import_the_training_code():
    """Loading a shipped policy and solving with it (also through the assign command's
    module) must not load ``mavswarm.assign.train`` (the REINFORCE loop, SciPy)."""
    import subprocess
    import sys

    code = (
        "import sys; from mavswarm.assign import cli, multi, solvers; "
        "from mavswarm.assign.env import random_instances; "
        "s = solvers.get_solver('pointer'); i = random_instances(1)[0]; "
        "multi.assign(i, s); solvers.read_checkpoint(solvers.shipped_checkpoint('seq2seq')); "
        "print(sorted(m for m in sys.modules if m.startswith('mavswarm.assign.train')))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    )
    assert out.stdout.strip() == "[]"
