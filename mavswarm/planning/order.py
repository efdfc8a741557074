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

The routing itself (nearest neighbour, Held-Karp, 2-opt, the MST bound) is that of
:mod:`mavswarm.routing`, shared with the task assignment; this module only builds the distance
matrices a scenario gives (Euclidean for the split, wavefront steps on the lattice for the
rest) and maps the routes back to PoI indices.
"""

from __future__ import annotations

import itertools

import numpy as np
import numpy.typing as npt

from mavswarm import routing
from mavswarm.planning.wavefront import WavefrontPlanner, grid_from_boxes
from mavswarm.scenario import Scenario

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def euclidean_matrix(points: FloatArray) -> FloatArray:
    """(M, M) Euclidean distances (row = from), one ``np.linalg.norm`` per pair (not
    vectorised: the rounding, and so the tie-breaking of the split, stays what it was)."""
    m = len(points)
    return np.array(
        [[float(np.linalg.norm(points[b] - points[a])) for b in range(m)] for a in range(m)],
        dtype=np.float64,
    ).reshape(m, m)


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
        dm = euclidean_matrix(np.vstack([spawns[d][None, :], pts[g]]))
        nn = routing.nearest_neighbour(dm, np.array([bool(prio[i]) for i in g], dtype=bool))
        orders.append([g[int(k)] for k in nn])
    return orders


def lattice_planner(scenario: Scenario, *, corner_cutting: bool = True) -> WavefrontPlanner:
    """Wavefront planner on the scenario's 1-unit lattice (the lower bound's metric)."""
    return WavefrontPlanner(
        grid_from_boxes(
            scenario.area_min_m,
            scenario.area_max_m,
            scenario.box_array(),
            resolution_m=1.0,
            dims=scenario.dims,
        ),
        corner_cutting=corner_cutting,
    )


def distance_matrix(planner: WavefrontPlanner, points_m: FloatArray) -> IntArray:
    """(M, M) wavefront steps between points (row = from); -1 where unreachable."""
    m = len(points_m)
    out = np.zeros((m, m), dtype=np.int64)
    cells = planner.grid.cell_of(points_m)
    for j in range(m):
        dist, _ = planner.field(points_m[j])
        out[:, j] = dist[tuple(cells.T)]
    return out


def optimal_orders(
    scenario: Scenario,
    groups: list[list[int]],
    planner: WavefrontPlanner | None = None,
    exact_max: int = 14,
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
            _, nodes = routing.held_karp(dm, np.array([prio[i] for i in seq2]))
        else:
            path = list(range(len(seq2) + 1))
            path = routing.two_opt_first_improvement(path, dm, 1, len(high))
            nodes = routing.two_opt_first_improvement(path, dm, len(high) + 1, len(seq2))[1:]
        out.append([seq2[k - 1] for k in nodes])
    return out


def lower_bound_steps(
    scenario: Scenario,
    orders: list[list[int]],
    planner: WavefrontPlanner | None = None,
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
        out.append(routing.held_karp(dm)[0] if len(seq) <= exact_max else routing.mst_weight(dm))
    return out


def order_length_steps(
    scenario: Scenario, orders: list[list[int]], planner: WavefrontPlanner | None = None
) -> list[float]:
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
