"""Onboard local planner: the paper's adaptive-delta potential field on a wavefront subgoal,
behind the decentralised safety filter.

Reference: Ganesan et al., sections "Wavefront Planner" (global) and "Potential Field Planner"
with "Adaptively Choosing delta" (local): the global wavefront path to the current PoI gives a
subgoal ``lookahead_m`` ahead of the drone along the path; the potential field
(:func:`mavswarm.planning.potential.step`, reused as is) attracts to that subgoal and is
repelled by the obstacles in its field of view: the scenario's boxes, the cells of range
returns (OBSTACLE_DISTANCE) that the map does not already hold, and the neighbours from the
bus (one cell-sized box each). Its step, read as metres per second, is the desired velocity;
:func:`mavswarm.onboard.safety.safety_filter` then makes it safe (minimum separation from the
neighbours, clearance from the obstacles, both inflated by the estimate's uncertainty and the
bus latency).

Frames: everything is NED metres about the loop's common frame (the scenario's home). 2D
worlds plan north/east and hold the goal's down coordinate with a proportional climb rate;
3D worlds plan in all three axes.

The wavefront grid is inflated by ``obstacle_clearance_m`` and forbids corner cutting, so the
path agrees with the safety filter. A path is replanned when the goal changes or the drone
drifts more than ``replan_dist_m`` from it (pushed off by neighbours).

Pure apart from the random draws from ``rng`` (the field's stall/oscillation noise) and the
wavefront cache inside :class:`PlannerWorld` (one distance transform per goal cell).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Literal, cast

import numpy as np
import numpy.typing as npt

from mavswarm.onboard import safety
from mavswarm.planning import potential
from mavswarm.planning.costs import LossName
from mavswarm.planning.potential import PFConfig
from mavswarm.planning.wavefront import Grid, WavefrontPlanner, grid_from_boxes
from mavswarm.scenario import Scenario

FloatArray = npt.NDArray[np.float64]
CostName = Literal["adaptive-huber", "huber", "l1", "mse", "logcosh"]
COSTS: tuple[CostName, ...] = ("adaptive-huber", "huber", "l1", "mse", "logcosh")
PlannerName = Literal["potential", "navfield"]
PLANNERS: tuple[PlannerName, ...] = ("potential", "navfield")


@dataclass(frozen=True)
class LocalPlannerConfig:
    speed_m_s: float = 2.0  # cruise speed (the field's step per second)
    lookahead_m: float = 2.5  # subgoal distance along the wavefront path
    cost: CostName = "adaptive-huber"
    alpha: float = 1.0  # adaptive delta (the paper's best row, docs/planning.md)
    beta: float = 1.0
    huber_delta: float = 1.0  # fixed delta for cost="huber"
    fov_radius_m: float = 1.5  # half the edge of the field-of-view square/cube
    noise: float = 0.3  # field noise on stall/oscillation (m per step)
    repulsion_weight: float = 1.0
    repulsion_scale: float = 0.5  # repulsion factor on an oscillation
    min_separation_m: float = 1.5  # drone-drone (safety filter)
    obstacle_clearance_m: float = 0.6  # drone-obstacle (safety filter and wavefront inflation)
    grid_resolution_m: float = 0.5
    use_safety_filter: bool = True
    gamma_per_s: float = 2.0
    sigma_k: float = 1.0
    bus_latency_s: float = 0.2
    max_accel_m_s2: float = 3.0
    dt_s: float = 0.05  # control tick
    climb_gain_per_s: float = 1.0  # 2D worlds: vertical speed = gain * altitude error
    climb_max_m_s: float = 1.5
    replan_dist_m: float = 2.0
    approach_gain_per_s: float = 1.5  # speed <= gain * distance to the goal (no overshoot)
    # with range returns this tick, the filter keeps clear of the boxes the scan plane cuts
    # through those returns (truth-relative) rather than through the map inflated by sigma
    ranges_cover_map: bool = True
    # "potential": the paper's field on a wavefront subgoal (this module); "navfield": the
    # improved planner's descent of the wavefront navigation function (navfield.py)
    planner: PlannerName = "potential"
    # head-on deadlock breaker (the paper's field): when a neighbour nearby and the filter
    # stop a command, the same command turned this far to the right is filtered too, and a
    # turn taken is kept for this many ticks (a sidestep, not a flicker back into the block)
    deadlock_turn_rad: float = math.pi / 4
    deadlock_hold_ticks: int = 10
    # jam breaker (the paper's field): after ``detour_after_s`` without getting
    # ``detour_progress_m`` closer to the goal with neighbours close by, the wavefront plans
    # again with those neighbours as obstacles (discs of their separation distance plus
    # ``detour_margin_m``), and that route is flown to the goal (0: off)
    detour_after_s: float = 3.0
    detour_progress_m: float = 0.5
    detour_margin_m: float = 0.5

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise ValueError(
                f"LocalPlannerConfig.planner must be one of {list(PLANNERS)}, got {self.planner!r}"
            )
        if self.cost not in COSTS:
            raise ValueError(
                f"LocalPlannerConfig.cost must be one of {list(COSTS)}, got {self.cost!r}"
            )
        for name in (
            "speed_m_s",
            "lookahead_m",
            "fov_radius_m",
            "grid_resolution_m",
            "min_separation_m",
            "dt_s",
            "gamma_per_s",
            "huber_delta",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(
                    f"LocalPlannerConfig.{name} must be > 0, got {getattr(self, name)!r}"
                )
        if self.gamma_per_s * self.dt_s > 1.0:
            raise ValueError("LocalPlannerConfig: gamma_per_s * dt_s must be <= 1")
        if not 0.0 <= self.deadlock_turn_rad <= 0.5 * math.pi:
            raise ValueError(
                "LocalPlannerConfig.deadlock_turn_rad must lie in [0, pi/2] (0: off), got "
                f"{self.deadlock_turn_rad}"
            )
        for name in ("detour_after_s", "detour_progress_m", "detour_margin_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(
                    f"LocalPlannerConfig.{name} must be >= 0, got {getattr(self, name)!r}"
                )
        if self.deadlock_hold_ticks < 0:
            raise ValueError(
                "LocalPlannerConfig.deadlock_hold_ticks must be >= 0, got "
                f"{self.deadlock_hold_ticks}"
            )
        if not 0.0 < self.repulsion_scale < 1.0:
            raise ValueError(
                f"LocalPlannerConfig.repulsion_scale must lie in (0, 1), got {self.repulsion_scale}"
            )

    def safety_config(self) -> safety.SafetyConfig:
        return safety.SafetyConfig(
            min_separation_m=self.min_separation_m,
            obstacle_clearance_m=self.obstacle_clearance_m,
            gamma_per_s=self.gamma_per_s,
            sigma_k=self.sigma_k,
            latency_s=self.bus_latency_s,
            max_accel_m_s2=self.max_accel_m_s2,
            speed_max_m_s=max(self.speed_m_s, self.climb_max_m_s),
            dt_s=self.dt_s,
        )

    def pf_config(self, dims: int) -> PFConfig:
        adaptive = (self.alpha, self.beta) if self.cost == "adaptive-huber" else None
        loss: LossName = (
            "huber" if self.cost in ("adaptive-huber", "huber") else cast(LossName, self.cost)
        )
        return PFConfig(
            loss=loss,
            delta=self.huber_delta,
            adaptive=adaptive,
            dims=dims,
            fov_m=2.0 * self.fov_radius_m,
            lr=1.0,
            max_step_m=self.speed_m_s,
            step_norm="l2",
            rep_weight=self.repulsion_weight,
            obstacle_point="surface",
            drones_as_obstacles=False,
            stall_threshold_m=0.05 * self.speed_m_s,
            noise_m=self.noise,
            osc_tol_m=0.05,
            rep_scale=self.repulsion_scale,
            dt_s=1.0,
        )


@dataclass(frozen=True)
class Neighbour:
    sysid: int
    pos_ned_m: FloatArray  # (3,) in the loop's common NED frame
    vel_ned_m_s: FloatArray
    sigma_m: float  # its reported position sigma
    age_s: float  # since it was reported (receipt time)


@dataclass(frozen=True)
class PlannerInputs:
    pos_ned_m: FloatArray  # (3,) the estimator's position
    vel_ned_m_s: FloatArray
    pos_sigma_m: float
    goal_ned_m: FloatArray  # (3,) the current PoI (or home to return to)
    range_points_ned_m: FloatArray  # (K, 3) obstacle points from OBSTACLE_DISTANCE, world NED
    neighbours: tuple[Neighbour, ...] = ()
    # how long this tick's command will be held (the loop's recent tick interval): the
    # filter's "one held tick" margin covers this rather than ``dt_s`` when it is longer
    hold_s: float = 0.0


class PlannerWorld:
    """The known world in the loop's NED frame: obstacle boxes, area, the wavefront grid.

    ``PlannerWorld.from_scenario(s)`` for a scenario, ``PlannerWorld.empty()`` without one
    (no map: the subgoal is the goal itself; range returns and neighbours still count).
    """

    def __init__(
        self,
        dims: int,
        boxes_ned_m: FloatArray,
        area_min_ned_m: FloatArray | None,
        area_max_ned_m: FloatArray | None,
        cfg: LocalPlannerConfig,
    ) -> None:
        if dims not in (2, 3):
            raise ValueError(f"dims must be 2 or 3, got {dims}")
        self.dims = dims
        self.boxes_ned_m = np.asarray(boxes_ned_m, dtype=float).reshape(-1, 2, 3)
        self.boxes_m = np.ascontiguousarray(self.boxes_ned_m[:, :, :dims])
        # constant per world, for the per-tick queries
        self._lo_m = np.ascontiguousarray(self.boxes_m[:, 0])
        self._hi_m = np.ascontiguousarray(self.boxes_m[:, 1])
        self._top_down_m = np.ascontiguousarray(self.boxes_ned_m[:, 0, 2])
        self._bottom_down_m = np.ascontiguousarray(self.boxes_ned_m[:, 1, 2])
        self.resolution_m = cfg.grid_resolution_m
        self.wavefront: WavefrontPlanner | None = None
        self._centres: FloatArray | None = None  # the grid's cell centres (for detour)
        self.area_min_m = None if area_min_ned_m is None else np.asarray(area_min_ned_m)[:dims]
        self.area_max_m = None if area_max_ned_m is None else np.asarray(area_max_ned_m)[:dims]
        if self.area_min_m is not None and self.area_max_m is not None:
            lo, hi = self.area_min_m.tolist(), self.area_max_m.tolist()
            grid = grid_from_boxes(
                lo,
                hi,
                self.boxes_m,
                resolution_m=cfg.grid_resolution_m,
                dims=dims,
                inflate_m=cfg.obstacle_clearance_m,
            )
            self.wavefront = WavefrontPlanner(grid, corner_cutting=False)
            # the map without inflation: which range-return cells it already explains
            self._known = grid_from_boxes(
                lo,
                hi,
                self.boxes_m,
                resolution_m=cfg.grid_resolution_m,
                dims=dims,
                inflate_m=cfg.grid_resolution_m,
            )

    @classmethod
    def empty(cls, cfg: LocalPlannerConfig | None = None, dims: int = 2) -> PlannerWorld:
        return cls(dims, np.zeros((0, 2, 3)), None, None, cfg or LocalPlannerConfig())

    @classmethod
    def from_scenario(cls, s: Scenario, cfg: LocalPlannerConfig | None = None) -> PlannerWorld:
        """The scenario's boxes (columns by their bounding box) and area, in NED about home."""
        b = s.box_array()  # (K, 2, 3) north, east, alt
        ned = np.stack([b[:, 0, :].copy(), b[:, 1, :].copy()], axis=1)
        ned[:, 0, 2] = -b[:, 1, 2]
        ned[:, 1, 2] = -b[:, 0, 2]
        lo = np.array([s.area_min_m[0], s.area_min_m[1], -s.area_max_m[2]])
        hi = np.array([s.area_max_m[0], s.area_max_m[1], -s.area_min_m[2]])
        return cls(s.dims, ned, lo, hi, cfg or LocalPlannerConfig())

    def prepare(self, goals_ned_m: npt.ArrayLike) -> int:
        """Compute the wavefront field of every goal ((G, 3) NED, e.g. the scenario's PoI and
        the drones' homes) now, before flying, rather than on the first tick that targets it
        (3-26 ms each on the bench worlds); returns how many were new. Without a map: 0."""
        if self.wavefront is None:
            return 0
        g = np.asarray(goals_ned_m, dtype=float).reshape(-1, 3)[:, : self.dims]
        before = len(self.wavefront._cache)
        for goal in g:
            self.wavefront.field(goal)
        return len(self.wavefront._cache) - before

    def path(self, start_m: FloatArray, goal_m: FloatArray) -> FloatArray:
        """(L, dims) waypoints start -> goal along the wavefront (straight without a map or
        when the wavefront finds no way, e.g. a start inside an inflated cell)."""
        if self.wavefront is None:
            return np.stack([start_m, goal_m])
        return _path_on(self.wavefront, start_m, goal_m)

    def detour(
        self, start_m: FloatArray, goal_m: FloatArray, blockers_m: FloatArray, radius_m: FloatArray
    ) -> FloatArray | None:
        """A path like :meth:`path` on the map with discs (centres ``blockers_m`` (K, dims),
        radii ``radius_m`` (K,)) blocked as well: the way around neighbours that jam the
        usual one. None without a map, when a disc covers the goal, or when no way is left.
        One wavefront field of its own (a few ms; not cached)."""
        if self.wavefront is None or not len(blockers_m):
            return None
        g = self.wavefront.grid
        if self._centres is None:
            idx = np.indices(g.blocked.shape).reshape(self.dims, -1).T
            self._centres = g.center_of(idx).reshape(*g.blocked.shape, self.dims)
        c = self._centres
        blocked = g.blocked.copy()
        for q, r in zip(np.asarray(blockers_m)[:, : self.dims], np.asarray(radius_m), strict=True):
            d = c - q
            blocked |= np.einsum("...i,...i->...", d, d) <= r * r
        if blocked[tuple(g.cell_of(goal_m)[0])]:
            return None
        wf = WavefrontPlanner(Grid(blocked, g.origin_m, g.resolution_m), corner_cutting=False)
        if not (wf.field(goal_m)[0] > 0).any():
            return None  # the goal is walled in
        return _path_on(wf, start_m, goal_m)

    def nearest_points(
        self, pos_m: FloatArray, range_m: float, except_cut_at_down_m: float | None = None
    ) -> FloatArray:
        """(M, dims) nearest surface point of every box within ``range_m``; with
        ``except_cut_at_down_m``, not of the boxes that a horizontal scan at that depth cuts
        (0.5 m inside their top and bottom): a live range sensor measures those itself."""
        lo, hi = self._lo_m, self._hi_m
        if except_cut_at_down_m is not None and len(lo):
            keep = (self._top_down_m >= except_cut_at_down_m - 0.5) | (
                self._bottom_down_m <= except_cut_at_down_m + 0.5
            )  # not cut
            if not keep.all():
                lo, hi = lo[keep], hi[keep]
        if not len(lo):
            return np.zeros((0, self.dims))
        q = np.minimum(np.maximum(pos_m, lo), hi)  # np.clip(pos, lo, hi), without its wrapper
        dq = q - pos_m
        d = np.sqrt((dq * dq).sum(axis=1))
        return np.asarray(q[d <= range_m])

    def unknown_cells(self, points_m: FloatArray) -> FloatArray:
        """(C, 2, dims) cell-sized boxes of range returns in cells the map does not explain."""
        if not len(points_m):
            return np.zeros((0, 2, self.dims))
        r = self.resolution_m
        cells = np.floor(points_m * (1.0 / r)).astype(np.int64)
        if self.area_min_m is not None and self.area_max_m is not None:
            known = self._known
            idx = np.floor((cells * r + 0.5 * r - self.area_min_m) * (1.0 / r)).astype(np.int64)
            shape = np.asarray(known.blocked.shape)
            inside = np.all((idx >= 0) & (idx < shape), axis=1)
            hit = np.zeros(len(cells), dtype=bool)
            hit[inside] = known.blocked[tuple(idx[inside].T)]
            cells = cells[~hit]
            if not len(cells):
                return np.zeros((0, 2, self.dims))
        # de-duplicate on one integer key per cell (1-D unique is much cheaper than axis=0)
        key = cells[:, 0] * 1_000_003 + cells[:, 1]
        if self.dims == 3:
            key = key * 1_000_033 + cells[:, 2]
        _, first = np.unique(key, return_index=True)
        lo = cells[first] * r
        return np.stack([lo, lo + r], axis=1)


def _path_on(wf: WavefrontPlanner, start_m: FloatArray, goal_m: FloatArray) -> FloatArray:
    """(L, dims) waypoints start -> goal on ``wf``'s grid (see :meth:`PlannerWorld.path`)."""
    dims = wf.grid.dims
    plan = wf.plan(start_m, goal_m)
    via = np.zeros((0, dims))
    if not plan.reachable:
        # a start in an inflated cell (pushed there by a neighbour, or a spawn close to an
        # obstacle): leave through the nearest cell the wave reached
        dist, _ = wf.field(goal_m)
        free = np.argwhere(dist >= 0)
        if not len(free):
            return np.stack([start_m, goal_m])  # the goal's own cell is blocked
        centres = wf.grid.center_of(free)
        via = centres[np.argmin(np.sum((centres - start_m[None, :]) ** 2, axis=1))][None]
        plan = wf.plan(via[0], goal_m)
    if len(plan.waypoints_m) < 2:
        return np.vstack([start_m[None, :], via, goal_m[None, :]])
    mid = plan.waypoints_m[1:-1] if not len(via) else plan.waypoints_m[:-1]
    return np.vstack([start_m[None, :], mid, goal_m[None, :]])


_Segment = tuple[float, float, float, float, float, float, float, float, float]


@dataclass(frozen=True)
class PlannerState:
    goal_m: FloatArray | None = None  # (dims,) goal the path was planned to
    path_m: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))  # (L, dims)
    path_index: int = 0  # segment the drone is on (monotone along a path)
    pf: potential.PFState | None = None  # the field's oscillation memory
    # (the path array, its per-segment floats (see :func:`_segments`)), made once per path: a
    # cache, used only while its array *is* ``path_m`` (a state made with another path, e.g.
    # by ``dataclasses.replace``, rebuilds it)
    path_segments: tuple[FloatArray, tuple[_Segment, ...]] | None = field(
        default=None, repr=False, compare=False
    )
    # the head-on deadlock rule's sidestep in progress: how far it turns (multiples of
    # ``deadlock_turn_rad``) and for how many more ticks it is kept
    turn_k: int = 0
    turn_ticks_left: int = 0
    # the jam breaker: the least distance to the goal so far, for how long it has not
    # improved, and whether ``path_m`` is a detour round jamming neighbours
    best_goal_dist_m: float = math.inf
    stall_s: float = 0.0
    on_detour: bool = False


@dataclass(frozen=True)
class PlanInfo:
    subgoal_ned_m: FloatArray  # (dims,)
    v_desired_m_s: FloatArray  # (3,) the field's command, before the filter
    filtered: bool  # the safety filter changed the command
    feasible: bool  # the filter met every constraint
    delta: float  # Huber delta of this step
    replanned: bool
    n_constraints: int
    turned: bool  # the head-on deadlock rule turned the command (_break_deadlock)
    detour: bool  # this tick started a detour round jammed neighbours (_detour)


def _segments(path: FloatArray) -> tuple[_Segment, ...]:
    """Per segment of ``path`` (L, 2 or 3): its start and direction padded to 3D
    ``(ax, ay, az, ex, ey, ez)``, ``|e|^2``, ``sqrt(|e|^2)`` and ``math.dist`` of its ends (the
    two lengths :func:`_advance` uses, computed the same way)."""
    pts = path.tolist()
    out = []
    for a, c in itertools.pairwise(pts):
        a3 = (*a, 0.0) if len(a) == 2 else tuple(a)
        c3 = (*c, 0.0) if len(c) == 2 else tuple(c)
        e = [ci - ai for ai, ci in zip(a, c, strict=True)]
        ee = sum(x * x for x in e)
        out.append(
            (
                a3[0],
                a3[1],
                a3[2],
                c3[0] - a3[0],
                c3[1] - a3[1],
                c3[2] - a3[2],
                ee,
                math.sqrt(ee),
                math.dist(a, c),
            )
        )
    return tuple(out)


def _advance(
    path: FloatArray, idx: int, p: FloatArray, lookahead_m: float
) -> tuple[int, FloatArray, float]:
    """(segment the drone is on, the point ``lookahead_m`` past its projection on the path,
    the squared distance from the path).
    Only a few segments ahead of ``idx`` are searched, so progress is monotone along a path
    that passes near itself. Plain floats: a handful of 2-3 vectors, where numpy's per-call
    overhead would dominate. (The reference for :func:`_advance_segments`.)"""
    pts = path.tolist()
    q = p.tolist()
    n_seg = len(pts) - 1
    best = (math.inf, idx, 0.0, 0.0)  # (squared distance, segment, t, segment length)
    for k in range(idx, min(idx + 4, n_seg)):
        a, c = pts[k], pts[k + 1]
        e = [ci - ai for ai, ci in zip(a, c, strict=True)]
        ee = sum(x * x for x in e)
        t = 0.0
        if ee > 1e-24:
            t = min(
                max(sum((qi - ai) * ei for qi, ai, ei in zip(q, a, e, strict=True)) / ee, 0.0), 1.0
            )
        d2 = sum((ai + t * ei - qi) ** 2 for ai, ei, qi in zip(a, e, q, strict=True))
        if d2 < best[0]:
            best = (d2, k, t, math.sqrt(ee))
    off2, k, t, length = best
    remaining = lookahead_m + t * length
    j = k
    while True:
        a, c = pts[j], pts[j + 1]
        length = math.dist(a, c)
        if remaining <= length or j == n_seg - 1:
            frac = min(remaining / length, 1.0) if length > 1e-12 else 1.0
            return k, np.array([ai + frac * (ci - ai) for ai, ci in zip(a, c, strict=True)]), off2
        remaining -= length
        j += 1


def _advance_segments(
    segs: tuple[_Segment, ...], idx: int, q: list[float], dims: int, lookahead_m: float
) -> tuple[int, FloatArray, float]:
    """:func:`_advance` on the path's :func:`_segments` (the same arithmetic, so the same
    result to the last bit; ``q`` the position as floats)."""
    qx, qy = q[0], q[1]
    qz = q[2] if dims == 3 else 0.0
    n_seg = len(segs)
    best_d2, k, t, length = math.inf, idx, 0.0, 0.0
    for j in range(idx, min(idx + 4, n_seg)):
        ax, ay, az, ex, ey, ez, ee, sq, _ = segs[j]
        tj = 0.0
        if ee > 1e-24:
            tj = min(max(((qx - ax) * ex + (qy - ay) * ey + (qz - az) * ez) / ee, 0.0), 1.0)
        d2 = (ax + tj * ex - qx) ** 2 + (ay + tj * ey - qy) ** 2 + (az + tj * ez - qz) ** 2
        if d2 < best_d2:
            best_d2, k, t, length = d2, j, tj, sq
    remaining = lookahead_m + t * length
    j = k
    while True:
        ax, ay, az, ex, ey, ez, _, _, seg_len = segs[j]
        if remaining <= seg_len or j == n_seg - 1:
            f = min(remaining / seg_len, 1.0) if seg_len > 1e-12 else 1.0
            # a + f (c - a) with c - a = e
            sub = (
                [ax + f * ex, ay + f * ey, az + f * ez] if dims == 3 else [ax + f * ex, ay + f * ey]
            )
            return k, np.array(sub), best_d2
        remaining -= seg_len
        j += 1


_CONFIGS: dict[tuple[int, int], tuple[LocalPlannerConfig, PFConfig, safety.SafetyConfig]] = {}


def _configs(cfg: LocalPlannerConfig, dims: int) -> tuple[PFConfig, safety.SafetyConfig]:
    """The field's and the filter's configs, built and validated once per planner config
    (keyed by identity: hashing a 30-field dataclass every tick costs more than the lookup)."""
    hit = _CONFIGS.get((id(cfg), dims))
    if hit is None or hit[0] is not cfg:
        if len(_CONFIGS) > 64:
            _CONFIGS.clear()
        hit = (cfg, cfg.pf_config(dims), cfg.safety_config())
        _CONFIGS[(id(cfg), dims)] = hit
    return hit[1], hit[2]


def plan_step(
    st: PlannerState,
    inputs: PlannerInputs,
    world: PlannerWorld,
    cfg: LocalPlannerConfig,
    rng: np.random.Generator,
) -> tuple[PlannerState, FloatArray, PlanInfo]:
    """One control tick: the next state, the velocity command (3,) NED m/s after the safety
    filter (when ``cfg.use_safety_filter``), and what happened. This is the paper's field
    (``cfg.planner == "potential"``); :func:`mavswarm.onboard.navfield.plan` picks either
    planner by ``cfg.planner``."""
    dims = world.dims
    pf_cfg, sf_cfg = _configs(cfg, dims)
    sf_cfg = held_config(sf_cfg, inputs.hold_s)
    p3 = np.asarray(inputs.pos_ned_m, dtype=float).reshape(3)
    g3 = np.asarray(inputs.goal_ned_m, dtype=float).reshape(3)
    p, g = p3[:dims], g3[:dims]
    replanned = False
    path, idx, cache = st.path_m, st.path_index, st.path_segments
    p_list = p.tolist()
    # this tick's length (the loop's recent interval when it is longer than dt_s)
    tick_s = inputs.hold_s if cfg.dt_s < inputs.hold_s < math.inf else cfg.dt_s
    best, stall_s, on_detour = st.best_goal_dist_m, st.stall_s, st.on_detour
    if st.goal_m is None or len(path) < 2 or st.goal_m.tolist() != g.tolist():
        path, idx, replanned = world.path(p, g), 0, True
        segs = _segments(path)
        best, stall_s, on_detour = math.inf, 0.0, False
    else:
        segs = cache[1] if cache is not None and cache[0] is path else _segments(path)
    idx, sub, off2 = _advance_segments(segs, idx, p_list, dims, cfg.lookahead_m)
    if not replanned and off2 > cfg.replan_dist_m**2:  # pushed off the path: plan again
        # (off a detour: round the neighbours that are close now, if any, else as usual)
        det = _detour(p, g, inputs, world, cfg) if on_detour else None
        path, replanned, on_detour = (
            (world.path(p, g) if det is None else det),
            True,
            det is not None,
        )
        segs = _segments(path)
        idx, sub, _ = _advance_segments(segs, 0, p_list, dims, cfg.lookahead_m)
    # the jam breaker (see LocalPlannerConfig.detour_after_s and _detour)
    gl_ = g.tolist()
    dist_goal = math.sqrt(sum((gl_[i] - p_list[i]) ** 2 for i in range(dims)))
    if dist_goal < best - cfg.detour_progress_m:
        best, stall_s = dist_goal, 0.0
    else:
        stall_s += tick_s
    detoured = False
    if 0.0 < cfg.detour_after_s <= stall_s and inputs.neighbours:
        det = _detour(p, g, inputs, world, cfg)
        if det is not None:
            path, replanned, detoured, on_detour = det, True, True, True
            segs = _segments(path)
            idx, sub, _ = _advance_segments(segs, 0, p_list, dims, cfg.lookahead_m)
        best, stall_s = dist_goal, 0.0  # another try only after another stall

    # the paper's field towards the subgoal: map boxes, unexplained range cells, neighbours
    rp = np.asarray(inputs.range_points_ned_m, dtype=float).reshape(-1, 3)[:, :dims]
    # returns that can matter: inside the field of view (plus a cell) for the field, within
    # the distance where a barrier row can bind at full speed for the filter
    extra = _EMPTY_BOXES[dims]
    if len(rp):
        r_bind = _binding_radius_m(sf_cfg, 0.0)
        dr = rp - p[None, :]
        d2 = np.einsum("ij,ij->i", dr, dr)
        near = d2 <= r_bind**2
        if not near.all():
            rp, d2 = rp[near], d2[near]
        in_view = math.sqrt(dims) * cfg.fov_radius_m + cfg.grid_resolution_m
        view = d2 <= in_view**2
        if view.any():
            extra = world.unknown_cells(rp[view])
    nbs = inputs.neighbours
    if nbs:
        # (N, 2, 3) by one concatenation of the (3,) vectors (np.array on a list of tuples of
        # arrays walks them as nested sequences, ~4x slower), the scalars from float lists
        vecs = []
        for n in nbs:
            vecs.append(n.pos_ned_m)
            vecs.append(n.vel_ned_m_s)
        pv = np.concatenate(vecs, dtype=float).reshape(len(nbs), 2, 3)
        nb_pos, nb_vel = pv[:, 0, :dims], pv[:, 1, :dims]
        nb_sigma = np.array([n.sigma_m for n in nbs], dtype=float)
        nb_age = np.array([n.age_s for n in nbs], dtype=float)
        # one cell-sized box each: centre -/+ half a cell
        half = 0.5 * cfg.grid_resolution_m * _CORNERS[dims]
        boxes = np.concatenate([world.boxes_m, extra, nb_pos[:, None, :] + half])
    else:
        nb_pos = nb_vel = _EMPTY[dims]
        nb_sigma = nb_age = _EMPTY[1][:, 0]
        boxes = np.concatenate([world.boxes_m, extra]) if len(extra) else world.boxes_m
    # (``extra`` and the neighbours' boxes are what this tick adds to the map's boxes)
    prev = st.pf
    pf_state = (
        potential.init_state(p[None, :], pf_cfg)
        if prev is None
        else potential.PFState(
            p[None, :],
            prev.prev_m,
            prev.prev2_m,
            prev.goal_m,
            prev.rep_factor,
            prev.velocity_m_s,
            prev.delta,
            prev.stalled,
            prev.oscillating,
        )
    )
    pf_new = potential.step_one(pf_state, sub, boxes, pf_cfg, rng)
    # slow down on the final approach (the field's step is bounded, not proportional)
    vd = pf_new.velocity_m_s[0].tolist()
    pl_, gl = p3.tolist(), g3.tolist()
    cap = cfg.approach_gain_per_s * math.sqrt(sum((gl[i] - pl_[i]) ** 2 for i in range(dims)))
    speed = math.sqrt(sum(v * v for v in vd))
    if speed > cap:
        vd = [v * (cap / speed) for v in vd]
    if dims == 2:
        vd.append(
            min(max(cfg.climb_gain_per_s * (gl[2] - pl_[2]), -cfg.climb_max_m_s), cfg.climb_max_m_s)
        )
    v_des = np.array(vd)
    filtered, feasible, m, turned = False, True, 0, False
    turn_k, turn_left = 0, 0
    if not cfg.use_safety_filter:
        out = v_des.copy()
    else:
        A, b = filter_rows(
            p, float(p3[2]), inputs, rp, (nb_pos, nb_vel, nb_sigma, nb_age), world, cfg, sf_cfg
        )
        v_safe, feasible, m = safety.project(
            v_des[:dims], A, b, sf_cfg.speed_max_m_s, sf_cfg.max_active
        )
        if cfg.deadlock_turn_rad > 0.0 and len(nb_pos):
            before = v_safe
            (v_safe, feasible, m), turn_k = _break_deadlock(
                v_des[:dims],
                (v_safe, feasible, m),
                (A, b),
                p,
                inputs.pos_sigma_m,
                (nb_pos, nb_sigma),
                cfg,
                sf_cfg,
                (st.turn_k, st.turn_ticks_left),
            )
            turned = v_safe is not before
            if turned:
                keep = st.turn_ticks_left - 1 if turn_k == st.turn_k else 0
                turn_left = keep if keep > 0 else cfg.deadlock_hold_ticks
        vs = v_safe.tolist()
        filtered = max(abs(a - c) for a, c in zip(vs, vd, strict=False)) > 1e-9
        out = np.array(vs + vd[dims:])
    new = PlannerState(
        g.copy(),
        path,
        idx,
        pf_new,
        (path, segs),
        turn_k,
        turn_left,
        best_goal_dist_m=best,
        stall_s=stall_s,
        on_detour=on_detour,
    )
    info = PlanInfo(
        sub, v_des, filtered, feasible, float(pf_new.delta[0]), replanned, m, turned, detoured
    )
    return new, out, info


_EMPTY = {1: np.zeros((0, 1)), 2: np.zeros((0, 2)), 3: np.zeros((0, 3))}
_EMPTY_BOXES = {2: np.zeros((0, 2, 2)), 3: np.zeros((0, 2, 3))}
_CORNERS = {d: np.array([[-1.0] * d, [1.0] * d]) for d in (2, 3)}  # (2, dims): min, max
for _a in (*_EMPTY.values(), *_EMPTY_BOXES.values(), *_CORNERS.values()):
    _a.setflags(write=False)


def filter_velocity(
    v_des_m_s: FloatArray,
    p: FloatArray,
    down_m: float,
    inputs: PlannerInputs,
    range_pts_m: FloatArray,
    nbs: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    world: PlannerWorld,
    cfg: LocalPlannerConfig,
    sf_cfg: safety.SafetyConfig,
) -> tuple[FloatArray, bool, int]:
    """The safety filter on a desired velocity (dims,), as both planners call it: the rows of
    :func:`filter_rows`, then ``safety.project``'s (velocity, feasible, constraints)."""
    A, b = filter_rows(p, down_m, inputs, range_pts_m, nbs, world, cfg, sf_cfg)
    return safety.project(v_des_m_s, A, b, sf_cfg.speed_max_m_s, sf_cfg.max_active)


def filter_rows(
    p: FloatArray,
    down_m: float,
    inputs: PlannerInputs,
    range_pts_m: FloatArray,
    nbs: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    world: PlannerWorld,
    cfg: LocalPlannerConfig,
    sf_cfg: safety.SafetyConfig,
) -> tuple[FloatArray, FloatArray]:
    """The safety filter's half-spaces ``A v >= b`` at ``p``: the map's box points within
    binding range (sigma-inflated) and this tick's range returns (truth-relative, sigma 0),
    the neighbours ``nbs`` = (positions, velocities, sigmas, ages). They do not depend on the
    desired velocity: one set serves every candidate command of a tick."""
    # a live scan (any returns this tick) measures the boxes it cuts from the true vehicle:
    # their map points, inflated by the position sigma, would only add a stricter copy
    live = cfg.ranges_cover_map and len(inputs.range_points_ned_m) > 0
    map_pts = world.nearest_points(
        p, _binding_radius_m(sf_cfg, inputs.pos_sigma_m), down_m if live else None
    )
    sig = np.full(len(map_pts) + len(range_pts_m), inputs.pos_sigma_m)
    if len(range_pts_m):
        pts = np.concatenate([map_pts, range_pts_m])
        sig[len(map_pts) :] = 0.0
    else:
        pts = map_pts
    nb_pos, nb_vel, nb_sigma, nb_age = nbs
    return safety.constraints(
        p, inputs.pos_sigma_m, nb_pos, nb_vel, nb_sigma, nb_age, pts, sig, sf_cfg
    )


def _detour(
    p: FloatArray,
    g: FloatArray,
    inputs: PlannerInputs,
    world: PlannerWorld,
    cfg: LocalPlannerConfig,
) -> FloatArray | None:
    """The jam breaker's route: the wavefront path to ``g`` around the neighbours that are
    close (within their separation distance plus 2 m), each blocked as a disc of that
    distance plus ``detour_margin_m``; None when there is none or no way around them.

    Three drones can jam where two box faces narrow the way (the 4-drone bench: one flying
    north-east between two boxes, two coming back west through the same gap, each filter
    holding off the others for 25 s). The head-on rule turns the command by at most 90
    degrees, which leads nowhere there; the way out is another route (round the far side
    of a box), which only the global planner can find, once it knows where the neighbours
    stand. A drone inside a disc leaves through the nearest free cell first. The safety
    filter still judges every command, so this changes where a drone tries to go, never the
    separation it keeps. Each jammed drone decides for itself from the same bus poses."""
    dims = world.dims
    sep0 = cfg.min_separation_m + cfg.sigma_k * inputs.pos_sigma_m
    pts, radii = [], []
    pl_ = p.tolist()
    for n in inputs.neighbours:
        q = n.pos_ned_m.tolist()[:dims]
        d = math.sqrt(sum((q[i] - pl_[i]) ** 2 for i in range(dims)))
        sep = sep0 + cfg.sigma_k * n.sigma_m
        if d <= sep + 2.0:
            pts.append(q)
            radii.append(sep + cfg.detour_margin_m)
    if not pts:
        return None
    return world.detour(p, g, np.array(pts), np.array(radii))


def _turn_right(v: FloatArray, angle_rad: float) -> FloatArray:
    """``v`` with its north/east part turned clockwise seen from above (north -> east)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    out = v.copy()
    out[0], out[1] = c * v[0] - s * v[1], s * v[0] + c * v[1]
    return out


def _break_deadlock(
    v_des_m_s: FloatArray,
    filtered: tuple[FloatArray, bool, int],
    rows: tuple[FloatArray, FloatArray],
    p: FloatArray,
    sigma_m: float,
    nbs: tuple[FloatArray, FloatArray],
    cfg: LocalPlannerConfig,
    sf_cfg: safety.SafetyConfig,
    turning: tuple[int, int] = (0, 0),
) -> tuple[tuple[FloatArray, bool, int], int]:
    """The right-hand rule for reciprocal barriers' head-on deadlock; returns the filter's
    result to fly and the turn taken (0: none, k: ``k * deadlock_turn_rad``).

    Two drones that want to pass through each other's place (one flying to a PoI, the other
    coming back along the same row; two crossing along an obstacle's face) meet their
    separation rows head on: each filter takes out the approaching part, both hover, and the
    paper's field, pointing straight through, never turns them (a 32-drone flight had a pair
    hover like that for 250 s, a 4-drone flight a pair squeezed along a box for 200 s). This
    is the symmetric deadlock that Wang, Ames & Egerstedt (2017) note for such barriers,
    broken by a perturbation of the command. Here, when the filter left less than a quarter
    of the desired horizontal speed and a neighbour is close (within its row's distance plus
    3 m), the desired command is also filtered turned ``deadlock_turn_rad`` and twice that to
    the right (the same rows, projected again); the first that keeps half the desired speed is
    flown, else the fastest. A turn
    in progress (``turning`` = (k, ticks left), from :class:`PlannerState`) is tried first
    and kept while it moves the drone, so the sidestep is flown for ``deadlock_hold_ticks``
    rather than flickering back into the block on the next tick. Every candidate is the
    filter's output, so the separation and clearance guarantees are those of
    :func:`filter_velocity`; and as both drones turn right, they sidestep to opposite sides
    and pass."""
    v_safe = filtered[0]
    want = math.hypot(float(v_des_m_s[0]), float(v_des_m_s[1]))
    got = math.hypot(float(v_safe[0]), float(v_safe[1]))
    k_now, left = turning
    if want < 0.3 or (got >= 0.25 * want and left <= 0):
        return filtered, 0
    nb_pos, nb_sigma = nbs
    dn = nb_pos[:, :2] - p[None, :2]
    dist = np.sqrt(np.einsum("ij,ij->i", dn, dn))
    reach = sf_cfg.min_separation_m + sf_cfg.sigma_k * (sigma_m + nb_sigma) + 3.0
    if not (dist <= reach).any():
        return filtered, 0
    order = [k_now] if left > 0 and k_now > 0 else []
    order += [k for k in (1, 2) if k not in order]
    # blocked: any faster candidate; a turn kept while the way is open: one at least as
    # fast as the block threshold (else the untouched command)
    best, best_k, best_speed = filtered, 0, got if got < 0.25 * want else 0.25 * want
    for k in order:
        cand = safety.project(
            _turn_right(v_des_m_s, k * cfg.deadlock_turn_rad),
            *rows,
            sf_cfg.speed_max_m_s,
            sf_cfg.max_active,
        )
        speed = math.hypot(float(cand[0][0]), float(cand[0][1]))
        if speed > best_speed + 1e-6:
            best, best_k, best_speed = cand, k, speed
        if speed >= 0.5 * want:
            break
    if best_k == 0 and got >= 0.25 * want:
        return filtered, 0  # the turn in progress stopped helping and the way is open
    return best, best_k


def held_config(c: safety.SafetyConfig, hold_s: float) -> safety.SafetyConfig:
    """The filter's settings for a command held ``hold_s`` (when longer than ``c.dt_s``): a
    loop that falls behind (a busy process) keeps its command longer than one tick, and the
    margin must cover the distance flown meanwhile."""
    if hold_s > c.dt_s and math.isfinite(hold_s):
        return _held(c, float(hold_s))
    return c


@functools.lru_cache(maxsize=64)
def _held(c: safety.SafetyConfig, hold_s: float) -> safety.SafetyConfig:
    """``c`` with ``dt_s = hold_s``, made once per (config, hold): the hold is a recent tick
    interval in whole milliseconds of vehicle time, so a few values recur every tick, and
    ``dataclasses.replace`` cost ~20 us per call."""
    return replace(c, dt_s=hold_s)


def _binding_radius_m(c: safety.SafetyConfig, sigma_m: float) -> float:
    """Beyond this distance an obstacle row ``2 r.v >= -gamma (|r|^2 - C^2)`` is slack for
    every ``|v| <= speed_max`` (solve ``2 |r| v = gamma (|r|^2 - C^2)`` for ``|r|``)."""
    clear = c.obstacle_clearance_m + c.sigma_k * sigma_m + c.speed_max_m_s * c.dt_s
    a = c.speed_max_m_s / c.gamma_per_s
    return a + math.sqrt(a * a + clear * clear) + 1e-6


def speed_limit_m_s(cfg: LocalPlannerConfig) -> float:
    """The largest command :func:`plan_step` returns (for the loop's sanity checks)."""
    return math.hypot(cfg.speed_m_s, cfg.climb_max_m_s)
