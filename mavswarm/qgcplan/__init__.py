"""Mission files: QGroundControl ``.plan`` (JSON) and ``QGC WPL 110`` (``.waypoints``), one model.

A :class:`MissionPlan` is what a ground station keeps for one vehicle: the planned home, the
mission items after home, the geofence (``MAV_MISSION_TYPE_FENCE`` items) and the rally points
(``MAV_MISSION_TYPE_RALLY`` items), all as :class:`MissionItem` in their wire form.

References:

* QGroundControl's plan file format (``docs/en/qgc-dev-guide/file_formats/plan.md``) and the code
  that writes and reads it: ``MissionController::save``/``_loadJsonMissionFileV2``,
  ``MissionItem::save``/``load``, ``SimpleMissionItem::save`` (``Altitude``, ``AltitudeMode``,
  ``AMSLAltAboveTerrain``), ``GeoFenceController::save`` (version 2, ``polygons``, ``circles``,
  ``breachReturn``), ``QGCFencePolygon``/``QGCMapPolygon`` (version 1, ``inclusion``,
  ``polygon`` as ``[[lat, lon], ...]``), ``QGCFenceCircle``/``QGCMapCircle`` (``circle`` with
  ``center`` and ``radius``), ``RallyPointController`` (version 2: ``[[lat, lon, alt], ...]``
  relative to home; version 3 objects with a ``frame``). Written as Qt's ``QJsonDocument``
  writes: keys sorted, four-space indent, NaN as ``null``.
* How QGroundControl turns a plan into vehicle lists (``PlanManager``, ``GeoFenceManager``,
  ``RallyPointManager``): ArduPilot gets the planned home as mission item 0, PX4 does not (and
  ``DO_JUMP`` targets move down by one); fence polygons become one
  ``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION``/``EXCLUSION`` per vertex (param1 = vertex count,
  ``MAV_FRAME_GLOBAL``), circles ``MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION``/``EXCLUSION`` (param1 =
  radius), the breach return point ``MAV_CMD_NAV_FENCE_RETURN_POINT``; rally points
  ``MAV_CMD_NAV_RALLY_POINT`` in ``MAV_FRAME_GLOBAL_RELATIVE_ALT``. MAVSDK's
  ``MissionImport::parse_json`` does the same.
* ``QGC WPL 110`` (https://mavlink.io/en/file_formats/): row 0 is home, as Mission Planner,
  MAVProxy and QGroundControl read and write it; rows 1.. are the mission.

Numbering: ``MissionPlan.items`` are numbered as in both files, home being 0, so a ``DO_JUMP``
param1 names ``index + 1`` (QGroundControl's ``doJumpId``); :meth:`MissionPlan.vehicle_items`
shifts it for PX4.

Every reader validates the whole file before returning and raises :class:`InputError` naming
the file and the JSON path (``mission.items[3].params[4]``) or line; nothing is half-read.

The package: :mod:`.model` (the plan and its vehicle lists), :mod:`.checks` (what every
reader checks), :mod:`.plan` (``.plan``), :mod:`.wpl` (``QGC WPL 110``), :mod:`.files` (by
extension), :mod:`.compare` (equality and path length).
"""

from __future__ import annotations

from mavswarm.qgcplan.checks import (
    JsonReader,
    check_item,
    check_latlon,
    is_number,
    kind_of,
    reject_constant,
)
from mavswarm.qgcplan.compare import (
    command_name,
    first_difference,
    frame_name,
    has_position,
    path_length_m,
    same_item,
)
from mavswarm.qgcplan.files import (
    file_format,
    read_mission_file,
    write_mission_file,
)
from mavswarm.qgcplan.model import (
    ALT_MODE,
    ARDUPILOT,
    CIRCLE_IN,
    CIRCLE_OUT,
    DO_JUMP,
    PLAN_EXTENSIONS,
    PLAN_FRAME,
    POLY_IN,
    POLY_OUT,
    PX4,
    RALLY_FRAMES,
    RALLY_POINT,
    RETURN_POINT,
    WPL_EXTENSIONS,
    MissionPlan,
    home_item,
    plan_frames,
    renumber,
    shift_jump,
)
from mavswarm.qgcplan.plan import (
    format_plan,
    parse_plan,
    plan_document,
)
from mavswarm.qgcplan.wpl import (
    format_wpl,
    parse_wpl,
)

__all__ = [
    "ALT_MODE",
    "ARDUPILOT",
    "CIRCLE_IN",
    "CIRCLE_OUT",
    "DO_JUMP",
    "PLAN_EXTENSIONS",
    "PLAN_FRAME",
    "POLY_IN",
    "POLY_OUT",
    "PX4",
    "RALLY_FRAMES",
    "RALLY_POINT",
    "RETURN_POINT",
    "WPL_EXTENSIONS",
    "JsonReader",
    "MissionPlan",
    "check_item",
    "check_latlon",
    "command_name",
    "file_format",
    "first_difference",
    "format_plan",
    "format_wpl",
    "frame_name",
    "has_position",
    "home_item",
    "is_number",
    "kind_of",
    "parse_plan",
    "parse_wpl",
    "path_length_m",
    "plan_document",
    "plan_frames",
    "read_mission_file",
    "reject_constant",
    "renumber",
    "same_item",
    "shift_jump",
    "write_mission_file",
]
