"""Telemetry iterators end with LinkLost when the vehicle's HEARTBEAT stops, and a new
iteration after the vehicle is back yields again: against a fake vehicle over UDP that is
stopped and restarted, and against the stub whose server is stopped."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Any

import pytest

from mavswarm.mavlink.client import ConnectionConfig, connect
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import LinkLost
from tests.sim.sim_helpers import running_sim

from .test_client import FAST, TinyVehicle, _port

ARDU = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
HANG_GUARD_S = 20.0  # only against a hang; the loss itself is declared after lost_after_s


async def _drain(it: AsyncIterator[Any], per_item_s: float = HANG_GUARD_S) -> None:
    """Consume ``it`` until it raises (each item within ``per_item_s``)."""
    while True:
        await asyncio.wait_for(anext(it), per_item_s)


async def test_positions_end_with_link_lost_and_resume_after_the_vehicle_returns() -> None:
    async with connect("udpin:127.0.0.1:0", config=FAST) as conn:
        port = _port(conn)
        v = await TinyVehicle(4, ARDU).start(port)
        (h,) = await conn.wait_vehicles(1, timeout_s=5)
        positions = h.positions()
        first = await asyncio.wait_for(anext(positions), HANG_GUARD_S)
        assert first.sysid == 4
        other = conn.messages("GLOBAL_POSITION_INT")  # no sysid: never ends on a loss
        await asyncio.wait_for(anext(other), HANG_GUARD_S)
        await v.stop()
        t0 = asyncio.get_running_loop().time()
        with pytest.raises(LinkLost) as lost:
            await _drain(positions)
        assert lost.value.system_id == 4
        assert lost.value.silence_s >= FAST.lost_after_s
        assert lost.value.last_heard_s is not None
        assert lost.value.last_heard_s <= t0
        with pytest.raises(StopAsyncIteration):  # the iteration is over
            await anext(positions)
        # a new iteration while the vehicle is still lost ends at once
        with pytest.raises(LinkLost):
            await asyncio.wait_for(anext(h.telemetry("GLOBAL_POSITION_INT")), 1.0)
        # the vehicle comes back (a new process, same system id): iterate again
        v2 = await TinyVehicle(4, ARDU).start(port)
        try:
            await h.wait_alive(timeout_s=HANG_GUARD_S)
            again = await asyncio.wait_for(anext(h.positions()), HANG_GUARD_S)
            assert again.sysid == 4
            # the iterator of every system went on through the loss
            assert (await asyncio.wait_for(anext(other), HANG_GUARD_S)).get_srcSystem() == 4
        finally:
            await v2.stop()


async def test_a_lost_vehicle_does_not_end_other_vehicles_iterations() -> None:
    async with connect("udpin:127.0.0.1:0", config=FAST) as conn:
        port = _port(conn)
        a, b = await TinyVehicle(1, ARDU).start(port), await TinyVehicle(2, ARDU).start(port)
        try:
            ha, hb = await conn.wait_vehicles(2, timeout_s=5)
            pa, pb = ha.positions(), hb.positions(raise_on_loss=True)
            quiet = ha.positions(raise_on_loss=False)
            await asyncio.wait_for(anext(pa), HANG_GUARD_S)
            await asyncio.wait_for(anext(quiet), HANG_GUARD_S)
            await a.stop()
            with pytest.raises(LinkLost):
                await _drain(pa)
            got = await asyncio.wait_for(anext(pb), HANG_GUARD_S)  # vehicle 2 still flies
            assert got.sysid == 2
            with pytest.raises(TimeoutError):  # opted out: waits instead of ending
                await _drain(quiet, 0.3)
        finally:
            await b.stop()


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
async def test_positions_end_when_the_stub_stops(autopilot: str) -> None:
    cfg = ConnectionConfig(lost_after_s=1.0)
    sim_cm = running_sim(1, autopilot, speedup=1.0)
    sim = await sim_cm.__aenter__()
    stopped = False
    try:
        async with connect(f"udpout:127.0.0.1:{sim.local_port(1)}", config=cfg) as conn:
            (h,) = await conn.wait_vehicles(1, timeout_s=10.0)
            positions = h.positions()
            await asyncio.wait_for(anext(positions), HANG_GUARD_S)
            await sim_cm.__aexit__(None, None, None)
            stopped = True
            with pytest.raises(LinkLost) as lost:
                await _drain(positions)
            assert lost.value.system_id == 1
    finally:
        if not stopped:
            await sim_cm.__aexit__(None, None, None)
