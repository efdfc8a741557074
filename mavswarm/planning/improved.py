"""Improved planner: a potential field on the wavefront navigation function plus a safety filter.

The paper's cost (``mavswarm.planning.potential``) has two failure modes: ``-L(x, o)`` is no
barrier (the push vanishes at contact for MSE/Huber), so drones collide, and the sum of an
attraction and local repulsions has local minima, so drones stall. This planner keeps the
potential-field idea (each tick, move to lower cost; other drones in view repel) and fixes both:

1. **Attraction without local minima.** The attractive potential is the wavefront distance to
   the goal (``mavswarm.planning.wavefront``, 1-unit lattice), plus a small Euclidean term that
   breaks ties towards the straight line (the Huber delta = 1 direction of the paper's best row).
   A navigation function has no local minimum except the goal, so the drone cannot stall.
2. **Distance-based barrier between drones.** Others within ``barrier_range_m`` add
   ``gain * (1/rho - 1/range)^2`` (rho = separation), which grows without bound at contact.
3. **Safety filter (velocity-obstacle style).** The candidate moves are the lattice moves of
   one maximum step (8 in 2D, 26 in 3D) and staying. A candidate is admissible only if its
   segment does not enter an obstacle and its closest approach to every other drone's move this
   tick stays >= ``safe_sep_m``. Drones decide in index order: earlier drones' moves are
   reserved, later drones are treated as staying, so staying is always admissible and the
   minimum separation holds by induction (given an admissible start).
4. **Deadlock breaking.** A drone that waited ``wait_limit`` ticks without progress must take
   its best admissible non-staying move.

When the goal is within one step it is a candidate too (so a drone that starts off the
lattice still lands exactly on its PoI); afterwards positions stay on the cell-centre lattice,
where the wavefront distance is exact.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mavswarm.planning.geometry import closest_approach, segments_hit_boxes
from mavswarm.planning.wavefront import WavefrontPlanner

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class ImprovedConfig:
    dims: int = 2
    max_step_m: float = 1.0  # one lattice cell per tick
    safe_sep_m: float = 1.0  # guaranteed minimum drone-drone separation
    barrier_gain: float = 2.0
    barrier_range_m: float = 2.0
    tie_weight: float = 0.01
    wait_limit: int = 3


@dataclass(frozen=True)
class ImprovedState:
    pos_m: FloatArray  # (N, dims)
    waited: IntArray  # (N,) ticks without progress
    velocity_m_s: FloatArray


def init_state(pos_m: npt.ArrayLike, cfg: ImprovedConfig) -> ImprovedState:
    p = np.array(np.atleast_2d(pos_m), dtype=float)[:, : cfg.dims]
    return ImprovedState(p, np.zeros(len(p), dtype=np.int64), np.zeros_like(p))


def _moves(dims: int, step_m: float) -> FloatArray:
    return np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=dims))) * step_m


def step(
    state: ImprovedState,
    goal_m: FloatArray,
    active: BoolArray,
    boxes_m: FloatArray,
    area_min_m: FloatArray,
    area_max_m: FloatArray,
    wavefront: WavefrontPlanner,
    cfg: ImprovedConfig,
) -> ImprovedState:
    """One tick for all drones (sequential in index order inside, see the module docstring)."""
    x = state.pos_m
    n, dims = x.shape
    moves = _moves(dims, cfg.max_step_m)
    stay = int(np.nonzero(~moves.any(axis=1))[0][0])
    new = x.copy()
    waited = state.waited.copy()
    lo = np.asarray(area_min_m)[:dims]
    hi = np.asarray(area_max_m)[:dims]
    for i in range(n):
        if not active[i]:
            waited[i] = 0
            continue
        cand = x[i] + moves
        if np.abs(goal_m[i][:dims] - x[i]).max() <= cfg.max_step_m + 1e-9:
            cand = np.vstack([cand, goal_m[i][None, :dims]])  # the final approach, off-lattice
        ok = np.all((cand >= lo) & (cand <= hi), axis=1)
        p0 = np.broadcast_to(x[i], cand.shape)
        if boxes_m.size:
            ok &= ~segments_hit_boxes(np.ascontiguousarray(p0), cand, boxes_m).any(axis=1)
        barrier = np.zeros(len(cand))
        for j in range(n):
            if j == i:
                continue
            bj1 = new[j] if j < i else x[j]
            sep = closest_approach(p0, cand, x[j][None, :], bj1[None, :])
            ok &= sep >= cfg.safe_sep_m - 1e-9
            rho = np.maximum(np.linalg.norm(cand - bj1, axis=1), 1e-6)
            barrier += cfg.barrier_gain * np.maximum(0.0, 1.0 / rho - 1.0 / cfg.barrier_range_m)**2
        dist, _ = wavefront.field(goal_m[i])
        cells = wavefront.grid.cell_of(cand)
        phi = dist[tuple(cells.T)].astype(float)
        phi = np.where(phi < 0, np.inf, phi)
        cost = phi + cfg.tie_weight * np.linalg.norm(cand - goal_m[i][:dims], axis=1) + barrier
        cost = np.where(ok, cost, np.inf)
        if waited[i] >= cfg.wait_limit:
            forced = cost.copy()
            forced[stay] = np.inf
            if np.isfinite(forced).any():
                cost = forced
        best = int(np.argmin(cost))
        if not np.isfinite(cost[best]):
            best = stay
        progress = phi[best] < phi[stay]
        waited[i] = 0 if progress else waited[i] + 1
        new[i] = cand[best]
    return ImprovedState(new, waited, new - x)
