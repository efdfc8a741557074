"""tools/bench_sim.py: how N vehicles are split into swarms (MAVLink system ids are 8 bit)
and the side-by-side table of a baseline and the current code."""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType
from typing import Any


def _row(code: str, rtf: float) -> dict[str, Any]:
    return {
        "code": code,
        "vehicles": 500,
        "mode": "paced 1x",
        "real_time_factor": rtf,
        "cpu_fraction": 0.5,
        "sim_s_per_cpu_s": 2.0,
        "vehicle_steps_per_s": 50000,
        "messages_per_sim_s": 25800,
    }


def test_swarms_hold_at_most_250_vehicles_each(load_tool: Callable[[str], ModuleType]) -> None:
    split = load_tool("bench_sim").split
    assert split(1) == [1]
    assert split(250) == [250]
    assert split(251) == [126, 125]
    assert split(500) == [250, 250]
    assert sum(split(777)) == 777
    assert max(split(777)) <= 250


def test_table_puts_baseline_and_current_side_by_side(
    load_tool: Callable[[str], ModuleType],
) -> None:
    bench = load_tool("bench_sim")
    text = bench.table([_row("baseline", 0.89), _row("current", 1.0)])
    lines = text.splitlines()
    assert "before / after" in lines[0]
    assert lines[2].startswith("| 500 | paced 1x | 0.89 / 1.00 | 0.50 / 0.50 |")
    alone = bench.table([{k: v for k, v in _row("current", 1.0).items() if k != "code"}])
    assert "before" not in alone
    assert "| 500 | paced 1x | 1.00 |" in alone


def test_camera_option_gives_every_vehicle_its_camera(
    load_tool: Callable[[str], ModuleType],
) -> None:
    bench = load_tool("bench_sim")
    assert bench.camera_kw(True) == {"camera": True}
    assert bench.camera_kw(False) == {}
    sw = bench.make_swarm(2, 1000.0, camera=True)
    assert len(sw.cameras) == 2
    assert not bench.make_swarm(1, 1000.0).cameras
