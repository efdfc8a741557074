#!/usr/bin/env python3
"""Benchmark of the onboard work per vehicle per control tick, before and after, per stage.

Usage: tools/bench_tick.py [--json PATH] [--ticks N] [--egos E] [--rounds R] [--repeats K]
       [--neighbours 0,1,3,7,15,31] [--no-demo] [--before-rev REV | --no-before]
       [--after-rev REV] [--idle-ms MS]

Deterministic and offline (no stub, no network, no sockets):

1. Worlds: ``missions/demo-4.json`` (the demo: 4 drones, 3 neighbours each) and generated
   worlds with ``k + 1`` drones for every ``k`` in ``--neighbours`` (``bench_swarm``'s layout:
   drones 4 m apart on the south edge, PoI on an 8 m lattice, 2 x 2 m boxes between them).
2. Recording (once, with the code of this checkout): every drone of a world flies its PoI in
   turn (drone ``i`` the PoI ``i, i + n, ...``) for ``--ticks`` control ticks of 0.1 s,
   lock-step, with the loop's planner config (safety filter on), perfect velocity tracking, a
   Gauss-Markov GPS error on its fix (tau 5 s, 1.5 m) and a 72-sector range scan at 5 Hz cast
   into the boxes and the other drones. What each drone saw is recorded: its fixes, velocity,
   scans, goals and the neighbours' bus poses.
3. Replay, per implementation: the recorded inputs of ``--egos`` drones of each world go
   through the onboard work of a tick as ``mavswarm.onboard.loop`` runs it: estimator
   predict, position update, velocity update, the range-scan update when a new scan came (every
   other tick), the integrity check (``LoopConfig.integrity_check``, on whenever the world has
   boxes: the same predict and two updates on the GPS + velocity filter, then the distance
   between the two estimates, the reset and the sigma the planner gets), then the planner
   (``plan_step``: wavefront subgoal, the adaptive-delta potential field, the safety filter)
   on the estimate. The wavefront fields of the goals are
   computed before the timed ticks (once per goal and world, shared by every drone as in
   ``fly``; their cost per goal is a row of its own). Each stage is timed per tick in CPU time
   of the thread (``time.thread_time``: the wall clock would also count the time other
   processes of a loaded machine hold the core); the table gives medians over ticks (the range
   update: half its median over the ticks with a scan; the total: the mean of the medians of
   the ticks with and without a scan), the JSON also means and the process CPU time of the
   whole replay. A second pass wraps the planner's parts (path and subgoal, obstacle
   preparation, potential field, safety filter) with timers for the breakdown (means; the
   wrappers add a few microseconds per call: that pass does not give the total).
4. "before" is the committed code of ``--before-rev`` (default: the last commit before the
   performance work), extracted with ``git archive`` into a temporary folder and replayed in a
   subprocess with that folder first on ``sys.path``; "after" is this checkout (or the commit
   ``--after-rev``, extracted the same way), in a subprocess too. The two alternate
   ``--rounds`` times so both see the same (varying) machine load; per stage the least of the
   rounds is kept. The velocity commands of both are compared tick by tick (same inputs, same
   random seed): the largest difference is printed and written. It is ~1e-14 when only the
   code of this work differs; modules that change behaviour on purpose (another module's
   uncommitted edit in the checkout) show up there too: ``--after-rev HEAD`` leaves them out.
5. ``--idle-ms MS`` sleeps that long before every timed tick. Back to back, the ticks run on
   warm caches; in flight a loop idles ~100 ms between position messages, and the same work
   then costs several times as much CPU (in this replay on the project's 2-core machine 3-4x
   with ``--idle-ms 100``: the caches, branch predictors and TLB hold other work by then;
   ``docs/onboard-performance.md``, fourth round). That is the condition ``bench_swarm``'s
   in-flight ``tick CPU`` is measured in, for the estimator and the planner only (the loop's
   glue, the stub, the link and the bus are not in the replay).

Progress goes to stderr, the table to stdout. Threads of the BLAS are pinned to one.
This is a tool, not library code.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import io
import json
import math
import pickle
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

ROOT = Path(__file__).resolve().parent.parent
FloatArray = npt.NDArray[np.float64]
BEFORE_REV = "62771b7"  # the onboard code before the performance work (docs/onboard-performance.md)
DT_S = 0.1  # the loop's control tick (LoopConfig.planner.dt_s)
ALT_DOWN_M = -10.0
STAGES = (
    "est.predict",
    "est.update_position",
    "est.update_velocity",
    "est.update_ranges",
    "est.integrity",
    "planner.plan_step",
)
PARTS = ("path+subgoal", "obstacles", "field", "safety")
# CPU time of this thread: on a shared machine the wall clock also counts the time other
# processes hold the core (a syscall per reading, ~0.5 us, against stages of 20 us and more)
CLOCK = time.thread_time


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------------------------
# worlds


def world_doc(n: int, seed: int = 0) -> dict[str, Any]:
    """``bench_swarm``'s generated world with N drones, named ``gen-N`` here (imported here, not
    at the top: the "before" child process must load only the old revision's package)."""
    from mavswarm.planning.scenarios import swarm_world_doc

    doc = swarm_world_doc(n, seed)
    doc["name"] = f"gen-{n}"
    return doc


def _scan(
    p_ne: FloatArray,
    boxes_ne: tuple[FloatArray, FloatArray],
    others_ne: FloatArray,
    range_max_m: float = 10.0,
) -> tuple[FloatArray, FloatArray]:
    """72 sectors of 5 degrees (NED bearings), the nearest hit of 3 rays per sector into the
    boxes and the other drones (0.5 m squares); ``inf`` beyond ``range_max_m``."""
    lo, hi = boxes_ne
    if len(others_ne):
        lo = np.vstack([lo, others_ne - 0.25])
        hi = np.vstack([hi, others_ne + 0.25])
    bearings = np.radians(np.arange(72) * 5.0)
    ang = (bearings[:, None] + np.radians([-1.6, 0.0, 1.6])[None, :]).reshape(-1)
    u = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / u
        t1 = (lo[None] - p_ne[None, None]) * inv[:, None]
        t2 = (hi[None] - p_ne[None, None]) * inv[:, None]
    t1 = np.nan_to_num(t1, nan=-np.inf)
    t2 = np.nan_to_num(t2, nan=np.inf)
    t_in = np.minimum(t1, t2).max(axis=2)
    t_out = np.maximum(t1, t2).min(axis=2)
    t = np.where((t_out >= t_in) & (t_in > 1e-9), t_in, np.inf).min(axis=1, initial=np.inf)
    r = t.reshape(72, 3).min(axis=1)
    r = np.where(r <= range_max_m, np.round(r, 2), np.inf)  # OBSTACLE_DISTANCE is in cm
    return r, bearings


def record(doc: dict[str, Any], ticks: int, seed: int = 0) -> dict[str, Any]:
    """Fly every drone of ``doc`` lock-step with the checkout's planner on the truth and
    record what each one saw (see the module docstring)."""
    from mavswarm.onboard import planner as pl
    from mavswarm.onboard.loop import LoopConfig
    from mavswarm.scenario import parse_scenario

    s = parse_scenario(doc)
    cfg = LoopConfig().planner
    world = pl.PlannerWorld.from_scenario(s, cfg)
    rng = np.random.default_rng([11, seed, len(s.vehicles)])
    n = len(s.vehicles)
    pois = s.poi_array()
    pos = np.column_stack([s.spawn_array()[:, :2], np.full(n, ALT_DOWN_M)])
    vel = np.zeros((n, 3))
    task = [
        [i + k * n for k in range(len(pois)) if i + k * n < len(pois)] or [i % len(pois)]
        for i in range(n)
    ]
    nxt = [0] * n
    states = [pl.PlannerState() for _ in range(n)]
    a = math.exp(-DT_S / 5.0)
    bias = rng.normal(0.0, 1.5, (n, 3))
    boxes = world.boxes_ned_m[:, :, :2]
    box_ne = (boxes[:, 0], boxes[:, 1])
    frames: list[dict[str, Any]] = []
    scans: list[tuple[FloatArray, FloatArray] | None] = [None] * n
    for k in range(ticks):
        t = DT_S * (k + 1)
        bias = a * bias + math.sqrt(1.0 - a * a) * rng.normal(0.0, 1.5, (n, 3))
        fix = pos + bias + rng.normal(0.0, 0.05, (n, 3))
        meas_vel = vel + rng.normal(0.0, 0.05, (n, 3))
        goals = np.array(
            [(*pois[task[i][nxt[i] % len(task[i])]][:2], ALT_DOWN_M) for i in range(n)]
        )
        new_scan = k % 2 == 0
        frame: dict[str, Any] = {
            "t_s": t,
            "fix": fix.copy(),
            "vel": meas_vel.copy(),
            "goal": goals,
            "scan": [None] * n,
        }
        nb_est = pos + 0.3 * bias  # what the bus carries: the others' filtered estimates
        for i in range(n):
            if new_scan:
                others = np.delete(pos[:, :2], i, axis=0)
                scans[i] = _scan(pos[i, :2], box_ne, others)
                frame["scan"][i] = scans[i]
        frame["nb_pos"] = nb_est.copy()
        frame["nb_vel"] = vel.copy()
        frames.append(frame)
        new_vel = np.zeros((n, 3))
        for i in range(n):
            nbs = tuple(
                pl.Neighbour(j + 1, nb_est[j], vel[j], 0.5, 0.1) for j in range(n) if j != i
            )
            sc = scans[i]
            rp = _range_points(pos[i], sc)
            inp = pl.PlannerInputs(pos[i], vel[i], 0.5, goals[i], rp, nbs)
            states[i], v, _ = pl.plan_step(states[i], inp, world, cfg, rng)
            new_vel[i] = v
            if float(np.linalg.norm(pos[i, :2] - goals[i, :2])) < 1.0:
                nxt[i] += 1
        vel = new_vel
        pos = pos + DT_S * vel
    return {"name": doc["name"], "doc": doc, "frames": frames, "n": n}


def _range_points(p: FloatArray, scan: tuple[FloatArray, FloatArray] | None) -> FloatArray:
    """What the loop's ``_range_points`` makes of the newest scan at the estimate ``p``."""
    if scan is None:
        return np.zeros((0, 3))
    r, b = scan
    ok = np.isfinite(r)
    return np.column_stack(
        [p[0] + r[ok] * np.cos(b[ok]), p[1] + r[ok] * np.sin(b[ok]), np.full(int(ok.sum()), p[2])]
    )


# ----------------------------------------------------------------------------------------------
# replay


class _Timers:
    """Accumulates perf_counter time of wrapped callables under part names."""

    def __init__(self) -> None:
        self.acc: dict[str, float] = {}
        self.depth = 0

    def wrap(self, part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self.depth:  # nested (e.g. path() inside a part already timed)
                return fn(*args, **kwargs)
            self.depth += 1
            t0 = CLOCK()
            try:
                return fn(*args, **kwargs)
            finally:
                self.acc[part] = self.acc.get(part, 0.0) + CLOCK() - t0
                self.depth -= 1

        return timed


def _instrument(timers: _Timers) -> list[tuple[Any, str, Any]]:
    """Wrap the planner's parts (whichever of these names the implementation has); returns
    what to restore."""
    from mavswarm.onboard import planner as pl
    from mavswarm.onboard import safety
    from mavswarm.planning import potential

    targets: list[tuple[Any, str, str]] = [
        (pl, "_advance", "path+subgoal"),
        (pl.PlannerWorld, "path", "path+subgoal"),
        (pl.PlannerWorld, "unknown_cells", "obstacles"),
        (pl.PlannerWorld, "nearest_points", "obstacles"),
        (potential, "step", "field"),
        (potential, "step_one", "field"),
        (safety, "constraints", "safety"),
        (safety, "project", "safety"),
    ]
    restore = []
    for owner, name, part in targets:
        fn = owner.__dict__.get(name)
        if fn is None:
            continue
        restore.append((owner, name, fn))
        setattr(owner, name, timers.wrap(part, fn))
    return restore


def warm_fields(world: Any, frames: list[dict[str, Any]]) -> float:
    """Compute the wavefront field of every goal of the recording before the timed ticks (a
    one-off per goal and world, shared by every drone, like ``fly``'s one world); returns the
    mean milliseconds per goal."""
    if world.wavefront is None:
        return math.nan
    goals = {tuple(g[:2]) for fr in frames for g in fr["goal"].tolist()}
    t0 = CLOCK()
    for g in sorted(goals):
        world.wavefront.field(np.array(g))
    return (CLOCK() - t0) / max(1, len(goals)) * 1e3


def replay(
    rec: dict[str, Any], egos: list[int], repeats: int, breakdown: bool, idle_s: float = 0.0
) -> dict[str, Any]:
    """Replay the recorded inputs of ``egos`` through the estimator and ``plan_step`` of the
    implementation on ``sys.path``; per-stage per-tick times and the commands. ``idle_s``:
    a sleep before every tick (as a loop waits for its next position message)."""
    from mavswarm.onboard import estimator as est
    from mavswarm.onboard import planner as pl
    from mavswarm.onboard.loop import LoopConfig

    rf: Any
    try:  # older revisions fused the range scans in estimator.py
        from mavswarm.onboard import range_fusion as rf
    except ImportError:
        rf = est
    af: Any
    try:  # the integrity check's per-axis filter; older revisions ran a second 9-state one
        from mavswarm.onboard import axis_filter as af
    except ImportError:
        af = None
    from mavswarm.scenario import parse_scenario

    s = parse_scenario(rec["doc"])
    lc = LoopConfig()
    cfg, ecfg = lc.planner, lc.estimator
    world = pl.PlannerWorld.from_scenario(s, cfg)
    frames = rec["frames"]
    field_ms = warm_fields(world, frames)
    boxes_ned = world.boxes_ned_m
    # revisions before the integrity check have no such setting (and no second filter)
    integrity = bool(getattr(lc, "integrity_check", False) and len(boxes_ned))
    n = rec["n"]
    samples: dict[str, list[float]] = {k: [] for k in (*STAGES, "total")}
    scan_total: list[float] = []  # ticks with a range update
    plain_total: list[float] = []
    cpu_s = 0.0
    commands: dict[int, list[list[float]]] = {}
    timers = _Timers()
    restore = _instrument(timers) if breakdown else []
    perf = CLOCK
    try:
        for _rep in range(repeats):
            for ego in egos:
                rng = np.random.default_rng([3, ego])
                e = g = None
                ga: Any = None
                st = pl.PlannerState()
                scan = None
                cmds = []
                c0 = time.process_time()
                for fr in frames:
                    t = fr["t_s"]
                    fix, vel = fr["fix"][ego], fr["vel"][ego]
                    if e is None:
                        e = est.init(t - DT_S, fix, vel, ecfg, h_acc_m=1.5, v_acc_m=2.25)
                    if idle_s > 0.0:
                        time.sleep(idle_s)
                    t0 = perf()
                    e = est.predict(e, t, ecfg)
                    t1 = perf()
                    e, _ = est.update_position(e, fix, 1.5, 2.25, ecfg)
                    t2 = perf()
                    e, _ = est.update_velocity(e, vel, 0.2, ecfg)
                    t3 = perf()
                    new = fr["scan"][ego]
                    if new is not None:
                        scan = new
                        e, _ = rf.update_ranges(
                            e, new[0], new[1], boxes_ned, ecfg, sector_width_rad=math.radians(5.0)
                        )
                    t4 = perf()
                    # the loop's integrity check (``integrity_check``, on with boxes): the same
                    # fusion on a GPS + velocity filter, then the comparison of the two
                    sigma_int = 0.0
                    if integrity and af is not None:  # the per-axis filter (after 2026-12)
                        fl, vl = list(fix), list(vel)
                        if ga is None:
                            ga = af.init(t - DT_S, fl, vl, ecfg, h_acc_m=1.5, v_acc_m=2.25)
                        ga = af.predict(ga, t, ecfg)
                        ga, _ = af.update_position(ga, fl, 1.5, 2.25, ecfg)
                        ga, _ = af.update_velocity(ga, vl, 0.2, ecfg)
                        gx, gy, _ = af.position_ned_m(ga)
                        d = math.hypot(float(e.x[0]) - gx, float(e.x[1]) - gy)
                        sg = af.position_sigma_m(ga)
                        if d > lc.integrity_reset_k * sg:
                            e, d = af.to_state(ga), 0.0
                        sigma_int = max(0.0, d - sg)
                    elif integrity:
                        if g is None:
                            g = est.init(t - DT_S, fix, vel, ecfg, h_acc_m=1.5, v_acc_m=2.25)
                        g = est.predict(g, t, ecfg)
                        g, _ = est.update_position(g, fix, 1.5, 2.25, ecfg)
                        g, _ = est.update_velocity(g, vel, 0.2, ecfg)
                        dp = est.position_ned_m(e)[:2] - est.position_ned_m(g)[:2]
                        d = math.hypot(float(dp[0]), float(dp[1]))
                        sg = est.position_sigma_m(g)
                        if d > lc.integrity_reset_k * sg:
                            e, d = g, 0.0
                        sigma_int = max(0.0, d - sg)
                    t4b = perf()
                    # what the loop hands the planner (its own cost is the loop's, not timed)
                    p = est.position_ned_m(e)
                    nbs = tuple(
                        pl.Neighbour(j + 1, fr["nb_pos"][j], fr["nb_vel"][j], 0.5, 0.1)
                        for j in range(n)
                        if j != ego
                    )
                    inp = pl.PlannerInputs(
                        p,
                        est.velocity_ned_m_s(e),
                        max(est.position_sigma_m(e), sigma_int),
                        fr["goal"][ego],
                        _range_points(p, scan),
                        nbs,
                    )
                    t5 = perf()
                    st, v, _ = pl.plan_step(st, inp, world, cfg, rng)
                    t6 = perf()
                    for name, dt in zip(
                        STAGES,
                        (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4b - t4, t6 - t5),
                        strict=True,
                    ):
                        samples[name].append(dt)
                    samples["total"].append(t4b - t0 + t6 - t5)
                    (scan_total if new is not None else plain_total).append(t4b - t0 + t6 - t5)
                    cmds.append([float(x) for x in v])
                cpu_s += time.process_time() - c0
                commands[ego] = cmds
    finally:
        for owner, name, fn in restore:
            setattr(owner, name, fn)
    n_ticks = repeats * len(egos) * len(frames)
    out: dict[str, Any] = {
        "ticks": n_ticks,
        "median_ms": {k: float(np.median(v)) * 1e3 for k, v in samples.items()},
        # per tick with a scan every other tick: the mean of the two kinds' medians
        "per_tick_ms": {
            "est.update_ranges": 0.5
            * float(np.median([v for v in samples["est.update_ranges"] if v > 0] or [0.0]))
            * 1e3,
            "total": 0.5
            * (float(np.median(scan_total or [0.0])) + float(np.median(plain_total or [0.0])))
            * 1e3,
        },
        "mean_ms": {k: float(np.mean(v)) * 1e3 for k, v in samples.items()},
        "replay_cpu_ms_per_tick": cpu_s / n_ticks * 1e3,
        "field_per_goal_ms": field_ms,
        "commands": {str(k): v for k, v in commands.items()},
    }
    if breakdown:
        out["parts_mean_ms"] = {k: v / n_ticks * 1e3 for k, v in timers.acc.items()}
    return out


# ----------------------------------------------------------------------------------------------
# before: the committed code in a subprocess


def extract_rev(rev: str, dest: Path) -> Path:
    """``git archive REV mavswarm`` unpacked under ``dest``; returns the folder to put first
    on ``sys.path``."""
    blob = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", rev, "mavswarm"],
        check=True,
        capture_output=True,
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        tar.extractall(dest, filter="data")
    return dest


def run_child(
    code_dir: Path | None,
    recs_path: Path,
    egos: int,
    repeats: int,
    label: str,
    idle_ms: float = 0.0,
) -> dict[str, Any]:
    """Replay every recording in a fresh interpreter (``code_dir`` first on ``sys.path``, or
    this checkout)."""
    out_path = recs_path.with_suffix(f".{label}.json")
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--child",
        str(recs_path),
        "--child-out",
        str(out_path),
        "--egos",
        str(egos),
        "--repeats",
        str(repeats),
        "--child-label",
        label,
        "--idle-ms",
        str(idle_ms),
    ]
    env = dict(os.environ)
    # this checkout unless told otherwise: a script's own folder (tools/) is what Python puts
    # first on sys.path, so without this an installed mavswarm (e.g. an editable install of
    # another checkout) would be replayed as "after"
    first = str(code_dir) if code_dir is not None else str(ROOT)
    env["PYTHONPATH"] = os.pathsep.join([first, env.get("PYTHONPATH", "")])
    subprocess.run(cmd, check=True, env=env)
    with open(out_path) as f:
        res: dict[str, Any] = json.load(f)
    return res


def child_main(
    recs_path: Path, out_path: Path, egos: int, repeats: int, label: str, idle_ms: float = 0.0
) -> None:
    import mavswarm

    with open(recs_path, "rb") as f:
        recs: list[dict[str, Any]] = pickle.load(f)
    res: dict[str, Any] = {"code": str(Path(mavswarm.__file__).resolve().parent), "worlds": []}
    for rec in recs:
        ids = ego_ids(rec["n"], egos)
        say(
            f"[{label}] {rec['name']}: {len(rec['frames'])} ticks x {len(ids)} drones x "
            f"{repeats} repeats ..."
        )
        r = replay(rec, ids, repeats, breakdown=False, idle_s=idle_ms / 1e3)
        r["parts_mean_ms"] = replay(rec, ids, 1, breakdown=True)["parts_mean_ms"]
        res["worlds"].append({"name": rec["name"], "n": rec["n"], **r})
    with open(out_path, "w") as f:
        json.dump(res, f)


def merge_rounds(rounds: list[dict[str, Any]]) -> dict[str, Any]:
    """Per world and stage the least over rounds (the round least disturbed by the machine's
    other load); the commands of the first round (every round computes the same)."""
    out = {"code": rounds[0]["code"], "worlds": []}
    for k, w0 in enumerate(rounds[0]["worlds"]):
        ws = [r["worlds"][k] for r in rounds]
        w = dict(w0)
        for key in ("median_ms", "mean_ms", "parts_mean_ms", "per_tick_ms"):
            w[key] = {name: min(x[key].get(name, 0.0) for x in ws) for name in w0[key]}
        for key in ("replay_cpu_ms_per_tick", "field_per_goal_ms"):
            w[key] = min(x[key] for x in ws)
        out["worlds"].append(w)
    return out


def ego_ids(n: int, egos: int) -> list[int]:
    """``egos`` drones spread over ``0 .. n - 1`` (all of them when ``n <= egos``)."""
    m = min(egos, n)
    return sorted({round(k * (n - 1) / max(1, m - 1)) for k in range(m)})


# ----------------------------------------------------------------------------------------------
# the table


def _cmp(a: dict[str, list[list[float]]], b: dict[str, list[list[float]]]) -> float:
    worst = 0.0
    for k, va in a.items():
        if k in b:
            x, y = np.asarray(va), np.asarray(b[k])
            worst = max(worst, float(np.abs(x - y).max()) if x.size else 0.0)
    return worst


def table(before: dict[str, Any] | None, after: dict[str, Any]) -> tuple[str, list[Any]]:
    rows: list[Any] = []
    lines = []
    head = (
        f"{'world':<8} {'nb':>3} {'stage (median CPU ms)':<28} {'before':>8} {'after':>8} {'x':>6}"
    )
    lines.append(head)
    lines.append("-" * len(head))
    b_worlds = {w["name"]: w for w in before["worlds"]} if before else {}
    for w in after["worlds"]:
        bw = b_worlds.get(w["name"])
        row: dict[str, Any] = {"world": w["name"], "neighbours": w["n"] - 1, "stages": {}}
        names = [*STAGES, "total"]
        for name in names:
            a_ms = w["median_ms"][name]
            b_ms = bw["median_ms"][name] if bw else math.nan
            # the range update runs on every other tick: half its median over scan ticks;
            # the total: the mean of the medians of ticks with and without a scan
            label = name
            if name in w["per_tick_ms"]:
                a_ms = w["per_tick_ms"][name]
                b_ms = bw["per_tick_ms"][name] if bw else math.nan
                label = name + " (per tick)"
            row["stages"][name] = {
                "before_ms": b_ms,
                "after_ms": a_ms,
                "before_mean_ms": bw["mean_ms"][name] if bw else math.nan,
                "after_mean_ms": w["mean_ms"][name],
            }
            lines.append(
                f"{w['name']:<8} {w['n'] - 1:>3} {label:<28} {b_ms:8.3f} {a_ms:8.3f} "
                f"{b_ms / a_ms if a_ms > 0 else math.nan:6.1f}"
            )
        for part in PARTS:
            a_ms = w["parts_mean_ms"].get(part, 0.0)
            b_ms = bw["parts_mean_ms"].get(part, 0.0) if bw else math.nan
            row["stages"]["plan_step/" + part] = {"before_mean_ms": b_ms, "after_mean_ms": a_ms}
            lines.append(
                f"{'':<8} {'':>3} {'  ' + part + ' (mean)':<28} "
                f"{b_ms:8.3f} {a_ms:8.3f} "
                f"{b_ms / a_ms if a_ms > 0 else math.nan:6.1f}"
            )
        a_f, b_f = w["field_per_goal_ms"], bw["field_per_goal_ms"] if bw else math.nan
        lines.append(
            f"{'':<8} {'':>3} {'wavefront field, once a goal':<28} {b_f:8.3f} "
            f"{a_f:8.3f} {b_f / a_f:6.1f}"
        )
        row["field_per_goal_ms"] = {"before": b_f, "after": a_f}
        a_cpu = w["replay_cpu_ms_per_tick"]
        b_cpu = bw["replay_cpu_ms_per_tick"] if bw else math.nan
        lines.append(
            f"{'':<8} {'':>3} {'replay CPU/tick (process)':<28} {b_cpu:8.3f} "
            f"{a_cpu:8.3f} {b_cpu / a_cpu:6.1f}"
        )
        row["replay_cpu_ms_per_tick"] = {"before": b_cpu, "after": a_cpu}
        if bw:
            row["before_vs_after_max_abs_diff_m_s"] = _cmp(bw["commands"], w["commands"])
            lines.append(
                f"{'':<8} {'':>3} {'max |v_before - v_after| m/s':<28} "
                f"{row['before_vs_after_max_abs_diff_m_s']:17.2e}"
            )
        rows.append(row)
    return "\n".join(lines), rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--ticks", type=int, default=200, help="control ticks per world (0.1 s)")
    ap.add_argument("--repeats", type=int, default=1, help="replays per drone per round")
    ap.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="before/after alternations (per stage: the least median of rounds)",
    )
    ap.add_argument("--egos", type=int, default=3, help="drones replayed per world")
    ap.add_argument(
        "--neighbours", default="0,1,3,7,15,31", help="generated worlds with k + 1 drones"
    )
    ap.add_argument("--no-demo", action="store_true", help="skip missions/demo-4.json")
    ap.add_argument("--before-rev", default=BEFORE_REV)
    ap.add_argument("--no-before", action="store_true")
    ap.add_argument(
        "--after-rev",
        default="",
        help="replay this commit as 'after' instead of the checkout (e.g. HEAD, "
        "without the uncommitted changes of the working tree)",
    )
    ap.add_argument(
        "--idle-ms",
        type=float,
        default=0.0,
        help="sleep this long before every timed tick, as a loop idles between position "
        "messages in flight (the work then starts on cold caches)",
    )
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--child-out", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--child-label", default="after", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        child_main(
            args.child, args.child_out, args.egos, args.repeats, args.child_label, args.idle_ms
        )
        return
    sys.path.insert(0, str(ROOT))  # record with this checkout's code (see run_child)

    docs = []
    if not args.no_demo:
        with open(ROOT / "missions" / "demo-4.json") as f:
            demo = json.load(f)
        demo["name"] = "demo-4"
        docs.append(demo)
    docs += [world_doc(int(k) + 1) for k in args.neighbours.split(",") if k.strip()]
    with tempfile.TemporaryDirectory(prefix="bench_tick-") as tmp:
        tmp_dir = Path(tmp)
        recs = []
        for doc in docs:
            say(f"[record] {doc['name']}: {len(doc['vehicles'])} drones x {args.ticks} ticks ...")
            t0 = time.perf_counter()
            recs.append(record(doc, args.ticks))
            say(f"[record] {doc['name']}: {time.perf_counter() - t0:.1f} s")
        recs_path = tmp_dir / "recordings.pkl"
        with open(recs_path, "wb") as f:
            pickle.dump(recs, f)
        before = code = after_code = None
        if not args.no_before:
            code = extract_rev(args.before_rev, tmp_dir / "before")
        if args.after_rev:
            after_code = extract_rev(args.after_rev, tmp_dir / "after")
        rounds_b, rounds_a = [], []
        for k in range(args.rounds):  # alternate, so both see the same (varying) load
            say(f"[round {k + 1}/{args.rounds}]")
            if code is not None:
                rounds_b.append(
                    run_child(code, recs_path, args.egos, args.repeats, "before", args.idle_ms)
                )
                assert Path(rounds_b[-1]["code"]).is_relative_to(code), rounds_b[-1]["code"]
            rounds_a.append(
                run_child(after_code, recs_path, args.egos, args.repeats, "after", args.idle_ms)
            )
            where = after_code if after_code is not None else ROOT
            assert Path(rounds_a[-1]["code"]).is_relative_to(where), rounds_a[-1]["code"]
        before = merge_rounds(rounds_b) if rounds_b else None
        after = merge_rounds(rounds_a)
    text, rows = table(before, after)
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(text)
    print(f"machine load: {uptime}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(
                {
                    "args": {k: str(v) for k, v in vars(args).items()},
                    "before_rev": None if args.no_before else args.before_rev,
                    "uptime": uptime,
                    "python": sys.version,
                    "numpy": np.__version__,
                    "rows": rows,
                },
                f,
                indent=1,
            )
        say(f"wrote {args.json}")


if __name__ == "__main__":
    main()
