"""The mavswarm demo: assign PoI to a swarm, plan collision-free paths, fly them over MAVLink.

1. Task assignment (``mavswarm.assign``): the scenario's PoI are split among its drones and
   ordered (minimum makespan, high priority first) by a shipped policy, beside the exact and
   local-search solvers.
2. Path planning (``mavswarm.planning``): the improved planner (wavefront navigation function
   + safety filter) flies those orders in the kinematic simulation, keeping ``--clearance-m``
   from obstacles (a wavefront that does not cut corners); each drone's path is reduced to its
   turning points, checked against the obstacles, and turned into a MAVLink mission. Steps 1
   and 2 are ``mavswarm mission plan`` (:mod:`mavswarm.mission_plan`): the mission files go to
   ``--out``/``missions/`` (``N.plan``, ``N.waypoints`` per system id).
3. Flight: the SITL stub runs as a separate process (``python -m sim``, one ArduCopter-like and
   one PX4-like vehicle). The bridge reaches it only over UDP: it reads each vehicle's
   ``missions/N.plan``, uploads it as ``mavswarm mission upload`` does (progress, read back and
   compared), arms, starts AUTO and waits until every drone has landed.
4. Results in ``--out`` (default ``out/demo``): ``summary.json``, ``plan.png``, ``flight.png``,
   ``missions/``, and ``vehicleN.waypoints`` (each mission as read back from the vehicle).

This is a tool, not library code: it reads the stub's log for ground truth after the flight.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from mavswarm.mavlink.client import VehicleHandle, connect
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MISSION
from mavswarm.mission_cli import upload_list
from mavswarm.mission_plan import (
    Autopilot,
    PlanSettings,
    plan_swarm,
    plot_plan,
    write_plan_outputs,
)
from mavswarm.onboard.demo import stub_command
from mavswarm.ports import free_udp_port
from mavswarm.qgcplan import MissionPlan, read_mission_file, write_mission_file
from mavswarm.scenario import Scenario, load_scenario, parse_scenario, save_scenario

ROOT = Path(__file__).resolve().parents[1]


def say(text: str) -> None:
    print(text, flush=True)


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


async def fly(
    s: Scenario, missions: Path, speedup: float, out: Path, timeout_s: float
) -> dict[str, object]:
    port = free_udp_port()
    log_path = out / "flight.npz"
    cmd = stub_command(s.source, speedup=speedup, gcs_port=port, log_path=log_path, seed=1)
    say(f"[fly] starting the SITL stub: {' '.join(cmd[1:])}")
    stub = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    plans: dict[int, MissionPlan] = {
        v.system_id: read_mission_file(missions / f"{v.system_id}.plan") for v in s.vehicles
    }
    try:
        async with connect(f"udpin:127.0.0.1:{port}") as conn:
            handles = await conn.wait_vehicles(len(plans), timeout_s=30)
            by_id = {h.sysid: h for h in handles}
            flights: list[Flight] = []
            for v in s.vehicles:
                h = by_id[v.system_id]
                # a tight waypoint radius: the paths turn 0.5 m from obstacle faces
                if v.autopilot == "px4":
                    await h.set_param("NAV_ACC_RAD", 0.2)
                else:
                    await h.set_param("WPNAV_RADIUS", 20.0)
                items = plans[v.system_id].vehicle_items(h.autopilot)
                back = await upload_list(h, items, MISSION)  # progress, read back, compared
                write_mission_file(
                    out / f"vehicle{v.system_id}.waypoints",
                    MissionPlan.from_vehicle(back, h.autopilot, home=plans[v.system_id].home),
                )
                say(
                    f"[fly] vehicle {v.system_id} ({v.autopilot}): uploaded {len(items)} items "
                    f"from {missions.name}/{v.system_id}.plan"
                )
                flights.append(Flight(h, len(items), set()))

            async def start_flight(f: Flight) -> None:
                if f.handle.autopilot == mav.MAV_AUTOPILOT_PX4:
                    await f.handle.arm()
                    await f.handle.set_mode("AUTO.MISSION")
                else:
                    await f.handle.set_mode("GUIDED")
                    await f.handle.arm()
                    await f.handle.set_mode("AUTO")
                    await f.handle.command_long(mav.MAV_CMD_MISSION_START, (0.0, 0.0))

            # all at once: the plans are coordinated in time, and at a high stub speed-up one
            # vehicle's command round trips, taken in turn, start the next one seconds late
            await asyncio.gather(*(start_flight(f) for f in flights))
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
            say(
                f"[fly] {'all vehicles landed and disarmed' if landed else 'TIMED OUT'}"
                f" after {time.monotonic() - start:.1f} s wall ({speedup:g}x)"
            )
    finally:
        stub.send_signal(signal.SIGINT)
        try:
            tail = stub.communicate(timeout=20)[0]
        except subprocess.TimeoutExpired:
            stub.kill()
            tail = stub.communicate()[0]
    say("[fly] stub summary: " + " | ".join(tail.strip().splitlines()[-3:]))
    return {
        "landed": landed,
        "reached": {f.handle.sysid: sorted(f.reached) for f in flights},
        "log": str(log_path),
    }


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
    say(
        f"scenario {s.name}: {len(s.vehicles)} drones, {len(s.pois)} PoI "
        f"({int(s.priority_array().sum())} high), {len(s.obstacles)} obstacles"
    )

    # 1.+2. task assignment and path planning: `mavswarm mission plan`, with the flight's
    # personalities (the mission layout differs: ArduPilot's home item, PX4's NaN yaw)
    flavours: tuple[Autopilot, Autopilot] = ("ardupilot", "px4")
    autopilots = {v.system_id: flavours[i % 2] for i, v in enumerate(s.vehicles)}
    settings = PlanSettings(
        policy=args.policy,
        clearance_m=args.clearance_m,
        speed_m_s=args.speed_m_s,
        acceptance_radius_m=0.2,
        finish="land",
        compare_with=("local-search", "exact"),
    )
    planned = plan_swarm(s, settings, autopilots=autopilots)
    results = planned.assignments
    say("[assign] policy          makespan  total steps  priority-respecting  time")
    for name, (a, dt) in results.items():
        say(
            f"[assign] {name:14s} {a.makespan:9.1f} {a.steps:12.1f} {a.priority_respecting!s:>20}"
            f"  {dt * 1000:6.1f} ms"
        )
    res, paths, waypoints = planned.sim, planned.paths, planned.waypoints
    hits = planned.segments_near_obstacles
    say(
        f"[plan] improved planner: complete={res.complete}, ticks per drone {res.steps}, "
        f"obstacle collisions {res.obstacle_collisions}, min separation "
        f"{res.min_separation_m:.2f} m; waypoints {[len(w) for w in waypoints]}, "
        f"segments within 0.25 m of an obstacle: {hits}"
    )
    missions = out / "missions"
    write_plan_outputs(planned, missions, plot=False)
    plot_plan(s, paths, out / "plan.png", f"plan: {args.policy} orders, improved planner")
    say(
        f"[plan] mission files in {missions}/: "
        f"{', '.join(sorted(p.name for p in missions.iterdir()))}"
    )
    summary: dict[str, object] = {
        "scenario": s.name,
        "assign": {k: {**a.to_dict(), "seconds": dt} for k, (a, dt) in results.items()},
        "assign_unit_m": planned.unit_m,
        "plan": {
            "complete": res.complete,
            "steps": res.steps,
            "obstacle_collisions": res.obstacle_collisions,
            "min_separation_m": res.min_separation_m,
            "waypoints": [len(w) for w in waypoints],
        },
    }
    if not args.no_fly:
        s = flight_scenario(s, out)
        flight = asyncio.run(fly(s, missions, args.speedup, out, args.timeout_s))
        summary["flight"] = flight
        from sim.log import read_log  # ground truth, for the report only

        log = read_log(out / "flight.npz")
        flown = [log.truth_ned_m[:, i, :2].astype(float) for i in range(len(s.vehicles))]
        summary["flight"] = {**flight, "stub_summary": log.summary}
        plot_plan(s, paths, out / "flight.png", "flown on the SITL stub (truth)", flown)
        say(f"[fly] stub: {json.dumps(log.summary)}")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    say(f"results in {out}/ (summary.json, plan.png{', flight.png' if not args.no_fly else ''})")
    ok = res.complete and hits == 0 and (args.no_fly or bool(summary["flight"]["landed"]))  # type: ignore[index]
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
