"""The ground facade's telemetry: :class:`Position` and the bounded subscriptions behind
``Connection.messages()``, ``VehicleHandle.telemetry()`` and ``positions()``.

References: the MAVLink common message set (GLOBAL_POSITION_INT's units), MAVSDK-Python's
telemetry streams for the async-iterator shape; link loss as the router reports it
(HEARTBEAT silence, ``SystemLost``), see ``docs/protocol-core.md``, "Link loss in telemetry
iterators".
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

from mavswarm.mavlink.errors import LinkLost
from mavswarm.mavlink.node import Node
from mavswarm.mavlink.router import SystemInfo, SystemLost
from mavswarm.mavlink.targeting import Message
from mavswarm.mavlink.transport import Peer


@dataclass(frozen=True)
class Position:
    """A vehicle's position from GLOBAL_POSITION_INT (SI units)."""

    sysid: int
    time_boot_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    relative_alt_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    heading_deg: float  # NaN when unknown

    @classmethod
    def from_message(cls, msg: Message) -> Position:
        hdg = msg.hdg
        return cls(
            sysid=msg.get_srcSystem(),
            time_boot_s=msg.time_boot_ms / 1000.0,
            lat_deg=msg.lat / 1e7,
            lon_deg=msg.lon / 1e7,
            alt_amsl_m=msg.alt / 1000.0,
            relative_alt_m=msg.relative_alt / 1000.0,
            vn_m_s=msg.vx / 100.0,
            ve_m_s=msg.vy / 100.0,
            vd_m_s=msg.vz / 100.0,
            heading_deg=math.nan if hdg == 0xFFFF else hdg / 100.0,
        )


@dataclass(frozen=True)
class _Lost:
    """Queued after the last message of a subscription whose vehicle was lost."""

    error: LinkLost


class _Subscription:
    """A bounded queue fed by a message callback, exposed as an async iterator.

    With ``watch`` (a vehicle's system id and, when known, component id) the router's
    ``SystemLost`` for that vehicle ends the iteration with :class:`LinkLost`, after the
    messages that arrived before it; if the vehicle is already lost, at once.
    """

    def __init__(
        self,
        node: Node,
        accept: Callable[[Message], bool],
        maxsize: int,
        watch: tuple[int, int | None] | None = None,
    ) -> None:
        self.queue: asyncio.Queue[Message | _Lost] = asyncio.Queue(maxsize + 1)
        self.maxsize = maxsize
        self.dropped = 0
        self._accept = accept
        self._router = node.router
        self._watch = watch
        self._lost = False

        def on_msg(msg: Message, peer: Peer) -> None:
            if not self._lost and self._accept(msg):
                self._put(msg)

        unsubs = [node.on_message(on_msg)]
        if watch is not None:
            unsubs.append(node.on_event(self._on_event))
            info = self._vehicle_info()
            if info is not None and not self._router.is_alive(info.sysid, info.compid):
                silence = node.now() - info.last_heard_s
                self._lose(LinkLost(info.sysid, silence, last_heard_s=info.last_heard_s))
        self._unsubscribes = unsubs

    def _vehicle_info(self) -> SystemInfo | None:
        assert self._watch is not None
        sysid, compid = self._watch
        if compid is not None:
            return self._router.system(sysid, compid)
        found = [
            i for i in self._router.systems(include_lost=True) if i.sysid == sysid and i.is_vehicle
        ]
        alive = [i for i in found if self._router.is_alive(i.sysid, i.compid)]
        candidates = alive or found
        return candidates[0] if candidates else None

    def _put(self, item: Message | _Lost) -> None:
        if self.queue.qsize() >= self.maxsize and not isinstance(item, _Lost):
            self.queue.get_nowait()  # keep the newest: drop the oldest
            self.dropped += 1
        self.queue.put_nowait(item)

    def _lose(self, error: LinkLost) -> None:
        self._lost = True
        self._put(_Lost(error))

    def _on_event(self, ev: object) -> None:
        if not isinstance(ev, SystemLost) or self._lost or self._watch is None:
            return
        sysid, compid = self._watch
        if ev.sysid != sysid or (compid is not None and ev.compid != compid):
            return
        info = self._router.system(ev.sysid, ev.compid)
        if compid is None and (info is None or not info.is_vehicle):
            return  # another component of that system (a camera, a companion)
        self._lose(
            LinkLost(
                ev.sysid, ev.silence_s, last_heard_s=None if info is None else info.last_heard_s
            )
        )

    def close(self) -> None:
        for unsubscribe in self._unsubscribes:
            unsubscribe()


async def _iterate(sub: _Subscription) -> AsyncIterator[Message]:
    try:
        while True:
            item = await sub.queue.get()
            if isinstance(item, _Lost):
                raise item.error
            yield item
    finally:
        sub.close()


def subscribe(
    node: Node,
    accept: Callable[[Message], bool],
    maxsize: int,
    watch: tuple[int, int | None] | None = None,
) -> AsyncIterator[Message]:
    """The messages ``accept`` takes, as an async iterator over a bounded queue (see
    :class:`_Subscription`; ``watch`` ends it with :class:`LinkLost` when that vehicle is lost)."""
    return _iterate(_Subscription(node, accept, maxsize, watch))


__all__ = ["Position", "subscribe"]
