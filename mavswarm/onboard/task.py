"""A vehicle's task as the onboard loop reads it from the vehicle's own mission (its
NAV_WAYPOINT items in order as PoI, then the mission's end: RTL or LAND), and the local NED
frame about a fixed geodetic origin the loop works in.

Reference: the MAVLink mission protocol (ArduPilot keeps its home at seq 0; item frames and
the ``_INT`` coordinate encoding), MAV_CMD_NAV_WAYPOINT / NAV_RETURN_TO_LAUNCH / NAV_LAND.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mavswarm.geo import (
    EARTH_RADIUS_M,
    latlon_to_ne,
    latlon_to_ne_float,
    ne_to_latlon,
    ne_to_latlon_float,
)
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MissionItem, coordinate_from_int
from mavswarm.onboard.loop_types import (
    PreflightRefused,
)
from mavswarm.scenario import Home

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LocalFrame:
    """A NED frame about a geodetic origin (``mavswarm.geo``'s azimuthal equidistant
    projection; down = origin altitude - AMSL altitude)."""

    home: Home

    @functools.cached_property
    def equirect(self) -> tuple[float, float, float]:
        """(metres per degree north, per degree east, the error factor) of the equirectangular
        approximation about the origin: ``n ~ (lat - lat0) k_n``, ``e ~ (lon - lon0) k_e``,
        off the projection by at most ``(|p|^2 + |q|^2) * factor`` for two points ``p``,
        ``q`` (second order in the distance from the origin: ``(1 + |tan lat0|) / R``). The
        loop's float first cuts over the bus poses use it."""
        k_n = math.radians(1.0) * EARTH_RADIUS_M
        lat = math.radians(self.home.lat_deg)
        return k_n, k_n * math.cos(lat), (1.0 + abs(math.tan(lat))) / EARTH_RADIUS_M

    def to_ned(
        self, lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike, alt_amsl_m: npt.ArrayLike
    ) -> FloatArray:
        if type(lat_deg) is float and type(lon_deg) is float and type(alt_amsl_m) is float:
            n1, e1 = latlon_to_ne_float(lat_deg, lon_deg, self.home.lat_deg, self.home.lon_deg)
            return np.array([n1, e1, self.home.alt_m - alt_amsl_m])
        n, e = latlon_to_ne(lat_deg, lon_deg, self.home.lat_deg, self.home.lon_deg)
        d = self.home.alt_m - np.asarray(alt_amsl_m, dtype=float)
        return np.stack(np.broadcast_arrays(n, e, d), axis=-1).astype(float)

    def to_geodetic(self, ned_m: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        p = np.asarray(ned_m, dtype=float)
        if p.shape == (3,):  # one point (the loop's pose, every position message): on floats
            n1, e1, d1 = p.tolist()
            lat1, lon1 = ne_to_latlon_float(n1, e1, self.home.lat_deg, self.home.lon_deg)
            return np.asarray(lat1), np.asarray(lon1), np.asarray(self.home.alt_m - d1)
        lat, lon = ne_to_latlon(p[..., 0], p[..., 1], self.home.lat_deg, self.home.lon_deg)
        return lat, lon, self.home.alt_m - p[..., 2]


@dataclass(frozen=True)
class Task:
    """The vehicle's task as read from its mission: PoI (geodetic, AMSL) in visiting order, the
    take-off altitude and how the mission ends (``rtl``, ``land``; ``none`` lands too)."""

    pois: tuple[tuple[float, float, float], ...]
    takeoff_alt_m: float | None
    finish: str


def task_from_mission(
    items: Sequence[MissionItem], *, home_alt_amsl_m: float, autopilot: int, sysid: int = 0
) -> Task:
    """Read a downloaded mission: NAV_WAYPOINT items in order are the PoI; NAV_TAKEOFF gives
    the take-off altitude; the last NAV_RETURN_TO_LAUNCH / NAV_LAND the end. ArduPilot's item 0
    (home) is skipped. Raises :class:`PreflightRefused` (``no-mission``) on an item whose frame
    it cannot place or a mission without waypoints."""
    pois: list[tuple[float, float, float]] = []
    takeoff: float | None = None
    finish = "none"
    rel = {mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
    amsl = {mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT}
    for k, it in enumerate(items):
        if k == 0 and autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
            continue  # ArduPilot's home
        if it.command == mav.MAV_CMD_NAV_TAKEOFF:
            takeoff = float(it.z) if it.frame in rel else None
        elif it.command == mav.MAV_CMD_NAV_WAYPOINT:
            if it.frame not in rel | amsl:
                raise PreflightRefused(
                    sysid,
                    "no-mission",
                    f"mission item {it.seq}: frame {it.frame} not supported (global frames only)",
                )
            lat = coordinate_from_int(it.frame, it.x)
            lon = coordinate_from_int(it.frame, it.y)
            alt = float(it.z) + (home_alt_amsl_m if it.frame in rel else 0.0)
            pois.append((lat, lon, alt))
        elif it.command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            finish = "rtl"
        elif it.command == mav.MAV_CMD_NAV_LAND:
            finish = "land"
    if not pois:
        raise PreflightRefused(
            sysid, "no-mission", f"the vehicle's mission ({len(items)} items) has no NAV_WAYPOINT"
        )
    return Task(tuple(pois), takeoff, finish)


def arrival_radius_m(
    gamma_m: float, sigma_h_m: float, sigma_v_m: float, *, sigma_k: float, max_frac: float
) -> float:
    """How close the *estimated* position must come to a PoI to count it mapped.

    A PoI is reached when the true position is within ``gamma_m`` of it (3D). The loop only
    knows its estimate, which is off by about the 1-sigma radius ``hypot(sigma_h_m,
    sigma_v_m)`` (horizontal radius, vertical sigma). Requiring the estimate to be within
    ``gamma_m - margin`` with ``margin = sigma_k * radius`` leaves that much room for the
    error (by the triangle inequality the truth is then within ``gamma_m`` whenever the error
    is within the margin). The margin is bounded by ``max_frac * gamma_m`` so that a poor
    estimate (the raw fix, a filter just after a reset) asks for a closer approach, never for
    an impossible one. A non-finite sigma counts as the bound."""
    if not 0.0 <= max_frac < 1.0:
        raise ValueError(f"max_frac must lie in [0, 1), got {max_frac}")
    if sigma_k < 0.0:
        raise ValueError(f"sigma_k must be >= 0, got {sigma_k}")
    bound = max_frac * gamma_m
    radius = math.hypot(sigma_h_m, sigma_v_m)
    margin = min(sigma_k * radius, bound) if math.isfinite(radius) else bound
    return gamma_m - margin
