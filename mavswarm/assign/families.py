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


# ---------------------------------------------------------------------------------------------
# the training mixture


@dataclass(frozen=True)
class MixtureSpec:
    """The mixture of instance families the generalising policies are trained on.

    Each draw (:func:`draw_family`) is one family: with probability ``p_paper`` the paper's
    setting (5 x 5, a PoI on every cell, 5 high), with ``p_grid`` PoI on random cells of a
    ``grid_min .. grid_max`` grid, otherwise continuous coordinates in a ``side_m`` square. The
    PoI count is uniform in ``n_min .. n_max`` (at most grid^2), the high share uniform in
    ``high_min_frac .. high_max_frac`` (at least one high PoI). A share ``p_outside`` of the
    continuous draws puts the drone start anywhere in a square three times as wide around the
    PoI, as for one drone's part of a several-drone split; the others start inside.
    """

    grid_min: int = 5
    grid_max: int = 12
    n_min: int = 10
    n_max: int = 60
    high_min_frac: float = 0.1
    high_max_frac: float = 0.3
    p_paper: float = 0.2
    p_grid: float = 0.3
    p_outside: float = 0.25
    side_m: float = 100.0

    def __post_init__(self) -> None:
        if not 2 <= self.grid_min <= self.grid_max or not 2 <= self.n_min <= self.n_max:
            raise ValueError(f"bad mixture sizes {self}")
        if not 0 <= self.high_min_frac <= self.high_max_frac <= 1:
            raise ValueError(f"bad high-priority shares {self}")
        probs = (self.p_paper, self.p_grid, self.p_outside)
        if not all(0 <= p <= 1 for p in probs) or self.p_paper + self.p_grid > 1:
            raise ValueError(f"bad mixture probabilities {self}")


@dataclass(frozen=True)
class Draw:
    """One family drawn from a :class:`MixtureSpec`: its size, metric and start placement."""

    name: str
    n_pois: int
    n_high: int
    grid: int | None
    start_outside: bool = False


def draw_family(spec: MixtureSpec, rng: np.random.Generator, n_cap: int | None = None) -> Draw:
    """One family of the mixture; ``n_cap`` (a curriculum) caps the PoI count."""
    n_max = spec.n_max if n_cap is None else max(spec.n_min, min(spec.n_max, n_cap))
    u = float(rng.random())
    if u < spec.p_paper:
        return Draw("paper", 25, 5, 5)
    grid: int | None = None
    hi = n_max
    if u < spec.p_paper + spec.p_grid:
        grid = int(rng.integers(spec.grid_min, spec.grid_max + 1))
        hi = min(n_max, grid * grid)
    n = int(rng.integers(min(spec.n_min, hi), hi + 1))
    frac = float(rng.uniform(spec.high_min_frac, spec.high_max_frac))
    n_high = int(min(n, max(1, round(frac * n))))
    if grid is not None:
        return Draw(f"grid{grid}-{n}", n, n_high, grid)
    outside = bool(rng.random() < spec.p_outside)
    return Draw(f"continuous-{n}" + ("-out" if outside else ""), n, n_high, None, outside)


def draw_arrays(
    draw: Draw, count: int, rng: np.random.Generator, side_m: float = 100.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``count`` instances of ``draw`` as training arrays: (B, N, 2) PoI, (B, N) high flags,
    (B, 2) starts (grid cells, or metres in a ``side_m`` square)."""
    n = draw.n_pois
    if draw.grid is not None:
        g = draw.grid
        cells = np.argsort(rng.random((count, g * g)), axis=1)[:, :n]
        pois = np.stack([cells % g, cells // g], axis=-1).astype(np.float64)
        starts = rng.integers(0, g, size=(count, 2)).astype(np.float64)
    else:
        pois = rng.uniform(0.0, side_m, (count, n, 2))
        lo, hi = (-side_m, 2 * side_m) if draw.start_outside else (0.0, side_m)
        starts = rng.uniform(lo, hi, (count, 2))
    rank = np.argsort(np.argsort(rng.random((count, n)), axis=1), axis=1)
    high = rank < draw.n_high
    return pois, high, starts
