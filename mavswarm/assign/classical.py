"""The order-solver interface and the classical solvers behind it, without torch.

:class:`Solver` is what :mod:`mavswarm.assign.multi` and the onboard take-over rule call:
``solve_many(instances)`` gives one priority-respecting order per single-drone instance.
:class:`ClassicalSolver` wraps the baselines of :mod:`mavswarm.assign.baselines` (two-stage
Held-Karp, nearest neighbour, local search, OR-Tools when installed). The neural solvers live in
:mod:`mavswarm.assign.solvers`, which imports torch; this module does not, so a process that
only needs a classical split (a companion computer taking over a lost drone's PoI) starts in
well under a second instead of paying for the torch import.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mavswarm.assign import baselines
from mavswarm.assign.problem import Instance

IntArray = npt.NDArray[np.int64]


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
        fn = {"exact": baselines.exact_order, "nearest": baselines.nearest_order,
              "local-search": baselines.local_search_order,
              "ortools": baselines.ortools_order}[self.name]
        return [fn(i) for i in instances]
