"""Telemetry fan-out for the onboard loops of one connection: one message callback on the
connection's node, one bounded queue per vehicle (system id), so several loops can share a
link without each parsing every message.
"""

from __future__ import annotations

import asyncio
import weakref

from mavswarm.mavlink.client import Connection, Node
from mavswarm.mavlink.targeting import Message
from mavswarm.mavlink.transport import Peer

_HUBS: weakref.WeakKeyDictionary[Node, TelemetryHub] = weakref.WeakKeyDictionary()


class TelemetryHub:
    """Route a connection's messages to per-vehicle queues by source system, in O(1) per
    message (a subscription per vehicle would filter every message once per vehicle)."""

    def __init__(self, node: Node) -> None:
        self._queues: dict[int, asyncio.Queue[Message]] = {}
        self.dropped = 0
        node.on_message(self._on_message)

    @classmethod
    def of(cls, conn: Connection) -> TelemetryHub:
        """The hub of ``conn`` (made on first use)."""
        hub = _HUBS.get(conn.node)
        if hub is None:
            hub = _HUBS[conn.node] = cls(conn.node)
        return hub

    def _on_message(self, msg: Message, peer: Peer) -> None:
        q = self._queues.get(msg._header.srcSystem)
        if q is None:
            return
        if q.full():
            q.get_nowait()
            self.dropped += 1
        q.put_nowait(msg)

    def subscribe(self, sysid: int, maxsize: int = 500) -> asyncio.Queue[Message]:
        q: asyncio.Queue[Message] = asyncio.Queue(maxsize)
        self._queues[sysid] = q
        return q

    def unsubscribe(self, sysid: int) -> None:
        self._queues.pop(sysid, None)
