"""Range-scan fusion against the known map: rows, the scan match, the other drones left out."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import update as kf_update

from mavswarm.onboard import estimator as est
from mavswarm.onboard import range_fusion as rf
from tests.mavswarm.onboard.estimator_data import (
    DT_S,
    SIGMA_H,
    SIGMA_V,
    Track,
    h_rms,
    random_state,
    synthetic,
)

PILLARS = np.array(
    [[[x - 1.0, y - 1.0, -30.0], [x + 1.0, y + 1.0, 0.0]] for x in (-8.0, 8.0) for y in (-8.0, 8.0)]
)


def scan(
    p: np.ndarray, yaw_rad: float = 0.3, max_m: float = 20.0, boxes: np.ndarray = PILLARS
) -> tuple[np.ndarray, np.ndarray]:
    """A 72-sector scan from the true position: each sector's minimum over three sub-rays,
    rounded to cm; the ray cast is the estimator's own (what a perfect map predicts)."""
    width = np.radians(5.0)
    bearings = yaw_rad + np.arange(72) * width
    ang = (bearings[:, None] + np.array([-1.0, 0.0, 1.0]) * width / 3).reshape(-1)
    r, _ = rf.raycast_boxes(p[:2], ang, boxes[:, 0, :2], boxes[:, 1, :2])
    r = r.reshape(72, 3).min(axis=1)
    return np.where(r <= max_m, np.round(r * 100) / 100, np.inf), bearings


def test_range_scans_against_the_map_remove_the_gps_bias() -> None:
    cfg = est.EstimatorConfig()
    tr = synthetic(5, 30.0)
    # fly a 4 m circle between the pillars instead, keeping the track's GPS and velocity noise
    w = 0.25
    t = tr.t_s[:, None]
    circle = np.hstack([4.0 * np.cos(w * t), 4.0 * np.sin(w * t), np.full_like(t, -10.0)])
    circle_v = np.hstack([-4.0 * w * np.sin(w * t), 4.0 * w * np.cos(w * t), 0.0 * t])
    tr = Track(
        tr.t_s,
        circle,
        circle + (tr.fix - tr.truth),
        circle_v + (tr.vel - np.gradient(tr.truth, DT_S, axis=0)),
    )
    s = est.init(0.0, tr.fix[0], tr.vel[0], cfg, h_acc_m=SIGMA_H, v_acc_m=SIGMA_V)
    err = []
    used = 0
    for k in range(1, len(tr.t_s)):
        s = est.predict(s, tr.t_s[k], cfg)
        s, _ = est.update_position(s, tr.fix[k], SIGMA_H, SIGMA_V, cfg)
        s, _ = est.update_velocity(s, tr.vel[k], 0.1, cfg)
        if k % 2 == 0:
            r, b = scan(tr.truth[k])
            r[5] = 0.5  # a return the map does not explain (another drone): gated out
            s, n = rf.update_ranges(s, r, b, PILLARS, cfg)
            used += n
        err.append(est.position_ned_m(s)[:2] - tr.truth[k, :2])
    e = np.array(err)[50:]  # after the first 5 s
    raw = (tr.fix - tr.truth)[51:, :2]
    assert used > 0
    assert h_rms(np.column_stack([e, np.zeros(len(e))])) < 0.2 * h_rms(
        np.column_stack([raw, np.zeros(len(raw))])
    )


def test_obstacle_distance_conversion() -> None:
    d = np.array([150, 2001, 65535, 10, 900])
    r, b = rf.ranges_from_obstacle_distance(d, 5.0, 0.0, 20, 2000, np.radians(90.0))
    assert r[0] == pytest.approx(1.5)
    assert np.isinf(r[1:4]).all()  # nothing in range, not measured, below the minimum
    assert b[4] == pytest.approx(np.radians(110.0))
    pts = rf.range_points_ned([1.0, 2.0, -5.0], r, b)
    assert pts.shape == (2, 3)
    assert pts[0] == pytest.approx([1.0, 3.5, -5.0])


def test_scan_layout_follows_common_xml() -> None:
    body, north, ned = 12, 0, 1  # MAV_FRAME_BODY_FRD, MAV_FRAME_GLOBAL, MAV_FRAME_LOCAL_NED
    assert rf.scan_layout(5, 0.0, 0.0, body) == rf.ScanLayout(5.0, 0.0, True, 72)
    # increment_f wins when non-zero; negative is anticlockwise; a full turn at most
    assert rf.scan_layout(5, -2.5, 10.0, north) == rf.ScanLayout(-2.5, 10.0, False, 72)
    assert rf.scan_layout(0, 10.0, 0.0, ned) == rf.ScanLayout(10.0, 0.0, False, 36)
    assert rf.scan_layout(7, 0.0, 350.0, body) == rf.ScanLayout(7.0, -10.0, True, 51)
    # no bearing can be given: no increment, non-finite floats, another frame
    assert rf.scan_layout(0, 0.0, 0.0, body) is None
    assert rf.scan_layout(5, math.nan, 0.0, body) is None
    assert rf.scan_layout(5, 0.0, math.inf, body) is None
    assert rf.scan_layout(5, 0.0, 0.0, 8) is None  # MAV_FRAME_BODY_NED


def test_raycast_equals_the_reference_on_random_inputs() -> None:
    """The per-axis ray cast against the (R, B, 2) reference, with axis-parallel rays, rays
    along a box face and origins inside a box."""
    rng = np.random.default_rng(2)
    for case in range(200):
        nb = int(rng.integers(1, 12))
        lo = rng.uniform(-10, 10, (nb, 2))
        hi = lo + rng.uniform(0.1, 4.0, (nb, 2))
        p = rng.uniform(-10, 10, 2)
        if case % 4 == 0 and nb:
            p = np.array([lo[0, 0], rng.uniform(-10, 10)])  # on a box's west plane
        if case % 4 == 1 and nb:
            p = np.array([rng.uniform(-10, 10), hi[-1, 1]])  # on a box's east plane
        if case % 5 == 0 and nb:
            p = 0.5 * (lo[0] + hi[0])  # inside a box
        ang = rng.uniform(-np.pi, np.pi, int(rng.integers(1, 40)))
        ang[: min(4, len(ang))] = [0.0, np.pi / 2, np.pi, -np.pi / 2][: min(4, len(ang))]
        r, n = rf.raycast_boxes(p, ang, lo, hi)
        r_ref, n_ref = rf.raycast_boxes_reference(p, ang, lo, hi)
        np.testing.assert_array_equal(r, r_ref)
        np.testing.assert_array_equal(n, n_ref)


def test_range_update_equals_filterpy_update() -> None:
    """The range fusion's closed form (rows on north/east only) against filterpy's ``update``
    with the full (K, 9) ``H`` and ``z = y + H x``."""
    rng = np.random.default_rng(17)
    for _ in range(200):
        s = random_state(rng)
        k = int(rng.integers(1, 13))
        J = rng.normal(size=(k, 2)) * rng.uniform(0.5, 3.0)
        y = rng.normal(0.0, 0.5, size=k)
        r_var = rng.uniform(0.01, 1.0, size=k)
        H = np.zeros((k, 9))
        H[:, 0:2] = J
        x_ref, P_ref = kf_update(s.x, s.P, y + H @ s.x, np.diag(r_var), H)
        P_ref = 0.5 * (P_ref + P_ref.T)
        x, P = rf._range_update(s.x, s.P, J, y, r_var)
        scale = float(np.abs(s.P).max())
        np.testing.assert_allclose(x, np.asarray(x_ref).reshape(-1), rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(P, P_ref, rtol=0, atol=1e-9 * scale)
        np.testing.assert_array_equal(P, P.T)


def _circle_hits(p: np.ndarray, bearings: np.ndarray, c: np.ndarray, rad: float) -> np.ndarray:
    """Range along each bearing from ``p`` to a disc (centre ``c``, radius ``rad``); inf: miss."""
    u = np.column_stack([np.cos(bearings), np.sin(bearings)])
    d = c - p[:2]
    along = u @ d
    miss2 = d @ d - along**2
    out = along - np.sqrt(np.maximum(rad * rad - miss2, 0.0))
    return np.where((miss2 <= rad * rad) & (along > 0), out, np.inf)


def test_returns_of_another_drone_are_left_out_with_its_pose() -> None:
    """A drone between this one and a pillar shortens a few sectors by ~3 m: within the gate of
    a GPS-level estimate, so fused they pull the estimate; with the drone's pose as an occluder
    those sectors are left out and the update lands near the truth. (The linearised update
    alone: no scan match, see the next test.)"""
    cfg = est.EstimatorConfig(match_above_sigma_m=math.inf)
    truth = np.array([0.0, 0.0, -10.0])
    r, b = scan(truth)
    other = np.array([5.0, 5.0])
    rc = _circle_hits(truth, b, other, 0.5)
    seen = rc < r
    assert seen.sum() >= 2  # the drone hides some of the pillar's returns
    r = np.minimum(r, rc)
    P = np.diag([1.5**2, 1.5**2, 2.0, 0.1, 0.1, 0.1, 1.0, 1.0, 2.0])
    start = est.EstimatorState(0.0, np.r_[truth + np.array([0.4, -0.3, 0.0]), np.zeros(6)], P)
    # the drone's pose as the bus has it: off by a metre, so its disc grows with both sigmas
    pose = other + np.array([0.6, -0.5])
    radius = cfg.occluder_radius_m + cfg.occluder_sigma_k * np.hypot(1.5, 1.0)
    hidden = rf.occluded(start.x[:2], r, b, pose[None], radius, np.radians(5.0))
    assert hidden[seen].all()
    assert not hidden.all()  # the other pillars' returns stay
    errs = {}
    for occ in (None, pose[None]):
        s, n = rf.update_ranges(
            start, r, b, PILLARS, cfg, occluders_ne_m=occ, occluder_radius_m=radius
        )
        assert n > 0
        errs[occ is None] = float(np.hypot(*(est.position_ned_m(s)[:2] - truth[:2])))
    assert errs[False] < 0.15
    assert errs[True] > 2.0 * errs[False]


def test_occluded_geometry() -> None:
    b = np.radians(np.arange(0.0, 360.0, 5.0))
    r = np.full(72, 4.5)
    # a disc straight north at 5 m, radius 1: +-11.5 deg plus half a sector
    h = rf.occluded([0.0, 0.0], r, b, [[5.0, 0.0]], 1.0, np.radians(5.0))
    assert set(np.degrees(b[h]).round().astype(int) % 360) == {350, 355, 0, 5, 10}
    # returns beyond the disc's far side passed it: not hidden
    assert not rf.occluded([0.0, 0.0], np.full(72, 6.5), b, [[5.0, 0.0]], 1.0, 0.087).any()
    # a disc that holds the origin hides every return up to its far side
    h = rf.occluded(
        [0.0, 0.0], np.r_[np.full(36, 1.0), np.full(36, 9.0)], b, [[0.5, 0]], 1.0, 0.087
    )
    assert h[:36].all()
    assert not h[36:].any()
    assert not rf.occluded([0.0, 0.0], r, b, np.zeros((0, 2)), None, 0.087).any()


# 4 m blocks: from the origin each fills 5-6 sectors, wide enough for the scan match
BLOCKS = np.array(
    [[[x - 2.0, y - 2.0, -30.0], [x + 2.0, y + 2.0, 0.0]] for x in (-8.0, 8.0) for y in (-8.0, 8.0)]
)


def _drone_and_pillars_scan() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    truth = np.array([0.0, 0.0, -10.0])
    r, b = scan(truth, boxes=BLOCKS)
    return truth, np.minimum(r, _circle_hits(truth, b, np.array([4.0, 4.0]), 0.5)), b


@pytest.mark.parametrize("off", [(2.0, -1.5), (-2.5, 2.5), (0.0, 3.0), (1.2, 0.4)])
def test_scan_match_locks_from_a_gps_level_estimate(off: tuple[float, float]) -> None:
    """From 1-4 m off with a GPS-level sigma, the match finds the offset (another drone in the
    scan is an outlier) and one update lands within 0.2 m, with no pose of that drone."""
    cfg = est.EstimatorConfig()
    truth, r, b = _drone_and_pillars_scan()
    P = np.diag([1.5**2, 1.5**2, 2.0, 0.1, 0.1, 0.1, 1.0, 1.0, 2.0])
    start = est.EstimatorState(0.0, np.r_[truth + np.array([*off, 0.0]), np.zeros(6)], P)
    fin = np.isfinite(r)
    m = rf.match_scan(
        start.x[:2], P[:2, :2], r[fin], b[fin], BLOCKS[:, 0, :2], BLOCKS[:, 1, :2], cfg
    )
    assert m is not None
    assert m.offset == pytest.approx(-np.array(off), abs=0.3)
    assert m.fix_offset == pytest.approx(-np.array(off), abs=0.3)
    s, n = rf.update_ranges(start, r, b, BLOCKS, cfg)
    assert n >= cfg.match_min_inliers
    assert np.hypot(*(est.position_ned_m(s)[:2] - truth[:2])) < 0.2
    assert est.position_sigma_m(s) < 0.5


def test_scan_match_refuses_two_places_that_fit() -> None:
    """Two equal boxes 4 m apart and a sensor that reaches only one: from an estimate half way
    between the two fits, nothing is fused; nearer the truth it locks on the right one."""
    cfg = est.EstimatorConfig()
    boxes = np.array([[[3.0, -1.0, -30.0], [5.0, 1.0, 0.0]], [[3.0, 3.0, -30.0], [5.0, 5.0, 0.0]]])
    truth = np.array([0.0, 0.0, -10.0])
    b = np.radians(np.arange(72) * 5.0)
    ang = (b[:, None] + np.array([-1.0, 0.0, 1.0]) * np.radians(5.0) / 3).reshape(-1)
    r, _ = rf.raycast_boxes(truth[:2], ang, boxes[:, 0, :2], boxes[:, 1, :2])
    r = r.reshape(72, 3).min(axis=1)
    r = np.where(r <= 4.0, np.round(r * 100) / 100, np.inf)  # the other box is out of range
    assert np.isfinite(r).sum() >= 6
    P = np.diag([1.5**2, 1.5**2, 2.0, 0.1, 0.1, 0.1, 1.0, 1.0, 2.0])
    mid = est.EstimatorState(0.0, np.r_[truth + np.array([0.0, 2.0, 0.0]), np.zeros(6)], P)
    s, n = rf.update_ranges(mid, r, b, boxes, cfg)
    assert n == 0
    assert s is mid
    near = est.EstimatorState(0.0, np.r_[truth + np.array([0.3, 0.4, 0.0]), np.zeros(6)], P)
    P_tight = P.copy()
    P_tight[:2, :2] = np.eye(2) * 0.8**2  # 3 sigma = 2.4 m: the other fit is outside
    near = est.EstimatorState(0.0, near.x, P_tight)
    s, n = rf.update_ranges(near, r, b, boxes, cfg)
    assert n > 0
    assert np.hypot(*(est.position_ned_m(s)[:2] - truth[:2])) < 0.2


def _endpoint_distance_slow(p: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    best = math.inf
    for a, z in zip(lo, hi, strict=True):
        q = np.clip(p, a, z)
        if (q == p).all():  # inside: march back along the ray until outside
            t = 0.0
            while ((p - t * u >= a) & (p - t * u <= z)).all():
                t += 1e-3
            best = min(best, t)
        elif (q - p) @ u >= -0.1:  # outside, the box not behind the end point
            best = min(best, float(np.hypot(*(q - p))))
    return best


def test_endpoint_distance_equals_a_plain_reference() -> None:
    rng = np.random.default_rng(3)
    lo = rng.uniform(-5, 5, (4, 2))
    hi = lo + rng.uniform(0.5, 3.0, (4, 2))
    pts = rng.uniform(-6, 9, (60, 2))
    ang = rng.uniform(-np.pi, np.pi, 60)
    ang[:4] = [0.0, np.pi / 2, np.pi, -np.pi / 2]  # axis-parallel rays
    u = np.column_stack([np.cos(ang), np.sin(ang)])
    u[:4] = np.round(u[:4])
    got = rf.endpoint_distance(pts, u, lo, hi)
    want = [_endpoint_distance_slow(p, d, lo, hi) for p, d in zip(pts, u, strict=True)]
    assert got == pytest.approx(want, abs=2e-3)
    assert np.isinf(rf.endpoint_distance(pts, u, lo[:0], hi[:0])).all()


def test_range_fusion_ignores_nan_bearings_and_degenerate_covariances() -> None:
    """A NaN heading (whatever a link sends) or a singular covariance fuses nothing; the state
    stays finite either way."""
    cfg = est.EstimatorConfig()
    truth, r, b = _drone_and_pillars_scan()
    P = np.diag([1.5**2, 1.5**2, 2.0, 0.1, 0.1, 0.1, 1.0, 1.0, 2.0])
    start = est.EstimatorState(0.0, np.r_[truth + np.array([1.0, 0.5, 0.0]), np.zeros(6)], P)
    s, n = rf.update_ranges(start, r, np.full_like(b, np.nan), BLOCKS, cfg)
    assert n == 0
    assert s is start
    b2 = b.copy()
    b2[::3] = np.nan  # some bearings lost: the rest still fuse
    s, n = rf.update_ranges(start, r, b2, BLOCKS, cfg)
    assert np.isfinite(s.x).all()
    assert np.isfinite(s.P).all()
    P1 = P.copy()
    P1[:2, :2] = [[2.0, 2.0], [2.0, 2.0]]  # rank 1: no scan match can be scored against it
    flat = est.EstimatorState(0.0, start.x, P1)
    s, n = rf.update_ranges(flat, r, b, BLOCKS, cfg)
    assert n == 0
    assert np.isfinite(s.x).all()


def test_a_scan_of_drones_alone_is_not_matched_onto_boxes() -> None:
    """The stub case: two drones 9-10 m away, no box in range. Their returns are narrower than
    a drone, so the scan match does not use them, and a GPS-level estimate is left alone
    whichever offset could have put them on a box face."""
    cfg = est.EstimatorConfig()
    boxes = np.array(
        [[[15.0, 7.0, -30.0], [17.0, 9.0, 0.0]], [[15.0, 15.0, -30.0], [17.0, 17.0, 0.0]]]
    )
    truth = np.array([3.9, 9.0, -9.0])
    b = np.radians(np.arange(72) * 5.0)
    r = np.full(72, np.inf)
    for c in (np.array([12.96, 11.38]), np.array([12.64, 3.98])):
        r = np.minimum(r, _circle_hits(truth, b, c, 0.5))
    r = np.where(r <= 10.0, np.round(r * 100) / 100, np.inf)
    assert 2 <= np.isfinite(r).sum() <= 6
    assert not rf.extended_returns(r, b, np.radians(5.0), cfg.match_min_extent_m).any()
    P = np.diag([1.6**2, 1.6**2, 2.0, 0.1, 0.1, 0.1, 1.0, 1.0, 2.0])
    for off in ((-0.2, 2.7), (1.0, -1.0), (-2.0, 0.5)):
        start = est.EstimatorState(0.0, np.r_[truth + np.array([*off, 0.0]), np.zeros(6)], P)
        s, n = rf.update_ranges(start, r, b, boxes, cfg, range_max_m=10.0)
        assert n == 0
        assert s is start


def test_extended_returns_are_runs_wider_than_a_drone() -> None:
    b = np.radians(np.arange(72) * 5.0)
    r = np.full(72, np.inf)
    r[10:13] = 9.5  # three sectors at 9.5 m: sure width 0.83 m
    r[30:37] = 4.0  # seven at 4 m: 1.75 m
    r[[70, 71, 0, 1, 2]] = 6.0  # five across the scan's end: 1.57 m
    r[50:56] = [5.0, 5.1, 5.2, 8.0, 8.1, 8.2]  # a 3 m step: two runs of three at 5 and 8 m
    got = rf.extended_returns(r, b, np.radians(5.0), 1.0)
    assert set(np.nonzero(got)[0]) == {*range(30, 37), 70, 71, 0, 1, 2}
    # not a full turn: no wrap-around
    got = rf.extended_returns(r[:60], b[:60], np.radians(5.0), 1.0)
    assert set(np.nonzero(got)[0]) == set(range(30, 37))


def test_free_space_misses_count_the_boxes_a_scan_did_not_see() -> None:
    cfg = est.EstimatorConfig()
    truth = np.array([0.0, 0.0, -10.0])
    r, b = scan(truth, boxes=BLOCKS, max_m=12.0)
    lo, hi = BLOCKS[:, 0, :2], BLOCKS[:, 1, :2]
    misses, predicted = rf.free_space_misses(truth[:2], r, b, lo, hi, np.radians(5.0), 12.0, cfg)
    assert predicted > 10
    assert misses == 0
    # from 3 m east the map puts boxes where the scan saw nothing
    misses, _ = rf.free_space_misses(
        truth[:2] + np.array([0.0, 3.0]), r, b, lo, hi, np.radians(5.0), 12.0, cfg
    )
    assert misses > 4
    # a drone in front of a box is no contradiction
    r2 = np.minimum(r, _circle_hits(truth, b, np.array([4.0, 4.0]), 0.5))
    assert rf.free_space_misses(truth[:2], r2, b, lo, hi, np.radians(5.0), 12.0, cfg)[0] == 0
