"""A tiny REINFORCE run improves on the random initial policy; checkpoints round-trip."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch

from mavswarm.assign.env import GridSetting, random_arrays
from mavswarm.assign.policies.checkpoint import load_checkpoint
from mavswarm.assign.train import (
    TrainConfig,
    default_network,
    greedy_steps,
    save_checkpoint,
    train,
)

SMALL: dict[str, Any] = dict(grid=3, n_pois=9, n_high=2, batch=32, augment=4, samples=2,
                             hidden=32, lr=2e-3,
             val_size=64, eval_every_s=1e9, seed=0)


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


def test_ema_baseline_and_paper_reward_run():
    cfg = TrainConfig(policy="seq2seq", iterations=3, baseline="ema", reward="paper", **SMALL)
    res = train(cfg)
    assert res.iterations == 3
    assert len(res.curve) == 2


def test_config_is_validated():
    with pytest.raises(ValueError, match="baseline"):
        TrainConfig(baseline="critic")
    with pytest.raises(ValueError, match="augment"):
        TrainConfig(augment=9)
