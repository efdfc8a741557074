"""``mavswarm fly``: fly a scenario's swarm with one onboard loop per vehicle.

``mavswarm fly SCENARIO --connect URL [--connect URL ...]`` assigns the scenario's PoI to its
vehicles (the shipped pointer network, minimum makespan, by default), uploads each vehicle's
mission (NAV_TAKEOFF, NAV_WAYPOINT per PoI, RTL) and flies them with one
:class:`~mavswarm.onboard.loop.VehicleLoop` per vehicle in this process, over the swarm bus
(``--bus local`` or ``mqtt://HOST:PORT``). With ``--vehicle SYSID`` it runs only that
vehicle's loop on the mission already on the vehicle, as a companion computer would: several
such processes, one per vehicle, form a swarm over MQTT. ``mavswarm demo`` (the README's main
command) flies the stub with this code: :mod:`mavswarm.onboard.demo`.

References: the onboard loop (``docs/onboard.md``); the task assignment (``docs/assign.md``);
the mission layout (``mavswarm.missions.build_mission``).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mavswarm.errors import InputError, MavswarmError
from mavswarm.mavlink.client import Connection, VehicleHandle, connect
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ProtocolError, ProtocolTimeout
from mavswarm.mavlink.mission import MissionItem
from mavswarm.missions import build_mission
from mavswarm.onboard import planner as pl
from mavswarm.onboard.bus import LocalHub, MappedMsg, open_bus, reset_swarm
from mavswarm.onboard.loop import (
    LocalFrame,
    LoopConfig,
    LoopEvent,
    LoopResult,
    LoopState,
    VehicleLoop,
)
from mavswarm.onboard.takeover import reassign
from mavswarm.scenario import Scenario, load_scenario

FloatArray = npt.NDArray[np.float64]
ROOT = Path(__file__).resolve().parents[2]


# ----------------------------------------------------------------------------------------------
# Assignment and missions
# ----------------------------------------------------------------------------------------------


def assign_orders(s: Scenario, policy: str, *, budget_s: float = 1.0) -> list[list[int]]:
    """PoI orders per scenario vehicle (:func:`assign_labelled` without the label)."""
    return assign_labelled(s, policy, budget_s=budget_s)[0]


def assign_labelled(
    s: Scenario, policy: str, *, budget_s: float = 1.0
) -> tuple[list[list[int]], str]:
    """PoI orders per scenario vehicle (minimum makespan with ``policy``; high PoI first) and
    what gave them: ``policy`` itself, or for ``auto`` (:mod:`mavswarm.assign.best`) the
    method that won within ``budget_s`` and every candidate's makespan. PoI on a regular square
    lattice become a grid instance in lattice units, as the policies were trained on; others a
    continuous instance in metres."""
    from mavswarm.assign.best import AUTO, best_assignment
    from mavswarm.assign.multi import assign
    from mavswarm.assign.solvers import get_solver
    from mavswarm.mission_plan import poi_instance

    inst, _ = poi_instance(s)
    if policy == AUTO:
        chosen = best_assignment(inst, budget_s=budget_s)
        return [list(o) for o in chosen.assignment.orders], chosen.describe()
    a = assign(inst, get_solver(policy), method="makespan")
    return [list(o) for o in a.orders], policy


def mission_for(
    s: Scenario, order: Sequence[int], autopilot: int, *, speed_m_s: float | None = None
) -> list[MissionItem]:
    """One vehicle's mission: take-off to the cruise altitude, its PoI in order, RTL."""
    pts = s.poi_array()[list(order)]
    alt = s.param("cruise_alt_m", 5.0)
    if s.dims == 2:
        pts = np.column_stack([pts[:, :2], np.full(len(pts), alt)])
    ap = "px4" if autopilot == mav.MAV_AUTOPILOT_PX4 else "ardupilot"
    return build_mission(
        pts,
        home=s.home,
        takeoff_alt_m=alt,
        autopilot=ap,  # type: ignore[arg-type]
        speed_m_s=speed_m_s,
        finish="rtl",
    )


# ----------------------------------------------------------------------------------------------
# Flying
# ----------------------------------------------------------------------------------------------


@dataclass
class FlyReport:
    """The outcome of a flight (vehicle times are ``time_boot_ms`` seconds)."""

    scenario: str
    results: list[LoopResult]
    pois_total: int
    pois_mapped: int  # scenario PoI within gamma of a mapped report (by anyone)
    mapped: list[MappedMsg] = field(default_factory=list)
    errors: dict[int, str] = field(default_factory=dict)
    wall_s: float = 0.0
    assignment: str = ""  # what assigned the PoI (the policy; auto: the winner), "" if on board

    @property
    def ok(self) -> bool:
        """Every PoI of the scenario was mapped (by anyone on the bus; a vehicle that dropped
        out is listed in ``errors`` but its PoI may have been taken over)."""
        return self.pois_mapped == self.pois_total

    @property
    def time_to_map_all_s(self) -> float:
        starts = [r.t_control_s for r in self.results if math.isfinite(r.t_control_s)]
        ends = [r.t_last_mapped_s for r in self.results if math.isfinite(r.t_last_mapped_s)]
        if not starts or not ends or self.pois_mapped < self.pois_total:
            return math.nan
        return max(ends) - min(starts)

    def summary(self) -> dict[str, Any]:
        cpu = [c for r in self.results for c in r.tick_cpu_s]
        return {
            "scenario": self.scenario,
            "ok": self.ok,
            "pois_total": self.pois_total,
            "pois_mapped": self.pois_mapped,
            "time_to_map_all_s": self.time_to_map_all_s,
            "min_separation_est_m": min(
                (r.min_neighbour_sep_m for r in self.results), default=math.inf
            ),
            "distance_m": sum(r.distance_m for r in self.results),
            "tick_cpu_mean_ms": float(np.mean(cpu) * 1e3) if cpu else math.nan,
            "wall_s": self.wall_s,
            "assignment": self.assignment,
            "errors": {str(k): v for k, v in self.errors.items()},
            "vehicles": [r.summary() for r in self.results],
        }


def count_mapped(s: Scenario, mapped: Sequence[MappedMsg], gamma_m: float) -> int:
    """Scenario PoI within ``gamma_m`` (horizontally) of some mapped report."""
    if not mapped or not s.pois:
        return 0
    frame = LocalFrame(s.home)
    m = frame.to_ned(
        np.array([x.lat_deg for x in mapped]),
        np.array([x.lon_deg for x in mapped]),
        np.array([x.alt_amsl_m for x in mapped]),
    )
    p = s.poi_array()[:, :2]
    d = np.linalg.norm(p[:, None, :] - m[None, :, :2], axis=2).min(axis=1)
    return int((d <= gamma_m + 1e-6).sum())


async def upload_with_retries(
    h: VehicleHandle, items: Sequence[MissionItem], attempts: int = 3
) -> None:
    """Upload a mission, again after a failed transfer (a vehicle's own transfer timeouts run
    on its clock: at a high simulator speed-up a busy ground side can miss them)."""
    for k in range(attempts):
        try:
            await h.upload_mission(items)
            return
        except ProtocolError:
            if k == attempts - 1:
                raise
            await asyncio.sleep(0.2)


async def _find(
    conns: Sequence[Connection], sysids: Sequence[int], timeout_s: float
) -> dict[int, VehicleHandle]:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while True:
        found = {h.sysid: h for c in conns for h in c.vehicles()}
        if all(s in found for s in sysids):
            return {s: found[s] for s in sysids}
        if loop.time() > end:
            missing = [s for s in sysids if s not in found]
            raise ProtocolTimeout(f"waiting for vehicle(s) {missing} (heard {sorted(found)})")
        await asyncio.sleep(0.05)


async def fly_swarm(
    s: Scenario,
    urls: Sequence[str],
    *,
    bus_url: str = "local",
    policy: str = "auto",
    assign_budget_s: float = 1.0,
    vehicle: int | None = None,
    cfg: LoopConfig | None = None,
    on_event: Callable[[LoopEvent], None] | None = None,
    swarm: str | None = None,
    wait_s: float = 30.0,
    hub: LocalHub | None = None,
    speed_m_s: float | None = None,
    settle_s: float = 0.0,
    timeout_s: float | None = None,
) -> FlyReport:
    """Fly scenario ``s`` over the vehicles reached through ``urls`` (see the module
    docstring). ``vehicle``: fly only that one, on the mission already on it. ``settle_s``:
    with ``vehicle``, wait this long (wall) after the loop for the others to finish mapping.
    ``timeout_s``: wall-clock limit of the flights; loops still running then are cancelled
    (their setpoints stop; the autopilots' own failsafes hold the vehicles) and reported as
    failed."""
    t_wall = time.monotonic()
    cfg = cfg or LoopConfig(gamma_m=s.param("gamma_m", 1.0))
    world = pl.PlannerWorld.from_scenario(s, cfg.planner)
    frame = LocalFrame(s.home)
    swarm = swarm or s.name
    sysids = [vehicle] if vehicle is not None else [v.system_id for v in s.vehicles]
    if vehicle is not None and vehicle not in {v.system_id for v in s.vehicles}:
        raise InputError(
            f"vehicle {vehicle} is not in the scenario ({[v.system_id for v in s.vehicles]})",
            source=s.source,
            field="vehicles",
        )
    results: list[LoopResult] = []
    errors: dict[int, str] = {}
    assigned_by = ""
    mapped: list[MappedMsg] = []
    async with contextlib.AsyncExitStack() as stack:
        conns = [await stack.enter_async_context(connect(u)) for u in urls]
        handles = await _find(conns, sysids, wait_s)
        if vehicle is None:
            orders, assigned_by = assign_labelled(s, policy, budget_s=assign_budget_s)
            for v, order in zip(s.vehicles, orders, strict=True):
                h = handles[v.system_id]
                if not order:  # nothing to do: it stays on the ground, no loop
                    sysids.remove(v.system_id)
                    if on_event is not None:
                        on_event(
                            LoopEvent(
                                v.system_id,
                                math.nan,
                                "state",
                                "no PoI assigned: stays on the ground",
                            )
                        )
                    continue
                items = mission_for(s, order, h.autopilot, speed_m_s=speed_m_s)
                await upload_with_retries(h, items)
                if on_event is not None:
                    on_event(
                        LoopEvent(
                            v.system_id, math.nan, "state", f"mission uploaded: {len(order)} PoI"
                        )
                    )

        if vehicle is None:  # this process flies the whole swarm: forget the last flight's
            await reset_swarm(bus_url, swarm, hub=hub)  # retained states (docs/bus.md)

        loops: dict[int, VehicleLoop] = {}

        async def one(h: VehicleHandle) -> LoopResult:
            async with open_bus(bus_url, swarm=swarm, sysid=h.sysid, hub=hub) as bus:
                spawn = next(v.spawn_m for v in s.vehicles if v.system_id == h.sysid)
                loop = loops[h.sysid] = VehicleLoop(
                    h,
                    bus,
                    cfg=cfg,
                    world=world,
                    frame=frame,
                    on_event=on_event,
                    takeover=reassign,
                    ground_down_m=-float(spawn[2]),
                )
                res = await loop.run()
                if vehicle is not None and settle_s > 0:
                    end = time.monotonic() + settle_s
                    while time.monotonic() < end and count_mapped(
                        s, bus.mapped(), cfg.gamma_m
                    ) < len(s.pois):
                        await asyncio.sleep(0.2)
                mapped.extend(bus.mapped())
                return res

        tasks = [asyncio.create_task(one(handles[sid])) for sid in sysids]
        _, pending = await asyncio.wait(tasks, timeout=timeout_s)
        for task in pending:
            task.cancel()
        outcomes: list[object] = []
        for sid, task in zip(sysids, tasks, strict=True):
            try:
                outcomes.append(await task)
            except asyncio.CancelledError:
                res = loops[sid].result if sid in loops else LoopResult(sid, "?")
                res.state = LoopState.FAILED
                res.reason = f"timed out after {timeout_s:g} s (wall)"
                outcomes.append(res)
            except BaseException as exc:
                outcomes.append(exc)
        for sid, out in zip(sysids, outcomes, strict=True):
            if isinstance(out, LoopResult):
                results.append(out)
                if out.state is not LoopState.DONE:
                    errors[sid] = f"{out.state.value}: {out.reason}"
            elif isinstance(out, MavswarmError):
                errors[sid] = str(out)
            elif isinstance(out, BaseException):
                raise out
    unique = {(m.sysid, m.lat_deg, m.lon_deg, m.alt_amsl_m): m for m in mapped}
    allm = list(unique.values())
    return FlyReport(
        s.name,
        results,
        len(s.pois),
        count_mapped(s, allm, cfg.gamma_m),
        allm,
        errors,
        time.monotonic() - t_wall,
        assigned_by,
    )


# ----------------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------------


def progress_printer(t0: float) -> Callable[[LoopEvent], None]:
    def show(ev: LoopEvent) -> None:
        t = f"{ev.t_s:7.1f}s" if math.isfinite(ev.t_s) else "      - "
        print(f"[vehicle {ev.sysid:3d} {t}] {ev.kind}: {ev.text}", flush=True)

    return show


def print_summary(rep: FlyReport) -> None:
    if rep.assignment:
        print(f"assignment: {rep.assignment}")
    print(
        f"{'sysid':>5} {'ap':>9} {'state':>12} {'PoI':>4} {'mapped':>6} {'skip':>4} "
        f"{'taken':>5} {'dist m':>7} {'min sep m':>9} {'ticks':>6} {'ms/tick':>7} "
        f"{'filt %':>6} {'baro':>6} {'ekf':>5}"
    )
    for r in rep.results:
        ft = 100.0 * r.filter_changed / max(r.ticks, 1)
        cpu = np.mean(r.tick_cpu_s) * 1e3 if r.tick_cpu_s else math.nan
        # the heights the barometer gave in the air ("-": none, the height was the GPS's)
        baro = f"{r.baro_fused:6d}" if r.baro_fused else f"{'-':>6}"
        # the autopilot's EKF: "ok" checked before arming (+N in-flight warnings), "-" not
        ekf = ("ok" + (f"+{r.ekf_warnings}" if r.ekf_warnings else "")) if r.ekf_checked else "-"
        print(
            f"{r.sysid:5d} {r.autopilot:>9} {r.state.value:>12} {r.pois_assigned:4d} "
            f"{len(r.mapped):6d} {r.skipped:4d} {r.pois_taken_over:5d} {r.distance_m:7.1f} "
            f"{r.min_neighbour_sep_m:9.2f} {r.ticks:6d} {cpu:7.3f} {ft:6.1f} {baro} {ekf:>5}"
        )
    sm = rep.summary()
    print(
        f"PoI mapped {rep.pois_mapped}/{rep.pois_total}; time to map all "
        f"{sm['time_to_map_all_s']:.1f} s (vehicle time); min separation (estimates) "
        f"{sm['min_separation_est_m']:.2f} m; distance {sm['distance_m']:.1f} m; "
        f"wall {rep.wall_s:.1f} s"
    )
    for sid, err in rep.errors.items():
        print(f"vehicle {sid}: {err}")


def _fly_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mavswarm fly", description=__doc__.splitlines()[0])
    ap.add_argument("scenario", help="scenario file (docs/scenario.md)")
    ap.add_argument(
        "--connect",
        action="append",
        required=True,
        metavar="URL",
        help="MAVLink connection string (repeatable), e.g. udpin:0.0.0.0:14550",
    )
    ap.add_argument("--bus", default="local", help="swarm bus: local or mqtt://HOST:PORT")
    ap.add_argument("--swarm", default=None, help="swarm name on the bus (default: scenario)")
    ap.add_argument(
        "--vehicle",
        type=int,
        default=None,
        metavar="SYSID",
        help="run only this vehicle's loop, on the mission already on it",
    )
    ap.add_argument(
        "--policy",
        default="auto",
        help="assignment policy: auto (default: the best of the pointer policy, the min-max "
        "local search, with several drones the neural makespan decoder, and OR-Tools within "
        "--assign-budget-s) or one of mavswarm assign's",
    )
    ap.add_argument(
        "--assign-budget-s",
        type=float,
        default=1.0,
        help="with --policy auto: the seconds the assignment methods share",
    )
    ap.add_argument("--gamma-m", type=float, default=None, help="PoI mapped within this")
    ap.add_argument("--speed-m-s", type=float, default=None, help="cruise speed")
    ap.add_argument("--raw-pose", action="store_true", help="feed the raw fix to the planner")
    ap.add_argument("--no-safety-filter", action="store_true")
    ap.add_argument("--cost", default=None, choices=pl.COSTS, help="potential-field cost")
    ap.add_argument(
        "--planner",
        default=None,
        choices=pl.PLANNERS,
        help="local planner: potential (the paper's field, default) or navfield (the improved "
        "planner: wavefront navigation function + barrier)",
    )
    ap.add_argument("--wait-s", type=float, default=30.0, help="wait for vehicles (wall)")
    ap.add_argument(
        "--settle-s",
        type=float,
        default=60.0,
        help="with --vehicle: wait for the others' PoI after the own loop (wall)",
    )
    ap.add_argument("--timeout-s", type=float, default=None, help="wall-clock flight limit")
    ap.add_argument("--json", default=None, metavar="PATH", help="write the summary here")
    return ap


def loop_config(s: Scenario, args: argparse.Namespace) -> LoopConfig:
    planner = LoopConfig().planner
    if args.speed_m_s is not None:
        planner = replace(planner, speed_m_s=args.speed_m_s)
    if args.no_safety_filter:
        planner = replace(planner, use_safety_filter=False)
    if args.cost is not None:
        planner = replace(planner, cost=args.cost)
    if args.planner is not None:
        planner = replace(planner, planner=args.planner)
    gamma = args.gamma_m if args.gamma_m is not None else s.param("gamma_m", 1.0)
    return LoopConfig(gamma_m=gamma, planner=planner, use_filter=not args.raw_pose)


def fly_main(argv: Sequence[str]) -> int:
    args = _fly_parser().parse_args(list(argv))
    if args.bus != "local" and not args.bus.startswith("mqtt://"):
        print(
            f"mavswarm fly: --bus must be 'local' or 'mqtt://[user:pass@]HOST:PORT', got "
            f"{args.bus!r}",
            file=sys.stderr,
        )
        return 2
    try:
        s = load_scenario(args.scenario)
        cfg = loop_config(s, args)
        if args.vehicle is not None and args.vehicle not in {v.system_id for v in s.vehicles}:
            raise InputError(
                f"--vehicle {args.vehicle} is not one of the scenario's vehicles "
                f"{[v.system_id for v in s.vehicles]}",
                source=s.source,
                field="vehicles",
            )
    except (InputError, ValueError) as exc:
        print(f"mavswarm fly: {exc}", file=sys.stderr)
        return 2
    try:
        rep = asyncio.run(
            fly_swarm(
                s,
                args.connect,
                bus_url=args.bus,
                policy=args.policy,
                assign_budget_s=args.assign_budget_s,
                vehicle=args.vehicle,
                cfg=cfg,
                on_event=progress_printer(time.monotonic()),
                swarm=args.swarm,
                wait_s=args.wait_s,
                speed_m_s=args.speed_m_s,
                settle_s=args.settle_s if args.vehicle else 0.0,
                timeout_s=args.timeout_s,
            )
        )
    except (MavswarmError, OSError) as exc:
        print(f"mavswarm fly: {exc}", file=sys.stderr)
        return 1
    print_summary(rep)
    if args.json:
        Path(args.json).write_text(json.dumps(rep.summary(), indent=2, default=str) + "\n")
    return 0 if rep.ok else 1
