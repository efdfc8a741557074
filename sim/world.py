"""The stub's world: obstacles from the scenario, collision detection and a 360 degree range
sensor that produces MAVLink OBSTACLE_DISTANCE arrays.

Positions here are ``(north, east, alt)`` metres above home (the scenario frame), i.e. LOCAL_NED
with ``alt = -down``. Obstacles are the scenario's boxes (axis-aligned) and columns (vertical
cylinders standing on the ground).

Range sensor (MAVLink common.xml, OBSTACLE_DISTANCE): 72 sectors of 5 degrees, clockwise,
element 0 pointing along the vehicle heading (``frame = MAV_FRAME_BODY_FRD``), distances in cm,
``max_distance + 1`` where nothing lies within range (as the message definition says;
``UINT16_MAX`` means "unknown/not used" and is not emitted because every sector is measured).
The sensor sees obstacles that intersect its horizontal plane at the vehicle's altitude and
other vehicles within ``vehicle_window_m`` of that altitude, as a horizontally scanning lidar
(a Lightware SF45 for example) would.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from mavswarm.scenario import Box, Column, Scenario

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

SECTORS = 72
SECTOR_DEG = 5.0
# max_distance + 1 (cm) must stay below UINT16_MAX ("unknown"): 655 m is the longest range
RANGE_MAX_LIMIT_M = 655.0
_SUBRAYS = np.array([-1.6667, 0.0, 1.6667])  # degrees within a sector for the box ray cast


@dataclass(frozen=True)
class WorldConfig:
    collision_radius_m: float = 0.5  # a vehicle is a sphere of this radius
    range_min_m: float = 0.2
    range_max_m: float = 20.0
    vehicle_window_m: float = 1.0  # vertical half-window within which vehicles are seen

    def __post_init__(self) -> None:
        if not (
            math.isfinite(self.range_min_m)
            and math.isfinite(self.range_max_m)
            and 0 <= self.range_min_m < self.range_max_m <= RANGE_MAX_LIMIT_M
        ):
            raise ValueError(
                f"range_max_m must be within {self.range_min_m:g}..{RANGE_MAX_LIMIT_M:g} m "
                f"(OBSTACLE_DISTANCE carries uint16 centimetres, max_distance + 1 meaning "
                f"'nothing in range'), got {self.range_max_m!r}"
            )
        if not (math.isfinite(self.collision_radius_m) and self.collision_radius_m >= 0):
            raise ValueError(
                f"collision_radius_m must be a finite number >= 0, got {self.collision_radius_m!r}"
            )


@dataclass(frozen=True)
class Obstacles:
    box_min_m: FloatArray  # (K, 3) north, east, alt
    box_max_m: FloatArray  # (K, 3)
    col_center_m: FloatArray  # (C, 2)
    col_radius_m: FloatArray  # (C,)
    col_height_m: FloatArray  # (C,)

    @property
    def count(self) -> int:
        return int(len(self.box_min_m) + len(self.col_radius_m))

    @classmethod
    def empty(cls) -> Obstacles:
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0), np.zeros(0))

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> Obstacles:
        boxes = [o for o in scenario.obstacles if isinstance(o, Box)]
        cols = [o for o in scenario.obstacles if isinstance(o, Column)]
        return cls(
            box_min_m=np.array([b.min_m for b in boxes], dtype=float).reshape(-1, 3),
            box_max_m=np.array([b.max_m for b in boxes], dtype=float).reshape(-1, 3),
            col_center_m=np.array([c.center_m for c in cols], dtype=float).reshape(-1, 2),
            col_radius_m=np.array([c.radius_m for c in cols], dtype=float),
            col_height_m=np.array([c.height_m for c in cols], dtype=float),
        )

    def label(self, index: int) -> str:
        """Obstacle ``index`` counts boxes first, then columns (the scenario order per kind)."""
        nb = len(self.box_min_m)
        return f"box {index}" if index < nb else f"column {index - nb}"


def _box_distance(p: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """(N, K) distance from each point (N, 3) to each box (K, 3) (0 inside)."""
    d = np.maximum(np.maximum(lo[None] - p[:, None], p[:, None] - hi[None]), 0.0)
    return np.asarray(np.linalg.norm(d, axis=2))


def obstacle_contacts(pos_m: FloatArray, obs: Obstacles, radius_m: float) -> BoolArray:
    """(N, K+C) which vehicle touches which obstacle (boxes first, then columns)."""
    n = len(pos_m)
    parts: list[BoolArray] = []
    if len(obs.box_min_m):
        parts.append(_box_distance(pos_m, obs.box_min_m, obs.box_max_m) <= radius_m)
    if len(obs.col_radius_m):
        dh = np.hypot(
            pos_m[:, None, 0] - obs.col_center_m[None, :, 0],
            pos_m[:, None, 1] - obs.col_center_m[None, :, 1],
        )
        parts.append(
            (dh <= obs.col_radius_m[None] + radius_m)
            & (pos_m[:, None, 2] <= obs.col_height_m[None] + radius_m)
        )
    if not parts:
        return np.zeros((n, 0), dtype=bool)
    return np.concatenate(parts, axis=1)


def vehicle_contacts(pos_m: FloatArray, radius_m: float, airborne: BoolArray) -> BoolArray:
    """(N, N) upper-triangular pairs closer than two radii, at least one of them airborne.

    Only pairs within two radii along the axis of widest spread are measured (a sorted
    sweep), so a spread-out swarm costs about N log N instead of N squared."""
    n = len(pos_m)
    out = np.zeros((n, n), dtype=bool)
    if n < 2:
        return out
    reach = 2.0 * radius_m
    axis = int(np.argmax(np.ptp(pos_m, axis=0)))
    order = np.argsort(pos_m[:, axis], kind="stable")
    coord = pos_m[order, axis]
    end = np.searchsorted(coord, coord + reach, side="right")  # sorted candidates k+1..end-1
    counts = end - np.arange(n) - 1
    total = int(counts.sum())
    if total == 0:
        return out
    first = np.repeat(np.arange(n), counts)
    second = first + 1 + np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    a, b = order[first], order[second]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    diff = pos_m[lo] - pos_m[hi]
    close = np.einsum("ij,ij->i", diff, diff) < reach**2
    close &= airborne[lo] | airborne[hi]
    out[lo[close], hi[close]] = True
    return out


@dataclass(frozen=True)
class CollisionEvent:
    time_s: float
    vehicle: int  # index
    other: str  # "vehicle 3" (index) or "box 0" / "column 1"


@dataclass
class CollisionTracker:
    """Counts contacts on their rising edge (a contact lasting many steps counts once)."""

    obstacle_active: BoolArray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    vehicle_active: BoolArray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    events: list[CollisionEvent] = field(default_factory=list)

    def update(
        self, now_s: float, pos_m: FloatArray, airborne: BoolArray, obs: Obstacles, cfg: WorldConfig
    ) -> list[CollisionEvent]:
        new: list[CollisionEvent] = []
        oc = obstacle_contacts(pos_m, obs, cfg.collision_radius_m)
        if self.obstacle_active.shape != oc.shape:
            self.obstacle_active = np.zeros_like(oc)
        for i, k in np.argwhere(oc & ~self.obstacle_active):
            new.append(CollisionEvent(now_s, int(i), obs.label(int(k))))
        self.obstacle_active = oc
        vc = vehicle_contacts(pos_m, cfg.collision_radius_m, airborne)
        if self.vehicle_active.shape != vc.shape:
            self.vehicle_active = np.zeros_like(vc)
        for i, j in np.argwhere(vc & ~self.vehicle_active):
            new.append(CollisionEvent(now_s, int(i), f"vehicle {int(j)}"))
            new.append(CollisionEvent(now_s, int(j), f"vehicle {int(i)}"))
        self.vehicle_active = vc
        self.events.extend(new)
        return new


def _circle_ranges(
    p: FloatArray,
    yaw: FloatArray,
    c: FloatArray,
    r: FloatArray,
    max_m: float,
    sectors: npt.NDArray[np.int64] | None = None,
) -> tuple[npt.NDArray[np.int64], FloatArray]:
    """Ranges from P origins to P circles along sector centres: ``(sector, range)`` arrays of
    shape (P, W) for the W sectors examined per pair (``inf`` where the circle is missed).

    A sector sees a circle if the circle's angular extent overlaps the sector; the range is the
    ray distance at the nearest angle inside the circle's extent. ``sectors`` (W,) are offsets
    from the sector nearest to the circle's bearing (all 72 sectors when None).
    """
    v = c - p
    d = np.hypot(v[:, 0], v[:, 1])
    bearing = np.arctan2(v[:, 1], v[:, 0])
    half = np.arcsin(np.clip(r / np.maximum(d, 1e-9), 0.0, 1.0))
    step = np.radians(SECTOR_DEG)
    if sectors is None:
        k = np.broadcast_to(np.arange(SECTORS), (len(p), SECTORS))
    else:
        centre = np.round(((bearing - yaw) % (2 * np.pi)) / step).astype(np.int64)
        k = (centre[:, None] + sectors[None]) % SECTORS
    phi = (yaw[:, None] + k * step - bearing[:, None] + np.pi) % (2 * np.pi) - np.pi
    seen = np.abs(phi) <= half[:, None] + step / 2
    pc = np.clip(phi, -half[:, None], half[:, None])
    t = d[:, None] * np.cos(pc) - np.sqrt(
        np.maximum(r[:, None] ** 2 - (d[:, None] * np.sin(pc)) ** 2, 0.0)
    )
    t = np.where(d[:, None] <= r[:, None], 0.0, np.maximum(t, 0.0))
    return np.asarray(k), np.where(seen & (t <= max_m), t, np.inf)


_NEAR_SECTORS = np.arange(-2, 3)  # enough for circles narrower than 15 degrees


def _box_ranges(
    p: FloatArray, yaw: FloatArray, lo: FloatArray, hi: FloatArray, max_m: float
) -> FloatArray:
    """(P, 72) ray-cast range from P origins to P boxes (2D slab method, 3 rays per sector)."""
    deg = np.arange(SECTORS)[:, None] * SECTOR_DEG + _SUBRAYS[None]  # (72, 3)
    ang = yaw[:, None, None] + np.radians(deg)[None]  # (P, 72, 3)
    dn, de = np.cos(ang), np.sin(ang)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_n = np.where(np.abs(dn) > 1e-12, 1.0 / dn, np.inf)
        inv_e = np.where(np.abs(de) > 1e-12, 1.0 / de, np.inf)
        t1n = (lo[:, None, None, 0] - p[:, None, None, 0]) * inv_n
        t2n = (hi[:, None, None, 0] - p[:, None, None, 0]) * inv_n
        t1e = (lo[:, None, None, 1] - p[:, None, None, 1]) * inv_e
        t2e = (hi[:, None, None, 1] - p[:, None, None, 1]) * inv_e
    # rays parallel to an axis: inside the slab -> (-inf, inf), outside -> empty
    in_n = (p[:, 0] >= lo[:, 0]) & (p[:, 0] <= hi[:, 0])
    in_e = (p[:, 1] >= lo[:, 1]) & (p[:, 1] <= hi[:, 1])
    par_n = ~np.isfinite(inv_n)
    par_e = ~np.isfinite(inv_e)
    tmin_n = np.where(par_n, np.where(in_n[:, None, None], -np.inf, np.inf), np.minimum(t1n, t2n))
    tmax_n = np.where(par_n, np.where(in_n[:, None, None], np.inf, -np.inf), np.maximum(t1n, t2n))
    tmin_e = np.where(par_e, np.where(in_e[:, None, None], -np.inf, np.inf), np.minimum(t1e, t2e))
    tmax_e = np.where(par_e, np.where(in_e[:, None, None], np.inf, -np.inf), np.maximum(t1e, t2e))
    tmin = np.maximum(tmin_n, tmin_e)
    tmax = np.minimum(tmax_n, tmax_e)
    hit = (tmax >= np.maximum(tmin, 0.0)) & (tmin <= max_m)
    t = np.where(hit, np.maximum(tmin, 0.0), np.inf)
    return np.asarray(t.min(axis=2))


def range_scan(
    pos_m: FloatArray,
    yaw_rad: FloatArray,
    obs: Obstacles,
    cfg: WorldConfig,
    rows: IntArray | None = None,
) -> FloatArray:
    """(M, 72) ranges in metres (inf = nothing within range) for vehicles ``rows`` (all if None).

    Other vehicles (all N) are seen as circles of ``collision_radius_m``.
    """
    n = len(pos_m)
    idx = np.arange(n) if rows is None else np.asarray(rows, dtype=np.int64)
    m = len(idx)
    out = np.full((m, SECTORS), np.inf)
    if m == 0:
        return out
    p = pos_m[idx]
    yaw = yaw_rad[idx]
    rmax = cfg.range_max_m
    # boxes at the sensor's altitude and within range
    if len(obs.box_min_m):
        alt_ok = (p[:, None, 2] >= obs.box_min_m[None, :, 2]) & (
            p[:, None, 2] <= obs.box_max_m[None, :, 2]
        )
        near = _box_distance(
            np.column_stack([p[:, :2], np.zeros(m)]),
            np.column_stack([obs.box_min_m[:, :2], np.zeros(len(obs.box_min_m))]),
            np.column_stack([obs.box_max_m[:, :2], np.zeros(len(obs.box_max_m))]),
        )
        vi, ki = np.nonzero(alt_ok & (near <= rmax))
        if len(vi):
            t = _box_ranges(p[vi], yaw[vi], obs.box_min_m[ki], obs.box_max_m[ki], rmax)
            np.minimum.at(out, vi, t)
    # circles: columns, then the other vehicles
    cc: list[FloatArray] = []
    cr: list[FloatArray] = []
    cvis: list[BoolArray] = []
    if len(obs.col_radius_m):
        cc.append(obs.col_center_m)
        cr.append(obs.col_radius_m)
        cvis.append(p[:, None, 2] <= obs.col_height_m[None])
    if n > 1:
        cc.append(pos_m[:, :2])
        cr.append(np.full(n, cfg.collision_radius_m))
        vis = np.abs(p[:, None, 2] - pos_m[None, :, 2]) <= cfg.vehicle_window_m
        vis[np.arange(m), idx] = False
        cvis.append(vis)
    if cc:
        centers = np.concatenate(cc)
        radii = np.concatenate(cr)
        visible = np.concatenate(cvis, axis=1)
        d = np.hypot(p[:, None, 0] - centers[None, :, 0], p[:, None, 1] - centers[None, :, 1])
        vi, ci = np.nonzero(visible & (d - radii[None] <= rmax))
        if len(vi):
            # circles seen under less than 15 degrees touch at most 5 sectors: examine only
            # those; wide (close) circles get all 72
            dist = d[vi, ci]
            narrow = radii[ci] < dist * np.sin(np.radians(15.0 / 2))
            for sel, sectors in ((narrow, _NEAR_SECTORS), (~narrow, None)):
                if sel.any():
                    rows = vi[sel]
                    k, t = _circle_ranges(
                        p[rows, :2], yaw[rows], centers[ci[sel]], radii[ci[sel]], rmax, sectors
                    )
                    np.minimum.at(out, (np.broadcast_to(rows[:, None], k.shape), k), t)
    return out


def ranges_to_cm(ranges_m: FloatArray, cfg: WorldConfig) -> npt.NDArray[np.uint16]:
    """Metres (inf = nothing) -> OBSTACLE_DISTANCE ``distances`` (cm; ``max_distance + 1`` = no
    obstacle; clipped below at ``min_distance``)."""
    max_cm = round(cfg.range_max_m * 100)
    min_cm = round(cfg.range_min_m * 100)
    cm = np.where(np.isfinite(ranges_m), np.round(ranges_m * 100.0), max_cm + 1)
    cm = np.clip(cm, min_cm, max_cm + 1)
    return cm.astype(np.uint16)
