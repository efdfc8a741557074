"""Classical single-drone baselines for the priority-respecting order problem.

* :func:`exact_order`: the exact optimum by a two-stage Held-Karp dynamic programme (Held and
  Karp 1962; Bellman 1962). Stage 1 runs the subset DP over the high-priority PoI from the
  start; stage 2 runs it over the low PoI, seeded with the cheapest way to reach each low PoI
  first from any end of a complete high stage. Both DPs are vectorised with numpy over all
  subsets of one size at a time; memory is ``2**k * k`` float32 for the larger class ``k``
  (80 MB for k = 20), so classes up to :data:`MAX_EXACT_CLASS` PoI are accepted.
* :func:`nearest_order`: nearest neighbour among the PoI the priority rule allows (ties to the
  lowest index).
* :func:`local_search_order`: cheapest insertion per priority class, then 2-opt and or-opt
  (segments of 1-3 PoI, also reversed) restricted to moves inside one class, plus a few seeded
  double-bridge kicks inside a class (iterated local search) keeping the best order.
* :func:`ortools_order`: OR-Tools' routing solver when the optional ``ortools`` package is
  importable (it is not a dependency).

All take a single-drone :class:`~mavswarm.assign.problem.Instance` (start 0) and return an
order of PoI indices; every order they return is priority-respecting.
"""

from __future__ import annotations

import itertools
from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt

from mavswarm.assign.problem import Instance, order_cost

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]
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


def _held_karp(init: FloatArray, d: FloatArray) -> tuple[FloatArray, npt.NDArray[np.generic]]:
    """Open-path subset DP. ``init[k]``: cost of reaching node k first; ``d``: (n, n) costs.
    Returns (cost of visiting all nodes ending at k, the DP table ``dp[k, subset]``)."""
    n = len(init)
    dtype, unset = _dp_dtype(init, d)
    dp: npt.NDArray[Any] = np.full((n, 1 << n), unset, dtype=dtype)
    dp[np.arange(n), 1 << np.arange(n)] = init
    tables = _subset_tables(n)
    dd: npt.NDArray[Any] = d.astype(dtype)
    for s in range(2, n + 1):
        for k in range(n):
            sub = tables[s][k]
            prev = sub ^ (1 << k)
            dp[k, sub] = (dp[:, prev] + dd[:, k:k + 1]).min(axis=0)
    return dp[:, (1 << n) - 1].astype(np.float64), dp


def _backtrack(dp: npt.NDArray[np.generic], d: FloatArray, end: int) -> list[int]:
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


def _pruned_held_karp(init: FloatArray, d: FloatArray, ub: float, cap: int = 3_000_000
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


def exact_order(inst: Instance, upper_bound: float | None = None) -> IntArray:
    """The minimum-steps priority-respecting order (two-stage Held-Karp).

    The low stage, the expensive one, first runs a pruned sparse DP bounded by
    ``upper_bound`` (default: the steps of a quick local search, which is feasible, so the
    optimum is never pruned); it falls back to the dense DP if the sparse one grows too big.
    """
    hi = np.nonzero(inst.high)[0]
    lo = np.nonzero(~inst.high)[0]
    if max(len(hi), len(lo)) > MAX_EXACT_CLASS:
        raise ValueError(f"exact DP supports at most {MAX_EXACT_CLASS} PoI per priority class, "
                         f"got {len(hi)} high and {len(lo)} low")
    dm = inst.dist_matrix()  # index 0 = start
    if len(hi) == 0 or len(lo) == 0:
        cls = hi if len(hi) else lo
        end, dp = _held_karp(dm[0, cls + 1], dm[np.ix_(cls + 1, cls + 1)])
        return cls[_backtrack(dp, dm[np.ix_(cls + 1, cls + 1)], int(np.argmin(end)))]
    dh = dm[np.ix_(hi + 1, hi + 1)]
    dl = dm[np.ix_(lo + 1, lo + 1)]
    end_h, dp_h = _held_karp(dm[0, hi + 1], dh)
    bridge = end_h[:, None] + dm[np.ix_(hi + 1, lo + 1)]  # (H, L)
    init_l = bridge.min(axis=0)
    if upper_bound is None and len(lo) > 12:
        upper_bound = order_cost(inst, local_search_order(inst, kicks=0)).steps
    pruned = (_pruned_held_karp(init_l, dl, upper_bound) if upper_bound is not None
              else None)
    if pruned is not None:
        low_path = pruned
    else:
        end_l, dp_l = _held_karp(init_l, dl)
        low_path = _backtrack(dp_l, dl, int(np.argmin(end_l)))
    h_end = int(np.argmin(bridge[:, low_path[0]]))
    high_path = _backtrack(dp_h, dh, h_end)
    return np.concatenate([hi[high_path], lo[low_path]]).astype(np.int64)


def brute_force_order(inst: Instance) -> IntArray:
    """Exhaustive search over priority-respecting orders (tests only: tiny instances)."""
    hi = np.nonzero(inst.high)[0].tolist()
    lo = np.nonzero(~inst.high)[0].tolist()
    best: tuple[float, list[int]] = (np.inf, [])
    for ph in itertools.permutations(hi):
        for pl in itertools.permutations(lo):
            o = [*ph, *pl]
            c = order_cost(inst, o).steps
            if c < best[0] - 1e-9:
                best = (c, o)
    return np.array(best[1], dtype=np.int64)


def nearest_order(inst: Instance) -> IntArray:
    """Nearest neighbour under the priority rule (ties: lowest PoI index)."""
    dm = inst.dist_matrix()
    n = inst.n_pois
    visited = np.zeros(n, dtype=bool)
    cur = 0
    order: list[int] = []
    for _ in range(n):
        allowed = ~visited
        if (inst.high & ~visited).any():
            allowed &= inst.high
        cand = np.where(allowed, dm[cur, 1:], np.inf)
        j = int(np.argmin(cand))
        order.append(j)
        visited[j] = True
        cur = j + 1
    return np.array(order, dtype=np.int64)


# ---------------------------------------------------------------------------------------------
# local search on paths: a path is an int array of node ids into the (N+1, N+1) matrix,
# node 0 (the start) first; ``split`` = number of high PoI (positions 1..split are high).


def _path_cost(p: IntArray, dm: FloatArray) -> float:
    return float(dm[p[:-1], p[1:]].sum())


def _insertion(nodes: list[int], prefix: list[int], dm: FloatArray) -> list[int]:
    """Cheapest insertion of ``nodes`` after the fixed ``prefix`` (open path)."""
    path = list(prefix)
    fixed = len(prefix)
    rest = list(nodes)
    while rest:
        r = np.array(rest)
        p = np.array(path)
        # insert after position i (i >= fixed - 1)
        pos = np.arange(fixed - 1, len(path))
        a = p[pos]
        nxt = np.array([p[i + 1] if i + 1 < len(p) else -1 for i in pos])
        cost = dm[a[None, :], r[:, None]]
        has_next = nxt >= 0
        nx = np.where(has_next, nxt, 0)
        cost = cost + np.where(has_next[None, :], dm[r[:, None], nx[None, :]]
                               - dm[a, nx][None, :], 0.0)
        ci, pi = np.unravel_index(int(np.argmin(cost)), cost.shape)
        path.insert(int(pos[pi]) + 1, int(r[ci]))
        rest.pop(int(ci))
    return path


def _two_opt(p: IntArray, dm: FloatArray, lo: int, hi: int) -> tuple[IntArray, bool]:
    """Best 2-opt move reversing positions i..j with lo <= i < j <= hi."""
    m = len(p) - 1
    i, j = np.triu_indices(hi - lo + 1, k=1)
    i, j = i + lo, j + lo
    delta = dm[p[i - 1], p[j]] - dm[p[i - 1], p[i]]
    inner = j < m
    jn = np.where(inner, j + 1, j)
    delta = delta + np.where(inner, dm[p[i], p[jn]] - dm[p[j], p[jn]], 0.0)
    if len(delta) == 0:
        return p, False
    b = int(np.argmin(delta))
    if delta[b] < -1e-9:
        q = p.copy()
        q[i[b]:j[b] + 1] = p[i[b]:j[b] + 1][::-1]
        return q, True
    return p, False


def _or_opt(p: IntArray, dm: FloatArray, lo: int, hi: int) -> tuple[IntArray, bool]:
    """First improving move of a segment (1-3 PoI, possibly reversed) inside [lo, hi].

    "First" in the order segment length, then segment start ``i``, then forward before
    reversed; for that segment the cheapest insertion point (lowest position on ties). Each
    segment length is scored for every (start, insertion point) pair at once with numpy, so
    a scan costs O(n^2) array work rather than O(n^2) Python steps (1,000-PoI routes)."""
    m = len(p) - 1
    base = _path_cost(p, dm)
    for seg_len in (1, 2, 3):
        i = np.arange(lo, hi - seg_len + 2)
        q = np.arange(lo - 1, hi - seg_len + 1)
        if len(i) == 0 or len(q) == 0:
            continue
        first, last = p[i], p[i + seg_len - 1]
        inner = np.zeros(len(i))
        for t in range(seg_len - 1):
            inner += dm[p[i + t], p[i + t + 1]]
        prev = p[i - 1]
        has_after = i + seg_len <= m
        after = p[np.where(has_after, i + seg_len, 0)]
        rest_cost = base - inner - dm[prev, first] - np.where(
            has_after, dm[last, after] - dm[prev, after], 0.0)
        # the path without the segment: rest[k] = p[k] for k < i, else p[k + seg_len]
        ii, qq = i[:, None], q[None, :]
        a = p[np.where(qq < ii, qq, qq + seg_len)]
        has_next = qq + 1 < m + 1 - seg_len
        nq = np.where(has_next, qq + 1, 0)
        b = p[np.where(nq < ii, nq, np.minimum(nq + seg_len, m))]
        bridge = np.where(has_next, -dm[a, b], 0.0)
        keep = qq != ii - 1
        best_k = np.zeros((2, len(i)), dtype=np.int64)
        better = np.zeros((2, len(i)), dtype=bool)
        for o, (s0, s1) in enumerate(((first, last), (last, first))):
            add = dm[a, s0[:, None]] + inner[:, None] + bridge + np.where(
                has_next, dm[s1[:, None], b], 0.0)
            add = np.where(keep, add, np.inf)
            k = np.argmin(add, axis=1)
            best_k[o] = k
            better[o] = rest_cost + add[np.arange(len(i)), k] < base - 1e-9
        hits = np.nonzero(better.any(axis=0))[0]
        if len(hits):
            r = int(hits[0])
            o = 0 if better[0, r] else 1
            start = int(i[r])
            seg = p[start:start + seg_len]
            s = seg if o == 0 else seg[::-1]
            rest = np.concatenate([p[:start], p[start + seg_len:]])
            qk = int(q[best_k[o, r]])
            return np.concatenate([rest[:qk + 1], s, rest[qk + 1:]]), True
    return p, False


def _improve(p: IntArray, dm: FloatArray, split: int) -> IntArray:
    m = len(p) - 1
    blocks = [(1, split), (split + 1, m)]
    improved = True
    while improved:
        improved = False
        for lo, hi in blocks:
            if hi - lo < 1:
                continue
            while True:
                p, ok = _two_opt(p, dm, lo, hi)
                if not ok:
                    break
                improved = True
            p, ok = _or_opt(p, dm, lo, hi)
            improved |= ok
    return p


def _kick(p: IntArray, split: int, rng: np.random.Generator) -> IntArray:
    """Double-bridge inside one class block (falls back to a random segment reversal)."""
    m = len(p) - 1
    blocks = [(1, split), (split + 1, m)]
    sizes = np.array([max(0, hi - lo + 1) for lo, hi in blocks], dtype=float)
    if sizes.sum() < 2:
        return p
    lo, hi = blocks[int(rng.choice(2, p=sizes / sizes.sum()))]
    q = p.copy()
    blk = q[lo:hi + 1]
    if len(blk) >= 8:
        a, b, c = np.sort(rng.choice(np.arange(1, len(blk)), 3, replace=False))
        q[lo:hi + 1] = np.concatenate([blk[:a], blk[b:c], blk[a:b], blk[c:]])
    elif len(blk) >= 2:
        a, b = np.sort(rng.choice(len(blk), 2, replace=False))
        blk[a:b + 1] = blk[a:b + 1][::-1].copy()
        q[lo:hi + 1] = blk
    return q


def local_search_order(inst: Instance, kicks: int = 20, seed: int = 0) -> IntArray:
    """Insertion + 2-opt/or-opt inside priority classes, then ``kicks`` ILS kicks."""
    dm = inst.dist_matrix()
    hi = (np.nonzero(inst.high)[0] + 1).tolist()
    lo = (np.nonzero(~inst.high)[0] + 1).tolist()
    split = len(hi)
    starts = [np.array(_insertion(lo, _insertion(hi, [0], dm), dm), dtype=np.int64),
              np.concatenate([[0], nearest_order(inst) + 1]).astype(np.int64)]
    best = min((_improve(s, dm, split) for s in starts), key=lambda q: _path_cost(q, dm))
    best_cost = _path_cost(best, dm)
    rng = np.random.default_rng(seed)
    cur = best
    for _ in range(kicks):
        cand = _improve(_kick(cur, split, rng), dm, split)
        c = _path_cost(cand, dm)
        if c <= best_cost - 1e-9:
            best, best_cost = cand, c
        if c <= _path_cost(cur, dm):
            cur = cand
    return (best[1:] - 1).astype(np.int64)


def ortools_available() -> bool:
    try:
        import ortools.constraint_solver.pywrapcp  # noqa: F401
    except ImportError:
        return False
    return True


def ortools_order(inst: Instance, time_limit_s: float = 1.0) -> IntArray:  # pragma: no cover
    """OR-Tools routing with a dummy free return to the depot and priority as a
    precedence-by-dimension (high PoI must be visited while the class counter is 0)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    dm = inst.dist_matrix()
    n = inst.n_pois + 1
    scale = 1000.0
    cost = np.zeros((n, n), dtype=np.int64)
    cost[:, 1:] = np.round(dm[:, 1:] * scale).astype(np.int64)  # return to 0 is free
    manager = pywrapcp.RoutingIndexManager(n, 1, 0)
    routing = pywrapcp.RoutingModel(manager)

    def arc(i: int, j: int) -> int:
        return int(cost[manager.IndexToNode(i), manager.IndexToNode(j)])

    routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitCallback(arc))
    low = np.concatenate([[0], (~inst.high).astype(np.int64)])

    def lows(i: int) -> int:
        return int(low[manager.IndexToNode(i)])

    routing.AddDimension(routing.RegisterUnaryTransitCallback(lows), 0, n, True, "lows")
    dim = routing.GetDimensionOrDie("lows")
    for k in np.nonzero(inst.high)[0]:
        dim.CumulVar(manager.NodeToIndex(int(k) + 1)).SetMax(0)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH)
    params.time_limit.FromMilliseconds(int(time_limit_s * 1000))
    sol = routing.SolveWithParameters(params)
    if sol is None:
        return local_search_order(inst)
    order: list[int] = []
    idx = sol.Value(routing.NextVar(routing.Start(0)))
    while not routing.IsEnd(idx):
        order.append(manager.IndexToNode(idx) - 1)
        idx = sol.Value(routing.NextVar(idx))
    return np.array(order, dtype=np.int64)
