"""While a server runs, the objects that existed at its start are frozen out of the garbage
collector's generations; when the last running server stops they are collectable again."""

from __future__ import annotations

import asyncio
import gc
import math

from sim.server import PortConfig, SimServer
from sim.swarm import Swarm, SwarmConfig, specs_for


def test_run_freezes_the_collector_and_unfreezes_after() -> None:
    async def scenario() -> tuple[int, int, int]:
        servers = [
            SimServer(
                Swarm(SwarmConfig(vehicles=specs_for(2), speedup=math.inf)),
                PortConfig(local_base=0, api_base=None, gcs_port=None),
            )
            for _ in range(2)
        ]
        for s in servers:
            await s.start()
        long = asyncio.ensure_future(servers[1].run(2.0))
        await asyncio.sleep(0)  # the long run has started
        frozen = gc.get_freeze_count()
        await servers[0].run(0.05)  # a second server starts and stops meanwhile
        still = gc.get_freeze_count()
        assert not long.done()
        await long
        for s in servers:
            s.close()
        return frozen, still, gc.get_freeze_count()

    gc.unfreeze()
    frozen, still, after = asyncio.run(scenario())
    assert frozen > 1000  # the swarms, their vehicles and nodes
    assert still > 1000  # still frozen (a few frozen objects were freed meanwhile)
    assert after == 0
