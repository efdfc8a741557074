"""Onboard "improved" planner: one drone's step on the wavefront navigation function, with a
distance barrier, a stall breaker and the safety filter.

What it implements: the per-vehicle, decentralised form of our improved planner
(:mod:`mavswarm.planning.improved`, ``docs/planning.md``). That planner moves all drones at
once on a lattice and reserves their moves in index order, which a vehicle on its own cannot
do. Here each vehicle keeps the two fixes of the paper's field and replaces the reservation
by the safety filter every vehicle already runs:

1. **Attraction without local minima.** The attraction is the descent direction of a
   navigation function (Rimon & Koditschek, "Exact robot navigation using artificial
   potential functions", IEEE T-RA 8(5), 1992): the wavefront distance transform to the goal
   (``WavefrontPlanner.field``, on the map inflated by the obstacle clearance, without corner
   cutting), which on the lattice is a discrete navigation function: every reached cell but
   the goal's has a lower neighbour (Latombe, "Robot Motion Planning", 1991, ch. 7, the
   wavefront as a numerical navigation function). In continuous coordinates the cell values
   are interpolated (bilinear/trilinear between cell centres); the corners that are blocked,
   never reached or outside the lattice take one step more than the highest reached corner,
   so the interpolation rises towards them. Where the interpolated gradient is nearly flat
   (ridges and plateaus of the 8-/26-connected distance) the drone heads for the centre of
   its cell's next hop, which is strictly lower; inside a blocked cell (pushed there, or a
   spawn in the inflation) it heads for the nearest reached cell around it. When the straight
   segment to the goal crosses only reached cells, with ``los_margin_cells`` of reached cells
   around it (not needed within ``los_thin_within_m`` of the goal), the drone flies it
   straight (its remaining segment stays clear, so this cannot cycle), which is shorter than
   the 8-connected field's axis-then-diagonal descent. Without a map (or with the goal in a
   blocked cell) the field is the Euclidean distance.
2. **Distance barrier.** Neighbours within ``neighbour_barrier_range_m``, range returns the
   map does not explain within ``obstacle_barrier_range_m`` and the map boxes' nearest points
   within ``map_barrier_range_m`` add ``gain (1/rho - 1/range)^2`` (``rho`` the distance), as
   :mod:`mavswarm.planning.improved` does between drones; its gradient is unbounded at
   contact and capped here. (The field runs along the inflated map's edge: the map term and
   the straight line's margin leave room for the estimate's error.) The neighbours' push is
   turned by ``neighbour_swirl_rad`` to the right (seen from above), so two drones meeting
   head-on both give way to their right instead of braking against each other.
3. **Stall breaker** (the improved planner's deadlock breaking): without
   ``progress_m`` of progress along the field for ``stall_s``, the attraction is turned by
   ``escape_angle_rad`` in the horizontal plane for ``escape_s``, to the right first and to
   alternating sides after that. Unknown obstacles (range returns only) and other drones are
   not in the field, so they can still trap a drone for a while; this gets it out.
4. The final-approach speed cap and the 2D climb of :func:`mavswarm.onboard.planner.plan_step`,
   then the **same safety filter** (``safety.constraints`` and ``safety.project`` on the
   map's surface points, the range returns and the neighbours, as ``plan_step`` builds them).

:func:`step` is pure apart from the wavefront cache in the :class:`PlannerWorld`; ``rng`` is
taken for the common signature and not drawn from. ``LocalPlannerConfig(planner="navfield")``
makes :func:`mavswarm.onboard.planner.plan_step` call it (``mavswarm fly --planner navfield``).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mavswarm.onboard import safety
from mavswarm.onboard.planner import (
    FloatArray,
    LocalPlannerConfig,
    PlanInfo,
    PlannerInputs,
    PlannerState,
    PlannerWorld,
    _binding_radius_m,
    filter_velocity,
    held_config,
    plan_step,
)
from mavswarm.planning.wavefront import Grid

IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class NavFieldConfig:
    # barrier U = gain * (1/rho - 1/range)^2 in metres of field (gain in m^3): its gradient
    # is in units of the attraction's (1 = a full-speed push)
    neighbour_barrier_gain_m3: float = 6.0
    neighbour_barrier_range_m: float = 4.0
    neighbour_swirl_rad: float = 0.5  # the neighbours' push turned this far to the right
    obstacle_barrier_gain_m3: float = 1.0
    obstacle_barrier_range_m: float = 2.0
    # the map's boxes too: the field runs along the inflated map's edge (``obstacle_clearance_m``
    # from the boxes), with no margin for the estimate's error
    map_barrier_gain_m3: float = 1.0
    map_barrier_range_m: float = 2.0
    barrier_max: float = 4.0  # cap on one barrier's gradient (the filter does the rest)
    flat_gradient_per_cell: float = 0.25  # below this field slope per cell: follow the hop
    los_step_cells: float = 0.25  # straight-line check: one sample per this many cells
    # ... and this many cells around each sample reached too (a margin from the inflated map
    # for the estimate's error), except within ``los_thin_within_m`` of the goal
    los_margin_cells: int = 1
    los_thin_within_m: float = 2.0
    recover_window_cells: int = 4  # inside a blocked cell: search this far for a reached one
    progress_m: float = 0.3
    stall_s: float = 2.0
    escape_s: float = 1.5
    escape_angle_rad: float = 0.5 * math.pi

    def __post_init__(self) -> None:
        for name in (
            "neighbour_barrier_range_m",
            "obstacle_barrier_range_m",
            "map_barrier_range_m",
            "barrier_max",
            "los_step_cells",
            "stall_s",
            "escape_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"NavFieldConfig.{name} must be > 0, got {getattr(self, name)}")
        if (
            min(
                self.neighbour_barrier_gain_m3,
                self.obstacle_barrier_gain_m3,
                self.map_barrier_gain_m3,
            )
            < 0
        ):
            raise ValueError("NavFieldConfig: barrier gains must be >= 0")
        if not 0.0 <= self.neighbour_swirl_rad < 0.5 * math.pi:
            raise ValueError(
                "NavFieldConfig.neighbour_swirl_rad must lie in [0, pi/2) (the push must keep "
                f"a part away from the neighbour), got {self.neighbour_swirl_rad}"
            )


DEFAULT = NavFieldConfig()


@dataclass(frozen=True)
class NavState(PlannerState):
    """:class:`PlannerState` (so the loop holds it unchanged) plus the stall breaker's memory;
    ``goal_m`` is the goal of the leg. Any other :class:`PlannerState` starts a new leg."""

    best_m: float = math.inf  # lowest field value reached on this leg
    since_progress: int = 0  # ticks since ``best_m`` last dropped by ``progress_m``
    escape_left: int = 0  # ticks of escape manoeuvre left
    escape_sign: float = 1.0  # +1: turn right (seen from above), -1: left
    stalls: int = 0  # escapes started on this leg


@dataclass(frozen=True)
class NavInfo(PlanInfo):
    """:class:`PlanInfo` (``subgoal_ned_m``: where the attraction points, one lookahead
    ahead; ``delta``: NaN, no Huber here) plus what the attraction did."""

    mode: str  # "direct", "gradient", "hop", "recover" or "free" (no map)
    value_m: float  # the navigation function here (metres along the lattice)
    escaping: bool


_OFFSETS = {d: tuple(itertools.product((0, 1), repeat=d)) for d in (2, 3)}
_SAFETY: dict[int, tuple[LocalPlannerConfig, safety.SafetyConfig]] = {}


def _safety_config(cfg: LocalPlannerConfig) -> safety.SafetyConfig:
    hit = _SAFETY.get(id(cfg))
    if hit is None or hit[0] is not cfg:
        if len(_SAFETY) > 64:
            _SAFETY.clear()
        hit = (cfg, cfg.safety_config())
        _SAFETY[id(cfg)] = hit
    return hit[1]


def _unit(v: list[float]) -> tuple[list[float], float]:
    n = math.sqrt(sum(x * x for x in v))
    return ([x / n for x in v] if n > 1e-12 else [0.0] * len(v)), n


def _turn(v: list[float], angle_rad: float) -> list[float]:
    """``v`` turned by ``angle_rad`` about the down axis (positive: clockwise seen from above,
    i.e. from north towards east); a 3D vector keeps its down part."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    out = [c * v[0] - s * v[1], s * v[0] + c * v[1]]
    return out + v[2:]


def _cell(
    x: list[float], origin: tuple[float, ...], res: float, shape: tuple[int, ...]
) -> tuple[int, ...]:
    """``Grid.cell_of`` of one point, on floats (clipped into the lattice)."""
    return tuple(
        min(max(math.floor((a - o) / res + 1e-9), 0), n - 1)
        for a, o, n in zip(x, origin, shape, strict=True)
    )


def _line_clear(
    dist: IntArray,
    origin: FloatArray,
    res: float,
    p: FloatArray,
    g: FloatArray,
    step_cells: float,
    margin_cells: int,
) -> bool:
    """Every sample of the segment p -> g (one per ``step_cells`` cells) lies in a reached
    cell of ``dist``, and so do the cells up to ``margin_cells`` around it (those clipped into
    the lattice; the samples themselves must lie inside it)."""
    length = float(np.sqrt(((g - p) ** 2).sum()))
    n = max(2, math.ceil(length / (step_cells * res)) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    idx = np.floor((p + t * (g - p) - origin) * (1.0 / res)).astype(np.int64)
    shape = np.asarray(dist.shape)
    if (idx < 0).any() or (idx >= shape).any():
        return False
    if margin_cells > 0:
        off = _MARGINS.get((len(shape), margin_cells))
        if off is None:
            rng_ = range(-margin_cells, margin_cells + 1)
            off = _MARGINS[(len(shape), margin_cells)] = np.array(
                list(itertools.product(rng_, repeat=len(shape))), dtype=np.int64
            )
        idx = np.clip((idx[:, None, :] + off[None, :, :]).reshape(-1, len(shape)), 0, shape - 1)
    return bool((dist[tuple(idx.T)] >= 0).all())


_MARGINS: dict[tuple[int, int], IntArray] = {}


def attraction(
    world: PlannerWorld, p: FloatArray, g: FloatArray, nav: NavFieldConfig = DEFAULT
) -> tuple[list[float], float, str]:
    """(unit descent direction (dims,), field value in metres, mode) at ``p`` towards ``g``
    (both (dims,)); see the module docstring for the modes."""
    pl_, gl = p.tolist(), g.tolist()
    dims = len(pl_)
    to_goal = [b - a for a, b in zip(pl_, gl, strict=True)]
    direct, d_goal = _unit(to_goal)
    wf = world.wavefront
    if wf is None:
        return direct, d_goal, "free"
    dist, hop = wf.field(g)
    grid = wf.grid
    res = grid.resolution_m
    origin = grid.origin_m
    shape = dist.shape
    gcell = _cell(gl, origin, res, shape)
    if dist[gcell] < 0:  # the goal's own cell is blocked: no field to descend
        return direct, d_goal, "free"

    # the interpolated field and its gradient, between the centres of the 2^dims cells around p
    u = [(pl_[k] - origin[k]) / res - 0.5 for k in range(dims)]
    i0 = [math.floor(x) for x in u]
    f = [x - i for x, i in zip(u, i0, strict=True)]
    raw: list[float | None] = []
    for off in _OFFSETS[dims]:
        idx = tuple(i0[k] + off[k] for k in range(dims))
        v = None
        if all(0 <= idx[k] < shape[k] for k in range(dims)):
            d = int(dist[idx])
            v = float(d) if d >= 0 else None
        raw.append(v)
    valid = [v for v in raw if v is not None]
    if not valid:
        return _recover(dist, grid, p, direct, d_goal, nav)
    fill = max(valid) + 1.0
    vals = [fill if v is None else v for v in raw]
    value = 0.0
    grad = [0.0] * dims
    for v, off in zip(vals, _OFFSETS[dims], strict=True):
        w = [f[k] if off[k] else 1.0 - f[k] for k in range(dims)]
        value += v * math.prod(w)
        for k in range(dims):
            others = math.prod(w[j] for j in range(dims) if j != k)
            grad[k] += v * (1.0 if off[k] else -1.0) * others
    value_m = value * res
    # straight to the goal while the segment crosses reached cells only
    o = np.asarray(origin)
    margin = nav.los_margin_cells if d_goal > nav.los_thin_within_m else 0
    if _line_clear(dist, o, res, p, g, nav.los_step_cells, margin):
        return direct, value_m, "direct"
    descent, slope = _unit([-x for x in grad])  # slope in steps per cell
    if slope >= nav.flat_gradient_per_cell:
        return descent, value_m, "gradient"
    # a ridge or plateau: the next hop of p's cell is strictly lower
    cell = _cell(pl_, origin, res, shape)
    if dist[cell] < 0:
        return _recover(dist, grid, p, direct, d_goal, nav)
    if dist[cell] == 0:
        return direct, value_m, "hop"
    nxt = np.unravel_index(int(hop[cell]), shape)
    centre = grid.center_of(np.array(nxt))[0].tolist()
    to_hop, n = _unit([c - a for a, c in zip(pl_, centre, strict=True)])
    return (to_hop if n > 1e-9 else descent), value_m, "hop"


def _recover(
    dist: IntArray,
    grid: Grid,
    p: FloatArray,
    direct: list[float],
    d_goal: float,
    nav: NavFieldConfig,
) -> tuple[list[float], float, str]:
    """p is among blocked/unreached cells: head for the nearest reached cell centre within
    ``recover_window_cells`` (ties: the lower value); none: straight to the goal."""
    dims = len(dist.shape)
    c = grid.cell_of(p)[0]
    r = nav.recover_window_cells
    lo = np.maximum(c - r, 0)
    hi = np.minimum(c + r + 1, np.asarray(dist.shape))
    win = dist[tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))]
    free = np.argwhere(win >= 0)
    if not len(free):
        return direct, d_goal, "recover"
    cells = free + lo[None, :]
    centres = grid.center_of(cells)
    d2 = ((centres - p[None, :dims]) ** 2).sum(axis=1)
    vals = win[tuple(free.T)].astype(float)
    k = int(np.argmin(d2 + 1e-6 * vals))
    to, n = _unit((centres[k] - p).tolist())
    value_m = float(vals[k]) * grid.resolution_m + math.sqrt(float(d2[k]))
    return (to if n > 1e-9 else direct), value_m, "recover"


def _barrier(
    p: list[float], q: list[float], gain: float, range_m: float, cap: float
) -> list[float] | None:
    """The barrier's push (minus its gradient) at ``p`` from the point ``q``, or None."""
    d = [a - b for a, b in zip(p, q, strict=True)]
    rho = math.sqrt(sum(x * x for x in d))
    if rho >= range_m or gain <= 0:
        return None
    rho = max(rho, 1e-3)
    mag = min(2.0 * gain * (1.0 / rho - 1.0 / range_m) / (rho * rho), cap)
    return [x * (mag / rho) for x in d]


def plan(
    st: PlannerState,
    inputs: PlannerInputs,
    world: PlannerWorld,
    cfg: LocalPlannerConfig,
    rng: np.random.Generator,
) -> tuple[PlannerState, FloatArray, PlanInfo]:
    """One control tick of the planner ``cfg.planner`` names: this module's :func:`step` for
    ``"navfield"``, the paper's field (:func:`mavswarm.onboard.planner.plan_step`) otherwise.
    (The choice lives here, not in ``planner.py``, so that neither module imports the other
    both ways.)"""
    if cfg.planner == "navfield":
        return step(st, inputs, world, cfg, rng)
    return plan_step(st, inputs, world, cfg, rng)


def step(
    st: PlannerState,
    inputs: PlannerInputs,
    world: PlannerWorld,
    cfg: LocalPlannerConfig,
    rng: np.random.Generator | None = None,
    nav: NavFieldConfig | None = None,
) -> tuple[NavState, FloatArray, NavInfo]:
    """One control tick: the next state, the velocity command (3,) NED m/s after the safety
    filter (when ``cfg.use_safety_filter``), and what happened (see the module docstring).
    ``nav``: the planner's own settings (default :data:`DEFAULT`)."""
    del rng  # deterministic: the stall breaker turns, it does not draw
    nav = DEFAULT if nav is None else nav
    dims = world.dims
    sf_cfg = held_config(_safety_config(cfg), inputs.hold_s)
    p3 = np.asarray(inputs.pos_ned_m, dtype=float).reshape(3)
    g3 = np.asarray(inputs.goal_ned_m, dtype=float).reshape(3)
    p, g = p3[:dims], g3[:dims]
    pl_ = p.tolist()

    # the leg's stall-breaker memory (a new goal, or a state of the potential planner: new leg)
    if isinstance(st, NavState) and st.goal_m is not None and st.goal_m.tolist() == g.tolist():
        best, since, left, sign, stalls = (
            st.best_m,
            st.since_progress,
            st.escape_left,
            st.escape_sign,
            st.stalls,
        )
    else:
        best, since, left, sign, stalls = math.inf, 0, 0, 1.0, 0

    att, value_m, mode = attraction(world, p, g, nav)
    if value_m < best - nav.progress_m:
        best, since = value_m, 0
    else:
        since += 1
    escaping = False
    if left > 0:
        left -= 1
        escaping = True
        if left == 0:  # the manoeuvre is over: a fresh window to make progress in
            best, since = value_m, 0
    elif since * cfg.dt_s >= nav.stall_s:
        left = max(1, round(nav.escape_s / cfg.dt_s)) - 1
        sign = 1.0 if stalls % 2 == 0 else -1.0
        stalls += 1
        best, since = value_m, 0
        escaping = True
    if escaping:
        att = _turn(att, sign * nav.escape_angle_rad)

    # the barrier: neighbours (extrapolated to now) and unexplained range returns
    push = [0.0] * dims
    nbs = inputs.neighbours
    if nbs:
        pv = np.array([(n.pos_ned_m, n.vel_ned_m_s) for n in nbs], dtype=float)  # (N, 2, 3)
        sa = np.array([(n.sigma_m, n.age_s) for n in nbs], dtype=float)
        nb_pos, nb_vel, nb_sigma, nb_age = pv[:, 0, :dims], pv[:, 1, :dims], sa[:, 0], sa[:, 1]
        q_now = (nb_pos + nb_vel * nb_age[:, None]).tolist()
        for q in q_now:
            b = _barrier(
                pl_,
                q,
                nav.neighbour_barrier_gain_m3,
                nav.neighbour_barrier_range_m,
                nav.barrier_max,
            )
            if b is not None:
                b = _turn(b, nav.neighbour_swirl_rad)
                push = [a + c for a, c in zip(push, b, strict=True)]
    else:
        nb_pos = nb_vel = np.zeros((0, dims))
        nb_sigma = nb_age = np.zeros(0)
    if nav.map_barrier_gain_m3 > 0 and len(world.boxes_m):
        for q in world.nearest_points(p, nav.map_barrier_range_m).tolist():
            b = _barrier(pl_, q, nav.map_barrier_gain_m3, nav.map_barrier_range_m, nav.barrier_max)
            if b is not None:
                push = [a + c for a, c in zip(push, b, strict=True)]
    rp = np.asarray(inputs.range_points_ned_m, dtype=float).reshape(-1, 3)[:, :dims]
    if len(rp):
        dr = rp - p[None, :]
        d2 = np.einsum("ij,ij->i", dr, dr)
        r_bar = nav.obstacle_barrier_range_m + world.resolution_m
        close = d2 <= r_bar * r_bar
        if close.any():
            cells = world.unknown_cells(rp[close])  # (C, 2, dims)
            if len(cells):
                qs = np.minimum(np.maximum(p[None, :], cells[:, 0]), cells[:, 1]).tolist()
                for q in qs:
                    b = _barrier(
                        pl_,
                        q,
                        nav.obstacle_barrier_gain_m3,
                        nav.obstacle_barrier_range_m,
                        nav.barrier_max,
                    )
                    if b is not None:
                        push = [a + c for a, c in zip(push, b, strict=True)]
        # the filter's rows: the returns that can bind at full speed (as plan_step keeps them)
        r_bind = _binding_radius_m(sf_cfg, 0.0)
        near = d2 <= r_bind * r_bind
        if not near.all():
            rp = rp[near]

    # desired velocity: full speed along attraction + barrier (less when they cancel)
    total = [a + b for a, b in zip(att, push, strict=True)]
    n_total = math.sqrt(sum(x * x for x in total))
    scale = cfg.speed_m_s / max(1.0, n_total)
    vd = [x * scale for x in total]
    gl = g3.tolist()
    p3l = p3.tolist()
    cap = cfg.approach_gain_per_s * math.sqrt(sum((gl[i] - p3l[i]) ** 2 for i in range(dims)))
    speed = math.sqrt(sum(v * v for v in vd))
    if speed > cap:
        vd = [v * (cap / speed) for v in vd]
    if dims == 2:
        vd.append(
            min(max(cfg.climb_gain_per_s * (gl[2] - p3l[2]), -cfg.climb_max_m_s), cfg.climb_max_m_s)
        )
    v_des = np.array(vd)
    out = v_des.copy()
    filtered, feasible, m = False, True, 0
    if cfg.use_safety_filter:
        v_safe, feasible, m = filter_velocity(
            v_des[:dims],
            p,
            float(p3[2]),
            inputs,
            rp,
            (nb_pos, nb_vel, nb_sigma, nb_age),
            world,
            cfg,
            sf_cfg,
        )
        filtered = bool(np.abs(v_safe - v_des[:dims]).max() > 1e-9)
        out[:dims] = v_safe
    new = NavState(
        goal_m=g.copy(),
        best_m=best,
        since_progress=since,
        escape_left=left,
        escape_sign=sign,
        stalls=stalls,
    )
    sub = p + cfg.lookahead_m * np.array(att[:dims])
    info = NavInfo(
        sub, v_des, filtered, feasible, math.nan, False, m, False, False, mode, value_m, escaping
    )
    return new, out, info


def neighbour_reach_m(
    cfg: LocalPlannerConfig,
    sigma_m: float,
    nb_sigma_m: float,
    nb_speed_m_s: float,
    tau_s: float,
    ego_shift_m: float,
    hold_s: float,
    nav: NavFieldConfig = DEFAULT,
) -> float:
    """Per neighbour, the horizontal distance between the two *reported* positions beyond
    which it changes no command of either planner this tick, so a loop may leave it out
    (with 32 drones most of them are far away, and each one costs tick work). Horizontal,
    because the 2D planners and filter see a neighbour at any altitude.

    The safety filter's row for a neighbour ``r.v >= -gamma h / 4`` with ``h = |r|^2 - D^2``
    (``safety.constraints``) is slack for every ``|v| <= speed_max`` once
    ``|r| > 2 v/gamma + sqrt((2 v/gamma)^2 + D^2)``, with ``D`` the row's required distance
    for these sigmas and ``tau_s`` (age + lead; the filter adds the latency) and a command
    held ``hold_s`` (the loop's longest, ``stale_pose_s``). ``r`` is measured from the extrapolated
    neighbour and the ego's lead point, which lie at most ``|u| tau`` and ``ego_shift_m`` from
    the reported positions. The field (its view) and navfield's barrier reach less far; they
    are covered by the same bound plus 1 m. ``sigma_m``: this drone's; the ``nb_`` values
    and ``tau_s`` the neighbour's. A loop cuts many neighbours per tick with the same
    ``sigma_m``, ``ego_shift_m`` and ``hold_s``: :class:`NeighbourReach` holds what they
    share."""
    return NeighbourReach.of(cfg, sigma_m, ego_shift_m, hold_s, nav).reach_m(
        nb_sigma_m, nb_speed_m_s, tau_s
    )


@dataclass(frozen=True)
class NeighbourReach:
    """:func:`neighbour_reach_m` with this tick's shared terms worked out once: the loop
    calls :meth:`reach_m` per neighbour on floats (a few multiplications and one square root
    each)."""

    sig_k: float  # sigma_k: the row's margin per metre of summed sigmas
    sig_own_m: float  # sigma_k x this drone's sigma
    base_m: float  # min separation + the held command's travel
    vel_sigma_m_s: float  # the neighbour velocity's uncertainty per second of tau
    half_accel_m_s2: float
    latency_s: float
    a_m: float  # 2 speed_max / gamma
    other_m: float  # the field's view and the barrier's range
    plus_m: float  # the ego's shift and the 1 m

    @classmethod
    def of(
        cls,
        cfg: LocalPlannerConfig,
        sigma_m: float,
        ego_shift_m: float,
        hold_s: float,
        nav: NavFieldConfig = DEFAULT,
    ) -> NeighbourReach:
        c = _safety_config(cfg)
        view = math.sqrt(3.0) * cfg.fov_radius_m + cfg.grid_resolution_m
        return cls(
            sig_k=c.sigma_k,
            sig_own_m=c.sigma_k * sigma_m,
            base_m=c.min_separation_m + c.speed_max_m_s * max(c.dt_s, hold_s),
            vel_sigma_m_s=c.nb_vel_sigma_m_s,
            half_accel_m_s2=0.5 * c.max_accel_m_s2,
            latency_s=c.latency_s,
            a_m=2.0 * c.speed_max_m_s / c.gamma_per_s,
            other_m=max(view, nav.neighbour_barrier_range_m),
            plus_m=ego_shift_m + 1.0,
        )

    def reach_m(self, nb_sigma_m: float, nb_speed_m_s: float, tau_s: float) -> float:
        tau = tau_s + self.latency_s
        sig = self.sig_own_m + self.sig_k * nb_sigma_m
        d = self.base_m + sig + (self.vel_sigma_m_s + self.half_accel_m_s2 * tau) * tau
        a = self.a_m
        row = a + math.sqrt(a * a + d * d)
        other = self.other_m + sig
        return (row if row > other else other) + nb_speed_m_s * tau + self.plus_m
