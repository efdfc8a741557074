"""Scenario parsing: valid files load, every error names file and field, nothing half-built."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mavswarm.errors import InputError
from mavswarm.scenario import Box, Column, load_scenario, parse_scenario, save_scenario

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def base() -> dict[str, Any]:
    return {
        "name": "t",
        "dims": 2,
        "area": {"min": [0, 0], "max": [20, 20]},
        "obstacles": [
            {"type": "box", "min": [8, 8], "max": [10, 10]},
            {"type": "column", "center": [3, 15], "radius_m": 1.0},
        ],
        "vehicles": [{"spawn": [0, 0]}, {"spawn": [0, 2], "autopilot": "px4"}],
        "pois": [{"position": [15, 15], "priority": "high"}, {"position": [5, 15]}],
        "params": {"collision_radius_m": 0.5, "cruise_alt_m": 7},
    }


def test_valid_2d_scenario() -> None:
    s = parse_scenario(base())
    assert s.dims == 2
    assert [v.system_id for v in s.vehicles] == [1, 2]
    assert [v.autopilot for v in s.vehicles] == ["ardupilot", "px4"]
    assert s.priority_array().tolist() == [True, False]
    assert s.poi_array()[:, 2].tolist() == [7.0, 7.0]  # cruise altitude
    box = s.obstacles[0]
    assert isinstance(box, Box)
    assert box.max_m[2] == 50.0  # 2D obstacles span the ceiling
    assert isinstance(s.obstacles[1], Column)
    assert s.box_array().shape == (2, 2, 3)
    inside = s.inside_obstacle(np.array([[9, 9, 3], [0, 0, 3], [3, 15.5, 1]]))
    assert inside.tolist() == [True, False, True]


def test_round_trip(tmp_path: Path) -> None:
    s = parse_scenario(base())
    path = tmp_path / "s.json"
    save_scenario(s, path)
    again = load_scenario(path)
    assert again.to_dict() == s.to_dict()


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.pop("dims"), "dims"),
        (lambda d: d.update(dims=4), "dims"),
        (lambda d: d["pois"][1].update(position=[1, 2, 3]), "pois[1].position"),
        (lambda d: d["pois"][0].update(priority="urgent"), "pois[0].priority"),
        (lambda d: d["pois"][0].update(position=[30, 1]), "pois[0].position"),
        (lambda d: d["vehicles"][1].update(autopilot="inav"), "vehicles[1].autopilot"),
        (lambda d: d["vehicles"][1].update(system_id=1), "vehicles[1].system_id"),
        (lambda d: d["obstacles"][0].update(max=[7, 10]), "obstacles[0].max[0]"),
        (lambda d: d["obstacles"][1].update(type="sphere"), "obstacles[1].type"),
        (lambda d: d["area"].update(max=[0, 20]), "area.max[0]"),
        (lambda d: d.update(params={"x": "fast"}), "params.x"),
        (lambda d: d.update(vehicles=[]), "vehicles"),
        (lambda d: d.update(colour="red"), "<root>"),
        (lambda d: d["area"].update(max=[int("9" * 401), 20]), "area.max[0]"),
        (lambda d: d["area"].update(min=[-1e300, 0]), "area.min[0]"),
        (lambda d: d["pois"][0].update(position=[15, 1e6]), "pois[0].position[1]"),
        (lambda d: d["obstacles"][1].update(radius_m=2e5), "obstacles[1].radius_m"),
        (lambda d: d.update(params={"x": 10**400}), "params.x"),
        (lambda d: d.update(params={"ceiling_m": 1e9}), "params.ceiling_m"),
        (lambda d: d["pois"][0].update(position=[9, 9]), "pois[0].position"),
        (lambda d: d["pois"][1].update(position=[3.5, 15]), "pois[1].position"),
        (lambda d: d["vehicles"][1].update(spawn=[9.5, 8.5]), "vehicles[1].spawn"),
        (lambda d: d.update(pois=[{"position": [1, 1]}] * 10_001), "pois"),
        (
            lambda d: d.update(obstacles=[{"type": "box", "min": [1, 1], "max": [2, 2]}] * 10_001),
            "obstacles",
        ),
    ],
)
def test_errors_name_the_field(mutate: Any, field: str) -> None:
    doc = base()
    mutate(doc)
    with pytest.raises(InputError) as info:
        parse_scenario(doc, source="x.json")
    assert info.value.field == field
    assert str(info.value).startswith(f"x.json: {field}: ")


def test_bad_json_names_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.json"
    path.write_text('{\n  "dims": 2,\n  oops\n}\n')
    with pytest.raises(InputError) as info:
        load_scenario(path)
    assert info.value.source == str(path)
    assert "line 3" in info.value.field


def test_3d_requires_column_height() -> None:
    doc = base()
    doc.update(dims=3, area={"min": [0, 0, 0], "max": [20, 20, 12]})
    doc["vehicles"] = [{"spawn": [0, 0, 0]}]
    doc["pois"] = [{"position": [5, 5, 6]}]
    doc["obstacles"] = [{"type": "column", "center": [3, 3], "radius_m": 1}]
    with pytest.raises(InputError) as info:
        parse_scenario(doc)
    assert info.value.field == "obstacles[0].height_m"


def test_committed_scenarios_are_valid() -> None:
    files = [p for p in sorted(MISSIONS.glob("*.json")) if "dims" in json.loads(p.read_text())]
    for path in files:
        s = load_scenario(path)
        assert s.vehicles, path


def test_hostile_values_are_shown_briefly() -> None:
    doc = base()
    doc["area"]["max"] = [int("9" * 401), 20]
    with pytest.raises(InputError) as info:
        parse_scenario(doc, source="x.json")
    assert str(info.value) == (
        "x.json: area.max[0]: expected a finite number, got an integer of 401 digits"
    )


def test_points_on_an_obstacle_surface_are_allowed() -> None:
    doc = base()
    doc["pois"][0]["position"] = [10, 9]  # on the box's face
    doc["pois"][1]["position"] = [4, 15]  # on the column's rim
    s = parse_scenario(doc)
    assert s.poi_array()[:, :2].tolist() == [[10.0, 9.0], [4.0, 15.0]]


def test_3d_points_above_an_obstacle_are_allowed() -> None:
    doc = base()
    doc.update(dims=3, area={"min": [0, 0, 0], "max": [20, 20, 12]})
    doc["vehicles"] = [{"spawn": [0, 0, 0]}]
    doc["obstacles"] = [
        {"type": "box", "min": [8, 8, 0], "max": [10, 10, 4]},
        {"type": "column", "center": [3, 15], "radius_m": 1, "height_m": 3},
    ]
    doc["pois"] = [{"position": [9, 9, 6]}, {"position": [3, 15, 5]}]
    assert len(parse_scenario(doc).pois) == 2
    doc["pois"] = [{"position": [9, 9, 6]}, {"position": [3, 15, 2]}]
    with pytest.raises(InputError) as info:
        parse_scenario(doc)
    assert str(info.value) == (
        "<memory>: pois[1].position: [3.0, 15.0, 2.0] lies inside obstacles[1]"
    )


def test_oversized_file_is_refused(tmp_path: Path) -> None:
    from mavswarm.scenario import MAX_SCENARIO_BYTES

    path = tmp_path / "huge.json"
    with path.open("wb") as fh:  # a sparse file: no 8 MB written to disk
        fh.truncate(MAX_SCENARIO_BYTES + 1)
    with pytest.raises(InputError) as info:
        load_scenario(path)
    assert info.value.problem.startswith("file too large (8.0 MiB)")


def test_the_largest_supported_scenario_loads() -> None:
    from mavswarm.scenario import MAX_OBSTACLES, MAX_POIS

    doc = base()
    doc["area"] = {"min": [0, 0], "max": [1000, 1000]}
    doc["obstacles"] = [
        {
            "type": "box",
            "min": [10 * (i % 100) + 1, 10 * (i // 100) + 1],
            "max": [10 * (i % 100) + 2, 10 * (i // 100) + 2],
        }
        for i in range(MAX_OBSTACLES)
    ]
    doc["pois"] = [{"position": [10 * (i % 100) + 5, 10 * (i // 100) + 5]} for i in range(MAX_POIS)]
    s = parse_scenario(doc)
    assert (len(s.pois), len(s.obstacles)) == (MAX_POIS, MAX_OBSTACLES)
    doc["pois"][-1]["position"] = [991.5, 991.5]  # inside the last box
    with pytest.raises(InputError) as info:
        parse_scenario(doc)
    assert info.value.field == f"pois[{MAX_POIS - 1}].position"
    assert info.value.problem.endswith(f"lies inside obstacles[{MAX_OBSTACLES - 1}]")


def test_fault_list_parses_and_round_trips(tmp_path: Path) -> None:
    doc = base()
    doc["faults"] = [
        {"t_s": 20, "vehicle": 2, "fault": "gps_off"},
        {"t_s": 40, "vehicle": 1, "fault": "link_loss", "duration_s": 10},
    ]
    s = parse_scenario(doc)
    assert [(f.t_s, f.vehicle, f.fault, f.duration_s) for f in s.faults] == [
        (20.0, 2, "gps_off", None),
        (40.0, 1, "link_loss", 10.0),
    ]
    save_scenario(s, tmp_path / "f.json")
    assert load_scenario(tmp_path / "f.json").faults == s.faults
    assert parse_scenario(base()).faults == ()
    assert "faults" not in parse_scenario(base()).to_dict()  # files without faults unchanged
