"""REINFORCE for the neural min-makespan decoder (:mod:`mavswarm.assign.policies.makespan`).

References: Williams (1992) REINFORCE; Kwon et al., "POMO" (2020), the shared baseline; Kool
et al. (2019) and Cao et al., "DAN" (2021), min-max routing by policy gradient.

Every update draws a drone count ``M`` (``m_min .. m_max``) and a PoI count ``N``
(``n_min .. n_max``), then ``tokens / (augment * samples * N)`` instances like
:func:`mavswarm.assign.families.multi_family` (PoI and starts uniform in a 100 m square, a
``high_min_frac .. high_max_frac`` share of high PoI). Each instance is decoded in its
``augment`` symmetric copies with ``samples`` sampled decodings each; the cost of a decoding is
its makespan plus ``distance_weight`` times the mean steps per drone (a tie-break that keeps the
drones that do not set the makespan on short routes), divided by the instance's extent (the
normalisation of the network input); the baseline is the mean cost of the instance's decodings.

**Imitation** (``imitation``, a decoder of the per-drone rule): instead of sampling, every
update forces the decoder through the min-max local search's routes of its instances
(:func:`mavswarm.assign.multi.min_makespan`, the validation's reference itself, with
``teacher_rounds``), each symmetric copy alike, and minimises the routes' negative
log-likelihood per PoI (its stops included). ``teacher_workers`` processes solve the next
update's instances while this one trains; the instances are the serial run's (the draws do
not depend on the training).

The decoder starts from the single-drone ``transformer-mix`` checkpoint; its new several-drone
terms learn at ``new_lr_factor`` times the learning rate. Validation (every ``eval_every_s``):
greedy decodings of fixed seeded sets of ``multi_family(M)`` for ``val_drones``, their mean
makespan gap (%) to the min-max local search (:func:`mavswarm.assign.multi.min_makespan` with
the classical local search); the weights kept are those of the best validation.
``python -m mavswarm.assign.train_makespan`` is the command line (progress bar, checkpoint and
JSON record, learning-curve plot). The budget loop, best-weights keeping, record and plot are
those all trainers share (:mod:`mavswarm.assign.training`).
"""

from __future__ import annotations

import argparse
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

from mavswarm.assign import multi
from mavswarm.assign.classical import ClassicalSolver
from mavswarm.assign.families import family_instances, multi_family
from mavswarm.assign.policies.makespan import (
    MakespanNet,
    decode,
    from_transformer,
    instances_batch,
    make_multi_batch,
    save_makespan,
    teacher_tensor,
)
from mavswarm.assign.problem import Instance
from mavswarm.assign.reinforce_baseline import pomo_baseline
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

#: the decoder's several-drone terms, not in the single-drone transformer it starts from
NEW_MODULES = frozenset({"ctx_others", "key_feat", "logit_feat"})


@dataclass(frozen=True)
class MakespanConfig:
    m_min: int = 2
    m_max: int = 8
    n_min: int = 20
    n_max: int = 60
    high_min_frac: float = 0.1
    high_max_frac: float = 0.3
    side_m: float = 100.0
    tokens: int = 6_000  # rollouts x PoI per update
    min_batch: int = 4
    augment: int = 8
    samples: int = 2
    distance_weight: float = 0.05
    lr: float = 2e-4
    new_lr_factor: float = 10.0  # the learning rate of the new several-drone terms, x lr
    lr_final_fraction: float = 0.1
    clip_grad: float = 1.0
    minutes: float = 25.0
    iterations: int = 0  # 0: until the time budget is spent
    seed: int = 0
    val_drones: tuple[int, ...] = (2, 4, 8)
    val_size: int = 12
    val_seed: int = 424_242
    val_augment: int = 1  # validation: greedy over this many symmetric copies, the best kept
    eval_every_s: float = 120.0
    threads: int = 1
    imitation: bool = False  # the local search's routes instead of REINFORCE
    teacher_rounds: int = 200  # the teacher's max_rounds (multi.min_makespan)
    teacher_workers: int = 0  # processes solving the next update's instances (0: none)

    def __post_init__(self) -> None:
        if not 1 <= self.m_min <= self.m_max or not 1 <= self.n_min <= self.n_max:
            raise ValueError(f"bad drone or PoI counts {self}")
        if not 1 <= self.augment <= 8 or self.samples < 1 or self.min_batch < 1:
            raise ValueError("augment must be 1..8, samples and min_batch >= 1")
        if not 1 <= self.val_augment <= 8:
            raise ValueError(f"val_augment must be 1..8, got {self.val_augment}")
        if self.teacher_rounds < 0 or self.teacher_workers < 0:
            raise ValueError("teacher_rounds and teacher_workers must be >= 0")

    def instances_per_update(self, n_pois: int) -> int:
        per = self.augment * (1 if self.imitation else self.samples) * n_pois
        return max(self.min_batch, self.tokens // per)


@dataclass
class MakespanProgress:
    iteration: int
    elapsed_s: float
    drones: int
    n_pois: int
    train_cost: float
    val_gap_pct: float | None = None


@dataclass
class MakespanResult:
    net: MakespanNet
    config: MakespanConfig
    wall_s: float = 0.0
    cpu_s: float = 0.0
    iterations: int = 0
    instances_seen: int = 0
    best_val_gap_pct: float = math.inf
    teacher_workers_cpu_s: float = 0.0
    # (elapsed s, iteration, mean gap %, {set: gap %})
    curve: list[tuple[float, int, float, dict[str, float]]] = field(default_factory=list)


def draw_instances(
    cfg: MakespanConfig, rng: np.random.Generator, m: int, n: int, count: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B, N, 2) PoI, (B, N) high flags, (B, M, 2) starts in the ``side_m`` square."""
    pois = rng.uniform(0.0, cfg.side_m, (count, n, 2))
    starts = rng.uniform(0.0, cfg.side_m, (count, m, 2))
    frac = float(rng.uniform(cfg.high_min_frac, cfg.high_max_frac))
    n_high = int(min(n, max(1, round(frac * n))))
    rank = np.argsort(np.argsort(rng.random((count, n)), axis=1), axis=1)
    return pois, rank < n_high, starts


def teacher_routes(
    pois: np.ndarray, high: np.ndarray, starts: np.ndarray, max_rounds: int
) -> list[tuple[tuple[int, ...], ...]]:
    """The min-max local search's per-drone routes of each instance (metres, Euclidean)."""
    ls = ClassicalSolver("local-search")
    return [
        multi.min_makespan(Instance(starts[i], pois[i], high[i], None, 1.0), ls, max_rounds).orders
        for i in range(pois.shape[0])
    ]


@dataclass
class _Draw:
    m: int
    n: int
    pois: np.ndarray
    high: np.ndarray
    starts: np.ndarray
    routes: Future[list[tuple[tuple[int, ...], ...]]] | None = None

    @property
    def count(self) -> int:
        return int(self.pois.shape[0])


class _Teachers:
    """The teacher in ``workers`` spawned processes (0: in this one, when asked)."""

    def __init__(self, workers: int, max_rounds: int) -> None:
        self.max_rounds = max_rounds
        self._spawned = SpawnedWorkers(workers)
        self.pool = self._spawned.pool

    def submit(self, draw: _Draw) -> _Draw:
        if self.pool is not None:
            args = (draw.pois, draw.high, draw.starts, self.max_rounds)
            draw.routes = self.pool.submit(teacher_routes, *args)
        return draw

    def routes(self, draw: _Draw) -> list[tuple[tuple[int, ...], ...]]:
        if draw.routes is not None:
            return draw.routes.result()
        return teacher_routes(draw.pois, draw.high, draw.starts, self.max_rounds)

    def close(self) -> float:
        """Stop the workers; their CPU seconds."""
        return self._spawned.close()


@dataclass(frozen=True)
class MultiValSet:
    name: str
    instances: list[Instance]
    ref_makespan: np.ndarray  # the min-max local search's makespan per instance


def validation_sets(cfg: MakespanConfig) -> list[MultiValSet]:
    ls = ClassicalSolver("local-search")
    out = []
    for m in cfg.val_drones:
        fam = multi_family(m)
        insts = family_instances(fam, cfg.val_size, cfg.val_seed + m)
        ref = np.array([multi.min_makespan(i, ls).makespan for i in insts])
        out.append(MultiValSet(fam.name, insts, ref))
    return out


def greedy_makespans(net: MakespanNet, insts: Sequence[Instance], augment: int = 1) -> np.ndarray:
    """Greedy makespans (steps) of instances that share drone and PoI counts, one batch; with
    ``augment``, the best of each instance's first ``augment`` symmetric copies."""
    with torch.no_grad():
        dec = decode(net, instances_batch(insts, augment), greedy=True)
    return dec.makespan.double().numpy().reshape(len(insts), augment).min(axis=1)


def validation_gaps(
    net: MakespanNet, sets: Sequence[MultiValSet], augment: int = 1
) -> dict[str, float]:
    """Each set's mean greedy makespan gap (%) to the min-max local search (with
    ``augment``: greedy over that many symmetric copies, the best kept)."""
    with eval_mode(net):
        return {
            vs.name: mean_gap_pct(greedy_makespans(net, vs.instances, augment), vs.ref_makespan)
            for vs in sets
        }


def train_makespan(
    cfg: MakespanConfig,
    net: MakespanNet,
    *,
    on_progress: Callable[[MakespanProgress], None] | None = None,
) -> MakespanResult:
    """Train ``net`` until the budget ends; the best validation's weights are kept."""
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    net.train()
    new = [p for k, p in net.named_parameters() if k.split(".")[0] in NEW_MODULES]
    old = [p for k, p in net.named_parameters() if k.split(".")[0] not in NEW_MODULES]
    opt = torch.optim.Adam(
        [{"params": old, "scale": 1.0}, {"params": new, "scale": cfg.new_lr_factor}], lr=cfg.lr
    )
    result = MakespanResult(net, cfg)
    best = BestWeights(net)

    def evaluate(elapsed: float, it: int) -> float | None:
        if not sets:
            return None
        gaps = validation_gaps(net, sets, cfg.val_augment)
        mean = float(np.mean(list(gaps.values())))
        result.curve.append((elapsed, it, mean, gaps))
        if best.offer(net, mean):
            result.best_val_gap_pct = mean
        return mean

    if cfg.imitation and not net.per_drone:
        raise ValueError("imitation needs a decoder of the per-drone rule (the teacher's)")
    loop = UpdateLoop(net.parameters(), opt, Budget.of(cfg), evaluate)  # the clocks start here
    sets = validation_sets(cfg) if cfg.val_drones and cfg.val_size > 0 else []
    group = cfg.augment * cfg.samples

    def draw() -> _Draw:
        m = int(rng.integers(cfg.m_min, cfg.m_max + 1))
        n = int(rng.integers(cfg.n_min, cfg.n_max + 1))
        return _Draw(m, n, *draw_instances(cfg, rng, m, n, cfg.instances_per_update(n)))

    teachers = _Teachers(cfg.teacher_workers if cfg.imitation else 0, cfg.teacher_rounds)
    try:
        nxt = teachers.submit(draw())
        loop.start()
        for _ in loop:
            cur = nxt
            nxt = teachers.submit(draw())  # its teacher (if any) works while this one trains
            mb = make_multi_batch(cur.pois, cur.high, cur.starts, None, 1.0, cfg.augment)
            if cfg.imitation:
                copies = [r for r in teachers.routes(cur) for _ in range(cfg.augment)]
                dec = decode(net, mb, greedy=True, teacher=teacher_tensor(copies, cur.n))
                loss = -dec.logp.mean() / cur.n
                cost = float(loss.detach())
            else:
                dec = decode(net, mb, greedy=False, samples=cfg.samples)
                scale = mb.scale.repeat_interleave(cfg.samples).double().numpy()
                clock = dec.clock.double().numpy() / scale[:, None]  # normalised units
                costs = clock.max(1) + cfg.distance_weight * clock.mean(1)
                adv = torch.as_tensor(costs - pomo_baseline(costs, group), dtype=torch.float32)
                loss = (adv * dec.logp).mean()
                cost = float(costs.mean())
            elapsed, val = loop.step(loss, cur.count)
            if on_progress is not None:
                on_progress(MakespanProgress(loop.iteration, elapsed, cur.m, cur.n, cost, val))
    finally:
        result.teacher_workers_cpu_s = teachers.close()
    loop.finish(net, best if sets else None)
    result.wall_s, result.cpu_s = loop.wall_s, loop.cpu_s
    result.iterations, result.instances_seen = loop.iteration, loop.instances_seen
    return result


def save_makespan_checkpoint(
    result: MakespanResult, path_pt: str | Path, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Write ``NAME.pt`` (config + weights) and ``NAME.json`` (training statistics)."""
    save_makespan(result.net, path_pt)
    fields = {
        "train": (
            "imitation of the min-max local search" if result.config.imitation else "REINFORCE"
        )
        + ", several drones (mavswarm.assign.train_makespan)",
        "decoder_rule": "per-drone priority, with stops" if result.net.per_drone else "global",
        **run_fields(
            result.config, result.wall_s, result.iterations, result.instances_seen, result.cpu_s
        ),
        "best_val_gap_pct": round(result.best_val_gap_pct, 3),
        "validation": "greedy"
        + (
            f" (best of {result.config.val_augment} symmetric copies)"
            if result.config.val_augment > 1
            else ""
        )
        + " mean makespan gap % to the min-max local search on "
        + ", ".join(f"continuous-50x{m}" for m in result.config.val_drones),
        "curve": set_curve_record(result.curve),
    }
    if result.config.teacher_workers > 0 and result.config.imitation:
        fields["teacher_workers_cpu_s"] = round(result.teacher_workers_cpu_s, 1)
    return write_record(path_pt, result.net, fields, extra)


def plot_curve(result: MakespanResult, path: str | Path, title: str) -> None:
    """Each validation set's greedy makespan gap (%) against training time."""
    plot_set_curves(result.curve, path, title, "greedy makespan gap to min-max local search (%)")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m mavswarm.assign.train_makespan",
        description="train the neural min-makespan decoder (several drones) by REINFORCE",
    )
    ap.add_argument(
        "--init",
        default="transformer-mix",
        help="a transformer checkpoint to start from (name of a packaged one or a path)",
    )
    add_budget_options(ap, MakespanConfig.minutes)
    ap.add_argument("--tokens", type=int, default=MakespanConfig.tokens)
    ap.add_argument("--samples", type=int, default=MakespanConfig.samples)
    ap.add_argument("--lr", type=float, default=MakespanConfig.lr)
    ap.add_argument("--augment", type=int, default=MakespanConfig.augment)
    ap.add_argument(
        "--per-drone",
        action="store_true",
        help="decode by the per-drone priority rule, with stops (a new stop head)",
    )
    ap.add_argument(
        "--imitation",
        action="store_true",
        help="imitate the min-max local search's routes (implies --per-drone)",
    )
    ap.add_argument("--teacher-rounds", type=int, default=MakespanConfig.teacher_rounds)
    ap.add_argument(
        "--teacher-workers",
        type=int,
        default=0,
        help="processes solving the next update's instances meanwhile (0: none)",
    )
    ap.add_argument(
        "--val-augment",
        type=int,
        default=MakespanConfig.val_augment,
        help="validate greedy over this many symmetric copies (the best kept): 8 for a decoder"
        " used over the 8 symmetries",
    )
    ap.add_argument("--seed", type=int, default=0)
    add_validation_options(ap, MakespanConfig.eval_every_s, MakespanConfig.val_size)
    ap.add_argument("--name", default=MakespanNet.name, help="checkpoint name")
    ap.add_argument("--out", default=".", help="output directory")
    ap.add_argument("--plot", default=None, help="learning-curve PNG (default OUT/NAME-curve.png)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    cfg = MakespanConfig(
        tokens=args.tokens,
        samples=args.samples,
        lr=args.lr,
        augment=args.augment,
        imitation=args.imitation,
        teacher_rounds=args.teacher_rounds,
        teacher_workers=args.teacher_workers,
        minutes=args.minutes,
        iterations=args.iterations,
        seed=args.seed,
        eval_every_s=args.eval_every,
        val_size=args.val_size,
        val_augment=args.val_augment,
    )
    init = Path(args.init)
    if not init.is_file():
        from mavswarm.assign.solvers import shipped_checkpoint

        init = shipped_checkpoint(args.init)
    net = from_transformer(init, per_drone=args.per_drone or args.imitation)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    line = ProgressLine(sys.stderr, cfg.iterations, cfg.minutes, quiet=args.quiet)

    def progress(p: MakespanProgress) -> None:
        text = f"M={p.drones} N={p.n_pois:2d} cost {p.train_cost:6.3f}"
        line.show(p.iteration, p.elapsed_s, text, p.val_gap_pct)

    result = train_makespan(cfg, net, on_progress=progress)
    line.end()
    command = command_line("python -m mavswarm.assign.train_makespan", argv, sys.argv)
    meta = save_makespan_checkpoint(
        result, out / f"{args.name}.pt", extra={"init": args.init, "command": command}
    )
    if result.curve:
        plot = Path(args.plot) if args.plot else out / f"{args.name}-curve.png"
        how = "imitation" if cfg.imitation else "REINFORCE"
        plot_curve(result, plot, f"{args.name}: {how}, 2-8 drones")
    keys = ("policy", "train_wall_s", "train_cpu_s", "iterations", "best_val_gap_pct")
    print(json.dumps({k: meta[k] for k in keys}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
