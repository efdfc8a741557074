"""Benchmark of the SITL stub: real-time factor and CPU use for swarms of 1..200 vehicles.

For each N the whole stub runs in this process (physics 100 Hz, controllers 20 Hz, the default
telemetry set: position messages at 10 Hz per vehicle, plus attitude, GPS, status, ...), every
message encoded by the MAVLink core and sent over UDP to a sink socket that never reads.
Vehicles are flying (GUIDED, airborne, going to a point 200 m away), so controllers, collision
checks and the range sensor all work.

* ``unpaced``: the loop runs as fast as it can; real-time factor = simulated s / wall s.
* ``paced 1x`` (for 50 vehicles and more; ``--no-paced`` skips it): the loop keeps real time;
  CPU use = process s / wall s is the share of one core the swarm needs (single-threaded: 1.0
  = one core saturated).

Usage: ``python tools/bench_sim.py --json bench_sim.json [--counts 1,10,50,100,200]``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import platform
import socket
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from sim.server import PortConfig, SimServer
from sim.swarm import Swarm, SwarmConfig, specs_for


def make_swarm(n: int, speedup: float) -> Swarm:
    aps = ["ardupilot" if i % 2 == 0 else "px4" for i in range(n)]
    sw = Swarm(SwarmConfig(vehicles=specs_for(n, aps, spacing_m=4.0), speedup=speedup))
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
    for d in sw.nodes:
        d.drain()
    return sw


async def run_one(n: int, duration_s: float, speedup: float, sink_port: int) -> dict[str, Any]:
    sw = make_swarm(n, speedup)
    server = SimServer(sw, PortConfig(local_base=0, api_base=None, gcs_port=sink_port))
    await server.start()
    frames0 = sum(ep.codec.stats.frames_out for ep in server.sockets)
    t0_wall, t0_cpu, t0_sim = time.monotonic(), time.process_time(), sw.clock.now_s
    await server.run(duration_s)
    wall = time.monotonic() - t0_wall
    cpu = time.process_time() - t0_cpu
    sim_s = sw.clock.now_s - t0_sim
    frames = sum(ep.codec.stats.frames_out for ep in server.sockets) - frames0
    datagrams = sum(ep.tx_datagrams for ep in server.sockets)
    server.close()
    moved = float(np.mean(np.hypot(sw.state.pos_ned_m[:, 0], sw.state.pos_ned_m[:, 1])))
    return {
        "vehicles": n,
        "mode": "unpaced" if math.isinf(speedup) else f"paced {speedup:g}x",
        "sim_s": round(sim_s, 3),
        "wall_s": round(wall, 3),
        "real_time_factor": round(sim_s / wall, 2),
        "cpu_fraction": round(cpu / wall, 3),
        "vehicle_steps_per_s": round(n * sim_s / sw.clock.dt_s / wall),
        "messages_per_sim_s": round(frames / sim_s),
        "datagrams_per_wall_s": round(datagrams / wall),
        "mean_distance_from_home_m": round(moved, 1),
    }


async def main_async(args: argparse.Namespace) -> list[dict[str, Any]]:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))  # never read: the kernel drops what overflows its buffer
    port = sink.getsockname()[1]
    rows = []
    try:
        for n in args.counts:
            # small swarms run fast: give them more simulated time for a steady figure
            dur = args.duration * (1 if n >= 50 else 2 if n > 1 else 6)
            row = await run_one(n, dur, math.inf, port)
            rows.append(row)
            print(
                f"N={n:4d} unpaced  RTF {row['real_time_factor']:8.2f}  "
                f"CPU {row['cpu_fraction']:.2f}  msgs/sim-s {row['messages_per_sim_s']}",
                file=sys.stderr,
                flush=True,
            )
            if args.paced and n >= 50:
                row = await run_one(n, min(dur, 5.0), 1.0, port)
                rows.append(row)
                print(
                    f"N={n:4d} paced 1x RTF {row['real_time_factor']:8.2f}  "
                    f"CPU {row['cpu_fraction']:.2f}",
                    file=sys.stderr,
                    flush=True,
                )
    finally:
        sink.close()
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    head = (
        "| vehicles | mode | real-time factor | CPU (process/wall) | vehicle-steps/s "
        "| messages per sim-s |\n|---:|---|---:|---:|---:|---:|"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['vehicles']} | {r['mode']} | {r['real_time_factor']:.2f} | "
            f"{r['cpu_fraction']:.2f} | {r['vehicle_steps_per_s']} | "
            f"{r['messages_per_sim_s']} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--counts", default="1,10,50,100,200")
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
    args = ap.parse_args(argv)
    args.counts = [int(c) for c in args.counts.split(",")]
    rows = asyncio.run(main_async(args))
    print(table(rows))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(
                {
                    "python": platform.python_version(),
                    "machine": platform.machine(),
                    "processor": platform.processor(),
                    "results": rows,
                },
                fh,
                indent=2,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
