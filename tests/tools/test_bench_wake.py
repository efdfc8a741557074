"""tools/bench_wake.py: the planner ticks it replays are the recorded drone's, and its timings
and fit come out of a short run."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def test_collected_ticks_replay_to_the_same_commands(
    load_tool: Callable[[str], ModuleType],
) -> None:
    """Each collected tick holds the state and generator before it: replaying copies gives
    the command the sequential replay gave, so the timed calls do the work a loop does."""
    import copy

    from mavswarm.onboard import planner as pl

    bw = load_tool("bench_wake")
    world, cfg, ticks = bw.collect(2, 6)
    assert len(ticks) == 6
    for st, inp, rng, v in ticks:
        again = pl.plan_step(copy.deepcopy(st), inp, world, cfg, copy.deepcopy(rng))[1]
        np.testing.assert_array_equal(again, v)
    assert any(np.abs(v).max() > 0.1 for *_, v in ticks)  # it flies
    assert all(t > 0.0 for t in bw.timed(world, cfg, ticks, 2, 0.0))


def test_a_short_run_writes_the_table_and_the_fit(tmp_path: Path) -> None:
    out = tmp_path / "wake.json"
    res = subprocess.run(
        [
            sys.executable,
            str(ROOT / "tools" / "bench_wake.py"),
            "--drones",
            "2",
            "--ticks",
            "4",
            "--idle-ms",
            "5",
            "--repeats",
            "1",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    assert "fixed cost of a wake-up" in res.stdout
    doc = json.loads(out.read_text())
    assert set(doc["median_ms"]) == {"warm", "idle"}
    assert set(doc["median_ms"]["warm"]) == {"1", "2", "4"}
    # four plans cost more than one, in either condition
    for label in ("warm", "idle"):
        assert doc["median_ms"][label]["4"] > doc["median_ms"][label]["1"] > 0.0
    assert np.isfinite(doc["wake_penalty_ms"])
