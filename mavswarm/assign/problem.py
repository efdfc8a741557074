"""Task-assignment instances, the order objective and the instance/orders JSON format.

Reference: Ganesan et al., "Comparative analysis of agent-oriented task assignment and path
planning algorithms applied to drone swarms" (NYU), section "Task Assignment"; the objective
itself is pinned down in ``docs/assign.md``.

An :class:`Instance` holds the drone start positions and the PoI (position and priority). The
cost of flying from one point to another is counted in *steps*:

* grid instances (``grid = n``): cells have integer coordinates ``0 .. n-1`` and a drone moves
  one cell per step in one of 8 directions, so the steps between two cells are the Chebyshev
  distance ``max(|dx|, |dy|)``;
* continuous instances (``grid = None``): steps are the Euclidean distance divided by the step
  length ``step`` (a real number, not rounded).

For one drone and an order (a permutation of PoI indices) ``steps`` is the sum of the leg
lengths from the start through the PoI in that order, ``high_done`` the steps at which the last
high-priority PoI is reached (0 when there is none) and the order is *priority-respecting* when
every high PoI precedes every low one.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mavswarm.errors import InputError, brief
from mavswarm.files import read_json

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class Instance:
    """One task-assignment instance.

    ``starts_xy``: (M, 2) drone start positions; ``pois_xy``: (N, 2) PoI positions;
    ``high``: (N,) True for high priority; ``grid``: grid size n or ``None`` (continuous);
    ``step``: step length of continuous instances (ignored on grids).
    """

    starts_xy: FloatArray
    pois_xy: FloatArray
    high: BoolArray
    grid: int | None = 5
    step: float = 1.0

    @property
    def n_pois(self) -> int:
        return int(self.pois_xy.shape[0])

    @property
    def n_agents(self) -> int:
        return int(self.starts_xy.shape[0])

    def with_starts(self, starts_xy: FloatArray) -> Instance:
        return Instance(
            np.asarray(starts_xy, float).reshape(-1, 2),
            self.pois_xy,
            self.high,
            self.grid,
            self.step,
        )

    def subset(self, idx: Sequence[int] | IntArray, start: int = 0) -> Instance:
        """The single-drone instance of PoI ``idx`` (in that order) from start ``start``."""
        ii = np.asarray(idx, dtype=np.int64)
        return Instance(
            self.starts_xy[start : start + 1], self.pois_xy[ii], self.high[ii], self.grid, self.step
        )

    def points(self, start: int = 0) -> FloatArray:
        """(N+1, 2): start ``start`` first, then the PoI."""
        return np.vstack([self.starts_xy[start : start + 1], self.pois_xy])

    def dist_matrix(self, start: int = 0) -> FloatArray:
        """(N+1, N+1) steps between start (index 0) and the PoI (index i+1)."""
        return pairwise_steps(self.points(start), self.grid, self.step)

    def to_dict(self) -> dict[str, Any]:
        def num(v: float) -> float | int:
            return int(v) if self.grid is not None else float(v)

        d: dict[str, Any] = {
            "grid": self.grid,
            "starts": [[num(x), num(y)] for x, y in self.starts_xy],
            "pois": [
                [num(x), num(y), int(h)] for (x, y), h in zip(self.pois_xy, self.high, strict=True)
            ],
        }
        if self.grid is None and self.step != 1.0:
            d["step"] = self.step
        return d


def pairwise_steps(points: FloatArray, grid: int | None, step: float = 1.0) -> FloatArray:
    """Steps between every pair of (K, 2) points (Chebyshev on grids, Euclidean / step)."""
    diff = np.abs(points[:, None, :] - points[None, :, :])
    if grid is not None:
        return np.asarray(diff.max(axis=-1), dtype=np.float64)
    return np.asarray(np.sqrt((diff**2).sum(axis=-1)) / step, dtype=np.float64)


def leg_steps(a: FloatArray, b: FloatArray, grid: int | None, step: float = 1.0) -> FloatArray:
    """Steps between corresponding rows of ``a`` and ``b`` (broadcasting over leading axes)."""
    diff = np.abs(np.asarray(a, float) - np.asarray(b, float))
    if grid is not None:
        return np.asarray(diff.max(axis=-1), dtype=np.float64)
    return np.asarray(np.sqrt((diff**2).sum(axis=-1)) / step, dtype=np.float64)


@dataclass(frozen=True)
class OrderCost:
    """The order objective of one drone's order."""

    steps: float
    high_done: float
    priority_respecting: bool


def order_cost(inst: Instance, order: Sequence[int] | IntArray, start: int = 0) -> OrderCost:
    """Steps, high_done and the priority check of ``order`` flown from start ``start``.

    ``order`` may be a subset of the PoI (multi-drone); it must not repeat an index.
    """
    o = np.asarray(order, dtype=np.int64).reshape(-1)
    if len(o) == 0:
        return OrderCost(0.0, 0.0, True)
    if len(set(o.tolist())) != len(o) or o.min() < 0 or o.max() >= inst.n_pois:
        raise ValueError(f"order {o.tolist()} is not a set of distinct PoI indices")
    path = np.vstack([inst.starts_xy[start : start + 1], inst.pois_xy[o]])
    legs = leg_steps(path[1:], path[:-1], inst.grid, inst.step)
    cum = np.cumsum(legs)
    hi = inst.high[o]
    high_done = float(cum[np.nonzero(hi)[0][-1]]) if hi.any() else 0.0
    # respecting: no high after the first low
    first_low = np.argmin(hi) if (~hi).any() else len(hi)
    respecting = not bool(hi[first_low:].any())
    return OrderCost(float(cum[-1]), high_done, respecting)


def batch_steps(
    pois_xy: FloatArray,
    starts_xy: FloatArray,
    orders: IntArray,
    grid: int | None,
    step: float = 1.0,
) -> FloatArray:
    """Vectorised steps of (B, N) orders on (B, N, 2) PoI from (B, 2) starts."""
    path = np.take_along_axis(pois_xy, orders[..., None].repeat(2, axis=-1), axis=1)
    path = np.concatenate([starts_xy[:, None, :], path], axis=1)
    return np.asarray(leg_steps(path[:, 1:], path[:, :-1], grid, step).sum(axis=1), np.float64)


def is_priority_respecting(high: BoolArray, order: Sequence[int] | IntArray) -> bool:
    hi = np.asarray(high)[np.asarray(order, dtype=np.int64)]
    if not (~hi).any():
        return True
    return not bool(hi[int(np.argmin(hi)) :].any())


# ---------------------------------------------------------------------------------------------
# JSON I/O


def _fail(source: str, field: str, problem: str) -> InputError:
    return InputError(problem, source=source, field=field)


MAX_GRID = 100_000  #: cells and step sums stay exact in the float32 of the DP and the networks
MAX_COORD = 1e9  #: |coordinate| of continuous instances
MAX_SPAN_STEPS = 1e7  #: continuous: largest coordinate span / step


def _number(v: Any, source: str, field: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _fail(source, field, f"expected a number, got {brief(v)}")
    try:
        x = float(v)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise _fail(source, field, f"expected a finite number, got {brief(v)}")
    return x


def parse_instance(doc: Any, *, source: str = "<memory>", where: str = "instances[0]") -> Instance:
    """Validate one decoded instance object; errors name ``where`` and the field."""
    if not isinstance(doc, dict):
        raise _fail(source, where, f"expected an object, got {type(doc).__name__}")
    allowed = {"grid", "starts", "pois", "step", "name"}
    unknown = set(doc) - allowed
    if unknown:
        raise _fail(
            source, where, f"unknown field(s) {sorted(unknown)}; allowed: {sorted(allowed)}"
        )
    for req in ("grid", "starts", "pois"):
        if req not in doc:
            raise _fail(source, f"{where}.{req}", "missing required field")
    grid = doc["grid"]
    if grid is not None and (
        isinstance(grid, bool) or not isinstance(grid, int) or not 1 <= grid <= MAX_GRID
    ):
        raise _fail(
            source, f"{where}.grid", f"expected an integer 1..{MAX_GRID} or null, got {brief(grid)}"
        )
    step = 1.0
    if "step" in doc:
        step = _number(doc["step"], source, f"{where}.step")
        if step <= 0:
            raise _fail(source, f"{where}.step", f"must be > 0, got {step}")

    def coord(v: Any, field: str) -> float:
        x = _number(v, source, field)
        if grid is not None and (x != int(x) or not 0 <= x < grid):
            raise _fail(
                source, field, f"expected an integer cell coordinate 0..{grid - 1}, got {brief(v)}"
            )
        if grid is None and abs(x) > MAX_COORD:
            raise _fail(source, field, f"expected |x| <= {MAX_COORD:g}, got {brief(v)}")
        return x

    starts_raw = doc["starts"]
    if not isinstance(starts_raw, list) or not starts_raw:
        raise _fail(source, f"{where}.starts", f"expected a non-empty list, got {starts_raw!r}")
    starts: list[tuple[float, float]] = []
    for i, s in enumerate(starts_raw):
        f = f"{where}.starts[{i}]"
        if not isinstance(s, list) or len(s) != 2:
            raise _fail(source, f, f"expected [x, y], got {s!r}")
        starts.append((coord(s[0], f"{f}[0]"), coord(s[1], f"{f}[1]")))
    pois_raw = doc["pois"]
    if not isinstance(pois_raw, list) or not pois_raw:
        raise _fail(source, f"{where}.pois", f"expected a non-empty list, got {pois_raw!r}")
    pois: list[tuple[float, float]] = []
    high: list[bool] = []
    for i, p in enumerate(pois_raw):
        f = f"{where}.pois[{i}]"
        if not isinstance(p, list) or len(p) != 3:
            raise _fail(source, f, f"expected [x, y, priority], got {p!r}")
        pois.append((coord(p[0], f"{f}[0]"), coord(p[1], f"{f}[1]")))
        if isinstance(p[2], bool) or p[2] not in (0, 1):
            raise _fail(source, f"{f}[2]", f"priority must be 1 (high) or 0 (low), got {p[2]!r}")
        high.append(p[2] == 1)
    inst = Instance(
        np.array(starts, float).reshape(-1, 2),
        np.array(pois, float).reshape(-1, 2),
        np.array(high, bool),
        grid,
        step,
    )
    if grid is None:
        pts = np.vstack([inst.starts_xy, inst.pois_xy])
        span = float(np.ptp(pts, axis=0).max())
        if span / step > MAX_SPAN_STEPS:
            raise _fail(
                source,
                f"{where}.step",
                f"the instance spans {span:g} / step {step:g} = {span / step:.3g} steps; "
                f"at most {MAX_SPAN_STEPS:g} are supported (use a larger step)",
            )
    return inst


def parse_instances(doc: Any, *, source: str = "<memory>") -> list[Instance]:
    """Validate a decoded instance file (a JSON list of instance objects)."""
    if not isinstance(doc, list):
        raise _fail(source, "<root>", f"expected a list of instances, got {type(doc).__name__}")
    if not doc:
        raise _fail(source, "<root>", "the instance list is empty")
    return [parse_instance(d, source=source, where=f"instances[{i}]") for i, d in enumerate(doc)]


def load_instances(path: str | Path) -> list[Instance]:
    """Read and validate an instance file; :class:`InputError` names the instance and field."""
    return parse_instances(read_json(path), source=str(path))


def save_instances(instances: Sequence[Instance], path: str | Path) -> None:
    Path(path).write_text(json.dumps([i.to_dict() for i in instances]) + "\n", encoding="utf-8")
