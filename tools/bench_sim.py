"""Benchmark of the SITL stub: real-time factor and CPU use for swarms of 1..500 vehicles.

For each N the whole stub runs in this process (physics 100 Hz, controllers 20 Hz, the default
telemetry set: position messages at 10 Hz per vehicle, plus attitude, GPS, status, ...), every
message encoded by the MAVLink core and sent over UDP to a sink socket that never reads.
Vehicles are flying (GUIDED, airborne, going to a point 200 m away), so controllers, collision
checks and the range sensor all work.

* ``unpaced``: the loop runs as fast as it can; real-time factor = simulated s / wall s.
* ``paced 1x`` (for 50 vehicles and more; ``--no-paced`` skips it): the loop keeps real time;
  CPU use = process s / wall s is the share of one core the swarm needs (single-threaded: 1.0
  = one core saturated).
* ``sim-s per CPU-s``: simulated seconds per second of this process's CPU time, the real-time
  factor it would reach on a core of its own (on a shared machine an unpaced run gets less
  than a core: its CPU share shows how much).

MAVLink system ids are 8 bit, so a swarm holds at most 254 vehicles: N above 250 runs as
several swarms of equal size (at most 250 each, ids 1..), each with its own server and sockets,
all in this one process and one asyncio loop (one core).

``--baseline REV`` (default: the merge base of HEAD with ``main``; ``none`` skips it) checks
REV out into a temporary git worktree and runs this same script there (a subprocess with
``PYTHONPATH`` at that worktree), alternating with the current tree for each N, and prints one
table with both figures side by side; the JSON holds both.

Usage: ``python tools/bench_sim.py --json bench_sim.json [--counts 1,10,50,200,500]``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from mavswarm.mavlink.codec import Codec
from mavswarm.mavlink.dialect import mavlink as mav
from sim.server import PortConfig, SimServer
from sim.swarm import Swarm, SwarmConfig, specs_for


def camera_kw(camera: bool) -> dict[str, Any]:
    """``camera=True`` for SwarmConfig where the measured code has a camera (older trees do
    not: their runs are then without one, and the row says so)."""
    has = "camera" in {f.name for f in fields(SwarmConfig)}
    return {"camera": True} if camera and has else {}


def make_swarm(n: int, speedup: float, camera: bool = False) -> Swarm:
    aps = ["ardupilot" if i % 2 == 0 else "px4" for i in range(n)]
    sw = Swarm(
        SwarmConfig(vehicles=specs_for(n, aps, spacing_m=4.0), speedup=speedup, **camera_kw(camera))
    )
    for v in sw.vehicles:
        if v.is_ardupilot:
            assert v.try_mode(v.p.mode("GUIDED").custom_mode) == mav.MAV_RESULT_ACCEPTED
            assert v.arm() == mav.MAV_RESULT_ACCEPTED
            assert v.takeoff(10.0) == mav.MAV_RESULT_ACCEPTED
        else:
            assert v.arm() == mav.MAV_RESULT_ACCEPTED
            assert v.takeoff(10.0) == mav.MAV_RESULT_ACCEPTED
    # climb out (untimed), then send every vehicle 200 m north
    sw.cfg = replace(sw.cfg, telemetry=False)
    sw.run_steps(1000)
    sw.cfg = replace(sw.cfg, telemetry=True)
    lat, lon, alt = sw.geo.to_geodetic(np.array([[200.0, 0.0, -10.0]]))
    for v in sw.vehicles:
        assert (
            v.reposition(float(lat[0]), float(lon[0]) + 1e-5 * v.i, float(alt[0]), 0.0, math.nan)
            == mav.MAV_RESULT_ACCEPTED
        )
    # warm up (untimed): one simulated second with telemetry, every message encoded once, so
    # that what is built or compiled on first use is not in the timed runs
    warm = Codec(255, 1)
    for _ in range(100):
        sw.step()
        for i, v in enumerate(sw.vehicles):
            for m in sw.drain(i):
                warm.encode(m, src_system=v.system_id, src_component=1)
    return sw


MAX_SWARM = 250  # vehicles per swarm (MAVLink system ids are 1..255)


def split(n: int) -> list[int]:
    """Swarm sizes for N vehicles: as equal as possible, at most :data:`MAX_SWARM` each."""
    k = max(1, math.ceil(n / MAX_SWARM))
    return [n // k + (1 if i < n % k else 0) for i in range(k)]


async def run_one(
    n: int, duration_s: float, speedup: float, sink_port: int, camera: bool = False
) -> dict[str, Any]:
    swarms = [make_swarm(size, speedup, camera) for size in split(n)]
    servers = [
        SimServer(sw, PortConfig(local_base=0, api_base=None, gcs_port=sink_port)) for sw in swarms
    ]
    for server in servers:
        await server.start()
    sockets = [ep for server in servers for ep in server.sockets]
    frames0 = sum(ep.codec.stats.frames_out for ep in sockets)
    sw = swarms[0]
    t0_wall, t0_cpu, t0_sim = time.monotonic(), time.process_time(), sw.clock.now_s
    await asyncio.gather(*(server.run(duration_s) for server in servers))
    wall = time.monotonic() - t0_wall
    cpu = time.process_time() - t0_cpu
    sim_s = sw.clock.now_s - t0_sim
    frames = sum(ep.codec.stats.frames_out for ep in sockets) - frames0
    datagrams = sum(ep.tx_datagrams for ep in sockets)
    for server in servers:
        server.close()
    pos = np.concatenate([s.state.pos_ned_m for s in swarms])
    moved = float(np.mean(np.hypot(pos[:, 0], pos[:, 1])))
    return {
        "vehicles": n,
        "swarms": len(swarms),
        "camera": bool(camera_kw(camera)),
        "mode": "unpaced" if math.isinf(speedup) else f"paced {speedup:g}x",
        "sim_s": round(sim_s, 3),
        "wall_s": round(wall, 3),
        "real_time_factor": round(sim_s / wall, 2),
        "cpu_fraction": round(cpu / wall, 3),
        "sim_s_per_cpu_s": round(sim_s / max(cpu, 1e-9), 2),
        "vehicle_steps_per_s": round(n * sim_s / sw.clock.dt_s / wall),
        "messages_per_sim_s": round(frames / sim_s),
        "datagrams_per_wall_s": round(datagrams / wall),
        "mean_distance_from_home_m": round(moved, 1),
    }


def runs_for(n: int, args: argparse.Namespace) -> list[tuple[float, float]]:
    """(simulated seconds, speedup) of the runs for N vehicles."""
    # small swarms run fast: give them more simulated time for a steady figure
    dur = args.duration * (1 if n >= 50 else 2 if n > 1 else 6)
    runs = [(dur, math.inf)]
    if args.paced and n >= 50:
        runs.append((min(dur, 5.0), 1.0))
    return runs


async def measure(n: int, args: argparse.Namespace) -> list[dict[str, Any]]:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))  # never read: the kernel drops what overflows its buffer
    port = sink.getsockname()[1]
    try:
        return [
            await run_one(n, dur, speedup, port, args.camera) for dur, speedup in runs_for(n, args)
        ]
    finally:
        sink.close()


def _worker_command(args: argparse.Namespace, n: int, out: Path) -> list[str]:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--json", str(out)]
    cmd += ["--counts", str(n), "--duration", str(args.duration)]
    return cmd + ([] if args.paced else ["--no-paced"]) + (["--camera"] if args.camera else [])


def run_tree(tree: Path, n: int, args: argparse.Namespace, tmp: Path) -> list[dict[str, Any]]:
    """The measurement for N vehicles with the code of ``tree`` (a subprocess)."""
    out = tmp / f"{tree.name}-{n}.json"
    env = dict(os.environ, PYTHONPATH=str(tree))
    subprocess.run(_worker_command(args, n, out), env=env, cwd=tree, check=True)
    rows: list[dict[str, Any]] = json.loads(out.read_text(encoding="utf-8"))["results"]
    return rows


def git(*argv: str, cwd: Path) -> str:
    return subprocess.run(
        ["git", *argv], cwd=cwd, check=True, capture_output=True, text=True
    ).stdout.strip()


def progress(label: str, row: dict[str, Any]) -> None:
    print(
        f"{label:>8} N={row['vehicles']:4d} {row['mode']:<9} RTF {row['real_time_factor']:8.2f}  "
        f"CPU {row['cpu_fraction']:.2f}  sim-s/CPU-s {row['sim_s_per_cpu_s']:8.1f}  "
        f"msgs/sim-s {row['messages_per_sim_s']}  load {os.getloadavg()[0]:.1f}",
        file=sys.stderr,
        flush=True,
    )


def compare(args: argparse.Namespace) -> tuple[list[dict[str, Any]], str]:
    """Baseline and current rows, alternating per N; returns (rows, baseline commit)."""
    root = Path(git("rev-parse", "--show-toplevel", cwd=Path(__file__).parent))
    rev = args.baseline or git("merge-base", "HEAD", "main", cwd=root)
    commit = git("rev-parse", "--verify", f"{rev}^{{commit}}", cwd=root)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench_sim_") as tmp_name:
        tmp = Path(tmp_name)
        base = tmp / "baseline"
        git("worktree", "add", "--detach", str(base), commit, cwd=root)
        try:
            for n in args.counts:
                for label, tree in (("baseline", base), ("current", root)):
                    for row in run_tree(tree, n, args, tmp):
                        row["code"] = label
                        rows.append(row)
                        progress(label, row)
        finally:
            git("worktree", "remove", "--force", str(base), cwd=root)
    return rows, commit


def table(rows: list[dict[str, Any]]) -> str:
    """One line per (N, mode): baseline and current side by side (current only without a
    baseline)."""
    base = {(r["vehicles"], r["mode"]): r for r in rows if r.get("code") == "baseline"}
    cur = [r for r in rows if r.get("code", "current") == "current"]
    cols = (
        "real-time factor",
        "CPU (process/wall)",
        "sim-s per CPU-s",
        "vehicle-steps/s",
        "messages per sim-s",
    )
    keys = (
        "real_time_factor",
        "cpu_fraction",
        "sim_s_per_cpu_s",
        "vehicle_steps_per_s",
        "messages_per_sim_s",
    )
    fmt = ("{:.2f}", "{:.2f}", "{:.1f}", "{}", "{}")
    if base:
        head = "| vehicles | mode | " + " | ".join(f"{c} before / after" for c in cols) + " |"
    else:
        head = "| vehicles | mode | " + " | ".join(cols) + " |"
    lines = [head, "|---:|---|" + "---:|" * len(cols)]
    for r in cur:
        b = base.get((r["vehicles"], r["mode"]))
        cells = []
        for k, f in zip(keys, fmt, strict=True):
            now = f.format(r[k])
            cells.append(f"{f.format(b[k])} / {now}" if b else now)
        lines.append(f"| {r['vehicles']} | {r['mode']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--counts", default="1,10,50,200,500")
    ap.add_argument(
        "--duration",
        type=float,
        default=10.0,
        help="simulated seconds per run (x2 below 50 vehicles, x6 for one)",
    )
    ap.add_argument(
        "--no-paced",
        dest="paced",
        action="store_false",
        help="skip the runs of 50+ vehicles paced at 1x",
    )
    ap.add_argument(
        "--baseline",
        default="",
        help="git revision to compare with (default: the merge base with main; none: skip)",
    )
    ap.add_argument(
        "--camera",
        action="store_true",
        help="every vehicle carries its camera (component 100) where the code has one",
    )
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    args.counts = [int(c) for c in args.counts.split(",")]
    commit = None
    if args.worker or args.baseline.lower() == "none":
        rows = []
        for n in args.counts:
            for row in asyncio.run(measure(n, args)):
                rows.append(row)
                if not args.worker:
                    progress("current", row)
    else:
        rows, commit = compare(args)
    if not args.worker:
        print(table(rows))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(
                {
                    "python": platform.python_version(),
                    "machine": platform.machine(),
                    "processor": platform.processor(),
                    "load_average": list(os.getloadavg()),
                    "baseline_commit": commit,
                    "results": rows,
                },
                fh,
                indent=2,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
