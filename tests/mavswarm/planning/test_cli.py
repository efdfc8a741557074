"""``mavswarm plan``."""

from pathlib import Path

import pytest

from mavswarm.planning.cli import PLANNERS, plan_main, planner_spec

MISSIONS = Path(__file__).resolve().parents[3] / "missions"


def test_plan_runs_and_plots(tmp_path, capsys):
    png = tmp_path / "t.png"
    rc = plan_main([str(MISSIONS / "paper-2d.json"), "--planner", "improved", "--plot",
                    str(png)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "complete: True" in out
    assert "obstacle 0, drone-drone 0" in out
    assert png.stat().st_size > 1000


def test_plan_reports_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"dims": 2, "area": {"min": [0, 0], "max": [5]}, "vehicles": [], '
                   '"pois": []}')
    assert plan_main([str(bad)]) == 2
    assert "area.max" in capsys.readouterr().err


@pytest.mark.parametrize("name", PLANNERS)
def test_every_planner_name_builds(name):
    assert planner_spec(name, 3).dims == 3
