"""Mission building and QGC WPL 110 files, checked against pymavlink's own ``mavwp`` reader."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavwp

from mavswarm.errors import InputError
from mavswarm.geo import latlon_to_ne
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.missions import (
    build_mission,
    format_waypoints,
    parse_waypoints,
    read_waypoints,
    write_waypoints,
)
from mavswarm.scenario import Home

HOME = Home(47.397742, 8.545594, 488.0)
POINTS = np.array([[10.0, 0.0, 5.0], [10.0, 12.0, 6.0], [-3.0, 4.0, 7.5]])


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_build_mission_layout(autopilot: str) -> None:
    items = build_mission(
        POINTS,
        home=HOME,
        takeoff_alt_m=5.0,
        autopilot=autopilot,  # type: ignore[arg-type]
        speed_m_s=4.0,
        hold_s=1.0,
    )
    assert [it.seq for it in items] == list(range(len(items)))
    cmds = [it.command for it in items]
    offset = 1 if autopilot == "ardupilot" else 0
    assert cmds[offset] == mav.MAV_CMD_NAV_TAKEOFF
    assert cmds[offset + 1] == mav.MAV_CMD_DO_CHANGE_SPEED
    wps = [it for it in items[offset + 2 :] if it.command == mav.MAV_CMD_NAV_WAYPOINT]
    assert len(wps) == 3
    assert cmds[-1] == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
    north, east = latlon_to_ne(
        np.array([w.x for w in wps]) / 1e7,
        np.array([w.y for w in wps]) / 1e7,
        HOME.lat_deg,
        HOME.lon_deg,
    )
    assert np.allclose(north, POINTS[:, 0], atol=0.02)
    assert np.allclose(east, POINTS[:, 1], atol=0.02)
    assert [w.z for w in wps] == POINTS[:, 2].tolist()
    assert all(w.param1 == 1.0 for w in wps)


def test_file_round_trip(tmp_path: Path) -> None:
    items = build_mission(POINTS, home=HOME, takeoff_alt_m=5.0, finish="land")
    path = tmp_path / "m.waypoints"
    write_waypoints(path, items)
    again = read_waypoints(path)
    assert len(again) == len(items)
    for a, b in zip(items, again, strict=True):
        assert (a.seq, a.frame, a.command, a.x, a.y) == (b.seq, b.frame, b.command, b.x, b.y)
        assert a.z == pytest.approx(b.z)


def test_mavwp_reads_what_we_write(tmp_path: Path) -> None:
    items = build_mission(POINTS, home=HOME, takeoff_alt_m=5.0, autopilot="px4")
    path = tmp_path / "m.waypoints"
    write_waypoints(path, items)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(items)
    for ours, theirs in zip(items, [loader.wp(i) for i in range(loader.count())], strict=True):
        assert theirs.command == ours.command
        assert theirs.frame == ours.frame
        if ours.frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
            assert round(theirs.x * 1e7) == ours.x
        if math.isnan(ours.param4):
            assert math.isnan(theirs.param4)


def test_we_read_what_mavwp_writes(tmp_path: Path) -> None:
    loader = mavwp.MAVWPLoader()
    for seq, (lat, lon, alt) in enumerate([(47.39, 8.54, 0.0), (47.3981, 8.5461, 10.0)]):
        loader.add(
            mav.MAVLink_mission_item_message(
                1,
                1,
                seq,
                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                mav.MAV_CMD_NAV_WAYPOINT,
                0,
                1,
                0,
                2.0,
                0,
                0,
                lat,
                lon,
                alt,
            )
        )
    path = tmp_path / "theirs.waypoints"
    loader.save(str(path))
    items = read_waypoints(path)
    assert [it.x for it in items] == [473900000, 473981000]
    assert items[1].param2 == 2.0
    assert items[1].z == 10.0


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("QGC WPL 100\n", "line 1"),
        ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t47\t8\t5\n", "line 2"),
        (
            "QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t47\t8\t5\t1\n"
            "2\t0\t3\t16\t0\t0\t0\t0\t47\t8\t5\t1\n",
            "line 3",
        ),
        ("QGC WPL 110\n0\t0\t3\t16\tx\t0\t0\t0\t47\t8\t5\t1\n", "line 2"),
        ("QGC WPL 110\n0\t0\t3\t99999\t0\t0\t0\t0\t47\t8\t5\t1\n", "line 2"),
    ],
)
def test_bad_files_name_the_line(text: str, line: str) -> None:
    with pytest.raises(InputError) as info:
        parse_waypoints(text, source="bad.waypoints")
    assert info.value.field == line
    assert info.value.source == "bad.waypoints"


def test_bad_waypoints_are_rejected() -> None:
    with pytest.raises(InputError):
        build_mission([[0.0, math.inf, 1.0]], home=HOME, takeoff_alt_m=5.0)
    with pytest.raises(InputError):
        build_mission(POINTS, home=HOME, takeoff_alt_m=0.0)


def test_format_is_tab_separated() -> None:
    text = format_waypoints(build_mission(POINTS[:1], home=HOME, takeoff_alt_m=3.0))
    assert text.splitlines()[0] == "QGC WPL 110"
    assert all(len(row.split("\t")) == 12 for row in text.splitlines()[1:])


def _row(
    frame: int = 3, p: str = "0\t0\t0\t0", x: str = "47.3", y: str = "8.5", z: str = "10"
) -> str:
    return f"QGC WPL 110\n0\t1\t{frame}\t16\t{p}\t{x}\t{y}\t{z}\t1\n"


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        (_row(frame=0, x="500"), "latitude (x) must be within -90..90 degrees, got 500.0"),
        (_row(y="-180.5"), "longitude (y) must be within -180..180 degrees, got -180.5"),
        (_row(z="inf"), "z must be a float32 number or nan, got inf"),
        (_row(z="1e39"), "z must be a float32 number or nan, got 1e+39"),
        (_row(p="0\t-inf\t0\t0"), "param2 must be a float32 number or nan, got -inf"),
        (_row(x="nan"), "x/y must be finite, got nan, 8.5"),
        (
            _row(frame=1, x="300000"),
            "local x/y must be within +-214748.3647 m (int32 of 1e-4 m), got 300000.0, 8.5",
        ),
        (
            _row(frame=2, x="1.5", y="0"),
            "x (param5/6) must be an int32 integer in frame 2 (MISSION_ITEM_INT carries it as "
            "one), got 1.5",
        ),
    ],
)
def test_values_are_checked_not_clamped(text: str, problem: str) -> None:
    with pytest.raises(InputError) as info:
        parse_waypoints(text, source="bad.waypoints")
    assert (info.value.field, info.value.problem) == ("line 2", problem)


def test_nan_params_mean_default() -> None:
    # MAVLink: NaN in a float param is "use the default" (PX4: keep the heading)
    (item,) = parse_waypoints(_row(p="nan\t0\t0\tnan", z="nan"))
    assert math.isnan(item.param1)
    assert math.isnan(item.param4)
    assert math.isnan(item.z)
    assert (item.x, item.y) == (473000000, 85000000)


def test_limits_of_each_frame_are_accepted() -> None:
    items = parse_waypoints(_row(frame=0, x="-90", y="180"))
    assert (items[0].x, items[0].y) == (-900000000, 1800000000)
    items = parse_waypoints(_row(frame=2, x="2147483647", y="-3"))
    assert (items[0].x, items[0].y) == (2**31 - 1, -3)


def test_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "bom.waypoints"
    path.write_bytes(b"\xef\xbb\xbf" + _row().encode())
    (item,) = read_waypoints(path)
    assert item.x == 473000000
    (again,) = parse_waypoints("\ufeff" + _row())
    assert again == item
