"""The onboard loop against the SITL stub (a separate process) over loopback UDP."""

from __future__ import annotations

from pathlib import Path

from mavswarm.onboard.bus import LocalHub
from mavswarm.onboard.fly import fly_swarm
from mavswarm.onboard.loop import LoopEvent, LoopState
from mavswarm.scenario import load_scenario
from tests.mavswarm.onboard.stub_process import small_world, stub_process


async def test_two_drones_both_autopilots_map_every_poi_local_bus(tmp_path: Path) -> None:
    events: list[LoopEvent] = []
    with stub_process(
        tmp_path, small_world(("ardupilot", "px4")), speedup=2.5, gps_noise_m=1.0
    ) as stub:
        s = load_scenario(stub.scenario_path)
        rep = await fly_swarm(
            s,
            [stub.gcs_url],
            policy="local-search",
            hub=LocalHub(),
            on_event=events.append,
            timeout_s=100,
        )
        log = stub.stop()
    text = "\n".join(f"{e.sysid} {e.t_s:.1f} {e.kind} {e.text}" for e in events)
    assert rep.ok, text + "\n" + str(rep.errors) + stub.output[-2000:]
    assert rep.pois_mapped == rep.pois_total == 4
    assert {r.state for r in rep.results} == {LoopState.DONE}
    assert log.summary["collisions"] == 0, [e for e in log.events if e["kind"] == "collision"]
    assert all(r.setpoints_sent > 0 for r in rep.results)
