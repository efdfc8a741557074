"""Comparing and measuring mission lists: equality as MISSION_ITEM_INT carries items (float32,
NaN equal to NaN), the first difference in words, and the path length of a plan.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mavswarm.geo import latlon_to_ne
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import (
    GLOBAL_FRAMES,
    MissionItem,
    coordinate_from_int,
)
from mavswarm.qgcplan.model import MissionPlan


def _f32(v: float) -> float:
    return float(np.float32(v))


def same_item(a: MissionItem, b: MissionItem) -> bool:
    """Equal as MISSION_ITEM_INT carries them: ints exactly, floats after float32 rounding,
    NaN equal to NaN; ``current`` is the vehicle's business and is not compared."""
    if (a.frame, a.command, a.autocontinue, a.x, a.y) != (
        b.frame,
        b.command,
        b.autocontinue,
        b.x,
        b.y,
    ):
        return False
    for name in ("param1", "param2", "param3", "param4", "z"):
        va, vb = _f32(getattr(a, name)), _f32(getattr(b, name))
        if not (va == vb or (math.isnan(va) and math.isnan(vb))):
            return False
    return True


def first_difference(
    sent: Sequence[MissionItem], got: Sequence[MissionItem], *, skip_first: bool = False
) -> str | None:
    """None if the lists are the same (``skip_first``: ArduPilot rewrites item 0 with its
    home), else a sentence naming the first difference."""
    if len(sent) != len(got):
        return f"{len(sent)} items sent, {len(got)} read back"
    for k, (a, b) in enumerate(zip(sent, got, strict=True)):
        if skip_first and k == 0:
            continue
        if not same_item(a, b):
            return f"item {k} differs: sent {_brief(a)}, read back {_brief(b)}"
    return None


def _brief(it: MissionItem) -> str:
    return (
        f"{command_name(it.command)} frame {it.frame} p=({it.param1:g}, {it.param2:g}, "
        f"{it.param3:g}, {it.param4:g}) x={it.x} y={it.y} z={it.z:g}"
    )


def command_name(command: int) -> str:
    entry = mav.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


def frame_name(frame: int) -> str:
    entry = mav.enums["MAV_FRAME"].get(frame)
    return entry.name.removeprefix("MAV_FRAME_") if entry is not None else str(frame)


def has_position(it: MissionItem) -> bool:
    """A navigation item with a global position (lat/lon not both 0)."""
    return (
        it.command < mav.MAV_CMD_NAV_LAST and it.frame in GLOBAL_FRAMES and (it.x != 0 or it.y != 0)
    )


def path_length_m(plan: MissionPlan) -> float:
    """The 3D length of the path from home through every positioned navigation item, in
    metres (altitudes as given: relative ones against home at 0, AMSL against home's)."""
    pts: list[tuple[float, float, float]] = []
    home = plan.home
    if home is not None and (home.lat_deg != 0.0 or home.lon_deg != 0.0):
        pts.append((home.lat_deg, home.lon_deg, 0.0))
    home_alt = home.alt_m if home is not None else 0.0
    for it in plan.items:
        if it.command == mav.MAV_CMD_NAV_TAKEOFF and pts:
            pts.append((pts[-1][0], pts[-1][1], float(it.z)))
            continue
        if not has_position(it):
            continue
        alt = float(it.z) if math.isfinite(it.z) else (pts[-1][2] if pts else 0.0)
        if it.frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
            alt -= home_alt
        pts.append((coordinate_from_int(it.frame, it.x), coordinate_from_int(it.frame, it.y), alt))
    if len(pts) < 2:
        return 0.0
    arr = np.array(pts)
    north, east = latlon_to_ne(arr[:, 0], arr[:, 1], float(arr[0, 0]), float(arr[0, 1]))
    d = np.diff(np.column_stack([north, east, arr[:, 2]]), axis=0)
    return float(np.linalg.norm(d, axis=1).sum())
