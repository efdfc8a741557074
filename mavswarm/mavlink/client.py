"""The asyncio side of the core: a :class:`Node` that runs sans-IO machines over a transport,
and the small ground-station facade built on it (:func:`connect`, :class:`Connection`,
:class:`VehicleHandle`).

References: the MAVLink developer guide's microservices (command, mission, parameter, message
interval), MAVSDK-Python's ``System`` API for the shape of the facade (arm, set mode, take off,
missions, telemetry as async iterators), ArduCopter / PX4 documentation for flight modes and
take-off semantics.

How it fits together::

    transport --bytes--> Codec (one per peer) --msgs--> Router + every machine .handle()
                                                           |
    transport <--bytes-- Codec.encode <-- route <-- machine .drain()  (after input or a timer)

A :class:`Node` owns one transport and a list of machines; it calls ``tick`` when the earliest
``next_deadline`` arrives (one ``loop.call_at`` timer, no polling). Outgoing messages with a
target known to the :class:`~mavswarm.mavlink.router.Router` go only to that peer; broadcasts
and unknown targets go to every peer. The ground facade adds a GCS heartbeat, waits for
vehicles, and turns the machines' events into awaited results, raising the typed errors of
:mod:`mavswarm.mavlink.errors`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import AsyncIterator, Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from mavswarm.mavlink.codec import Codec, CodecStats
from mavswarm.mavlink.router import Router, RouterConfig
from mavswarm.mavlink.signing import SigningConfig
from mavswarm.mavlink.transport import LossConfig, Peer, Transport, open_transport

log = logging.getLogger(__name__)

Message = Any  # pymavlink's generated message classes are untyped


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
    gets its own decoding :class:`Codec` (streams from different peers never mix); one encoding
    codec keeps the sequence numbers. Time is ``loop.time()``.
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
        self._decoders: dict[Peer, Codec] = {}
        self._datagram = transport.datagram
        self._event_cbs: list[EventCallback] = []
        self._message_cbs: list[MessageCallback] = []
        self._loop = asyncio.get_running_loop()
        self._timer: asyncio.TimerHandle | None = None
        self._timer_at: float | None = None
        self._rx_task: asyncio.Task[None] | None = None
        self.callback_errors = 0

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
        total = CodecStats()
        for codec in self._decoders.values():
            for name, value in codec.stats.as_dict().items():
                setattr(total, name, getattr(total, name) + value)
        return total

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
            self._emit(machine.tick(now))
        if self.transport.closed:
            return
        self.flush()
        self._arm_timer()
        if self._timer_at is not None and self._timer_at <= now and self._timer is not None:
            # a machine asks to be ticked again at once: yield a little instead of spinning
            self._timer.cancel()
            self._timer = self._loop.call_later(0.001, self._on_timer)

    def _decoder(self, peer: Peer) -> Codec:
        codec = self._decoders.get(peer)
        if codec is None:
            codec = self._decoders[peer] = Codec(
                self.system_id, self.component_id, signing=self.signing
            )
        return codec

    def feed(self, data: bytes, peer: Peer) -> None:
        """Process received bytes as if they came from ``peer`` (the rx loop calls this)."""
        codec = self._decoder(peer)
        msgs = codec.decode_datagram(data) if self._datagram else codec.decode(data)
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
                events = machine.handle(msg, now)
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


class _Subscription:
    """A bounded queue fed by a message callback, exposed as an async iterator."""

    def __init__(self, node: Node, accept: Callable[[Message], bool], maxsize: int) -> None:
        self.queue: asyncio.Queue[Message] = asyncio.Queue(maxsize)
        self.dropped = 0
        self._accept = accept

        def on_msg(msg: Message, peer: Peer) -> None:
            if self._accept(msg):
                if self.queue.full():  # keep the newest: drop the oldest
                    self.queue.get_nowait()
                    self.dropped += 1
                self.queue.put_nowait(msg)

        self._unsubscribe = node.on_message(on_msg)

    def close(self) -> None:
        self._unsubscribe()


async def _iterate(sub: _Subscription) -> AsyncIterator[Message]:
    try:
        while True:
            yield await sub.queue.get()
    finally:
        sub.close()
