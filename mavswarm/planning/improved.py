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
   tick stays >= ``safe_sep_m``; with ``clearance_m > 0`` the segment must also keep that
   distance from every obstacle box. Drones decide in index order: earlier drones' moves are
   reserved, later drones are treated as staying, so staying is always admissible and the
   minimum separation holds by induction (given an admissible start).
4. **Deadlock breaking.** A drone that waited ``wait_limit`` ticks without progress must take
   its best admissible non-staying move.

**Hybrid mode** (``nominal`` set, e.g. the paper's Huber delta = 1 field): the drone takes the
paper's potential-field step whenever the safety filter admits it and it keeps making
wavefront progress; a refused step, or ``fallback_after`` ticks without progress (a stall or
an oscillation), switches that drone to the navigation function until its next PoI. This is
the paper's planner with a safety filter and a wavefront fallback bolted on.

When the goal is within one step it is a candidate too (so a drone that starts off the
lattice still lands exactly on its PoI); afterwards positions stay on the cell-centre lattice,
where the wavefront distance is exact.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from mavswarm.planning import potential
from mavswarm.planning.geometry import closest_approach, segments_hit_boxes
from mavswarm.planning.potential import PFConfig, PFInputs, PFState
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
    # keep segments this far from obstacle boxes (a drone's radius plus tracking margin); use
    # with a ``corner_cutting=False`` wavefront so the navigation function agrees with the
    # filter. 0 = the benchmark's point drones
    clearance_m: float = 0.0
    # hybrid mode: follow this (paper) potential field while its step is admissible and makes
    # wavefront progress; fall back to the navigation function for the rest of the leg when
    # the step is refused or there was no progress for ``fallback_after`` ticks
    nominal: PFConfig | None = None
    fallback_after: int = 3


@dataclass(frozen=True)
class ImprovedState:
    pos_m: FloatArray  # (N, dims)
    waited: IntArray  # (N,) ticks without progress (deadlock breaking)
    velocity_m_s: FloatArray
    goal_m: FloatArray  # goal of the last tick (a change starts a new leg)
    best_phi: FloatArray  # (N,) best wavefront distance reached on this leg
    since_progress: IntArray
    fallback: BoolArray  # (N,) hybrid mode: navigation function for the rest of the leg
    pf: PFState | None  # the nominal planner's state (hybrid mode)


def init_state(pos_m: npt.ArrayLike, cfg: ImprovedConfig) -> ImprovedState:
    p = np.array(np.atleast_2d(pos_m), dtype=float)[:, : cfg.dims]
    n = len(p)
    pf = potential.init_state(p, cfg.nominal) if cfg.nominal is not None else None
    return ImprovedState(
        p,
        np.zeros(n, dtype=np.int64),
        np.zeros_like(p),
        np.full_like(p, np.nan),
        np.full(n, np.inf),
        np.zeros(n, dtype=np.int64),
        np.zeros(n, dtype=bool),
        pf,
    )


def _moves(dims: int, step_m: float) -> FloatArray:
    return np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=dims))) * step_m


def _admissible(
    i: int,
    cand: FloatArray,
    x: FloatArray,
    new: FloatArray,
    boxes_m: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    cfg: ImprovedConfig,
) -> tuple[BoolArray, FloatArray]:
    """(admissible mask, drone barrier cost) of drone i's candidate end points."""
    n = len(x)
    ok = np.all((cand >= lo - 1e-9) & (cand <= hi + 1e-9), axis=1)
    p0 = np.ascontiguousarray(np.broadcast_to(x[i], cand.shape))
    if boxes_m.size:
        ok &= ~segments_hit_boxes(p0, cand, boxes_m).any(axis=1)
    barrier = np.zeros(len(cand))
    for j in range(n):
        if j == i:
            continue
        bj1 = new[j] if j < i else x[j]  # earlier drones: reserved move; later ones: staying
        sep = closest_approach(p0, cand, x[j][None, :], bj1[None, :])
        ok &= sep >= cfg.safe_sep_m - 1e-9
        rho = np.maximum(np.linalg.norm(cand - bj1, axis=1), 1e-6)
        barrier += cfg.barrier_gain * np.maximum(0.0, 1.0 / rho - 1.0 / cfg.barrier_range_m) ** 2
    return ok, barrier


def step(
    state: ImprovedState,
    goal_m: FloatArray,
    active: BoolArray,
    boxes_m: FloatArray,
    area_min_m: FloatArray,
    area_max_m: FloatArray,
    wavefront: WavefrontPlanner,
    cfg: ImprovedConfig,
    rng: np.random.Generator | None = None,
) -> ImprovedState:
    """One tick for all drones (sequential in index order inside, see the module docstring)."""
    x = state.pos_m
    n, dims = x.shape
    g = np.asarray(goal_m, dtype=float)[:, :dims]
    moves = _moves(dims, cfg.max_step_m)
    stay = int(np.nonzero(~moves.any(axis=1))[0][0])
    new = x.copy()
    waited = state.waited.copy()
    leg = ~np.all(np.isclose(g, state.goal_m), axis=1)
    best_phi = np.where(leg, np.inf, state.best_phi)
    since = np.where(leg, 0, state.since_progress)
    fallback = np.where(leg, False, state.fallback)
    lo = np.asarray(area_min_m)[:dims]
    hi = np.asarray(area_max_m)[:dims]
    keep_out = boxes_m  # what the safety filter keeps segments out of
    if cfg.clearance_m > 0 and boxes_m.size:
        keep_out = boxes_m + np.array([-cfg.clearance_m, cfg.clearance_m])[None, :, None]
    pf_new: PFState | None = None
    corners = np.array(list(itertools.product((-1e-6, 1e-6), repeat=dims)))
    if cfg.nominal is not None and state.pf is not None:
        pf_new = potential.step(
            state.pf,
            PFInputs(g, active, boxes_m),
            cfg.nominal,
            rng if rng is not None else np.random.default_rng(0),
        )
    for i in range(n):
        if not active[i]:
            waited[i] = 0
            continue
        dist, _ = wavefront.field(g[i])

        def phi_of(p: FloatArray, dist: IntArray = dist) -> FloatArray:
            # a point on a cell face or corner belongs to every cell touching it: take the best
            best = np.full(len(p), np.inf)
            for off in corners:
                v = dist[tuple(wavefront.grid.cell_of(p + off).T)].astype(float)
                best = np.minimum(best, np.where(v < 0, np.inf, v))
            return best

        if pf_new is not None and not fallback[i]:
            nom = pf_new.pos_m[i][None, :]
            ok_nom, _ = _admissible(i, nom, x, new, keep_out, lo, hi, cfg)
            if ok_nom[0]:
                new[i] = nom[0]
                p_new = float(phi_of(nom)[0])
                if p_new < best_phi[i]:
                    best_phi[i], since[i] = p_new, 0
                else:
                    since[i] += 1
                    fallback[i] = since[i] >= cfg.fallback_after
                waited[i] = 0
                continue
            fallback[i] = True
        # lattice moves from the centre of the drone's cell (a drone left off the lattice by the
        # nominal field snaps back), within one maximum step; staying is candidate ``stay``
        base = wavefront.grid.center_of(wavefront.grid.cell_of(x[i]))[0]
        cand = base + moves
        reach = np.abs(cand - x[i]).max(axis=1) <= cfg.max_step_m + 1e-9
        cand[stay] = x[i]
        reach[stay] = True
        if np.abs(g[i] - x[i]).max() <= cfg.max_step_m + 1e-9:
            cand = np.vstack([cand, g[i][None, :]])  # the final approach, off-lattice
            reach = np.append(reach, True)
        ok, barrier = _admissible(i, cand, x, new, keep_out, lo, hi, cfg)
        ok &= reach
        phi = phi_of(cand)
        # an unknown distance (no free cell around the point) ranks last but stays comparable
        cost = (
            np.where(np.isfinite(phi), phi, 1e6)
            + barrier
            + cfg.tie_weight * np.linalg.norm(cand - g[i], axis=1)
        )
        cost = np.where(ok, cost, np.inf)
        if waited[i] >= cfg.wait_limit:
            forced = cost.copy()
            forced[stay] = np.inf
            if np.isfinite(forced).any():
                cost = forced
        best = int(np.argmin(cost))
        if not np.isfinite(cost[best]):
            best = stay
        progress = bool(phi[best] < phi[stay]) or (not np.isfinite(phi[stay]) and best != stay)
        waited[i] = 0 if progress else waited[i] + 1
        best_phi[i] = min(best_phi[i], phi[best])
        new[i] = cand[best]
    pf = replace(pf_new, pos_m=new.copy()) if pf_new is not None else state.pf
    return ImprovedState(new, waited, new - x, g, best_phi, since, fallback, pf)
