"""The swarm bus: what the onboard loops of one swarm tell each other.

Every vehicle publishes its **pose** (often, best effort), its **state** (status and the PoI it
still has to visit, kept by the bus so a late joiner learns it) and the PoI it has **mapped**
(kept as a per-vehicle history). A vehicle that dies without saying goodbye is marked **lost**
by its last will (MQTT: a retained will the broker publishes when the client's keepalive runs
out; ``local``: the hub does the same when a participant's context exits with an exception) or
by the age of its last pose. Topics, payloads and the rules: ``docs/bus.md``.

Two transports behind one :class:`Bus` protocol, opened with :func:`open_bus`:

* ``local``: in-process, for several loops in one process (a :class:`LocalHub`, the module
  default unless one is given); needs nothing.
* ``mqtt://[user:pass@]HOST:PORT``: MQTT 3.1.1 through aiomqtt 2.x (any broker: Mosquitto,
  EMQX, HiveMQ, clustered ones included); see :mod:`mavswarm.onboard.bus_mqtt`.

Reference: MQTT Version 3.1.1, OASIS Standard (2014), sections 3.1.2.5 (will flag),
3.1.2.10 (keep alive: the server disconnects a client silent for 1.5 x keepalive and publishes
its will), 3.3.1.3 (retain: an empty retained payload deletes the retained message) and 4.6
(message ordering per topic).

Positions on the bus are geodetic (WGS-84 latitude/longitude, altitude AMSL), the one frame all
vehicles share: each autopilot's LOCAL_NED origin is its own.

The modules: :mod:`.messages` (the payloads and their encodings), :mod:`.peer_table` (what a
vehicle knows about the others, shared by the transports), this one (the local transport and
:func:`open_bus`, re-exporting the public names of both), :mod:`.bus_mqtt` (MQTT).

Interface additions over the agreed one (extensions, nothing removed): :class:`StateMsg` has
two optional fields, ``high`` (priority per PoI) and ``anchor`` (where the vehicle's own task
ends), used by :mod:`mavswarm.onboard.takeover`; every bus has ``sysid``, ``swarm`` and
``decode_errors``; :meth:`Bus.left` lists vehicles that said goodbye.
"""

from __future__ import annotations

import time
from collections.abc import AsyncIterator, Callable
from contextlib import AbstractAsyncContextManager, asynccontextmanager

from mavswarm.onboard.messages import (
    DEFAULT_KEEPALIVE_S,
    DEFAULT_LOST_AFTER_S,
    POSE_FORMAT,
    STATUSES,
    TERMINAL,
    VERSION,
    BusError,
    DecodeError,
    Geo,
    MappedMsg,
    PoseMsg,
    StateMsg,
    decode_alive,
    decode_mapped,
    decode_pose,
    decode_state,
    encode_alive,
    encode_mapped,
    encode_pose,
    encode_state,
)
from mavswarm.onboard.peer_table import (
    Bus,
    PeerTable,
    PeerViews,
)

__all__ = [
    "DEFAULT_HUB",
    "DEFAULT_KEEPALIVE_S",
    "DEFAULT_LOST_AFTER_S",
    "POSE_FORMAT",
    "STATUSES",
    "TERMINAL",
    "VERSION",
    "Bus",
    "BusError",
    "DecodeError",
    "Geo",
    "LocalBus",
    "LocalHub",
    "MappedMsg",
    "PeerTable",
    "PeerViews",
    "PoseMsg",
    "StateMsg",
    "decode_alive",
    "decode_mapped",
    "decode_pose",
    "decode_state",
    "encode_alive",
    "encode_mapped",
    "encode_pose",
    "encode_state",
    "open_bus",
    "reset_swarm",
]


# ---------------------------------------------------------------------------------------------
# local transport


class LocalHub:
    """The in-process broker of the ``local`` bus: delivers to every participant and keeps the
    retained states, mapped histories and liveness for late joiners. ``clock`` (monotonic
    seconds) ages poses; tests pass a fake one."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._members: dict[tuple[str, int], LocalBus] = {}
        self._states: dict[tuple[str, int], StateMsg] = {}
        self._mapped: dict[tuple[str, int], list[MappedMsg]] = {}
        self._alive: dict[tuple[str, int], bool] = {}

    def _others(self, swarm: str, sysid: int) -> list[LocalBus]:
        return [b for (sw, s), b in self._members.items() if sw == swarm and s != sysid]

    def _join(self, bus: LocalBus) -> None:
        key = (bus.swarm, bus.sysid)
        if key in self._members:
            raise BusError(f"local bus: vehicle {bus.sysid} is already on swarm {bus.swarm!r}")
        for (sw, _), st in sorted(self._states.items()):
            if sw == bus.swarm:
                bus.table.on_state(st)
        for (sw, s), hist in sorted(self._mapped.items()):
            if sw == bus.swarm:
                bus.table.on_mapped(s, hist)
        for (sw, s), alive in sorted(self._alive.items()):
            if sw == bus.swarm:
                bus.table.on_alive(s, alive)
        self._members[key] = bus
        self._set_alive(bus.swarm, bus.sysid, True)

    def _set_alive(self, swarm: str, sysid: int, alive: bool | None) -> None:
        if alive is None:
            self._alive.pop((swarm, sysid), None)
        else:
            self._alive[(swarm, sysid)] = alive
        for b in self._others(swarm, sysid):
            b.table.on_alive(sysid, alive)

    def _leave(self, bus: LocalBus, clean: bool) -> None:
        self._members.pop((bus.swarm, bus.sysid), None)
        self._set_alive(bus.swarm, bus.sysid, None if clean else False)

    def _pose(self, swarm: str, m: PoseMsg) -> None:
        for b in self._others(swarm, m.sysid):
            b.table.on_pose(m)

    def _state(self, swarm: str, m: StateMsg) -> None:
        self._states[(swarm, m.sysid)] = m
        for b in self._others(swarm, m.sysid):
            b.table.on_state(m)

    def _mapped_history(self, swarm: str, sysid: int, hist: list[MappedMsg]) -> None:
        self._mapped[(swarm, sysid)] = list(hist)
        for b in self._others(swarm, sysid):
            b.table.on_mapped(sysid, hist)

    def clear(self, swarm: str) -> int:
        """Forget everything retained for ``swarm`` (between flights on one hub); returns how
        many entries were deleted."""
        n = 0
        for d in (self._states, self._mapped, self._alive):
            for k in [k for k in d if k[0] == swarm]:
                del d[k]
                n += 1
        return n


DEFAULT_HUB = LocalHub()


class LocalBus(PeerViews):
    """A participant of a :class:`LocalHub` (see :class:`Bus`)."""

    def __init__(self, hub: LocalHub, swarm: str, sysid: int, lost_after_s: float) -> None:
        self.hub = hub
        self.swarm = swarm
        self.sysid = sysid
        self.table = PeerTable(sysid, lost_after_s, hub.clock, seen_since=hub.clock())
        self._own_mapped: list[MappedMsg] = []
        self._closed = False

    async def publish_pose(self, m: PoseMsg) -> None:
        self._check(m.sysid)
        self.hub._pose(self.swarm, m)

    async def publish_state(self, m: StateMsg) -> None:
        self._check(m.sysid)
        self.hub._state(self.swarm, m)

    async def publish_mapped(self, m: MappedMsg) -> None:
        self._check(m.sysid)
        self._own_mapped.append(m)
        self.hub._mapped_history(self.swarm, self.sysid, self._own_mapped)


@asynccontextmanager
async def _open_local(
    hub: LocalHub, swarm: str, sysid: int, lost_after_s: float
) -> AsyncIterator[LocalBus]:
    bus = LocalBus(hub, swarm, sysid, lost_after_s)
    hub._join(bus)
    clean = False
    try:
        yield bus
        clean = True
    finally:
        bus._closed = True
        hub._leave(bus, clean)


async def reset_swarm(url: str, swarm: str, *, hub: LocalHub | None = None) -> int:
    """Forget everything retained for ``swarm`` (states, mapped histories, wills) before a new
    flight reuses the name: a late joiner would otherwise believe the last flight's. ``local``:
    on ``hub`` (or :data:`DEFAULT_HUB`); MQTT: deletes the retained messages on the broker.
    Returns how many retained entries were deleted. Call it before any vehicle of the new
    flight joins."""
    _check_args(swarm, 1, 1.0, 1.0)
    if url == "local":
        return (hub or DEFAULT_HUB).clear(swarm)
    if url.startswith("mqtt://"):
        from mavswarm.onboard.bus_mqtt import clear_retained

        return await clear_retained(url, swarm)
    raise BusError(f"bus URL must be 'local' or 'mqtt://[user:pass@]HOST:PORT', got {url!r}")


def _check_args(swarm: str, sysid: int, keepalive_s: float, lost_after_s: float) -> None:
    if not swarm or any(c in swarm for c in "/+#\0"):
        raise BusError(f"swarm name must be non-empty without '/', '+', '#': {swarm!r}")
    if not 1 <= sysid <= 255:
        raise BusError(f"sysid must be 1..255, got {sysid}")
    if not keepalive_s > 0 or not lost_after_s > 0:
        raise BusError("keepalive_s and lost_after_s must be positive")


def open_bus(
    url: str,
    *,
    swarm: str,
    sysid: int,
    hub: LocalHub | None = None,
    keepalive_s: float = DEFAULT_KEEPALIVE_S,
    lost_after_s: float = DEFAULT_LOST_AFTER_S,
    clock: Callable[[], float] = time.monotonic,
) -> AbstractAsyncContextManager[Bus]:
    """Open vehicle ``sysid``'s bus to swarm ``swarm``: ``async with open_bus(...) as bus``.

    ``url``: ``local`` (in-process; ``hub`` or the module's :data:`DEFAULT_HUB`) or
    ``mqtt://[user:pass@]HOST:PORT``. ``keepalive_s``: the MQTT keepalive (the broker declares
    a silent client dead after 1.5 x that); ``lost_after_s``: a vehicle whose last pose is older
    is lost. ``clock``: monotonic seconds for ages (MQTT; the local hub has its own).

    Leaving the ``async with`` normally says goodbye (the others list the vehicle in
    :meth:`Bus.left`); leaving it with an exception (a crash, a cancelled task) publishes the
    last will, so the others mark it lost, as when the process or its link dies.
    """
    _check_args(swarm, sysid, keepalive_s, lost_after_s)
    if url == "local":
        return _open_local(hub or DEFAULT_HUB, swarm, sysid, lost_after_s)
    if url.startswith("mqtt://"):
        from mavswarm.onboard.bus_mqtt import open_mqtt, parse_mqtt_url

        return open_mqtt(
            parse_mqtt_url(url),
            swarm=swarm,
            sysid=sysid,
            keepalive_s=keepalive_s,
            lost_after_s=lost_after_s,
            clock=clock,
        )
    raise BusError(f"bus URL must be 'local' or 'mqtt://[user:pass@]HOST:PORT', got {url!r}")
