"""REINFORCE on a mixture of instance families: policies that hold up beyond the 5 x 5 grid.

The shipped checkpoints (:mod:`mavswarm.assign.train`) saw only the paper's setting. Here every
update draws one family from a :class:`~mavswarm.assign.families.MixtureSpec` (the paper's
grid, grids of 5 to 12 cells, continuous coordinates; 10 to 60 PoI; 10-30 % high; the start
inside or outside the PoI square) and a batch of fresh instances of it:

* **the family's own metric**: an order's cost is its steps, Chebyshev on grids and Euclidean
  in continuous space (:func:`mavswarm.assign.problem.batch_steps`);
* **instance normalisation**: the networks already see every instance shifted and scaled into
  the unit square (:func:`mavswarm.assign.policies.base.normalise`); the cost is divided by the
  same scale, so a 100 m instance and a 5-cell grid give advantages of the same size and no
  family dominates the gradient;
* **symmetry augmentation and a shared baseline** (POMO, Kwon et al. 2020): each instance is
  decoded in its 8 symmetric copies (``augment``) with ``samples`` sampled orders each, and
  the baseline of an order is the mean cost of all orders of the same instance;
* **a constant amount of work per update**: the instances per update are ``tokens`` divided by
  the rollouts per instance and the PoI count, so a 60-PoI update costs about what a 20-PoI
  one does;
* **a curriculum on n** (``curriculum``): the PoI cap grows linearly from ``n_min`` to
  ``n_max`` over that fraction of the budget;
* **imitation of a classical teacher** (``imitation``): the same instances are solved by the
  local search (:func:`mavswarm.assign.classical.local_search_order`, ``teacher_kicks`` kicks)
  and the policy's log-likelihood of the teacher's order, teacher-forced in every symmetric
  copy (:func:`~mavswarm.assign.policies.base.forced_logp`), is added to the loss as a
  cross-entropy per decision with that weight (behaviour cloning; Joshi et al. 2019 train on
  optimal tours alone). With ``reinforce`` off only that term is trained, and an update
  decodes one forced order per copy instead of ``augment x samples`` sampled ones.

Validation (every ``eval_every_s``) decodes fixed seeded sets of several families greedily and
measures each set's mean gap to the classical local search; the checkpoint kept is the one
with the smallest mean of those gaps among those whose gap on the paper's 5 x 5 set is at most
``paper_slack_pct`` above the first validation's (so continuing a shipped checkpoint cannot
trade the paper's setting away). When a validation with a smaller mean was refused by that
cap, its weights are written beside the kept ones (``NAME-uncapped.pt``, named in the record),
so a run whose cap refused every validation is not lost. The wall and CPU times include
building the validation sets. The loop is a function of a frozen :class:`MixConfig`; ``python -m
mavswarm.assign.train_mix`` is its command line (progress bar, checkpoint, statistics and a
learning-curve plot). The budget loop, best-weights keeping, record and plot are those all
trainers share (:mod:`mavswarm.assign.training`).
"""

from __future__ import annotations

import argparse
import copy
import itertools
import json
import math
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mavswarm.assign import classical
from mavswarm.assign.families import (
    Draw,
    Family,
    MixtureSpec,
    draw_arrays,
    draw_family,
    family_instances,
)
from mavswarm.assign.policies.base import Policy, augmented_batch, forced_logp, rollout
from mavswarm.assign.policies.checkpoint import save_weights
from mavswarm.assign.policies.networks import NETWORKS
from mavswarm.assign.problem import Instance, batch_steps, order_cost
from mavswarm.assign.reinforce_baseline import pomo_baseline
from mavswarm.assign.train import TrainConfig, default_network, greedy_steps
from mavswarm.assign.training import (
    BestWeights,
    Budget,
    ProgressLine,
    SpawnedWorkers,
    UpdateLoop,
    add_budget_options,
    add_validation_options,
    command_line,
    eval_mode,
    mean_gap_pct,
    plot_set_curves,
    run_fields,
    set_curve_record,
    write_record,
)

#: the fixed validation sets (seeded apart from the benchmarks' instances)
VAL_FAMILIES: tuple[Family, ...] = (
    Family("paper-5x5", 25, 5, grid=5),
    Family("continuous-20", 20, 4),
    Family("continuous-50", 50, 10),
    Family("grid8-16", 16, 3, grid=8),
    Family("grid10-50", 50, 10, grid=10),
)


@dataclass(frozen=True)
class MixConfig:
    policy: str = "transformer"
    mixture: MixtureSpec = field(default_factory=MixtureSpec)
    tokens: int = 8_000  # rollouts x PoI per update (instances = tokens / (aug * samples * n))
    min_batch: int = 8  # instances per update at least
    augment: int = 8
    samples: int = 1
    # POMO's multiple starts: every symmetric copy decoded from this many different first PoI
    # (drawn among those the priority rule allows; fewer when an instance allows fewer), the
    # first choice trained by its exact expectation over them (see first_step_loss); 0: off
    pomo_starts: int = 0
    # behaviour cloning of the local search's orders: weight of the per-decision
    # cross-entropy in the loss (0: off); reinforce=False trains that term alone
    imitation: float = 0.0
    reinforce: bool = True
    teacher_kicks: int = 2
    # processes that compute the next update's teacher orders meanwhile (0: in the update)
    teacher_workers: int = 0
    lr: float = 3e-4
    lr_final_fraction: float = 0.1
    clip_grad: float = 1.0
    curriculum: float = 0.25  # fraction of the budget over which the PoI cap grows; 0: none
    minutes: float = 25.0
    iterations: int = 0  # 0: until the time budget is spent
    seed: int = 0
    hidden: int = 128  # only when not continuing a checkpoint
    val_size: int = 48  # instances per validation family
    paper_val_size: int = 128  # instances of the paper's 5 x 5 set (its gaps are small)
    paper_slack_pct: float = 0.25  # a kept checkpoint's 5 x 5 gap: at most the first + this
    paper_limit_pct: float | None = None  # or at most this (an absolute cap), when given
    val_families: tuple[Family, ...] = VAL_FAMILIES  # the first one: paper_val_size, slack
    val_seed: int = 31_337
    eval_every_s: float = 90.0
    threads: int = 1
    # the decoder's distance prior (Policy.set_distance_prior) trained with; None: the
    # initial network's own (0 for a new one)
    distance_prior: float | None = None

    def __post_init__(self) -> None:
        if self.policy not in NETWORKS:
            raise ValueError(f"policy must be one of {sorted(NETWORKS)}, got {self.policy!r}")
        if not 1 <= self.augment <= 8 or self.samples < 1 or self.min_batch < 1:
            raise ValueError("augment must be 1..8, samples and min_batch >= 1")
        if self.pomo_starts < 0 or (self.pomo_starts and self.samples != 1):
            raise ValueError("pomo_starts must be >= 0, and with it samples must be 1")
        if self.val_size < 1 or self.paper_val_size < 1:
            raise ValueError("val_size and paper_val_size must be >= 1")
        if self.distance_prior is not None and not (
            math.isfinite(self.distance_prior) and self.distance_prior >= 0
        ):
            raise ValueError(f"distance_prior must be finite and >= 0, got {self.distance_prior}")
        if self.tokens < 1 or not 0 <= self.curriculum <= 1:
            raise ValueError("tokens must be >= 1 and curriculum within 0..1")
        if self.imitation < 0 or self.teacher_kicks < 0 or self.teacher_workers < 0:
            raise ValueError("imitation, teacher_kicks and teacher_workers must be >= 0")
        if not self.reinforce and self.imitation <= 0:
            raise ValueError("without reinforce, imitation must be > 0 (nothing to train)")

    def instances_per_update(self, n_pois: int) -> int:
        per_copy = max(self.samples, self.pomo_starts) if self.reinforce else 1
        return max(self.min_batch, self.tokens // (self.augment * per_copy * n_pois))


def pomo_firsts(high: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """(B, k') distinct first PoI per instance among those the priority rule allows (the high
    ones; any when there is none), ``k' = min(k, the fewest any instance allows)``."""
    allowed = np.where(high.any(axis=1, keepdims=True), high, True)
    k = max(1, min(k, int(allowed.sum(axis=1).min())))
    keys = np.where(allowed, rng.random(allowed.shape), np.inf)
    return np.argsort(keys, axis=1, kind="stable")[:, :k]


def teacher_orders(
    draw: Draw,
    pois: np.ndarray,
    high: np.ndarray,
    starts: np.ndarray,
    kicks: int,
    first_seed: int = 0,
) -> np.ndarray:
    """(B, N) the local search's order of each training instance, in its family's metric
    (instance ``b``'s kicks seeded ``first_seed + b``, so a batch split in slices gives the
    same orders)."""
    return np.stack(
        [
            classical.local_search_order(
                Instance(starts[b : b + 1], pois[b], high[b], draw.grid),
                kicks=kicks,
                seed=first_seed + b,
            )
            for b in range(pois.shape[0])
        ]
    )


@dataclass
class Job:
    """One update's instances and, with imitation, the teacher's orders of them (computed
    here on first use, or by worker processes while an earlier update trains)."""

    draw: Draw
    pois: np.ndarray
    high: np.ndarray
    starts: np.ndarray
    kicks: int
    parts: list[Future[np.ndarray]] = field(default_factory=list)

    def teacher(self) -> np.ndarray:
        if not self.parts:
            return teacher_orders(self.draw, self.pois, self.high, self.starts, self.kicks)
        return np.concatenate([f.result() for f in self.parts])


class TeacherPool:
    """``workers`` processes that solve the next update's instances while this process trains
    on the current ones (the 2-core machine's second core); 0: no processes, the teacher runs
    in the update. The orders are those of the serial teacher, instance by instance."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._spawned = SpawnedWorkers(workers)
        self.pool = self._spawned.pool

    def submit(self, job: Job) -> Job:
        if self.pool is not None:
            bounds = np.linspace(0, job.pois.shape[0], self.workers + 1).astype(int)
            for lo, hi in itertools.pairwise(bounds):
                if hi > lo:
                    job.parts.append(
                        self.pool.submit(
                            teacher_orders,
                            job.draw,
                            job.pois[lo:hi],
                            job.high[lo:hi],
                            job.starts[lo:hi],
                            job.kicks,
                            int(lo),
                        )
                    )
        return job

    def close(self) -> float:
        """Stop the workers; their CPU seconds."""
        return self._spawned.close()


def first_step_loss(logp_first: Tensor, adv: Tensor, k: int) -> Tensor:
    """The first choice's part of the REINFORCE loss when it was forced to ``k`` candidates
    per decoding (consecutive rows): ``sum_j pi_j (c_j - mean c)``, whose gradient is the
    exact expectation of the first step's policy gradient over the candidates (the whole of
    it when they are every allowed PoI), averaged over the decodings."""
    pi = logp_first.exp().reshape(-1, k)
    a = adv.reshape(-1, k)
    return (pi * (a - a.mean(dim=1, keepdim=True))).sum(dim=1).mean()


@dataclass
class MixProgress:
    iteration: int
    elapsed_s: float
    family: str
    loss: float
    train_cost: float  # mean normalised cost of the sampled orders of this update
    val_gap_pct: float | None = None  # mean over the validation sets, after a validation


@dataclass
class MixResult:
    policy: Policy
    config: MixConfig
    wall_s: float = 0.0
    cpu_s: float = 0.0
    teacher_cpu_s: float = 0.0  # the teacher workers' CPU (not in cpu_s)
    iterations: int = 0
    instances_seen: int = 0
    best_val_gap_pct: float = math.inf
    kept_at: tuple[float, int] = (math.nan, -1)  # (elapsed s, iteration) of the kept weights
    # the best mean whatever its 5 x 5 gap (the cap may refuse every validation): its weights,
    # (elapsed s, iteration), mean and 5 x 5 gap %
    uncapped_state: dict[str, Tensor] | None = None
    uncapped_at: tuple[float, int] = (math.nan, -1)
    uncapped_val_gap_pct: float = math.inf
    uncapped_paper_gap_pct: float = math.nan
    # (elapsed s, iteration, mean gap %, {set: gap %})
    curve: list[tuple[float, int, float, dict[str, float]]] = field(default_factory=list)
    family_updates: dict[str, int] = field(default_factory=dict)


def instance_extent(pois: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """(B,) the largest extent of each instance's points (start included): the scale that
    :func:`~mavswarm.assign.policies.base.normalise` divides by (1 for a single point)."""
    allp = np.concatenate([pois, starts[:, None, :]], axis=1)
    ext = (allp.max(axis=1) - allp.min(axis=1)).max(axis=-1)
    return np.where(ext > 0, ext, 1.0)


def mixture_costs(
    draw: Draw, pois: np.ndarray, starts: np.ndarray, orders: np.ndarray
) -> np.ndarray:
    """Each order's steps in its family's metric, divided by the instance's extent."""
    return batch_steps(pois, starts, orders, draw.grid) / instance_extent(pois, starts)


@dataclass(frozen=True)
class ValSet:
    family: Family
    pois: np.ndarray
    high: np.ndarray
    starts: np.ndarray
    ref_steps: np.ndarray  # the local search's steps per instance


def validation_sets(
    size: int,
    seed: int,
    paper_size: int | None = None,
    families: Sequence[Family] = VAL_FAMILIES,
) -> list[ValSet]:
    """Seeded sets of ``families`` (``paper_size`` instances of the first, by default the
    paper's 5 x 5 set; ``size`` of the others) with the local search's steps as reference."""
    out = []
    for k, fam in enumerate(families):
        count = paper_size if (k == 0 and paper_size is not None) else size
        insts = family_instances(fam, count, seed + k)
        ref = np.array([order_cost(i, classical.local_search_order(i)).steps for i in insts])
        out.append(
            ValSet(
                fam,
                np.stack([i.pois_xy for i in insts]),
                np.stack([i.high for i in insts]),
                np.stack([i.starts_xy[0] for i in insts]),
                ref,
            )
        )
    return out


def validation_gaps(policy: Policy, sets: Sequence[ValSet]) -> dict[str, float]:
    """Each set's mean greedy gap (%) to the local search."""
    with eval_mode(policy):
        return {
            vs.family.name: mean_gap_pct(
                greedy_steps(policy, vs.pois, vs.high, vs.starts, vs.family.grid), vs.ref_steps
            )
            for vs in sets
        }


def initial_network(cfg: MixConfig) -> Policy:
    return default_network(TrainConfig(policy=cfg.policy, hidden=cfg.hidden))


def train_mixture(
    cfg: MixConfig,
    *,
    init: Policy | None = None,
    on_progress: Callable[[MixProgress], None] | None = None,
) -> MixResult:
    """Train ``cfg.policy`` (or continue ``init``) on the mixture until the budget ends."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    policy = init if init is not None else initial_network(cfg)
    if policy.name != cfg.policy:
        raise ValueError(f"init is a {policy.name!r} network, not {cfg.policy!r}")
    if cfg.distance_prior is not None:
        policy.set_distance_prior(cfg.distance_prior)
    policy.train()
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    paper_limit = math.inf
    result = MixResult(policy, cfg)
    best = BestWeights(policy)
    best_any = BestWeights(policy)

    def evaluate(elapsed: float, it: int) -> float:
        nonlocal paper_limit
        gaps = validation_gaps(policy, sets)
        mean = float(np.mean(list(gaps.values())))
        result.curve.append((elapsed, it, mean, gaps))
        paper = gaps[cfg.val_families[0].name]
        if not result.curve[:-1]:
            paper_limit = (
                paper + cfg.paper_slack_pct if cfg.paper_limit_pct is None else cfg.paper_limit_pct
            )
        if best.offer(policy, mean, eligible=paper <= paper_limit):
            result.best_val_gap_pct = mean
            result.kept_at = (elapsed, it)
        if best_any.offer(policy, mean):
            result.uncapped_val_gap_pct, result.uncapped_paper_gap_pct = mean, paper
            result.uncapped_at = (elapsed, it)
        return mean

    loop = UpdateLoop(policy.parameters(), opt, Budget.of(cfg), evaluate)  # the clocks start here
    sets = validation_sets(cfg.val_size, cfg.val_seed, cfg.paper_val_size, cfg.val_families)
    spec = cfg.mixture
    teachers = TeacherPool(cfg.teacher_workers if cfg.imitation > 0 else 0)

    def next_job(frac: float) -> Job:
        n_cap = None
        if cfg.curriculum > 0:
            grow = min(1.0, frac / cfg.curriculum)
            n_cap = round(spec.n_min + grow * (spec.n_max - spec.n_min))
        draw = draw_family(spec, rng, n_cap)
        count = cfg.instances_per_update(draw.n_pois)
        pois, high, starts = draw_arrays(draw, count, rng, spec.side_m)
        return teachers.submit(Job(draw, pois, high, starts, cfg.teacher_kicks))

    ahead: Job | None = None
    loop.start()
    try:
        for frac in loop:
            job = ahead if ahead is not None else next_job(frac)
            if teachers.pool is not None:  # the next update's teacher runs while this one trains
                ahead = next_job(frac)  # (its curriculum cap one update late)
            draw, pois, high, starts = job.draw, job.pois, job.high, job.starts
            count = pois.shape[0]
            batch = augmented_batch(pois, high, starts, cfg.augment)
            first = None
            per_copy = cfg.samples
            if cfg.pomo_starts:
                firsts = pomo_firsts(high, cfg.pomo_starts, rng)  # (count, k)
                per_copy = firsts.shape[1]
                first = torch.as_tensor(np.repeat(firsts, cfg.augment, axis=0).reshape(-1))
            group = cfg.augment * per_copy
            enc = policy.encode(batch)
            loss = torch.zeros(())
            if cfg.reinforce:
                dec = rollout(policy, batch, greedy=False, samples=per_copy, first=first, enc=enc)
                cost = mixture_costs(
                    draw, np.repeat(pois, group, 0), np.repeat(starts, group, 0), dec.orders.numpy()
                )
                adv = torch.as_tensor(cost - pomo_baseline(cost, group), dtype=torch.float32)
                loss = (adv * dec.logp).mean()
                if dec.logp_first is not None:
                    loss = loss + first_step_loss(dec.logp_first, adv, per_copy)
            if cfg.imitation > 0:
                teach = job.teacher()
                lp = forced_logp(
                    policy, batch, torch.as_tensor(np.repeat(teach, cfg.augment, 0)), enc=enc
                )
                loss = loss - cfg.imitation * lp.mean() / draw.n_pois
                if not cfg.reinforce:  # the cost shown is the teacher's
                    cost = mixture_costs(draw, pois, starts, teach)
            elapsed, val = loop.step(loss, count)
            kind = draw.name.split("-")[0] if draw.name != "paper" else "paper"
            kind = "grid" if kind.startswith("grid") else kind
            result.family_updates[kind] = result.family_updates.get(kind, 0) + 1
            if on_progress is not None:
                loss_f, cost_f = float(loss.detach()), float(cost.mean())
                on_progress(MixProgress(loop.iteration, elapsed, draw.name, loss_f, cost_f, val))
    finally:  # the workers stop however the loop ends
        result.teacher_cpu_s = teachers.close()
    loop.finish(policy, best)
    result.uncapped_state = best_any.state
    result.wall_s, result.cpu_s = loop.wall_s, loop.cpu_s
    result.iterations, result.instances_seen = loop.iteration, loop.instances_seen
    return result


def save_mix_checkpoint(
    result: MixResult, path_pt: str | Path, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Write ``NAME.pt`` (config + weights) and ``NAME.json`` (training statistics)."""
    save_weights(result.policy, path_pt)
    fields = {
        "train": "mixture (mavswarm.assign.train_mix)",
        **run_fields(
            result.config, result.wall_s, result.iterations, result.instances_seen, result.cpu_s
        ),
        "teacher_workers_cpu_s": round(result.teacher_cpu_s, 1),
        "family_updates": result.family_updates,
        "best_val_gap_pct": round(result.best_val_gap_pct, 3),
        # iteration 0: no later validation met the 5 x 5 cap, the weights are the initial ones
        "kept_at_s": round(result.kept_at[0], 1),
        "kept_at_iteration": result.kept_at[1],
        "validation": "greedy mean gap % to local search on "
        + ", ".join(f.name for f in result.config.val_families),
        "curve": set_curve_record(result.curve),
    }
    return write_record(path_pt, result.policy, fields, extra)


def objective(cfg: MixConfig) -> str:
    """What a run trains, in words (the learning curve's title)."""
    if not cfg.reinforce:
        return "imitation of the local search"
    return "REINFORCE + imitation" if cfg.imitation > 0 else "REINFORCE"


def plot_mix_curve(result: MixResult, path: str | Path, title: str) -> None:
    """Each validation set's greedy gap (%) to the local search against training time."""
    plot_set_curves(result.curve, path, title, "greedy gap to local search (%)")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m mavswarm.assign.train_mix",
        description="train a task-assignment policy on a mixture of instance families",
    )
    ap.add_argument("--policy", required=True, choices=sorted(NETWORKS))
    ap.add_argument(
        "--init", default=None, help="continue this checkpoint ('shipped': the packaged one)"
    )
    add_budget_options(ap, minutes=25.0)
    ap.add_argument("--tokens", type=int, default=MixConfig.tokens)
    ap.add_argument("--augment", type=int, default=8)
    ap.add_argument("--samples", type=int, default=1)
    ap.add_argument(
        "--pomo-starts",
        type=int,
        default=0,
        help="decode each copy from this many first PoI (POMO's multiple starts; 0: off)",
    )
    ap.add_argument(
        "--imitation",
        type=float,
        default=0.0,
        help="weight of the cross-entropy on the local search's orders (0: off)",
    )
    ap.add_argument("--no-reinforce", action="store_true", help="train the imitation term alone")
    ap.add_argument("--teacher-kicks", type=int, default=MixConfig.teacher_kicks)
    ap.add_argument(
        "--teacher-workers",
        type=int,
        default=0,
        help="processes computing the next update's teacher orders meanwhile (0: none)",
    )
    ap.add_argument("--lr", type=float, default=MixConfig.lr)
    ap.add_argument("--curriculum", type=float, default=MixConfig.curriculum)
    ap.add_argument("--p-paper", type=float, default=MixtureSpec.p_paper, help="5 x 5 share")
    ap.add_argument(
        "--paper-limit", type=float, default=None, help="cap on the kept 5 x 5 val gap (%%)"
    )
    ap.add_argument(
        "--paper-val-size",
        type=int,
        default=MixConfig.paper_val_size,
        help="5 x 5 validation instances (the cap's noise falls with more)",
    )
    ap.add_argument(
        "--distance-prior",
        type=float,
        default=None,
        help="train with this decoder distance prior (default: the --init checkpoint's, or 0)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    add_validation_options(ap, MixConfig.eval_every_s, MixConfig.val_size)
    ap.add_argument("--name", default=None, help="checkpoint name (default POLICY-mix)")
    ap.add_argument("--out", default=".", help="output directory")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    try:
        cfg = MixConfig(
            policy=args.policy,
            tokens=args.tokens,
            augment=args.augment,
            samples=args.samples,
            pomo_starts=args.pomo_starts,
            imitation=args.imitation,
            reinforce=not args.no_reinforce,
            teacher_kicks=args.teacher_kicks,
            teacher_workers=args.teacher_workers,
            lr=args.lr,
            curriculum=args.curriculum,
            mixture=MixtureSpec(p_paper=args.p_paper),
            paper_limit_pct=args.paper_limit,
            minutes=args.minutes,
            iterations=args.iterations,
            seed=args.seed,
            val_size=args.val_size,
            paper_val_size=args.paper_val_size,
            eval_every_s=args.eval_every,
            threads=args.threads,
            distance_prior=args.distance_prior,
        )
    except ValueError as exc:
        ap.error(str(exc))
    init = None
    if args.init:
        from mavswarm.assign.solvers import load_policy

        init = load_policy(args.policy, None if args.init == "shipped" else args.init)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = args.name or f"{args.policy}-mix"
    line = ProgressLine(sys.stderr, cfg.iterations, cfg.minutes, quiet=args.quiet)

    def progress(p: MixProgress) -> None:
        line.show(
            p.iteration, p.elapsed_s, f"{p.family:18s} cost {p.train_cost:6.3f}", p.val_gap_pct
        )

    result = train_mixture(cfg, init=init, on_progress=progress)
    line.end()
    if result.kept_at[1] <= 0 and result.iterations > 0:
        print(
            f"warning: no validation after the first met the 5 x 5 cap; {name}.pt holds the "
            "initial weights (see the curve; a larger --paper-limit keeps a trained one)",
            file=sys.stderr,
        )
    command = command_line("python -m mavswarm.assign.train_mix", argv, sys.argv)
    extra: dict[str, Any] = {"init": args.init, "command": command}
    if result.uncapped_at[1] > 0 and result.uncapped_at[1] != result.kept_at[1]:
        # a better mean than the kept one with a 5 x 5 gap over the cap: kept apart, so a
        # run whose cap refused it is not lost (and can be judged on the unseen sets)
        assert result.uncapped_state is not None
        other = copy.deepcopy(result.policy)
        other.load_state_dict(result.uncapped_state)
        save_weights(other, out / f"{name}-uncapped.pt")
        extra["uncapped"] = {
            "file": f"{name}-uncapped.pt",
            "val_gap_pct": round(result.uncapped_val_gap_pct, 3),
            "paper_gap_pct": round(result.uncapped_paper_gap_pct, 3),
            "at_s": round(result.uncapped_at[0], 1),
            "at_iteration": result.uncapped_at[1],
        }
        print(
            f"the best mean over the cap ({result.uncapped_val_gap_pct:.2f} %, 5 x 5 "
            f"{result.uncapped_paper_gap_pct:.2f} %) is in {name}-uncapped.pt",
            file=sys.stderr,
        )
    meta = save_mix_checkpoint(result, out / f"{name}.pt", extra=extra)
    plot_mix_curve(result, out / f"{name}-curve.png", f"{name}: {objective(cfg)} on the mixture")
    keys = ("policy", "train_wall_s", "train_cpu_s", "iterations", "best_val_gap_pct")
    print(json.dumps({k: meta[k] for k in keys}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
