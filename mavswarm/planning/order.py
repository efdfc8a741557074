"""The deterministic PoI split/order used by the benchmark, and its lower bound.

This is deliberately *not* the learned task assignment (``mavswarm.assign``): the planners are
compared on one fixed, documented order.

Split (:func:`split_and_order`): PoI are sorted by (east, north) and cut into ``n_drones``
contiguous groups (sizes differ by at most one); groups go to drones so that the summed
spawn-to-group-centroid distance is smallest (exhaustive for <= 6 drones, else greedy). Order
inside a group: the high-priority PoI first, by nearest neighbour (Euclidean) from the spawn,
then the low-priority ones by nearest neighbour from the last high-priority PoI.
:func:`optimal_orders` then re-orders each group exactly (Held-Karp on wavefront distances,
high priority still first); the benchmark uses that order so that the planners, not the
order, make the difference.

Lower bound: for each drone, the shortest open walk from its spawn through *all* its PoI in
*any* order (priorities ignored), with leg lengths = wavefront distances (grid steps on the
1-unit lattice, 8-/26-connected); exact Held-Karp dynamic programming for groups of up to 14
PoI, the minimum spanning tree weight (a valid but weaker bound) above that. Summed over drones
it bounds the summed step count of any collision-free lattice planner at one cell per step that
serves this split.
"""

from __future__ import annotations

import itertools

import numpy as np
import numpy.typing as npt

from mavswarm.planning.wavefront import WavefrontPlanner, grid_from_boxes
from mavswarm.scenario import Scenario

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def _nn_order(start: FloatArray, pts: FloatArray, idx: list[int]) -> tuple[list[int], FloatArray]:
    out: list[int] = []
    cur = start
    left = list(idx)
    while left:
        d = [float(np.linalg.norm(pts[i] - cur)) for i in left]
        j = left.pop(int(np.argmin(d)))
        out.append(j)
        cur = pts[j]
    return out, cur


def split_and_order(scenario: Scenario, n_drones: int | None = None) -> list[list[int]]:
    """PoI index lists, one per drone (the first ``n_drones`` vehicles), in visiting order."""
    dims = scenario.dims
    pts = scenario.poi_array()[:, :dims]
    spawns = scenario.spawn_array()[:, :dims]
    n = len(spawns) if n_drones is None else n_drones
    if not 1 <= n <= len(spawns):
        raise ValueError(f"n_drones must be 1..{len(spawns)}, got {n}")
    spawns = spawns[:n]
    sorted_idx = sorted(range(len(pts)), key=lambda i: (pts[i][1], pts[i][0]))
    groups = [list(g) for g in np.array_split(np.array(sorted_idx, dtype=int), n)]
    cents = np.array([pts[g].mean(axis=0) if len(g) else np.zeros(dims) for g in groups])
    cost = np.linalg.norm(spawns[:, None, :] - cents[None, :, :], axis=2)
    if n <= 6:
        def perm_cost(p: tuple[int, ...]) -> float:
            return float(sum(cost[d, p[d]] for d in range(n)))

        perm = min(itertools.permutations(range(n)), key=perm_cost)
    else:
        perm_l: list[int] = []
        for d in range(n):
            free = [g for g in range(n) if g not in perm_l]
            perm_l.append(free[int(np.argmin([cost[d, g] for g in free]))])
        perm = tuple(perm_l)
    prio = scenario.priority_array()
    orders: list[list[int]] = []
    for d in range(n):
        g = [int(i) for i in groups[perm[d]]]
        high, cur = _nn_order(spawns[d], pts, [i for i in g if prio[i]])
        low, _ = _nn_order(cur, pts, [i for i in g if not prio[i]])
        orders.append(high + low)
    return orders


def lattice_planner(scenario: Scenario, *, corner_cutting: bool = True) -> WavefrontPlanner:
    """Wavefront planner on the scenario's 1-unit lattice (the lower bound's metric)."""
    return WavefrontPlanner(grid_from_boxes(scenario.area_min_m, scenario.area_max_m,
                                            scenario.box_array(), resolution_m=1.0,
                                            dims=scenario.dims), corner_cutting=corner_cutting)


def distance_matrix(planner: WavefrontPlanner, points_m: FloatArray) -> IntArray:
    """(M, M) wavefront steps between points (row = from); -1 where unreachable."""
    m = len(points_m)
    out = np.zeros((m, m), dtype=np.int64)
    cells = planner.grid.cell_of(points_m)
    for j in range(m):
        dist, _ = planner.field(points_m[j])
        out[:, j] = dist[tuple(cells.T)]
    return out


def held_karp(
    dmat: npt.ArrayLike, first: npt.ArrayLike | None = None
) -> tuple[float, list[int]]:
    """Shortest open path from node 0 through all other nodes (exact dynamic programming).

    ``first`` (bool per node 1..n) marks nodes that must all come before the others (the
    high-priority PoI). Returns (length, visiting order as node numbers 1..n); length is
    ``inf`` when some leg is unreachable (distance < 0).
    """
    d = np.asarray(dmat, dtype=float)
    n = len(d) - 1
    if n <= 0:
        return 0.0, []
    if (d < 0).any():
        return float("inf"), list(range(1, n + 1))
    must = np.zeros(n, dtype=bool) if first is None else np.asarray(first, dtype=bool)
    must_mask = int(sum(1 << k for k in range(n) if must[k]))
    full = 1 << n
    dp = np.full((full, n), np.inf)
    parent = np.full((full, n), -1, dtype=np.int64)
    bits = 1 << np.arange(n)
    for k in range(n):
        if must[k] or must_mask == 0:
            dp[1 << k, k] = d[0, k + 1]
    inner = d[1:, 1:]
    for mask in range(1, full):
        row = dp[mask]
        if not np.isfinite(row).any():
            continue
        cand = row[:, None] + inner
        arg = np.argmin(cand, axis=0)
        best = cand[arg, np.arange(n)]
        ks = np.nonzero((mask & bits) == 0)[0]
        if (mask & must_mask) != must_mask:
            ks = ks[must[ks]]
        if not ks.size:
            continue
        nm = mask | bits[ks]
        better = best[ks] < dp[nm, ks]
        ks, nm = ks[better], nm[better]
        dp[nm, ks] = best[ks]
        parent[nm, ks] = arg[ks]
    last = int(np.argmin(dp[full - 1]))
    length = float(dp[full - 1, last])
    order: list[int] = []
    mask = full - 1
    while last >= 0:
        order.append(last + 1)
        prev = int(parent[mask, last])
        mask &= ~(1 << last)
        last = prev
    return length, order[::-1]


def held_karp_path(dmat: npt.ArrayLike) -> float:
    """Length of the shortest open path from node 0 through all nodes (any order)."""
    return held_karp(dmat)[0]


def two_opt(dmat: npt.ArrayLike, order: list[int], lo: int, hi: int) -> list[int]:
    """Improve ``order[lo:hi]`` (a stretch of an open path from node 0) by 2-opt reversals."""
    d = np.asarray(dmat, dtype=float)
    seq = [0, *order]
    improved = True
    while improved:
        improved = False
        for a in range(lo + 1, hi + 1):
            for b in range(a + 1, hi + 1):
                before = d[seq[a - 1], seq[a]] + (d[seq[b], seq[b + 1]] if b + 1 < len(seq)
                                                  else 0.0)
                after = d[seq[a - 1], seq[b]] + (d[seq[a], seq[b + 1]] if b + 1 < len(seq)
                                                 else 0.0)
                if after < before - 1e-9:
                    seq[a:b + 1] = seq[a:b + 1][::-1]
                    improved = True
    return seq[1:]


def optimal_orders(scenario: Scenario, groups: list[list[int]],
                   planner: WavefrontPlanner | None = None, exact_max: int = 14
                   ) -> list[list[int]]:
    """Re-order each group optimally (high priority first) by wavefront distance: exact
    Held-Karp up to ``exact_max`` PoI, else the given order improved by 2-opt within each
    priority class."""
    wf = planner or lattice_planner(scenario)
    dims = scenario.dims
    pts = scenario.poi_array()[:, :dims]
    spawns = scenario.spawn_array()[:, :dims]
    prio = scenario.priority_array()
    out: list[list[int]] = []
    for dr, seq in enumerate(groups):
        high = [i for i in seq if prio[i]]
        low = [i for i in seq if not prio[i]]
        seq2 = high + low
        dm = distance_matrix(wf, np.vstack([spawns[dr][None, :], pts[seq2]]))
        if len(seq2) <= exact_max:
            _, nodes = held_karp(dm, np.array([prio[i] for i in seq2]))
        else:
            nodes = list(range(1, len(seq2) + 1))
            nodes = two_opt(dm, nodes, 0, len(high))
            nodes = two_opt(dm, nodes, len(high), len(seq2))
        out.append([seq2[k - 1] for k in nodes])
    return out


def mst_weight(dmat: npt.ArrayLike) -> float:
    """Minimum spanning tree weight (Prim) of a symmetric distance matrix."""
    d = np.asarray(dmat, dtype=float)
    d = np.minimum(d, d.T)
    m = len(d)
    if m <= 1:
        return 0.0
    inside = np.zeros(m, dtype=bool)
    inside[0] = True
    best = d[0].copy()
    total = 0.0
    for _ in range(m - 1):
        cand = np.where(inside, np.inf, best)
        j = int(np.argmin(cand))
        total += float(cand[j])
        inside[j] = True
        best = np.minimum(best, d[j])
    return total


def lower_bound_steps(
    scenario: Scenario, orders: list[list[int]], planner: WavefrontPlanner | None = None,
    exact_max: int = 14,
) -> list[float]:
    """Per-drone lower bound (see the module docstring) for the split given by ``orders``."""
    wf = planner or lattice_planner(scenario)
    dims = scenario.dims
    pts = scenario.poi_array()[:, :dims]
    spawns = scenario.spawn_array()[:, :dims]
    out: list[float] = []
    for d, seq in enumerate(orders):
        nodes = np.vstack([spawns[d][None, :], pts[seq]])
        dm = distance_matrix(wf, nodes)
        out.append(held_karp(dm)[0] if len(seq) <= exact_max else mst_weight(dm))
    return out


def order_length_steps(scenario: Scenario, orders: list[list[int]],
                       planner: WavefrontPlanner | None = None) -> list[float]:
    """Wavefront length of the given orders (what a perfect lattice planner would fly)."""
    wf = planner or lattice_planner(scenario)
    dims = scenario.dims
    pts = scenario.poi_array()[:, :dims]
    spawns = scenario.spawn_array()[:, :dims]
    out: list[float] = []
    for d, seq in enumerate(orders):
        cur = spawns[d]
        total = 0
        for i in seq:
            total += wf.distance_steps(cur, pts[i])
            cur = pts[i]
        out.append(float(total))
    return out
