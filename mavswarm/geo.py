"""Local tangent-plane <-> geodetic conversion around a home point.

The azimuthal equidistant projection that PX4 uses for its local frame (``map_projection`` in
PX4's ``geo`` library), on a spherical earth of radius 6 371 000 m. Good to centimetres over the
few kilometres a swarm covers. Vectorised: every function takes arrays of any shape.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

EARTH_RADIUS_M = 6_371_000.0
FloatArray = npt.NDArray[np.float64]


def ne_to_latlon(
    north_m: npt.ArrayLike, east_m: npt.ArrayLike, home_lat_deg: float, home_lon_deg: float
) -> tuple[FloatArray, FloatArray]:
    """Project local north/east offsets (m) to latitude/longitude (degrees)."""
    x = np.asarray(north_m, dtype=float) / EARTH_RADIUS_M
    y = np.asarray(east_m, dtype=float) / EARTH_RADIUS_M
    lat0 = np.radians(home_lat_deg)
    lon0 = np.radians(home_lon_deg)
    c = np.hypot(x, y)
    sin_c, cos_c = np.sin(c), np.cos(c)
    safe_c = np.where(c > 0, c, 1.0)
    lat = np.where(
        c > 0,
        np.arcsin(cos_c * np.sin(lat0) + x * sin_c * np.cos(lat0) / safe_c),
        lat0,
    )
    lon = np.where(
        c > 0,
        lon0 + np.arctan2(y * sin_c, c * np.cos(lat0) * cos_c - x * np.sin(lat0) * sin_c),
        lon0,
    )
    return np.degrees(lat), np.degrees(lon)


def latlon_to_ne(
    lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike, home_lat_deg: float, home_lon_deg: float
) -> tuple[FloatArray, FloatArray]:
    """Inverse of :func:`ne_to_latlon`: latitude/longitude (degrees) to north/east (m)."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    lat0 = np.radians(home_lat_deg)
    lon0 = np.radians(home_lon_deg)
    cos_d_lon = np.cos(lon - lon0)
    arg = np.clip(np.sin(lat0) * np.sin(lat) + np.cos(lat0) * np.cos(lat) * cos_d_lon, -1.0, 1.0)
    c = np.arccos(arg)
    k = np.where(np.abs(c) > 1e-12, c / np.where(np.sin(c) == 0, 1.0, np.sin(c)), 1.0)
    north = k * (np.cos(lat0) * np.sin(lat) - np.sin(lat0) * np.cos(lat) * cos_d_lon)
    east = k * np.cos(lat) * np.sin(lon - lon0)
    return north * EARTH_RADIUS_M, east * EARTH_RADIUS_M


def latlon_to_ne_float(
    lat_deg: float, lon_deg: float, home_lat_deg: float, home_lon_deg: float
) -> tuple[float, float]:
    """:func:`latlon_to_ne` for one point, on floats (the same formula, about ten times
    cheaper than the array version on a single point: the onboard loop converts every
    position message)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    lat0, lon0 = math.radians(home_lat_deg), math.radians(home_lon_deg)
    cos_d_lon = math.cos(lon - lon0)
    sin_lat0, cos_lat0 = math.sin(lat0), math.cos(lat0)
    sin_lat, cos_lat = math.sin(lat), math.cos(lat)
    arg = min(max(sin_lat0 * sin_lat + cos_lat0 * cos_lat * cos_d_lon, -1.0), 1.0)
    c = math.acos(arg)
    sin_c = math.sin(c)
    k = c / (1.0 if sin_c == 0 else sin_c) if abs(c) > 1e-12 else 1.0
    north = k * (cos_lat0 * sin_lat - sin_lat0 * cos_lat * cos_d_lon)
    east = k * cos_lat * math.sin(lon - lon0)
    return north * EARTH_RADIUS_M, east * EARTH_RADIUS_M


def ne_to_latlon_float(
    north_m: float, east_m: float, home_lat_deg: float, home_lon_deg: float
) -> tuple[float, float]:
    """:func:`ne_to_latlon` for one point, on floats (the same formula; the onboard loop
    converts its pose for the bus every position message)."""
    x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
    lat0, lon0 = math.radians(home_lat_deg), math.radians(home_lon_deg)
    c = math.hypot(x, y)
    if not c > 0:
        return math.degrees(lat0), math.degrees(lon0)
    sin_c, cos_c = math.sin(c), math.cos(c)
    sin_lat0, cos_lat0 = math.sin(lat0), math.cos(lat0)
    lat = math.asin(cos_c * sin_lat0 + x * sin_c * cos_lat0 / c)
    lon = lon0 + math.atan2(y * sin_c, c * cos_lat0 * cos_c - x * sin_lat0 * sin_c)
    return math.degrees(lat), math.degrees(lon)


def deg_to_e7(deg: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Degrees to MAVLink's int32 degE7, rounded to nearest."""
    return np.rint(np.asarray(deg, dtype=float) * 1e7).astype(np.int64)
