"""``mavswarm plan SCENARIO --planner NAME [--plot PNG]``: fly a scenario with a planner.

The drones fly in the kinematic simulation (:mod:`mavswarm.planning.kinematic`). The PoI are
split and ordered as in the benchmark (:mod:`mavswarm.planning.order`); the command prints the
step counts, collisions, minimum separation and the ratio to the lower bounds.

Supported sizes (:mod:`mavswarm.planning.limits`, ``docs/robustness.md``), checked before any
work: the planners run on a 1 m lattice (one cell per tick, the paper's setting) of bounded
size, PoI count and cells x PoI; a bigger area is refused with the lattice resolution it would
need. Every PoI and spawn must lie in a free lattice cell and every PoI
must be reachable from its drone's spawn. The ``--plot`` destination is checked before the
work too.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from mavswarm.errors import InputError, MavswarmError
from mavswarm.files import check_output
from mavswarm.planning import order
from mavswarm.planning.improved import ImprovedConfig
from mavswarm.planning.kinematic import PlannerSpec, SimConfig, WavefrontSpec, simulate
from mavswarm.planning.limits import check_lattice, lattice_cells
from mavswarm.planning.potential import PFConfig
from mavswarm.planning.wavefront import WavefrontPlanner
from mavswarm.scenario import Scenario, load_scenario

MAX_TICKS = 100_000

PLANNERS = (
    "l1",
    "mse",
    "logcosh",
    "huber0.5",
    "huber1",
    "adaptive-1-1",
    "adaptive-2-1",
    "adaptive-4-1",
    "adaptive-1-2",
    "wavefront",
    "improved",
)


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


def check_size(s: Scenario) -> None:
    """Refuse, at once, a scenario bigger than the planners' supported sizes, or one
    without PoI (``mavswarm plan`` reports ratios to lower bounds over the PoI)."""
    if not s.pois:
        raise InputError("mavswarm plan needs at least one PoI", source=s.source, field="pois")
    check_lattice(s)


def check_reachable(s: Scenario, wf: WavefrontPlanner, groups: list[list[int]]) -> None:
    """Every spawn and PoI in a free lattice cell; every PoI reachable from its drone."""
    blocked = wf.grid.blocked
    pts = s.poi_array()[:, : s.dims]
    spawns = s.spawn_array()[:, : s.dims]
    for what, key, arr in (("vehicles", "spawn", spawns), ("pois", "position", pts)):
        cells = wf.grid.cell_of(arr)
        bad = np.nonzero(blocked[tuple(cells.T)])[0]
        if len(bad):
            i = int(bad[0])
            raise InputError(
                f"{[float(v) for v in arr[i]]} lies in a 1 m planning cell "
                f"blocked by an obstacle (cell {cells[i].tolist()}); move it "
                "clear of the obstacle",
                source=s.source,
                field=f"{what}[{i}].{key}",
            )
    for d, group in enumerate(groups):
        if not group:
            continue
        dist, _ = wf.field(spawns[d])
        cells = wf.grid.cell_of(pts[group])
        unreached = np.nonzero(dist[tuple(cells.T)] < 0)[0]
        if len(unreached):
            i = group[int(unreached[0])]
            raise InputError(
                f"cannot be reached from vehicles[{d}].spawn: the obstacles wall it in",
                source=s.source,
                field=f"pois[{i}].position",
            )


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.3f}" if b > 0 else "n/a"


def plan_main(argv: Sequence[str]) -> int:
    ap = argparse.ArgumentParser(prog="mavswarm plan", description=__doc__.splitlines()[0])
    ap.add_argument("scenario", help="scenario JSON file (docs/scenario.md)")
    ap.add_argument("--planner", choices=PLANNERS, default="improved")
    ap.add_argument("--drones", type=int, default=None, help="use the first N vehicles")
    ap.add_argument("--seed", type=int, default=0, help="noise seed")
    ap.add_argument("--max-ticks", type=int, default=1500, help=f"1..{MAX_TICKS:,}")
    ap.add_argument("--plot", default=None, help="write the trajectories to this PNG")
    args = ap.parse_args(list(argv))
    if not 1 <= args.max_ticks <= MAX_TICKS:
        ap.error(f"--max-ticks must be 1..{MAX_TICKS:,}, got {args.max_ticks}")
    if args.seed < 0:
        ap.error(f"--seed must be >= 0, got {args.seed}")
    try:
        if args.plot is not None:
            check_output(args.plot, "--plot")
        s = load_scenario(args.scenario)
        n = args.drones if args.drones is not None else len(s.vehicles)
        if not 1 <= n <= len(s.vehicles):
            raise InputError(
                f"expected 1..{len(s.vehicles)} (the scenario's vehicles), got {n}",
                source=s.source,
                field="--drones",
            )
        check_size(s)
        wf = order.lattice_planner(s)
        groups = order.split_and_order(s, n)
        check_reachable(s, wf, groups)
        cells, _ = lattice_cells(s)
        if cells * len(s.pois) > 1_000_000:
            print(
                f"mavswarm plan: {len(s.pois)} PoI on {cells:,} cells: ordering and "
                "simulating (up to a minute)",
                file=sys.stderr,
                flush=True,
            )
        orders = order.optimal_orders(s, groups, wf)
        spec = planner_spec(args.planner, s.dims, s.param("fov_m", 2.0))
        res = simulate(
            s,
            spec,
            orders,
            seed=args.seed,
            wavefront=wf,
            cfg=SimConfig(
                max_ticks=args.max_ticks,
                gamma_m=s.param("gamma_m", 0.5),
                record=args.plot is not None,
            ),
        )
    except (MavswarmError, ValueError) as exc:
        print(f"mavswarm plan: {exc}", file=sys.stderr)
        return 2
    lb_order = sum(order.order_length_steps(s, orders, wf))
    lb_free = sum(order.lower_bound_steps(s, groups, wf))
    print(f"scenario {s.name} ({s.dims}D, {n} drones, {len(s.pois)} PoI), planner {args.planner}")
    print(
        f"complete: {res.complete}  steps per drone: {res.steps}  total: {res.total_steps}  "
        f"makespan: {res.makespan}"
    )
    print(
        f"collisions: obstacle {res.obstacle_collisions}, drone-drone {res.drone_collisions}; "
        f"min separation {res.min_separation_m:.2f} m"
    )
    print(
        f"ratio to LB_order ({lb_order:.0f}): {_ratio(res.total_steps, lb_order)}; "
        f"to LB_free ({lb_free:.0f}): {_ratio(res.total_steps, lb_free)}"
    )
    if args.plot is not None and res.trajectory is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        tr = res.trajectory
        fig = plt.figure(figsize=(6, 6))
        ax = fig.add_subplot(1, 1, 1)
        for b in s.box_array():
            ax.add_patch(
                plt.Rectangle(
                    (b[0][0], b[0][1]),
                    b[1][0] - b[0][0],
                    b[1][1] - b[0][1],
                    color="tab:blue",
                    alpha=0.6,
                )
            )
        pts = s.poi_array()
        ax.scatter(
            pts[:, 0],
            pts[:, 1],
            c=["red" if p else "black" for p in s.priority_array()],
            marker="*",
            zorder=3,
        )
        for d in range(tr.shape[1]):
            ax.plot(tr[:, d, 0], tr[:, d, 1], lw=1, marker=".", ms=2)
        ax.set_aspect("equal")
        ax.set(
            title=f"{args.planner}: {res.total_steps} steps", xlabel="north (m)", ylabel="east (m)"
        )
        try:
            fig.savefig(args.plot, dpi=100)
        except OSError as exc:
            print(
                f"mavswarm plan: {args.plot}: --plot: cannot write: {exc.strerror or exc}",
                file=sys.stderr,
            )
            return 2
        finally:
            plt.close(fig)
        print(f"wrote {args.plot}")
    return 0 if res.complete else 1
