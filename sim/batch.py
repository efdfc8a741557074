"""The 10 Hz position messages of many vehicles at once: GLOBAL_POSITION_INT,
LOCAL_POSITION_NED and ATTITUDE (three fifths of the stub's default telemetry) computed with
one numpy expression per field for every vehicle that has them due, saturated to their wire
types in the same way, and built without the per-message saturating pass.

The numbers are those of the per-vehicle builders in :mod:`sim.telemetry` (the same IEEE
operations element by element; rounding with :func:`numpy.rint`, which rounds half to even as
Python's :func:`round` does; integer fields truncated and clamped as
:func:`sim.wire.saturate` does). A row whose value cannot be saturated (NaN in an integer
field) is left out: the per-vehicle builder then builds that message and its error is
contained as before. :func:`prebuild` returns ``{msgid: {vehicle index: message}}``; the
builders in :mod:`sim.telemetry` take their message from there when it holds one.

Message contents: MAVLink common.xml (GLOBAL_POSITION_INT: degE7, mm, cm/s, cdeg heading;
LOCAL_POSITION_NED: m, m/s; ATTITUDE: rad, rad/s), as :mod:`sim.telemetry` documents them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.targeting import Message
from sim.wire import _INT_RANGES, FLOAT32_MAX

if TYPE_CHECKING:
    from sim.telemetry import Sources, TelemetryView
    from sim.vehicle import Vehicle

FloatArray = npt.NDArray[np.float64]

GPI = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
LPN = mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED
ATT = mav.MAVLINK_MSG_ID_ATTITUDE
BATCHED = (GPI, LPN, ATT)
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


_BUILDERS = {GPI: _global_position_int, LPN: _local_position_ned, ATT: _attitude}
