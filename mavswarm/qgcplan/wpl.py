"""``QGC WPL 110`` (``.waypoints``) files as plans: row 0 is home, as Mission Planner, MAVProxy
and QGroundControl read and write it (https://mavlink.io/en/file_formats/).
"""

from __future__ import annotations

from mavswarm.errors import InputError
from mavswarm.mavlink.mission import (
    MISSION,
    coordinate_from_int,
)
from mavswarm.missions import format_waypoints, parse_waypoints
from mavswarm.qgcplan.checks import check_item, check_latlon
from mavswarm.qgcplan.model import MissionPlan, renumber
from mavswarm.scenario import Home


def parse_wpl(text: str, *, source: str = "<memory>") -> MissionPlan:
    """A ``QGC WPL 110`` text as a plan: row 0 is home (Mission Planner, MAVProxy and
    QGroundControl all write it so), rows 1.. the mission. Raises :class:`InputError`."""
    rows = parse_waypoints(text.removeprefix("\ufeff"), source=source)
    if not rows:
        raise InputError("no home row (row 0) and no items", source=source, field="line 2")
    lineno = _item_lines(text)
    for k, it in enumerate(rows):
        where = f"line {lineno[k] if k < len(lineno) else '?'}"
        if k == 0:  # the home row: only its position is used (Mission Planner writes command 0)
            check_latlon(
                coordinate_from_int(it.frame, it.x),
                coordinate_from_int(it.frame, it.y),
                source=source,
                field=where,
            )
        else:
            check_item(it, source=source, field=where)
    first = rows[0]
    home = Home(
        coordinate_from_int(first.frame, first.x),
        coordinate_from_int(first.frame, first.y),
        float(first.z),
    )
    return MissionPlan(items=tuple(renumber(rows[1:], MISSION)), home=home, source=source)


def _item_lines(text: str) -> list[int]:
    out = []
    for n, raw in enumerate(text.splitlines()[1:], start=2):
        line = raw.strip()
        if line and not line.startswith("#"):
            out.append(n)
    return out


def format_wpl(plan: MissionPlan) -> str:
    """``QGC WPL 110`` text: the home row (``0 1 0 16 ... lat lon alt 1``, as Mission Planner
    writes it) and the mission. Geofence and rally points have no place in this format."""
    return format_waypoints(plan.items, home=plan.home or Home(0.0, 0.0, 0.0))
