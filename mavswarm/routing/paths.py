"""Costs on open paths: the path cost, insertion and removal deltas, and the MST bound.

Conventions as in :mod:`mavswarm.routing`: a path is an int array of node ids into the
``(N + 1, N + 1)`` matrix ``dm``, its start first; insertion "after position ``q``" puts a
node between ``path[q]`` and ``path[q + 1]`` (or at the end when ``q`` is the last position).
The minimum spanning tree (Prim 1957) of the start and the PoI weighs no more than any open
path through them, so it bounds the path from below where Held-Karp is too large.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def path_cost(path: IntArray, dm: FloatArray) -> float:
    """Sum of the legs of ``path`` (an open path: no return to the start)."""
    return float(dm[path[:-1], path[1:]].sum())


def insertion_costs(path: IntArray, nodes: IntArray, dm: FloatArray, after: int = 0) -> FloatArray:
    """(len(nodes), len(path) - after): the steps added by inserting ``nodes[r]`` after
    position ``after + c`` of ``path``."""
    q = np.arange(after, len(path))
    a = path[q]
    has_next = q + 1 < len(path)
    b = path[np.where(has_next, q + 1, 0)]
    return np.asarray(
        dm[a[None, :], nodes[:, None]]
        + np.where(has_next[None, :], dm[nodes[:, None], b[None, :]] - dm[a, b][None, :], 0.0),
        dtype=np.float64,
    )


def priority_insertion(
    path: IntArray, nodes: IntArray, dm: FloatArray, nodes_high: BoolArray, split: int
) -> tuple[FloatArray, IntArray]:
    """The cheapest priority-respecting insertion of each of ``nodes`` into ``path``, whose
    positions ``1..split`` hold its high nodes: a high node goes after a position ``<= split``,
    a low one after a position ``>= split``. Returns (added steps, position to insert after),
    both (len(nodes),); ties go to the lowest position."""
    add = insertion_costs(path, nodes, dm)
    q = np.arange(len(path))
    allowed = np.where(nodes_high[:, None], q[None, :] <= split, q[None, :] >= split)
    add = np.where(allowed, add, np.inf)
    pos = np.argmin(add, axis=1)
    return add[np.arange(len(nodes)), pos], pos


def removal_savings(path: IntArray, dm: FloatArray) -> FloatArray:
    """(len(path) - 1,): the steps saved by removing ``path[i]``, for i = 1..len(path) - 1."""
    i = np.arange(1, len(path))
    has_next = i + 1 < len(path)
    b = path[np.where(has_next, i + 1, 0)]
    return np.asarray(
        dm[path[i - 1], path[i]] + np.where(has_next, dm[path[i], b] - dm[path[i - 1], b], 0.0),
        dtype=float,
    )


def mst_weight(dmat: npt.ArrayLike) -> float:
    """Minimum spanning tree weight (Prim) of a distance matrix, made symmetric by the
    shorter direction of each pair."""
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
