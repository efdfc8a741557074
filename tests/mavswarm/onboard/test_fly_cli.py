"""``mavswarm fly`` refuses bad input before touching a vehicle, naming what is wrong."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mavswarm.onboard.fly import fly_main
from tests.mavswarm.onboard.stub_process import small_world


def _scenario(tmp_path: Path) -> str:
    path = tmp_path / "s.json"
    path.write_text(json.dumps(small_world(("ardupilot", "px4"))))
    return str(path)


def test_unknown_vehicle_is_an_input_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _scenario(tmp_path)
    assert fly_main([path, "--connect", "udpin:127.0.0.1:9", "--vehicle", "99"]) == 2
    err = capsys.readouterr().err
    assert "s.json" in err
    assert "vehicles" in err
    assert "99" in err


def test_bad_bus_url_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        fly_main([_scenario(tmp_path), "--connect", "udpin:127.0.0.1:9", "--bus", "amqp://x"]) == 2
    )
    assert "--bus" in capsys.readouterr().err


def test_bad_scenario_names_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"dims": 2}')
    assert fly_main([str(bad), "--connect", "udpin:127.0.0.1:9"]) == 2
    assert "bad.json" in capsys.readouterr().err
