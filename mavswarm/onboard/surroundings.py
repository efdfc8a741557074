"""What is around a vehicle, in its loop's NED frame: the other drones and the range returns.

The onboard loop (:mod:`mavswarm.onboard.loop`) asks three things of its surroundings every
control tick, each answered here by a function of what the loop has received (no state, no
IO; the loop keeps the newest scan and the bus keeps the poses):

* :func:`neighbours`: the other drones' live bus poses that can matter to the planner and the
  safety filter this tick, placed in the frame and aged to when the command acts, and the
  distance to the nearest one;
* :func:`range_points`: an OBSTACLE_DISTANCE scan's returns as world points about where the
  vehicle was when the scan was taken, those that no known box explains pulled in by the
  distance an unseen drone could have closed since (and returned apart);
* :func:`occluders`: the drones the range sensor may see, as discs the range fusion
  (:func:`mavswarm.onboard.range_fusion.update_ranges`) leaves out;
* :func:`occupant`: what, if anything, occupies a PoI the vehicle cannot reach (the loop's
  rule for blocked PoI).

Bus poses are geodetic (each autopilot's LOCAL_NED origin is its own); the frame is the
loop's :class:`~mavswarm.onboard.task.LocalFrame`. In a large swarm most drones are far away,
so the cuts run first on floats with the equirectangular approximation about the frame's
origin, its error bound (:attr:`LocalFrame.equirect`) added to every reach, and only the drones
kept are placed by the frame's projection. References: MAVLink OBSTACLE_DISTANCE (common.xml:
``max_distance + 1`` = no obstacle, ``UINT16_MAX`` = unknown); the reach of a neighbour is
:func:`mavswarm.onboard.navfield.neighbour_reach_m`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from mavswarm.geo import latlon_to_ne_float
from mavswarm.mavlink.targeting import Message
from mavswarm.onboard import estimator as est
from mavswarm.onboard import navfield
from mavswarm.onboard import planner as pl
from mavswarm.onboard import range_fusion as rf
from mavswarm.onboard.bus import PoseMsg
from mavswarm.onboard.loop_types import LoopConfig
from mavswarm.onboard.task import LocalFrame

FloatArray = npt.NDArray[np.float64]

NO_POINTS = np.zeros((0, 3))
NO_POINTS.setflags(write=False)


def neighbours(
    poses: Sequence[PoseMsg],
    frame: LocalFrame,
    pos: FloatArray,
    vel: FloatArray,
    sigma_m: float,
    lead_s: float,
    cfg: LoopConfig,
    now_unix_s: float,
) -> tuple[list[pl.Neighbour], float]:
    """The poses that can matter this tick, as planner neighbours, and the distance to the
    nearest of all (inf: none). Each is aged by ``lead_s`` (the planner plans from where
    everyone will be when the command acts); those farther than
    :func:`navfield.neighbour_reach_m` are left out: no row of the safety filter and no term
    of either planner could change for them."""
    if not poses:
        return [], math.inf
    lead_max = cfg.actuation_lag_s + cfg.stale_pose_s
    vx, vy, vz = vel.tolist()
    shift = math.sqrt(vx * vx + vy * vy + vz * vz) * lead_max
    px, py, pz = pos.tolist()
    home = frame.home
    lat0, lon0, alt0 = home.lat_deg, home.lon_deg, home.alt_m
    k_n, k_e, err = frame.equirect
    pp = px * px + py * py
    reach_of = navfield.NeighbourReach.of(cfg.planner, sigma_m, shift, cfg.stale_pose_s)
    sep2 = math.inf
    kept: list[tuple[PoseMsg, float]] = []
    for p in poses:
        n = (p.lat_deg - lat0) * k_n
        e = (p.lon_deg - lon0) * k_e
        dn, de = n - px, e - py
        d2 = dn * dn + de * de
        age = now_unix_s - p.t_unix_s
        if age < 0.0:
            age = 0.0
        ux, uy, uz = p.vel_ned_m_s
        speed = math.sqrt(ux * ux + uy * uy + uz * uz)
        reach = reach_of.reach_m(p.sigma_m, speed, age + lead_max)
        reach += (n * n + e * e + pp) * err
        if d2 <= reach * reach:
            kept.append((p, age))
        else:
            dd = (alt0 - p.alt_amsl_m) - pz
            d2 += dd * dd
            if d2 < sep2:
                sep2 = d2
    out = []
    for p, age in kept:  # placed exactly, by the frame's projection (LocalFrame.to_ned)
        n, e = latlon_to_ne_float(p.lat_deg, p.lon_deg, lat0, lon0)
        d = alt0 - p.alt_amsl_m
        out.append(
            pl.Neighbour(
                sysid=p.sysid,
                pos_ned_m=np.array((n, e, d)),
                vel_ned_m_s=np.array(p.vel_ned_m_s, dtype=float),
                sigma_m=p.sigma_m,
                age_s=age + lead_s,
            )
        )
        dn, de, dd = n - px, e - py, d - pz
        d2 = dn * dn + de * de + dd * dd
        if d2 < sep2:
            sep2 = d2
    return out, math.sqrt(sep2)


def placed(pose: PoseMsg, frame: LocalFrame, now_unix_s: float) -> pl.Neighbour:
    """One bus pose in ``frame``, aged by how old it is (a lost drone's: where it was last
    seen)."""
    ned = frame.to_ned(
        np.array([pose.lat_deg]), np.array([pose.lon_deg]), np.array([pose.alt_amsl_m])
    )
    return pl.Neighbour(
        sysid=pose.sysid,
        pos_ned_m=np.asarray(ned[0], dtype=float),
        vel_ned_m_s=np.asarray(pose.vel_ned_m_s, dtype=float),
        sigma_m=pose.sigma_m,
        age_s=max(0.0, now_unix_s - pose.t_unix_s),
    )


def occluders(
    poses: Sequence[PoseMsg],
    frame: LocalFrame,
    s: est.EstimatorState,
    range_max_m: float,
    cfg: LoopConfig,
    now_unix_s: float,
) -> tuple[FloatArray | None, FloatArray | None]:
    """The other drones the range sensor may see from the estimate ``s``, as (centres,
    radii) discs for :func:`rf.occluded`: each pose moved on by its velocity for its age
    (at most ``neighbour_max_age_s``), its radius the body plus ``occluder_sigma_k`` sigmas
    of the relative position (both estimates, and the pose's motion unknown beyond its age);
    those beyond the scan's range or more than 2 m above or below are left out. (None, None)
    when there is none or the fusion will not use them: only its linearised rows do, and
    those run below ``match_above_sigma_m`` (sqrt(trace) <= sqrt(2) x the major axis)."""
    ecfg = cfg.estimator
    own = est.position_sigma_m(s)
    if own > math.sqrt(2.0) * ecfg.match_above_sigma_m or not poses:
        return None, None
    px, py, pz = s.x[0:3].tolist()
    home = frame.home
    k_n, k_e, err = frame.equirect
    lat0, lon0, alt0 = home.lat_deg, home.lon_deg, home.alt_m
    pp = px * px + py * py
    r0, k = ecfg.occluder_radius_m, ecfg.occluder_sigma_k
    own2 = own * own
    max_age = cfg.neighbour_max_age_s
    centres: list[tuple[float, float]] = []
    radii: list[float] = []
    for p in poses:
        age = min(max(0.0, now_unix_s - p.t_unix_s), max_age)
        vn, ve, _ = p.vel_ned_m_s
        n = (p.lat_deg - lat0) * k_n + vn * age
        e = (p.lon_deg - lon0) * k_e + ve * age
        r = r0 + k * math.sqrt(own2 + p.sigma_m * p.sigma_m) + (n * n + e * e + pp) * err
        dn, de = n - px, e - py
        reach = range_max_m + r
        if abs((alt0 - p.alt_amsl_m) - pz) > 2.0 + r or dn * dn + de * de > reach * reach:
            continue
        centres.append((n, e))
        radii.append(r)
    if not centres:
        return None, None
    return np.array(centres), np.array(radii)


def scan_rays(m: Message, layout: rf.ScanLayout) -> tuple[FloatArray, FloatArray] | None:
    """The returns of one OBSTACLE_DISTANCE that are in range: (metres, bearings in radians
    from the heading or from north, as ``layout`` says); None when none is."""
    d = np.asarray(m.distances[: layout.sectors], dtype=float)
    ok = (d >= m.min_distance) & (d <= m.max_distance) & (d != 0xFFFF)
    if not ok.any():
        return None
    k = np.arange(len(d))
    return d[ok] / 100.0, np.radians(layout.offset_deg + layout.increment_deg * k)[ok]


def range_points(
    rays: tuple[FloatArray, FloatArray],
    heading_rad: float,
    pos: FloatArray,
    vel: FloatArray,
    age_s: float,
    boxes_ned_m: FloatArray,
    cfg: LoopConfig,
    sigma_m: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """A scan's returns (:func:`scan_rays`, bearings turned by ``heading_rad``) as world NED
    points, and those of them no known box explains.

    The returns are measured from where the vehicle was when the scan was taken, ``age_s``
    ago: they are placed about that position (``pos - vel * age``), not about the current
    one, which would move every obstacle ahead by the distance flown since (0.4 m at 2 m/s),
    margin the safety filter does not have.

    A return farther than a grid cell plus ``sigma_m`` from every box of ``boxes_ned_m`` may
    be another vehicle, one the bus no longer reports (a lost drone drifting on its last
    command until its autopilot's failsafe stops it): such a return is moved towards this
    vehicle by the distance it could have covered at cruise speed since the scan and during
    the coming tick. The second array holds those returns where they were seen (a copy)."""
    r, base = rays
    age = max(age_s, 0.0)
    ang = base + heading_rad if heading_rad else base
    pts = np.empty((len(r), 3))
    pts[:, 0] = r * np.cos(ang)
    pts[:, 0] += float(pos[0]) - float(vel[0]) * age  # about where the scan was taken
    pts[:, 1] = r * np.sin(ang)
    pts[:, 1] += float(pos[1]) - float(vel[1]) * age
    pts[:, 2] = float(pos[2])
    planner = cfg.planner
    if len(boxes_ned_m):
        # distance to the nearest box (np.clip and np.linalg.norm without their wrappers)
        p2 = pts[:, None, :2]
        dq = np.minimum(np.maximum(p2, boxes_ned_m[None, :, 0, :2]), boxes_ned_m[None, :, 1, :2])
        dq -= p2
        gap2 = np.einsum("ijk,ijk->ij", dq, dq).min(axis=1)
        moving = gap2 > (planner.grid_resolution_m + sigma_m) ** 2
        if not moving.any():
            return pts, NO_POINTS
    else:
        moving = np.ones(len(pts), dtype=bool)
    unexplained = pts[moving]  # a copy (boolean index)
    shift = planner.speed_m_s * (age + planner.dt_s)
    off = pts[moving, :2] - pos[None, :2]
    dist = np.sqrt(np.einsum("ij,ij->i", off, off))
    keep = np.maximum(dist - shift, 0.05) / np.maximum(dist, 1e-9)
    pts[moving, :2] = pos[None, :2] + off * keep[:, None]
    return pts, unexplained


def occupant(
    goal_ned_m: FloatArray,
    unexplained: FloatArray,
    lost: Sequence[pl.Neighbour],
    reach_m: float,
    cfg: LoopConfig,
) -> str | None:
    """What evidently occupies the PoI at ``goal_ned_m``, horizontally within ``reach_m`` of
    it (None: nothing): a range return no known box explains (``unexplained``, from
    :func:`range_points`), or a lost vehicle's last pose (``lost``, in order) with the drift
    its last reported velocity allows until an autopilot's failsafe stops it
    (``lost_drift_s``), plus 1 m."""
    gx, gy = float(goal_ned_m[0]), float(goal_ned_m[1])
    if len(unexplained):
        near = np.hypot(unexplained[:, 0] - gx, unexplained[:, 1] - gy) <= reach_m
        if near.any():
            return "range returns no known box explains"
    goal = goal_ned_m[:2]
    for nb in lost:
        q = nb.pos_ned_m[:2]
        u = nb.vel_ned_m_s[:2] * cfg.lost_drift_s
        k = float(np.clip(np.dot(goal - q, u) / max(float(u @ u), 1e-9), 0, 1))
        if float(np.linalg.norm(goal - q - k * u)) <= reach_m + 1.0:
            return f"lost vehicle {nb.sysid}"
    return None
