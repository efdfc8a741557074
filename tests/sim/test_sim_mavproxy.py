"""MAVProxy, headless and time-bounded, loads a waypoint file into the stub (checked on the
stub side)."""

from __future__ import annotations

import asyncio
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.sim.sim_helpers import running_sim, wait_until

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")

WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.000000\t1
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t6.000000\t1
2\t0\t3\t16\t1.5\t0\t0\t0\t47.3978320\t8.5457270\t6.000000\t1
3\t0\t3\t178\t0\t4\t-1\t0\t0\t0\t0.000000\t1
4\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0.000000\t1
"""


@pytest.mark.timeout(60)
async def test_mavproxy_wp_load(tmp_path: Path) -> None:
    wpl = tmp_path / "mission.txt"
    wpl.write_text(WPL)
    async with running_sim(1, "ardupilot", speedup=5.0) as sim:
        cmd = [
            sys.executable,
            MAVPROXY,
            f"--master=udpout:127.0.0.1:{sim.local_port(1)}",
            "--daemon",
            "--non-interactive",
            "--default-modules=wp",
            f"--state-basedir={tmp_path}",
            f"--logfile={tmp_path / 'mav.tlog'}",
            f"--cmd=set target_system 1; set target_component 1; wp load {wpl}",
        ]
        proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        node = sim.swarm.nodes[0]
        try:
            await wait_until(lambda: len(node.mission.items()) == 5, 30, "MAVProxy's upload")
        finally:
            proc.terminate()
            try:
                out = await asyncio.to_thread(proc.communicate, None, 10)
            except subprocess.TimeoutExpired:
                proc.kill()
                out = proc.communicate()
        text = out[0].decode(errors="replace")
        assert "ACCEPTED" in text, text
        items = node.mission.items()
        assert [it.command for it in items] == [16, 22, 16, 178, 20]
        assert items[2].x == 473978320
        assert items[2].y == 85457270
        assert items[2].param1 == pytest.approx(1.5)
        assert items[3].param2 == pytest.approx(4.0)
        assert items[1].z == pytest.approx(6.0)
