"""The position messages of many vehicles at once: GLOBAL_POSITION_INT, LOCAL_POSITION_NED,
ATTITUDE (10 Hz), GPS_RAW_INT (5 Hz) and VFR_HUD (4 Hz), four fifths of the stub's default
telemetry, computed with one numpy expression per field for every vehicle that has them due,
saturated to their wire types in the same way, and built without the per-message saturating
pass (ground speed and course stay per vehicle in :mod:`math`, as the builders compute them).

The numbers are those of the per-vehicle builders in :mod:`sim.telemetry` (the same IEEE
operations element by element; rounding with :func:`numpy.rint`, which rounds half to even as
Python's :func:`round` does; integer fields truncated and clamped as
:func:`sim.wire.saturate` does). A row whose value cannot be saturated (NaN in an integer
field) is left out: the per-vehicle builder then builds that message and its error is
contained as before. :func:`prebuild` returns ``{msgid: {vehicle index: message}}``; the
builders in :mod:`sim.telemetry` take their message from there when it holds one.

Message contents: MAVLink common.xml (GLOBAL_POSITION_INT: degE7, mm, cm/s, cdeg heading;
LOCAL_POSITION_NED: m, m/s; ATTITUDE: rad, rad/s; GPS_RAW_INT with a 2D or 3D fix, the no-fix
form is left to the builder; VFR_HUD), as :mod:`sim.telemetry` documents them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.targeting import Message
from sim.wire import _INT_RANGES, FLOAT32_MAX, saturate

if TYPE_CHECKING:
    from sim.telemetry import Sources, TelemetryView
    from sim.vehicle import Vehicle

FloatArray = npt.NDArray[np.float64]

GPI = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
LPN = mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED
ATT = mav.MAVLINK_MSG_ID_ATTITUDE
GPS = mav.MAVLINK_MSG_ID_GPS_RAW_INT
VFR = mav.MAVLINK_MSG_ID_VFR_HUD
BATCHED = (GPI, LPN, ATT, GPS, VFR)
MIN_ROWS = 8  # below this many vehicles numpy's call overhead outweighs the batch


def sat_int(x: FloatArray, wire: str) -> tuple[list[int], npt.NDArray[np.bool_]]:
    """Float values saturated to an integer wire type as :func:`sim.wire.saturate` does
    (truncated towards zero, clamped); the mask tells the rows that are NaN (those cannot be
    saturated: their values in the list are meaningless)."""
    lo, hi = _INT_RANGES[wire]
    bad = np.isnan(x)
    y = np.where(bad, 0.0, x)
    y = np.where(y <= lo, lo, np.where(y >= hi, hi, np.trunc(y)))
    return y.astype(np.int64).tolist(), bad


def sat_float(x: FloatArray) -> list[float]:
    """Float values saturated to float32 as :func:`sim.wire.saturate` does (NaN and
    infinities kept, finite values beyond float32 clamped)."""
    big = np.isfinite(x) & (np.abs(x) > FLOAT32_MAX)
    if big.any():
        x = np.where(big, np.copysign(FLOAT32_MAX, x), x)
    out: list[float] = x.tolist()
    return out


def _round(x: FloatArray) -> FloatArray:
    """:func:`sim.telemetry._round` element by element (round half to even where finite)."""
    return np.asarray(np.where(np.isfinite(x), np.rint(x), x))


def prebuild(
    sw: Sources,
    view: TelemetryView,
    vehicles: Sequence[Vehicle],
    wanted: Sequence[tuple[int, Sequence[int]]],
) -> dict[int, dict[int, Message]]:
    """The batched messages of this telemetry step for the vehicles that have them due
    (``wanted``: (vehicle index, due message ids)); none for fewer than :data:`MIN_ROWS`."""
    out: dict[int, dict[int, Message]] = {}
    for msgid in BATCHED:
        rows = [i for i, ids in wanted if msgid in ids and not vehicles[i].failed]
        if len(rows) >= MIN_ROWS:
            out[msgid] = _BUILDERS[msgid](sw, view, vehicles, np.array(rows))
    return out


def _global_position_int(
    sw: Sources, view: TelemetryView, vehicles: Sequence[Vehicle], rows: npt.NDArray[np.int64]
) -> dict[int, Message]:
    est = view.est_array[rows]
    vel = view.vel_array[rows]
    home_down = np.array([float(vehicles[i].home_ned[2]) for i in rows])
    hdg = _round(np.degrees(view.yaw_array[rows]) % 360.0 * 100) % 36000
    cols = [
        sat_int(view.lat_array[rows] * 1e7, "int32_t"),
        sat_int(view.lon_array[rows] * 1e7, "int32_t"),
        sat_int(view.alt_array[rows] * 1000, "int32_t"),
        sat_int((home_down - est[:, 2]) * 1000, "int32_t"),
        sat_int(_round(vel[:, 0] * 100), "int16_t"),
        sat_int(_round(vel[:, 1] * 100), "int16_t"),
        sat_int(_round(vel[:, 2] * 100), "int16_t"),
        sat_int(hdg, "uint16_t"),
    ]
    bad = np.logical_or.reduce([b for _, b in cols])
    cls: Any = mav.MAVLink_global_position_int_message
    t = sw.clock.time_boot_ms
    values = zip(*(c for c, _ in cols), strict=True)
    return {
        int(i): cls(t, *vals)
        for i, vals, b in zip(rows.tolist(), values, bad.tolist(), strict=True)
        if not b
    }


def _local_position_ned(
    sw: Sources, view: TelemetryView, vehicles: Sequence[Vehicle], rows: npt.NDArray[np.int64]
) -> dict[int, Message]:
    est = view.est_array[rows]
    vel = view.vel_array[rows]
    cols = [sat_float(est[:, k]) for k in range(3)] + [sat_float(vel[:, k]) for k in range(3)]
    cls: Any = mav.MAVLink_local_position_ned_message
    t = sw.clock.time_boot_ms
    return {
        int(i): cls(t, *vals)
        for i, vals in zip(rows.tolist(), zip(*cols, strict=True), strict=True)
    }


def _attitude(
    sw: Sources, view: TelemetryView, vehicles: Sequence[Vehicle], rows: npt.NDArray[np.int64]
) -> dict[int, Message]:
    roll = sat_float(sw.roll_rad[rows])
    pitch = sat_float(sw.pitch_rad[rows])
    yaw = sat_float(view.yaw_array[rows])
    rate = sat_float(sw.state.yaw_rate_rad_s[rows])
    cls: Any = mav.MAVLink_attitude_message
    t = sw.clock.time_boot_ms
    return {
        int(i): cls(t, r, p, y, 0.0, 0.0, w)
        for i, r, p, y, w in zip(rows.tolist(), roll, pitch, yaw, rate, strict=True)
    }


def _ground(vel: list[list[float]], rows: list[int]) -> tuple[list[float], list[float]]:
    """Ground speed and course over ground (deg, 0 below 0.2 m/s) as the builders compute
    them (:func:`math.hypot` and :func:`math.atan2` per vehicle: numpy's may round otherwise)."""
    gs = [math.hypot(vel[i][0], vel[i][1]) for i in rows]
    cog = [
        (math.degrees(math.atan2(vel[i][1], vel[i][0])) % 360.0) if g > 0.2 else 0.0
        for i, g in zip(rows, gs, strict=True)
    ]
    return gs, cog


def _gps_raw_int(
    sw: Sources, view: TelemetryView, vehicles: Sequence[Vehicle], rows: npt.NDArray[np.int64]
) -> dict[int, Message]:
    keep = [i for i in rows.tolist() if vehicles[i].gps_fix_type >= mav.GPS_FIX_TYPE_2D_FIX]
    if not keep:
        return {}
    rows = np.array(keep)
    gs, cog = _ground(view.vel, keep)
    sigma = max(sw.gps_cfg.sigma_m, 0.3)
    alt = view.alt_array[rows]
    cols = [
        sat_int(view.lat_array[rows] * 1e7, "int32_t"),
        sat_int(view.lon_array[rows] * 1e7, "int32_t"),
        sat_int(alt * 1000, "int32_t"),
        sat_int(np.array(gs) * 100, "uint16_t"),
        sat_int(np.array(cog) * 100, "uint16_t"),
        sat_int(alt * 1000 + 47000, "int32_t"),
    ]
    bad = np.logical_or.reduce([b for _, b in cols])
    (lat, lon, alt_mm, vel_cm, cog_cdeg, alt_ell), _ = zip(*cols, strict=True)
    t = saturate(sw.clock.unix_usec, "uint64_t")
    eph, epv = saturate(80 + 40 * sigma, "uint16_t"), saturate(120 + 60 * sigma, "uint16_t")
    h_acc, v_acc = saturate(sigma * 1000, "uint32_t"), saturate(1.5 * sigma * 1000, "uint32_t")
    cls: Any = mav.MAVLink_gps_raw_int_message
    out = {}
    for k, i in enumerate(keep):
        if bad[k]:
            continue
        v = vehicles[i]
        out[i] = cls(
            t,
            saturate(v.gps_fix_type, "uint8_t"),
            lat[k],
            lon[k],
            alt_mm[k],
            eph,
            epv,
            vel_cm[k],
            cog_cdeg[k],
            saturate(v.satellites, "uint8_t"),
            alt_ell[k],
            h_acc,
            v_acc,
            200,
            0,
            0,
        )
    return out


def _vfr_hud(
    sw: Sources, view: TelemetryView, vehicles: Sequence[Vehicle], rows: npt.NDArray[np.int64]
) -> dict[int, Message]:
    keep = rows.tolist()
    gs, _ = _ground(view.vel, keep)
    speed = sat_float(np.array(gs))
    heading, bad = sat_int(np.degrees(view.yaw_array[rows]) % 360.0, "int16_t")
    alt = sat_float(view.alt_array[rows])
    climb = sat_float(-view.vel_array[rows, 2])
    cls: Any = mav.MAVLink_vfr_hud_message
    out = {}
    for k, i in enumerate(keep):
        if bad[k]:
            continue
        v = vehicles[i]
        throttle = 0 if not v.armed else (15 if v.landed else 50)
        out[i] = cls(speed[k], speed[k], heading[k], throttle, alt[k], climb[k])
    return out


_BUILDERS = {
    GPI: _global_position_int,
    LPN: _local_position_ned,
    ATT: _attitude,
    GPS: _gps_raw_int,
    VFR: _vfr_hud,
}
