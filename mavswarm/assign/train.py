"""REINFORCE training of the task-assignment policies.

References: Williams (1992) REINFORCE; Bello et al. (2017) gradient clipping. The REINFORCE
baseline (POMO's shared mean, an exponential moving average or a greedy rollout with a
paired t-test) is :mod:`mavswarm.assign.reinforce_baseline`. The cost of an order
(:func:`reinforce_costs`) is either the order objective (``steps``, see
:mod:`mavswarm.assign.problem`) or minus the return of the paper's step environment when the
drone flies the order (:func:`mavswarm.assign.env.follow_orders`).

The loop is a plain function of a frozen :class:`TrainConfig`; it reports progress through a
callback and never prints or plots itself. Its budget, learning-rate schedule, best-weights
keeping and JSON record are those all trainers share (:mod:`mavswarm.assign.training`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mavswarm.assign.env import GridSetting, World, follow_orders, random_arrays
from mavswarm.assign.policies.base import Policy, augmented_batch, make_batch, rollout
from mavswarm.assign.policies.checkpoint import save_weights
from mavswarm.assign.policies.networks import build
from mavswarm.assign.problem import batch_steps
from mavswarm.assign.reinforce_baseline import (
    REINFORCE_BASELINES,
    EmaBaseline,
    RolloutBaseline,
    pomo_baseline,
)
from mavswarm.assign.training import BestWeights, Budget, UpdateLoop, run_fields, write_record

REWARDS = ("order", "paper")


@dataclass(frozen=True)
class TrainConfig:
    policy: str = "transformer"
    grid: int = 5
    n_pois: int = 25
    n_high: int = 5
    batch: int = 32  # instances per update
    augment: int = 8  # symmetric copies of each instance (1..8)
    samples: int = 4  # sampled orders per copy
    baseline: str = "pomo"
    reward: str = "order"
    lr: float = 3e-4
    lr_final_fraction: float = 0.1  # cosine decay of the learning rate over the time budget
    clip_grad: float = 1.0
    minutes: float = 10.0
    iterations: int = 0  # 0: until the time budget is spent
    seed: int = 0
    hidden: int = 128
    val_size: int = 256
    val_seed: int = 987_654
    eval_every_s: float = 60.0
    ema_beta: float = 0.9
    ttest_p: float = 0.05
    threads: int = 1

    def __post_init__(self) -> None:
        if self.baseline not in REINFORCE_BASELINES:
            raise ValueError(
                f"baseline must be one of {REINFORCE_BASELINES}, got {self.baseline!r}"
            )
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {self.reward!r}")
        if not 1 <= self.augment <= 8:
            raise ValueError(f"augment must be 1..8, got {self.augment}")
        if self.samples < 1 or self.batch < 1:
            raise ValueError("batch and samples must be >= 1")


@dataclass
class Progress:
    iteration: int
    elapsed_s: float
    loss: float
    train_cost: float
    val_steps: float | None = None


@dataclass
class TrainResult:
    policy: Policy
    config: TrainConfig
    wall_s: float
    iterations: int
    instances_seen: int
    curve: list[tuple[float, int, float]] = field(default_factory=list)  # (s, it, val steps)
    best_val_steps: float = math.inf
    baseline_updates: int = 0


def default_network(cfg: TrainConfig) -> Policy:
    """The network trained by default: ``hidden`` units; the transformer with a feed-forward
    width of ``2 * hidden``, 4 heads (8 from 128 units) and the offset term."""
    if cfg.policy == "transformer":
        return build(
            "transformer",
            hidden=cfg.hidden,
            ff=2 * cfg.hidden,
            heads=8 if cfg.hidden >= 128 else 4,
            offsets=True,
        )
    return build(cfg.policy, hidden=cfg.hidden)


def greedy_steps(
    policy: Policy,
    pois: np.ndarray,
    high: np.ndarray,
    starts: np.ndarray,
    grid: int | None,
    chunk: int = 512,
) -> np.ndarray:
    """Greedy order steps of a policy on arrays of instances (priority mask on)."""
    out = []
    with torch.inference_mode():
        for i in range(0, len(pois), chunk):
            sl = slice(i, i + chunk)
            dec = rollout(policy, make_batch(pois[sl], high[sl], starts[sl]), greedy=True)
            out.append(batch_steps(pois[sl], starts[sl], dec.orders.numpy(), grid))
    return np.concatenate(out)


def reinforce_costs(
    cfg: TrainConfig, pois: np.ndarray, high: np.ndarray, starts: np.ndarray, orders: np.ndarray
) -> np.ndarray:
    """The cost REINFORCE minimises for each order: its steps (``reward="order"``) or minus
    the return of the paper's step environment flying it (``reward="paper"``)."""
    if cfg.reward == "order":
        return batch_steps(pois, starts, orders, cfg.grid)
    world = World(pois.astype(np.int64), high, cfg.grid)
    ret, _ = follow_orders(world, starts.astype(np.int64), orders)
    return -ret


def train(
    cfg: TrainConfig,
    *,
    init: Policy | None = None,
    on_progress: Callable[[Progress], None] | None = None,
) -> TrainResult:
    """Train ``cfg.policy`` (or continue ``init``) until the time or iteration budget ends."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    setting = GridSetting(cfg.grid, cfg.n_pois, cfg.n_high)
    policy = init if init is not None else default_network(cfg)
    policy.train()
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    vp, vh, vs = random_arrays(cfg.val_size, setting, np.random.default_rng(cfg.val_seed))
    frozen: RolloutBaseline | None = None
    if cfg.baseline == "rollout":
        frozen = RolloutBaseline(
            policy, lambda p: greedy_steps(p, vp, vh, vs, cfg.grid), cfg.ttest_p
        )
    ema = EmaBaseline(cfg.ema_beta)
    result = TrainResult(policy, cfg, 0.0, 0, 0)
    best = BestWeights(policy)
    group = cfg.augment * cfg.samples

    def evaluate(elapsed: float, it: int) -> float:
        policy.eval()
        val = greedy_steps(policy, vp, vh, vs, cfg.grid)
        policy.train()
        mean = float(val.mean())
        result.curve.append((elapsed, it, mean))
        if best.offer(policy, mean):
            result.best_val_steps = mean
        if frozen is not None and frozen.consider(policy, val):
            result.baseline_updates += 1
        return mean

    loop = UpdateLoop(policy.parameters(), opt, Budget.of(cfg), evaluate)
    loop.start()
    for _ in loop:
        pois, high, starts = random_arrays(cfg.batch, setting, rng)
        batch = augmented_batch(pois, high, starts, cfg.augment)
        dec = rollout(policy, batch, greedy=False, samples=cfg.samples)
        rep = group
        p_rep, h_rep, s_rep = (
            np.repeat(pois, rep, 0),
            np.repeat(high, rep, 0),
            np.repeat(starts, rep, 0),
        )
        cost = reinforce_costs(cfg, p_rep, h_rep, s_rep, dec.orders.numpy())
        if cfg.baseline == "pomo":
            base = pomo_baseline(cost, group)
        elif cfg.baseline == "ema":
            base = ema(cost)
        else:
            assert frozen is not None
            copies = [np.repeat(a, cfg.augment, 0) for a in (pois, high, starts)]
            base = frozen(batch, partial(reinforce_costs, cfg, *copies), cfg.samples)
        adv = torch.as_tensor(cost - base, dtype=torch.float32)
        loss = (adv * dec.logp).mean()
        elapsed, val_mean = loop.step(loss, cfg.batch)
        if on_progress is not None:
            on_progress(
                Progress(
                    loop.iteration, elapsed, float(loss.detach()), float(cost.mean()), val_mean
                )
            )
    loop.finish(policy, best)
    result.wall_s = loop.wall_s
    result.iterations, result.instances_seen = loop.iteration, loop.instances_seen
    return result


def save_checkpoint(
    result: TrainResult, path_pt: str | Path, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Write ``NAME.pt`` (config + weights) and a ``.json`` beside it with training stats."""
    save_weights(result.policy, path_pt)
    fields = {
        **run_fields(result.config, result.wall_s, result.iterations, result.instances_seen),
        "best_val_greedy_steps": result.best_val_steps,
        "baseline_updates": result.baseline_updates,
        "curve": [[round(s, 1), i, round(v, 4)] for s, i, v in result.curve],
    }
    return write_record(path_pt, result.policy, fields, extra)
