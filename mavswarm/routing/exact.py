"""The exact priority-respecting open path: a two-stage Held-Karp dynamic programme.

Held and Karp (1962), Bellman (1962): the cheapest path that starts at node 0, visits every
node of a subset and ends at node ``k`` is the cheapest such path over the subset without
``k`` plus the last leg. With priorities the optimum is the best high-class path followed by
the best low-class path, so :func:`priority_held_karp` runs the subset DP twice: stage 1 over
the high nodes from the start; stage 2 over the low nodes, seeded with the cheapest way to
reach each low node first from any end of a complete high stage. Both DPs are vectorised with
numpy over all subsets of one size at a time; memory is ``2**k * k`` entries for the larger
class ``k`` (80 MB of float32 for k = 20), so classes up to :data:`MAX_EXACT_CLASS` nodes are
accepted. Stage 2 of a large low class first runs a sparse DP pruned by an upper bound
(:func:`pruned_held_karp`) and falls back to the dense one when that grows too big.

:func:`held_karp` is the same DP with the planning benchmark's interface: the length and the
node numbers, ``first`` nodes (optionally) before the others, unreachable legs allowed.

Conventions as in :mod:`mavswarm.routing`.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt

from mavswarm.routing.local import local_search

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
MAX_EXACT_CLASS = 21


@lru_cache(maxsize=4)
def _subset_tables(n: int) -> list[list[npt.NDArray[np.int64]]]:
    """tables[s][k]: the subsets (as ints) of size s that contain k."""
    sets = np.arange(1 << n, dtype=np.int64)
    pop = np.zeros(1 << n, dtype=np.int64)
    for k in range(n):
        pop += (sets >> k) & 1
    tables: list[list[npt.NDArray[np.int64]]] = [[] for _ in range(n + 1)]
    for s in range(n + 1):
        layer = sets[pop == s]
        tables[s] = [layer[(layer >> k) & 1 == 1] for k in range(n)]
    return tables


def _dp_dtype(init: FloatArray, d: FloatArray) -> tuple[type, float]:
    """int16 for small integer costs (grids), float32 otherwise; plus the 'unset' value."""
    vals = np.concatenate([init.ravel(), d.ravel()])
    n = len(init)
    if np.all(vals == np.round(vals)) and vals.max() * (n + 1) < 8000:
        return np.int16, 16000.0
    return np.float32, np.inf


def held_karp_table(
    init: FloatArray, d: FloatArray, dtype: type | None = None
) -> tuple[FloatArray, npt.NDArray[np.generic]]:
    """Open-path subset DP. ``init[k]``: cost of reaching node k first; ``d``: (n, n) costs.
    Returns (cost of visiting all nodes ending at k, the DP table ``dp[k, subset]``).

    ``dtype`` of the table: ``None`` picks int16 for small integer costs and float32 otherwise
    (a quarter / half of the memory); ``np.float64`` keeps every sum exact to the input."""
    n = len(init)
    dtype, unset = _dp_dtype(init, d) if dtype is None else (dtype, np.inf)
    dp: npt.NDArray[Any] = np.full((n, 1 << n), unset, dtype=dtype)
    dp[np.arange(n), 1 << np.arange(n)] = init
    tables = _subset_tables(n)
    dd: npt.NDArray[Any] = d.astype(dtype)
    for s in range(2, n + 1):
        for k in range(n):
            sub = tables[s][k]
            prev = sub ^ (1 << k)
            dp[k, sub] = (dp[:, prev] + dd[:, k : k + 1]).min(axis=0)
    return dp[:, (1 << n) - 1].astype(np.float64), dp


def backtrack(dp: npt.NDArray[np.generic], d: FloatArray, end: int) -> list[int]:
    """The path (node indices into ``d``) of :func:`held_karp_table` that ends at ``end``;
    ties go to the lowest predecessor."""
    n = dp.shape[0]
    s, k = (1 << n) - 1, end
    path = [k]
    dd = d.astype(dp.dtype)
    while s & (s - 1):
        prev = s ^ (1 << k)
        j = int(np.argmin(dp[:, prev] + dd[:, k]))
        path.append(j)
        s, k = prev, j
    return path[::-1]


def pruned_held_karp(
    init: FloatArray, d: FloatArray, ub: float, cap: int = 3_000_000
) -> list[int] | None:
    """Sparse layer-by-layer Held-Karp keeping only states whose cost plus a lower bound on
    the rest (``remaining nodes * shortest leg``) stays within ``ub``. Returns the best path
    (node indices) or ``None`` when a layer exceeds ``cap`` states or nothing fits ``ub``."""
    n = len(init)
    off = d[~np.eye(n, dtype=bool)]
    min_leg = float(off.min()) if len(off) else 0.0
    s_set = (1 << np.arange(n)).astype(np.int64)
    last = np.arange(n)
    cost = init.astype(np.float64)
    keep = cost + (n - 1) * min_leg <= ub + 1e-9
    s_set, last, cost = s_set[keep], last[keep], cost[keep]
    parents: list[tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]] = [(last, last)]
    js = np.arange(n)
    for size in range(2, n + 1):
        if len(s_set) == 0:
            return None
        free = ((s_set[:, None] >> js) & 1) == 0
        new_cost = cost[:, None] + d[last]
        ok = free & (new_cost + (n - size) * min_leg <= ub + 1e-9)
        si, ji = np.nonzero(ok)
        key = (s_set[si] | (1 << ji)) * n + ji
        nc = new_cost[si, ji]
        o = np.lexsort((nc, key))
        ks = key[o]
        first = np.ones(len(ks), dtype=bool)
        first[1:] = ks[1:] != ks[:-1]
        sel = o[first]
        if len(sel) > cap:
            return None
        s_set, last, cost = s_set[si[sel]] | (1 << ji[sel]), ji[sel], nc[sel]
        parents.append((last, si[sel]))
    if len(cost) == 0:
        return None
    idx = int(np.argmin(cost))
    path = []
    for lay in range(n - 1, -1, -1):
        nodes, par = parents[lay]
        path.append(int(nodes[idx]))
        idx = int(par[idx])
    return path[::-1]


def _summed_legs(dm: FloatArray, order: IntArray) -> float:
    """Steps of ``order`` from node 0, summed leg after leg (the rounding of
    :func:`mavswarm.assign.problem.order_cost`, whose bound the pruned DP always used)."""
    p = np.concatenate([[0], order + 1]).astype(np.int64)
    return float(np.cumsum(dm[p[:-1], p[1:]])[-1]) if len(order) else 0.0


def priority_held_karp(
    dm: FloatArray,
    high: BoolArray,
    *,
    upper_bound: float | None = None,
    bound_above: int | None = 12,
    dtype: type | None = None,
) -> tuple[IntArray, float]:
    """The minimum-steps priority-respecting order (PoI indices) and its steps.

    A low class of more than ``bound_above`` nodes (``None``: never) first runs the pruned
    sparse DP bounded by ``upper_bound`` (default: the steps of a quick local search, which is
    feasible, so the optimum is never pruned); it falls back to the dense DP if the sparse one
    grows too big. ``dtype``: that of the dense tables (see :func:`held_karp_table`). Raises
    :class:`ValueError` for a class of more than :data:`MAX_EXACT_CLASS` nodes.
    """
    hi = np.nonzero(high)[0]
    lo = np.nonzero(~high)[0]
    if max(len(hi), len(lo)) > MAX_EXACT_CLASS:
        raise ValueError(
            f"exact DP supports at most {MAX_EXACT_CLASS} PoI per priority class, "
            f"got {len(hi)} high and {len(lo)} low"
        )
    if len(hi) == 0 or len(lo) == 0:
        cls = hi if len(hi) else lo
        d = dm[np.ix_(cls + 1, cls + 1)]
        end, dp = held_karp_table(dm[0, cls + 1], d, dtype)
        k = int(np.argmin(end))
        return cls[backtrack(dp, d, k)].astype(np.int64), float(end[k])
    dh = dm[np.ix_(hi + 1, hi + 1)]
    dl = dm[np.ix_(lo + 1, lo + 1)]
    end_h, dp_h = held_karp_table(dm[0, hi + 1], dh, dtype)
    bridge = end_h[:, None] + dm[np.ix_(hi + 1, lo + 1)]  # (H, L)
    init_l = bridge.min(axis=0)
    if upper_bound is None and bound_above is not None and len(lo) > bound_above:
        upper_bound = _summed_legs(dm, local_search(dm, high, kicks=0))
    pruned = pruned_held_karp(init_l, dl, upper_bound) if upper_bound is not None else None
    steps: float | None = None
    if pruned is not None:
        low_path = pruned
    else:
        end_l, dp_l = held_karp_table(init_l, dl, dtype)
        k = int(np.argmin(end_l))
        low_path = backtrack(dp_l, dl, k)
        steps = float(end_l[k])
    h_end = int(np.argmin(bridge[:, low_path[0]]))
    high_path = backtrack(dp_h, dh, h_end)
    order = np.concatenate([hi[high_path], lo[low_path]]).astype(np.int64)
    return order, _summed_legs(dm, order) if steps is None else steps


def held_karp(dmat: npt.ArrayLike, first: npt.ArrayLike | None = None) -> tuple[float, list[int]]:
    """Shortest open path from node 0 through all other nodes (exact, float64 throughout).

    ``first`` (bool per node 1..n) marks nodes that must all come before the others (the
    high-priority PoI). Returns (length, visiting order as node numbers 1..n); length is
    ``inf`` (and the order 1..n) when some leg is unreachable (distance < 0).
    """
    d = np.asarray(dmat, dtype=float)
    n = len(d) - 1
    if n <= 0:
        return 0.0, []
    if (d < 0).any():
        return float("inf"), list(range(1, n + 1))
    must = np.zeros(n, dtype=bool) if first is None else np.asarray(first, dtype=bool)
    order, length = priority_held_karp(d, must, bound_above=None, dtype=np.float64)
    return length, (order + 1).tolist()
