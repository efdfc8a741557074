"""The asyncio runner of the sans-IO core: a :class:`Node` runs machines over one transport.

References: the MAVLink developer guide's routing rules (https://mavlink.io/en/guide/routing.html)
for where outgoing messages go, and its microservices for what the machines are.

How it fits together::

    transport --bytes--> Codec (one per peer) --msgs--> Router + every machine .handle()
                                                           |
    transport <--bytes-- Codec.encode <-- route <-- machine .drain()  (after input or a timer)

A :class:`Node` owns one transport and a list of machines; it calls ``tick`` when the earliest
``next_deadline`` arrives (one ``loop.call_at`` timer, no polling). Outgoing messages with a
target known to the :class:`~mavswarm.mavlink.router.Router` go only to that peer; broadcasts
and unknown targets go to every peer. The ground facade (:mod:`mavswarm.mavlink.client`) is
built on it; ``Node`` and ``open_node`` are importable from there too.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable, Iterable, Sequence
from typing import Protocol

from mavswarm.mavlink.codec import Codec, CodecStats
from mavswarm.mavlink.peers import PeerDecoders
from mavswarm.mavlink.router import Router, RouterConfig
from mavswarm.mavlink.signing import SigningConfig
from mavswarm.mavlink.targeting import Message
from mavswarm.mavlink.transport import LossConfig, Peer, Transport, open_transport

log = logging.getLogger(__name__)


class Machine(Protocol):
    """What a :class:`Node` drives (every machine of the core has this shape)."""

    def handle(self, msg: Message, now_s: float) -> Sequence[object]: ...

    def tick(self, now_s: float) -> Sequence[object]: ...

    def drain(self) -> list[Message]: ...

    def next_deadline(self) -> float | None: ...


EventCallback = Callable[[object], None]
MessageCallback = Callable[[Message, Peer], None]


class Node:
    """Run sans-IO machines over one transport, on the running asyncio loop.

    ``system_id``/``component_id`` are the source ids of everything this node sends. Each peer
    gets its own decoding :class:`Codec` (streams from different peers never mix), kept in
    :attr:`decoders` (a :class:`~mavswarm.mavlink.peers.PeerDecoders` that admits every peer it
    hears); one encoding codec keeps the sequence numbers. Time is ``loop.time()``.
    """

    def __init__(
        self,
        transport: Transport,
        *,
        system_id: int,
        component_id: int,
        signing: SigningConfig | None = None,
        machines: Iterable[Machine] = (),
        router: Router | None = None,
    ) -> None:
        self.transport = transport
        self.system_id = system_id
        self.component_id = component_id
        self.signing = signing
        self.codec = Codec(system_id, component_id, signing=signing)
        self.router = router or Router()
        self.machines: list[Machine] = list(machines)
        self.decoders: PeerDecoders[Peer] = PeerDecoders(
            system_id,
            component_id,
            signing=signing,
            datagram=transport.datagram,
            admit_all=True,
        )
        self._event_cbs: list[EventCallback] = []
        self._message_cbs: list[MessageCallback] = []
        self._loop = asyncio.get_running_loop()
        self._timer: asyncio.TimerHandle | None = None
        self._timer_at: float | None = None
        self._rx_task: asyncio.Task[None] | None = None
        self.callback_errors = 0  # exceptions raised by on_event/on_message subscribers
        self.machine_errors = 0  # exceptions raised by machines (bugs; logged)

    # -- wiring ------------------------------------------------------------------------------

    def add_machine(self, machine: Machine) -> None:
        self.machines.append(machine)
        self.poke()

    def on_event(self, cb: EventCallback) -> Callable[[], None]:
        """Call ``cb(event)`` for every event of every machine and of the router; returns a
        function that unsubscribes."""
        self._event_cbs.append(cb)
        return lambda: self._event_cbs.remove(cb) if cb in self._event_cbs else None

    def on_message(self, cb: MessageCallback) -> Callable[[], None]:
        """Call ``cb(msg, peer)`` for every decoded message; returns an unsubscriber."""
        self._message_cbs.append(cb)
        return lambda: self._message_cbs.remove(cb) if cb in self._message_cbs else None

    def now(self) -> float:
        return self._loop.time()

    def start(self) -> None:
        if self._rx_task is None:
            self._rx_task = self._loop.create_task(self._rx_loop(), name="mavswarm-node-rx")
        self.poke()

    async def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self.transport.close()
        if self._rx_task is not None:
            self._rx_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._rx_task
            self._rx_task = None

    async def __aenter__(self) -> Node:
        self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    @property
    def decode_stats(self) -> CodecStats:
        """Decoding counters summed over every peer."""
        return self.decoders.stats

    # -- sending -----------------------------------------------------------------------------

    def send(self, msg: Message) -> None:
        """Encode and send one message now (routed by its target)."""
        buf = self.codec.encode(msg)
        target = getattr(msg, "target_system", 0)
        if target and self.router.knows(target):
            for link in self.router.route(msg):
                self.transport.send(buf, link)
        else:
            self.transport.send(buf)

    def flush(self) -> None:
        """Send everything the machines queued."""
        for machine in self.machines:
            for msg in machine.drain():
                self.send(msg)

    def poke(self) -> None:
        """Flush and re-arm the timer (call after starting something on a machine)."""
        if self.transport.closed:
            return
        self.flush()
        self._arm_timer()

    # -- internals ---------------------------------------------------------------------------

    def _emit(self, events: Iterable[object]) -> None:
        for ev in events:
            for cb in list(self._event_cbs):
                try:
                    cb(ev)
                except Exception:  # a subscriber's bug must not stop the node
                    self.callback_errors += 1
                    log.exception("event callback failed on %r", ev)

    def _arm_timer(self) -> None:
        due: float | None = self.router.next_deadline()
        for machine in self.machines:
            d = machine.next_deadline()
            if d is not None and (due is None or d < due):
                due = d
        if due == self._timer_at and self._timer is not None:
            return
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self._timer_at = due
        if due is not None:
            self._timer = self._loop.call_at(max(due, self._loop.time()), self._on_timer)

    def _on_timer(self) -> None:
        self._timer = None
        self._timer_at = None
        now = self.now()
        self._emit(self.router.tick(now))
        for machine in self.machines:
            try:
                self._emit(machine.tick(now))
            except Exception:  # keep the timer alive for the other machines
                self.machine_errors += 1
                log.exception("%s.tick failed", type(machine).__name__)
        if self.transport.closed:
            return
        self.flush()
        self._arm_timer()
        if self._timer_at is not None and self._timer_at <= now and self._timer is not None:
            # a machine asks to be ticked again at once: yield a little instead of spinning
            self._timer.cancel()
            self._timer = self._loop.call_later(0.001, self._on_timer)

    def feed(self, data: bytes, peer: Peer) -> None:
        """Process received bytes as if they came from ``peer`` (the rx loop calls this)."""
        msgs = self.decoders.decode(peer, data)
        if not msgs:
            return
        now = self.now()
        router = self.router
        for msg in msgs:
            self._emit(router.handle(msg, now, peer))
            for cb in self._message_cbs:
                try:
                    cb(msg, peer)
                except Exception:
                    self.callback_errors += 1
                    log.exception("message callback failed on %s", msg.get_type())
            for machine in self.machines:
                try:
                    events = machine.handle(msg, now)
                except Exception:  # a machine bug must not kill the receive loop
                    self.machine_errors += 1
                    log.exception("%s.handle failed on %s", type(machine).__name__, msg.get_type())
                    continue
                if events:
                    self._emit(events)
        self.poke()

    async def _rx_loop(self) -> None:
        transport = self.transport
        while True:
            try:
                data, peer = await transport.recv_from()
            except ConnectionError:  # TransportClosed
                return
            self.feed(data, peer)
            for data, peer in transport.recv_nowait():
                self.feed(data, peer)


async def open_node(
    url: str,
    *,
    system_id: int,
    component_id: int,
    machines: Iterable[Machine] = (),
    signing: SigningConfig | None = None,
    router_config: RouterConfig | None = None,
    loss: LossConfig | None = None,
) -> Node:
    """Open a transport from a connection string and start a :class:`Node` on it."""
    transport = await open_transport(url, loss=loss)
    node = Node(
        transport,
        system_id=system_id,
        component_id=component_id,
        signing=signing,
        machines=machines,
        router=Router(router_config),
    )
    node.start()
    return node
