"""The bridge's mission planner: PoI orders -> MAVLink missions, and QGC WPL 110 mission files.

``build_mission`` turns one drone's PoI order into a list of :class:`MissionItem` ready for
``MissionClient``/``upload_mission``: NAV_TAKEOFF, an optional DO_CHANGE_SPEED, one NAV_WAYPOINT
per PoI (global frame, altitude relative to home) and a final NAV_RETURN_TO_LAUNCH or NAV_LAND.
ArduPilot reserves mission item 0 for home (it overwrites whatever is uploaded there), PX4 does
not: ``autopilot="ardupilot"`` puts a home placeholder at seq 0 as Mission Planner and MAVProxy
do, so the first real item is seq 1 on both.

File format: the ``QGC WPL 110`` text format written by QGroundControl, Mission Planner and
MAVProxy (https://mavlink.io/en/file_formats/): a header line, then one tab-separated line per
item ``seq current frame command p1 p2 p3 p4 x y z autocontinue``, with x/y in degrees for
global frames. Errors name the file and the line; nothing is returned from a bad file.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from mavswarm.errors import InputError
from mavswarm.files import read_text
from mavswarm.geo import deg_to_e7, ne_to_latlon
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import (
    GLOBAL_FRAMES,
    LOCAL_FRAMES,
    MissionItem,
    coordinate_from_int,
    coordinate_to_int,
)
from mavswarm.scenario import Home

WPL_HEADER = "QGC WPL 110"


def build_mission(
    waypoints_m: npt.ArrayLike,
    *,
    home: Home,
    takeoff_alt_m: float,
    autopilot: Literal["ardupilot", "px4"] = "ardupilot",
    speed_m_s: float | None = None,
    hold_s: float = 0.0,
    acceptance_radius_m: float = 0.0,
    finish: Literal["rtl", "land", "none"] = "rtl",
) -> list[MissionItem]:
    """One drone's mission through ``waypoints_m`` ((K, 3) north, east, alt above home, in
    visiting order). ``acceptance_radius_m = 0`` leaves the vehicle's default in force."""
    pts = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
    if not np.all(np.isfinite(pts)):
        raise InputError("waypoints must be finite", field="waypoints_m")
    if takeoff_alt_m <= 0:
        raise InputError(f"must be > 0, got {takeoff_alt_m}", field="takeoff_alt_m")
    lat, lon = ne_to_latlon(pts[:, 0], pts[:, 1], home.lat_deg, home.lon_deg)
    lat_e7, lon_e7 = deg_to_e7(lat), deg_to_e7(lon)
    home_lat_e7, home_lon_e7 = int(deg_to_e7(home.lat_deg)), int(deg_to_e7(home.lon_deg))
    frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items: list[MissionItem] = []
    if autopilot == "ardupilot":
        items.append(
            MissionItem(
                frame=mav.MAV_FRAME_GLOBAL_INT,
                command=mav.MAV_CMD_NAV_WAYPOINT,
                x=home_lat_e7,
                y=home_lon_e7,
                z=home.alt_m,
            )
        )
    items.append(
        MissionItem(
            frame=frame,
            command=mav.MAV_CMD_NAV_TAKEOFF,
            x=home_lat_e7,
            y=home_lon_e7,
            z=float(takeoff_alt_m),
            param4=math.nan if autopilot == "px4" else 0.0,
        )
    )
    if speed_m_s is not None:
        items.append(
            MissionItem(
                frame=mav.MAV_FRAME_MISSION,
                command=mav.MAV_CMD_DO_CHANGE_SPEED,
                param1=1.0,
                param2=float(speed_m_s),
                param3=-1.0,
            )
        )
    for k in range(len(pts)):
        items.append(
            MissionItem(
                frame=frame,
                command=mav.MAV_CMD_NAV_WAYPOINT,
                param1=float(hold_s),
                param2=float(acceptance_radius_m),
                param4=math.nan if autopilot == "px4" else 0.0,
                x=int(lat_e7[k]),
                y=int(lon_e7[k]),
                z=float(pts[k, 2]),
            )
        )
    if finish == "rtl":
        items.append(
            MissionItem(frame=mav.MAV_FRAME_MISSION, command=mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        )
    elif finish == "land":
        last = items[-1]
        items.append(MissionItem(frame=frame, command=mav.MAV_CMD_NAV_LAND, x=last.x, y=last.y))
    return [replace(item, seq=i) for i, item in enumerate(items)]


def _fmt(value: float) -> str:
    return "nan" if math.isnan(value) else repr(float(value))


def format_waypoints(items: Sequence[MissionItem], *, home: Home | None = None) -> str:
    """The ``QGC WPL 110`` text of ``items`` (seq renumbered from 0 in list order).

    Row 0 is home to Mission Planner, MAVProxy and QGroundControl. ArduPilot lists (with
    ``build_mission``'s home placeholder) are written as they are; for a list without one (PX4)
    pass ``home`` and a home row ``0 1 0 16 0 0 0 0 lat lon alt 1`` (Mission Planner's) comes
    first."""
    lines = [WPL_HEADER]
    if home is not None:
        items = [
            MissionItem(
                frame=mav.MAV_FRAME_GLOBAL,
                command=mav.MAV_CMD_NAV_WAYPOINT,
                current=1,
                x=coordinate_to_int(mav.MAV_FRAME_GLOBAL, home.lat_deg),
                y=coordinate_to_int(mav.MAV_FRAME_GLOBAL, home.lon_deg),
                z=float(home.alt_m),
            ),
            *items,
        ]
    for seq, it in enumerate(items):
        fields = [
            str(seq),
            str(it.current),
            str(it.frame),
            str(it.command),
            _fmt(it.param1),
            _fmt(it.param2),
            _fmt(it.param3),
            _fmt(it.param4),
            f"{coordinate_from_int(it.frame, it.x):.8f}",
            f"{coordinate_from_int(it.frame, it.y):.8f}",
            _fmt(it.z),
            str(it.autocontinue),
        ]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def write_waypoints(
    path: str | Path, items: Sequence[MissionItem], *, home: Home | None = None
) -> None:
    Path(path).write_text(format_waypoints(items, home=home), encoding="utf-8")


MAX_WAYPOINT_BYTES = 16 * 1024 * 1024  #: 65,536 items (the u16 seq limit) take about 8 MB
_F32_MAX = 3.4028234663852886e38
_I32_MAX = 2**31 - 1


def _check_values(
    frame: int, params: Sequence[float], x: float, y: float, z: float, *, source: str, where: str
) -> None:
    """The values a WPL line may carry into MISSION_ITEM_INT, checked rather than clamped.

    MAVLink (MISSION_ITEM_INT): "NaN or INT32_MAX may be used in float/integer params
    (respectively) to indicate optional/default values", so NaN is accepted in param1-4 and z
    (PX4 reads NaN yaw as "keep heading"; QGroundControl's .plan writes it as null; Mission
    Planner writes 0). Infinity means nothing to either autopilot and floats must fit float32.
    x/y are carried as int32: latitude/longitude in degrees * 1e7 in global frames (so within
    +-90 / +-180), metres * 1e4 in local frames, the integer value otherwise; they must be
    finite (an unset int is INT32_MAX, which no GCS writes into a WPL file).
    """
    names = ("param1", "param2", "param3", "param4")
    for name, v in zip(names, params, strict=True):
        if not (math.isnan(v) or abs(v) <= _F32_MAX):
            raise InputError(
                f"{name} must be a float32 number or nan, got {v!r}", source=source, field=where
            )
    if not (math.isnan(z) or abs(z) <= _F32_MAX):
        raise InputError(
            f"z must be a float32 number or nan, got {z!r}", source=source, field=where
        )
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"x/y must be finite, got {x!r}, {y!r}", source=source, field=where)
    if frame in GLOBAL_FRAMES:
        if not -90.0 <= x <= 90.0:
            raise InputError(
                f"latitude (x) must be within -90..90 degrees, got {x!r}",
                source=source,
                field=where,
            )
        if not -180.0 <= y <= 180.0:
            raise InputError(
                f"longitude (y) must be within -180..180 degrees, got {y!r}",
                source=source,
                field=where,
            )
    elif frame in LOCAL_FRAMES:
        lim = _I32_MAX / 1e4
        if abs(x) > lim or abs(y) > lim:
            raise InputError(
                f"local x/y must be within +-{lim:.4f} m (int32 of 1e-4 m), got {x!r}, {y!r}",
                source=source,
                field=where,
            )
    else:
        for name, v in (("x", x), ("y", y)):
            if v != round(v) or abs(v) > _I32_MAX:
                raise InputError(
                    f"{name} (param5/6) must be an int32 integer in frame {frame} "
                    f"(MISSION_ITEM_INT carries it as one), got {v!r}",
                    source=source,
                    field=where,
                )


def parse_waypoints(text: str, *, source: str = "<memory>") -> list[MissionItem]:
    """Parse ``QGC WPL 110`` text. Raises :class:`InputError` naming the line.

    A UTF-8 byte-order mark is accepted; values are checked by :func:`_check_values` (never
    clamped)."""
    lines = text.removeprefix("\ufeff").splitlines()
    if not lines or not lines[0].strip().startswith("QGC WPL 110"):
        raise InputError(f"first line must be {WPL_HEADER!r}", source=source, field="line 1")
    items: list[MissionItem] = []
    for lineno, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        where = f"line {lineno}"
        if len(parts) != 12:
            raise InputError(f"expected 12 fields, got {len(parts)}", source=source, field=where)
        try:
            seq, current, frame, command = (int(p) for p in parts[0:4])
            p1, p2, p3, p4, x, y, z = (float(p) for p in parts[4:11])
            autocontinue = int(parts[11])
        except ValueError as exc:
            raise InputError(f"not a number: {exc}", source=source, field=where) from exc
        if seq != len(items):
            raise InputError(
                f"sequence number {seq}, expected {len(items)}", source=source, field=where
            )
        _check_values(frame, (p1, p2, p3, p4), x, y, z, source=source, where=where)
        item = MissionItem(
            seq=seq,
            frame=frame,
            command=command,
            current=current,
            autocontinue=autocontinue,
            param1=p1,
            param2=p2,
            param3=p3,
            param4=p4,
            x=coordinate_to_int(frame, x),
            y=coordinate_to_int(frame, y),
            z=z,
        )
        try:
            item.check()
        except Exception as exc:
            raise InputError(str(exc), source=source, field=where) from exc
        items.append(item)
    return items


def read_waypoints(path: str | Path) -> list[MissionItem]:
    return parse_waypoints(read_text(path, max_bytes=MAX_WAYPOINT_BYTES), source=str(path))
