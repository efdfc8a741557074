"""Potential-field planner: one vectorised gradient step for all drones at once.

Reference: Ganesan et al., sections "Potential Field Planner - 2D/3D": cost
``C = U_att + U_rep`` with ``U_att = L(x, g)`` and ``U_rep = -w * sum_o L(x, o)`` over the
obstacles ``o`` inside the field of view (other drones inside it count as obstacles), ``L`` one
of :mod:`mavswarm.planning.costs` summed over coordinates, Huber's delta fixed or adaptive
(:mod:`mavswarm.planning.delta`). The drone moves by ``-lr * grad C``, limited to a maximum
step; small noise is added when the step is below a threshold (stall) or when an oscillation is
detected, and on an oscillation the repulsion is scaled by ``rep_scale`` in (0, 1).

Choices the paper leaves open (documented in ``docs/planning.md``):
- the cut-off D *is* the field of view: an obstacle counts when its box intersects the square
  (cube) of edge ``fov_m`` centred on the drone;
- ``o`` is the obstacle's nearest surface point (``obstacle_point="surface"``) or its centre;
- the maximum step bounds every coordinate (``step_norm="inf"``, matching the 8-/26-connected
  wavefront whose diagonal move is one step) or the Euclidean norm (``"l2"``);
- oscillation = back within ``osc_tol_m`` of the position two steps ago after a real move;
  the repulsion factor is multiplied by ``rep_scale`` (floored at ``rep_floor``) and reset to
  1 when the drone's goal changes.

:func:`step` is pure apart from drawing from the ``numpy.random.Generator`` passed in; it
returns a new :class:`PFState` whose ``velocity_m_s`` is the command for the onboard loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from mavswarm.planning.costs import LOSSES, LossName, loss_grad
from mavswarm.planning.delta import adaptive_delta

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class PFConfig:
    loss: LossName = "huber"
    delta: float = 1.0  # fixed Huber delta (ignored when ``adaptive`` is set)
    adaptive: tuple[float, float] | None = None  # (alpha, beta) of the adaptive delta
    dims: int = 2
    fov_m: float = 2.0  # edge d of the field-of-view square / cube
    lr: float = 1.0  # gradient step ("learning rate"), metres per unit gradient
    max_step_m: float = 1.0  # per tick (speed * dt)
    step_norm: Literal["inf", "l2"] = "inf"
    rep_weight: float = 1.0
    obstacle_point: Literal["surface", "centre"] = "surface"
    drones_as_obstacles: bool = True
    stall_threshold_m: float = 0.05
    noise_m: float = 0.3  # standard deviation per coordinate
    osc_tol_m: float = 0.05
    rep_scale: float = 0.5
    rep_floor: float = 0.05
    dt_s: float = 1.0

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {list(LOSSES)}, got {self.loss!r}")
        if self.dims not in (2, 3):
            raise ValueError(f"dims must be 2 or 3, got {self.dims}")
        if not 0.0 < self.rep_scale < 1.0:
            raise ValueError(f"rep_scale must lie in (0, 1), got {self.rep_scale}")
        for name in ("fov_m", "lr", "max_step_m", "dt_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.noise_m < 0 or self.stall_threshold_m < 0 or self.delta <= 0:
            raise ValueError("noise_m and stall_threshold_m must be >= 0, delta > 0")


@dataclass(frozen=True)
class PFInputs:
    goal_m: FloatArray  # (N, dims)
    active: BoolArray  # (N,) drones that still have a goal
    boxes_m: FloatArray  # (K, 2, >=dims) obstacle min/max corners


@dataclass(frozen=True)
class PFState:
    pos_m: FloatArray  # (N, dims)
    prev_m: FloatArray
    prev2_m: FloatArray
    goal_m: FloatArray  # the goal of the last step (a change resets the history)
    rep_factor: FloatArray  # (N,) current repulsion scale
    velocity_m_s: FloatArray  # (N, dims) last command
    delta: FloatArray  # (N,) Huber delta used in the last step
    stalled: BoolArray
    oscillating: BoolArray


def init_state(pos_m: npt.ArrayLike, cfg: PFConfig) -> PFState:
    p = np.array(np.atleast_2d(pos_m), dtype=float)[:, : cfg.dims]
    n = len(p)
    return PFState(
        p,
        p.copy(),
        p.copy(),
        np.full_like(p, np.nan),
        np.ones(n),
        np.zeros_like(p),
        np.full(n, cfg.delta),
        np.zeros(n, bool),
        np.zeros(n, bool),
    )


def _clip_step(s: FloatArray, cfg: PFConfig) -> FloatArray:
    if cfg.step_norm == "inf":
        return np.clip(s, -cfg.max_step_m, cfg.max_step_m)
    norm = np.linalg.norm(s, axis=1, keepdims=True)
    return s * np.minimum(1.0, cfg.max_step_m / np.maximum(norm, 1e-12))


def _in_view_pairs(
    x: FloatArray, lo: FloatArray, hi: FloatArray, half_m: float
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """(drone, box) index pairs whose box intersects the drone's FoV (per-axis tests on (N, K)
    arrays, which is much faster than reductions over a trailing axis)."""
    mask = (lo[None, :, 0] - half_m <= x[:, None, 0]) & (x[:, None, 0] <= hi[None, :, 0] + half_m)
    for d in range(1, x.shape[1]):
        mask &= lo[None, :, d] - half_m <= x[:, None, d]
        mask &= x[:, None, d] <= hi[None, :, d] + half_m
    i, k = np.nonzero(mask)
    return i, k


def fov_overlap_total(pos_m: FloatArray, boxes_m: FloatArray, fov_m: float) -> FloatArray:
    """(N,) F∩O: summed area/volume of the boxes clipped to each drone's FoV."""
    x = pos_m
    dims = x.shape[1]
    if not boxes_m.size:
        return np.zeros(len(x))
    lo, hi = boxes_m[:, 0, :dims], boxes_m[:, 1, :dims]
    h = 0.5 * fov_m
    i, k = _in_view_pairs(x, lo, hi, h)
    side = np.minimum(x[i] + h, hi[k]) - np.maximum(x[i] - h, lo[k])
    area = np.prod(np.maximum(side, 0.0), axis=1)
    return np.asarray(np.bincount(i, weights=area, minlength=len(x)), dtype=float)


def repulsion_grad(
    pos_m: FloatArray, boxes_m: FloatArray, cfg: PFConfig, delta: FloatArray
) -> FloatArray:
    """(N, dims) gradient of sum_o L(x - o) over the obstacles and drones in view."""
    x = pos_m
    n, dims = x.shape
    h = 0.5 * cfg.fov_m
    grad = np.zeros_like(x)
    if boxes_m.size:
        lo, hi = boxes_m[:, 0, :dims], boxes_m[:, 1, :dims]
        i, k = _in_view_pairs(x, lo, hi, h)
        if i.size:
            if cfg.obstacle_point == "centre":
                e = x[i] - 0.5 * (lo[k] + hi[k])
            else:
                e = x[i] - np.minimum(np.maximum(x[i], lo[k]), hi[k])
            gk = loss_grad(e, cfg.loss, delta[i][:, None])
            for d in range(dims):
                grad[:, d] += np.bincount(i, weights=gk[:, d], minlength=n)
    if cfg.drones_as_obstacles and n > 1:
        i, j = _in_view_pairs(x, x, x, h)
        keep = i != j
        i, j = i[keep], j[keep]
        if i.size:
            gk = loss_grad(x[i] - x[j], cfg.loss, delta[i][:, None])
            for d in range(dims):
                grad[:, d] += np.bincount(i, weights=gk[:, d], minlength=n)
    return grad


def _grad1(e: float, name: LossName, delta: float) -> float:
    """:func:`~mavswarm.planning.costs.loss_grad` of one coordinate, on a Python float."""
    if name == "huber":
        return -delta if e < -delta else (delta if e > delta else e)
    if name == "mse":
        return 2.0 * e
    if name == "logcosh":
        return math.tanh(e)
    return float((e > 0) - (e < 0))


def _clip1(s: list[float], cfg: PFConfig) -> list[float]:
    m = cfg.max_step_m
    if cfg.step_norm == "inf":
        return [-m if v < -m else (m if v > m else v) for v in s]
    f = min(1.0, m / max(math.sqrt(sum(v * v for v in s)), 1e-12))
    return [v * f for v in s]


def step_one(
    state: PFState,
    goal_m: npt.ArrayLike,
    boxes_m: FloatArray,
    cfg: PFConfig,
    rng: np.random.Generator,
) -> PFState:
    """:func:`step` for one active drone (``state`` of one row, ``goal_m`` (dims,) or (1, dims),
    ``boxes_m`` (K, 2, >=dims)), equal to ``step(state, PFInputs(goal[None], [True], boxes))``
    up to the summation order (~1e-15), with the same draws from ``rng``.

    The onboard planner's path: per-coordinate arithmetic on Python floats and numpy only over
    the boxes (a handful of calls), where :func:`step`'s (N, K) machinery costs ~20x more for
    N = 1. Other drones are not obstacles here (``drones_as_obstacles`` needs N > 1)."""
    dims = cfg.dims
    x_arr = state.pos_m[0, :dims]
    x = x_arr.tolist()
    g = np.asarray(goal_m, dtype=float).reshape(-1)[:dims].tolist()
    g_old = state.goal_m[0].tolist()
    # np.isclose(g, g_old) (rtol 1e-5, atol 1e-8; NaN: never close)
    new_goal = not all(abs(a - b) <= 1e-8 + 1e-5 * abs(b) for a, b in zip(g, g_old, strict=True))
    if new_goal:
        prev, prev2, rep = x, x, 1.0
    else:
        prev, prev2 = state.prev_m[0].tolist(), state.prev2_m[0].tolist()
        rep = float(state.rep_factor[0])
    moved = max(abs(a - b) for a, b in zip(x, prev, strict=True)) > cfg.osc_tol_m
    back = max(abs(a - b) for a, b in zip(x, prev2, strict=True)) <= cfg.osc_tol_m
    osc = moved and back
    if osc:
        rep = max(rep * cfg.rep_scale, cfg.rep_floor)

    delta = cfg.delta
    rg = [0.0] * dims
    h = 0.5 * cfg.fov_m
    if boxes_m.size:
        lo, hi = boxes_m[:, 0, :dims], boxes_m[:, 1, :dims]
        # inside the field of view on every axis (ufunc reduce: no Python wrapper)
        view = np.logical_and.reduce((lo - h <= x_arr) & (x_arr <= hi + h), axis=1)
        if view.any():
            lo, hi = lo[view], hi[view]
            if cfg.loss == "huber" and cfg.adaptive is not None:
                side = np.minimum(x_arr + h, hi) - np.maximum(x_arr - h, lo)
                ov = float(np.maximum(side, 0.0).prod(axis=1).sum())
                f = cfg.fov_m**dims
                o = min(max(ov, 0.0), f)
                alpha, beta = cfg.adaptive
                delta = f / (f + alpha * o**beta) * (0.5 * cfg.fov_m)
            if cfg.obstacle_point == "centre":
                e = x_arr - 0.5 * (lo + hi)
            else:
                e = x_arr - np.minimum(np.maximum(x_arr, lo), hi)
            if cfg.loss == "huber":
                gk = np.minimum(np.maximum(e, -delta), delta)  # np.clip, without its wrapper
            elif cfg.loss == "mse":
                gk = 2.0 * e
            elif cfg.loss == "logcosh":
                gk = np.tanh(e)
            else:
                gk = np.sign(e)
            rg = gk.sum(axis=0).tolist()
        elif cfg.loss == "huber" and cfg.adaptive is not None:
            delta = 0.5 * cfg.fov_m  # no obstacle area in view: F / (F + 0) * d / 2
    elif cfg.loss == "huber" and cfg.adaptive is not None:
        delta = 0.5 * cfg.fov_m
    w = cfg.rep_weight * rep
    s = _clip1(
        [
            -cfg.lr * (_grad1(xi - gi, cfg.loss, delta) - w * ri)
            for xi, gi, ri in zip(x, g, rg, strict=True)
        ],
        cfg,
    )
    stalled = math.sqrt(sum(v * v for v in s)) < cfg.stall_threshold_m
    if cfg.noise_m > 0 and (stalled or osc):
        noise = rng.normal(0.0, cfg.noise_m, size=(1, dims))[0].tolist()
        s = _clip1([a + b for a, b in zip(s, noise, strict=True)], cfg)
    dt = cfg.dt_s
    return PFState(
        np.array([[a + b for a, b in zip(x, s, strict=True)]]),
        np.array([x]),
        np.array([prev]),
        np.array([g]),
        np.array([rep]),
        np.array([[v / dt for v in s]]),
        np.array([delta]),
        np.array([stalled]),
        np.array([osc]),
    )


def step(state: PFState, inputs: PFInputs, cfg: PFConfig, rng: np.random.Generator) -> PFState:
    """One tick for every drone: the new state (positions advanced by velocity * dt)."""
    x = state.pos_m
    g = np.asarray(inputs.goal_m, dtype=float)[:, : cfg.dims]
    active = np.asarray(inputs.active, dtype=bool)
    boxes = np.asarray(inputs.boxes_m, dtype=float)
    new_goal = ~np.all(np.isclose(g, state.goal_m), axis=1)
    prev = np.where(new_goal[:, None], x, state.prev_m)
    prev2 = np.where(new_goal[:, None], x, state.prev2_m)
    rep = np.where(new_goal, 1.0, state.rep_factor)

    moved = np.abs(x - prev).max(axis=1) > cfg.osc_tol_m
    back = np.abs(x - prev2).max(axis=1) <= cfg.osc_tol_m
    osc = moved & back & active
    rep = np.where(osc, np.maximum(rep * cfg.rep_scale, cfg.rep_floor), rep)

    delta = np.full(len(x), cfg.delta)
    if cfg.loss == "huber" and cfg.adaptive is not None:
        ov = fov_overlap_total(x, boxes, cfg.fov_m)
        delta = adaptive_delta(ov, cfg.fov_m, cfg.dims, *cfg.adaptive)
    rgrad = repulsion_grad(x, boxes, cfg, delta)
    grad = loss_grad(x - g, cfg.loss, delta[:, None]) - cfg.rep_weight * rep[:, None] * rgrad
    s = _clip_step(-cfg.lr * grad, cfg)
    stalled = (np.linalg.norm(s, axis=1) < cfg.stall_threshold_m) & active
    kick = stalled | osc
    if cfg.noise_m > 0 and kick.any():
        noise = rng.normal(0.0, cfg.noise_m, size=s.shape)
        s = np.where(kick[:, None], _clip_step(s + noise, cfg), s)
    s = np.where(active[:, None], s, 0.0)
    return PFState(x + s, x, prev, g, rep, s / cfg.dt_s, delta, stalled, osc)
