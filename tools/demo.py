"""The mavswarm demo: assign PoI to a swarm, plan collision-free paths, fly them over MAVLink.

1. Task assignment (``mavswarm.assign``): the scenario's PoI are split among its drones and
   ordered (minimum makespan, high priority first) by a shipped policy, beside the exact and
   local-search baselines.
2. Path planning (``mavswarm.planning``): the improved planner (wavefront navigation function
   + safety filter) flies those orders in the kinematic simulation, keeping ``--clearance-m``
   from obstacles (a wavefront that does not cut corners); each drone's path is reduced to its
   turning points, checked against the obstacles, and turned into a MAVLink mission.
3. Flight: the SITL stub runs as a separate process (``python -m sim``, one ArduCopter-like and
   one PX4-like vehicle). The bridge reaches it only over UDP: it uploads each mission,
   downloads it back to compare, arms, starts AUTO and waits until every drone has landed.
4. Results in ``--out`` (default ``out/demo``): ``summary.json``, ``plan.png``, ``flight.png``.

This is a tool, not library code: it reads the stub's log for ground truth after the flight.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from mavswarm.assign.multi import assign
from mavswarm.assign.problem import Instance
from mavswarm.assign.solvers import get_solver
from mavswarm.mavlink.client import VehicleHandle, connect
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.missions import build_mission, write_waypoints
from mavswarm.planning.geometry import segments_hit_boxes
from mavswarm.planning.improved import ImprovedConfig
from mavswarm.planning.order import lattice_planner
from mavswarm.planning.sim import SimConfig, simulate
from mavswarm.scenario import Scenario, load_scenario, parse_scenario, save_scenario

ROOT = Path(__file__).resolve().parents[1]
FloatArray = npt.NDArray[np.float64]


def say(text: str) -> None:
    print(text, flush=True)


def poi_instance(s: Scenario) -> tuple[Instance, float]:
    """The assignment instance of a scenario. PoI on a regular lattice become a grid instance
    in lattice units (king moves = the planners' one-unit-per-coordinate steps); returns the
    instance and the metres per unit."""
    pois = s.poi_array()[:, :2]
    starts = s.spawn_array()[:, :2]
    xs, ys = np.unique(pois[:, 0]), np.unique(pois[:, 1])
    n = len(xs)
    spacing = float(np.diff(xs).mean()) if n > 1 else 1.0
    lattice = (n == len(ys) and n * n == len(pois) and n > 1
               and np.allclose(np.diff(xs), spacing) and np.allclose(np.diff(ys), spacing))
    if lattice:
        origin = np.array([xs[0], ys[0]])
        return Instance((starts - origin) / spacing, (pois - origin) / spacing,
                        s.priority_array(), grid=n), spacing
    return Instance(starts, pois, s.priority_array(), grid=None, step=1.0), 1.0


def simplify(path: FloatArray) -> FloatArray:
    """Keep the first, the last and every point where the direction changes."""
    keep = [0]
    for i in range(1, len(path) - 1):
        a, b = path[i] - path[keep[-1]], path[i + 1] - path[i]
        if np.linalg.norm(b) < 1e-9:
            continue
        cross = a[0] * b[1] - a[1] * b[0]
        if abs(cross) > 1e-9 or float(np.dot(a, b)) < 0:
            keep.append(i)
    keep.append(len(path) - 1)
    return path[keep]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@dataclass
class Flight:
    handle: VehicleHandle
    items: int
    reached: set[int]


def flight_scenario(s: Scenario, out: Path) -> Scenario:
    """The scenario the stub flies: the drones alternate ArduCopter/PX4 personalities, and a
    drone is a sphere of 0.25 m (the lattice paths pass obstacles 0.5 m off their faces)."""
    doc = s.to_dict()
    for i, v in enumerate(doc["vehicles"]):
        v["autopilot"] = ("ardupilot", "px4")[i % 2]
    doc["params"]["collision_radius_m"] = 0.25
    path = out / "scenario.json"
    save_scenario(parse_scenario(doc, source=str(path)), path)
    return load_scenario(path)


async def fly(s: Scenario, waypoints: list[FloatArray], speedup: float, out: Path,
              timeout_s: float, speed_m_s: float) -> dict[str, object]:
    port = free_port()
    log_path = out / "flight.npz"
    cmd = [sys.executable, "-m", "sim", "--scenario", str(s.source), "--speedup", str(speedup),
           "--gcs-port", str(port), "--api-port-base", "0", "--local-port-base", "0",
           "--log", str(log_path), "--seed", "1"]
    say(f"[fly] starting the SITL stub: {' '.join(cmd[1:])}")
    stub = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    alt_m = s.param("cruise_alt_m", 5.0)
    try:
        async with connect(f"udpin:127.0.0.1:{port}") as conn:
            handles = await conn.wait_vehicles(len(waypoints), timeout_s=30)
            by_id = {h.sysid: h for h in handles}
            flights: list[Flight] = []
            for v, wps in zip(s.vehicles, waypoints, strict=True):
                h = by_id[v.system_id]
                # a tight waypoint radius: the paths turn 0.5 m from obstacle faces
                if v.autopilot == "px4":
                    await h.set_param("NAV_ACC_RAD", 0.2)
                else:
                    await h.set_param("WPNAV_RADIUS", 20.0)
                pts = np.column_stack([wps[1:], np.full(len(wps) - 1, alt_m)])
                items = build_mission(pts, home=s.home, takeoff_alt_m=alt_m,
                                      autopilot=v.autopilot, speed_m_s=speed_m_s,
                                      acceptance_radius_m=0.2, finish="land")
                write_waypoints(out / f"vehicle{v.system_id}.waypoints", items)
                await h.upload_mission(items)
                back = await h.download_mission()
                same = [(a.command, a.x, a.y) for a in items] == \
                    [(b.command, b.x, b.y) for b in back]
                say(f"[fly] vehicle {v.system_id} ({v.autopilot}): uploaded {len(items)} items,"
                    f" downloaded back {'identical' if same else 'DIFFERENT'}")
                flights.append(Flight(h, len(items), set()))
            for f in flights:
                if f.handle.autopilot == mav.MAV_AUTOPILOT_PX4:
                    await f.handle.arm()
                    await f.handle.set_mode("AUTO.MISSION")
                else:
                    await f.handle.set_mode("GUIDED")
                    await f.handle.arm()
                    await f.handle.set_mode("AUTO")
                    await f.handle.command_long(mav.MAV_CMD_MISSION_START, (0.0, 0.0))
            say("[fly] armed and flying in AUTO")
            start = time.monotonic()
            seen_armed = {f.handle.sysid: False for f in flights}
            async for msg in conn.messages("MISSION_ITEM_REACHED", "HEARTBEAT"):
                src = msg.get_srcSystem()
                for f in flights:
                    if f.handle.sysid != src:
                        continue
                    if msg.get_type() == "MISSION_ITEM_REACHED" and msg.seq not in f.reached:
                        f.reached.add(msg.seq)
                        say(f"[fly] vehicle {src}: reached item {msg.seq}/{f.items - 1}")
                    seen_armed[src] |= f.handle.armed
                done = all(seen_armed[f.handle.sysid] and not f.handle.armed for f in flights)
                if done or time.monotonic() - start > timeout_s:
                    break
            landed = all(seen_armed[f.handle.sysid] and not f.handle.armed for f in flights)
            say(f"[fly] {'all vehicles landed and disarmed' if landed else 'TIMED OUT'}"
                f" after {time.monotonic() - start:.1f} s wall ({speedup:g}x)")
    finally:
        stub.send_signal(signal.SIGINT)
        try:
            tail = stub.communicate(timeout=20)[0]
        except subprocess.TimeoutExpired:
            stub.kill()
            tail = stub.communicate()[0]
    say("[fly] stub summary: " + " | ".join(tail.strip().splitlines()[-3:]))
    return {"landed": landed, "reached": {f.handle.sysid: sorted(f.reached) for f in flights},
            "log": str(log_path)}


def plot(s: Scenario, paths: list[FloatArray], png: Path, title: str,
         flown: list[FloatArray] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    for b in s.box_array():
        ax.add_patch(Rectangle((b[0, 1], b[0, 0]), b[1, 1] - b[0, 1], b[1, 0] - b[0, 0],
                               color="tab:gray", alpha=0.6))
    pois, high = s.poi_array(), s.priority_array()
    ax.scatter(pois[~high, 1], pois[~high, 0], marker="*", s=90, c="k", label="PoI")
    ax.scatter(pois[high, 1], pois[high, 0], marker="*", s=120, c="tab:red", label="high PoI")
    for i, p in enumerate(paths):
        ax.plot(p[:, 1], p[:, 0], "--" if flown else "-", lw=1.2, color=f"C{i}",
                label=f"drone {i + 1} plan")
        if flown:
            ax.plot(flown[i][:, 1], flown[i][:, 0], lw=1.5, color=f"C{i}",
                    label=f"drone {i + 1} flown (truth)")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "missions" / "paper-2d.json"))
    ap.add_argument("--policy", default="pointer")
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--clearance-m", type=float, default=0.3, help="planned obstacle clearance")
    ap.add_argument("--speed-m-s", type=float, default=1.5, help="mission speed")
    ap.add_argument("--timeout-s", type=float, default=240.0, help="wall-clock flight limit")
    ap.add_argument("--out", default=str(ROOT / "out" / "demo"))
    ap.add_argument("--no-fly", action="store_true", help="stop after planning")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("MPLBACKEND", "Agg")
    s = load_scenario(args.scenario)
    say(f"scenario {s.name}: {len(s.vehicles)} drones, {len(s.pois)} PoI "
        f"({int(s.priority_array().sum())} high), {len(s.obstacles)} obstacles")

    # 1. task assignment
    inst, unit_m = poi_instance(s)
    results = {}
    for name in (args.policy, "local-search", "exact"):
        t0 = time.perf_counter()
        a = assign(inst, get_solver(name), method="makespan")
        results[name] = (a, time.perf_counter() - t0)
    say("[assign] policy          makespan  total steps  priority-respecting  time")
    for name, (a, dt) in results.items():
        say(f"[assign] {name:14s} {a.makespan:9.1f} {a.steps:12.1f} {a.priority_respecting!s:>20}"
            f"  {dt * 1000:6.1f} ms")
    chosen = results[args.policy][0]
    orders = [list(o) for o in chosen.orders]

    # 2. path planning
    res = simulate(s, ImprovedConfig(dims=2, clearance_m=args.clearance_m), orders,
                   cfg=SimConfig(record=True), wavefront=lattice_planner(s, corner_cutting=False))
    assert res.trajectory is not None
    paths = [res.trajectory[:, d, :] for d in range(len(orders))]
    waypoints = [simplify(p) for p in paths]
    boxes = s.box_array()[:, :, :2] + np.array([-1.0, 1.0])[None, :, None] * 0.25
    hits = sum(int(segments_hit_boxes(w[:-1], w[1:], boxes).any()) for w in waypoints)
    say(f"[plan] improved planner: complete={res.complete}, ticks per drone {res.steps}, "
        f"obstacle collisions {res.obstacle_collisions}, min separation "
        f"{res.min_separation_m:.2f} m; waypoints {[len(w) for w in waypoints]}, "
        f"segments within 0.25 m of an obstacle: {hits}")
    plot(s, paths, out / "plan.png", f"plan: {args.policy} orders, improved planner")
    summary: dict[str, object] = {
        "scenario": s.name, "assign": {k: {**a.to_dict(), "seconds": dt}
                                       for k, (a, dt) in results.items()},
        "assign_unit_m": unit_m,
        "plan": {"complete": res.complete, "steps": res.steps,
                 "obstacle_collisions": res.obstacle_collisions,
                 "min_separation_m": res.min_separation_m,
                 "waypoints": [len(w) for w in waypoints]},
    }
    if not args.no_fly:
        s = flight_scenario(s, out)
        flight = asyncio.run(fly(s, waypoints, args.speedup, out, args.timeout_s,
                                 args.speed_m_s))
        summary["flight"] = flight
        from sim.log import read_log  # ground truth, for the report only

        log = read_log(out / "flight.npz")
        flown = [log.truth_ned_m[:, i, :2].astype(float) for i in range(len(s.vehicles))]
        summary["flight"] = {**flight, "stub_summary": log.summary}
        plot(s, paths, out / "flight.png", "flown on the SITL stub (truth)", flown)
        say(f"[fly] stub: {json.dumps(log.summary)}")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    say(f"results in {out}/ (summary.json, plan.png{', flight.png' if not args.no_fly else ''})")
    ok = res.complete and hits == 0 and (args.no_fly or bool(summary["flight"]["landed"]))  # type: ignore[index]
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
