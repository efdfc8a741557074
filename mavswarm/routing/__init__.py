"""Priority-respecting open paths on a distance matrix: the routing library of mavswarm.

Both the task assignment (:mod:`mavswarm.assign`) and the planning benchmark's PoI order
(:mod:`mavswarm.planning.order`) solve the same problem: from a start, visit every node once
along an open path (no return), all high-priority nodes before any low-priority one, with the
fewest steps. This package solves it on a distance matrix and knows nothing of instances,
scenarios or grids, so both callers share one implementation.

Conventions (every module): ``dm`` is an ``(N + 1, N + 1)`` matrix of leg costs, row = from;
node 0 is the start, nodes ``1..N`` the PoI. ``high`` is an ``(N,)`` bool mask over the PoI
(``high[i]`` belongs to node ``i + 1``). A *path* is an int array of node ids starting with
node 0; in a priority-respecting path the high nodes fill positions ``1..split``
(``split = high.sum()``) and the low ones the rest. Functions that return an *order* return
PoI indices ``0..N-1`` (node minus one).

Modules:

* :mod:`.exact`: the exact optimum, a two-stage Held-Karp dynamic programme (Held and Karp
  1962; Bellman 1962), dense and pruned.
* :mod:`.construct`: nearest neighbour and cheapest insertion (Rosenkrantz, Stearns and Lewis
  1977).
* :mod:`.local`: 2-opt (Croes 1958) and or-opt (Or 1976) restricted to one priority class, and
  the iterated local search around them (double-bridge kicks, Martin, Otto and Felten 1991).
* :mod:`.paths`: path costs, insertion and removal deltas, the MST lower bound (Prim 1957).
"""

from __future__ import annotations

from mavswarm.routing.construct import cheapest_insertion, nearest_neighbour
from mavswarm.routing.exact import MAX_EXACT_CLASS, held_karp, priority_held_karp
from mavswarm.routing.local import (
    double_bridge_kick,
    improve,
    local_search,
    or_opt_move,
    two_opt_first_improvement,
    two_opt_move,
)
from mavswarm.routing.paths import (
    insertion_costs,
    mst_weight,
    path_cost,
    priority_insertion,
    removal_savings,
)

__all__ = [
    "MAX_EXACT_CLASS",
    "cheapest_insertion",
    "double_bridge_kick",
    "held_karp",
    "improve",
    "insertion_costs",
    "local_search",
    "mst_weight",
    "nearest_neighbour",
    "or_opt_move",
    "path_cost",
    "priority_held_karp",
    "priority_insertion",
    "removal_savings",
    "two_opt_first_improvement",
    "two_opt_move",
]
