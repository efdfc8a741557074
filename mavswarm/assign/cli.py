"""Command lines ``mavswarm assign`` and ``mavswarm train`` (contract: ``docs/assign.md``).

``mavswarm assign INSTANCES.json --policy NAME [--agents M] [--decode greedy|sample:K|beam:K]
[--multi makespan|plug] [--augment] [--checkpoint PATH] --out ORDERS.json`` reads a JSON list of
instances and writes one result object per instance (orders per drone, ``steps``,
``high_done``, ``makespan``, ``priority_respecting``). The whole input is validated before
anything is computed; on bad input the error names the instance and field, the exit status
is 2 and no output file is written. The ``--out`` destination is checked before the work too.

Supported sizes (``docs/robustness.md``), refused at once beyond: :data:`MAX_POIS` PoI and
:data:`MAX_AGENTS` drones per instance (the exact DP: 21 PoI per priority class). A run over
many instances reports its progress on stderr. Results are strict JSON (never ``NaN`` or
``Infinity``).

``mavswarm train --policy NAME [...] --out DIR`` trains with REINFORCE and writes
``DIR/NAME.pt``, ``DIR/NAME.json`` (config and training statistics) and
``DIR/NAME-curve.png`` (validation greedy steps over time), with a progress line on stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from mavswarm.errors import InputError, MavswarmError
from mavswarm.files import check_output

MAX_POIS = 1000  #: per instance; two drones' makespan split on 1,000 PoI takes about a minute
MAX_AGENTS = 100


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=str(path.parent) or ".", prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def assign_main(argv: Sequence[str]) -> int:
    from mavswarm.assign import multi, solvers
    from mavswarm.assign.problem import load_instances

    ap = argparse.ArgumentParser(
        prog="mavswarm assign", description="predict PoI visiting orders for instances"
    )
    ap.add_argument("instances", help="JSON list of instances (docs/assign.md)")
    ap.add_argument(
        "--policy",
        required=True,
        help="pointer, transformer, seq2seq, seq2seq-attn, exact, nearest, "
        "local-search (ortools where installed)",
    )
    ap.add_argument(
        "--agents",
        type=int,
        default=None,
        help="number of drones (default: every start of the instance)",
    )
    ap.add_argument("--decode", default="greedy", help="greedy | sample:K | beam:K")
    ap.add_argument(
        "--augment",
        action="store_true",
        help="neural policies: decode the 8 symmetric copies, keep the best",
    )
    ap.add_argument(
        "--multi",
        default="makespan",
        choices=("makespan", "plug"),
        help="several drones: min-makespan split (default) or plug-and-play",
    )
    ap.add_argument("--checkpoint", default=None, help="neural policies: checkpoint file")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--out", required=True, help="where to write the orders JSON")
    args = ap.parse_args(list(argv))
    try:
        solvers.parse_decode(args.decode)
    except ValueError as exc:
        ap.error(str(exc))
    if args.agents is not None and not 1 <= args.agents <= MAX_AGENTS:
        ap.error(f"--agents must be 1..{MAX_AGENTS}")
    if not 1 <= args.threads <= 256:
        ap.error("--threads must be 1..256")
    if args.policy not in solvers.NEURAL and args.checkpoint is not None:
        ap.error("--checkpoint applies to the neural policies only")
    try:
        check_output(args.out, "--out")
        instances = load_instances(args.instances)
        for i, inst in enumerate(instances):
            if inst.n_pois > MAX_POIS:
                raise InputError(
                    f"{inst.n_pois} PoI; mavswarm assign supports at most {MAX_POIS} per instance",
                    source=args.instances,
                    field=f"instances[{i}].pois",
                )
            if inst.n_agents > MAX_AGENTS and (args.agents or inst.n_agents) > MAX_AGENTS:
                raise InputError(
                    f"{inst.n_agents} starts; mavswarm assign supports at most {MAX_AGENTS} drones",
                    source=args.instances,
                    field=f"instances[{i}].starts",
                )
        if args.agents is not None:
            for i, inst in enumerate(instances):
                if inst.n_agents < args.agents:
                    raise InputError(
                        f"--agents {args.agents} but only {inst.n_agents} start(s)",
                        source=args.instances,
                        field=f"instances[{i}].starts",
                    )
            instances = [inst.with_starts(inst.starts_xy[: args.agents]) for inst in instances]
        if args.policy == "exact":
            from mavswarm.assign.classical import MAX_EXACT_CLASS

            for i, inst in enumerate(instances):
                nh = int(inst.high.sum())
                if max(nh, inst.n_pois - nh) > MAX_EXACT_CLASS:
                    raise InputError(
                        f"exact supports at most {MAX_EXACT_CLASS} PoI per priority class",
                        source=args.instances,
                        field=f"instances[{i}].pois",
                    )
        import torch

        torch.set_num_threads(max(1, args.threads))
        solver = solvers.get_solver(
            args.policy, decode=args.decode, checkpoint=args.checkpoint, augment=args.augment
        )
    except (MavswarmError, ValueError, FileNotFoundError) as exc:
        print(f"mavswarm assign: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    results = []
    shown = t0
    big = max(inst.n_pois for inst in instances)
    if big > 200 and any(inst.n_agents > 1 for inst in instances):
        print(
            f"mavswarm assign: instances of up to {big} PoI: splitting among the drones "
            "(up to a minute per instance)",
            file=sys.stderr,
            flush=True,
        )
    for k, inst in enumerate(instances):
        results.append(multi.assign(inst, solver, args.multi).to_dict())
        now = time.perf_counter()
        if now - shown > 2.0:
            shown = now
            print(
                f"mavswarm assign: {k + 1}/{len(instances)} instances, {now - t0:.0f} s",
                file=sys.stderr,
                flush=True,
            )
    wall = time.perf_counter() - t0
    out = Path(args.out)
    try:
        text = "[\n" + ",\n".join(json.dumps(r, allow_nan=False) for r in results) + "\n]\n"
    except ValueError:
        print(
            "mavswarm assign: a result is not finite (NaN or Infinity is not JSON); nothing "
            "written",
            file=sys.stderr,
        )
        return 2
    try:
        _write_atomic(out, text)
    except OSError as exc:
        print(
            f"mavswarm assign: {out}: --out: cannot write: {exc.strerror or exc}", file=sys.stderr
        )
        return 2
    print(
        f"mavswarm assign: {len(results)} instance(s) with {args.policy} in {wall:.3f} s -> {out}",
        file=sys.stderr,
    )
    return 0


def plot_curve(
    curve: list[tuple[float, int, float]], path: Path, title: str, reference: float | None = None
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([c[0] / 60 for c in curve], [c[2] for c in curve], marker=".")
    if reference is not None:
        ax.axhline(reference, color="k", ls="--", lw=0.8, label="exact optimum (approx.)")
        ax.legend()
    ax.set_xlabel("training time (min)")
    ax.set_ylabel("validation mean steps (greedy)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


#: ``mavswarm train`` ranges: (option, attribute, low, high); a training batch holds
#: batch x augment x samples rollouts of grid^2 PoI, so these keep one update in memory.
TRAIN_RANGES: tuple[tuple[str, str, float, float], ...] = (
    ("--grid", "grid", 1, 31),
    ("--batch", "batch", 1, 4096),
    ("--samples", "samples", 1, 64),
    ("--hidden", "hidden", 1, 1024),
    ("--val-size", "val_size", 1, 100_000),
    ("--threads", "threads", 1, 256),
    ("--iterations", "iterations", 0, 10_000_000),
    ("--minutes", "minutes", 0.01, 7 * 24 * 60),
    ("--eval-every", "eval_every", 0, 1e9),
    ("--lr", "lr", 1e-9, 10.0),
)


def _check_train_sizes(args: argparse.Namespace) -> None:
    import math

    for option, attr, lo, hi in TRAIN_RANGES:
        v = getattr(args, attr)
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"{option} must be within {lo:g}..{hi:g}, got {v:g}")


def train_main(argv: Sequence[str]) -> int:
    from mavswarm.assign.policies.networks import NETWORKS
    from mavswarm.assign.reinforce_baseline import REINFORCE_BASELINES
    from mavswarm.assign.train import REWARDS, Progress, TrainConfig, save_checkpoint, train
    from mavswarm.assign.training import ProgressLine

    ap = argparse.ArgumentParser(
        prog="mavswarm train", description="train a task-assignment policy with REINFORCE"
    )
    ap.add_argument("--policy", required=True, choices=sorted(NETWORKS))
    ap.add_argument("--grid", type=int, default=5)
    ap.add_argument("--pois", type=int, default=None, help="PoI per instance (default grid^2)")
    ap.add_argument("--high", type=int, default=None, help="high PoI (default pois // 5)")
    ap.add_argument("--minutes", type=float, default=10.0, help="wall-time budget")
    ap.add_argument("--iterations", type=int, default=0, help="stop after N updates instead")
    ap.add_argument("--batch", type=int, default=64, help="instances per update")
    ap.add_argument("--augment", type=int, default=8, help="symmetric copies per instance")
    ap.add_argument("--samples", type=int, default=1, help="sampled orders per copy")
    ap.add_argument("--baseline", default="pomo", choices=REINFORCE_BASELINES)
    ap.add_argument("--reward", default="order", choices=REWARDS)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--eval-every", type=float, default=60.0, help="seconds between validations")
    ap.add_argument("--val-size", type=int, default=256)
    ap.add_argument("--init", default=None, help="continue from this checkpoint")
    ap.add_argument("--out", default=".", help="output directory")
    ap.add_argument("--quiet", action="store_true", help="no progress line")
    args = ap.parse_args(list(argv))
    pois = args.pois if args.pois is not None else args.grid**2
    high = args.high if args.high is not None else pois // 5
    try:
        cfg = TrainConfig(
            policy=args.policy,
            grid=args.grid,
            n_pois=pois,
            n_high=high,
            batch=args.batch,
            augment=args.augment,
            samples=args.samples,
            baseline=args.baseline,
            reward=args.reward,
            lr=args.lr,
            minutes=args.minutes,
            iterations=args.iterations,
            seed=args.seed,
            hidden=args.hidden,
            val_size=args.val_size,
            eval_every_s=args.eval_every,
            threads=args.threads,
        )
        if not 0 < pois <= args.grid**2 or not 0 <= high <= pois:
            raise ValueError(f"need 0 < pois <= grid^2 and 0 <= high <= pois ({pois}, {high})")
        _check_train_sizes(args)
    except ValueError as exc:
        ap.error(str(exc))
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        ap.error(f"--out {args.out}: is a file; give a directory")
    init = None
    if args.init:
        from mavswarm.assign.solvers import read_checkpoint

        try:
            init = read_checkpoint(args.init, "--init")
        except InputError as exc:
            print(f"mavswarm train: {exc}", file=sys.stderr)
            return 2
        if init.name != args.policy:
            ap.error(f"--init holds a {init.name!r} network, not {args.policy!r}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(
            f"mavswarm train: {out}: --out: cannot create: {exc.strerror or exc}", file=sys.stderr
        )
        return 2
    line = ProgressLine(
        sys.stderr, args.iterations, args.minutes, val_format="val {:6.2f}", quiet=args.quiet
    )
    total = f"{args.iterations} it" if args.iterations else f"{args.minutes:.1f} min"

    def progress(p: Progress) -> None:
        line.show(p.iteration, p.elapsed_s, f"/ {total} train {p.train_cost:6.2f}", p.val_steps)

    result = train(cfg, init=init, on_progress=progress)
    line.end()
    pt = out / f"{args.policy}.pt"
    meta = save_checkpoint(result, pt, extra={"init": args.init})
    plot_curve(
        result.curve,
        out / f"{args.policy}-curve.png",
        f"{args.policy}: REINFORCE ({args.baseline} baseline)",
    )
    print(
        json.dumps(
            {
                k: meta[k]
                for k in (
                    "policy",
                    "parameters",
                    "train_wall_s",
                    "iterations",
                    "best_val_greedy_steps",
                )
            }
        )
    )
    return 0
