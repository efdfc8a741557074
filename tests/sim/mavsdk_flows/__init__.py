"""One flow per MAVSDK-Python example (github.com/mavlink/MAVSDK-Python, examples/ at 3.15.3,
main 4fab80e), in our own code against MAVSDK 4's asyncio API, shared by
``tools/mavsdk_examples.py`` (the table of every example on both personalities) and
``tests/sim/test_sim_mavsdk_examples.py`` (a selection that the stub flies today)."""

from __future__ import annotations

from tests.sim.mavsdk_flows import components, flight, ground, offboard
from tests.sim.mavsdk_flows.base import (
    AUTOPILOTS,
    Flow,
    FlowContext,
    FlowFailed,
    FlowResult,
    run_flow,
    session,
)

FLOWS: dict[str, Flow] = {
    f.name: f for f in (*ground.FLOWS, *flight.FLOWS, *offboard.FLOWS, *components.FLOWS)
}

__all__ = [
    "AUTOPILOTS",
    "FLOWS",
    "Flow",
    "FlowContext",
    "FlowFailed",
    "FlowResult",
    "run_flow",
    "session",
]
