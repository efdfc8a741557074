"""Several drones: the paper's plug-and-play replication and a minimum-makespan assignment.

(a) :func:`plug_and_play` (the paper's "plug and play transfer"): every drone runs the same
single-drone solver from its own start over all PoI, then the drones fly their orders at the
same speed; whenever a drone reaches a PoI (after every arrival at that instant is
counted) it picks the next PoI of its own order that no drone
has mapped yet (a drone does not turn around mid-leg when another drone maps its target first;
that leg is flown anyway). Simulated event by event (ties: lower drone index first).

(b) :func:`min_makespan` (and :func:`ortools_makespan`, the same problem by OR-Tools): PoI
are split among the drones and ordered to minimise the makespan
(the time the last PoI is mapped, all drones flying one step per time step). A greedy
construction (the drone that is free earliest takes its nearest PoI that the priority rule
allows, high PoI first) is improved by relocate and swap moves between the drone with the
largest route and the others; candidate moves are scored by cheapest-insertion estimates and
accepted routes re-optimised by class-respecting 2-opt/or-opt (the moves and the insertion and
removal deltas are those of :mod:`mavswarm.routing`). Each drone's final order comes
from the given single-drone solver (a policy, or the classical ``local-search`` solver for the
classical min-max split), keeping it only when it is not worse than the route found by the
search.

Each drone's order is priority-respecting (its high PoI before its low ones); ``high_done`` is
the time the last high PoI is mapped by any drone.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mavswarm.assign import ortools_ref
from mavswarm.assign.classical import Solver
from mavswarm.assign.problem import (
    Instance,
    is_priority_respecting,
    leg_steps,
    order_cost,
    pairwise_steps,
)
from mavswarm.routing import improve, path_cost, priority_insertion, removal_savings

IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Assignment:
    orders: tuple[tuple[int, ...], ...]  # per drone, PoI indices in visiting order
    steps: float  # total steps flown by all drones
    high_done: float
    makespan: float
    priority_respecting: bool

    def to_dict(self) -> dict[str, object]:
        return {
            "orders": [list(o) for o in self.orders],
            "steps": self.steps,
            "high_done": self.high_done,
            "makespan": self.makespan,
            "priority_respecting": self.priority_respecting,
        }


def evaluate(inst: Instance, orders: list[list[int]] | tuple[tuple[int, ...], ...]) -> Assignment:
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
    return Assignment(
        tuple(tuple(int(i) for i in o) for o in orders), steps, high_done, makespan, ok
    )


def single(inst: Instance, solver: Solver) -> Assignment:
    return evaluate(inst, [solver.solve(inst.with_starts(inst.starts_xy[:1])).tolist()])


def plug_and_play(inst: Instance, solver: Solver) -> Assignment:
    """(a): replicate the single-drone solver on every drone, skipping mapped PoI."""
    m = inst.n_agents
    subs = [inst.with_starts(inst.starts_xy[d : d + 1]) for d in range(m)]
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
    ok = all(is_priority_respecting(inst.high, o) for o in mapped_by)
    high_done = float(mapped_at[inst.high].max()) if inst.high.any() else 0.0
    return Assignment(
        tuple(tuple(o) for o in mapped_by), float(sum(flown)), high_done, float(mapped_at.max()), ok
    )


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


def _opt_route(route: list[int], d: int, inst: Instance, dm: np.ndarray) -> tuple[list[int], float]:
    """Class-respecting 2-opt/or-opt of one drone's route (high PoI first)."""
    m = inst.n_agents
    hi = [j for j in route if inst.high[j]]
    lo = [j for j in route if not inst.high[j]]
    p = improve(_route_path(hi + lo, d, m), dm, len(hi))
    r = [int(x) - m for x in p[1:]]
    return r, path_cost(p, dm)


def _insertion(
    route: list[int], d: int, nodes: npt.NDArray[np.int64], inst: Instance, dm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Cheapest insertion of each PoI of ``nodes`` into ``route`` inside its priority block:
    (added steps, path position to insert after), both (len(nodes),)."""
    nh = int(inst.high[np.asarray(route, dtype=np.int64)].sum()) if route else 0
    return priority_insertion(
        _route_path(route, d, inst.n_agents), inst.n_agents + nodes, dm, inst.high[nodes], nh
    )


def _removal(route: list[int], d: int, m: int, dm: np.ndarray) -> np.ndarray:
    """Steps saved by removing each PoI of ``route`` (open path from the drone's start)."""
    return removal_savings(_route_path(route, d, m), dm)


def _search(
    inst: Instance,
    dm: np.ndarray,
    routes: list[list[int]],
    max_rounds: int,
    exact_pairs: int = 4096,
    swap_candidates: int = 16,
) -> list[list[int]]:
    """Relocate/swap moves out of the drone with the largest route while the makespan drops.

    A relocation of PoI j to drone d is scored exactly (removal saving, cheapest insertion)
    for every (j, d) at once; the first best in (j, d) order is taken. Swaps (j of the worst
    drone with k of drone d) are scored exactly for every pair when there are at most
    ``exact_pairs`` of them; above that, pairs are ranked by an estimate that inserts into the
    routes before the removal and only the best ``swap_candidates`` per drone are scored
    exactly. A moved PoI is appended and the route re-optimised (2-opt/or-opt). Scoring is
    vectorised (numpy) over the PoI of the routes: a round costs O(n^2) array work, not
    O(n^3) Python steps, so 1,000 PoI finish (the issue 10 case took over 300 s).
    """
    m = inst.n_agents
    routes = [_opt_route(r, d, inst, dm)[0] for d, r in enumerate(routes)]
    cost = [path_cost(_route_path(r, d, m), dm) for d, r in enumerate(routes)]
    for _ in range(max_rounds):
        w = int(np.argmax(cost))
        cur = max(cost)
        if not routes[w]:
            break
        rw = np.asarray(routes[w], dtype=np.int64)
        sav_w = _removal(routes[w], w, m, dm)
        est = np.full((len(rw), m), np.inf)
        for d in range(m):
            if d == w:
                continue
            others = max([c for k, c in enumerate(cost) if k not in (w, d)], default=0.0)
            ins, _ = _insertion(routes[d], d, rw, inst, dm)
            est[:, d] = np.maximum(np.maximum(others, cost[w] - sav_w), cost[d] + ins)
        f = int(np.argmin(est))  # row-major: the first best in (j, d) order
        jw, d_best = divmod(f, m)
        move: tuple[int, list[int], list[int]] | None = None
        if est[jw, d_best] < cur - 1e-9:
            j = int(rw[jw])
            move = (d_best, [x for x in routes[w] if x != j], [*routes[d_best], j])
        else:
            best = np.inf
            for jw, d, kd in _swap_pairs(
                inst, dm, routes, cost, w, sav_w, exact_pairs, swap_candidates
            ):
                j, k = routes[w][jw], routes[d][kd]
                a = [x for x in routes[w] if x != j]
                b = [x for x in routes[d] if x != k]
                ca, _ = _insertion(a, w, np.array([k]), inst, dm)
                cb, _ = _insertion(b, d, np.array([j]), inst, dm)
                others = max([c for q, c in enumerate(cost) if q not in (w, d)], default=0.0)
                e = max(
                    others,
                    path_cost(_route_path(a, w, m), dm) + float(ca[0]),
                    path_cost(_route_path(b, d, m), dm) + float(cb[0]),
                )
                if e < cur - 1e-9 and e < best:
                    best, move = e, (d, [*a, k], [*b, j])
        if move is None:
            break
        d, new_w, new_d = move
        routes[w], cost[w] = _opt_route(new_w, w, inst, dm)
        routes[d], cost[d] = _opt_route(new_d, d, inst, dm)
    return routes


def _swap_pairs(
    inst: Instance,
    dm: np.ndarray,
    routes: list[list[int]],
    cost: list[float],
    w: int,
    sav_w: np.ndarray,
    exact_pairs: int,
    candidates: int,
) -> list[tuple[int, int, int]]:
    """(position in the worst route, drone, position in its route) of the swaps to score
    exactly, in (j, d, k) order."""
    m = inst.n_agents
    n_w = len(routes[w])
    if n_w * sum(len(r) for d, r in enumerate(routes) if d != w) <= exact_pairs:
        return [
            (jw, d, kd)
            for jw in range(n_w)
            for d in range(m)
            if d != w
            for kd in range(len(routes[d]))
        ]
    rw = np.asarray(routes[w], dtype=np.int64)
    picked: list[tuple[int, int, int]] = []
    for d in range(m):
        if d == w or not routes[d]:
            continue
        rd = np.asarray(routes[d], dtype=np.int64)
        sav_d = _removal(routes[d], d, m, dm)
        ins_k_w, _ = _insertion(routes[w], w, rd, inst, dm)
        ins_j_d, _ = _insertion(routes[d], d, rw, inst, dm)
        approx = np.maximum(
            (cost[w] - sav_w)[:, None] + ins_k_w[None, :],
            (cost[d] - sav_d)[None, :] + ins_j_d[:, None],
        )
        for f in np.argsort(approx, axis=None, kind="stable")[:candidates]:
            jw, kd = np.unravel_index(int(f), approx.shape)
            picked.append((int(jw), d, int(kd)))
    return sorted(picked)


def min_makespan(inst: Instance, solver: Solver, max_rounds: int = 200) -> Assignment:
    """(b): split the PoI among the drones for a small makespan; order each drone's PoI with
    ``solver`` (kept when not worse than the search's own route)."""
    dm = pairwise_steps(np.vstack([inst.starts_xy, inst.pois_xy]), inst.grid, inst.step)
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


def ortools_makespan(inst: Instance, time_limit_s: float = 2.0) -> Assignment:
    """(b) by OR-Tools' routing solver: the "best known" reference of the benchmarks
    (:func:`mavswarm.assign.ortools_ref.ortools_split`; needs the optional ``ortools``)."""
    return evaluate(inst, ortools_ref.ortools_split(inst, time_limit_s))


def assign(inst: Instance, solver: Solver, method: str = "makespan") -> Assignment:
    """One drone: the solver's order. Several: ``plug`` (a) or ``makespan`` (b)."""
    if inst.n_agents == 1:
        return single(inst, solver)
    if method == "plug":
        return plug_and_play(inst, solver)
    if method == "makespan":
        return min_makespan(inst, solver)
    raise ValueError(f"multi-drone method must be 'plug' or 'makespan', got {method!r}")
