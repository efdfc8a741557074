"""Benchmark of the onboard loops: closed-loop flights on the SITL stub, onboard compute per
vehicle per tick, and the CPU of a MAVSDK-Python offboard baseline.

    python tools/bench_swarm.py --json out/bench_swarm.json
    python tools/bench_swarm.py --sizes 2,4 --variants adaptive+filter,huber --json b.json

Sections (each can be left out with ``--skip``):

* ``tick``: the onboard work of one control tick (estimator predict + position/velocity
  updates + the local planner with the safety filter) against 0..31 neighbours and a range
  scan, replayed offline and timed with ``time.process_time`` over many ticks: CPU per vehicle
  per tick, independent of the machine's other load.
* ``flight``: generated worlds (PoI on an 8 m lattice, 2x2 m boxes, half ArduCopter half PX4,
  GPS noise ``--gps-noise-m``) flown closed-loop by ``mavswarm.onboard.fly.fly_swarm`` (one
  process, local bus) against the stub (a separate process). Variants: the paper's fixed-delta
  Huber field and the adaptive-delta field, each without and with the safety filter, and
  adaptive + filter fed the raw fix instead of the filtered pose, and the improved planner
  without and with the filter (``improved``, ``improved+filter``:
  ``LocalPlannerConfig(planner="navfield")``). Per run: PoI mapped, time to map all (vehicle
  time) and its lower bound (the longest assigned route at cruise speed,
  straight lines), collisions and minimum separation from the stub's log, raw and filtered
  pose error against the log's truth, this process's CPU share, the tick lag (vehicle time
  from a position message to its tick: the loops keep up in real time when it stays small).
* ``mavsdk``: the same number of PX4 vehicles driven by MAVSDK-Python 4.x (the native
  binding: one ground-station instance, an offboard plugin per vehicle) streaming offboard
  velocity at 20 Hz for ``--mavsdk-seconds``, at 1x; CPU share of that process (all its
  threads), against the onboard loops' process CPU share for the same vehicle count (whose
  flights run at ``--speedup``: divide by it for 1x).

Progress goes to stdout, a table at the end, everything into ``--json``. No test reads these
numbers; they depend on the machine (docs/onboard.md has a measured table).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from mavswarm.onboard import estimator as est
from mavswarm.onboard import planner as pl
from mavswarm.onboard import range_fusion as rf
from mavswarm.onboard.bus import LocalHub
from mavswarm.onboard.demo import StubLog, pose_errors
from mavswarm.onboard.fly import assign_orders, fly_swarm
from mavswarm.onboard.loop import LoopConfig
from mavswarm.planning.scenarios import swarm_world_doc
from mavswarm.ports import free_udp_port
from mavswarm.scenario import load_scenario, parse_scenario

VARIANTS: dict[str, dict[str, Any]] = {
    "huber": {"cost": "huber", "filter": False, "raw": False},
    "adaptive": {"cost": "adaptive-huber", "filter": False, "raw": False},
    "huber+filter": {"cost": "huber", "filter": True, "raw": False},
    "adaptive+filter": {"cost": "adaptive-huber", "filter": True, "raw": False},
    "adaptive+filter/raw-pose": {"cost": "adaptive-huber", "filter": True, "raw": True},
    # the improved planner per vehicle (mavswarm/onboard/navfield.py): navigation function +
    # barrier + stall breaker, with and without the same safety filter
    "improved": {"planner": "navfield", "filter": False, "raw": False},
    "improved+filter": {"planner": "navfield", "filter": True, "raw": False},
}


def _interval_stat(results: Any, pct: float | None) -> float:
    """A percentile of the loops' tick intervals while flying (vehicle s), or with ``pct``
    None the fraction of intervals over 1.5 position periods (0.15 s)."""
    gaps = [
        np.diff(np.asarray(r.track_t_s)[np.asarray(r.track_t_s) >= r.t_control_s])
        for r in results
        if len(r.track_t_s) > 2 and r.t_control_s == r.t_control_s
    ]
    g = np.concatenate(gaps) if gaps else np.zeros(0)
    if not len(g):
        return math.nan
    return float(np.mean(g > 0.15)) if pct is None else float(np.percentile(g, pct))


def say(text: str) -> None:
    print(text, flush=True)


def lower_bound_s(doc: dict[str, Any], policy: str, speed_m_s: float) -> float:
    """The longest assigned route (spawn -> PoI in order, straight lines) at cruise speed."""
    s = parse_scenario(doc)
    orders = assign_orders(s, policy)
    spawns, pois = s.spawn_array()[:, :2], s.poi_array()[:, :2]
    longest = 0.0
    for d, order in enumerate(orders):
        pts = np.vstack([spawns[d][None, :], pois[list(order)]]) if order else spawns[d][None]
        longest = max(longest, float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()))
    return longest / speed_m_s


# ----------------------------------------------------------------------------------------------
# tick cost


def tick_cost(neighbours: int, iterations: int) -> dict[str, float]:
    doc = swarm_world_doc(8, 0)
    s = parse_scenario(doc)
    cfg = LoopConfig()
    world = pl.PlannerWorld.from_scenario(s, cfg.planner)
    rng = np.random.default_rng(0)
    ecfg = cfg.estimator
    pos = np.array([2.0, 6.0, -10.0])
    goal = np.array((*s.pois[-1].position_m[:2], -10.0))
    e = est.init(0.0, pos, np.zeros(3), ecfg)
    st = pl.PlannerState()
    nb = tuple(
        pl.Neighbour(
            k + 100, pos + np.array([3.0 + k % 5, 3.0 * (k // 5), 0.0]), np.zeros(3), 0.5, 0.1
        )
        for k in range(neighbours)
    )
    ranges = np.full(72, np.inf)
    ranges[10:14] = 4.0
    bearings = np.radians(np.arange(72) * 5.0)
    rp = rf.range_points_ned(pos, ranges, bearings)
    t0 = time.process_time()
    v = np.zeros(3)
    for k in range(iterations):
        t = 0.1 * (k + 1)
        e = est.predict(e, t, ecfg)
        e, _ = est.update_position(e, pos + rng.normal(0, 1.0, 3), 1.5, 2.25, ecfg)
        e, _ = est.update_velocity(e, v, 0.2, ecfg)
        p = est.position_ned_m(e)
        inp = pl.PlannerInputs(p, est.velocity_ned_m_s(e), est.position_sigma_m(e), goal, rp, nb)
        st, v, _ = pl.plan_step(st, inp, world, cfg.planner, rng)
        pos = pos + 0.1 * v
    cpu = (time.process_time() - t0) / iterations
    # the range update runs at the scan rate (5 Hz), every other tick
    t1 = time.process_time()
    for _ in range(max(1, iterations // 2)):
        rf.update_ranges(
            e, ranges, bearings, world.boxes_ned_m, ecfg, sector_width_rad=math.radians(5.0)
        )
    scan = (time.process_time() - t1) / max(1, iterations // 2)
    return {
        "neighbours": float(neighbours),
        "tick_cpu_ms": cpu * 1e3,
        "range_update_ms": scan * 1e3,
        "per_tick_total_ms": (cpu + scan / 2) * 1e3,
    }


# ----------------------------------------------------------------------------------------------
# closed-loop flights


@contextlib.contextmanager
def stub(
    doc: dict[str, Any],
    work: Path,
    speedup: float,
    noise: float,
    *,
    baro_noise: float = 0.0,
    api: bool = False,
    seed: int = 1,
) -> Any:
    path = work / f"{doc['name']}.json"
    path.write_text(json.dumps(doc))
    port = free_udp_port()
    log = work / f"{doc['name']}.npz"
    api_base = 0
    if api:
        api_base = 30000 + (os.getpid() * 37) % 20000
    cmd = [
        sys.executable,
        "-m",
        "sim",
        "--scenario",
        str(path),
        "--speedup",
        str(speedup),
        "--gcs-port",
        str(port),
        "--api-port-base",
        str(api_base),
        "--local-port-base",
        "0",
        "--log",
        str(log),
        "--seed",
        str(seed),
        "--gps-noise-m",
        str(noise),
        "--baro-noise-m",
        str(baro_noise),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        yield path, port, api_base, log, proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()


def collision_breakdown(
    events: list[dict[str, Any]],
    control_s: dict[int, float],
    task_done_s: dict[int, float] | None = None,
) -> dict[str, int]:
    """Collision events by kind: drone-drone contacts (one per pair: the stub logs both
    sides), box contacts, and of all those the ones where a vehicle involved was not yet
    under its loop's control (``control_s``: sysid -> vehicle time the loop took control;
    the stub's clock and the vehicles' boot time are the same clock) and the ones where a
    vehicle involved had mapped its last PoI (``task_done_s``) and was on its way home or
    landing."""
    done = task_done_s or {}
    pairs = boxes = takeoff = homing = 0
    seen: set[tuple[float, int, int]] = set()
    for e in events:
        if e.get("kind") != "collision":
            continue
        sid, other, t = int(e["system_id"]), str(e["value"]), float(e["t_s"])
        ids = [sid]
        if other.startswith("vehicle "):
            j = int(other.split()[1])
            key = (t, min(sid, j), max(sid, j))
            if key in seen:
                continue
            seen.add(key)
            ids.append(j)
            pairs += 1
        else:
            boxes += 1
        if any(not t >= control_s.get(k, math.inf) for k in ids):
            takeoff += 1
        if any(t >= done.get(k, math.inf) for k in ids):
            homing += 1
    return {"drone_drone": pairs, "box": boxes, "before_control": takeoff, "homing": homing}


def fly_once(n: int, variant: str, args: argparse.Namespace, work: Path) -> dict[str, Any]:
    """One closed-loop flight of ``n`` drones with one planner variant."""
    v = VARIANTS[variant]
    doc = swarm_world_doc(n, args.seed)
    base = LoopConfig()
    planner = replace(
        base.planner,
        cost=v.get("cost", base.planner.cost),
        planner=v.get("planner", "potential"),
        use_safety_filter=v["filter"],
        deadlock_turn_rad=base.planner.deadlock_turn_rad if args.deadlock_turn else 0.0,
        detour_after_s=base.planner.detour_after_s if args.detour else 0.0,
    )
    cfg = LoopConfig(
        gamma_m=1.0,
        planner=planner,
        use_filter=not v["raw"],
        record_track=True,
        takeover_early=args.takeover_early,
    )
    bound = lower_bound_s(doc, args.policy, planner.speed_m_s)
    load0 = os.getloadavg()[0]
    stub_w0 = time.monotonic()
    with stub(doc, work, args.speedup, args.gps_noise_m, baro_noise=args.baro_noise_m) as (
        path,
        port,
        _,
        log_path,
        proc,
    ):
        s = load_scenario(path)
        cpu0, w0 = time.process_time(), time.monotonic()
        rep = asyncio.run(
            fly_swarm(
                s,
                [f"udpin:127.0.0.1:{port}"],
                policy=args.policy,
                cfg=cfg,
                hub=LocalHub(),
                timeout_s=args.timeout_s,
            )
        )
        cpu, wall = time.process_time() - cpu0, time.monotonic() - w0
        stub_wall = time.monotonic() - stub_w0
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    log = StubLog.read(log_path)
    control_s = {r.sysid: r.t_control_s for r in rep.results}
    if args.keep_logs:
        keep = Path(args.keep_logs)
        keep.mkdir(parents=True, exist_ok=True)
        stem = f"{n}-{variant.replace('/', '_').replace('+', '_')}-seed{args.seed}"
        shutil.copy(log_path, keep / f"{stem}.npz")
        per_vehicle = [
            {
                "sysid": r.sysid,
                "autopilot": r.autopilot,
                "state": r.state.value,
                "reason": r.reason,
                "t_control_s": r.t_control_s,
                "t_last_mapped_s": r.t_last_mapped_s,
                "t_end_s": r.t_end_s,
                "mapped": r.mapped,
                "pois_assigned": r.pois_assigned,
                "skipped": r.skipped,
                "filter_changed": r.filter_changed,
                "deadlock_turns": r.deadlock_turns,
                "detours": r.detours,
                "integrity_resets": r.integrity_resets,
                "fix_restarts": r.fix_restarts,
                "baro_fused": r.baro_fused,
                "baro_rejected": r.baro_rejected,
                "ticks": r.ticks,
                "track_t_s": r.track_t_s,
                "track_raw_ned_m": r.track_raw_ned_m,
                "track_est_ned_m": r.track_est_ned_m,
                "track_sigma_m": r.track_sigma_m,
                "track_cmd_ned_m_s": r.track_cmd_ned_m_s,
                "tick_lag_s": r.tick_lag_s,
                "min_neighbour_sep_m": r.min_neighbour_sep_m,
            }
            for r in rep.results
        ]
        (keep / f"{stem}.json").write_text(json.dumps(per_vehicle, default=str) + "\n")
    sim_s = float(log.summary.get("sim_time_s", math.nan))
    errs = pose_errors(log, rep.results)
    lags = [x for r in rep.results for x in r.tick_lag_s]
    ticks = [x for r in rep.results for x in r.tick_cpu_s]
    return {
        "drones": n,
        "variant": variant,
        "pois": rep.pois_total,
        "mapped": rep.pois_mapped,
        "time_to_map_all_s": rep.time_to_map_all_s,
        "lower_bound_s": bound,
        "collisions": int(log.summary.get("collisions", -1)),
        "collision_events": [e for e in log.events if e.get("kind") == "collision"],
        "collision_kinds": collision_breakdown(
            log.events,
            control_s,
            {
                r.sysid: r.t_last_mapped_s
                for r in rep.results
                if r.t_last_mapped_s == r.t_last_mapped_s
            },
        ),
        "min_separation_truth_m": log.min_separation_m(),
        **errs,
        "process_cpu_share": cpu / wall if wall > 0 else math.nan,
        "wall_s": wall,
        "tick_cpu_mean_ms": float(np.mean(ticks) * 1e3) if ticks else math.nan,
        "tick_lag_mean_ms": float(np.mean(lags) * 1e3) if lags else math.nan,
        "tick_lag_p95_ms": float(np.percentile(lags, 95) * 1e3) if lags else math.nan,
        # late: acting on a position more than one position period (0.1 s) old
        "late_tick_fraction": float(np.mean(np.asarray(lags) > 0.1)) if lags else math.nan,
        "stale_ticks": sum(r.stale_ticks for r in rep.results),
        # skipped: tick intervals over 1.5 position periods (a busy process skips to the newest
        # position, so a late tick shows here, not in the lag of the ticks that happen)
        "tick_interval_p50_s": _interval_stat(rep.results, 50),
        "tick_interval_p99_s": _interval_stat(rep.results, 99),
        "skipped_tick_fraction": _interval_stat(rep.results, None),
        # the stub's own pace: simulated seconds per wall second (= --speedup when it keeps up)
        "stub_speed": sim_s / stub_wall if stub_wall > 0 else math.nan,
        "load_avg_1min": [load0, os.getloadavg()[0]],
        "integrity_resets": sum(r.integrity_resets for r in rep.results),
        "fix_restarts": sum(r.fix_restarts for r in rep.results),
        "baro_fused": sum(r.baro_fused for r in rep.results),
        "baro_rejected": sum(r.baro_rejected for r in rep.results),
        "deadlock_turns": sum(r.deadlock_turns for r in rep.results),
        "detours": sum(r.detours for r in rep.results),
        "mapped_blocked": sum(r.mapped_blocked for r in rep.results),
        "failed": {str(k): e for k, e in rep.errors.items()},
    }


# ----------------------------------------------------------------------------------------------
# MAVSDK baseline


async def _mavsdk_stream(n: int, gcs_port: int, seconds: float) -> dict[str, Any]:
    """MAVSDK-Python 4.x (the native binding): one ground-station instance, one connection,
    an offboard plugin per vehicle streaming velocity (MAVSDK repeats it at 20 Hz); the app
    re-sets each setpoint at 20 Hz as a planner would."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.plugins.offboard import VelocityNedYaw

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{gcs_port}")
        end = time.monotonic() + 30.0
        systems: list[Any] = []
        while time.monotonic() < end:
            systems = [x for x in await m.get_systems() if await x.has_autopilot()]
            if len(systems) >= n:
                break
            await asyncio.sleep(0.1)
        offs = [OffboardAsync(x) for x in systems[:n]]
        for off in offs:
            await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            with contextlib.suppress(Exception):  # the stream runs whether or not it engages
                await asyncio.wait_for(off.start(), 10.0)
        c0, w0 = time.process_time(), time.monotonic()
        stop = w0 + seconds
        while time.monotonic() < stop:
            for off in offs:
                await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await asyncio.sleep(0.05)
        cpu, wall = time.process_time() - c0, time.monotonic() - w0
    return {"drones": n, "systems_found": len(systems), "mavsdk_cpu_share": cpu / wall}


def mavsdk_once(n: int, args: argparse.Namespace, work: Path) -> dict[str, Any]:
    doc = swarm_world_doc(n, args.seed)
    for v in doc["vehicles"]:
        v["autopilot"] = "px4"
    with stub(doc, work, 1.0, 0.0) as (_, port, _, _, _):
        return asyncio.run(_mavsdk_stream(n, port, args.mavsdk_seconds))


# ----------------------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="2,4,8,16,32")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--gps-noise-m", type=float, default=1.5)
    ap.add_argument(
        "--baro-noise-m",
        type=float,
        default=0.3,
        help="the stub's barometer error (m, Gauss-Markov over 30 s; 0: exact)",
    )
    ap.add_argument("--policy", default="local-search")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout-s", type=float, default=300.0, help="wall limit per flight")
    ap.add_argument("--tick-iterations", type=int, default=300)
    ap.add_argument("--mavsdk-sizes", default="2,4,8")
    ap.add_argument("--mavsdk-seconds", type=float, default=10.0)
    ap.add_argument("--skip", default="", help="comma list of tick,flight,mavsdk")
    ap.add_argument("--json", default=None, metavar="PATH")
    ap.add_argument(
        "--takeover-early",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the loops take control early in the climb (LoopConfig.takeover_early, the "
        "default); --no-takeover-early leaves the climb to the autopilots",
    )
    ap.add_argument(
        "--deadlock-turn",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the paper's field turns a command that a neighbour head on blocks "
        "(LocalPlannerConfig.deadlock_turn_rad, the default); --no-deadlock-turn: off",
    )
    ap.add_argument(
        "--detour",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the paper's field plans round neighbours that jam it "
        "(LocalPlannerConfig.detour_after_s, the default); --no-detour: off",
    )
    ap.add_argument(
        "--keep-logs",
        default=None,
        metavar="DIR",
        help="keep each flight's stub log (.npz) and the loops' per-vehicle results (.json)",
    )
    args = ap.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    sizes = [int(x) for x in args.sizes.split(",") if x]
    variants = [v for v in args.variants.split(",") if v]
    for v in variants:
        if v not in VARIANTS:
            ap.error(f"unknown variant {v!r}; known: {list(VARIANTS)}")
    out: dict[str, Any] = {"args": vars(args), "tick": [], "flight": [], "mavsdk": []}
    if "tick" not in skip:
        for k in (0, 1, 3, 7, 15, 31):
            rt = tick_cost(k, args.tick_iterations)
            out["tick"].append(rt)
            say(
                f"[tick] {k:2d} neighbours: {rt['tick_cpu_ms']:.3f} ms/tick CPU "
                f"(+ range update {rt['range_update_ms']:.3f} ms at half the ticks)"
            )
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if "flight" not in skip:
            for n in sizes:
                for v in variants:
                    say(f"[flight] {n} drones, {v} ...")
                    r: dict[str, Any]
                    try:
                        r = fly_once(n, v, args, work)
                    except Exception as exc:  # keep the bench going; record why
                        r = {"drones": n, "variant": v, "error": f"{type(exc).__name__}: {exc}"}
                    out["flight"].append(r)
                    brief = {k: r[k] for k in r if k != "collision_events"}
                    say(f"[flight] {json.dumps(brief, default=str)}")
        if "mavsdk" not in skip:
            for n in [int(x) for x in args.mavsdk_sizes.split(",") if x]:
                say(f"[mavsdk] {n} drones ...")
                rm: dict[str, Any]
                try:
                    rm = mavsdk_once(n, args, work)
                except Exception as exc:
                    rm = {"drones": n, "error": f"{type(exc).__name__}: {exc}"}
                out["mavsdk"].append(rm)
                say(f"[mavsdk] {rm}")
    say("")
    say(
        "drones variant                   mapped  t_map s  bound s  coll  min sep  raw err  "
        "filt err  cpu share  tick ms  turns  dtour  lag ms  late %  skip %  stub x  load"
    )
    for r in out["flight"]:
        if "error" in r:
            say(f"{r['drones']:6d} {r['variant']:24s} error: {r['error']}")
            continue
        say(
            f"{r['drones']:6d} {r['variant']:24s} {r['mapped']:3d}/{r['pois']:<3d} "
            f"{r['time_to_map_all_s']:8.1f} {r['lower_bound_s']:8.1f} {r['collisions']:5d} "
            f"{r['min_separation_truth_m']:8.2f} {r['raw_rms_m']:8.2f} {r['filtered_rms_m']:9.2f} "
            f"{r['process_cpu_share']:10.2f} {r['tick_cpu_mean_ms']:8.2f} "
            f"{r['deadlock_turns']:6d} {r['detours']:6d} {r['tick_lag_mean_ms']:7.1f} "
            f"{100 * r['late_tick_fraction']:7.1f} {100 * r['skipped_tick_fraction']:7.1f} "
            f"{r['stub_speed']:7.2f} "
            f"{r['load_avg_1min'][0]:4.1f}-{r['load_avg_1min'][1]:.1f}"
        )
    for r in out["mavsdk"]:
        say(f"mavsdk {r}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
