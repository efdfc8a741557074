"""Wavefront planner: breadth-first distance transform on an occupancy grid.

Reference: Ganesan et al., section "Wavefront Planner" (after Zelinsky's wavefront/distance
transform): the goal cell gets value 2, obstacle cells 1, free cells 0; waves 3, 4, ... spread
from the goal through free cells; the path steps to the lowest-valued neighbour. 2D grids are
8-connected, 3D grids 26-connected, so a diagonal move costs one step like an axis move.

With ``corner_cutting=False`` a diagonal move is allowed only when every cell it sweeps past
(the axis-neighbours it passes between) is free, so paths keep half a cell of clearance from
obstacle corners, as a drone of non-zero size needs; the paper's planner cuts corners.

Internally distances are kept as "steps from the goal" (goal 0, ``-1`` for obstacles and cells
the wave never reaches); :func:`paper_values` converts to the paper's numbering. The BFS is a
frontier expansion over a padded, flattened grid (each cell is touched once per neighbour), so
its cost grows linearly with the number of cells.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
_EPS = 1e-9


@dataclass(frozen=True)
class Grid:
    """Occupancy grid: ``blocked[i, j(, k)]``; cell ``i`` spans ``origin + [i, i+1) * res``."""

    blocked: BoolArray
    origin_m: tuple[float, ...]
    resolution_m: float

    @property
    def dims(self) -> int:
        return self.blocked.ndim

    def cell_of(self, points_m: npt.ArrayLike) -> IntArray:
        """(N, dims) integer cell indices of points (clipped into the grid)."""
        p = np.atleast_2d(np.asarray(points_m, dtype=float))[:, : self.dims]
        idx = np.floor((p - np.asarray(self.origin_m)) / self.resolution_m + _EPS).astype(np.int64)
        return np.clip(idx, 0, np.asarray(self.blocked.shape) - 1)

    def center_of(self, cells: npt.ArrayLike) -> FloatArray:
        c = np.atleast_2d(np.asarray(cells, dtype=float))
        return np.asarray(self.origin_m) + (c + 0.5) * self.resolution_m


def grid_from_boxes(
    area_min_m: Sequence[float],
    area_max_m: Sequence[float],
    boxes_m: npt.ArrayLike,
    *,
    resolution_m: float = 1.0,
    dims: int = 2,
    inflate_m: float = 0.0,
) -> Grid:
    """Rasterise (K, 2, >=dims) boxes: a cell is blocked when its open interior overlaps the
    open interior of a box (inflated by ``inflate_m``); touching a face or corner does not block.
    """
    if dims not in (2, 3):
        raise ValueError(f"dims must be 2 or 3, got {dims}")
    if resolution_m <= 0:
        raise ValueError(f"resolution_m must be > 0, got {resolution_m}")
    lo_a = np.asarray(area_min_m, dtype=float)[:dims]
    hi_a = np.asarray(area_max_m, dtype=float)[:dims]
    shape = tuple(int(n) for n in np.maximum(np.ceil((hi_a - lo_a) / resolution_m - _EPS), 1))
    blocked = np.zeros(shape, dtype=bool)
    b = np.asarray(boxes_m, dtype=float)
    if b.size:
        b = b.reshape(-1, 2, b.shape[-1])[:, :, :dims]
        k0 = np.floor((b[:, 0] - inflate_m - lo_a) / resolution_m + _EPS).astype(int)
        k1 = np.ceil((b[:, 1] + inflate_m - lo_a) / resolution_m - _EPS).astype(int)
        k0 = np.clip(k0, 0, shape)
        k1 = np.clip(k1, 0, shape)
        for a, z in zip(k0, k1, strict=True):
            blocked[tuple(slice(int(s), int(e)) for s, e in zip(a, z, strict=True))] = True
    return Grid(blocked, tuple(float(v) for v in lo_a), float(resolution_m))


def _offsets(shape_padded: tuple[int, ...]) -> tuple[IntArray, list[tuple[int, ...]]]:
    strides = np.cumprod((1, *shape_padded[::-1][:-1]))[::-1]
    deltas = [d for d in itertools.product((-1, 0, 1), repeat=len(shape_padded)) if any(d)]
    # axis moves first, then diagonals: the lowest-neighbour rule then prefers straight moves
    deltas.sort(key=lambda d: sum(abs(v) for v in d))
    return np.array([int(np.dot(d, strides)) for d in deltas], dtype=np.int64), deltas


def _move_allowed(free_padded: BoolArray, deltas: list[tuple[int, ...]]) -> BoolArray:
    """(K, cells) flat mask: may a drone move from each padded cell along ``deltas[k]`` without
    cutting a corner, i.e. are all cells of the unit box it sweeps (every partial offset) free?
    Moves are symmetric, so the mask serves the BFS from the goal and the descent alike."""
    shape = free_padded.shape
    out = np.ones((len(deltas), free_padded.size), dtype=bool)
    for k, d in enumerate(deltas):
        axes = [a for a, v in enumerate(d) if v]
        if len(axes) < 2:
            continue
        ok = np.ones(shape, dtype=bool)
        for r in range(1, len(axes)):
            for sub in itertools.combinations(axes, r):
                part = [d[a] if a in sub else 0 for a in range(len(d))]
                ok &= np.roll(free_padded, shift=[-v for v in part], axis=tuple(range(len(d))))
        out[k] = ok.ravel()
    return out


def distance_transform(
    blocked: BoolArray, goal_cell: Sequence[int], *, corner_cutting: bool = True
) -> IntArray:
    """BFS steps from ``goal_cell`` to every cell (8-/26-connected); ``-1`` where unreachable
    or blocked. A blocked goal gives an all ``-1`` result. ``corner_cutting=False`` forbids
    diagonal moves past a blocked axis-neighbour (see the module docstring).
    """
    blk = np.asarray(blocked, dtype=bool)
    goal = tuple(int(g) for g in goal_cell)
    if len(goal) != blk.ndim or not all(0 <= g < n for g, n in zip(goal, blk.shape, strict=True)):
        raise ValueError(f"goal cell {goal} outside grid of shape {blk.shape}")
    pshape = tuple(n + 2 for n in blk.shape)
    inner = tuple(slice(1, -1) for _ in pshape)
    free = np.zeros(pshape, dtype=bool)
    free[inner] = ~blk
    unvisited = free.ravel()
    dist = np.full(unvisited.size, -1, dtype=np.int64)
    g = int(np.ravel_multi_index(tuple(v + 1 for v in goal), pshape))
    if unvisited[g]:
        offs, deltas = _offsets(pshape)
        allowed = None if corner_cutting else _move_allowed(free, deltas)
        stamp = np.zeros(unvisited.size, dtype=np.int64)
        unvisited[g] = False
        dist[g] = 0
        frontier = np.array([g], dtype=np.int64)
        wave = 0
        while frontier.size:
            wave += 1
            nb2 = frontier[:, None] + offs[None, :]
            nb = nb2[allowed[:, frontier].T] if allowed is not None else nb2.ravel()
            nb = nb[unvisited[nb]]
            if not nb.size:
                break
            order = np.arange(nb.size, dtype=np.int64)
            stamp[nb] = order
            nb = nb[stamp[nb] == order]  # de-duplicate without sorting
            unvisited[nb] = False
            dist[nb] = wave
            frontier = nb
    return dist.reshape(pshape)[inner].copy()


def paper_values(dist: IntArray, blocked: BoolArray) -> IntArray:
    """The paper's numbering: goal 2, obstacles 1, never-reached free cells 0, wave k -> k + 2."""
    out = np.zeros(dist.shape, dtype=np.int64)
    out[np.asarray(blocked, dtype=bool)] = 1
    reached = dist >= 0
    out[reached] = dist[reached] + 2
    return out


def next_hop(dist: IntArray, blocked: BoolArray | None = None) -> IntArray:
    """For every cell, the flat index of its lowest-valued reachable neighbour (itself at the
    goal, ``-1`` where unreachable). Vectorised over the whole grid. Given ``blocked``, diagonal
    moves that cut an obstacle corner are not taken (``corner_cutting=False``)."""
    d = np.asarray(dist)
    pshape = tuple(n + 2 for n in d.shape)
    inner = tuple(slice(1, -1) for _ in pshape)
    big = np.iinfo(np.int64).max
    pad = np.full(pshape, big, dtype=np.int64)
    pad[inner] = np.where(d >= 0, d, big)
    _, deltas = _offsets(pshape)
    vals = np.stack(
        [
            pad[tuple(slice(1 + a, n + 1 + a) for a, n in zip(dl, d.shape, strict=True))]
            for dl in deltas
        ]
    )
    if blocked is not None:
        free = np.zeros(pshape, dtype=bool)
        free[inner] = ~np.asarray(blocked, dtype=bool)
        allowed = _move_allowed(free, deltas).reshape(len(deltas), *pshape)[(slice(None), *inner)]
        vals = np.where(allowed, vals, big)
    best = np.argmin(vals, axis=0)
    delta_arr = np.array(deltas, dtype=np.int64)[best]  # (*shape, dims)
    idx = np.indices(d.shape).transpose(*range(1, d.ndim + 1), 0) + delta_arr
    flat = np.ravel_multi_index(
        tuple(np.moveaxis(np.clip(idx, 0, np.array(d.shape) - 1), -1, 0)), d.shape
    )
    out = np.where(d > 0, flat, -1)
    out = np.where(d == 0, np.ravel_multi_index(tuple(np.indices(d.shape)), d.shape), out)
    return np.asarray(out, dtype=np.int64)


@dataclass(frozen=True)
class PlanResult:
    """A wavefront plan. ``reachable`` is False (and ``cells`` empty) when the goal cannot be
    reached from the start; ``steps`` is then -1."""

    reachable: bool
    cells: IntArray  # (L + 1, dims) including start and goal
    waypoints_m: FloatArray  # cell centres of ``cells``

    @property
    def steps(self) -> int:
        return len(self.cells) - 1 if self.reachable else -1


@dataclass
class WavefrontPlanner:
    """Caches one distance transform per goal cell; :meth:`update_map` re-plans."""

    grid: Grid
    corner_cutting: bool = True  # False: diagonal moves keep clear of obstacle corners
    _cache: dict[tuple[int, ...], tuple[IntArray, IntArray]] = field(default_factory=dict)

    def update_map(self, grid: Grid) -> None:
        """New obstacle map: forget every cached wave (plans are recomputed on demand)."""
        self.grid = grid
        self._cache.clear()

    def field(self, goal_m: npt.ArrayLike) -> tuple[IntArray, IntArray]:
        """(distance transform, next-hop table) for the goal cell containing ``goal_m``."""
        key = tuple(int(v) for v in self.grid.cell_of(goal_m)[0])
        if key not in self._cache:
            dist = distance_transform(self.grid.blocked, key, corner_cutting=self.corner_cutting)
            hop = next_hop(dist, None if self.corner_cutting else self.grid.blocked)
            self._cache[key] = (dist, hop)
        return self._cache[key]

    def distance_steps(self, start_m: npt.ArrayLike, goal_m: npt.ArrayLike) -> int:
        dist, _ = self.field(goal_m)
        return int(dist[tuple(self.grid.cell_of(start_m)[0])])

    def plan(self, start_m: npt.ArrayLike, goal_m: npt.ArrayLike) -> PlanResult:
        dist, hop = self.field(goal_m)
        shape = dist.shape
        cell = int(np.ravel_multi_index(tuple(self.grid.cell_of(start_m)[0]), shape))
        flat_dist = dist.ravel()
        if flat_dist[cell] < 0:
            empty = np.zeros((0, self.grid.dims), dtype=np.int64)
            return PlanResult(False, empty, np.zeros((0, self.grid.dims)))
        flat_hop = hop.ravel()
        path = [cell]
        while flat_dist[cell] > 0:  # strictly decreasing, so this terminates
            cell = int(flat_hop[cell])
            path.append(cell)
        cells = np.stack(np.unravel_index(np.array(path), shape), axis=1).astype(np.int64)
        return PlanResult(True, cells, self.grid.center_of(cells))
