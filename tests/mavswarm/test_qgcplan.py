"""QGroundControl ``.plan`` and ``QGC WPL 110`` files: QGroundControl's layout, round trips
(ours, and pymavlink's ``mavwp``), the vehicle lists per autopilot, and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavwp

from mavswarm.errors import InputError
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import FENCE, MISSION, RALLY, MissionItem
from mavswarm.missions import build_mission
from mavswarm.qgcplan import (
    ARDUPILOT,
    PX4,
    MissionPlan,
    format_plan,
    parse_plan,
    parse_wpl,
    path_length_m,
    plan_frames,
    read_mission_file,
    same_item,
    write_mission_file,
)
from mavswarm.scenario import Home

HOME = Home(47.397742, 8.545594, 488.0)
REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT


def wp(lat: float, lon: float, alt: float, **kw: float) -> MissionItem:
    return MissionItem(
        frame=REL,
        command=mav.MAV_CMD_NAV_WAYPOINT,
        x=round(lat * 1e7),
        y=round(lon * 1e7),
        z=alt,
        **kw,  # type: ignore[arg-type]
    )


def fence_and_rally_plan() -> MissionPlan:
    items = [
        MissionItem(
            frame=REL,
            command=mav.MAV_CMD_NAV_TAKEOFF,
            param4=math.nan,
            x=473977420,
            y=85455940,
            z=10.0,
        ),
        MissionItem(
            frame=mav.MAV_FRAME_MISSION,
            command=mav.MAV_CMD_DO_CHANGE_SPEED,
            param1=1.0,
            param2=4.5,
            param3=-1.0,
        ),
        wp(47.3980, 8.5460, 12.5, param1=2.0, param4=math.nan),
        wp(47.3985, 8.5465, 15.0),
        MissionItem(
            frame=mav.MAV_FRAME_MISSION, command=mav.MAV_CMD_DO_JUMP, param1=3.0, param2=2.0
        ),  # back to the first waypoint (doJumpId 3), twice
        MissionItem(frame=mav.MAV_FRAME_MISSION, command=mav.MAV_CMD_NAV_RETURN_TO_LAUNCH),
    ]
    g = mav.MAV_FRAME_GLOBAL
    poly = [(47.396, 8.543), (47.400, 8.543), (47.400, 8.549), (47.396, 8.549)]
    fence = [
        MissionItem(
            frame=g,
            command=mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            autocontinue=0,
            param1=4.0,
            x=round(a * 1e7),
            y=round(b * 1e7),
        )
        for a, b in poly
    ]
    fence += [
        MissionItem(
            frame=g,
            command=mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
            autocontinue=0,
            param1=3.0,
            x=round(a * 1e7),
            y=round(b * 1e7),
        )
        for a, b in [(47.3975, 8.5445), (47.3978, 8.5445), (47.3978, 8.5449)]
    ]
    fence.append(
        MissionItem(
            frame=g,
            command=mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
            autocontinue=0,
            param1=25.5,
            x=473990000,
            y=85470000,
        )
    )
    fence.append(
        MissionItem(
            frame=REL,
            command=mav.MAV_CMD_NAV_FENCE_RETURN_POINT,
            autocontinue=0,
            x=473978000,
            y=85456000,
            z=20.0,
        )
    )
    rally = [
        MissionItem(
            frame=REL,
            command=mav.MAV_CMD_NAV_RALLY_POINT,
            autocontinue=0,
            x=473979000,
            y=85458000,
            z=30.0,
        )
    ]
    return MissionPlan(
        items=tuple(items),
        home=HOME,
        fence=tuple(fence),
        rally=tuple(rally),
        firmware_type=PX4,
        cruise_speed_m_s=12.0,
        hover_speed_m_s=4.5,
    )


def same(a: tuple[MissionItem, ...], b: tuple[MissionItem, ...]) -> bool:
    """Item lists equal field by field, NaN equal to NaN (dataclass == is not)."""
    if len(a) != len(b):
        return False
    return all(
        same_item(x, y) and (x.seq, x.current, x.mission_type) == (y.seq, y.current, y.mission_type)
        for x, y in zip(a, b, strict=True)
    )


def renumbered(plan: MissionPlan) -> MissionPlan:
    return parse_plan(format_plan(plan))


def test_plan_round_trip_with_fence_and_rally(tmp_path: Path) -> None:
    plan = renumbered(fence_and_rally_plan())  # numbered as a reader numbers them
    path = tmp_path / "p.plan"
    assert write_mission_file(path, plan) == []
    again = read_mission_file(path)
    assert same(again.items, plan.items)
    assert same(again.fence, plan.fence)
    assert same(again.rally, plan.rally)
    assert again.home == plan.home
    assert (again.cruise_speed_m_s, again.hover_speed_m_s) == (12, 4.5)
    assert path.read_text() == format_plan(again)  # byte for byte the same on a second write
    assert [it.mission_type for it in again.fence] == [FENCE] * len(plan.fence)
    assert again.rally[0].mission_type == RALLY
    assert math.isnan(again.items[0].param4)


def test_plan_file_layout_is_what_qgroundcontrol_writes() -> None:
    text = format_plan(fence_and_rally_plan())
    doc = json.loads(text)
    assert text.startswith('{\n    "fileType": "Plan",\n    "geoFence"')  # Qt: 4 spaces, sorted
    assert (
        list(doc)
        == sorted(doc)
        == ["fileType", "geoFence", "groundStation", "mission", "rallyPoints", "version"]
    )
    assert (doc["fileType"], doc["version"], doc["groundStation"]) == ("Plan", 1, "QGroundControl")
    m = doc["mission"]
    assert m["version"] == 2
    assert m["firmwareType"] == PX4
    assert m["vehicleType"] == 2
    assert (m["cruiseSpeed"], m["hoverSpeed"]) == (12, 4.5)
    assert m["plannedHomePosition"] == [47.397742, 8.545594, 488]
    takeoff, speed, first = m["items"][0], m["items"][1], m["items"][2]
    assert sorted(takeoff) == [
        "AMSLAltAboveTerrain",
        "Altitude",
        "AltitudeMode",
        "autoContinue",
        "command",
        "doJumpId",
        "frame",
        "params",
        "type",
    ]
    assert takeoff["type"] == "SimpleItem"
    assert takeoff["AltitudeMode"] == 1
    assert takeoff["params"][3] is None
    assert takeoff["AMSLAltAboveTerrain"] is None
    assert takeoff["Altitude"] == 10
    assert takeoff["params"][6] == 10
    assert "Altitude" not in speed
    assert speed["params"] == [1, 4.5, -1, 0, 0, 0, 0]
    assert [it["doJumpId"] for it in m["items"]] == [1, 2, 3, 4, 5, 6]
    assert first["params"][4:] == [47.398, 8.546, 12.5]
    assert m["items"][4]["params"][0] == 3  # DO_JUMP names a doJumpId
    fence = doc["geoFence"]
    assert fence["version"] == 2
    assert [p["inclusion"] for p in fence["polygons"]] == [True, False]
    assert fence["polygons"][0]["version"] == 1
    assert fence["polygons"][0]["polygon"][0] == [47.396, 8.543]
    assert fence["circles"] == [
        {"circle": {"center": [47.399, 8.547], "radius": 25.5}, "inclusion": False, "version": 1}
    ]
    assert fence["breachReturn"] == [47.3978, 8.5456, 20]
    assert doc["rallyPoints"] == {"points": [[47.3979, 8.5458, 30]], "version": 2}


# QGroundControl's own example (docs/en/qgc-dev-guide/file_formats/plan.md), with a fence
QGC_PLAN = """{
    "fileType": "Plan",
    "geoFence": {
        "circles": [{"circle": {"center": [47.39756763610029, 8.544649762407738],
                     "radius": 319.85}, "inclusion": true, "version": 1}],
        "polygons": [{"inclusion": true, "polygon": [[47.39807773798406, 8.543834631785785],
                     [47.39983519888905, 8.550024648373267], [47.39641100087146, 8.54499282423751],
                     [47.395590322265186, 8.539435808992085]], "version": 1}],
        "version": 2
    },
    "groundStation": "QGroundControl",
    "mission": {
        "cruiseSpeed": 15, "firmwareType": 12, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
        "items": [{"AMSLAltAboveTerrain": null, "Altitude": 50, "AltitudeMode": 0,
                   "autoContinue": true, "command": 22, "doJumpId": 1, "frame": 3,
                   "params": [15, 0, 0, null, 47.3985099, 8.5451002, 50], "type": "SimpleItem"}],
        "plannedHomePosition": [47.3977419, 8.545594, 487.989],
        "vehicleType": 2, "version": 2
    },
    "rallyPoints": {"points": [[47.39760401, 8.5509154, 50]], "version": 2},
    "version": 1
}
"""


def test_reads_qgroundcontrols_example() -> None:
    plan = parse_plan(QGC_PLAN, source="qgc.plan")
    assert plan.home == Home(47.3977419, 8.545594, 487.989)
    (takeoff,) = plan.items
    assert (takeoff.command, takeoff.frame, takeoff.param1) == (22, 3, 15.0)
    assert math.isnan(takeoff.param4)
    assert (takeoff.x, takeoff.y, takeoff.z) == (473985099, 85451002, 50.0)
    assert [it.command for it in plan.fence] == [5001] * 4 + [5003]
    assert [it.param1 for it in plan.fence] == [4.0] * 4 + [319.85]
    assert plan.rally[0].command == 5100
    assert plan.rally[0].frame == REL


def test_vehicle_lists_per_autopilot() -> None:
    plan = renumbered(fence_and_rally_plan())
    ap = plan.vehicle_items(ARDUPILOT)
    assert ap[0].command == mav.MAV_CMD_NAV_WAYPOINT
    assert ap[0].frame == mav.MAV_FRAME_GLOBAL
    assert (ap[0].x, ap[0].y, ap[0].z) == (473977420, 85455940, 488.0)
    assert [it.seq for it in ap] == list(range(len(plan.items) + 1))
    assert ap[5].command == mav.MAV_CMD_DO_JUMP
    assert ap[5].param1 == 3.0
    px4 = plan.vehicle_items(PX4)
    assert len(px4) == len(plan.items)
    assert px4[4].param1 == 2.0
    assert all(it.mission_type == MISSION for it in px4)
    assert same(MissionPlan.from_vehicle(ap, ARDUPILOT).items, plan.items)
    assert same(MissionPlan.from_vehicle(px4, PX4, home=HOME).items, plan.items)


def test_waypoints_home_row_and_mavwp_round_trip(tmp_path: Path) -> None:
    plan = renumbered(fence_and_rally_plan())
    path = tmp_path / "m.waypoints"
    lost = write_mission_file(path, plan)
    assert lost == ["geofence (9 items)", "rally points (1 items)"]
    rows = path.read_text().splitlines()
    assert rows[1].split("\t")[:4] == ["0", "1", "0", "16"]  # Mission Planner's home row
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(plan.items) + 1
    theirs = [loader.wp(i) for i in range(loader.count())]
    assert (theirs[0].x, theirs[0].y, theirs[0].z) == pytest.approx(
        (HOME.lat_deg, HOME.lon_deg, 488.0)
    )
    for ours, t in zip(plan.items, theirs[1:], strict=True):
        assert (t.command, t.frame, t.autocontinue) == (ours.command, ours.frame, ours.autocontinue)
        for name in ("param1", "param2", "param3", "param4", "z"):
            a, b = getattr(ours, name), getattr(t, name)
            assert (math.isnan(a) and math.isnan(b)) or a == b
        if ours.frame == REL:
            assert round(t.x * 1e7) == ours.x
            assert round(t.y * 1e7) == ours.y
    again = read_mission_file(path)  # .plan -> .waypoints -> us: the mission is unchanged
    assert same(again.items, plan.items)
    assert again.home == plan.home
    # and what mavwp writes (6 decimals) we read, its row 0 as home
    loader.save(str(tmp_path / "theirs.waypoints"))
    mine = read_mission_file(tmp_path / "theirs.waypoints")
    assert len(mine.items) == len(plan.items)
    assert mine.home is not None
    assert mine.home.lat_deg == pytest.approx(HOME.lat_deg, abs=1e-6)
    assert all(
        abs(a.x - b.x) <= 5 and a.command == b.command
        for a, b in zip(mine.items, plan.items, strict=True)
    )


def test_mission_planner_home_row_with_command_0_is_home() -> None:
    text = (
        "QGC WPL 110\n0\t1\t0\t0\t0\t0\t0\t0\t-35.3632621\t149.1652374\t584.09\t1\n"
        "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t20\t1\n"
    )
    plan = parse_wpl(text, source="mp.waypoints")
    assert plan.home == Home(-35.3632621, 149.1652374, 584.09)
    assert [it.command for it in plan.items] == [22]


def test_built_missions_survive_both_formats(tmp_path: Path) -> None:
    items = build_mission(
        np.array([[10.0, 0.0, 5.0], [10.0, 12.0, 6.0]]),
        home=HOME,
        takeoff_alt_m=5.0,
        autopilot="px4",
        speed_m_s=3.0,
    )
    plan = MissionPlan(items=tuple(plan_frames(items)), home=HOME, firmware_type=PX4)
    write_mission_file(tmp_path / "a.plan", plan)
    write_mission_file(tmp_path / "a.waypoints", read_mission_file(tmp_path / "a.plan"))
    back = read_mission_file(tmp_path / "a.waypoints")
    assert all(same_item(a, b) for a, b in zip(back.items, plan.items, strict=True))
    assert len(back.items) == len(items)
    assert path_length_m(back) == pytest.approx(5.0 + 10.0 + math.hypot(12.0, 1.0), abs=0.05)


def _plan_with(**changes: object) -> str:
    doc = json.loads(QGC_PLAN)
    item = doc["mission"]["items"][0]
    for key, value in changes.items():
        if key.startswith("item_"):
            item[key.removeprefix("item_")] = value
        else:
            doc[key] = value
    return json.dumps(doc)


BAD_PLANS = [
    ("", "", "empty file"),
    ("{ not json", "line 1 column 3", "not JSON"),
    (_plan_with(fileType="Mission"), "fileType", 'expected "Plan"'),
    (
        _plan_with(item_params=[15, 0, 0, None, 47.3, 8.5]),
        "mission.items[0].params",
        "expected 7 values",
    ),
    (
        json.dumps(
            {
                **json.loads(QGC_PLAN),
                "mission": {
                    **json.loads(QGC_PLAN)["mission"],
                    "items": [
                        {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True}
                    ],
                },
            }
        ),
        "mission.items[0]",
        "missing key 'params'",
    ),
    (
        _plan_with(item_params=[15, 0, 0, None, None, 8.5, 50]),
        "mission.items[0].params[4]",
        "null (NaN) is not allowed",
    ),
    (QGC_PLAN.replace("[15, 0, 0, null,", "[15, 0, 0, NaN,"), "", "NaN is not JSON"),
    (_plan_with(item_command=12345), "mission.items[0].command", "unknown command id 12345"),
    (
        _plan_with(item_params=[15, 0, 0, None, 97.5, 8.5, 50]),
        "mission.items[0].params[4..5]",
        "latitude 97.5 outside",
    ),
    (
        QGC_PLAN.replace("8.545594, 487.989", "208.5, 487.989"),
        "mission.plannedHomePosition",
        "longitude 208.5 outside",
    ),
    (
        _plan_with(item_type="ComplexItem", item_complexItemType="survey"),
        "mission.items[0]",
        "ComplexItem 'survey' is not supported",
    ),
    (
        _plan_with(item_command=177, item_frame=2, item_params=[7, 1, 0, 0, 0, 0, 0]),
        "mission.items[0].params[0]",
        "DO_JUMP to doJumpId 7",
    ),
    (
        QGC_PLAN.replace('"radius": 319.85}', '"radius": -1}'),
        "geoFence.circles[0].circle.radius",
        "must be > 0",
    ),
]


@pytest.mark.parametrize(("text", "field", "problem"), BAD_PLANS)
def test_bad_plans_name_the_json_path(tmp_path: Path, text: str, field: str, problem: str) -> None:
    path = tmp_path / "bad.plan"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_mission_file(path)
    assert info.value.source == str(path)
    assert info.value.field == field
    assert problem in info.value.problem
    assert str(info.value).startswith(f"{path}: ")


def test_unreadable_and_unknown_files(tmp_path: Path) -> None:
    (tmp_path / "d.plan").mkdir()
    (tmp_path / "latin1.waypoints").write_bytes(b"QGC WPL 110\n\xff\xfe\n")
    (tmp_path / "m.kml").write_text("<kml/>")
    for name, problem in (
        ("d.plan", "cannot read"),
        ("latin1.waypoints", "not UTF-8"),
        ("missing.plan", "cannot read"),
        ("m.kml", "unknown mission file"),
    ):
        with pytest.raises(InputError) as info:
            read_mission_file(tmp_path / name)
        assert problem in str(info.value)
        assert name in str(info.value)


def test_a_downloaded_fence_that_is_no_polygon_is_refused_naming_the_vehicle() -> None:
    vertex = MissionItem(
        frame=mav.MAV_FRAME_GLOBAL,
        command=mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        param1=4.0,
        x=473970000,
        y=85450000,
    )
    plan = MissionPlan.from_vehicle([], PX4, fence=[vertex] * 3, source="vehicle 3")
    with pytest.raises(InputError) as info:
        format_plan(plan)
    assert str(info.value).startswith("vehicle 3: fence item 0: polygon vertex count 4")
