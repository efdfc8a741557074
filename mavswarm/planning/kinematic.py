"""Kinematic closed-loop flight of the planners: drones following PoI orders, tick by tick.

A fast discrete-time simulation for the planning benchmark, not the MAVLink SITL stub (that is
the top-level ``sim`` package). No MAVLink, no dynamics: each tick every drone asks its
planner for a move (at most one unit per coordinate for the paper's planners) and jumps there.
Counted per run:

- ``steps``: per drone, the tick at which it mapped its last PoI (``-1`` if it never did);
  the paper's "time steps" of two drones is read as their *sum* (``total_steps``); the
  makespan (ticks until all PoI are mapped) is reported too;
- drone-obstacle collisions: ticks at which a drone's segment enters an obstacle's open
  interior after a collision-free tick (an entry event, per drone);
- drone-drone collisions: entry events of a pair's closest approach during a tick falling
  below ``drone_collision_m``; ``min_separation_m`` is the smallest closest approach seen;
- path length, and the full trajectory when ``record`` is set.

A PoI is mapped only by the drone it is assigned to, when that drone's position at the end of a
tick lies within ``gamma_m`` (Euclidean) of it; the event records the position.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from mavswarm.planning import improved, potential
from mavswarm.planning.geometry import closest_approach, segments_hit_boxes
from mavswarm.planning.order import lattice_planner
from mavswarm.planning.wavefront import WavefrontPlanner
from mavswarm.scenario import Scenario

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class WavefrontSpec:
    """The paper's wavefront planner: one lattice cell per tick along the lowest neighbours."""

    dims: int = 2


PlannerSpec = potential.PFConfig | WavefrontSpec | improved.ImprovedConfig


@dataclass(frozen=True)
class SimConfig:
    max_ticks: int = 1500
    gamma_m: float = 0.5
    drone_collision_m: float = 0.5
    record: bool = False


@dataclass(frozen=True)
class MapEvent:
    tick: int
    drone: int
    poi: int
    pos_m: tuple[float, ...]


@dataclass
class SimResult:
    steps: list[int]
    makespan: int
    complete: bool
    obstacle_collisions: int
    drone_collisions: int
    min_separation_m: float
    path_length_m: list[float]
    events: list[MapEvent] = field(default_factory=list)
    trajectory: FloatArray | None = None  # (ticks + 1, N, dims)

    @property
    def total_steps(self) -> int:
        """Sum of the drones' step counts (max_ticks for a drone that never finished)."""
        return int(sum(s if s >= 0 else self.makespan for s in self.steps))


def simulate(
    scenario: Scenario,
    planner: PlannerSpec,
    orders: list[list[int]],
    *,
    seed: int = 0,
    cfg: SimConfig | None = None,
    wavefront: WavefrontPlanner | None = None,
) -> SimResult:
    """Fly the first ``len(orders)`` vehicles of ``scenario`` through their PoI orders."""
    sc = cfg or SimConfig()
    dims = planner.dims
    if dims != scenario.dims:
        raise ValueError(f"planner is {dims}D but the scenario is {scenario.dims}D")
    n = len(orders)
    pois = scenario.poi_array()[:, :dims]
    boxes = scenario.box_array()[:, :, :dims] if scenario.obstacles else np.zeros((0, 2, dims))
    area_lo = np.asarray(scenario.area_min_m)[:dims]
    area_hi = np.asarray(scenario.area_max_m)[:dims]
    pos = scenario.spawn_array()[:n, :dims].copy()
    rng = np.random.default_rng([7, seed])
    wf = (
        wavefront
        if wavefront is not None
        else (lattice_planner(scenario) if not isinstance(planner, potential.PFConfig) else None)
    )
    ptr = np.zeros(n, dtype=np.int64)
    lengths = np.array([len(o) for o in orders])
    steps = [-1 if lengths[d] else 0 for d in range(n)]
    events: list[MapEvent] = []
    pf_state = (
        potential.init_state(pos, planner) if isinstance(planner, potential.PFConfig) else None
    )
    imp_state = (
        improved.init_state(pos, planner) if isinstance(planner, improved.ImprovedConfig) else None
    )
    traj = [pos.copy()] if sc.record else []
    in_obst: npt.NDArray[np.bool_] = np.zeros(n, dtype=bool)
    iu = np.triu_indices(n, 1)
    too_close = np.zeros(len(iu[0]), dtype=bool)
    obst_hits = 0
    drone_hits = 0
    min_sep = float("inf")
    if n > 1:
        min_sep = float(np.linalg.norm(pos[iu[0]] - pos[iu[1]], axis=1).min())
    path = np.zeros(n)
    tick = 0
    while tick < sc.max_ticks and (ptr < lengths).any():
        tick += 1
        active = ptr < lengths
        goal = np.array(
            [
                pois[orders[d][min(ptr[d], lengths[d] - 1)]] if lengths[d] else pos[d]
                for d in range(n)
            ]
        )
        if pf_state is not None:
            assert isinstance(planner, potential.PFConfig)
            pf_state = potential.step(
                pf_state, potential.PFInputs(goal, active, boxes), planner, rng
            )
            new = pf_state.pos_m
        elif imp_state is not None:
            assert isinstance(planner, improved.ImprovedConfig)
            assert wf is not None
            imp_state = improved.step(
                imp_state, goal, active, boxes, area_lo, area_hi, wf, planner, rng
            )
            new = imp_state.pos_m
        else:
            assert wf is not None
            new = pos.copy()
            for d in np.nonzero(active)[0]:
                dist, hop = wf.field(goal[d])
                c = wf.grid.cell_of(pos[d])[0]
                flat = int(np.ravel_multi_index(tuple(c), dist.shape))
                h = int(hop.ravel()[flat])
                if h >= 0:  # unreachable goals: the drone stays (and the run never completes)
                    nxt = np.array(np.unravel_index(h, dist.shape))
                    new[d] = wf.grid.center_of(nxt)[0]
        # collisions on this tick's segments
        hit = np.asarray(segments_hit_boxes(pos, new, boxes).any(axis=1), dtype=bool)
        obst_hits += int((hit & ~in_obst).sum())
        in_obst = hit
        if n > 1:
            sep = closest_approach(pos[iu[0]], new[iu[0]], pos[iu[1]], new[iu[1]])
            close = sep < sc.drone_collision_m
            drone_hits += int((close & ~too_close).sum())
            too_close = close
            min_sep = min(min_sep, float(sep.min()))
        path += np.linalg.norm(new - pos, axis=1)
        pos = new.copy()
        if sc.record:
            traj.append(pos.copy())
        for d in np.nonzero(active)[0]:
            k = orders[d][ptr[d]]
            if np.linalg.norm(pos[d] - pois[k]) < sc.gamma_m:
                events.append(MapEvent(tick, int(d), int(k), tuple(float(v) for v in pos[d])))
                ptr[d] += 1
                if ptr[d] == lengths[d]:
                    steps[d] = tick
    complete = bool((ptr >= lengths).all())
    return SimResult(
        steps,
        tick,
        complete,
        obst_hits,
        drone_hits,
        min_sep,
        path.tolist(),
        events,
        np.array(traj) if sc.record else None,
    )
