"""A tiny REINFORCE run improves on the random initial policy; checkpoints round-trip; the
REINFORCE baselines and the paper reward compute what they say."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch

from mavswarm.assign.env import GridSetting, World, follow_orders, random_arrays
from mavswarm.assign.policies.checkpoint import load_checkpoint
from mavswarm.assign.reinforce_baseline import EmaBaseline, pomo_baseline
from mavswarm.assign.train import (
    Progress,
    TrainConfig,
    default_network,
    greedy_steps,
    reinforce_costs,
    save_checkpoint,
    train,
)

SMALL: dict[str, Any] = dict(
    grid=3,
    n_pois=9,
    n_high=2,
    batch=32,
    augment=4,
    samples=2,
    hidden=32,
    lr=2e-3,
    val_size=64,
    eval_every_s=1e9,
    seed=0,
)


def random_policy_steps(cfg: TrainConfig, vp, vh, vs) -> float:
    torch.manual_seed(cfg.seed)
    return float(greedy_steps(default_network(cfg).eval(), vp, vh, vs, cfg.grid).mean())


@pytest.mark.parametrize("baseline", ["pomo", "rollout"])
def test_tiny_training_beats_the_random_policy(baseline, tmp_path):
    cfg = TrainConfig(policy="transformer", iterations=40, baseline=baseline, **SMALL)
    vp, vh, vs = random_arrays(200, GridSetting(3, 9, 2), np.random.default_rng(5))
    before = random_policy_steps(cfg, vp, vh, vs)
    res = train(cfg)
    after = float(greedy_steps(res.policy, vp, vh, vs, 3).mean())
    assert after < before - 0.5
    meta = save_checkpoint(res, tmp_path / "t.pt")
    assert meta["iterations"] == 40
    assert meta["parameters"] == res.policy.n_parameters()
    again = load_checkpoint(tmp_path / "t.pt")
    assert float(greedy_steps(again, vp, vh, vs, 3).mean()) == after


def test_training_with_the_ema_baseline_and_the_paper_reward_takes_gradient_steps():
    cfg = TrainConfig(policy="seq2seq", iterations=3, baseline="ema", reward="paper", **SMALL)
    seen: list[Progress] = []
    res = train(cfg, on_progress=seen.append)
    assert res.iterations == 3
    assert len(res.curve) == 2
    assert [c[1] for c in res.curve] == [0, 3]  # validated before and after the 3 updates
    assert [p.iteration for p in seen] == [1, 2, 3]
    # the sampled orders' paper costs differ from their moving average: a non-zero gradient
    assert all(np.isfinite(p.loss) and np.isfinite(p.train_cost) for p in seen)
    assert all(p.loss != 0.0 for p in seen)
    assert np.isfinite(res.best_val_steps)


def test_ema_baseline_is_the_moving_average_of_the_batch_mean_cost():
    ema = EmaBaseline(beta=0.9)
    first = ema(np.array([1.0, 3.0, 2.0, 2.0]))
    assert first.tolist() == [2.0] * 4  # starts at the first batch's mean
    second = ema(np.array([4.0, 6.0]))
    assert second.tolist() == pytest.approx([0.9 * 2.0 + 0.1 * 5.0] * 2)
    assert ema.value == pytest.approx(2.3)


def test_pomo_baseline_is_the_mean_of_each_instance_group():
    base = pomo_baseline(np.array([1.0, 3.0, 10.0, 20.0, 30.0, 40.0]), 2)
    assert base.tolist() == [2.0, 2.0, 15.0, 15.0, 35.0, 35.0]


def test_paper_reward_prefers_high_priority_first_where_steps_prefer_the_near_poi():
    """Start (0, 0), a low PoI next door at (1, 0), a high one at (2, 2) on a 3 x 3 grid. By
    steps the near low PoI first is shorter (3 vs 4 steps); the paper's reward (R1 - R2 - 1,
    R2 = distance to the nearest unmapped high PoI) prefers the high PoI first."""
    pois = np.array([[[1.0, 0.0], [2.0, 2.0]]] * 2)
    high = np.array([[False, True]] * 2)
    starts = np.zeros((2, 2))
    orders = np.array([[1, 0], [0, 1]])  # high first, low first
    paper = reinforce_costs(
        TrainConfig(reward="paper", grid=3, n_pois=2, n_high=1), pois, high, starts, orders
    )
    steps = reinforce_costs(
        TrainConfig(reward="order", grid=3, n_pois=2, n_high=1), pois, high, starts, orders
    )
    assert steps.tolist() == [4.0, 3.0]
    # high first: -sqrt(2) - 1, then 10 - 1, -1, 5 - 1; low first: 5 - sqrt(5) - 1, -2, 10 - 1
    assert paper.tolist() == pytest.approx([-(11 - np.sqrt(2)), -(11 - np.sqrt(5))])
    ret, _ = follow_orders(World(pois.astype(np.int64), high, 3), starts.astype(np.int64), orders)
    assert paper.tolist() == (-ret).tolist()


def test_config_is_validated():
    with pytest.raises(ValueError, match="baseline"):
        TrainConfig(baseline="critic")
    with pytest.raises(ValueError, match="augment"):
        TrainConfig(augment=9)
