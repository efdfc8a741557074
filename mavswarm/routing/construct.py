"""Constructions of priority-respecting open paths: nearest neighbour, cheapest insertion.

* :func:`nearest_neighbour`: from the start, always the nearest node the priority rule
  allows (a high one while any is left), ties to the lowest index.
* :func:`cheapest_insertion` (Rosenkrantz, Stearns and Lewis 1977, for open paths): insert the
  node whose cheapest insertion adds the fewest steps, behind a fixed prefix; called once per
  priority class (high nodes behind the start, then low nodes behind the high block) it gives
  a priority-respecting path.

Conventions as in :mod:`mavswarm.routing`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from mavswarm.routing.paths import insertion_costs

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def nearest_neighbour(dm: FloatArray, high: BoolArray) -> IntArray:
    """The nearest-neighbour order (PoI indices) from node 0 under the priority rule."""
    n = len(high)
    visited = np.zeros(n, dtype=bool)
    cur = 0
    order: list[int] = []
    for _ in range(n):
        allowed = ~visited
        if (high & ~visited).any():
            allowed &= high
        cand = np.where(allowed, dm[cur, 1:], np.inf)
        j = int(np.argmin(cand))
        order.append(j)
        visited[j] = True
        cur = j + 1
    return np.array(order, dtype=np.int64)


def cheapest_insertion(nodes: list[int], prefix: list[int], dm: FloatArray) -> list[int]:
    """Cheapest insertion of ``nodes`` after the fixed ``prefix`` (node ids, open path); ties
    to the first node of ``nodes`` and then the earliest position."""
    path = list(prefix)
    fixed = len(prefix)
    rest = list(nodes)
    while rest:
        r = np.array(rest, dtype=np.int64)
        cost = insertion_costs(np.array(path, dtype=np.int64), r, dm, after=fixed - 1)
        ci, pi = np.unravel_index(int(np.argmin(cost)), cost.shape)
        path.insert(fixed - 1 + int(pi) + 1, int(r[ci]))
        rest.pop(int(ci))
    return path
