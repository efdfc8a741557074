#!/usr/bin/env python3
"""Benchmark of the path planners: Tables II and III of Ganesan et al. side by side with ours.

Usage: tools/bench_planning.py --json PATH [--seeds N] [--figdir DIR] [--sens-seeds M]

Rows follow the paper; each row reports the best of 3 runs on the fixed mission
(missions/paper-2d.json / paper-3d.json; the 3 runs differ in the noise seed), the mean and sd
over ``--seeds`` generated worlds, collisions, minimum separation and the ratio to two bounds
(see docs/planning.md). It also times the potential-field step and the wavefront (one core),
runs a one-factor-at-a-time sensitivity sweep and writes the figures (PNG, Agg).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from mavswarm.planning import order  # noqa: E402
from mavswarm.planning.costs import LOSSES, loss_grad, loss_value  # noqa: E402
from mavswarm.planning.delta import adaptive_delta  # noqa: E402
from mavswarm.planning.improved import ImprovedConfig  # noqa: E402
from mavswarm.planning.kinematic import PlannerSpec, SimConfig, WavefrontSpec, simulate  # noqa: E402
from mavswarm.planning.potential import PFConfig, PFInputs, init_state, step  # noqa: E402
from mavswarm.planning.scenarios import WorldOptions, paper_2d, paper_3d  # noqa: E402
from mavswarm.planning.wavefront import distance_transform  # noqa: E402
from mavswarm.scenario import Scenario, load_scenario  # noqa: E402

ADAPTIVE = ((1.0, 1.0), (2.0, 1.0), (4.0, 1.0), (1.0, 2.0))


@dataclass(frozen=True)
class Row:
    name: str
    spec: PlannerSpec
    paper: int | None
    n_drones: int = 2
    corner_cutting: bool = True  # False: the wavefront keeps clear of obstacle corners


def rows_2d() -> list[Row]:
    r = [
        Row("L1", PFConfig(loss="l1"), 137),
        Row("MSE", PFConfig(loss="mse"), 228),
        Row("log-cosh", PFConfig(loss="logcosh"), 122),
        Row("Huber d=0.5", PFConfig(loss="huber", delta=0.5), 221),
        Row("Huber d=1.0", PFConfig(loss="huber", delta=1.0), 94),
    ]
    paper = (121, 138, 185, 173)
    r += [
        Row(f"adaptive a={a:g} b={b:g}", PFConfig(loss="huber", adaptive=(a, b)), p)
        for (a, b), p in zip(ADAPTIVE, paper, strict=True)
    ]
    r += [
        Row("Wavefront, 1 drone", WavefrontSpec(), 113, 1),
        Row("Wavefront, 2 drones", WavefrontSpec(), None),
        Row("improved (nav-PF + filter)", ImprovedConfig(), None),
        Row(
            "improved, 0.3 m clearance", ImprovedConfig(clearance_m=0.3), None, corner_cutting=False
        ),
        Row(
            "hybrid (Huber 1 + filter + fallback)",
            ImprovedConfig(nominal=PFConfig(loss="huber", delta=1.0)),
            None,
        ),
    ]
    return r


def rows_3d() -> list[Row]:
    r = [Row("L1", PFConfig(loss="l1", dims=3), 561)]
    paper = (309, 371, 469, 524)
    r += [
        Row(f"adaptive a={a:g} b={b:g}", PFConfig(loss="huber", adaptive=(a, b), dims=3), p)
        for (a, b), p in zip(ADAPTIVE, paper, strict=True)
    ]
    r += [
        Row("improved (nav-PF + filter)", ImprovedConfig(dims=3), None),
        Row(
            "improved, 0.3 m clearance",
            ImprovedConfig(dims=3, clearance_m=0.3),
            None,
            corner_cutting=False,
        ),
        Row(
            "hybrid (adaptive 1,1 + filter + fallback)",
            ImprovedConfig(dims=3, nominal=PFConfig(loss="huber", adaptive=(1.0, 1.0), dims=3)),
            None,
        ),
    ]
    return r


@dataclass
class Prepared:
    scenario: Scenario
    orders: dict[int, list[list[int]]]  # by number of drones
    lb_free: dict[int, float]  # priority-free optimum over the split (sum over drones)
    lb_prio: dict[int, float]  # length of the given (priority-respecting optimal) order
    wf: order.WavefrontPlanner
    wf_no_corners: order.WavefrontPlanner


def prepare(s: Scenario, order_mode: str = "optimal") -> Prepared:
    wf = order.lattice_planner(s)
    orders: dict[int, list[list[int]]] = {}
    lb_free: dict[int, float] = {}
    lb_prio: dict[int, float] = {}
    for n in (1, 2):
        groups = order.split_and_order(s, n)
        o = order.optimal_orders(s, groups, wf) if order_mode == "optimal" else groups
        orders[n] = o
        lb_free[n] = float(sum(order.lower_bound_steps(s, groups, wf)))
        lb_prio[n] = float(sum(order.order_length_steps(s, o, wf)))
    return Prepared(s, orders, lb_free, lb_prio, wf, order.lattice_planner(s, corner_cutting=False))


def run_row(row: Row, prep: Prepared, seed: int, sim: SimConfig) -> dict[str, Any]:
    res = simulate(
        prep.scenario,
        row.spec,
        prep.orders[row.n_drones],
        seed=seed,
        cfg=sim,
        wavefront=prep.wf if row.corner_cutting else prep.wf_no_corners,
    )
    return {
        "total": res.total_steps,
        "makespan": res.makespan,
        "complete": res.complete,
        "obst": res.obstacle_collisions,
        "drone": res.drone_collisions,
        "min_sep": res.min_separation_m,
        "path": float(sum(res.path_length_m)),
        "ratio_prio": res.total_steps / prep.lb_prio[row.n_drones],
        "ratio_free": res.total_steps / prep.lb_free[row.n_drones],
    }


def progress(msg: str) -> None:
    print(f"\r{msg:<78}", end="", file=sys.stderr, flush=True)


def table(
    title: str, rows: list[Row], fixed: Prepared, worlds: list[Prepared], sim: SimConfig
) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for ri, row in enumerate(rows):
        progress(f"{title}: row {ri + 1}/{len(rows)} {row.name}")
        best = [run_row(row, fixed, k, sim) for k in range(3)]
        many = []
        for w, prep in enumerate(worlds):
            many.append(run_row(row, prep, w, sim))
        tot = np.array([m["total"] for m in many], dtype=float)
        out.append(
            {
                "row": row.name,
                "paper": row.paper,
                "drones": row.n_drones,
                "best_of_3": int(min(b["total"] for b in best)),
                "best_of_3_complete": all(b["complete"] for b in best),
                "mean": float(tot.mean()),
                "sd": float(tot.std(ddof=1)) if len(tot) > 1 else 0.0,
                "makespan_mean": float(np.mean([m["makespan"] for m in many])),
                "complete": int(sum(m["complete"] for m in many)),
                "worlds": len(many),
                "obst_coll_mean": float(np.mean([m["obst"] for m in many])),
                "obst_coll_total": int(sum(m["obst"] for m in many)),
                "drone_coll_total": int(sum(m["drone"] for m in many)),
                "min_sep_m": float(min(m["min_sep"] for m in many)),
                "ratio_prio": float(np.mean([m["ratio_prio"] for m in many])),
                "ratio_free": float(np.mean([m["ratio_free"] for m in many])),
                "ratio_prio_max": float(max(m["ratio_prio"] for m in many)),
                "runs": many,
            }
        )
    progress("")
    print("", file=sys.stderr)
    return out


def print_table(title: str, res: list[dict[str, Any]]) -> None:
    print(f"\n### {title}\n")
    print(
        "| planner | paper | ours best of 3 | ours mean ± sd | makespan | done | "
        "obst. coll./run | drone coll. | min sep | ratio LB_order | ratio LB_free |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in res:
        paper = "-" if r["paper"] is None else str(r["paper"])
        star = "" if r["best_of_3_complete"] else "*"
        sep = "-" if r["drones"] == 1 else f"{r['min_sep_m']:.2f}"
        print(
            f"| {r['row']} | {paper} | {r['best_of_3']}{star} | {r['mean']:.1f} ± "
            f"{r['sd']:.1f} | {r['makespan_mean']:.1f} | {r['complete']}/{r['worlds']} | "
            f"{r['obst_coll_mean']:.2f} | {r['drone_coll_total']} | {sep} | "
            f"{r['ratio_prio']:.3f} | {r['ratio_free']:.3f} |"
        )


def timings() -> dict[str, Any]:
    rng = np.random.default_rng(0)
    out: dict[str, Any] = {}
    for label, cfg in (
        ("pf_step_huber_fixed_3d", PFConfig(dims=3)),
        ("pf_step_adaptive_3d", PFConfig(dims=3, adaptive=(1.0, 1.0))),
        ("pf_step_adaptive_2d", PFConfig(dims=2, adaptive=(1.0, 1.0))),
    ):
        d = cfg.dims
        pos = rng.uniform(0, 60, (100, d))
        c = rng.uniform(0, 60, (200, d))
        boxes = np.stack([c - 0.5, c + 0.5], axis=1)
        st = init_state(pos, cfg)
        inp = PFInputs(rng.uniform(0, 60, (100, d)), np.ones(100, dtype=bool), boxes)
        ts = []
        for _ in range(300):
            t0 = time.perf_counter()
            st = step(st, inp, cfg, rng)
            ts.append(time.perf_counter() - t0)
        out[label] = {"median_ms": 1e3 * float(np.median(ts)), "min_ms": 1e3 * float(min(ts))}
    growth = []
    for side in (100, 200, 300, 400, 500, 700, 1000):
        blk = np.zeros((side, side), dtype=bool)
        blk[side // 5 : 4 * side // 5, side // 2] = True
        blk[side // 4, side // 10 : 9 * side // 10] = True
        ts = []
        for _ in range(5 if side <= 500 else 2):
            t0 = time.perf_counter()
            dist = distance_transform(blk, (side // 2, side // 2 + 3))
            if dist.max() <= side // 2:
                raise RuntimeError("the wave did not cross the timing grid")
            ts.append(time.perf_counter() - t0)
        growth.append(
            {
                "cells": side * side,
                "ms": 1e3 * float(min(ts)),
                "ns_per_cell": 1e9 * float(min(ts)) / (side * side),
            }
        )
    out["wavefront_2d_growth"] = growth
    out["wavefront_2d_500x500_ms"] = next(g["ms"] for g in growth if g["cells"] == 250000)
    blk3 = np.zeros((60, 60, 60), dtype=bool)
    t0 = time.perf_counter()
    distance_transform(blk3, (30, 30, 30))
    out["wavefront_3d_60^3_ms"] = 1e3 * (time.perf_counter() - t0)
    return out


def sensitivity(n_seeds: int, sim: SimConfig) -> list[dict[str, Any]]:
    base_rows = [
        Row("L1", PFConfig(loss="l1"), 137),
        Row("MSE", PFConfig(loss="mse"), 228),
        Row("Huber 0.5", PFConfig(loss="huber", delta=0.5), 221),
        Row("Huber 1.0", PFConfig(loss="huber", delta=1.0), 94),
        Row("adapt 1,1", PFConfig(loss="huber", adaptive=(1.0, 1.0)), 121),
        Row("adapt 2,1", PFConfig(loss="huber", adaptive=(2.0, 1.0)), 138),
        Row("adapt 4,1", PFConfig(loss="huber", adaptive=(4.0, 1.0)), 185),
        Row("adapt 1,2", PFConfig(loss="huber", adaptive=(1.0, 2.0)), 173),
    ]
    pf_variants: list[tuple[str, dict[str, Any], WorldOptions, str]] = [
        ("baseline", {}, WorldOptions(), "optimal"),
        ("lr 0.5", {"lr": 0.5}, WorldOptions(), "optimal"),
        ("no speed limit", {"max_step_m": 1e6}, WorldOptions(), "optimal"),
        ("l2 step norm", {"step_norm": "l2"}, WorldOptions(), "optimal"),
        ("o = obstacle centre", {"obstacle_point": "centre"}, WorldOptions(), "optimal"),
        ("rep weight 0.5", {"rep_weight": 0.5}, WorldOptions(), "optimal"),
        ("rep weight 2", {"rep_weight": 2.0}, WorldOptions(), "optimal"),
        ("FoV 4 x 4", {"fov_m": 4.0}, WorldOptions(), "optimal"),
        ("no noise", {"noise_m": 0.0}, WorldOptions(), "optimal"),
        ("noise 1.0", {"noise_m": 1.0}, WorldOptions(), "optimal"),
        ("5 obstacles", {}, WorldOptions(n_obstacles=5), "optimal"),
        ("20 obstacles", {}, WorldOptions(n_obstacles=20), "optimal"),
        ("obstacles 2 x 2", {}, WorldOptions(obstacle_size_m=2.0), "optimal"),
        ("PoI spacing 5", {}, WorldOptions(spacing_m=5.0), "optimal"),
        ("order: NN", {}, WorldOptions(), "nn"),
        ("spawns off-lattice", {}, WorldOptions(spawn_jitter_m=0.45), "optimal"),
    ]
    out: list[dict[str, Any]] = []
    cache: dict[tuple[WorldOptions, str], list[Prepared]] = {}
    for vi, (label, over, wopt, omode) in enumerate(pf_variants):
        progress(f"sensitivity {vi + 1}/{len(pf_variants)}: {label}")
        key = (wopt, omode)
        if key not in cache:
            cache[key] = [prepare(paper_2d(s, wopt), omode) for s in range(n_seeds)]
        worlds = cache[key]
        entry: dict[str, Any] = {"variant": label}
        for row in base_rows:
            assert isinstance(row.spec, PFConfig)
            spec = replace(row.spec, **over)
            runs = [
                run_row(Row(row.name, spec, row.paper), w, k, sim) for k, w in enumerate(worlds)
            ]
            entry[row.name] = {
                "sum_mean": float(np.mean([r["total"] for r in runs])),
                "makespan_mean": float(np.mean([r["makespan"] for r in runs])),
                "complete": int(sum(r["complete"] for r in runs)),
                "obst": float(np.mean([r["obst"] for r in runs])),
            }
        out.append(entry)
    progress("")
    print("", file=sys.stderr)
    return out


def print_sensitivity(sens: list[dict[str, Any]]) -> None:
    names = [k for k in sens[0] if k not in ("variant", "_n")]
    print(
        "\n### Sensitivity (2D, summed steps, mean over worlds; "
        "[incomplete runs] and obstacle collisions per run in brackets)\n"
    )
    print("| variant | " + " | ".join(names) + " |")
    print("|---|" + "---:|" * len(names))
    for e in sens:
        cells = []
        for n in names:
            v = e[n]
            inc = (
                f" [{e['_n'] - v['complete']} inc.]"
                if "_n" in e and v["complete"] < e["_n"]
                else ""
            )
            cells.append(f"{v['sum_mean']:.0f} ({v['obst']:.1f}){inc}")
        print(f"| {e['variant']} | " + " | ".join(cells) + " |")


def figures(figdir: Path, fixed2: Prepared, fixed3: Prepared, sim: SimConfig) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figdir.mkdir(parents=True, exist_ok=True)
    written: list[str] = []
    e = np.linspace(-3, 3, 601)
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for name in LOSSES:
        lab: str = "Huber δ=1" if name == "huber" else name
        ax[0].plot(e, loss_value(e, name, 1.0), label=lab)
        ax[1].plot(e, loss_grad(e, name, 1.0), label=lab)
    ax[0].plot(e, loss_value(e, "huber", 0.5), "--", label="Huber δ=0.5")
    ax[1].plot(e, loss_grad(e, "huber", 0.5), "--", label="Huber δ=0.5")
    ax[0].set(title="loss per coordinate", xlabel="x_i - y_i", ylim=(0, 5))
    ax[1].set(title="gradient", xlabel="x_i - y_i", ylim=(-3, 3))
    ax[0].legend()
    fig.tight_layout()
    p = figdir / "losses.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    written.append(str(p))

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for axi, (dims, fov) in zip(ax, ((2, 2.0), (3, 2.0)), strict=True):
        f = fov**dims
        o = np.linspace(0, f, 200)
        for a, b in ADAPTIVE:
            axi.plot(o, adaptive_delta(o, fov, dims, a, b), label=f"α={a:g}, β={b:g}")
        axi.set(
            title=f"{dims}D: FoV edge d={fov:g}, F={f:g}",
            xlabel="F ∩ O",
            ylabel="δ",
            ylim=(0, 0.5 * fov * 1.05),
        )
        axi.legend()
    fig.tight_layout()
    p = figdir / "adaptive_delta.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    written.append(str(p))

    rec = replace(sim, record=True)
    cases: list[tuple[Prepared, list[tuple[str, PlannerSpec]], str]] = [
        (
            fixed2,
            [
                ("Huber δ=1", PFConfig(loss="huber")),
                ("adaptive (1,1)", PFConfig(loss="huber", adaptive=(1.0, 1.0))),
                ("improved", ImprovedConfig()),
            ],
            "trajectories_2d.png",
        ),
        (
            fixed3,
            [
                ("L1", PFConfig(loss="l1", dims=3)),
                ("adaptive (1,1)", PFConfig(loss="huber", adaptive=(1.0, 1.0), dims=3)),
                ("improved", ImprovedConfig(dims=3)),
            ],
            "trajectories_3d.png",
        ),
    ]
    for prep, specs, fname in cases:
        s = prep.scenario
        three = s.dims == 3
        fig = plt.figure(figsize=(5 * len(specs), 5))
        for k, (lab, spec) in enumerate(specs):
            res = simulate(s, spec, prep.orders[2], seed=0, cfg=rec, wavefront=prep.wf)
            tr = res.trajectory
            assert tr is not None
            axk: Any = fig.add_subplot(1, len(specs), k + 1, projection="3d" if three else None)
            for b in s.box_array():
                lo, hi = b[0], b[1]
                if three:
                    xs = [lo[0], hi[0], hi[0], lo[0], lo[0]]
                    ys = [lo[1], lo[1], hi[1], hi[1], lo[1]]
                    axk.plot(xs, ys, [hi[2]] * 5, color="tab:blue", lw=0.8)
                    for cx, cy in zip(xs[:4], ys[:4], strict=True):
                        axk.plot([cx, cx], [cy, cy], [0, hi[2]], color="tab:blue", lw=0.5)
                else:
                    axk.add_patch(
                        plt.Rectangle(
                            (lo[0], lo[1]),
                            hi[0] - lo[0],
                            hi[1] - lo[1],
                            color="tab:blue",
                            alpha=0.6,
                        )
                    )
            pts = s.poi_array()
            pr = s.priority_array()
            cols = np.where(pr, "red", "black")
            if three:
                axk.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=cols, marker="*", s=40)
                for d in range(tr.shape[1]):
                    axk.plot(tr[:, d, 0], tr[:, d, 1], tr[:, d, 2], lw=1)
            else:
                axk.scatter(pts[:, 0], pts[:, 1], c=cols, marker="*", s=60, zorder=3)
                for d in range(tr.shape[1]):
                    axk.plot(tr[:, d, 0], tr[:, d, 1], lw=1, marker=".", ms=2)
                axk.set_aspect("equal")
            axk.set_title(f"{lab}: {res.total_steps} steps, {res.obstacle_collisions} coll.")
        fig.tight_layout()
        p = figdir / fname
        fig.savefig(p, dpi=100)
        plt.close(fig)
        written.append(str(p))
    return written


def load_fixed(path: Path, fallback: Callable[[int], Scenario]) -> Scenario:
    return load_scenario(path) if path.exists() else fallback(0)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, type=Path, help="write all results here")
    ap.add_argument("--seeds", type=int, default=20, help="generated worlds per row (>= 1)")
    ap.add_argument("--sens-seeds", type=int, default=8, help="worlds per sensitivity cell")
    ap.add_argument(
        "--figdir",
        type=Path,
        default=None,
        help="figure directory (default: next to the JSON file)",
    )
    ap.add_argument("--max-ticks", type=int, default=1500)
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")
    sim = SimConfig(max_ticks=args.max_ticks)
    t0 = time.perf_counter()
    progress("preparing worlds (orders and lower bounds)")
    fixed2 = prepare(load_fixed(ROOT / "missions" / "paper-2d.json", paper_2d))
    fixed3 = prepare(load_fixed(ROOT / "missions" / "paper-3d.json", paper_3d))
    worlds2, worlds3 = [], []
    for s in range(args.seeds):
        progress(f"preparing worlds {s + 1}/{args.seeds}")
        worlds2.append(prepare(paper_2d(s)))
        worlds3.append(prepare(paper_3d(s)))
    print("", file=sys.stderr)
    t2 = table("Table II (2D)", rows_2d(), fixed2, worlds2, sim)
    t3 = table("Table III (3D)", rows_3d(), fixed3, worlds3, sim)
    progress("timings")
    tm = timings()
    sens = sensitivity(args.sens_seeds, sim)
    for e in sens:
        e["_n"] = args.sens_seeds
    figdir = args.figdir or args.json.parent / "figures"
    progress("figures")
    figs = figures(figdir, fixed2, fixed3, sim)
    progress("")
    print("", file=sys.stderr)

    print_table(f"Table II analogue: 2D, 2 drones, 25 PoI ({args.seeds} worlds)", t2)
    print_table(f"Table III analogue: 3D, 2 drones, 25 PoI ({args.seeds} worlds)", t3)
    print("\nSteps are summed over the drones (see docs/planning.md); * = some run incomplete.")
    print(
        f"LB_order (fixed mission, 2 drones): 2D {fixed2.lb_prio[2]:.0f}, "
        f"3D {fixed3.lb_prio[2]:.0f}; LB_free: 2D {fixed2.lb_free[2]:.0f}, "
        f"3D {fixed3.lb_free[2]:.0f}; 1 drone 2D LB_order {fixed2.lb_prio[1]:.0f} "
        f"(2-opt order), MST bound {fixed2.lb_free[1]:.0f}"
    )
    print_sensitivity(sens)
    print("\n### Timings (one core)\n")
    for k, v in tm.items():
        if k != "wavefront_2d_growth":
            print(f"- {k}: {v}")
    print(
        "- wavefront 2D growth: "
        + ", ".join(
            f"{g['cells']} cells {g['ms']:.1f} ms ({g['ns_per_cell']:.0f} ns/cell)"
            for g in tm["wavefront_2d_growth"]
        )
    )
    print("\nfigures: " + ", ".join(figs))
    doc = {
        "table2": t2,
        "table3": t3,
        "timings": tm,
        "sensitivity": sens,
        "figures": figs,
        "seeds": args.seeds,
        "elapsed_s": time.perf_counter() - t0,
        "fixed_bounds": {
            "2d": [fixed2.lb_prio, fixed2.lb_free],
            "3d": [fixed3.lb_prio, fixed3.lb_free],
        },
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(doc, indent=1, default=str) + "\n", encoding="utf-8")
    print(f"\nwrote {args.json} in {doc['elapsed_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
