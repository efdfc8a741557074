"""Seeded generators of task-assignment instance families beyond the paper's grid.

The paper (Ganesan et al., NYU, "Task Assignment") trains and tests on one family: a 5 x 5
grid with a PoI on every cell and 5 of them high-priority. A real mission has its PoI
anywhere, 10 to 100 of them, and one to several drones. :class:`Family` describes one such
family and :func:`family_instances` draws seeded instances from it:

* ``grid = n``: PoI on distinct random cells of an n x n grid (Chebyshev steps, as in
  :mod:`mavswarm.assign.env`);
* ``grid = None``: continuous coordinates, uniform in a square of ``side_m`` metres, the cost
  the flight distance in metres divided by ``step_m`` (Euclidean steps).

The share of high-priority PoI and the number of drones are part of the family. The sets the
benchmark reports (:data:`BENCH_FAMILIES`) follow the task-assignment issue's table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavswarm.assign.problem import Instance


@dataclass(frozen=True)
class Family:
    """A family of random instances: ``n_pois`` PoI of which ``n_high`` are high-priority,
    ``n_agents`` drones; on a ``grid`` x ``grid`` grid, or continuous in a ``side_m`` square
    with steps of ``step_m`` metres (``grid = None``)."""

    name: str
    n_pois: int
    n_high: int
    n_agents: int = 1
    grid: int | None = None
    side_m: float = 100.0
    step_m: float = 1.0

    def __post_init__(self) -> None:
        if not 0 <= self.n_high <= self.n_pois or self.n_agents < 1:
            raise ValueError(f"family {self.name}: bad counts {self}")
        if self.grid is not None and not 0 < self.n_pois <= self.grid**2:
            raise ValueError(f"family {self.name}: {self.n_pois} PoI on a {self.grid}^2 grid")
        if self.grid is None and not (self.side_m > 0 and self.step_m > 0):
            raise ValueError(f"family {self.name}: side_m and step_m must be positive")


def family_instances(family: Family, count: int, seed: int) -> list[Instance]:
    """``count`` seeded instances of ``family`` (same seed, same instances)."""
    rng = np.random.default_rng(seed)
    out: list[Instance] = []
    for _ in range(count):
        if family.grid is not None:
            n = family.grid
            cells = rng.permutation(n * n)[: family.n_pois]
            pois = np.stack([cells % n, cells // n], axis=1).astype(np.float64)
            starts = rng.integers(0, n, size=(family.n_agents, 2)).astype(np.float64)
        else:
            pois = rng.uniform(0.0, family.side_m, (family.n_pois, 2))
            starts = rng.uniform(0.0, family.side_m, (family.n_agents, 2))
        high = np.zeros(family.n_pois, dtype=bool)
        high[rng.choice(family.n_pois, family.n_high, replace=False)] = True
        out.append(Instance(starts, pois, high, family.grid, family.step_m))
    return out


BENCH_FAMILIES = (
    Family("continuous-20", n_pois=20, n_high=4),
    Family("continuous-50", n_pois=50, n_high=10),
    Family("grid8-16", n_pois=16, n_high=3, grid=8),
)
"""Single-drone sets of the task-assignment issue's table (continuous: 100 m square, 1 m
steps, so steps are metres flown)."""


def multi_family(n_agents: int, n_pois: int = 50, n_high: int = 10) -> Family:
    """The issue's several-drone set: 50 PoI (10 high) in a 100 m square, 2-8 drones."""
    return Family(f"continuous-{n_pois}x{n_agents}", n_pois, n_high, n_agents=n_agents)
