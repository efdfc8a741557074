"""The order-solver interface and the classical solvers behind it, without torch.

:class:`Solver` is what :mod:`mavswarm.assign.multi` and the onboard take-over rule call:
``solve_many(instances)`` gives one priority-respecting order per single-drone instance.
:class:`ClassicalSolver` runs one of the classical solvers below by name; they take a
single-drone :class:`~mavswarm.assign.problem.Instance` (start 0), hand its step matrix and
priority mask to the routing library (:mod:`mavswarm.routing`) and return an order of PoI
indices, every one priority-respecting:

* ``exact``, :func:`exact_order`: the optimum, two-stage Held-Karp (Held and Karp 1962;
  :mod:`mavswarm.routing.exact`), at most :data:`MAX_EXACT_CLASS` PoI per priority class;
* ``nearest``, :func:`nearest_order`: nearest neighbour under the priority rule;
* ``local-search``, :func:`local_search_order`: cheapest insertion, 2-opt (Croes 1958) and
  or-opt (Or 1976) inside each class, then seeded double-bridge kicks;
* ``ortools``, :func:`ortools_order`: OR-Tools' routing solver (guided local search under a
  time limit) when the optional ``ortools`` package is importable: the "best known" reference
  of the benchmarks (:mod:`mavswarm.assign.ortools_ref`).

The neural solvers live in :mod:`mavswarm.assign.solvers`, which imports torch; this module
does not, so a process that only needs a classical split (a companion computer taking over a
lost drone's PoI) starts in well under a second instead of paying for the torch import. (The
REINFORCE baselines of training are something else: :mod:`mavswarm.assign.train`.)
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mavswarm import routing
from mavswarm.assign import ortools_ref
from mavswarm.assign.problem import Instance, order_cost
from mavswarm.routing import MAX_EXACT_CLASS

IntArray = npt.NDArray[np.int64]

__all__ = [
    "MAX_EXACT_CLASS",
    "ClassicalSolver",
    "Solver",
    "brute_force_order",
    "exact_order",
    "local_search_order",
    "nearest_order",
    "ortools_available",
    "ortools_order",
    "polish_order",
]


class Solver:
    name: str = "solver"

    def solve_many(self, instances: Sequence[Instance]) -> list[IntArray]:
        raise NotImplementedError

    def solve(self, inst: Instance) -> IntArray:
        return self.solve_many([inst])[0]


@dataclass
class ClassicalSolver(Solver):
    name: str

    def solve_many(self, instances: Sequence[Instance]) -> list[IntArray]:
        fn = {
            "exact": exact_order,
            "nearest": nearest_order,
            "local-search": local_search_order,
            "ortools": ortools_order,
        }[self.name]
        return [fn(i) for i in instances]


def exact_order(inst: Instance, upper_bound: float | None = None) -> IntArray:
    """The minimum-steps priority-respecting order (two-stage Held-Karp).

    The low stage, the expensive one, first runs a pruned sparse DP bounded by
    ``upper_bound`` (default: the steps of a quick local search, which is feasible, so the
    optimum is never pruned); it falls back to the dense DP if the sparse one grows too big.
    """
    return routing.priority_held_karp(inst.dist_matrix(), inst.high, upper_bound=upper_bound)[0]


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
    return routing.nearest_neighbour(inst.dist_matrix(), inst.high)


def local_search_order(inst: Instance, kicks: int = 20, seed: int = 0) -> IntArray:
    """Insertion + 2-opt/or-opt inside priority classes, then ``kicks`` ILS kicks."""
    return routing.local_search(inst.dist_matrix(), inst.high, kicks, seed)


def polish_order(inst: Instance, order: IntArray | Sequence[int]) -> IntArray:
    """A priority-respecting order of ``inst`` (start 0) improved by class-respecting 2-opt and
    or-opt (:func:`mavswarm.routing.improve`): the "policy order polished by local search"
    hybrid of the benchmarks and the flight default."""
    o = np.asarray(order, dtype=np.int64)
    path = np.concatenate([[0], o + 1]).astype(np.int64)
    out = routing.improve(path, inst.dist_matrix(), int(inst.high.sum()))
    return (out[1:] - 1).astype(np.int64)


def ortools_available() -> bool:
    """Whether OR-Tools' routing library can be imported."""
    return ortools_ref.ortools_available()


def ortools_order(inst: Instance, time_limit_s: float = 1.0) -> IntArray:
    """OR-Tools' priority-respecting order (:func:`mavswarm.assign.ortools_ref.ortools_order`)."""
    return ortools_ref.ortools_order(inst, time_limit_s)
