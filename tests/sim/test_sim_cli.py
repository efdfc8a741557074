"""The ``python -m sim`` command line: endpoints printed, clean exit on SIGTERM and at
``--duration`` with the log written, scenario errors named."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sim.log import read_log
from tests.sim.sim_helpers import free_udp_ports

ROOT = Path(__file__).resolve().parents[2]


def sim_cmd(*args: str) -> list[str]:
    gcs, api = free_udp_ports(2)
    return [
        sys.executable,
        "-m",
        "sim",
        "--local-port-base",
        "0",
        "--gcs-port",
        str(gcs),
        "--api-port-base",
        str(api),
        *args,
    ]


def test_duration_run_prints_endpoints_summary_and_writes_the_log(tmp_path: Path) -> None:
    log = tmp_path / "run.npz"
    out = subprocess.run(
        sim_cmd(
            "--scenario",
            str(ROOT / "missions" / "sim-mixed-3d.json"),
            "--speedup",
            "max",
            "--duration",
            "2",
            "--log",
            str(log),
            "--gps-noise-m",
            "1.0",
            "--seed",
            "3",
        ),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("mavswarm-sim: 3 vehicle(s), speedup max")
    assert sum("system " in line and "udp 127.0.0.1:" in line for line in lines) == 3
    assert "1 (ardupilot)" in out.stdout
    assert "2 (px4)" in out.stdout
    summary = json.loads(lines[-1].split("summary: ", 1)[1])
    assert summary["vehicles"] == 3
    assert summary["sim_time_s"] == 2.0
    assert summary["collisions"] == 0
    assert summary["poi_total"] == 6
    assert summary["tx_datagrams"] > 0  # counted until the end, not lost at close
    data = read_log(log)
    assert data.truth_ned_m.shape == (20, 3, 3)
    assert data.autopilot == ("ardupilot", "px4", "px4")
    noise = np.linalg.norm(data.reported_ned_m - data.truth_ned_m, axis=2)
    assert 0.1 < float(noise.mean()) < 5.0  # GPS error applied to the reported positions


def test_sigterm_exits_cleanly_and_writes_the_log(tmp_path: Path) -> None:
    log = tmp_path / "run.npz"
    proc = subprocess.Popen(
        sim_cmd("--vehicles", "2", "--speedup", "5", "--log", str(log)),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert first.startswith("mavswarm-sim: 2 vehicle(s)")
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        rest, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "summary" in rest
    assert read_log(log).t_s[-1] > 1.0


def test_bad_scenario_names_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(
        '{"dims": 2, "area": {"min": [0, 0], "max": [10, 10]}, "pois": [],'
        ' "vehicles": [{"spawn": [20, 0]}]}'
    )
    out = subprocess.run(
        sim_cmd("--scenario", str(bad), "--duration", "1"),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 2
    assert "vehicles[0].spawn" in out.stderr
    assert "outside the area" in out.stderr


def test_make_swarm_options() -> None:
    from sim.cli import build_parser, make_swarm

    args = build_parser().parse_args(
        [
            "--scenario",
            str(ROOT / "missions" / "sim-mixed-3d.json"),
            "--vehicles",
            "2",
            "--autopilot",
            "px4",
            "--param",
            "MPC_XY_VEL_MAX=7",
            "--home",
            "40.0,-74.0,10",
        ]
    )
    sw = make_swarm(args)
    assert [v.p.name for v in sw.vehicles] == ["px4", "px4"]
    assert [v.system_id for v in sw.vehicles] == [1, 2]
    assert sw.limits.speed_xy_m_s == pytest.approx([7.0, 7.0])
    assert (sw.geo.lat0_deg, sw.geo.lon0_deg, sw.geo.alt0_m) == (40.0, -74.0, 10.0)
    assert sw.cfg.baro.sigma_m == 0.0  # an exact barometer unless asked
    args = build_parser().parse_args(["--vehicles", "2", "--baro-noise-m", "0.3"])
    assert make_swarm(args).cfg.baro.sigma_m == 0.3
    for bad in ("nan", "-1", "inf"):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["--baro-noise-m", bad])
        with pytest.raises(SystemExit):
            build_parser().parse_args(["--gps-noise-m", bad])
    args = build_parser().parse_args(["--vehicles", "4", "--first-sysid", "11"])
    sw = make_swarm(args)
    assert [v.system_id for v in sw.vehicles] == [11, 12, 13, 14]
    assert all(v.p.name == "ardupilot" for v in sw.vehicles)


async def test_api_ports_that_would_collide_are_left_out() -> None:
    from sim.server import PortConfig, SimServer
    from sim.swarm import Swarm, SwarmConfig, specs_for

    base = free_udp_ports(1)[0]
    if base + 60 > 65535:
        base = 20000
    sw = Swarm(SwarmConfig(vehicles=specs_for(12)))
    server = SimServer(sw, PortConfig(local_base=0, api_base=base, gcs_port=base + 10))
    await server.start()
    try:
        dests = [ep.peers for ep in server.sockets]
        assert dests[0] == [("127.0.0.1", base), ("127.0.0.1", base + 10)]
        assert dests[10] == [("127.0.0.1", base + 10)]  # 11th vehicle: API port = GCS port
        assert dests[11] == [("127.0.0.1", base + 11), ("127.0.0.1", base + 10)]
        assert len(server.warnings) == 1
        assert "[11]" in server.warnings[0]
    finally:
        server.close()
