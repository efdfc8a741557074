"""Mission files by extension: ``.plan`` (QGroundControl) or ``.waypoints``/``.txt``/
``.mission`` (``QGC WPL 110``).
"""

from __future__ import annotations

from pathlib import Path

from mavswarm.errors import InputError
from mavswarm.files import read_text
from mavswarm.qgcplan.model import PLAN_EXTENSIONS, WPL_EXTENSIONS, MissionPlan
from mavswarm.qgcplan.plan import format_plan, parse_plan
from mavswarm.qgcplan.wpl import format_wpl, parse_wpl


def file_format(path: str | Path) -> str:
    """``"plan"`` or ``"wpl"`` from the file name's extension; InputError otherwise."""
    suffix = Path(path).suffix.lower()
    if suffix in PLAN_EXTENSIONS:
        return "plan"
    if suffix in WPL_EXTENSIONS:
        return "wpl"
    raise InputError(
        f"unknown mission file extension {suffix or '(none)'!r}: use .plan "
        f"(QGroundControl) or {', '.join(WPL_EXTENSIONS)} (QGC WPL 110)",
        source=str(path),
    )


def read_mission_file(path: str | Path) -> MissionPlan:
    """Read a ``.plan`` or ``QGC WPL 110`` file (by extension), validated in full."""
    kind = file_format(path)
    text = read_text(path)
    if kind == "plan":
        return parse_plan(text, source=str(path))
    if not text.strip():
        raise InputError("empty file", source=str(path))
    return parse_wpl(text, source=str(path))


def write_mission_file(path: str | Path, plan: MissionPlan) -> list[str]:
    """Write a plan in the format of the extension; returns what the format could not hold
    (for ``QGC WPL 110``: the geofence and rally points and the plan's metadata)."""
    kind = file_format(path)
    lost: list[str] = []
    if kind == "plan":
        text = format_plan(plan)
    else:
        text = format_wpl(plan)
        if plan.fence:
            lost.append(f"geofence ({len(plan.fence)} items)")
        if plan.rally:
            lost.append(f"rally points ({len(plan.rally)} items)")
    Path(path).write_text(text, encoding="utf-8")
    return lost
