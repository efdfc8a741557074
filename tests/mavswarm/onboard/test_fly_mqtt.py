"""``mavswarm fly --vehicle`` as one process per vehicle over MQTT (a real Mosquitto on a free
port), against the SITL stub: a loop killed mid-flight is noticed by its last will and the
survivor maps its PoI."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import sys
from pathlib import Path

from mavswarm.mavlink.client import connect
from mavswarm.onboard.fly import assign_orders, mission_for, upload_with_retries
from mavswarm.scenario import load_scenario
from tests.mavswarm.onboard.mqtt_broker import Broker, mqtt_broker  # noqa: F401 (fixture)
from tests.mavswarm.onboard.stub_process import small_world, stub_process

ROOT = Path(__file__).resolve().parents[3]


async def _fly_process(
    scenario: Path, url: str, sysid: int, bus: str, out: Path
) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "mavswarm",
        "fly",
        str(scenario),
        "--connect",
        url,
        "--vehicle",
        str(sysid),
        "--bus",
        bus,
        "--swarm",
        "mqtt-test",
        "--json",
        str(out),
        "--timeout-s",
        "110",
        "--settle-s",
        "60",
        cwd=ROOT,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT,
    )


async def test_killed_loop_process_its_poi_are_mapped_by_the_survivor_over_mqtt(
    tmp_path: Path,
    mqtt_broker: Broker,  # noqa: F811
) -> None:
    with stub_process(
        tmp_path, small_world(("ardupilot", "px4")), speedup=2.0, gps_noise_m=1.0, api=True
    ) as stub:
        s = load_scenario(stub.scenario_path)
        # the ground side plans and uploads; the loops read their task from the vehicles
        async with connect(stub.gcs_url) as gcs:
            hs = {h.sysid: h for h in await gcs.wait_vehicles(2, timeout_s=10)}
            for v, order in zip(s.vehicles, assign_orders(s, "local-search"), strict=True):
                await upload_with_retries(
                    hs[v.system_id], mission_for(s, order, hs[v.system_id].autopilot)
                )
        outs = [tmp_path / f"v{i}.json" for i in (1, 2)]
        victim = await _fly_process(
            stub.scenario_path, stub.api_url(0), 1, mqtt_broker.url, outs[0]
        )
        survivor = await _fly_process(
            stub.scenario_path, stub.api_url(1), 2, mqtt_broker.url, outs[1]
        )
        victim_out: list[str] = []
        assert victim.stdout is not None
        # kill vehicle 1's loop (SIGKILL: no goodbye, the broker sends its will) once it flies
        while True:
            line = (await asyncio.wait_for(victim.stdout.readline(), 90)).decode()
            assert line, "victim ended early:\n" + "".join(victim_out)
            victim_out.append(line)
            if "mapped:" in line:
                break
        victim.send_signal(signal.SIGKILL)
        await victim.wait()
        assert survivor.stdout is not None
        text = (await asyncio.wait_for(survivor.stdout.read(), 150)).decode()
        rc = await survivor.wait()
        log = stub.stop()
    # kept beside the stub's log for a post-mortem of a failed run
    (tmp_path / "victim.txt").write_text("".join(victim_out))
    (tmp_path / "survivor.txt").write_text(text)
    assert rc == 0, text[-3000:]
    assert "took over" in text or "dropped out" in text, text[-3000:]
    summary = json.loads(outs[1].read_text())
    assert summary["pois_mapped"] == summary["pois_total"] == 4
    (v2,) = summary["vehicles"]
    assert v2["pois_taken_over"] >= 1
    assert log.summary["collisions"] == 0, [e for e in log.events if e["kind"] == "collision"]
