"""End to end: the README's demo assigns, plans and flies the paper's 2D world on the stub."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_demo_flies_every_poi_without_collision(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "tools" / "demo.py"),
            "--speedup",
            "10",  # 20 gave 2 contacts once in CI (start offsets grow with the speed-up)
            "--out",
            str(tmp_path),
            "--timeout-s",
            "90",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=150,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["plan"]["complete"]
    assert summary["plan"]["obstacle_collisions"] == 0
    flight = summary["flight"]
    assert flight["landed"]
    stub = flight["stub_summary"]
    assert stub["collisions"] == 0
    assert stub["poi_reached"] == stub["poi_total"] == 25
    for name in ("plan.png", "flight.png", "vehicle1.waypoints", "vehicle2.waypoints"):
        assert (tmp_path / name).stat().st_size > 0
