"""QGroundControl ``.plan`` files: reading (validated in full, errors naming the JSON path) and
writing as QGroundControl writes them (keys sorted, four-space indent, NaN as ``null``). The
format and its sources are listed in :mod:`mavswarm.qgcplan`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from mavswarm.errors import InputError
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
from mavswarm.qgcplan.checks import JsonReader, check_item, check_latlon, kind_of, reject_constant
from mavswarm.qgcplan.model import (
    ALT_MODE,
    CIRCLE_IN,
    CIRCLE_OUT,
    DO_JUMP,
    PLAN_FRAME,
    POLY_IN,
    POLY_OUT,
    RALLY_FRAMES,
    RALLY_POINT,
    RETURN_POINT,
    MissionPlan,
    renumber,
)
from mavswarm.scenario import Home


def parse_plan(text: str, *, source: str = "<memory>") -> MissionPlan:
    """Parse QGroundControl ``.plan`` JSON text. Raises :class:`InputError` naming the path."""
    text = text.removeprefix("\ufeff")
    if not text.strip():
        raise InputError("empty file", source=source)
    try:
        doc = json.loads(text, parse_constant=reject_constant)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"not JSON: {exc.msg}", source=source, field=f"line {exc.lineno} column {exc.colno}"
        ) from exc
    except ValueError as exc:
        raise InputError(str(exc), source=source) from exc
    except RecursionError as exc:
        raise InputError(
            "arrays/objects nested too deeply for the JSON parser", source=source
        ) from exc
    j = JsonReader(source)
    root = j.obj(doc, "(top level)")
    file_type = root.get("fileType")
    if file_type != "Plan":
        raise j.fail(
            "fileType",
            f'expected "Plan" (a QGroundControl plan), got '
            f"{kind_of(file_type) if file_type is not None else 'nothing'}",
        )
    version = j.int_(j.key(root, "version", "(top level)"), "version")
    if version != 1:
        raise j.fail("version", f"plan file version {version} is not supported (only 1)")
    mission = j.obj(j.key(root, "mission", "(top level)"), "mission")
    mversion = j.int_(j.key(mission, "version", "mission"), "mission.version")
    if mversion != 2:
        raise j.fail(
            "mission.version",
            f"mission version {mversion} is not supported (only 2,"
            " what QGroundControl 3.2 and later write)",
        )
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
    hlat, hlon, halt = j.latlon(
        j.key(mission, "plannedHomePosition", "mission"), "mission.plannedHomePosition", alt=True
    )
    raw_items = j.arr(j.key(mission, "items", "mission"), "mission.items")
    items: list[MissionItem] = []
    jump_ids: dict[int, int] = {}
    for i, raw in enumerate(raw_items):
        path = f"mission.items[{i}]"
        obj = j.obj(raw, path)
        kind = obj.get("type")
        if kind == "ComplexItem":
            ctype = obj.get("complexItemType")
            raise j.fail(
                path,
                f"ComplexItem {ctype!r} is not supported (mavswarm reads "
                "SimpleItem only; survey, corridor and structure scans need "
                "QGroundControl to expand them)",
            )
        if kind != "SimpleItem":
            raise j.fail(f"{path}.type", f'expected "SimpleItem", got {kind_of(kind)}')
        item, jump_id = _parse_simple(j, obj, path)
        if jump_id is not None:
            if jump_id in jump_ids:
                raise j.fail(
                    f"{path}.doJumpId",
                    f"doJumpId {jump_id} repeats mission.items[{jump_ids[jump_id] - 1}]",
                )
            jump_ids[jump_id] = len(items) + 1
        items.append(item)
    # DO_JUMP param1 names a doJumpId; the vehicle needs the target's sequence number
    for i, it in enumerate(items):
        if it.command == DO_JUMP:
            target = int(it.param1) if math.isfinite(it.param1) else -1
            if target not in jump_ids:
                raise j.fail(
                    f"mission.items[{i}].params[0]",
                    f"DO_JUMP to doJumpId {it.param1:g}, which no item has",
                )
            items[i] = replace(it, param1=float(jump_ids[target]))
    fence = _parse_fence(j, root.get("geoFence"))
    rally = _parse_rally(j, root.get("rallyPoints"))
    return MissionPlan(
        items=tuple(renumber(items, MISSION)),
        home=Home(hlat, hlon, halt),
        fence=tuple(renumber(fence, FENCE)),
        rally=tuple(renumber(rally, RALLY)),
        firmware_type=firmware,
        vehicle_type=vehicle_type,
        cruise_speed_m_s=speeds.get("cruiseSpeed", 15.0),
        hover_speed_m_s=speeds.get("hoverSpeed", 5.0),
        source=source,
    )


def _parse_simple(j: JsonReader, obj: dict[str, Any], path: str) -> tuple[MissionItem, int | None]:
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
                raise j.fail(
                    f"{path}.params[{k}]",
                    "null (NaN) is not allowed here: "
                    f"{'latitude' if k == 4 else 'longitude'} travels as an integer",
                )
            p[k] = 0.0  # as MAVSDK's import does
    if frame in GLOBAL_FRAMES:
        check_latlon(p[4], p[5], source=j.source, field=f"{path}.params[4..5]")
    item = MissionItem(
        frame=frame,
        command=command,
        autocontinue=int(autocontinue),
        param1=p[0],
        param2=p[1],
        param3=p[2],
        param4=p[3],
        x=coordinate_to_int(frame, p[4]),
        y=coordinate_to_int(frame, p[5]),
        z=p[6],
    )
    check_item(item, source=j.source, field=path)
    return item, jump_id


def _parse_fence(j: JsonReader, raw: object) -> list[MissionItem]:
    if raw is None:
        return []
    fence = j.obj(raw, "geoFence")
    version = j.int_(j.key(fence, "version", "geoFence"), "geoFence.version")
    if version == 1:  # QGroundControl ignores these; refuse rather than drop a real fence
        if fence.get("polygon"):
            raise j.fail(
                "geoFence",
                "geofence version 1 (QGroundControl before 3.3) is not "
                "supported: open and save the plan in a newer QGroundControl",
            )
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
            raise j.fail(
                f"{path}.polygon", f"a polygon needs 3 or more vertices, got {len(vertices)}"
            )
        for k, v in enumerate(vertices):
            lat, lon = j.latlon(v, f"{path}.polygon[{k}]", alt=False)
            out.append(
                _fence_item(POLY_IN if inclusion else POLY_OUT, lat, lon, float(len(vertices)))
            )
    circles = j.arr(j.key(fence, "circles", "geoFence"), "geoFence.circles")
    for i, raw_circle in enumerate(circles):
        path = f"geoFence.circles[{i}]"
        circle = j.obj(raw_circle, path)
        cv = circle.get("version", 1)
        if cv != 1 or circle.get("homeCentered"):
            raise j.fail(
                path,
                "a home-centred circle (version 2) is not supported: MAVLink "
                "common has no MAV_CMD_NAV_FENCE_HOME_CIRCLE_INCLUSION in this dialect",
            )
        inclusion = j.bool_(j.key(circle, "inclusion", path), f"{path}.inclusion")
        body = j.obj(j.key(circle, "circle", path), f"{path}.circle")
        lat, lon = j.latlon(
            j.key(body, "center", f"{path}.circle"), f"{path}.circle.center", alt=False
        )
        radius = j.num(j.key(body, "radius", f"{path}.circle"), f"{path}.circle.radius")
        if not radius > 0:
            raise j.fail(f"{path}.circle.radius", f"must be > 0, got {radius}")
        out.append(_fence_item(CIRCLE_IN if inclusion else CIRCLE_OUT, lat, lon, radius))
    if "breachReturn" in fence:
        lat, lon, alt = j.latlon(fence["breachReturn"], "geoFence.breachReturn", alt=True)
        out.append(
            MissionItem(
                frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                command=RETURN_POINT,
                autocontinue=0,
                x=coordinate_to_int(mav.MAV_FRAME_GLOBAL, lat),
                y=coordinate_to_int(mav.MAV_FRAME_GLOBAL, lon),
                z=alt,
                mission_type=FENCE,
            )
        )
    return out


def _fence_item(command: int, lat: float, lon: float, param1: float) -> MissionItem:
    return MissionItem(
        frame=mav.MAV_FRAME_GLOBAL,
        command=command,
        autocontinue=0,
        param1=param1,
        x=coordinate_to_int(mav.MAV_FRAME_GLOBAL, lat),
        y=coordinate_to_int(mav.MAV_FRAME_GLOBAL, lon),
        mission_type=FENCE,
    )


def _parse_rally(j: JsonReader, raw: object) -> list[MissionItem]:
    if raw is None:
        return []
    rally = j.obj(raw, "rallyPoints")
    version = j.int_(j.key(rally, "version", "rallyPoints"), "rallyPoints.version")
    if version not in (2, 3):
        raise j.fail(
            "rallyPoints.version", f"rally point version {version} is not supported (2 or 3)"
        )
    out: list[MissionItem] = []
    for i, raw_point in enumerate(
        j.arr(j.key(rally, "points", "rallyPoints"), "rallyPoints.points")
    ):
        path = f"rallyPoints.points[{i}]"
        frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT
        if version == 3:
            point = j.obj(raw_point, path)
            raw_point = j.key(point, "coordinate", path)
            frame = j.int_(j.key(point, "frame", path), f"{path}.frame")
            if frame not in RALLY_FRAMES:
                raise j.fail(f"{path}.frame", f"frame {frame} is not one of 0, 3, 10")
            path = f"{path}.coordinate"
        lat, lon, alt = j.latlon(raw_point, path, alt=True)
        out.append(
            MissionItem(
                frame=frame,
                command=RALLY_POINT,
                autocontinue=0,
                x=coordinate_to_int(frame, lat),
                y=coordinate_to_int(frame, lon),
                z=alt,
                mission_type=RALLY,
            )
        )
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
        frame = PLAN_FRAME.get(it.frame, it.frame)
        param1 = it.param1
        if it.command == DO_JUMP:  # our targets are already doJumpIds (index + 1)
            param1 = float(param1)
        obj: dict[str, Any] = {
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": i + 1,
            "frame": frame,
            "params": [
                _jnum(param1),
                _jnum(it.param2),
                _jnum(it.param3),
                _jnum(it.param4),
                _deg(it.frame, it.x),
                _deg(it.frame, it.y),
                _jnum(it.z),
            ],
            "type": "SimpleItem",
        }
        if frame in ALT_MODE and it.command < mav.MAV_CMD_NAV_LAST:
            obj["AMSLAltAboveTerrain"] = None
            obj["Altitude"] = _jnum(it.z)
            obj["AltitudeMode"] = ALT_MODE[frame]
        items.append(dict(sorted(obj.items())))
    polygons, circles, breach = _fence_shapes(plan.fence, plan.source)
    fence: dict[str, Any] = {"circles": circles, "polygons": polygons, "version": 2}
    if breach is not None:
        fence["breachReturn"] = breach
    rally_frames = {it.frame for it in plan.rally}
    if rally_frames <= {mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}:
        rally: dict[str, Any] = {
            "points": [
                [_deg(it.frame, it.x), _deg(it.frame, it.y), _jnum(it.z)] for it in plan.rally
            ],
            "version": 2,
        }
    else:  # version 2 cannot say AMSL or terrain altitudes
        rally = {
            "points": [
                {
                    "coordinate": [_deg(it.frame, it.x), _deg(it.frame, it.y), _jnum(it.z)],
                    "frame": PLAN_FRAME.get(it.frame, it.frame),
                }
                for it in plan.rally
            ],
            "version": 3,
        }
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
            "plannedHomePosition": [_jnum(home.lat_deg), _jnum(home.lon_deg), _jnum(home.alt_m)],
            "vehicleType": plan.vehicle_type,
            "version": 2,
        },
        "rallyPoints": rally,
        "version": 1,
    }


def _fence_shapes(
    fence: Sequence[MissionItem], source: str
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
            group = fence[i : i + n]
            if (
                n < 3
                or len(group) < n
                or any(g.command != it.command or g.param1 != it.param1 for g in group)
            ):
                raise InputError(
                    f"polygon vertex count {it.param1:g} does not match the vertices that follow",
                    source=source,
                    field=where,
                )
            polygons.append(
                {
                    "inclusion": it.command == POLY_IN,
                    "polygon": [[_deg(g.frame, g.x), _deg(g.frame, g.y)] for g in group],
                    "version": 1,
                }
            )
            i += n
            continue
        if it.command in (CIRCLE_IN, CIRCLE_OUT):
            circles.append(
                {
                    "circle": {
                        "center": [_deg(it.frame, it.x), _deg(it.frame, it.y)],
                        "radius": _jnum(it.param1),
                    },
                    "inclusion": it.command == CIRCLE_IN,
                    "version": 1,
                }
            )
        elif it.command == RETURN_POINT:
            breach = [_deg(it.frame, it.x), _deg(it.frame, it.y), _jnum(it.z)]
        else:
            raise InputError(
                f"command {it.command} is not a fence item", source=source, field=where
            )
        i += 1
    return polygons, circles, breach


def format_plan(plan: MissionPlan) -> str:
    """``.plan`` text (Qt's indented JSON: four spaces, keys sorted)."""
    return json.dumps(plan_document(plan), indent=4, allow_nan=False) + "\n"
