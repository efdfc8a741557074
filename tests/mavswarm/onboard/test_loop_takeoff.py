"""The early take-over against the SITL stub: the loop, not the autopilot, flies the climb
(ArduCopter: its GUIDED take-off is handed over as it leaves the ground; PX4: it lifts off in
OFFBOARD), so the safety filter acts from low in the climb."""

from __future__ import annotations

import asyncio
import contextlib
import time
from pathlib import Path

import numpy as np
import pytest

from mavswarm.mavlink.client import connect
from mavswarm.onboard import planner as pl
from mavswarm.onboard.bus import LocalHub, open_bus
from mavswarm.onboard.demo import StubLog
from mavswarm.onboard.fly import mission_for, upload_with_retries
from mavswarm.onboard.loop import LocalFrame, LoopConfig, LoopState, VehicleLoop
from mavswarm.scenario import load_scenario
from tests.mavswarm.onboard.stub_process import small_world, stub_process

CRUISE_M = 8.0  # small_world's cruise altitude


async def test_the_loop_takes_over_low_and_climbs_both_autopilots(tmp_path: Path) -> None:
    doc = small_world(("ardupilot", "px4"))
    with stub_process(tmp_path, doc, speedup=2.0, gps_noise_m=1.5) as stub:
        s = load_scenario(stub.scenario_path)
        hub = LocalHub()
        cfg = LoopConfig(takeover_early=True)
        world = pl.PlannerWorld.from_scenario(s, cfg.planner)
        async with connect(stub.gcs_url) as conn:
            handles = sorted(await conn.wait_vehicles(2, timeout_s=10), key=lambda h: h.sysid)
            for k, h in enumerate(handles):
                await upload_with_retries(h, mission_for(s, [2 * k, 2 * k + 1], h.autopilot))
            async with contextlib.AsyncExitStack() as stack:
                loops = []
                for h in handles:
                    bus = await stack.enter_async_context(
                        open_bus("local", swarm="t", sysid=h.sysid, hub=hub)
                    )
                    loops.append(
                        VehicleLoop(h, bus, cfg=cfg, world=world, frame=LocalFrame(s.home))
                    )
                tasks = [asyncio.create_task(lp.run()) for lp in loops]
                try:
                    end = time.monotonic() + 40.0
                    # under control, and climbed by the loop to near the cruise altitude
                    while not all(
                        lp.result.track_est_ned_m
                        and -lp.result.track_est_ned_m[-1][2] > CRUISE_M - 2.0
                        for lp in loops
                    ):
                        if time.monotonic() > end or any(t.done() for t in tasks):
                            pytest.fail(f"no climb under the loop: {[lp.result for lp in loops]}")
                        await asyncio.sleep(0.1)
                    for lp in loops:
                        assert lp.state in (LoopState.FLYING, LoopState.RETURNING), lp.result
                    # what the vehicles do once the loops stop (PX4's offboard-loss failsafe
                    # lands it while the stub shuts down) is not this test's subject
                    t_cut = max(lp.result.track_t_s[-1] for lp in loops)
                finally:
                    for t in tasks:
                        t.cancel()
                    for t in tasks:
                        with contextlib.suppress(asyncio.CancelledError):
                            await t
        log = stub.stop()
    assert isinstance(log, StubLog)
    for lp in loops:
        col = int(np.nonzero(log.system_id == lp.sysid)[0][0])
        # the true altitude when the loop took control: low in the climb, not at cruise
        k = int(np.searchsorted(log.t_s, lp.result.t_control_s))
        alt = -float(log.truth_ned_m[k, col, 2])
        assert alt < CRUISE_M / 2, (lp.sysid, alt)
        mine = [e for e in log.events if e["system_id"] == lp.sysid and e["t_s"] <= t_cut]
        modes = [e["value"] for e in mine if e["kind"] == "mode"]
        texts = [e["value"] for e in mine if e["kind"] == "text"]
        assert "GUIDED" in modes or "OFFBOARD" in modes, modes  # the window saw the take-over
        assert "AUTO.TAKEOFF" not in modes, modes  # PX4 lifted off in OFFBOARD
        assert not any("disarm" in t.lower() for t in texts), texts
