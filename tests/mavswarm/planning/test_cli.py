"""``mavswarm plan``: runs, and refuses bad or oversized input at once with one clear line."""

import json
from pathlib import Path

import pytest

from mavswarm.planning.cli import PLANNERS, plan_main, planner_spec

MISSIONS = Path(__file__).resolve().parents[3] / "missions"


def test_plan_runs_and_plots(tmp_path, capsys):
    png = tmp_path / "t.png"
    rc = plan_main([str(MISSIONS / "paper-2d.json"), "--planner", "improved", "--plot", str(png)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "complete: True" in out
    assert "obstacle 0, drone-drone 0" in out
    assert png.stat().st_size > 1000


def test_plan_reports_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"dims": 2, "area": {"min": [0, 0], "max": [5]}, "vehicles": [], "pois": []}')
    assert plan_main([str(bad)]) == 2
    assert "area.max" in capsys.readouterr().err


@pytest.mark.parametrize("name", PLANNERS)
def test_every_planner_name_builds(name):
    assert planner_spec(name, 3).dims == 3


def _scenario(tmp_path: Path, **changes: object) -> Path:
    doc = json.loads((MISSIONS / "sim-two-drones.json").read_text())
    doc.update(changes)
    path = tmp_path / "s.json"
    path.write_text(json.dumps(doc))
    return path


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert plan_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "Traceback" not in err
    return err


def test_no_pois_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _scenario(tmp_path, pois=[])
    assert _refused([str(path)], capsys) == (
        f"mavswarm plan: {path}: pois: mavswarm plan needs at least one PoI"
    )


def test_huge_area_is_refused_with_the_resolution_it_needs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _scenario(tmp_path, area={"min": [0, 0], "max": [10000, 10000]}, obstacles=[])
    err = _refused([str(path)], capsys)
    assert "area: the area (10000 x 10000 m) is 100,000,000 cells" in err
    assert "needs a lattice of 20 m per cell" in err


def test_too_many_cells_times_pois(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pois = [{"position": [1 + i % 400, 1 + i // 400]} for i in range(150)]
    path = _scenario(tmp_path, area={"min": [0, 0], "max": [450, 450]}, obstacles=[], pois=pois)
    err = _refused([str(path)], capsys)
    assert "pois: 150 PoI on 202,500 cells" in err


def test_poi_in_a_blocked_cell(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # on the face of the box [10, 14]^2: a valid scenario, but its lattice cell is blocked
    path = _scenario(tmp_path, pois=[{"position": [10.0, 12.0]}])
    err = _refused([str(path)], capsys)
    assert "pois[0].position: [10.0, 12.0] lies in a 1 m planning cell blocked" in err


def test_walled_in_poi(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    walls = [
        {"type": "box", "min": [20, 20], "max": [30, 21]},
        {"type": "box", "min": [20, 29], "max": [30, 30]},
        {"type": "box", "min": [20, 21], "max": [21, 29]},
        {"type": "box", "min": [29, 21], "max": [30, 29]},
    ]
    path = _scenario(tmp_path, obstacles=walls, pois=[{"position": [25.5, 25.5]}])
    err = _refused([str(path), "--drones", "1"], capsys)
    assert err.endswith(
        "pois[0].position: cannot be reached from vehicles[0].spawn: the obstacles wall it in"
    )


@pytest.mark.parametrize("where", ["missing/t.png", "."])
def test_plot_destination_is_checked_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str
) -> None:
    target = tmp_path / where
    err = _refused([str(MISSIONS / "paper-2d.json"), "--plot", str(target)], capsys)
    assert "--plot:" in err
    assert ("does not exist" in err) if where != "." else ("is a directory" in err)


def test_drones_zero_and_ticks_are_bounded(capsys: pytest.CaptureFixture[str]) -> None:
    assert "paper-2d.json: --drones: expected 1..2 (the scenario's vehicles), got 0" in _refused(
        [str(MISSIONS / "paper-2d.json"), "--drones", "0"], capsys
    )
    with pytest.raises(SystemExit):
        plan_main([str(MISSIONS / "paper-2d.json"), "--max-ticks", str(10**9)])
    with pytest.raises(SystemExit):
        plan_main([str(MISSIONS / "paper-2d.json"), "--seed", "-1"])
    assert "--seed must be >= 0, got -1" in capsys.readouterr().err
