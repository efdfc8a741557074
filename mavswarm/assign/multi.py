"""Several drones: the paper's plug-and-play replication and a minimum-makespan assignment.

(a) :func:`plug_and_play` (the paper's "plug and play transfer"): every drone runs the same
single-drone solver from its own start over all PoI, then the drones fly their orders at the
same speed; whenever a drone reaches a PoI (after every arrival at that instant is
counted) it picks the next PoI of its own order that no drone
has mapped yet (a drone does not turn around mid-leg when another drone maps its target first;
that leg is flown anyway). Simulated event by event (ties: lower drone index first).

(b) :func:`min_makespan`: PoI are split among the drones and ordered to minimise the makespan
(the time the last PoI is mapped, all drones flying one step per time step). A greedy
construction (the drone that is free earliest takes its nearest PoI that the priority rule
allows, high PoI first) is improved by relocate and swap moves between the drone with the
largest route and the others; candidate moves are scored by cheapest-insertion estimates and
accepted routes re-optimised by class-respecting 2-opt/or-opt. Each drone's final order comes
from the given single-drone solver (a policy, or the ``local-search`` baseline for the min-max
baseline), keeping it only when it is not worse than the route found by the search.

Each drone's order is priority-respecting (its high PoI before its low ones); ``high_done`` is
the time the last high PoI is mapped by any drone.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mavswarm.assign.baselines import _improve, _path_cost
from mavswarm.assign.problem import Instance, leg_steps, order_cost
from mavswarm.assign.solvers import Solver

IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Assignment:
    orders: tuple[tuple[int, ...], ...]  # per drone, PoI indices in visiting order
    steps: float  # total steps flown by all drones
    high_done: float
    makespan: float
    priority_respecting: bool

    def to_dict(self) -> dict[str, object]:
        return {"orders": [list(o) for o in self.orders], "steps": self.steps,
                "high_done": self.high_done, "makespan": self.makespan,
                "priority_respecting": self.priority_respecting}


def evaluate(inst: Instance, orders: list[list[int]] | tuple[tuple[int, ...], ...]
             ) -> Assignment:
    """Assignment metrics of per-drone orders (each drone flies its own order)."""
    seen = [i for o in orders for i in o]
    if sorted(seen) != list(range(inst.n_pois)):
        raise ValueError("orders must cover every PoI exactly once")
    steps = 0.0
    makespan = 0.0
    high_done = 0.0
    ok = True
    for d, o in enumerate(orders):
        c = order_cost(inst, list(o), start=d)
        steps += c.steps
        makespan = max(makespan, c.steps)
        high_done = max(high_done, c.high_done)
        ok &= c.priority_respecting
    return Assignment(tuple(tuple(int(i) for i in o) for o in orders), steps, high_done,
                      makespan, ok)


def single(inst: Instance, solver: Solver) -> Assignment:
    return evaluate(inst, [solver.solve(inst.with_starts(inst.starts_xy[:1])).tolist()])


def plug_and_play(inst: Instance, solver: Solver) -> Assignment:
    """(a): replicate the single-drone solver on every drone, skipping mapped PoI."""
    m = inst.n_agents
    subs = [inst.with_starts(inst.starts_xy[d:d + 1]) for d in range(m)]
    plans = [o.tolist() for o in solver.solve_many(subs)]
    mapped_at = np.full(inst.n_pois, np.inf)
    pos = [inst.starts_xy[d].copy() for d in range(m)]
    ptr = [0] * m
    flown = [0.0] * m
    mapped_by: list[list[int]] = [[] for _ in range(m)]
    heap: list[tuple[float, int, int]] = []

    def dispatch(d: int, now: float) -> None:
        while ptr[d] < len(plans[d]) and np.isfinite(mapped_at[plans[d][ptr[d]]]):
            ptr[d] += 1
        if ptr[d] < len(plans[d]):
            tgt = plans[d][ptr[d]]
            ptr[d] += 1
            leg = float(leg_steps(pos[d], inst.pois_xy[tgt], inst.grid, inst.step))
            flown[d] += leg
            heapq.heappush(heap, (now + leg, d, tgt))

    for d in range(m):
        dispatch(d, 0.0)
    while heap:
        # all arrivals at the same time map first, then those drones pick their next PoI
        t = heap[0][0]
        arrived: list[int] = []
        while heap and heap[0][0] <= t + 1e-9:
            _, d, tgt = heapq.heappop(heap)
            pos[d] = inst.pois_xy[tgt].copy()
            if not np.isfinite(mapped_at[tgt]):
                mapped_at[tgt] = t
                mapped_by[d].append(tgt)
            arrived.append(d)
        for d in arrived:
            dispatch(d, t)
    ok = all(_respecting(inst, o) for o in mapped_by)
    high_done = float(mapped_at[inst.high].max()) if inst.high.any() else 0.0
    return Assignment(tuple(tuple(o) for o in mapped_by), float(sum(flown)), high_done,
                      float(mapped_at.max()), ok)


def _respecting(inst: Instance, order: list[int]) -> bool:
    hi = inst.high[np.asarray(order, dtype=np.int64)] if order else np.zeros(0, bool)
    return not (~hi).any() or not bool(hi[int(np.argmin(hi)):].any())


# ---------------------------------------------------------------------------------------------
# (b) minimum makespan


def _greedy_split(inst: Instance, dm: np.ndarray) -> list[list[int]]:
    """dm: (M + N, M + N) steps, drones first. The earliest-free drone takes its nearest
    allowed PoI."""
    m, n = inst.n_agents, inst.n_pois
    free_at = np.zeros(m)
    where = np.arange(m)
    left = np.ones(n, dtype=bool)
    routes: list[list[int]] = [[] for _ in range(m)]
    for _ in range(n):
        d = int(np.argmin(free_at))
        allowed = left & inst.high if (left & inst.high).any() else left
        cand = np.where(allowed, dm[where[d], m:], np.inf)
        j = int(np.argmin(cand))
        free_at[d] += cand[j]
        where[d] = m + j
        left[j] = False
        routes[d].append(j)
    return routes


def _route_path(route: list[int], d: int, m: int) -> np.ndarray:
    return np.array([d, *[m + j for j in route]], dtype=np.int64)


def _opt_route(route: list[int], d: int, inst: Instance, dm: np.ndarray) -> tuple[list[int],
                                                                                 float]:
    """Class-respecting 2-opt/or-opt of one drone's route (high PoI first)."""
    m = inst.n_agents
    hi = [j for j in route if inst.high[j]]
    lo = [j for j in route if not inst.high[j]]
    p = _improve(_route_path(hi + lo, d, m), dm, len(hi))
    r = [int(x) - m for x in p[1:]]
    return r, _path_cost(p, dm)


def _insert_cost(route: list[int], d: int, j: int, inst: Instance, dm: np.ndarray
                 ) -> tuple[float, int]:
    """Cheapest insertion of PoI j into route (inside its priority block): (delta, position)."""
    m = inst.n_agents
    p = _route_path(route, d, m)
    nh = int(sum(inst.high[x] for x in route))
    lo, hi = (0, nh) if inst.high[j] else (nh, len(route))
    best, pos = np.inf, lo
    for q in range(lo, hi + 1):  # insert after path position q
        a = p[q]
        add = dm[a, m + j]
        if q + 1 < len(p):
            add += dm[m + j, p[q + 1]] - dm[a, p[q + 1]]
        if add < best:
            best, pos = add, q
    return float(best), pos


def _search(inst: Instance, dm: np.ndarray, routes: list[list[int]], max_rounds: int
            ) -> list[list[int]]:
    m = inst.n_agents
    routes = [_opt_route(r, d, inst, dm)[0] for d, r in enumerate(routes)]
    cost = [_path_cost(_route_path(r, d, m), dm) for d, r in enumerate(routes)]
    for _ in range(max_rounds):
        worst = int(np.argmax(cost))
        cur = max(cost)
        best_move: tuple[float, int, int, list[int], list[int]] | None = None
        for j in routes[worst]:
            without = [x for x in routes[worst] if x != j]
            wc = _path_cost(_route_path(without, worst, m), dm)
            for d in range(m):
                if d == worst:
                    continue
                add, _ = _insert_cost(routes[d], d, j, inst, dm)
                others = max([c for k, c in enumerate(cost) if k not in (worst, d)],
                             default=0.0)
                est = max(others, wc, cost[d] + add)
                if est < cur - 1e-9 and (best_move is None or est < best_move[0]):
                    best_move = (est, j, d, without, routes[d])
        if best_move is None:
            # try swaps between the worst drone and each other drone
            for j in routes[worst]:
                for d in range(m):
                    if d == worst:
                        continue
                    for k in routes[d]:
                        a = [x for x in routes[worst] if x != j]
                        b = [x for x in routes[d] if x != k]
                        ca, _ = _insert_cost(a, worst, k, inst, dm)
                        cb, _ = _insert_cost(b, d, j, inst, dm)
                        est_a = _path_cost(_route_path(a, worst, m), dm) + ca
                        est_b = _path_cost(_route_path(b, d, m), dm) + cb
                        others = max([c for q, c in enumerate(cost) if q not in (worst, d)],
                                     default=0.0)
                        est = max(others, est_a, est_b)
                        if est < cur - 1e-9 and (best_move is None or est < best_move[0]):
                            best_move = (est, j, d, [*a, k], b)
            if best_move is None:
                break
            _, j, d, new_w, new_d = best_move
            routes[worst], cost[worst] = _opt_route(new_w, worst, inst, dm)
            routes[d], cost[d] = _opt_route([*new_d, j], d, inst, dm)
            continue
        _, j, d, without, target = best_move
        routes[worst], cost[worst] = _opt_route(without, worst, inst, dm)
        routes[d], cost[d] = _opt_route([*target, j], d, inst, dm)
    return routes


def min_makespan(inst: Instance, solver: Solver, max_rounds: int = 200) -> Assignment:
    """(b): split the PoI among the drones for a small makespan; order each drone's PoI with
    ``solver`` (kept when not worse than the search's own route)."""
    pts = np.vstack([inst.starts_xy, inst.pois_xy])
    diff = np.abs(pts[:, None] - pts[None])
    dm = diff.max(-1) if inst.grid is not None else np.sqrt((diff**2).sum(-1)) / inst.step
    routes = _search(inst, dm, _greedy_split(inst, dm), max_rounds)
    subs: list[Instance] = []
    owners: list[int] = []
    for d, r in enumerate(routes):
        if r:
            subs.append(inst.subset(r, start=d))
            owners.append(d)
    final = [list(r) for r in routes]
    if subs:
        for d, _sub, order in zip(owners, subs, solver.solve_many(subs), strict=True):
            cand = [routes[d][int(i)] for i in order]
            if order_cost(inst, cand, d).steps <= order_cost(inst, routes[d], d).steps:
                final[d] = cand
    return evaluate(inst, final)


def assign(inst: Instance, solver: Solver, method: str = "makespan") -> Assignment:
    """One drone: the solver's order. Several: ``plug`` (a) or ``makespan`` (b)."""
    if inst.n_agents == 1:
        return single(inst, solver)
    if method == "plug":
        return plug_and_play(inst, solver)
    if method == "makespan":
        return min_makespan(inst, solver)
    raise ValueError(f"multi-drone method must be 'plug' or 'makespan', got {method!r}")
