"""``mavswarm plan SCENARIO --planner NAME [--plot PNG]``: fly a scenario in the kinematic sim.

The PoI are split and ordered as in the benchmark (:mod:`mavswarm.planning.order`); the command
prints the step counts, collisions, minimum separation and the ratio to the lower bounds.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mavswarm.errors import MavswarmError
from mavswarm.planning import order
from mavswarm.planning.improved import ImprovedConfig
from mavswarm.planning.potential import PFConfig
from mavswarm.planning.sim import PlannerSpec, SimConfig, WavefrontSpec, simulate
from mavswarm.scenario import load_scenario

PLANNERS = ("l1", "mse", "logcosh", "huber0.5", "huber1", "adaptive-1-1", "adaptive-2-1",
            "adaptive-4-1", "adaptive-1-2", "wavefront", "improved")


def planner_spec(name: str, dims: int, fov_m: float = 2.0) -> PlannerSpec:
    """The planner configuration behind a command-line name (see :data:`PLANNERS`)."""
    if name == "wavefront":
        return WavefrontSpec(dims=dims)
    if name == "improved":
        return ImprovedConfig(dims=dims)
    if name == "l1":
        return PFConfig(loss="l1", dims=dims, fov_m=fov_m)
    if name == "mse":
        return PFConfig(loss="mse", dims=dims, fov_m=fov_m)
    if name == "logcosh":
        return PFConfig(loss="logcosh", dims=dims, fov_m=fov_m)
    if name.startswith("huber"):
        return PFConfig(loss="huber", delta=float(name[5:]), dims=dims, fov_m=fov_m)
    if name.startswith("adaptive-"):
        a, b = name.split("-")[1:]
        return PFConfig(loss="huber", adaptive=(float(a), float(b)), dims=dims, fov_m=fov_m)
    raise ValueError(f"unknown planner {name!r}; choose from {', '.join(PLANNERS)}")


def plan_main(argv: Sequence[str]) -> int:
    ap = argparse.ArgumentParser(prog="mavswarm plan", description=__doc__.splitlines()[0])
    ap.add_argument("scenario", help="scenario JSON file (docs/scenario.md)")
    ap.add_argument("--planner", choices=PLANNERS, default="improved")
    ap.add_argument("--drones", type=int, default=None, help="use the first N vehicles")
    ap.add_argument("--seed", type=int, default=0, help="noise seed")
    ap.add_argument("--max-ticks", type=int, default=1500)
    ap.add_argument("--plot", default=None, help="write the trajectories to this PNG")
    args = ap.parse_args(list(argv))
    try:
        s = load_scenario(args.scenario)
        n = args.drones or len(s.vehicles)
        if not 1 <= n <= len(s.vehicles):
            raise ValueError(f"--drones must be 1..{len(s.vehicles)}")
        wf = order.lattice_planner(s)
        groups = order.split_and_order(s, n)
        orders = order.optimal_orders(s, groups, wf)
        spec = planner_spec(args.planner, s.dims, s.param("fov_m", 2.0))
        res = simulate(s, spec, orders, seed=args.seed, wavefront=wf,
                       cfg=SimConfig(max_ticks=args.max_ticks, gamma_m=s.param("gamma_m", 0.5),
                                     record=args.plot is not None))
    except (MavswarmError, ValueError) as exc:
        print(f"mavswarm plan: {exc}", file=sys.stderr)
        return 2
    lb_order = sum(order.order_length_steps(s, orders, wf))
    lb_free = sum(order.lower_bound_steps(s, groups, wf))
    print(f"scenario {s.name} ({s.dims}D, {n} drones, {len(s.pois)} PoI), planner {args.planner}")
    print(f"complete: {res.complete}  steps per drone: {res.steps}  total: {res.total_steps}  "
          f"makespan: {res.makespan}")
    print(f"collisions: obstacle {res.obstacle_collisions}, drone-drone {res.drone_collisions}; "
          f"min separation {res.min_separation_m:.2f} m")
    print(f"ratio to LB_order ({lb_order:.0f}): {res.total_steps / lb_order:.3f}; "
          f"to LB_free ({lb_free:.0f}): {res.total_steps / lb_free:.3f}")
    if args.plot is not None and res.trajectory is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        tr = res.trajectory
        fig = plt.figure(figsize=(6, 6))
        ax = fig.add_subplot(1, 1, 1)
        for b in s.box_array():
            ax.add_patch(plt.Rectangle((b[0][0], b[0][1]), b[1][0] - b[0][0], b[1][1] - b[0][1],
                                       color="tab:blue", alpha=0.6))
        pts = s.poi_array()
        ax.scatter(pts[:, 0], pts[:, 1], c=["red" if p else "black" for p in s.priority_array()],
                   marker="*", zorder=3)
        for d in range(tr.shape[1]):
            ax.plot(tr[:, d, 0], tr[:, d, 1], lw=1, marker=".", ms=2)
        ax.set_aspect("equal")
        ax.set(title=f"{args.planner}: {res.total_steps} steps", xlabel="north (m)",
               ylabel="east (m)")
        fig.savefig(args.plot, dpi=100)
        plt.close(fig)
        print(f"wrote {args.plot}")
    return 0 if res.complete else 1
