"""OR-Tools' vehicle-routing solver as the "best known" reference of task assignment.

Google OR-Tools' constraint-programming routing library (``ortools.constraint_solver``;
Perron and Furnon, *OR-Tools*, Google; the routing options guide at
developers.google.com/optimization/routing) solves the two problems of :mod:`mavswarm.assign`:

* one drone, :func:`ortools_order`: a priority-respecting open path from the start through
  every PoI (the drone does not return);
* several drones, :func:`ortools_split` (scored by
  :func:`mavswarm.assign.multi.ortools_makespan`): every PoI on exactly one drone's open path, each
  drone's path priority-respecting, minimising the makespan (the longest path, in steps).

How the project's objective is put into the routing model:

* **Open paths.** Every drone ends at one shared dummy node that every node reaches at cost 0,
  so a route's cost is its path from the start to its last PoI.
* **Priority as precedence.** A route breaks the priority rule exactly when it holds an arc
  from a low-priority PoI to a high-priority one, so every such arc is priced above any whole
  solution that respects the rule. A hard constraint (a counting dimension whose cumulative
  value is fixed to 0 at high PoI, the routing guide's precedence trick) was tried first: it
  is exact too, but the local search cannot cross the infeasible moves between good routes
  and stalls (a 7-PoI, 2-drone case stayed 19 % above the optimum for any time limit); the
  priced arcs leave those moves open and the answer is still priority-respecting.
* **Makespan.** A ``steps`` dimension accumulates the arc costs; its global span cost
  (coefficient :data:`SPAN_WEIGHT`) times the largest route end, plus the total arc cost as a
  tie-breaker, is the objective: with start cumuls fixed at 0 the span is the makespan.

Costs are integers to the solver: steps are scaled by :data:`SCALE` (1e-3 step resolution)
and rounded; every returned solution is scored again with the exact floating-point objective
(:func:`mavswarm.assign.problem.order_cost`). The search is the library's PATH_CHEAPEST_ARC first
solution, improved by guided local search until ``time_limit_s``; it is not deterministic
under a time limit (more CPU, better answers), which is why the benchmarks report its time
and quality side by side.

``ortools`` is an optional dependency (the ``ortools`` and ``dev`` extras): importing this
module does not import it; the solvers raise :class:`OrToolsUnavailable` without it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from mavswarm.assign.problem import Instance, pairwise_steps

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

SCALE = 1000.0  #: integer cost units per step
SPAN_WEIGHT = 100  #: weight of the makespan against the total steps (tie-breaker)

__all__ = [
    "SCALE",
    "SPAN_WEIGHT",
    "OrToolsUnavailable",
    "ortools_available",
    "ortools_order",
    "ortools_split",
]


class OrToolsUnavailable(RuntimeError):
    """The ``ortools`` package is not installed (``pip install 'mavswarm[ortools]'``)."""


def ortools_available() -> bool:
    """Whether OR-Tools' routing library can be imported."""
    try:
        import ortools.constraint_solver.pywrapcp  # noqa: F401
    except ImportError:
        return False
    return True


def _routing() -> tuple[Any, Any]:
    try:
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2
    except ImportError as exc:
        raise OrToolsUnavailable(
            "OR-Tools is not installed: pip install 'mavswarm[ortools]'"
        ) from exc
    return pywrapcp, routing_enums_pb2


def _solve_routes(
    dm: FloatArray, n_agents: int, high: npt.NDArray[np.bool_], time_limit_s: float
) -> list[list[int]] | None:
    """Routes (PoI indices per drone) on ``dm``: nodes ``0..M-1`` are the drones' starts,
    ``M..M+N-1`` the PoI; the dummy end node is added here. None when no solution was found
    in time (the model is always feasible, so only an extreme time limit gives None)."""
    pywrapcp, enums = _routing()
    m = n_agents
    n_nodes = dm.shape[0] + 1  # + the dummy end
    end = n_nodes - 1
    cost = np.zeros((n_nodes, n_nodes), dtype=np.int64)
    cost[:-1, :-1] = np.round(dm * SCALE).astype(np.int64)
    cost[:, end] = 0  # the open end: free from anywhere
    cost[end, :] = 0
    manager = pywrapcp.RoutingIndexManager(n_nodes, m, list(range(m)), [end] * m)
    model = pywrapcp.RoutingModel(manager)

    # the matrices live in the solver (RegisterTransitMatrix): no Python call per arc
    step_cb = model.RegisterTransitMatrix(cost.tolist())
    if m > 1:
        horizon = int(cost.sum()) + 1
        model.AddDimension(step_cb, 0, horizon, True, "steps")
        model.GetDimensionOrDie("steps").SetGlobalSpanCostCoefficient(SPAN_WEIGHT)
    # priority: an arc from a low PoI to a high one costs more than any whole solution that
    # respects the priority rule, so the search leaves every such arc (see the docstring)
    is_high = np.zeros(n_nodes, dtype=bool)
    is_high[m : m + len(high)] = high
    is_low = np.zeros(n_nodes, dtype=bool)
    is_low[m : m + len(high)] = ~high
    penalty = (SPAN_WEIGHT + 1) * (int(cost.sum()) + 1)
    priced = cost + np.where(is_low[:, None] & is_high[None, :], penalty, 0)
    model.SetArcCostEvaluatorOfAllVehicles(model.RegisterTransitMatrix(priced.tolist()))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = enums.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = enums.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMilliseconds(max(1, round(time_limit_s * 1000)))
    sol = model.SolveWithParameters(params)
    if sol is None:
        return None
    routes: list[list[int]] = []
    for d in range(m):
        route: list[int] = []
        idx = sol.Value(model.NextVar(model.Start(d)))
        while not model.IsEnd(idx):
            route.append(manager.IndexToNode(idx) - m)
            idx = sol.Value(model.NextVar(idx))
        # stopped by the time limit with a priced arc left: high PoI first, order kept
        routes.append(sorted(route, key=lambda k: not high[k]))
    return routes


def ortools_order(inst: Instance, time_limit_s: float = 1.0) -> IntArray:
    """One drone (start 0): OR-Tools' priority-respecting order of every PoI.

    Raises :class:`OrToolsUnavailable` without OR-Tools and :class:`RuntimeError` when the
    solver returned no solution within ``time_limit_s``."""
    if inst.n_pois == 0:
        return np.zeros(0, dtype=np.int64)
    routes = _solve_routes(inst.dist_matrix(0), 1, inst.high, time_limit_s)
    if routes is None:
        raise RuntimeError(f"OR-Tools found no route within {time_limit_s} s")
    return np.array(routes[0], dtype=np.int64)


def ortools_split(inst: Instance, time_limit_s: float = 2.0) -> tuple[tuple[int, ...], ...]:
    """Several drones: OR-Tools' minimum-makespan split and orders, one tuple of PoI indices
    per drone, each priority-respecting (:func:`mavswarm.assign.multi.ortools_makespan` scores
    it)."""
    m = inst.n_agents
    if inst.n_pois == 0:
        return tuple(() for _ in range(m))
    dm = pairwise_steps(np.vstack([inst.starts_xy, inst.pois_xy]), inst.grid, inst.step)
    routes = _solve_routes(dm, m, inst.high, time_limit_s)
    if routes is None:
        raise RuntimeError(f"OR-Tools found no assignment within {time_limit_s} s")
    return tuple(tuple(r) for r in routes)
