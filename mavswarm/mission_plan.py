"""Per-drone missions from a scenario: assign the PoI, plan the paths, write mission files.

The pipeline of Ganesan et al. (task assignment, then path planning around obstacles) turned
into one mission per vehicle:

1. Task assignment (:mod:`mavswarm.assign`, ``docs/assign.md``): the scenario's PoI are split
   among its drones and ordered, high priority first, by a policy with the minimum-makespan
   split (:func:`mavswarm.assign.multi.assign`, ``method="makespan"``).
2. Path planning (:mod:`mavswarm.planning`, ``docs/planning.md``): the improved planner
   (wavefront navigation function + safety filter) flies those orders in the kinematic
   simulation keeping ``clearance_m`` from obstacles, on a wavefront that does not cut corners.
3. Each drone's path is reduced to its turning points (the first, the last and every direction
   change), checked against the obstacles grown by ``check_margin_m``, and turned into a
   MAVLink mission by :func:`mavswarm.missions.build_mission` (takeoff, speed, waypoints, land
   or RTL) for the vehicle's autopilot.

:func:`write_plan_outputs` writes ``N.plan`` and ``N.waypoints`` per system id ``N`` (the names
``mavswarm mission upload DIR`` reads) and ``plan.png``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from mavswarm.assign.best import AUTO, best_assignment
from mavswarm.assign.multi import Assignment, assign
from mavswarm.assign.problem import Instance
from mavswarm.assign.solvers import get_solver
from mavswarm.geo import ne_to_latlon
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.missions import build_mission
from mavswarm.planning.geometry import segments_hit_boxes
from mavswarm.planning.improved import ImprovedConfig
from mavswarm.planning.kinematic import SimConfig, SimResult, simulate
from mavswarm.planning.limits import check_lattice
from mavswarm.planning.order import lattice_planner
from mavswarm.qgcplan import ARDUPILOT, PX4, MissionPlan, plan_frames, write_mission_file
from mavswarm.scenario import Home, Scenario

FloatArray = npt.NDArray[np.float64]
Autopilot = Literal["ardupilot", "px4"]
DEFAULT_POLICY = AUTO  # the best of the policies, the local search and OR-Tools (assign.best)


def poi_instance(s: Scenario) -> tuple[Instance, float]:
    """The assignment instance of a scenario. PoI on a regular lattice become a grid instance
    in lattice units (king moves = the planners' one-unit-per-coordinate steps); returns the
    instance and the metres per unit."""
    pois = s.poi_array()[:, :2]
    starts = s.spawn_array()[:, :2]
    xs, ys = np.unique(pois[:, 0]), np.unique(pois[:, 1])
    n = len(xs)
    spacing = float(np.diff(xs).mean()) if n > 1 else 1.0
    lattice = (
        n == len(ys)
        and n * n == len(pois)
        and n > 1
        and np.allclose(np.diff(xs), spacing)
        and np.allclose(np.diff(ys), spacing)
    )
    if lattice:
        origin = np.array([xs[0], ys[0]])
        return Instance(
            (starts - origin) / spacing, (pois - origin) / spacing, s.priority_array(), grid=n
        ), spacing
    return Instance(starts, pois, s.priority_array(), grid=None, step=1.0), 1.0


def simplify(path: FloatArray) -> FloatArray:
    """Keep the first, the last and every point where the direction changes (2D or 3D)."""
    keep = [0]
    for i in range(1, len(path) - 1):
        a, b = path[i] - path[keep[-1]], path[i + 1] - path[i]
        if np.linalg.norm(b) < 1e-9:
            continue
        turn = (
            float(np.linalg.norm(np.cross(a, b)))
            if len(a) == 3
            else abs(float(a[0] * b[1] - a[1] * b[0]))
        )
        if turn > 1e-9 or float(np.dot(a, b)) < 0:
            keep.append(i)
    keep.append(len(path) - 1)
    return path[keep]


@dataclass(frozen=True)
class PlanSettings:
    policy: str = DEFAULT_POLICY
    clearance_m: float = 0.3  # planned obstacle clearance
    check_margin_m: float = 0.25  # segments closer than this to an obstacle are reported
    speed_m_s: float | None = 1.5  # DO_CHANGE_SPEED; None leaves the vehicle's
    acceptance_radius_m: float = 0.2
    finish: Literal["rtl", "land", "none"] = "land"
    alt_m: float | None = None  # 2D cruise altitude; default the scenario's cruise_alt_m (5)
    compare_with: tuple[str, ...] = ()  # other solvers to compare (assignment only)
    assign_budget_s: float = 1.0  # policy "auto": the time the methods share (assign.best)


@dataclass
class PlannedSwarm:
    """The result: one mission plan per vehicle (by system id) and how it was found."""

    scenario: Scenario
    settings: PlanSettings
    assignments: dict[str, tuple[Assignment, float]]  # policy -> (assignment, seconds)
    unit_m: float
    sim: SimResult
    paths: list[FloatArray]  # flown path per drone (planner resolution)
    waypoints: list[FloatArray]  # turning points per drone (north, east[, alt])
    segments_near_obstacles: int
    plans: dict[int, MissionPlan] = field(default_factory=dict)
    labels: dict[str, str] = field(default_factory=dict)  # policy -> what it ran (auto: winner)

    @property
    def ok(self) -> bool:
        return (
            self.sim.complete
            and self.sim.obstacle_collisions == 0
            and self.segments_near_obstacles == 0
        )


def plan_swarm(
    s: Scenario,
    settings: PlanSettings | None = None,
    *,
    autopilots: Mapping[int, Autopilot] | None = None,
) -> PlannedSwarm:
    """Assign, plan and build every vehicle's mission. ``autopilots`` overrides the scenario's
    autopilot per system id (the mission layout differs: ArduPilot's home item, PX4's NaN yaw).
    Raises ValueError for an unknown policy."""
    cfg = settings or PlanSettings()
    check_lattice(s)  # refuse an area or PoI count beyond the planners' sizes before any work
    inst, unit_m = poi_instance(s)
    results: dict[str, tuple[Assignment, float]] = {}
    labels: dict[str, str] = {}
    for name in dict.fromkeys((cfg.policy, *cfg.compare_with)):
        t0 = time.perf_counter()
        if name == AUTO:
            chosen = best_assignment(inst, budget_s=cfg.assign_budget_s)
            a, labels[name] = chosen.assignment, chosen.describe()
        else:
            a = assign(inst, get_solver(name), method="makespan")
            labels[name] = name
        results[name] = (a, time.perf_counter() - t0)
    orders = [list(o) for o in results[cfg.policy][0].orders]
    res = simulate(
        s,
        ImprovedConfig(dims=s.dims, clearance_m=cfg.clearance_m),
        orders,
        cfg=SimConfig(record=True),
        wavefront=lattice_planner(s, corner_cutting=False),
    )
    assert res.trajectory is not None
    paths = [res.trajectory[:, d, :].astype(float) for d in range(len(orders))]
    waypoints = [simplify(p) for p in paths]
    grow = np.array([-1.0, 1.0])[None, :, None] * cfg.check_margin_m
    boxes = s.box_array()[:, :, : s.dims] + grow if len(s.box_array()) else s.box_array()
    hits = 0
    if len(boxes):
        hits = sum(int(segments_hit_boxes(w[:-1], w[1:], boxes).any()) for w in waypoints)
    out = PlannedSwarm(s, cfg, results, unit_m, res, paths, waypoints, hits, labels=labels)
    alt_m = cfg.alt_m if cfg.alt_m is not None else s.param("cruise_alt_m", 5.0)
    for v, wps in zip(s.vehicles, waypoints, strict=False):
        autopilot = (autopilots or {}).get(v.system_id, v.autopilot)
        # 2D paths fly at the cruise altitude; 3D paths carry their own
        pts = np.column_stack([wps[1:], np.full(len(wps) - 1, alt_m)]) if s.dims == 2 else wps[1:]
        items = build_mission(
            pts,
            home=s.home,
            takeoff_alt_m=alt_m,
            autopilot=autopilot,
            speed_m_s=cfg.speed_m_s,
            acceptance_radius_m=cfg.acceptance_radius_m,
            finish=cfg.finish,
        )
        if autopilot == "ardupilot":
            items = items[1:]  # the plan keeps home apart; vehicle_items() puts it back
        lat, lon = ne_to_latlon(v.spawn_m[0], v.spawn_m[1], s.home.lat_deg, s.home.lon_deg)
        home = Home(float(lat), float(lon), s.home.alt_m + v.spawn_m[2])
        out.plans[v.system_id] = MissionPlan(
            items=tuple(plan_frames(items)),
            home=home,
            firmware_type=ARDUPILOT if autopilot == "ardupilot" else PX4,
            vehicle_type=mav.MAV_TYPE_QUADROTOR,
            hover_speed_m_s=cfg.speed_m_s or 5.0,
        )
    return out


def write_plan_outputs(
    planned: PlannedSwarm,
    out_dir: str | Path,
    *,
    formats: Sequence[str] = (".plan", ".waypoints"),
    plot: bool = True,
) -> list[Path]:
    """``DIR/N.plan`` and ``DIR/N.waypoints`` per system id, and ``DIR/plan.png``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for sysid, plan in sorted(planned.plans.items()):
        for ext in formats:
            path = out / f"{sysid}{ext}"
            write_mission_file(path, plan)
            written.append(path)
    if plot:
        png = out / "plan.png"
        plot_plan(
            planned.scenario,
            planned.paths,
            png,
            f"plan: {planned.settings.policy} orders, improved planner",
        )
        written.append(png)
    return written


def draw_scenario(ax: Any, s: Scenario) -> None:
    """The scenario's obstacles (grey boxes) and PoI (stars, high ones red) on a matplotlib
    axis, seen from above (east right, north up): the map under every trajectory plot."""
    from matplotlib.patches import Rectangle

    for b in s.box_array():
        ax.add_patch(
            Rectangle(
                (b[0, 1], b[0, 0]),
                b[1, 1] - b[0, 1],
                b[1, 0] - b[0, 0],
                color="tab:gray",
                alpha=0.6,
            )
        )
    if s.pois:
        pois, high = s.poi_array(), s.priority_array()
        ax.scatter(pois[~high, 1], pois[~high, 0], marker="*", s=90, c="k", label="PoI")
        ax.scatter(pois[high, 1], pois[high, 0], marker="*", s=120, c="tab:red", label="high PoI")


def plot_plan(
    s: Scenario,
    paths: Sequence[FloatArray],
    png: str | Path,
    title: str,
    flown: Sequence[FloatArray] | None = None,
) -> None:
    """Obstacles, PoI and each drone's planned path (and, if given, the flown one), seen from
    above (east right, north up)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    draw_scenario(ax, s)
    for i, p in enumerate(paths):
        ax.plot(
            p[:, 1],
            p[:, 0],
            "--" if flown else "-",
            lw=1.2,
            color=f"C{i}",
            label=f"drone {i + 1} plan",
        )
        if flown:
            ax.plot(
                flown[i][:, 1],
                flown[i][:, 0],
                lw=1.5,
                color=f"C{i}",
                label=f"drone {i + 1} flown (truth)",
            )
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
