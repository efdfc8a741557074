#!/usr/bin/env python3
"""What the same planner work costs right after the loop idled, against back to back.

Usage: tools/bench_wake.py [--json PATH] [--drones N] [--ticks T] [--idle-ms MS]
       [--repeats K]

A loop in flight waits ~100 ms for each position message. ``bench_tick --idle-ms`` shows that
the tick's work then costs several times its back-to-back CPU; this tool asks whether that is
a cost per unit of work (the work itself is slower, so less work would shrink it in
proportion) or a fixed cost per wake-up (the first microseconds after the idle period are
slow whatever runs in them). It records ``bench_tick``'s generated world with ``--drones``
drones, replays drone 0's planner ticks once to collect their inputs, then times ``k`` =
1, 2, 4 consecutive ``plan_step`` calls on those inputs (fresh copies of the state and the
random generator each time), warm (back to back) and after a sleep of ``--idle-ms``, in CPU
time of the thread. The fit over ``k``: per plan (the slope) and the fixed cost of a wake-up
(the intercept above the warm one).

Progress goes to stderr, the table to stdout. This is a tool, not library code.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import bench_tick as bt  # type: ignore[import-not-found]  # a sibling tool, by path

from mavswarm.onboard import planner as pl
from mavswarm.onboard.loop import LoopConfig
from mavswarm.scenario import parse_scenario

KS = (1, 2, 4)


def collect(drones: int, ticks: int) -> tuple[Any, Any, list[tuple[Any, Any, Any, Any]]]:
    """(world, planner config, per tick of drone 0: (state before, inputs, generator before,
    the command the sequential replay gave))."""
    rec = bt.record(bt.world_doc(drones), ticks)
    cfg = LoopConfig().planner
    world = pl.PlannerWorld.from_scenario(parse_scenario(rec["doc"]), cfg)
    bt.warm_fields(world, rec["frames"])
    rng = np.random.default_rng(3)
    st = pl.PlannerState()
    scan = None
    out = []
    for fr in rec["frames"]:
        p = np.asarray(fr["fix"][0], dtype=float)
        scan = fr["scan"][0] if fr["scan"][0] is not None else scan
        nbs = tuple(
            pl.Neighbour(j + 1, fr["nb_pos"][j], fr["nb_vel"][j], 0.5, 0.1)
            for j in range(rec["n"])
            if j != 0
        )
        inp = pl.PlannerInputs(
            p, np.asarray(fr["vel"][0]), 0.5, fr["goal"][0], bt._range_points(p, scan), nbs
        )
        before = (copy.deepcopy(st), inp, copy.deepcopy(rng))
        st, v, _ = pl.plan_step(st, inp, world, cfg, rng)
        out.append((*before, v))
    return world, cfg, out


def timed(world: Any, cfg: Any, ticks: list[Any], k: int, idle_s: float) -> list[float]:
    """CPU seconds of ``k`` plan_steps per recorded tick, after ``idle_s`` of sleep."""
    out = []
    for st, inp, rng, _ in ticks:
        args = [(copy.deepcopy(st), inp, world, cfg, copy.deepcopy(rng)) for _ in range(k)]
        if idle_s > 0.0:
            time.sleep(idle_s)
        c0 = time.thread_time()
        for a in args:
            pl.plan_step(*a)
        out.append(time.thread_time() - c0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--drones", type=int, default=8)
    ap.add_argument("--ticks", type=int, default=60, help="recorded planner ticks")
    ap.add_argument("--idle-ms", type=float, default=100.0)
    ap.add_argument("--repeats", type=int, default=2, help="passes per condition (least kept)")
    args = ap.parse_args()
    bt.say(f"[record] gen-{args.drones}: {args.ticks} ticks ...")
    world, cfg, ticks = collect(args.drones, args.ticks)
    rows: dict[str, dict[int, float]] = {"warm": {}, "idle": {}}
    for k in KS:
        for label, idle_s in (("warm", 0.0), ("idle", args.idle_ms / 1e3)):
            bt.say(f"[time] {k} plan_step(s) per tick, {label} ...")
            rows[label][k] = min(
                statistics.median(timed(world, cfg, ticks, k, idle_s)) for _ in range(args.repeats)
            )
    fit = {}
    for label, r in rows.items():
        slope, icpt = np.polyfit(np.array(KS, dtype=float), [r[k] for k in KS], 1)
        fit[label] = {"per_plan_ms": float(slope) * 1e3, "intercept_ms": float(icpt) * 1e3}
    penalty_ms = fit["idle"]["intercept_ms"] - fit["warm"]["intercept_ms"]
    head = f"{'plan_steps per tick':<20} {'warm ms':>9} {'after idle ms':>14}"
    lines = [head, "-" * len(head)]
    for k in KS:
        lines.append(f"{k:<20d} {rows['warm'][k] * 1e3:9.3f} {rows['idle'][k] * 1e3:14.3f}")
    lines.append(
        f"{'per plan (slope)':<20} {fit['warm']['per_plan_ms']:9.3f} "
        f"{fit['idle']['per_plan_ms']:14.3f}"
    )
    lines.append(f"fixed cost of a wake-up after {args.idle_ms:.0f} ms idle: {penalty_ms:.3f} ms")
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print("\n".join(lines))
    print(f"machine load: {uptime}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps(
                {
                    "args": {k: str(v) for k, v in vars(args).items()},
                    "median_ms": {
                        lab: {str(k): v * 1e3 for k, v in r.items()} for lab, r in rows.items()
                    },
                    "fit": fit,
                    "wake_penalty_ms": penalty_ms,
                    "uptime": uptime,
                },
                indent=1,
            )
            + "\n"
        )
        bt.say(f"wrote {args.json}")


if __name__ == "__main__":
    main()
