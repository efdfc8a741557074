"""The ``mqtt://[user:pass@]HOST:PORT`` transport of the swarm bus (aiomqtt 2.x, MQTT 3.1.1).

Topics (``<swarm>`` the swarm name, ``<id>`` the vehicle's MAVLink system id, 1..255), all
under ``mavswarm/<swarm>/<id>/``:

* ``pose``: QoS 0, not retained, 50 bytes (:data:`~mavswarm.onboard.bus.POSE_FORMAT`);
* ``state``: QoS 1, retained, compact JSON (:func:`~mavswarm.onboard.bus.encode_state`);
* ``mapped``: QoS 1, retained, the vehicle's whole mapped history as compact JSON;
* ``alive``: QoS 1, retained, ``{"v":1,"sysid":..,"t":..,"alive":true}``; the last will says
  ``false``; an empty payload (the retained message deleted) means the vehicle left cleanly.

One connection per vehicle with a short keepalive (``keepalive_s``, rounded up to whole
seconds as MQTT requires) and a retained last will on ``alive``: the broker publishes it when the
vehicle's connection breaks without a DISCONNECT, at the latest 1.5 x keepalive after the
vehicle fell silent (MQTT 3.1.1, 3.1.2.10). The connection is re-opened with exponential
backoff (0.1 s doubling to 2 s) when it breaks, e.g. on a broker restart; the latest state and the
mapped history are then published again (a broker without persistence forgets retained
messages). While disconnected, poses are dropped (best effort) and nobody is declared lost by
pose age; state and mapped updates wait for the connection. Publishing never waits for the
network: a sender task per connection sends the latest pose, state and mapped history.
Payloads that do not decode are counted in ``decode_errors`` and dropped: another vehicle's bad
message never stops this one.

Reference: MQTT Version 3.1.1, OASIS Standard (2014); aiomqtt 2.x (``aiomqtt.Client``,
``aiomqtt.Will``, ``Client.messages``).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from urllib.parse import unquote, urlsplit

import aiomqtt

from mavswarm.onboard.messages import (
    BusError,
    DecodeError,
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
from mavswarm.onboard.peer_table import PeerTable, PeerViews

BACKOFF_MIN_S = 0.1
BACKOFF_MAX_S = 2.0
CONNECT_TIMEOUT_S = 10.0
KINDS = ("pose", "state", "mapped", "alive")


@dataclass(frozen=True)
class MqttUrl:
    host: str
    port: int
    username: str | None = None
    password: str | None = None


def parse_mqtt_url(url: str) -> MqttUrl:
    """``mqtt://[user:pass@]HOST[:PORT]`` (port 1883 when left out)."""
    try:
        u = urlsplit(url)
        port = u.port
    except ValueError as e:
        raise BusError(f"bad bus URL {url!r}: {e}") from None
    if u.scheme != "mqtt" or not u.hostname or u.path not in ("", "/") or u.query:
        raise BusError(f"bus URL must be mqtt://[user:pass@]HOST:PORT, got {url!r}")
    return MqttUrl(
        u.hostname,
        port or 1883,
        unquote(u.username) if u.username is not None else None,
        unquote(u.password) if u.password is not None else None,
    )


def topic_prefix(swarm: str) -> str:
    return f"mavswarm/{swarm}"


class _DispatchQueue(asyncio.Queue[aiomqtt.Message]):
    """aiomqtt's incoming queue (its ``queue_type``), replaced by one that decodes each message
    on arrival instead of storing it: no task and no queue hop per message (a swarm of 32 at
    10 Hz is 310 poses a second per vehicle). ``Client.messages`` then never yields; it still
    ends with ``MqttError`` when the connection breaks."""

    bus: MqttBus

    def put_nowait(self, item: aiomqtt.Message) -> None:
        self.bus.dispatch(str(item.topic), item.payload)


class MqttBus(PeerViews):
    """One vehicle's MQTT bus (see :class:`mavswarm.onboard.bus.Bus`)."""

    def __init__(
        self,
        url: MqttUrl,
        swarm: str,
        sysid: int,
        keepalive_s: float,
        lost_after_s: float,
        clock: Callable[[], float],
    ) -> None:
        self.url = url
        self.swarm = swarm
        self.sysid = sysid
        self.keepalive_s = max(1, math.ceil(keepalive_s))
        self.clock = clock
        self.table = PeerTable(sysid, lost_after_s, clock, blind=True)
        self.prefix = topic_prefix(swarm)
        self.identifier = f"mavswarm-{swarm}-{sysid}-{os.getpid()}-{os.urandom(3).hex()}"
        self.connected = asyncio.Event()
        self.connects = 0  # successful connections (1 + reconnections)
        self.poses_dropped = 0
        self.last_error: str = ""
        self._client: aiomqtt.Client | None = None
        self._state: StateMsg | None = None
        self._pose: PoseMsg | None = None
        self._own_mapped: list[MappedMsg] = []
        self._dirty_state = False
        self._dirty_mapped = False
        self._wake = asyncio.Event()
        self._closed = False

    # -- Bus ------------------------------------------------------------------------------

    def topic(self, kind: str, sysid: int | None = None) -> str:
        return f"{self.prefix}/{self.sysid if sysid is None else sysid}/{kind}"

    async def publish_pose(self, m: PoseMsg) -> None:
        """Hands the pose to the sender task and returns at once (the control loop never
        waits for the network); a pose not yet sent when the next one comes is replaced."""
        self._check(m.sysid)
        if self._client is None:
            self.poses_dropped += 1
            return
        if self._pose is not None:
            self.poses_dropped += 1  # superseded before it went out
        self._pose = m
        self._wake.set()

    async def publish_state(self, m: StateMsg) -> None:
        self._check(m.sysid)
        self._state = m
        self._dirty_state = True
        self._wake.set()

    async def publish_mapped(self, m: MappedMsg) -> None:
        self._check(m.sysid)
        self._own_mapped.append(m)
        self._dirty_mapped = True
        self._wake.set()

    # -- connection -----------------------------------------------------------------------

    def _client_for(self) -> aiomqtt.Client:
        will = aiomqtt.Will(
            self.topic("alive"), encode_alive(self.sysid, time.time(), False), qos=1, retain=True
        )
        queue = type("BusQueue", (_DispatchQueue,), {"bus": self})
        return aiomqtt.Client(
            self.url.host,
            self.url.port,
            username=self.url.username,
            password=self.url.password,
            identifier=self.identifier,
            keepalive=self.keepalive_s,
            will=will,
            clean_session=True,
            timeout=max(2.0, 2.0 * self.keepalive_s),
            queue_type=queue,
        )

    async def run(self) -> None:
        """Keep a connection open until cancelled, reconnecting with backoff."""
        backoff = BACKOFF_MIN_S
        while True:
            try:
                async with self._client_for() as client:
                    backoff = BACKOFF_MIN_S
                    await self._session(client)
            except aiomqtt.MqttError as e:
                self.last_error = str(e)
            finally:
                if self._client is not None:
                    self.table.on_disconnect(grace_s=1.5 * self.keepalive_s)
                self._client = None
                self._pose = None
                self.connected.clear()
                self.table.blind = True
            await asyncio.sleep(backoff)
            backoff = min(BACKOFF_MAX_S, 2 * backoff)

    async def _session(self, client: aiomqtt.Client) -> None:
        await client.subscribe(f"{self.prefix}/+/+", qos=1)
        await client.publish(
            self.topic("alive"), encode_alive(self.sysid, time.time(), True), qos=1, retain=True
        )
        self._dirty_state = self._state is not None
        self._dirty_mapped = bool(self._own_mapped)
        self._wake.set()
        self._client = client
        self.connects += 1
        self.table.seen_since = self.clock()
        self.table.blind = False
        self.connected.set()
        sender = asyncio.create_task(self._send_loop(client))
        try:
            async for msg in client.messages:  # never yields with _DispatchQueue
                self.dispatch(str(msg.topic), msg.payload)
        finally:
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                await sender

    async def _flush(self, client: aiomqtt.Client) -> None:
        if self._pose is not None:
            pose, self._pose = self._pose, None
            try:
                await client.publish(self.topic("pose"), encode_pose(pose), qos=0, retain=False)
            except aiomqtt.MqttError:
                self.poses_dropped += 1
                raise
        if self._dirty_state and self._state is not None:
            self._dirty_state = False
            try:
                await client.publish(
                    self.topic("state"), encode_state(self._state), qos=1, retain=True
                )
            except BaseException:
                self._dirty_state = True
                raise
        if self._dirty_mapped:
            self._dirty_mapped = False
            try:
                await client.publish(
                    self.topic("mapped"), encode_mapped(self._own_mapped), qos=1, retain=True
                )
            except BaseException:
                self._dirty_mapped = True
                raise

    async def _send_loop(self, client: aiomqtt.Client) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            try:
                await self._flush(client)
            except aiomqtt.MqttError as e:  # the reader sees the disconnection and reconnects
                self.last_error = str(e)
                await asyncio.sleep(BACKOFF_MIN_S)
                self._wake.set()

    def dispatch(self, topic: str, payload: object) -> None:
        """Feed one received message (also used by tests); bad ones are counted and dropped."""
        parts = topic.split("/")
        if len(parts) != 4 or f"{parts[0]}/{parts[1]}" != self.prefix:
            return
        try:
            if not isinstance(payload, bytes | bytearray):
                raise DecodeError(f"{topic}: payload is not bytes")
            p = bytes(payload)
            if not parts[2].isdigit() or not 1 <= int(parts[2]) <= 255:
                raise DecodeError(f"{topic}: bad sysid in the topic")
            sid, kind = int(parts[2]), parts[3]
            if sid == self.sysid:
                return
            if kind == "pose":
                pose = decode_pose(p)
                self._same(pose.sysid, sid, topic)
                self.table.on_pose(pose)
            elif kind == "state":
                if p:  # empty: a retained state being cleared
                    st = decode_state(p)
                    self._same(st.sysid, sid, topic)
                    self.table.on_state(st)
            elif kind == "mapped":
                if p:
                    hist = decode_mapped(p)
                    if hist:
                        self._same(hist[0].sysid, sid, topic)
                    self.table.on_mapped(sid, hist)
            elif kind == "alive":
                if not p:
                    self.table.on_alive(sid, None)
                else:
                    who, _, alive = decode_alive(p)
                    self._same(who, sid, topic)
                    self.table.on_alive(sid, alive)
            else:
                raise DecodeError(f"{topic}: unknown message kind")
        except Exception:
            self.table.decode_errors += 1

    @staticmethod
    def _same(payload_sysid: int, topic_sysid: int, topic: str) -> None:
        if payload_sysid != topic_sysid:
            raise DecodeError(f"{topic}: payload says sysid {payload_sysid}")

    async def close(self, clean: bool) -> None:
        """Final state and mapped history, then goodbye (clean) or the last will (not)."""
        self._closed = True
        client = self._client
        if client is None:
            return
        with contextlib.suppress(aiomqtt.MqttError, TimeoutError):
            async with asyncio.timeout(2.0 * self.keepalive_s):
                self._dirty_state = self._state is not None
                self._dirty_mapped = bool(self._own_mapped)
                await self._flush(client)
                if clean:  # an empty retained payload deletes the retained alive
                    await client.publish(self.topic("alive"), b"", qos=1, retain=True)
                else:
                    await client.publish(
                        self.topic("alive"),
                        encode_alive(self.sysid, time.time(), False),
                        qos=1,
                        retain=True,
                    )


@asynccontextmanager
async def open_mqtt(
    url: MqttUrl,
    *,
    swarm: str,
    sysid: int,
    keepalive_s: float,
    lost_after_s: float,
    clock: Callable[[], float] = time.monotonic,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
) -> AsyncIterator[MqttBus]:
    """Connect (waiting up to ``connect_timeout_s`` for the first connection), yield the bus,
    keep it connected, and close it as :func:`mavswarm.onboard.bus.open_bus` describes."""
    bus = MqttBus(url, swarm, sysid, keepalive_s, lost_after_s, clock)
    runner = asyncio.create_task(bus.run(), name=f"mqtt-bus-{sysid}")
    try:
        try:
            async with asyncio.timeout(connect_timeout_s):
                await bus.connected.wait()
        except TimeoutError:
            raise BusError(
                f"bus: no MQTT broker answered at {url.host}:{url.port} within "
                f"{connect_timeout_s:g} s ({bus.last_error or 'no answer'})"
            ) from None
        clean = False
        try:
            yield bus
            clean = True
        finally:
            await bus.close(clean)
    finally:
        runner.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await runner


async def clear_retained(url: str, swarm: str, *, settle_s: float = 0.5) -> int:
    """Delete every retained message under ``mavswarm/<swarm>/`` (before reusing a swarm
    name for a new flight: old states and mapped histories would otherwise be believed).
    Returns how many were deleted."""
    u = parse_mqtt_url(url)
    topics: set[str] = set()
    async with aiomqtt.Client(u.host, u.port, username=u.username, password=u.password) as c:
        await c.subscribe(f"{topic_prefix(swarm)}/#", qos=1)
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(settle_s):
                async for msg in c.messages:
                    if msg.retain and msg.payload:
                        topics.add(str(msg.topic))
        for t in sorted(topics):
            await c.publish(t, b"", qos=1, retain=True)
    return len(topics)
