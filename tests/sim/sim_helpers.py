"""Helpers for the SITL stub tests: free loopback ports (:mod:`mavswarm.ports`, re-exported)
and an in-process running stub."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any

import pytest

from mavswarm.ports import free_port_block, free_udp_ports
from mavswarm.scenario import Scenario
from sim.server import PortConfig, SimServer
from sim.swarm import Swarm, SwarmConfig, specs_for


@dataclass
class RunningSim:
    swarm: Swarm
    server: SimServer
    gcs_port: int
    api_base: int | None
    task: asyncio.Task[None]

    def vehicle(self, system_id: int) -> Any:
        i = self.swarm.index_of(system_id)
        assert i is not None
        return self.swarm.vehicles[i]

    def local_port(self, system_id: int) -> int:
        for ep in self.server.sockets:
            if any(self.swarm.vehicles[i].system_id == system_id for i in ep.indices):
                assert ep.local is not None
                return ep.local[1]
        raise KeyError(system_id)


@contextlib.asynccontextmanager
async def running_sim(
    n: int = 1,
    autopilot: str = "ardupilot",
    speedup: float = 5.0,
    *,
    shared: bool = False,
    api: bool = False,
    scenario: Scenario | None = None,
    cfg: SwarmConfig | None = None,
    port_options: dict[str, Any] | None = None,
    **kw: Any,
) -> AsyncIterator[RunningSim]:
    """A stub running on the current loop; vehicles send to a free GCS port (and API ports);
    ``port_options`` go to :class:`PortConfig` (``max_peers``, ``peer_timeout_s``)."""
    ports = free_udp_ports(2 + n)
    gcs = ports[0]
    if cfg is None:
        cfg = SwarmConfig(vehicles=specs_for(n, autopilot), speedup=speedup, **kw)
    swarm = Swarm(cfg, scenario)
    opts = port_options or {}
    pc = PortConfig(
        local_base=0,
        api_base=ports[2] if api else None,
        gcs_port=gcs,
        shared_port=ports[1] if shared else None,
        **opts,
    )
    if api:
        # api_base + i must be free for every i: take a fresh contiguous block
        pc = PortConfig(
            local_base=0,
            api_base=contiguous_udp_block(n),
            gcs_port=gcs,
            shared_port=ports[1] if shared else None,
            **opts,
        )
    server = SimServer(swarm, pc)
    await server.start()
    task = asyncio.create_task(server.run())
    try:
        yield RunningSim(swarm, server, gcs, pc.api_base, task)
    finally:
        server.stop()
        with contextlib.suppress(asyncio.CancelledError):
            await asyncio.wait_for(task, 5)
        server.close()


def contiguous_udp_block(n: int) -> int:
    """A base port with ``base .. base + n - 1`` free on 127.0.0.1."""
    return free_port_block(n)


async def wait_until(
    pred: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.02
) -> None:
    """Poll ``pred`` on the event loop until true, or fail the test after ``timeout_s`` wall."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not pred():
        if loop.time() > end:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(poll_s)
