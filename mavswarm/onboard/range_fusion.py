"""Range-sensor fusion for the onboard estimator: OBSTACLE_DISTANCE scans against a known map.

The returns of a horizontally scanning range sensor (OBSTACLE_DISTANCE) are measured from the
*true* vehicle, so against a known obstacle map they are truth-relative position fixes, free of
the GPS bias. Each sector's return is modelled as the minimum over ``sector_subrays`` rays
across the sector of a 2D slab ray cast from the estimated position into the map's boxes (those
spanning the vehicle's altitude); the innovation is linearised as an EKF row ``dr/dp = -n / (n .
u)`` (face normal ``n``, ray ``u``), with noise ``range_sigma_m`` plus the heading error's
effect at the hit's incidence. Returns that the map does not explain (other drones, unknown
obstacles) fail a per-return 1-dof gate; the caller may also name discs that are not in the map
(the other drones' poses from the bus: :func:`occluded`), whose returns are left out. At most
``max_range_rows`` returns, spread over the scan, are fused per scan (adjacent sectors' model
errors are correlated). References: Thrun, Burgard & Fox, *Probabilistic Robotics* (2005), sec.
6.3 (beam model, here its Gaussian hit part) and sec. 7.4 (EKF localisation with a known map).

The rows are linear only near the truth: from a GPS-level estimate a return is often compared
with the wrong face. Above ``match_above_sigma_m`` a scan is therefore first matched to the
map over the estimate's uncertainty (:func:`match_scan`, a correlative scan match after Olson,
ICRA 2009) and fused as one position fix with the match's own covariance; a scan that fits two
places, or too few returns, is not fused at all. Below it (the filter has locked on) the rows
above are fused.

Everything is pure: functions take an :class:`~mavswarm.onboard.estimator.EstimatorState` and
return a new one; the filter's model, its other updates and :class:`EstimatorConfig` (which
holds this module's settings too) are :mod:`mavswarm.onboard.estimator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from mavswarm.onboard.estimator import EstimatorConfig, EstimatorState

FloatArray = npt.NDArray[np.float64]


class ScanLayout(NamedTuple):
    """Where an OBSTACLE_DISTANCE's sectors point (:func:`scan_layout`)."""

    increment_deg: float  # between adjacent sectors; positive clockwise
    offset_deg: float  # sector 0's bearing from the reference
    from_heading: bool  # True: from the vehicle's heading (body FRD); False: from north
    sectors: int  # the first this many entries of ``distances`` make up the scan


# MAV_FRAME values (common.xml) that OBSTACLE_DISTANCE's ``frame`` may take here
_FRAME_GLOBAL, _FRAME_LOCAL_NED, _FRAME_BODY_FRD = 0, 1, 12


def scan_layout(
    increment: int, increment_f: float, angle_offset: float, frame: int, n_distances: int = 72
) -> ScanLayout | None:
    """How one OBSTACLE_DISTANCE lays out its sectors, by common.xml: ``increment_f`` when it
    is non-zero (negative: counter-clockwise), else the whole-degree ``increment``; sector
    ``k`` at ``angle_offset + k * increment`` from the heading in ``MAV_FRAME_BODY_FRD``, from
    north in ``MAV_FRAME_GLOBAL`` (the field's default) or ``MAV_FRAME_LOCAL_NED``; at most a
    full turn of sectors. None for a message no bearing can be given to: both increments 0,
    a non-finite ``increment_f`` or ``angle_offset``, or another frame."""
    if frame == _FRAME_BODY_FRD:
        from_heading = True
    elif frame in (_FRAME_GLOBAL, _FRAME_LOCAL_NED):
        from_heading = False
    else:
        return None
    inc_f, off = float(increment_f), float(angle_offset)
    if not (math.isfinite(inc_f) and math.isfinite(off)):
        return None
    inc = inc_f if inc_f != 0.0 else float(increment)
    if inc == 0.0:
        return None
    sectors = min(n_distances, max(1, int(360.0 / abs(inc) + 0.5)))
    return ScanLayout(inc, math.remainder(off, 360.0), from_heading, sectors)


def ranges_from_obstacle_distance(
    distances_cm: npt.ArrayLike,
    increment_deg: float,
    angle_offset_deg: float,
    min_distance_cm: int,
    max_distance_cm: int,
    yaw_rad: float,
) -> tuple[FloatArray, FloatArray]:
    """An OBSTACLE_DISTANCE message in MAV_FRAME_BODY_FRD (common.xml: sector ``k`` points
    ``angle_offset + k * increment`` degrees clockwise from the heading; ``max_distance + 1``
    = nothing in range; ``UINT16_MAX`` = not measured) -> (ranges m with ``inf`` for no
    return, NED bearings in radians). ``yaw_rad`` is the vehicle's heading (ATTITUDE.yaw)."""
    d = np.asarray(distances_cm, dtype=float).reshape(-1)
    valid = (d >= min_distance_cm) & (d <= max_distance_cm) & (d != 65535)
    ranges = np.where(valid, d / 100.0, np.inf)
    k = np.arange(len(d))
    bearings = yaw_rad + np.radians(angle_offset_deg + k * increment_deg)
    return ranges, np.asarray(bearings)


def range_points_ned(
    pos_ned_m: npt.ArrayLike, ranges_m: npt.ArrayLike, bearings_rad: npt.ArrayLike
) -> FloatArray:
    """(K, 3) world NED points of the finite returns, at the position's depth."""
    p = np.asarray(pos_ned_m, dtype=float).reshape(3)
    r = np.asarray(ranges_m, dtype=float)
    b = np.asarray(bearings_rad, dtype=float)
    ok = np.isfinite(r)
    r, b = r[ok], b[ok]
    return np.stack([p[0] + r * np.cos(b), p[1] + r * np.sin(b), np.full(len(r), p[2])], axis=1)


def raycast_boxes_reference(
    p_ne: FloatArray, angles_rad: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """:func:`raycast_boxes` as first written, on (R, B, 2) arrays (the tests' reference)."""
    u = np.stack([np.cos(angles_rad), np.sin(angles_rad)], axis=1)  # (R, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / u
        t1 = (lo[None, :, :] - p_ne[None, None, :]) * inv[:, None, :]  # (R, B, 2)
        t2 = (hi[None, :, :] - p_ne[None, None, :]) * inv[:, None, :]
    t1 = np.nan_to_num(t1, nan=-np.inf)
    t2 = np.nan_to_num(t2, nan=np.inf)
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    axis = np.argmax(tmin, axis=2)  # (R, B): the slab entered last gives the face
    t_in = np.max(tmin, axis=2)
    t_out = np.min(tmax, axis=2)
    hit = (t_out >= t_in) & (t_in > 1e-9)
    t = np.where(hit, t_in, np.inf)
    best = np.argmin(t, axis=1)
    rows = np.arange(len(angles_rad))
    r = t[rows, best]
    ax = axis[rows, best]
    n = np.zeros((len(angles_rad), 2))
    n[rows, ax] = -np.sign(u[rows, ax])
    n[~np.isfinite(r)] = 0.0
    return r, n


def raycast_boxes(
    p_ne: FloatArray, angles_rad: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(ranges (R,), outward face normals (R, 2)) of rays from ``p_ne`` along ``angles_rad``
    into the 2D boxes ``lo``/``hi`` (B, 2) (slab method; ``inf`` and zero normal on a miss or
    when the origin is inside a box). Per axis on (R, B) arrays (reductions over a trailing
    axis of 2 cost more than the elementwise min/max); equal to
    :func:`raycast_boxes_reference`."""
    ang = np.asarray(angles_rad, dtype=float)
    c, s = np.cos(ang), np.sin(ang)
    with np.errstate(divide="ignore", invalid="ignore"):
        ix, iy = (1.0 / c)[:, None], (1.0 / s)[:, None]
        t1x, t2x = (lo[:, 0] - p_ne[0])[None, :] * ix, (hi[:, 0] - p_ne[0])[None, :] * ix
        t1y, t2y = (lo[:, 1] - p_ne[1])[None, :] * iy, (hi[:, 1] - p_ne[1])[None, :] * iy
    # an axis-parallel ray from a slab's plane: 0 * inf = nan, read as the reference does
    if not c.all() and ((lo[:, 0] == p_ne[0]).any() or (hi[:, 0] == p_ne[0]).any()):
        t1x, t2x = np.nan_to_num(t1x, nan=-np.inf), np.nan_to_num(t2x, nan=np.inf)
    if not s.all() and ((lo[:, 1] == p_ne[1]).any() or (hi[:, 1] == p_ne[1]).any()):
        t1y, t2y = np.nan_to_num(t1y, nan=-np.inf), np.nan_to_num(t2y, nan=np.inf)
    tminx, tminy = np.minimum(t1x, t2x), np.minimum(t1y, t2y)
    t_in = np.maximum(tminx, tminy)
    t_out = np.minimum(np.maximum(t1x, t2x), np.maximum(t1y, t2y))
    t = np.where((t_out >= t_in) & (t_in > 1e-9), t_in, np.inf)
    rows = np.arange(len(ang))
    best = np.argmin(t, axis=1) if t.shape[1] else np.zeros(len(ang), dtype=np.intp)
    r = t[rows, best] if t.shape[1] else np.full(len(ang), np.inf)
    n = np.zeros((len(ang), 2))
    if t.shape[1]:
        on_y = tminy[rows, best] > tminx[rows, best]  # argmax of (tmin_x, tmin_y): x on ties
        hit = np.isfinite(r)
        n[:, 0] = np.where(hit & ~on_y, -np.sign(c), 0.0)
        n[:, 1] = np.where(hit & on_y, -np.sign(s), 0.0)
    return r, n


_SUBRAY_OFFSETS: dict[tuple[int, float], FloatArray] = {}


def _subray_offsets(m: int, width_rad: float) -> FloatArray:
    """The ``m`` sub-ray bearings across a sector of ``width_rad``, about its centre (cached:
    a loop's scans all have the same sector width)."""
    key = (m, width_rad)
    hit = _SUBRAY_OFFSETS.get(key)
    if hit is not None:
        return hit
    offs = np.asarray((np.arange(m) - (m - 1) / 2.0) * (width_rad / m), dtype=np.float64)
    offs.setflags(write=False)
    if len(_SUBRAY_OFFSETS) < 64:
        _SUBRAY_OFFSETS[key] = offs
    return offs


def update_ranges(
    s: EstimatorState,
    ranges_m: npt.ArrayLike,
    bearings_rad: npt.ArrayLike,
    boxes_ned_m: npt.ArrayLike,
    cfg: EstimatorConfig,
    *,
    sector_width_rad: float | None = None,
    occluders_ne_m: npt.ArrayLike | None = None,
    occluder_radius_m: npt.ArrayLike | None = None,
    range_max_m: float = math.inf,
) -> tuple[EstimatorState, int]:
    """Fuse a horizontal range scan against the known obstacle boxes ((B, 2, 3) NED min/max
    corners); returns the new state and how many returns were fused (0: unchanged). See the
    module docstring for the model.

    ``ranges_m`` holds every sector of the scan, inf where nothing was in range; with the
    sensor's ``range_max_m`` a scan match is also checked against the sectors without a
    return (:func:`free_space_misses`).

    ``occluders_ne_m`` ((K, 2) north/east, e.g. the other drones' poses from the bus) with
    ``occluder_radius_m`` (scalar or (K,): the body plus the relative position's uncertainty)
    are discs the map does not hold: a return whose sector meets one, no farther than its far
    side, may be that disc and is not fused (:func:`occluded`)."""
    r = np.asarray(ranges_m, dtype=float).reshape(-1)
    b = np.asarray(bearings_rad, dtype=float).reshape(-1)
    boxes = np.asarray(boxes_ned_m, dtype=float).reshape(-1, 2, 3)
    if len(r) != len(b):
        raise ValueError(f"ranges_m ({len(r)}) and bearings_rad ({len(b)}) differ in length")
    if not len(boxes) or not len(r):
        return s, 0
    width = (
        sector_width_rad
        if sector_width_rad is not None
        else (float(np.median(np.abs(np.diff(b)))) if len(b) > 1 else np.radians(5.0))
    )
    finite = np.isfinite(r) & np.isfinite(b)  # (a NaN heading from the link: not a bearing)
    if not finite.any():  # nothing in range: nothing to fuse
        return s, 0
    r_all, b_all = r, b
    if not finite.all():  # only sectors with a return are fused: cast only those
        r, b = r[finite], b[finite]
    p = s.x[0:3]
    # boxes that the horizontal scan plane cuts (0.5 m away from their top and bottom)
    cut = (boxes[:, 0, 2] < p[2] - 0.5) & (boxes[:, 1, 2] > p[2] + 0.5)
    if not cut.any():
        return s, 0
    lo, hi = boxes[cut, 0, :2], boxes[cut, 1, :2]
    Ppp = s.P[0:2, 0:2]
    if _largest_sigma_m(Ppp) > cfg.match_above_sigma_m:
        wide = extended_returns(r_all, b_all, width, cfg.match_min_extent_m)
        if int(wide.sum()) < cfg.match_min_inliers:
            return s, 0
        m = match_scan(p[:2], Ppp, r_all[wide], b_all[wide], lo, hi, cfg)
        if m is None:
            return s, 0
        if math.isfinite(range_max_m):
            ok_b = np.isfinite(b_all)
            misses, predicted = free_space_misses(
                p[:2] + m.offset, r_all[ok_b], b_all[ok_b], lo, hi, width, range_max_m, cfg
            )
            if misses > max(cfg.match_max_misses, cfg.match_max_miss_frac * predicted):
                return s, 0
        return _fuse_match(s, m, cfg)
    if occluders_ne_m is not None:
        hidden = occluded(p[:2], r, b, occluders_ne_m, occluder_radius_m, width)
        if hidden.any():
            r, b = r[~hidden], b[~hidden]
            if not len(r):
                return s, 0
    m_sub = cfg.sector_subrays
    ang = (b[:, None] + _subray_offsets(m_sub, width)[None, :]).reshape(-1)
    rr, nn = raycast_boxes(p[:2], ang, lo, hi)
    rr = rr.reshape(len(b), m_sub)
    k_min = np.argmin(rr, axis=1)
    rows = np.arange(len(b))
    r_hat = rr[rows, k_min]
    n = nn.reshape(len(b), m_sub, 2)[rows, k_min]
    a = ang.reshape(len(b), m_sub)[rows, k_min]
    cos_inc = -(n[:, 0] * np.cos(a) + n[:, 1] * np.sin(a))  # of the incidence (> 0: a hit)
    ok = np.isfinite(r) & np.isfinite(r_hat) & (cos_inc > 0.2)
    if not ok.any():
        return s, 0
    idx = np.nonzero(ok)[0]
    J = n[idx] / cos_inc[idx, None]  # (K, 2) dr/dp = -n / (n . u)
    y = r[idx] - r_hat[idx]
    tan_inc = np.sqrt(np.maximum(1.0 - cos_inc[idx] ** 2, 0.0)) / cos_inc[idx]
    sig = cfg.range_sigma_m + cfg.yaw_sigma_rad * r[idx] * tan_inc
    S = np.einsum("ij,ij->i", J @ Ppp, J) + sig * sig
    keep = y * y / S <= cfg.range_gate_chi2
    idx, J, y, sig = idx[keep], J[keep], y[keep], sig[keep]
    if not len(idx):
        return s, 0
    if len(idx) > cfg.max_range_rows:
        pick = np.linspace(0, len(idx) - 1, cfg.max_range_rows).round().astype(int)
        J, y, sig = J[pick], y[pick], sig[pick]
    x, P = _range_update(s.x, s.P, J, y, sig * sig)
    return replace(s, x=x, P=P), len(y)


def _largest_sigma_m(P2: FloatArray) -> float:
    """The 1-sigma length of a 2x2 covariance's major axis."""
    a, b, c = float(P2[0, 0]), float(P2[0, 1]), float(P2[1, 1])
    return math.sqrt(max(0.5 * (a + c) + math.sqrt(0.25 * (a - c) ** 2 + b * b), 0.0))


def endpoint_distance(
    pts_ne_m: FloatArray, dirs: FloatArray, lo: FloatArray, hi: FloatArray
) -> FloatArray:
    """How far range returns' end points (``pts_ne_m`` ``(..., K, 2)``, their rays' unit
    directions ``dirs`` (K, 2)) are from ending on the 2D boxes ``lo``/``hi`` (B, 2): outside
    every box the distance to the nearest one, unless that box lies behind the end point
    along the ray (the ray would have met it first: inf); inside a box the distance back
    along the ray to where it entered (an end point near a box's far face is ~a box width
    off, not near). ``(..., K)``; inf without boxes."""
    if not len(lo):
        return np.full(pts_ne_m.shape[:-1], np.inf)
    px, py = pts_ne_m[..., 0, None], pts_ne_m[..., 1, None]
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)  # (B, 2) centres and half sizes
    ax, ay = px - c[:, 0], py - c[:, 1]  # (..., K, B) from the centres
    ox = np.maximum(np.abs(ax) - h[:, 0], 0.0)  # outside by, per axis
    oy = np.maximum(np.abs(ay) - h[:, 1], 0.0)
    # (K, 1): broadcast over the boxes; an axis-parallel ray never leaves by that axis
    ux = np.where(dirs[:, 0] == 0.0, 1e-12, dirs[:, 0])[:, None]
    uy = np.where(dirs[:, 1] == 0.0, 1e-12, dirs[:, 1])[:, None]
    iux, iuy = 1.0 / ux, 1.0 / uy
    # inside: back along the ray to the face it entered by (the one facing the sensor)
    back = np.minimum(
        (ax + np.where(ux > 0, h[:, 0], -h[:, 0])) * iux,
        (ay + np.where(uy > 0, h[:, 1], -h[:, 1])) * iuy,
    )
    d = np.sqrt(ox * ox + oy * oy)
    outside = d > 0
    # outside, the box's nearest point must not lie behind the end point along the ray (by
    # more than a return's rounding): the ray would have ended on that box first
    behind = np.copysign(ox, ax) * ux + np.copysign(oy, ay) * uy > 0.1
    d = np.where(outside, np.where(behind, np.inf, d), back)
    out: FloatArray = d.min(axis=-1)
    return out


@dataclass(frozen=True)
class ScanMatch:
    """A scan match (:func:`match_scan`): offsets from the estimate it started from."""

    offset: FloatArray  # (2,) the best offset (with the prior)
    inliers: npt.NDArray[np.bool_]  # (N,) the returns that end on a box there
    fix_offset: FloatArray  # (2,) the scan's own position fix: its likelihood's mean ...
    fix_cov: FloatArray  # (2, 2) ... and covariance (inflated by match_cov_scale)


_MATCH_FINE = np.stack(
    np.meshgrid(np.arange(-4, 5) * 0.1, np.arange(-4, 5) * 0.1, indexing="ij"), axis=-1
).reshape(-1, 2)
_MATCH_POINTS = 36  # end points scored on the coarse grid (spread over the scan)


def match_scan(
    p_ne_m: FloatArray,
    P_ne: FloatArray,
    ranges_m: FloatArray,
    bearings_rad: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    cfg: EstimatorConfig,
) -> ScanMatch | None:
    """Where in the position's uncertainty the scan fits the map (:class:`ScanMatch`), or
    None when no place is clearly best or too few returns fit.

    A correlative scan match (Olson, "Real-time correlative scan matching", ICRA 2009): the
    returns' end points are shifted over a grid of offsets within 3 sigma of the estimate
    (``match_step_m``, at most ``match_max_m``), each offset scored by a truncated quadratic
    of the end points' distances to the boxes (``match_endpoint_sigma_m``, cut at
    ``match_inlier_m``: a return the map does not explain, another drone's, costs the same
    wherever it lands) plus the prior's Mahalanobis term; the best cell is refined on a
    0.1 m grid. The match is refused when another local minimum of the cost more than 1 m
    away is within ``match_margin`` of the best (two places fit: repeated boxes), and when
    fewer than ``match_min_inliers`` returns fit.

    Why: the range rows are linearised about the estimate. From a GPS-level estimate (1-2 m
    off) a sector's return is often compared with another face or box than the one it hit,
    and the update can settle on a wrong place with a small sigma (measured on the stub:
    errors of 2-6 m at sigma 0.1-0.9 m for 10-25 s after the first scans of a box). The
    match finds which faces the returns hit first; the update is then linearised there."""
    n = len(ranges_m)
    if n < cfg.match_min_inliers:
        return None
    U = np.empty((n, 2))
    U[:, 0], U[:, 1] = np.cos(bearings_rad), np.sin(bearings_rad)
    E = p_ne_m[None, :] + ranges_m[:, None] * U
    sn, se = math.sqrt(max(float(P_ne[0, 0]), 0.0)), math.sqrt(max(float(P_ne[1, 1]), 0.0))
    hn, he = min(3.0 * sn, cfg.match_max_m), min(3.0 * se, cfg.match_max_m)
    # only the boxes that an end point could reach
    reach = max(hn, he) + cfg.match_inlier_m
    e_lo, e_hi = E.min(axis=0) - reach, E.max(axis=0) + reach
    near = (hi[:, 0] >= e_lo[0]) & (lo[:, 0] <= e_hi[0]) & (hi[:, 1] >= e_lo[1])
    near &= lo[:, 1] <= e_hi[1]
    if not near.any():
        return None
    lo, hi = lo[near], hi[near]
    step = cfg.match_step_m
    kn, ke = math.ceil(hn / step), math.ceil(he / step)
    gn = np.arange(-kn, kn + 1) * step
    ge = np.arange(-ke, ke + 1) * step
    grid = np.stack(np.meshgrid(gn, ge, indexing="ij"), axis=-1).reshape(-1, 2)
    try:
        Pinv = np.linalg.inv(P_ne)
    except np.linalg.LinAlgError:
        return None
    s2 = cfg.match_endpoint_sigma_m**2
    c2 = cfg.match_inlier_m**2

    def fit(offsets: FloatArray, pts: FloatArray, dirs: FloatArray) -> FloatArray:
        d = endpoint_distance(pts[None, :, :] + offsets[:, None, :], dirs, lo, hi)
        out: FloatArray = np.minimum(d * d, c2).sum(axis=1) / s2
        return out

    def prior(offsets: FloatArray) -> FloatArray:
        out: FloatArray = np.einsum("gi,ij,gj->g", offsets, Pinv, offsets)
        return out

    sub, sub_u = E, U
    if n > _MATCH_POINTS:
        pick = np.linspace(0, n - 1, _MATCH_POINTS).round().astype(int)
        sub, sub_u = E[pick], U[pick]
    fit_c = fit(grid, sub, sub_u) * (n / len(sub))
    c = fit_c + prior(grid)
    best = int(np.argmin(c))
    # another local minimum (lower than its 8 neighbours) more than 1 m away, nearly as good
    cg = np.pad(c.reshape(len(gn), len(ge)), 1, constant_values=np.inf)
    core = cg[1:-1, 1:-1]
    is_min = np.ones(core.shape, dtype=bool)
    for dn in (-1, 0, 1):
        for de in (-1, 0, 1):
            if dn or de:
                is_min &= core <= cg[1 + dn : cg.shape[0] - 1 + dn, 1 + de : cg.shape[1] - 1 + de]
    far = np.hypot(*(grid - grid[best]).T) > 1.0
    rivals = c[is_min.reshape(-1) & far]
    if len(rivals) and float(rivals.min()) - float(c[best]) < cfg.match_margin:
        return None
    fine = grid[best] + _MATCH_FINE
    fit_f = fit(fine, E, U)
    offset = fine[int(np.argmin(fit_f + prior(fine)))]
    inliers = endpoint_distance(E + offset, U, lo, hi) <= cfg.match_inlier_m
    if int(inliers.sum()) < cfg.match_min_inliers:
        return None
    # the measurement: mean and covariance of the fit's likelihood (no prior) over both grids
    # (Olson 2009, sec. IV-C), each cell weighted by its area; the coarse cells the fine grid
    # covers are left out
    outer = (np.abs(grid - grid[best]) > 0.45).any(axis=1)
    pts = np.concatenate([fine, grid[outer]])
    f = np.concatenate([fit_f, fit_c[outer]])
    w = np.exp(-0.5 * (f - f.min())) * np.concatenate(
        [np.full(len(fine), 0.01), np.full(int(outer.sum()), step * step)]
    )
    w /= w.sum()
    mu = w @ pts
    dev = pts - mu
    cov = (dev * w[:, None]).T @ dev
    cov = cov * cfg.match_cov_scale + np.eye(2) * 0.05**2
    return ScanMatch(offset=offset, inliers=inliers, fix_offset=mu, fix_cov=cov)


def occluded(
    origin_ne_m: npt.ArrayLike,
    ranges_m: FloatArray,
    bearings_rad: FloatArray,
    centres_ne_m: npt.ArrayLike,
    radius_m: npt.ArrayLike | None,
    sector_width_rad: float,
) -> npt.NDArray[np.bool_]:
    """Which returns (``ranges_m``, ``bearings_rad`` (N,), from ``origin_ne_m``) may come from
    one of the discs (``centres_ne_m`` (K, 2), ``radius_m`` scalar or (K,)): the sector (its
    bearing +- half ``sector_width_rad``) meets the disc's angular extent and the return is no
    farther than the disc's far side. A disc that holds the origin hides every return up to
    its far side.

    Why: another drone in the scan is a return the box map cannot explain, and the per-return
    gate does not catch one that is short of a box by less than 3 sigma: several adjacent
    sectors of one close drone then pull the estimate towards it together. The drones' poses
    are on the bus, so their returns can be left out before the update instead (measured on
    the stub, these discs alone, before the scan match existed: 8- and 16-drone flights went
    from 0.45 and 0.46 x the raw error to 0.30 and 0.37 x). The loop passes them only once the
    estimate has locked on: from a GPS-level sigma the discs would be 5-7 m wide."""
    c = np.asarray(centres_ne_m, dtype=float).reshape(-1, 2)
    n = len(ranges_m)
    if not len(c) or not n:
        return np.zeros(n, dtype=bool)
    rad = np.broadcast_to(np.asarray(0.5 if radius_m is None else radius_m, dtype=float), (len(c),))
    o = np.asarray(origin_ne_m, dtype=float).reshape(2)
    dn, de = c[:, 0] - o[0], c[:, 1] - o[1]
    dist = np.hypot(dn, de)
    phi = np.arctan2(de, dn)
    half = np.where(dist > rad, np.arcsin(np.minimum(rad / np.maximum(dist, 1e-9), 1.0)), math.pi)
    off = np.abs((bearings_rad[:, None] - phi[None, :] + math.pi) % (2.0 * math.pi) - math.pi)
    hit = (off <= half[None, :] + 0.5 * sector_width_rad) & (
        ranges_m[:, None] <= (dist + rad)[None, :]
    )
    out: npt.NDArray[np.bool_] = hit.any(axis=1)
    return out


def extended_returns(
    ranges_m: FloatArray, bearings_rad: FloatArray, sector_width_rad: float, min_extent_m: float
) -> npt.NDArray[np.bool_]:
    """Which returns of a scan (every sector in order, inf where nothing) belong to a run of
    adjacent sectors (range steps under 1 m; around the end when the scan covers a full turn)
    whose sure width, ``(sectors - 2) x sector width x mean range``, is at least
    ``min_extent_m``: something wider than a drone.

    Why: a drone 0.5 m in radius fills up to three 5-degree sectors at 9 m; a scan match fed
    only such returns could place them on box faces from some offset of a GPS-level estimate
    (seen on the stub: four returns of two drones, no box in range, fitted 3.5 m off, a wrong
    lock that stayed for 20 s). The match uses the wide runs only: boxes seen over a metre and
    more."""
    n = len(ranges_m)
    out = np.zeros(n, dtype=bool)
    fin = np.isfinite(ranges_m) & np.isfinite(bearings_rad)
    if not fin.any():
        return out
    circular = n * sector_width_rad >= 2.0 * math.pi - 1e-6
    r = ranges_m.tolist()
    ok = fin.tolist()
    # runs of adjacent returns; a circular scan starts after a gap (if it has one)
    start = 0
    if circular and not all(ok):
        start = (ok.index(False) + 1) % n
    idx = [(start + k) % n for k in range(n)] if circular else list(range(n))
    run: list[int] = []

    def close(run: list[int]) -> None:
        if len(run) >= 3:
            mean_r = sum(r[i] for i in run) / len(run)
            if (len(run) - 2) * sector_width_rad * mean_r >= min_extent_m:
                out[run] = True

    for i in idx:
        if ok[i] and run and abs(r[i] - r[run[-1]]) < 1.0:
            run.append(i)
        else:
            close(run)
            run = [i] if ok[i] else []
    close(run)
    return out


def free_space_misses(
    p_ne_m: FloatArray,
    ranges_m: FloatArray,
    bearings_rad: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    sector_width_rad: float,
    range_max_m: float,
    cfg: EstimatorConfig,
) -> tuple[int, int]:
    """(sectors where the map, seen from ``p_ne_m``, puts a box in range but the scan has no
    return there or one beyond it by more than ``match_inlier_m``; sectors where the map puts a
    box in range). A return short of the box is no contradiction (something in front of it).

    Why: the scan match scores where the returns end, not where they do not. Returns of other
    drones alone could be placed on box faces by some offset of a GPS-level estimate (seen on
    the stub: four returns of two drones 9-10 m away, no box in range, fitted 3.5 m off); from
    such a place the map predicts boxes in sectors that saw nothing."""
    m = cfg.sector_subrays
    ang = (bearings_rad[:, None] + _subray_offsets(m, sector_width_rad)[None, :]).reshape(-1)
    rr, _ = raycast_boxes(p_ne_m, ang, lo, hi)
    r_hat = rr.reshape(len(bearings_rad), m).min(axis=1)
    predicted = r_hat < range_max_m - cfg.match_inlier_m
    misses = predicted & ~(ranges_m <= r_hat + cfg.match_inlier_m)  # inf: no return
    return int(misses.sum()), int(predicted.sum())


def _fuse_match(
    s: EstimatorState, m: ScanMatch, cfg: EstimatorConfig
) -> tuple[EstimatorState, int]:
    """The scan match as a north/east position fix of the vehicle (truth-relative like every
    range return: ``H = [I2 0]``, no bias), gated like a GPS fix; returns the state and the
    number of returns behind the fix (0: dropped)."""
    y = m.fix_offset  # z - H x: the fix is the estimate plus the offset
    if not (np.isfinite(y).all() and np.isfinite(m.fix_cov).all()):
        return s, 0
    PHt = s.P[:, 0:2]
    S = PHt[0:2] + m.fix_cov
    try:
        Sinv_y = np.linalg.solve(S, y)
    except np.linalg.LinAlgError:
        return s, 0
    if float(y @ Sinv_y) > cfg.gate_chi2:
        return s, 0
    K = np.linalg.solve(S, PHt.T).T  # P H^T S^-1 (S symmetric)
    P_new = s.P - K @ PHt.T
    return replace(s, x=s.x + K @ y, P=0.5 * (P_new + P_new.T)), int(m.inliers.sum())


def _range_update(
    x: FloatArray, P: FloatArray, J: FloatArray, y: FloatArray, r_var: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The Kalman update with ``H = [J 0]`` (rows touch only north/east: ``J`` (K, 2)), the
    innovation ``y`` (K,) and ``R = diag(r_var)``, in information form on the 2 x 2 block:
    with ``L = J^T R^-1 J`` and ``b = J^T R^-1 y``, the push-through identity
    ``J^T (J P_nn J^T + R)^-1 = (I + L P_nn)^-1 J^T R^-1`` turns the gain's K x K solve
    into the inverse of ``M = I + L P_nn`` (2 x 2, invertible: ``L`` is semidefinite and
    ``P_nn`` definite): ``x + P_:n M^-1 b`` and ``P - P_:n M^-1 L P_n:``, symmetrised. That
    is filterpy's ``update`` (Joseph form) for the optimal gain, to ~1e-12 (tested), in a
    few numpy calls on (9, 2) arrays whatever the number of rows."""
    w = 1.0 / r_var
    Jw = J * w[:, None]
    (l00, l01), (_, l11) = (Jw.T @ J).tolist()
    b0, b1 = (Jw.T @ y).tolist()
    (p00, p01), (p10, p11) = P[0:2, 0:2].tolist()
    # M = I + L P_nn and its inverse, on floats
    m00, m01 = 1.0 + l00 * p00 + l01 * p10, l00 * p01 + l01 * p11
    m10, m11 = l01 * p00 + l11 * p10, 1.0 + l01 * p01 + l11 * p11
    det = m00 * m11 - m01 * m10
    i00, i01, i10, i11 = m11 / det, -m01 / det, -m10 / det, m00 / det
    # G = M^-1 L (2 x 2) and M^-1 b
    G = np.array(
        [
            [i00 * l00 + i01 * l01, i00 * l01 + i01 * l11],
            [i10 * l00 + i11 * l01, i10 * l01 + i11 * l11],
        ]
    )
    Pn = P[:, 0:2]  # (9, 2): P H2^T
    dx = Pn @ np.array([i00 * b0 + i01 * b1, i10 * b0 + i11 * b1])
    P_new = P - Pn @ G @ Pn.T
    return x + dx, 0.5 * (P_new + P_new.T)
