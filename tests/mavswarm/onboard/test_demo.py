"""``mavswarm demo`` itself, as the README runs it (the stub as its own process, the onboard
loops of four drones, ArduCopter and PX4, over the local bus), on the demo scenario's first six
PoI: every PoI mapped, zero collisions in the stub's log, the summary JSON and the plot.

This is also the suite's 4-drone flight (both personalities): one flight checks both, to keep
the suite's time down."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def test_demo_flies_four_drones_maps_every_poi_without_collision(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mavswarm",
            "demo",
            "--pois",
            "6",
            "--speedup",
            "2.5",
            "--out",
            str(out),
            "--timeout-s",
            "120",
        ],
        cwd=ROOT,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        capture_output=True,
        text=True,
        timeout=240,
    )
    text = proc.stdout[-4000:] + proc.stderr[-2000:]
    assert proc.returncode == 0, text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"], text
    assert summary["pois_total"] == summary["pois_mapped"] == 6
    vehicles = summary["vehicles"]
    assert {v["autopilot"] for v in vehicles} == {"ardupilot", "px4"}
    assert all(v["state"] == "done" for v in vehicles), text
    assert sum(v["mapped"] for v in vehicles) >= 6
    stub = summary["stub"]
    assert stub["collisions"] == 0, stub["collision_events"]
    assert stub["collision_events"] == []
    # every loop flew on the barometer's height (the stub's GPS altitude is off by 2.25 m
    # sigma, its barometer drifts by 0.3 m): the vertical error is the barometer's
    assert all(v["baro_fused"] > 100 for v in vehicles), [v["baro_fused"] for v in vehicles]
    assert "filt %   baro   ekf" in proc.stdout  # where heights came from, the EKF check
    rows = [
        ln.split() for ln in proc.stdout.splitlines() if ln.split()[1:2] in (["ardupilot"], ["px4"])
    ]
    assert rows, proc.stdout
    assert all(row[-1] == "ok" for row in rows), proc.stdout  # every EKF checked, none warned
    assert all(v["ekf_checked"] and v["ekf_warnings"] == 0 for v in vehicles), vehicles
    err = summary["pose_error"]
    assert err["filtered_down_rms_m"] < 0.4 * err["raw_down_rms_m"], err
    # (a flight this short is mostly the filter's first seconds: no horizontal ratio is asserted;
    # test_estimator.py and the full demo measure it)
    assert summary["pose_error"]["filtered_rms_m"] > 0
    png = out / "flight.png"
    assert png.is_file()
    assert png.stat().st_size > 10_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "flight.npz").is_file()
    # the reduced scenario the stub flew is kept beside the results
    assert len(json.loads((out / "scenario.json").read_text())["pois"]) == 6


def test_demo_refuses_a_pois_count_out_of_range(tmp_path: Path) -> None:
    from mavswarm.onboard.demo import demo_main

    assert demo_main(["--pois", "0", "--out", str(tmp_path)]) == 2
    assert demo_main(["--pois", "26", "--out", str(tmp_path)]) == 2
