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
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mavswarm.errors import InputError
from mavswarm.files import read_text
from mavswarm.geo import latlon_to_ne
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import (
    FENCE,
    GLOBAL_FRAMES,
    MISSION,
    RALLY,
    MissionItem,
    coordinate_from_int,
    coordinate_to_int,
)
from mavswarm.missions import format_waypoints, parse_waypoints
from mavswarm.scenario import Home

ARDUPILOT: int = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
PX4: int = mav.MAV_AUTOPILOT_PX4

PLAN_EXTENSIONS = (".plan",)
WPL_EXTENSIONS = (".waypoints", ".txt", ".mission")

# QGroundControl's AltMode enum (QGroundControlQmlGlobal.h) per item frame
_ALT_MODE = {mav.MAV_FRAME_GLOBAL_RELATIVE_ALT: 1, mav.MAV_FRAME_GLOBAL: 2,
             mav.MAV_FRAME_GLOBAL_TERRAIN_ALT: 4}
# QGroundControl keeps the float-message frame numbers in .plan files (MISSION_ITEM_INT carries
# the same meaning with either); its MissionManager maps the _INT ones on download
_PLAN_FRAME = {mav.MAV_FRAME_GLOBAL_INT: mav.MAV_FRAME_GLOBAL,
               mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
               mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mav.MAV_FRAME_GLOBAL_TERRAIN_ALT}
_RALLY_FRAMES = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 mav.MAV_FRAME_GLOBAL_TERRAIN_ALT)

POLY_IN: int = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_OUT: int = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_IN: int = mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_OUT: int = mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RETURN_POINT: int = mav.MAV_CMD_NAV_FENCE_RETURN_POINT
RALLY_POINT: int = mav.MAV_CMD_NAV_RALLY_POINT
DO_JUMP: int = mav.MAV_CMD_DO_JUMP


@dataclass(frozen=True)
class MissionPlan:
    """One vehicle's plan. ``items`` are the mission after home (seq 0..n-1, DO_JUMP targets
    counted with home as 0); ``fence``/``rally`` the other two mission types' lists."""

    items: tuple[MissionItem, ...] = ()
    home: Home | None = None
    fence: tuple[MissionItem, ...] = ()
    rally: tuple[MissionItem, ...] = ()
    firmware_type: int = ARDUPILOT
    vehicle_type: int = mav.MAV_TYPE_QUADROTOR
    cruise_speed_m_s: float = 15.0
    hover_speed_m_s: float = 5.0
    source: str = field(default="<memory>", compare=False)

    def vehicle_items(self, autopilot: int) -> list[MissionItem]:
        """The MISSION list to upload to a vehicle with this MAV_AUTOPILOT: ArduPilot gets the
        planned home as item 0 (it overwrites it with its own home), others do not."""
        if autopilot == ARDUPILOT:
            return _renumber([home_item(self.home), *self.items], MISSION)
        return _renumber([_shift_jump(it, -1) for it in self.items], MISSION)

    @classmethod
    def from_vehicle(cls, items: Sequence[MissionItem], autopilot: int, *,
                     home: Home | None = None, fence: Sequence[MissionItem] = (),
                     rally: Sequence[MissionItem] = (), source: str = "<vehicle>"
                     ) -> MissionPlan:
        """The plan of lists downloaded from a vehicle. ArduPilot's item 0 is its home; for
        other autopilots ``home`` (from HOME_POSITION) is kept if given."""
        body = list(items)
        if autopilot == ARDUPILOT and body:
            first, body = body[0], body[1:]
            home = Home(coordinate_from_int(first.frame, first.x),
                        coordinate_from_int(first.frame, first.y), float(first.z))
        elif autopilot != ARDUPILOT:
            body = [_shift_jump(it, +1) for it in body]
        return cls(items=tuple(_renumber(body, MISSION)), home=home,
                   fence=tuple(_renumber(fence, FENCE)), rally=tuple(_renumber(rally, RALLY)),
                   firmware_type=autopilot if autopilot in (ARDUPILOT, PX4) else ARDUPILOT,
                   source=source)


def home_item(home: Home | None) -> MissionItem:
    """ArduPilot's mission item 0 as QGroundControl sends it (NAV_WAYPOINT, MAV_FRAME_GLOBAL,
    AMSL altitude); zeros when the home is unknown, as MAVProxy sends it."""
    if home is None:
        return MissionItem(frame=mav.MAV_FRAME_GLOBAL, command=mav.MAV_CMD_NAV_WAYPOINT)
    return MissionItem(frame=mav.MAV_FRAME_GLOBAL, command=mav.MAV_CMD_NAV_WAYPOINT,
                       x=coordinate_to_int(mav.MAV_FRAME_GLOBAL, home.lat_deg),
                       y=coordinate_to_int(mav.MAV_FRAME_GLOBAL, home.lon_deg),
                       z=float(home.alt_m))


def plan_frames(items: Iterable[MissionItem]) -> list[MissionItem]:
    """``items`` with the ``_INT`` global frames replaced by the frame numbers a ``.plan``
    keeps (``GLOBAL_RELATIVE_ALT_INT`` -> ``GLOBAL_RELATIVE_ALT``...): same meaning in
    MISSION_ITEM_INT, and then a plan round trip changes nothing."""
    return [replace(it, frame=_PLAN_FRAME.get(it.frame, it.frame)) for it in items]


def _renumber(items: Iterable[MissionItem], mission_type: int) -> list[MissionItem]:
    return [replace(it, seq=i, mission_type=mission_type) for i, it in enumerate(items)]


def _shift_jump(item: MissionItem, by: int) -> MissionItem:
    if item.command == DO_JUMP and math.isfinite(item.param1):
        return replace(item, param1=float(item.param1 + by))
    return item


# --------------------------------------------------------------------------------------------
# helpers shared by the readers
# --------------------------------------------------------------------------------------------


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not JSON (QGroundControl writes null for NaN)")


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class _Json:
    """Typed access to a decoded JSON document with errors naming the file and the path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, problem: str) -> InputError:
        return InputError(problem, source=self.source, field=path)

    def obj(self, v: object, path: str) -> dict[str, Any]:
        if not isinstance(v, dict):
            raise self.fail(path, f"expected an object, got {_kind(v)}")
        return v

    def arr(self, v: object, path: str, n: int | None = None) -> list[Any]:
        if not isinstance(v, list):
            raise self.fail(path, f"expected an array, got {_kind(v)}")
        if n is not None and len(v) != n:
            raise self.fail(path, f"expected {n} values, got {len(v)}")
        return v

    def key(self, d: dict[str, Any], name: str, path: str) -> Any:
        if name not in d:
            raise self.fail(path, f"missing key {name!r}")
        return d[name]

    def num(self, v: object, path: str, *, null: bool = False) -> float:
        if v is None and null:
            return math.nan
        if not _is_number(v):
            raise self.fail(path, f"expected a number{' or null' if null else ''}, got {_kind(v)}")
        assert isinstance(v, int | float)
        return float(v)

    def int_(self, v: object, path: str) -> int:
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if not isinstance(v, int) or isinstance(v, bool):
            raise self.fail(path, f"expected an integer, got {_kind(v)}")
        return v

    def bool_(self, v: object, path: str) -> bool:
        if not isinstance(v, bool):
            raise self.fail(path, f"expected true or false, got {_kind(v)}")
        return v

    def latlon(self, v: object, path: str, *, alt: bool) -> tuple[float, ...]:
        a = self.arr(v, path, 3 if alt else 2)
        lat = self.num(a[0], f"{path}[0]")
        lon = self.num(a[1], f"{path}[1]")
        check_latlon(lat, lon, source=self.source, field=path)
        if not alt:
            return lat, lon
        return lat, lon, self.num(a[2], f"{path}[2]")


def _kind(v: object) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, str):
        return f"the string {v!r}"
    if isinstance(v, dict):
        return "an object"
    if isinstance(v, list):
        return "an array"
    return repr(v)


def check_latlon(lat: float, lon: float, *, source: str, field: str) -> None:
    if not -90.0 <= lat <= 90.0:
        raise InputError(f"latitude {lat} outside [-90, 90]", source=source, field=field)
    if not -180.0 <= lon <= 180.0:
        raise InputError(f"longitude {lon} outside [-180, 180]", source=source, field=field)


def check_item(item: MissionItem, *, source: str, field: str) -> None:
    """Checks every item read from any file: a known command and frame, finite x/y/z
    coordinates in range for global frames, values MISSION_ITEM_INT can carry."""
    if item.command not in mav.enums["MAV_CMD"]:
        raise InputError(f"unknown command id {item.command}", source=source, field=field)
    if item.frame not in mav.enums["MAV_FRAME"]:
        raise InputError(f"unknown frame {item.frame}", source=source, field=field)
    if item.frame in GLOBAL_FRAMES:
        check_latlon(coordinate_from_int(item.frame, item.x),
                     coordinate_from_int(item.frame, item.y), source=source, field=field)
    for name in ("param1", "param2", "param3", "param4", "z"):
        if math.isinf(getattr(item, name)):
            raise InputError(f"{name} is infinite", source=source, field=field)
    try:
        item.check()
    except ValueError as exc:
        raise InputError(str(exc), source=source, field=field) from exc


# --------------------------------------------------------------------------------------------
# .plan reading
# --------------------------------------------------------------------------------------------


def parse_plan(text: str, *, source: str = "<memory>") -> MissionPlan:
    """Parse QGroundControl ``.plan`` JSON text. Raises :class:`InputError` naming the path."""
    text = text.removeprefix("\ufeff")
    if not text.strip():
        raise InputError("empty file", source=source)
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise InputError(f"not JSON: {exc.msg}", source=source,
                         field=f"line {exc.lineno} column {exc.colno}") from exc
    except ValueError as exc:
        raise InputError(str(exc), source=source) from exc
    except RecursionError as exc:
        raise InputError("arrays/objects nested too deeply for the JSON parser",
                         source=source) from exc
    j = _Json(source)
    root = j.obj(doc, "(top level)")
    file_type = root.get("fileType")
    if file_type != "Plan":
        raise j.fail("fileType", f"expected \"Plan\" (a QGroundControl plan), got "
                     f"{_kind(file_type) if file_type is not None else 'nothing'}")
    version = j.int_(j.key(root, "version", "(top level)"), "version")
    if version != 1:
        raise j.fail("version", f"plan file version {version} is not supported (only 1)")
    mission = j.obj(j.key(root, "mission", "(top level)"), "mission")
    mversion = j.int_(j.key(mission, "version", "mission"), "mission.version")
    if mversion != 2:
        raise j.fail("mission.version", f"mission version {mversion} is not supported (only 2,"
                     " what QGroundControl 3.2 and later write)")
    firmware = j.int_(j.key(mission, "firmwareType", "mission"), "mission.firmwareType")
    if firmware not in mav.enums["MAV_AUTOPILOT"]:
        raise j.fail("mission.firmwareType", f"unknown MAV_AUTOPILOT {firmware}")
    vehicle_type = mav.MAV_TYPE_QUADROTOR
    if "vehicleType" in mission:
        vehicle_type = j.int_(mission["vehicleType"], "mission.vehicleType")
    speeds = {}
    for k in ("cruiseSpeed", "hoverSpeed"):
        if k in mission:
            speeds[k] = j.num(mission[k], f"mission.{k}")
            if not speeds[k] > 0:
                raise j.fail(f"mission.{k}", f"must be > 0, got {speeds[k]}")
    hlat, hlon, halt = j.latlon(j.key(mission, "plannedHomePosition", "mission"),
                                "mission.plannedHomePosition", alt=True)
    raw_items = j.arr(j.key(mission, "items", "mission"), "mission.items")
    items: list[MissionItem] = []
    jump_ids: dict[int, int] = {}
    for i, raw in enumerate(raw_items):
        path = f"mission.items[{i}]"
        obj = j.obj(raw, path)
        kind = obj.get("type")
        if kind == "ComplexItem":
            ctype = obj.get("complexItemType")
            raise j.fail(path, f"ComplexItem {ctype!r} is not supported (mavswarm reads "
                         "SimpleItem only; survey, corridor and structure scans need "
                         "QGroundControl to expand them)")
        if kind != "SimpleItem":
            raise j.fail(f"{path}.type", f"expected \"SimpleItem\", got {_kind(kind)}")
        item, jump_id = _parse_simple(j, obj, path)
        if jump_id is not None:
            if jump_id in jump_ids:
                raise j.fail(f"{path}.doJumpId", f"doJumpId {jump_id} repeats "
                             f"mission.items[{jump_ids[jump_id] - 1}]")
            jump_ids[jump_id] = len(items) + 1
        items.append(item)
    # DO_JUMP param1 names a doJumpId; the vehicle needs the target's sequence number
    for i, it in enumerate(items):
        if it.command == DO_JUMP:
            target = int(it.param1) if math.isfinite(it.param1) else -1
            if target not in jump_ids:
                raise j.fail(f"mission.items[{i}].params[0]",
                             f"DO_JUMP to doJumpId {it.param1:g}, which no item has")
            items[i] = replace(it, param1=float(jump_ids[target]))
    fence = _parse_fence(j, root.get("geoFence"))
    rally = _parse_rally(j, root.get("rallyPoints"))
    return MissionPlan(
        items=tuple(_renumber(items, MISSION)), home=Home(hlat, hlon, halt),
        fence=tuple(_renumber(fence, FENCE)), rally=tuple(_renumber(rally, RALLY)),
        firmware_type=firmware, vehicle_type=vehicle_type,
        cruise_speed_m_s=speeds.get("cruiseSpeed", 15.0),
        hover_speed_m_s=speeds.get("hoverSpeed", 5.0), source=source)


def _parse_simple(j: _Json, obj: dict[str, Any], path: str) -> tuple[MissionItem, int | None]:
    command = j.int_(j.key(obj, "command", path), f"{path}.command")
    if command not in mav.enums["MAV_CMD"]:
        raise j.fail(f"{path}.command", f"unknown command id {command}")
    frame = j.int_(j.key(obj, "frame", path), f"{path}.frame")
    if frame not in mav.enums["MAV_FRAME"]:
        raise j.fail(f"{path}.frame", f"unknown frame {frame}")
    autocontinue = j.bool_(j.key(obj, "autoContinue", path), f"{path}.autoContinue")
    jump_id = None
    if "doJumpId" in obj:
        jump_id = j.int_(obj["doJumpId"], f"{path}.doJumpId")
    params = j.arr(j.key(obj, "params", path), f"{path}.params", 7)
    p = [j.num(params[k], f"{path}.params[{k}]", null=True) for k in range(7)]
    for k in (4, 5):
        if math.isnan(p[k]):
            if frame in GLOBAL_FRAMES:
                raise j.fail(f"{path}.params[{k}]", "null (NaN) is not allowed here: "
                             f"{'latitude' if k == 4 else 'longitude'} travels as an integer")
            p[k] = 0.0  # as MAVSDK's import does
    if frame in GLOBAL_FRAMES:
        check_latlon(p[4], p[5], source=j.source, field=f"{path}.params[4..5]")
    item = MissionItem(frame=frame, command=command, autocontinue=int(autocontinue),
                       param1=p[0], param2=p[1], param3=p[2], param4=p[3],
                       x=coordinate_to_int(frame, p[4]), y=coordinate_to_int(frame, p[5]),
                       z=p[6])
    check_item(item, source=j.source, field=path)
    return item, jump_id


def _parse_fence(j: _Json, raw: object) -> list[MissionItem]:
    if raw is None:
        return []
    fence = j.obj(raw, "geoFence")
    version = j.int_(j.key(fence, "version", "geoFence"), "geoFence.version")
    if version == 1:  # QGroundControl ignores these; refuse rather than drop a real fence
        if fence.get("polygon"):
            raise j.fail("geoFence", "geofence version 1 (QGroundControl before 3.3) is not "
                         "supported: open and save the plan in a newer QGroundControl")
        return []
    if version != 2:
        raise j.fail("geoFence.version", f"geofence version {version} is not supported (2)")
    out: list[MissionItem] = []
    polygons = j.arr(j.key(fence, "polygons", "geoFence"), "geoFence.polygons")
    for i, raw_poly in enumerate(polygons):
        path = f"geoFence.polygons[{i}]"
        poly = j.obj(raw_poly, path)
        pv = j.int_(j.key(poly, "version", path), f"{path}.version")
        if pv != 1:
            raise j.fail(f"{path}.version", f"polygon version {pv} is not supported (1)")
        inclusion = j.bool_(j.key(poly, "inclusion", path), f"{path}.inclusion")
        vertices = j.arr(j.key(poly, "polygon", path), f"{path}.polygon")
        if len(vertices) < 3:
            raise j.fail(f"{path}.polygon", f"a polygon needs 3 or more vertices, got "
                         f"{len(vertices)}")
        for k, v in enumerate(vertices):
            lat, lon = j.latlon(v, f"{path}.polygon[{k}]", alt=False)
            out.append(_fence_item(POLY_IN if inclusion else POLY_OUT, lat, lon,
                                   float(len(vertices))))
    circles = j.arr(j.key(fence, "circles", "geoFence"), "geoFence.circles")
    for i, raw_circle in enumerate(circles):
        path = f"geoFence.circles[{i}]"
        circle = j.obj(raw_circle, path)
        cv = circle.get("version", 1)
        if cv != 1 or circle.get("homeCentered"):
            raise j.fail(path, "a home-centred circle (version 2) is not supported: MAVLink "
                         "common has no MAV_CMD_NAV_FENCE_HOME_CIRCLE_INCLUSION in this dialect")
        inclusion = j.bool_(j.key(circle, "inclusion", path), f"{path}.inclusion")
        body = j.obj(j.key(circle, "circle", path), f"{path}.circle")
        lat, lon = j.latlon(j.key(body, "center", f"{path}.circle"), f"{path}.circle.center",
                            alt=False)
        radius = j.num(j.key(body, "radius", f"{path}.circle"), f"{path}.circle.radius")
        if not radius > 0:
            raise j.fail(f"{path}.circle.radius", f"must be > 0, got {radius}")
        out.append(_fence_item(CIRCLE_IN if inclusion else CIRCLE_OUT, lat, lon, radius))
    if "breachReturn" in fence:
        lat, lon, alt = j.latlon(fence["breachReturn"], "geoFence.breachReturn", alt=True)
        out.append(MissionItem(frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, command=RETURN_POINT,
                               autocontinue=0, x=coordinate_to_int(mav.MAV_FRAME_GLOBAL, lat),
                               y=coordinate_to_int(mav.MAV_FRAME_GLOBAL, lon), z=alt,
                               mission_type=FENCE))
    return out


def _fence_item(command: int, lat: float, lon: float, param1: float) -> MissionItem:
    return MissionItem(frame=mav.MAV_FRAME_GLOBAL, command=command, autocontinue=0,
                       param1=param1, x=coordinate_to_int(mav.MAV_FRAME_GLOBAL, lat),
                       y=coordinate_to_int(mav.MAV_FRAME_GLOBAL, lon), mission_type=FENCE)


def _parse_rally(j: _Json, raw: object) -> list[MissionItem]:
    if raw is None:
        return []
    rally = j.obj(raw, "rallyPoints")
    version = j.int_(j.key(rally, "version", "rallyPoints"), "rallyPoints.version")
    if version not in (2, 3):
        raise j.fail("rallyPoints.version", f"rally point version {version} is not supported"
                     " (2 or 3)")
    out: list[MissionItem] = []
    for i, raw_point in enumerate(j.arr(j.key(rally, "points", "rallyPoints"),
                                        "rallyPoints.points")):
        path = f"rallyPoints.points[{i}]"
        frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT
        if version == 3:
            point = j.obj(raw_point, path)
            raw_point = j.key(point, "coordinate", path)
            frame = j.int_(j.key(point, "frame", path), f"{path}.frame")
            if frame not in _RALLY_FRAMES:
                raise j.fail(f"{path}.frame", f"frame {frame} is not one of 0, 3, 10")
            path = f"{path}.coordinate"
        lat, lon, alt = j.latlon(raw_point, path, alt=True)
        out.append(MissionItem(frame=frame, command=RALLY_POINT, autocontinue=0,
                               x=coordinate_to_int(frame, lat), y=coordinate_to_int(frame, lon),
                               z=alt, mission_type=RALLY))
    return out


# --------------------------------------------------------------------------------------------
# .plan writing
# --------------------------------------------------------------------------------------------


def _jnum(v: float) -> float | int | None:
    """A JSON number as QGroundControl writes it: NaN as null, integral values as integers."""
    if math.isnan(v):
        return None
    if math.isinf(v):
        raise ValueError("infinite value in a plan")
    return int(v) if float(v).is_integer() and abs(v) < 2**53 else float(v)


def _deg(frame: int, v: int) -> float | int | None:
    return _jnum(coordinate_from_int(frame, v))


def plan_document(plan: MissionPlan) -> dict[str, Any]:
    """The JSON document of a plan, as QGroundControl writes it."""
    home = plan.home or Home(0.0, 0.0, 0.0)
    items = []
    for i, it in enumerate(plan.items):
        frame = _PLAN_FRAME.get(it.frame, it.frame)
        param1 = it.param1
        if it.command == DO_JUMP:  # our targets are already doJumpIds (index + 1)
            param1 = float(param1)
        obj: dict[str, Any] = {
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": i + 1,
            "frame": frame,
            "params": [_jnum(param1), _jnum(it.param2), _jnum(it.param3), _jnum(it.param4),
                       _deg(it.frame, it.x), _deg(it.frame, it.y), _jnum(it.z)],
            "type": "SimpleItem",
        }
        if frame in _ALT_MODE and it.command < mav.MAV_CMD_NAV_LAST:
            obj["AMSLAltAboveTerrain"] = None
            obj["Altitude"] = _jnum(it.z)
            obj["AltitudeMode"] = _ALT_MODE[frame]
        items.append(dict(sorted(obj.items())))
    polygons, circles, breach = _fence_shapes(plan.fence, plan.source)
    fence: dict[str, Any] = {"circles": circles, "polygons": polygons, "version": 2}
    if breach is not None:
        fence["breachReturn"] = breach
    rally_frames = {it.frame for it in plan.rally}
    if rally_frames <= {mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}:
        rally: dict[str, Any] = {"points": [
            [_deg(it.frame, it.x), _deg(it.frame, it.y), _jnum(it.z)] for it in plan.rally],
            "version": 2}
    else:  # version 2 cannot say AMSL or terrain altitudes
        rally = {"points": [
            {"coordinate": [_deg(it.frame, it.x), _deg(it.frame, it.y), _jnum(it.z)],
             "frame": _PLAN_FRAME.get(it.frame, it.frame)} for it in plan.rally], "version": 3}
    return {
        "fileType": "Plan",
        "geoFence": dict(sorted(fence.items())),
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": _jnum(plan.cruise_speed_m_s),
            "firmwareType": plan.firmware_type,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": _jnum(plan.hover_speed_m_s),
            "items": items,
            "plannedHomePosition": [_jnum(home.lat_deg), _jnum(home.lon_deg),
                                    _jnum(home.alt_m)],
            "vehicleType": plan.vehicle_type,
            "version": 2,
        },
        "rallyPoints": rally,
        "version": 1,
    }


def _fence_shapes(fence: Sequence[MissionItem], source: str
                  ) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[Any] | None]:
    """Fence items back to QGroundControl's polygons, circles and breach return point."""
    polygons: list[dict[str, Any]] = []
    circles: list[dict[str, Any]] = []
    breach = None
    i = 0
    while i < len(fence):
        it = fence[i]
        where = f"fence item {i}"
        if it.command in (POLY_IN, POLY_OUT):
            n = int(it.param1) if math.isfinite(it.param1) else 0
            group = fence[i:i + n]
            if n < 3 or len(group) < n or any(g.command != it.command or g.param1 != it.param1
                                               for g in group):
                raise InputError(f"polygon vertex count {it.param1:g} does not match the "
                                 "vertices that follow", source=source, field=where)
            polygons.append({"inclusion": it.command == POLY_IN,
                             "polygon": [[_deg(g.frame, g.x), _deg(g.frame, g.y)] for g in group],
                             "version": 1})
            i += n
            continue
        if it.command in (CIRCLE_IN, CIRCLE_OUT):
            circles.append({"circle": {"center": [_deg(it.frame, it.x), _deg(it.frame, it.y)],
                                       "radius": _jnum(it.param1)},
                            "inclusion": it.command == CIRCLE_IN, "version": 1})
        elif it.command == RETURN_POINT:
            breach = [_deg(it.frame, it.x), _deg(it.frame, it.y), _jnum(it.z)]
        else:
            raise InputError(f"command {it.command} is not a fence item", source=source,
                             field=where)
        i += 1
    return polygons, circles, breach


def format_plan(plan: MissionPlan) -> str:
    """``.plan`` text (Qt's indented JSON: four spaces, keys sorted)."""
    return json.dumps(plan_document(plan), indent=4, allow_nan=False) + "\n"


# --------------------------------------------------------------------------------------------
# QGC WPL 110
# --------------------------------------------------------------------------------------------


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
            check_latlon(coordinate_from_int(it.frame, it.x), coordinate_from_int(it.frame, it.y),
                         source=source, field=where)
        else:
            check_item(it, source=source, field=where)
    first = rows[0]
    home = Home(coordinate_from_int(first.frame, first.x),
                coordinate_from_int(first.frame, first.y), float(first.z))
    return MissionPlan(items=tuple(_renumber(rows[1:], MISSION)), home=home, source=source)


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


# --------------------------------------------------------------------------------------------
# files by extension
# --------------------------------------------------------------------------------------------


def file_format(path: str | Path) -> str:
    """``"plan"`` or ``"wpl"`` from the file name's extension; InputError otherwise."""
    suffix = Path(path).suffix.lower()
    if suffix in PLAN_EXTENSIONS:
        return "plan"
    if suffix in WPL_EXTENSIONS:
        return "wpl"
    raise InputError(f"unknown mission file extension {suffix or '(none)'!r}: use .plan "
                     f"(QGroundControl) or {', '.join(WPL_EXTENSIONS)} (QGC WPL 110)",
                     source=str(path))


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


# --------------------------------------------------------------------------------------------
# comparing and measuring
# --------------------------------------------------------------------------------------------


def _f32(v: float) -> float:
    return float(np.float32(v))


def same_item(a: MissionItem, b: MissionItem) -> bool:
    """Equal as MISSION_ITEM_INT carries them: ints exactly, floats after float32 rounding,
    NaN equal to NaN; ``current`` is the vehicle's business and is not compared."""
    if (a.frame, a.command, a.autocontinue, a.x, a.y) != (b.frame, b.command, b.autocontinue,
                                                          b.x, b.y):
        return False
    for name in ("param1", "param2", "param3", "param4", "z"):
        va, vb = _f32(getattr(a, name)), _f32(getattr(b, name))
        if not (va == vb or (math.isnan(va) and math.isnan(vb))):
            return False
    return True


def first_difference(sent: Sequence[MissionItem], got: Sequence[MissionItem], *,
                     skip_first: bool = False) -> str | None:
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
    return (f"{command_name(it.command)} frame {it.frame} p=({it.param1:g}, {it.param2:g}, "
            f"{it.param3:g}, {it.param4:g}) x={it.x} y={it.y} z={it.z:g}")


def command_name(command: int) -> str:
    entry = mav.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


def frame_name(frame: int) -> str:
    entry = mav.enums["MAV_FRAME"].get(frame)
    return entry.name.removeprefix("MAV_FRAME_") if entry is not None else str(frame)


def has_position(it: MissionItem) -> bool:
    """A navigation item with a global position (lat/lon not both 0)."""
    return (it.command < mav.MAV_CMD_NAV_LAST and it.frame in GLOBAL_FRAMES
            and (it.x != 0 or it.y != 0))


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
        pts.append((coordinate_from_int(it.frame, it.x), coordinate_from_int(it.frame, it.y),
                    alt))
    if len(pts) < 2:
        return 0.0
    arr = np.array(pts)
    north, east = latlon_to_ne(arr[:, 0], arr[:, 1], float(arr[0, 0]), float(arr[0, 1]))
    d = np.diff(np.column_stack([north, east, arr[:, 2]]), axis=0)
    return float(np.linalg.norm(d, axis=1).sum())
