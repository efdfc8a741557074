"""Seeded generators of the paper-like 2D and 3D planning worlds.

Reference: Ganesan et al., "Path Planning" (Tables II and III): 2 drones map 25 PoI laid out as
a 5 x 5 grid with obstacles in between; in 3D the PoI fly at altitudes 5-10 and the obstacles
are 1-10 high. The paper gives no scale; following ``../shared/paper/NOTES.md`` (and
``docs/planning.md``) the PoI are ``spacing_m`` = 4 units apart and drones move at most one
unit per step, which puts a single-drone wavefront tour near the paper's 113 steps.

Construction (everything on the 1-unit lattice, so grid planners and the lower bound are exact):
- area ``[0, 2*margin + 4*spacing]`` per horizontal axis (21 x 21 by default), PoI at
  ``margin + spacing * i`` (cell centres 2.5, 6.5, ..., 18.5), ``n_high`` of them high priority;
- candidate obstacle sites are the points *between* PoI: the 40 midpoints of neighbouring PoI
  pairs and the 16 centres of the PoI squares; ``n_obstacles`` sites are drawn without
  replacement and each gets a square box of edge ``obstacle_size_m`` (1 unit: one grid cell);
- drones spawn at random free cell centres, at least ``min_spawn_sep_m`` apart, more than the
  mapping radius from every PoI and not inside or touching an obstacle (``spawn_jitter_m``
  moves them off the lattice, for the sensitivity study);
- 3D: PoI altitudes are drawn from the cell centres 5.5 ... 9.5, obstacle heights from the
  integers 1 ... 10, the ceiling is 12, and drones spawn at 0.5 (one cell above ground).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mavswarm.scenario import DEFAULT_HOME, Box, Poi, Scenario, Vehicle


@dataclass(frozen=True)
class WorldOptions:
    spacing_m: float = 4.0
    margin_m: float = 2.5
    grid_n: int = 5
    n_obstacles: int = 10
    obstacle_size_m: float = 1.0
    n_high: int = 5
    n_drones: int = 2
    min_spawn_sep_m: float = 2.0
    spawn_jitter_m: float = 0.0  # > 0: spawns move off the lattice by U(-j, j) per axis
    fov_m: float = 2.0
    gamma_m: float = 0.5
    ceiling_2d_m: float = 50.0
    cruise_alt_2d_m: float = 5.0
    ceiling_3d_m: float = 12.0
    poi_alt_range_m: tuple[float, float] = (5.0, 10.0)
    obstacle_height_range_m: tuple[int, int] = (1, 10)


def _layout(rng: np.random.Generator, opt: WorldOptions) -> tuple[np.ndarray, np.ndarray, float]:
    n, s, m = opt.grid_n, opt.spacing_m, opt.margin_m
    side = 2 * m + (n - 1) * s
    coords = m + s * np.arange(n)
    pois = np.array([(x, y) for x in coords for y in coords], dtype=float)
    mids = [(x + s / 2, y) for x in coords[:-1] for y in coords]
    mids += [(x, y + s / 2) for x in coords for y in coords[:-1]]
    mids += [(x + s / 2, y + s / 2) for x in coords[:-1] for y in coords[:-1]]
    sites = np.array(mids, dtype=float)
    if opt.n_obstacles > len(sites):
        raise ValueError(f"at most {len(sites)} obstacle sites, asked for {opt.n_obstacles}")
    chosen = sites[rng.choice(len(sites), size=opt.n_obstacles, replace=False)]
    return pois, chosen, side


def _spawns(
    rng: np.random.Generator,
    opt: WorldOptions,
    side: float,
    pois: np.ndarray,
    obstacles: np.ndarray,
) -> np.ndarray:
    cells = np.arange(int(side)) + 0.5
    cand = np.array([(x, y) for x in cells for y in cells])
    half = opt.obstacle_size_m / 2
    ok = np.ones(len(cand), dtype=bool)
    if len(obstacles):
        cheb = np.abs(cand[:, None, :] - obstacles[None, :, :]).max(axis=2)
        ok &= (cheb > half + 0.5).all(axis=1)
    ok &= (np.linalg.norm(cand[:, None] - pois[None], axis=2) > opt.gamma_m + 1e-9).all(axis=1)
    cand = cand[ok]
    chosen: list[np.ndarray] = []
    for idx in rng.permutation(len(cand)):
        p = cand[idx]
        if all(np.linalg.norm(p - q) >= opt.min_spawn_sep_m for q in chosen):
            chosen.append(p)
            if len(chosen) == opt.n_drones:
                out = np.array(chosen)
                if opt.spawn_jitter_m > 0:
                    out = out + rng.uniform(-opt.spawn_jitter_m, opt.spawn_jitter_m, out.shape)
                return out
    raise ValueError("could not place the drones; relax the options")


def _params(opt: WorldOptions, seed: int) -> dict[str, float]:
    return {
        "fov_m": opt.fov_m,
        "gamma_m": opt.gamma_m,
        "seed": float(seed),
        "spacing_m": opt.spacing_m,
    }


def paper_2d(seed: int, opt: WorldOptions | None = None) -> Scenario:
    """The Table II world: 5 x 5 PoI, obstacles in between, ``n_drones`` drones, 2D."""
    o = opt or WorldOptions()
    rng = np.random.default_rng([2, seed])
    pois, obst, side = _layout(rng, o)
    high = set(rng.choice(len(pois), size=o.n_high, replace=False).tolist())
    spawns = _spawns(rng, o, side, pois, obst)
    h = o.obstacle_size_m / 2
    boxes = tuple(
        Box((float(x - h), float(y - h), 0.0), (float(x + h), float(y + h), o.ceiling_2d_m))
        for x, y in obst
    )
    params = _params(o, seed) | {"ceiling_m": o.ceiling_2d_m, "cruise_alt_m": o.cruise_alt_2d_m}
    return Scenario(
        name=f"paper-2d-seed{seed}",
        dims=2,
        home=DEFAULT_HOME,
        area_min_m=(0.0, 0.0, 0.0),
        area_max_m=(side, side, o.ceiling_2d_m),
        obstacles=boxes,
        vehicles=tuple(
            Vehicle(i + 1, (float(p[0]), float(p[1]), 0.0), "ardupilot")
            for i, p in enumerate(spawns)
        ),
        pois=tuple(
            Poi((float(p[0]), float(p[1]), o.cruise_alt_2d_m), i in high)
            for i, p in enumerate(pois)
        ),
        params=params,
    )


def paper_3d(seed: int, opt: WorldOptions | None = None) -> Scenario:
    """The Table III world: as 2D, PoI altitudes in [5, 10], obstacle heights in [1, 10]."""
    o = opt or WorldOptions()
    rng = np.random.default_rng([3, seed])
    pois, obst, side = _layout(rng, o)
    high = set(rng.choice(len(pois), size=o.n_high, replace=False).tolist())
    spawns = _spawns(rng, o, side, pois, obst)
    lo_alt, hi_alt = o.poi_alt_range_m
    alt_cells = np.arange(np.ceil(lo_alt), np.floor(hi_alt)) + 0.5
    alts = rng.choice(alt_cells, size=len(pois))
    hmin, hmax = o.obstacle_height_range_m
    heights = rng.integers(hmin, hmax + 1, size=len(obst))
    h = o.obstacle_size_m / 2
    boxes = tuple(
        Box((float(x - h), float(y - h), 0.0), (float(x + h), float(y + h), float(z)))
        for (x, y), z in zip(obst, heights, strict=True)
    )
    return Scenario(
        name=f"paper-3d-seed{seed}",
        dims=3,
        home=DEFAULT_HOME,
        area_min_m=(0.0, 0.0, 0.0),
        area_max_m=(side, side, o.ceiling_3d_m),
        obstacles=boxes,
        vehicles=tuple(
            Vehicle(i + 1, (float(p[0]), float(p[1]), 0.5), "ardupilot")
            for i, p in enumerate(spawns)
        ),
        pois=tuple(
            Poi((float(p[0]), float(p[1]), float(a)), i in high)
            for i, (p, a) in enumerate(zip(pois, alts, strict=True))
        ),
        params=_params(o, seed),
    )


def scenario_document(s: Scenario, description: str = "") -> dict[str, Any]:
    """A JSON document that :func:`mavswarm.scenario.parse_scenario` reads back to ``s``
    (2D scenarios are written with 2-number positions, as the format requires)."""
    n = s.dims

    def v(p: tuple[float, ...]) -> list[float]:
        return [float(c) for c in p[:n]]

    doc: dict[str, Any] = {
        "name": s.name,
        "dims": s.dims,
        "home": {"lat_deg": s.home.lat_deg, "lon_deg": s.home.lon_deg, "alt_m": s.home.alt_m},
        "area": {"min": v(s.area_min_m), "max": v(s.area_max_m)},
        "obstacles": [
            {"type": "box", "min": v(o.min_m), "max": v(o.max_m)}
            for o in s.obstacles
            if isinstance(o, Box)
        ],
        "vehicles": [
            {"system_id": veh.system_id, "spawn": list(veh.spawn_m), "autopilot": veh.autopilot}
            for veh in s.vehicles
        ],
        "pois": [
            {"position": v(p.position_m), "priority": "high" if p.high_priority else "low"}
            for p in s.pois
        ],
        "params": dict(s.params),
    }
    if description:
        doc["description"] = description
    return doc


def swarm_world_doc(n: int, seed: int, cruise_alt_m: float = 10.0) -> dict[str, Any]:
    """The benchmarks' generated swarm world (``tools/bench_swarm.py``, ``tools/bench_tick.py``)
    as a scenario document: N drones on the south edge (4 m apart, rows of 8), 2N PoI (at
    least 6) on an 8 m lattice north of them, N/2 + 3 boxes of 2 x 2 m between PoI."""
    rng = np.random.default_rng([7, n, seed])
    n_poi = max(6, 2 * n)
    cols = max(3, math.ceil(math.sqrt(n_poi)))
    rows_spawn = math.ceil(n / 8)
    y0 = 4.0 * rows_spawn + 8.0
    width = max(8.0 * cols, 4.0 * min(n, 8) + 8.0)
    lattice = [(y0 + 8.0 * (k // cols), 4.0 + 8.0 * (k % cols)) for k in range(n_poi)]
    mids = [
        (y0 + 8.0 * r + 4.0, 8.0 + 8.0 * c)
        for r in range(math.ceil(n_poi / cols))
        for c in range(cols - 1)
    ]
    picks = rng.choice(len(mids), size=min(len(mids), n // 2 + 3), replace=False)
    boxes = [
        {
            "type": "box",
            "min": [mids[i][0] - 1.0, mids[i][1] - 1.0],
            "max": [mids[i][0] + 1.0, mids[i][1] + 1.0],
        }
        for i in sorted(picks)
    ]
    north_max = max(p[0] for p in lattice) + 6.0
    return {
        "name": f"bench-{n}-s{seed}",
        "dims": 2,
        "area": {"min": [0.0, 0.0], "max": [north_max, width + 4.0]},
        "obstacles": boxes,
        "vehicles": [
            {
                "system_id": i + 1,
                "spawn": [1.0 + 4.0 * (i // 8), 4.0 + 4.0 * (i % 8)],
                "autopilot": ("ardupilot", "px4")[i % 2],
            }
            for i in range(n)
        ],
        "pois": [{"position": [p[0], p[1]]} for p in lattice],
        "params": {
            "cruise_alt_m": cruise_alt_m,
            "ceiling_m": 30.0,
            "collision_radius_m": 0.5,
            "gamma_m": 1.0,
            "range_max_m": 10.0,
            "LAND_SPEED": 150.0,
            "MPC_LAND_SPEED": 1.2,
        },
    }
