#!/usr/bin/env python3
"""Benchmark of the task-assignment policies: the paper's Table I analogue and more.

Reference: Ganesan et al. (NYU), Table I (parameters, CPU wall time, time steps of Seq2Seq,
Seq2Seq-attention, Transformer and Pointer Net on a 5 x 5 grid).

On ``--n`` fixed seeded instances of the paper's setting (5 x 5 grid, a PoI on every cell,
5 of them high, one drone on a random cell) it reports per policy and classical solver:
parameters, CPU wall time per instance (one thread; batch 1 and batch 1000), mean steps, mean
gap to the exact priority-respecting optimum (two-stage Held-Karp), the share of
priority-respecting orders. Then 10 x 10 grids with 50 PoI (10 high; gap against the best
classical solver per instance) and two- and four-drone makespans on the 5 x 5 setting.

The exact optima of the 5 x 5 set are cached in ``tools/assign_exact_cache.json`` (recomputed
when missing or when the instance set changes). Run: ``python tools/bench_assign.py --json
bench.json`` (about 10 minutes on one core); ``--quick`` for a smaller run.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from mavswarm.assign import classical, multi
from mavswarm.assign.env import LARGE_SETTING, PAPER_SETTING, GridSetting, random_instances
from mavswarm.assign.problem import Instance, order_cost
from mavswarm.assign.solvers import NEURAL, NeuralSolver, Solver, get_solver, load_policy

CACHE = Path(__file__).with_name("assign_exact_cache.json")
SEED_5X5 = 20_240_501
SEED_10X10 = 20_240_502
SEED_MULTI = 20_240_503
PAPER_TABLE = {  # Table I of the paper: parameters, CPU wall time (ms), time steps
    "seq2seq": (103516, 15.6, 60),
    "seq2seq-attn": (161564, 22.3, 55),
    "transformer": (111140, 16.4, 55),
    "pointer": (116736, 31.2, 56),
}


def log(msg: str) -> None:
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def digest(instances: Sequence[Instance]) -> str:
    h = hashlib.sha256()
    for i in instances:
        h.update(json.dumps(i.to_dict(), sort_keys=True).encode())
    return h.hexdigest()[:16]


def exact_steps(instances: Sequence[Instance], cache: Path) -> tuple[np.ndarray, float]:
    """Exact optimum per instance (cached) and the mean DP wall time per instance (s)."""
    key = digest(instances)
    if cache.is_file():
        doc = json.loads(cache.read_text())
        if doc.get("digest") == key:
            return np.array(doc["steps"], float), float(doc["wall_s_per_instance"])
    out = []
    t0 = time.perf_counter()
    for k, inst in enumerate(instances):
        out.append(order_cost(inst, classical.exact_order(inst)).steps)
        if k % 20 == 0:
            el = time.perf_counter() - t0
            sys.stderr.write(f"\rexact DP {k + 1}/{len(instances)} {el:6.0f} s")
            sys.stderr.flush()
    wall = (time.perf_counter() - t0) / len(instances)
    sys.stderr.write("\n")
    cache.write_text(
        json.dumps(
            {
                "digest": key,
                "n": len(instances),
                "seed": SEED_5X5,
                "wall_s_per_instance": wall,
                "steps": out,
            }
        )
        + "\n"
    )
    return np.array(out, float), wall


def time_batch1(solver: Solver, instances: Sequence[Instance], count: int) -> float:
    """Mean seconds per instance solving one instance per call."""
    sub = list(instances[:count])
    solver.solve(sub[0])  # warm-up
    t0 = time.perf_counter()
    for inst in sub:
        solver.solve(inst)
    return (time.perf_counter() - t0) / len(sub)


def evaluate(solver: Solver, instances: Sequence[Instance]) -> tuple[list[np.ndarray], float]:
    t0 = time.perf_counter()
    orders = solver.solve_many(instances)
    return orders, (time.perf_counter() - t0) / len(instances)


def stats(
    instances: Sequence[Instance], orders: Sequence[np.ndarray], ref: np.ndarray
) -> dict[str, float]:
    costs = [order_cost(i, o) for i, o in zip(instances, orders, strict=True)]
    steps = np.array([c.steps for c in costs])
    perm = all(
        sorted(o.tolist()) == list(range(i.n_pois)) for i, o in zip(instances, orders, strict=True)
    )
    return {
        "mean_steps": float(steps.mean()),
        "gap_pct": float(100 * np.mean((steps - ref) / ref)),
        "optimal_pct": float(100 * np.mean(steps <= ref + 1e-9)),
        "respecting_pct": float(100 * np.mean([c.priority_respecting for c in costs])),
        "all_permutations": float(perm),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, help="write all results here")
    ap.add_argument("--n", type=int, default=1000, help="5 x 5 instances")
    ap.add_argument("--n-large", type=int, default=200, help="10 x 10 instances")
    ap.add_argument("--n-multi", type=int, default=50, help="instances per drone count")
    ap.add_argument("--batch1", type=int, default=200, help="instances timed at batch 1")
    ap.add_argument("--checkpoint-dir", default=None, help="use checkpoints from here")
    ap.add_argument("--policies", default=",".join(NEURAL))
    ap.add_argument("--quick", action="store_true", help="n=200, n-large=40, n-multi=20")
    ap.add_argument("--exact-only", action="store_true", help="only build the exact cache")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.n_large, args.n_multi, args.batch1 = 200, 40, 20, 50
    torch.set_num_threads(1)
    policies = [p for p in args.policies.split(",") if p]
    insts = random_instances(args.n, PAPER_SETTING, SEED_5X5)
    cache = CACHE if args.n == 1000 else CACHE.with_name(f"assign_exact_cache_{args.n}.json")
    ref, cached_wall = exact_steps(insts, cache)
    if args.exact_only:
        log(f"exact: mean {ref.mean():.3f} steps, {cached_wall * 1e3:.0f} ms/instance")
        return 0
    results: dict[str, object] = {
        "n_5x5": args.n,
        "exact_mean_steps": float(ref.mean()),
        "seeds": [SEED_5X5, SEED_10X10, SEED_MULTI],
    }

    def ckpt(name: str) -> str | None:
        return str(Path(args.checkpoint_dir) / f"{name}.pt") if args.checkpoint_dir else None

    rows: list[dict[str, object]] = []
    nets = {name: load_policy(name, ckpt(name)) for name in policies}
    decodes = [("greedy", False), ("greedy", True), ("sample:8", True), ("beam:8", False)]
    for name, net in nets.items():
        for dec, aug in decodes:
            label = dec + ("+aug8" if aug else "")
            solver = NeuralSolver(net, decode=dec, augment=aug)
            log(f"{name} {label} ...")
            orders, t_batch = evaluate(solver, insts)
            t1 = time_batch1(
                solver,
                insts,
                args.batch1 if dec == "greedy" and not aug else max(20, args.batch1 // 10),
            )
            rows.append(
                {
                    "policy": name,
                    "decode": label,
                    "params": net.n_parameters(),
                    "ms_batch1": 1e3 * t1,
                    "ms_batch1000": 1e3 * t_batch,
                    **stats(insts, orders, ref),
                }
            )
    heuristics: list[tuple[str, Callable[[Instance], np.ndarray], int]] = [
        ("nearest", classical.nearest_order, args.n),
        ("local-search", classical.local_search_order, args.n),
    ]
    if classical.ortools_available():
        heuristics.append(("ortools", classical.ortools_order, min(args.n, 200)))
    for name, fn, count in heuristics:
        log(f"{name} ...")
        sub = insts[:count]
        t0 = time.perf_counter()
        orders = [fn(i) for i in sub]
        t = (time.perf_counter() - t0) / count
        rows.append(
            {
                "policy": name,
                "decode": "-",
                "params": 0,
                "ms_batch1": 1e3 * t,
                "ms_batch1000": 1e3 * t,
                **stats(sub, orders, ref[:count]),
            }
        )
    log("exact (timing 20 instances) ...")
    t0 = time.perf_counter()
    for inst in insts[:20]:
        classical.exact_order(inst)
    exact_wall = (time.perf_counter() - t0) / 20
    rows.append(
        {
            "policy": "exact",
            "decode": "-",
            "params": 0,
            "ms_batch1": 1e3 * exact_wall,
            "ms_batch1000": 1e3 * exact_wall,
            "mean_steps": float(ref.mean()),
            "gap_pct": 0.0,
            "optimal_pct": 100.0,
            "respecting_pct": 100.0,
            "all_permutations": 1.0,
        }
    )
    results["table_5x5"] = rows
    print(
        f"\n5x5 grid, 25 PoI (5 high), 1 drone, {args.n} seeded instances; exact optimum "
        f"mean {ref.mean():.2f} steps. Time: CPU, 1 thread, ms per instance."
    )
    print(
        f"{'policy':13s} {'decode':15s} {'params':>7s} {'ms b=1':>8s} {'ms b=1000':>9s} "
        f"{'steps':>6s} {'gap %':>6s} {'opt %':>6s} {'prio %':>6s} | paper: params ms steps"
    )
    for r in rows:
        paper = PAPER_TABLE.get(str(r["policy"]))
        ptxt = f"{paper[0]:>7d} {paper[1]:5.1f} {paper[2]:3d}" if paper else ""
        print(
            f"{r['policy']!s:13s} {r['decode']!s:15s} {r['params']:>7d} "
            f"{r['ms_batch1']:8.2f} {r['ms_batch1000']:9.3f} {r['mean_steps']:6.2f} "
            f"{r['gap_pct']:6.2f} {r['optimal_pct']:6.1f} {r['respecting_pct']:6.1f} | {ptxt}"
        )

    # 10 x 10 grids, 50 PoI
    large = random_instances(args.n_large, LARGE_SETTING, SEED_10X10)
    base_orders: dict[str, list[np.ndarray]] = {}  # the classical solvers' orders
    for name, fn in (
        ("nearest", classical.nearest_order),
        ("local-search", classical.local_search_order),
    ):
        log(f"10x10 {name} ...")
        base_orders[name] = [fn(i) for i in large]
    best = np.min(
        [
            [order_cost(i, o).steps for i, o in zip(large, os_, strict=True)]
            for os_ in base_orders.values()
        ],
        axis=0,
    )
    lrows: list[dict[str, object]] = []
    for name, os_ in base_orders.items():
        lrows.append({"policy": name, "decode": "-", **stats(large, os_, best)})
    for name, net in nets.items():
        for dec, aug in decodes[:2]:
            label = dec + ("+aug8" if aug else "")
            log(f"10x10 {name} {label} ...")
            orders, t_b = evaluate(NeuralSolver(net, decode=dec, augment=aug), large)
            lrows.append(
                {
                    "policy": name,
                    "decode": label,
                    "ms_batch": 1e3 * t_b,
                    **stats(large, orders, best),
                }
            )
            if aug:  # the policy's order polished by class-respecting 2-opt/or-opt (hybrid)
                polished = [
                    classical.polish_order(i, o) for i, o in zip(large, orders, strict=True)
                ]
                lrows.append(
                    {
                        "policy": name,
                        "decode": label + " +2opt/or-opt",
                        **stats(large, polished, best),
                    }
                )
    results["table_10x10"] = lrows
    print(
        f"\n10x10 grid, 50 PoI (10 high), 1 drone, {args.n_large} seeded instances; gap to "
        f"the best classical solver per instance (mean {best.mean():.2f} steps)."
    )
    print(f"{'policy':13s} {'decode':15s} {'steps':>6s} {'gap %':>6s} {'prio %':>6s}")
    for r in lrows:
        print(
            f"{r['policy']!s:13s} {r['decode']!s:15s} {r['mean_steps']:6.2f} "
            f"{r['gap_pct']:6.2f} {r['respecting_pct']:6.1f}"
        )

    # several drones
    mrows: list[dict[str, object]] = []
    best_net = "transformer" if "transformer" in nets else next(iter(nets), None)
    for m in (2, 4):
        minst = random_instances(args.n_multi, GridSetting(5, 25, 5, m), SEED_MULTI + m)
        methods: list[tuple[str, Callable[[Instance, Solver], multi.Assignment], Solver]] = []
        ls = get_solver("local-search")
        if best_net is not None:
            pol = NeuralSolver(nets[best_net])
            methods += [
                (f"plug-and-play {best_net}", multi.plug_and_play, pol),
                (f"min-makespan {best_net}", multi.min_makespan, pol),
            ]
        methods += [
            ("plug-and-play local-search", multi.plug_and_play, ls),
            ("min-max local-search", multi.min_makespan, ls),
        ]
        for label, method, solver_m in methods:
            log(f"{m} drones {label} ...")
            t0 = time.perf_counter()
            res = [method(i, solver_m) for i in minst]
            t = (time.perf_counter() - t0) / len(minst)
            mrows.append(
                {
                    "drones": m,
                    "method": label,
                    "makespan": float(np.mean([r.makespan for r in res])),
                    "steps": float(np.mean([r.steps for r in res])),
                    "high_done": float(np.mean([r.high_done for r in res])),
                    "respecting_pct": float(100 * np.mean([r.priority_respecting for r in res])),
                    "ms_per_instance": 1e3 * t,
                }
            )
    results["table_multi"] = mrows
    print(
        f"\nSeveral drones, 5x5 grid, 25 PoI (5 high), {args.n_multi} seeded instances per "
        "drone count; means."
    )
    print(
        f"{'M':>2s} {'method':30s} {'makespan':>8s} {'steps':>7s} {'high_done':>9s} "
        f"{'prio %':>6s} {'ms':>7s}"
    )
    for r in mrows:
        print(
            f"{r['drones']:>2d} {r['method']!s:30s} {r['makespan']:8.2f} {r['steps']:7.2f} "
            f"{r['high_done']:9.2f} {r['respecting_pct']:6.1f} {r['ms_per_instance']:7.1f}"
        )
    Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
