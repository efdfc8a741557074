#!/usr/bin/env python3
"""Task assignment on the real-scenario families of issue 12, side by side in one run.

Sets (seeded, :mod:`mavswarm.assign.families`): continuous 20 PoI (4 high) against the exact
optimum, continuous 50 PoI (10 high) against the best known (OR-Tools' routing solver with a
time limit), an 8 x 8 grid with 16 PoI against the exact optimum, and 50 PoI for 2, 4 and 8
drones (makespan against the best of the methods per instance), and the paper's 5 x 5 set of
``tools/bench_assign.py`` against its cached exact optima. Rows: the shipped policies and the
mixture-trained checkpoints (``--checkpoints``, e.g. ``transformer-mix``; greedy, greedy with
the 8 symmetries, sampling, and the augmented order polished by class-respecting
2-opt/or-opt), the classical solvers and OR-Tools at several time limits. Time is CPU wall
time per instance on one thread. ``--n-multi 0`` skips the several-drone sets, ``--n 0`` the
single-drone ones. The several-drone sets also get the neural min-makespan decoder's rows
(:mod:`mavswarm.assign.policies.makespan`; ``--makespan-checkpoint``, default the packaged
one): greedy, greedy over the 8 symmetries, the best of 8 samples of each of the 8 symmetric
copies (alone and with each drone's order polished by 2-opt/or-opt), the greedy+aug8 split as
the start of the min-max local search (``+search``), and greedy decoding of the whole set as one
batch (time per instance at that batch); each several-drone row also has its makespan gap to
the min-max local search.

Run ``python tools/bench_assign_families.py --json out/bench_assign_families.json``
(``--quick`` for fewer instances; about 15 minutes by default on one core, mostly OR-Tools'
time limits). ``tools/bench_assign.py`` is the paper's grid setting.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mavswarm.assign import classical, multi, ortools_ref
from mavswarm.assign.env import PAPER_SETTING, random_instances
from mavswarm.assign.families import BENCH_FAMILIES, Family, family_instances, multi_family
from mavswarm.assign.policies.base import Policy
from mavswarm.assign.policies.makespan import (
    MakespanNet,
    load_makespan,
    neural_makespan,
    neural_makespan_batch,
)
from mavswarm.assign.problem import Instance, order_cost
from mavswarm.assign.solvers import (
    NEURAL,
    NeuralSolver,
    Solver,
    get_solver,
    load_policy,
    read_checkpoint,
    shipped_checkpoint,
)

SEED = 20_261_216
#: the paper's 5 x 5 set of ``tools/bench_assign.py`` and its cached exact optima
SEED_5X5 = 20_240_501
EXACT_CACHE_5X5 = Path(__file__).with_name("assign_exact_cache.json")
Order = np.ndarray
Row = dict[str, Any]


def log(msg: str) -> None:
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def timed(fn: Callable[[Instance], Order], insts: Sequence[Instance]) -> tuple[list[Order], float]:
    t0 = time.perf_counter()
    orders = [fn(i) for i in insts]
    return orders, 1e3 * (time.perf_counter() - t0) / len(insts)


def row(
    label: str, insts: Sequence[Instance], orders: Sequence[Order], ref: np.ndarray, ms: float
) -> Row:
    costs = [order_cost(i, o) for i, o in zip(insts, orders, strict=True)]
    steps = np.array([c.steps for c in costs])
    return {
        "solver": label,
        "ms": ms,
        "mean_steps": float(steps.mean()),
        "gap_pct": float(100 * np.mean((steps - ref) / ref)),
        "respecting_pct": float(100 * np.mean([c.priority_respecting for c in costs])),
    }


def single_family(family: Family, n: int, nets: dict[str, Policy], ref_limit_s: float) -> Row:
    insts = family_instances(family, n, SEED)
    rows: list[Row] = []
    if family.n_pois - family.n_high <= classical.MAX_EXACT_CLASS:
        log(f"{family.name}: exact optimum of {n} instances ...")
        exact, ms = timed(classical.exact_order, insts)
        ref = np.array([order_cost(i, o).steps for i, o in zip(insts, exact, strict=True)])
        ref_name = "exact"
        rows.append(row("exact", insts, exact, ref, ms))
    else:
        log(f"{family.name}: OR-Tools {ref_limit_s:g} s on {n} instances (best known) ...")
        known, ms = timed(lambda i: ortools_ref.ortools_order(i, ref_limit_s), insts)
        ref = np.array([order_cost(i, o).steps for i, o in zip(insts, known, strict=True)])
        ref_name = f"OR-Tools {ref_limit_s:g} s"
        rows.append(row(f"ortools {ref_limit_s:g}s", insts, known, ref, ms))
    for name, net in nets.items():
        for decode, aug in (("greedy", False), ("greedy", True), ("sample:8", True)):
            label = f"{name} {decode}" + ("+aug8" if aug else "")
            log(f"{family.name}: {label} ...")
            solver = NeuralSolver(net, decode=decode, augment=aug)
            orders, ms = timed(solver.solve, insts)
            rows.append(row(label, insts, orders, ref, ms))
            if decode == "greedy" and aug:
                t0 = time.perf_counter()
                polished = [
                    classical.polish_order(i, o) for i, o in zip(insts, orders, strict=True)
                ]
                ms_p = ms + 1e3 * (time.perf_counter() - t0) / len(insts)
                rows.append(row(label + " +polish", insts, polished, ref, ms_p))
    solvers: list[tuple[str, Callable[[Instance], Order]]] = [
        ("nearest", classical.nearest_order),
        ("local-search", classical.local_search_order),
        ("ortools 0.1s", lambda i: ortools_ref.ortools_order(i, 0.1)),
        ("ortools 1s", lambda i: ortools_ref.ortools_order(i, 1.0)),
    ]
    for label, fn in solvers:
        log(f"{family.name}: {label} ...")
        orders, ms = timed(fn, insts)
        rows.append(row(label, insts, orders, ref, ms))
    return {"family": family.name, "n": n, "reference": ref_name, "rows": rows}


def digest(instances: Sequence[Instance]) -> str:
    """The instance-set digest ``tools/bench_assign.py`` keys its exact cache with."""
    h = hashlib.sha256()
    for i in instances:
        h.update(json.dumps(i.to_dict(), sort_keys=True).encode())
    return h.hexdigest()[:16]


def paper_rows(nets: dict[str, Policy]) -> Row | None:
    """The paper's 5 x 5 set (1000 instances of ``tools/bench_assign.py``) against its cached
    exact optima: greedy and greedy over the 8 symmetries, decoded as one batch (time per
    instance at batch 1000). ``None`` when the cache is missing or does not match."""
    insts = random_instances(1000, PAPER_SETTING, SEED_5X5)
    if not EXACT_CACHE_5X5.is_file():
        log(f"paper 5x5: no exact cache {EXACT_CACHE_5X5.name}; skipped")
        return None
    doc = json.loads(EXACT_CACHE_5X5.read_text())
    if doc.get("digest") != digest(insts):
        log("paper 5x5: the exact cache is for other instances; skipped")
        return None
    ref = np.array(doc["steps"], float)
    rows: list[Row] = []
    for name, net in nets.items():
        for aug in (False, True):
            label = f"{name} greedy" + ("+aug8" if aug else "")
            log(f"paper-5x5: {label} ...")
            solver = NeuralSolver(net, augment=aug)
            t0 = time.perf_counter()
            orders = solver.solve_many(insts)
            ms = 1e3 * (time.perf_counter() - t0) / len(insts)
            rows.append(row(label, insts, orders, ref, ms))
    return {"family": "paper-5x5", "n": len(insts), "reference": "exact", "rows": rows}


def load_nets(
    policies: Sequence[str], checkpoints: Sequence[str], checkpoint_dir: str | None
) -> dict[str, Policy]:
    """The policies to compare, by row label: each of ``policies`` (from ``checkpoint_dir``
    when it holds ``NAME.pt``, else the shipped one) and each named checkpoint of
    ``checkpoints`` (a file in ``checkpoint_dir``, else a packaged one, e.g.
    ``transformer-mix``)."""
    nets: dict[str, Policy] = {}
    for p in policies:  # the one in checkpoint_dir when it has one, else the shipped one
        local = Path(checkpoint_dir) / f"{p}.pt" if checkpoint_dir else None
        nets[p] = load_policy(p, str(local) if local is not None and local.is_file() else None)
    for name in checkpoints:
        local = Path(checkpoint_dir) / f"{name}.pt" if checkpoint_dir else None
        path = local if local is not None and local.is_file() else shipped_checkpoint(name)
        if not path.is_file():
            log(f"no checkpoint {name!r} (in --checkpoint-dir or packaged); its rows are skipped")
            continue
        nets[name] = read_checkpoint(path)
    return nets


def split_then(solver: Solver) -> Callable[[Instance], multi.Assignment]:
    """Today's neural several-drone method: the min-max split, each part ordered by ``solver``."""
    return lambda inst: multi.min_makespan(inst, solver)


def makespan_methods(
    net: MakespanNet, nm: str = "neural makespan"
) -> list[tuple[str, Callable[[Instance], multi.Assignment]]]:
    """The neural min-makespan decoder's rows: one instance at a time."""
    return [
        (f"{nm} greedy", lambda i: neural_makespan(i, net)),
        (f"{nm} greedy+aug8", lambda i: neural_makespan(i, net, augment=8)),
        (f"{nm} sample:8+aug8", lambda i: neural_makespan(i, net, samples=8, augment=8)),
        (
            f"{nm} sample:8+aug8 +2opt",
            lambda i: neural_makespan(i, net, samples=8, augment=8, polish="2opt"),
        ),
        (
            f"{nm} greedy+aug8 +search",
            lambda i: neural_makespan(i, net, augment=8, polish="search"),
        ),
    ]


def multi_family_rows(
    m: int,
    n: int,
    nets: dict[str, Policy],
    limit_s: float,
    makespan_nets: dict[str, MakespanNet],
) -> Row:
    family = multi_family(m)
    insts = family_instances(family, n, SEED + m)
    ls = get_solver("local-search")
    methods: list[tuple[str, Callable[[Instance], multi.Assignment]]] = [
        ("min-max local-search", lambda i: multi.min_makespan(i, ls)),
    ]
    for name, net in nets.items():
        methods.append((f"min-makespan split + {name} order", split_then(NeuralSolver(net))))
    for nm, mnet in makespan_nets.items():
        methods.extend(makespan_methods(mnet, nm))
    methods.append((f"ortools {limit_s:g}s", lambda i: multi.ortools_makespan(i, limit_s)))
    spans: dict[str, np.ndarray] = {}
    out: list[Row] = []

    def record(label: str, res: Sequence[multi.Assignment], ms: float) -> None:
        spans[label] = np.array([r.makespan for r in res])
        out.append(
            {
                "method": label,
                "ms": ms,
                "respecting_pct": float(100 * np.mean([r.priority_respecting for r in res])),
            }
        )

    for label, fn in methods:
        log(f"{m} drones: {label} ...")
        t0 = time.perf_counter()
        res = [fn(i) for i in insts]
        record(label, res, 1e3 * (time.perf_counter() - t0) / n)
    for nm, mnet in makespan_nets.items():
        for aug in (1, 8):
            label = f"{nm} greedy{'+aug8' if aug > 1 else ''}, batch of {n}"
            log(f"{m} drones: {label} ...")
            t0 = time.perf_counter()
            res = neural_makespan_batch(insts, mnet, augment=aug)
            record(label, res, 1e3 * (time.perf_counter() - t0) / n)
    best = np.min(np.stack(list(spans.values())), axis=0)
    ls_span = spans["min-max local-search"]
    for r in out:
        s = spans[str(r["method"])]
        r["makespan"] = float(s.mean())
        r["gap_pct"] = float(100 * np.mean((s - best) / best))
        r["ls_gap_pct"] = float(100 * np.mean((s - ls_span) / ls_span))
    return {"drones": m, "family": family.name, "n": n, "rows": out}


def print_tables(single: Sequence[Row], several: Sequence[Row]) -> None:
    """The single-drone tables (gap per row) and the several-drone tables (makespan gap)."""
    for t in single:
        print(f"\n{t['family']}, {t['n']} seeded instances, 1 drone; gap to {t['reference']}")
        print(f"{'solver':34s} {'ms':>8s} {'steps':>8s} {'gap %':>7s} {'prio %':>6s}")
        for r in t["rows"]:
            print(
                f"{r['solver']!s:34s} {r['ms']:8.2f} {r['mean_steps']:8.2f} "
                f"{r['gap_pct']:7.2f} {r['respecting_pct']:6.1f}"
            )
    for t in several:
        print(
            f"\n{t['family']}: {t['drones']} drones, {t['n']} seeded instances; makespan "
            "gap to the best method per instance and to the min-max local search"
        )
        print(
            f"{'method':44s} {'ms':>8s} {'makespan':>9s} {'gap %':>7s} {'vs LS %':>7s} "
            f"{'prio %':>6s}"
        )
        for r in t["rows"]:
            print(
                f"{r['method']!s:44s} {r['ms']:8.1f} {r['makespan']:9.2f} "
                f"{r['gap_pct']:7.2f} {r['ls_gap_pct']:7.2f} {r['respecting_pct']:6.1f}"
            )


def load_makespan_nets(spec: str | None) -> dict[str, MakespanNet]:
    """The neural makespan decoders of ``--makespan-checkpoint``: '' the packaged one (rows
    "neural makespan ..."), ``None`` none, else comma-separated files (rows "neural makespan
    [STEM] ...", so that several are compared in one run)."""
    if spec is None:
        return {}
    if not spec:
        try:
            return {"neural makespan": load_makespan()}
        except FileNotFoundError:
            log("no neural makespan checkpoint; its rows are skipped")
            return {}
    return {f"neural makespan [{Path(p).stem}]": load_makespan(p) for p in spec.split(",") if p}


def run(
    n: int,
    n_multi: int,
    policies: Sequence[str],
    ref_limit_s: float,
    multi_limit_s: float,
    checkpoint_dir: str | None = None,
    checkpoints: Sequence[str] = (),
    paper: bool = True,
    makespan_checkpoint: str | None = "",
) -> dict[str, object]:
    torch.set_num_threads(1)
    nets = load_nets(policies, checkpoints, checkpoint_dir)
    single = [single_family(f, n, nets, ref_limit_s) for f in BENCH_FAMILIES] if n > 0 else []
    makespan_nets = load_makespan_nets(makespan_checkpoint)
    if paper and n > 0:
        table = paper_rows(nets)
        if table is not None:
            single.append(table)
    drones = (2, 4, 8) if n_multi > 0 else ()
    several = [multi_family_rows(m, n_multi, nets, multi_limit_s, makespan_nets) for m in drones]
    print_tables(single, several)
    return {"seed": SEED, "single": single, "several": several}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, help="write all results here")
    ap.add_argument("--n", type=int, default=50, help="instances per single-drone family (0: none)")
    ap.add_argument(
        "--n-multi", type=int, default=20, help="instances per drone count (0: no drones rows)"
    )
    ap.add_argument("--policies", default="pointer,transformer", help=f"of {','.join(NEURAL)}")
    ap.add_argument(
        "--checkpoints",
        default="transformer-mix,pointer-mix",
        help="more rows: checkpoint names (in --checkpoint-dir, else packaged); '' for none",
    )
    ap.add_argument("--no-paper", action="store_true", help="skip the 5 x 5 paper set")
    ap.add_argument("--ref-limit-s", type=float, default=5.0, help="OR-Tools, best known")
    ap.add_argument("--multi-limit-s", type=float, default=5.0, help="OR-Tools, several drones")
    ap.add_argument("--checkpoint-dir", default=None)
    ap.add_argument(
        "--makespan-checkpoint",
        default="",
        help="the neural makespan decoder (default: the packaged one; 'none': no such rows;"
        " comma-separated files: each its own rows)",
    )
    ap.add_argument("--quick", action="store_true", help="n=10, n-multi=5, limits 1 s")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.n_multi, args.ref_limit_s, args.multi_limit_s = 10, 5, 1.0, 1.0
    if not ortools_ref.ortools_available():
        log("OR-Tools is needed for the best-known reference: pip install 'mavswarm[ortools]'")
        return 2
    res = run(
        args.n,
        args.n_multi,
        [p for p in args.policies.split(",") if p],
        args.ref_limit_s,
        args.multi_limit_s,
        args.checkpoint_dir,
        [c for c in args.checkpoints.split(",") if c],
        not args.no_paper,
        None if args.makespan_checkpoint == "none" else args.makespan_checkpoint,
    )
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
