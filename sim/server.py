"""The SITL stub's UDP sockets (:class:`VehicleSocket`) and the asyncio loop that paces the
simulation (:class:`SimServer`).

Default layout (PX4 multi-vehicle SITL): vehicle ``i`` (system id ``i + 1``) binds
``127.0.0.1:(local_base + i)`` and sends to ``127.0.0.1:(api_base + i)`` (the API link,
14540 + i) and to ``127.0.0.1:gcs_port`` (the shared ground-station link, 14550); it also
answers every address that sends to its own port. With ``shared_port`` all vehicles use one
bound port, distinct system ids, and each ignores messages targeted at other system ids.

Outgoing frames are MAVLink 2, encoded by the protocol core's :class:`Codec` with the
vehicle's system id and component 1 (MAV_COMP_ID_AUTOPILOT1), the camera's
(:mod:`sim.camera`) with component 100 (MAV_COMP_ID_CAMERA); a vehicle's frames of one
simulation step are packed into datagrams of at most ``max_datagram`` bytes, as PX4's MAVLink
UDP transport does. Each answered sender address gets its own decoding codec.

Reading: a socket reads up to ``max_reads`` datagrams each time its socket becomes readable
(asyncio's datagram transport reads one per turn of the event loop, and a stub that runs behind
its pace turns the loop once per batch of physics steps: a burst of traffic then queued for
seconds in the kernel in front of a client's command). Sending never blocks: a datagram the
socket cannot take is dropped and counted (UDP semantics).

Peers. Besides its configured destinations (never dropped), a socket answers the addresses
that send it valid MAVLink. The autopilots keep one such address per UDP link: PX4's
``MavlinkReceiver`` takes the first sender as its partner, ArduPilot's UDP server port answers
the sender of the last packet; either way a one-shot sender costs nothing. The stub serves
several clients on one port (MAVProxy and a script at once), so it keeps a small table instead:
at most ``max_peers`` addresses (for a new one, the oldest of those heard only once is dropped,
else the one heard from longest ago), each dropped after ``peer_timeout_s`` of wall-clock
silence (clients send HEARTBEAT at 1 Hz: MAVSDK, MAVProxy, QGroundControl and mavswarm all do).
Datagrams without a valid frame (random bytes) add no peer. A fault while handling or encoding
one message drops that message and is logged (:meth:`sim.swarm.Swarm.fault`); it never stops
the socket.

Garbage collection. A swarm is a large graph of long-lived objects (thousands per vehicle) and
its telemetry allocates tens of thousands of short-lived messages per second; CPython's
collector would traverse the whole graph in each full collection (tens of milliseconds for 250
vehicles, a stall of several physics steps, and about a tenth of the CPU time). While a server
runs, the objects that existed when it started are moved out of the collector's generations
(:func:`gc.freeze`; :func:`gc.unfreeze` when the last running server stops, so that what they
left behind can be collected again).

The per-sender decoding codecs are the core's :class:`mavswarm.mavlink.peers.PeerDecoders`, the
table the core's asyncio runner (:class:`mavswarm.mavlink.node.Node`) uses too; the stub does not
use the Node itself (it reads its sockets in batches, see above). :class:`PeerTable` adds only
the stub's policy: which senders are admitted, evicted and expired.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import math
import socket
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from mavswarm.mavlink.codec import Codec
from mavswarm.mavlink.peers import PeerDecoders
from sim.camera import CAMERA_COMPONENT_ID
from sim.clock import Pacer
from sim.node import COMPONENT_ID
from sim.swarm import Swarm

Addr = tuple[str, int]
log = logging.getLogger("sim")

WAKE_S = 0.001  # shortest wall time between turns of the event loop while stepping
MAX_BATCH = 200  # most physics steps per turn of the loop when unpaced
_running = [0]  # servers in run(): the objects of the first one's start are frozen


def _freeze_gc(delta: int) -> None:
    """Count a server into (+1) or out of (-1) :meth:`SimServer.run`: the first one in freezes
    the collector's view of the existing objects, the last one out unfreezes it."""
    before = _running[0]
    _running[0] = before + delta
    if before == 0 and delta > 0:
        gc.freeze()
    elif _running[0] == 0 and delta < 0:
        gc.unfreeze()


@dataclass(frozen=True)
class PortConfig:
    bind_host: str = "127.0.0.1"
    target_host: str = "127.0.0.1"
    local_base: int = 14580  # vehicle i binds local_base + i (0: ephemeral ports)
    api_base: int | None = 14540  # vehicle i sends to api_base + i (None: not at all)
    gcs_port: int | None = 14550  # every vehicle sends here too (None: not at all)
    shared_port: int | None = None  # all vehicles bind this one port instead
    max_datagram: int = 1400
    max_peers: int = 8  # answered senders per socket (besides the configured destinations)
    peer_timeout_s: float = 10.0  # a sender silent this long (wall clock) is no longer answered


class PeerTable:
    """The senders one socket answers, each with its own decoding codec (sans-IO: the caller
    passes the time). At most ``max_peers``; a new sender takes the slot of the oldest sender
    heard only once, else of the one heard from longest ago; a sender silent for
    ``timeout_s`` is forgotten (:meth:`expire`). A datagram without a valid frame adds no
    peer.

    The codecs live in a :class:`~mavswarm.mavlink.peers.PeerDecoders` (:attr:`peer_decoders`):
    a datagram from a sender not admitted is decoded with a fresh codec, which the table keeps
    only when it admits the sender. This class is the admission policy on top of it."""

    def __init__(self, system_id: int, max_peers: int = 8, timeout_s: float = 10.0) -> None:
        self.system_id = system_id
        self.max_peers = max_peers
        self.timeout_s = timeout_s
        self.heard_s: dict[Addr, float] = {}  # answered senders -> when last heard (monotonic)
        self.heard_n: dict[Addr, int] = {}  # answered senders -> datagrams with a valid frame
        # one decoding codec per answered sender; this table decides who is admitted
        self.peer_decoders: PeerDecoders[Addr] = PeerDecoders(system_id, COMPONENT_ID)
        self.expired = 0
        self.evicted = 0
        self.next_expiry_s = 0.0  # when :meth:`expire` is next worth calling

    def decode(self, peer: Addr, data: bytes, now: float) -> list[Any]:
        """The messages of one datagram from ``peer``; a sender that is new and sent valid
        MAVLink is admitted. The codec should not raise; if it does, the caller drops the
        datagram."""
        decoders = self.peer_decoders
        msgs = decoders.decode(peer, data)
        if not msgs:
            return msgs
        if peer not in decoders:
            self._admit(peer, now)
            if peer not in decoders:  # not admitted (``max_peers`` 0): decoded, never answered
                return msgs
        self.heard_s[peer] = now
        self.heard_n[peer] = self.heard_n.get(peer, 0) + 1
        return msgs

    @property
    def decoders(self) -> Mapping[Addr, Codec]:
        """The answered senders' decoding codecs (a live, read-only view)."""
        return self.peer_decoders.codecs

    def _admit(self, peer: Addr, now: float) -> None:
        self.expire(now)
        while len(self.heard_s) >= self.max_peers > 0:
            # one-shot senders go first (oldest first), so that a flood of new addresses
            # churns through their slots and leaves the established clients alone
            victim = min(self.heard_s, key=lambda p: (self.heard_n.get(p, 0) > 1, self.heard_s[p]))
            self._forget(victim)
            self.evicted += 1
        if self.max_peers > 0:
            self.peer_decoders.admit(peer)  # keeps the codec that decoded this datagram
            self.heard_s[peer] = now

    def _forget(self, peer: Addr) -> None:
        self.heard_s.pop(peer, None)
        self.heard_n.pop(peer, None)
        self.peer_decoders.forget(peer)

    def expire(self, now: float) -> None:
        """Forget the senders silent for ``timeout_s``."""
        self.next_expiry_s = now + min(1.0, self.timeout_s / 4)
        limit = now - self.timeout_s
        for peer in [p for p, t in self.heard_s.items() if t < limit]:
            self._forget(peer)
            self.expired += 1


class VehicleSocket:
    """One bound UDP socket serving one vehicle (or all of them on a shared port): it reads
    what its peers send, decodes it through its :class:`PeerTable`, hands the messages to the
    swarm, and encodes and sends what the vehicles queued.

    (Named apart from :class:`mavswarm.mavlink.transport.Endpoint`, a parsed connection
    string.)"""

    def __init__(
        self,
        swarm: Swarm,
        indices: list[int],
        destinations: list[Addr],
        max_datagram: int,
        max_peers: int = 8,
        peer_timeout_s: float = 10.0,
        max_reads: int = 256,
    ) -> None:
        self.sw = swarm
        self.indices = indices
        self.destinations: list[Addr] = list(dict.fromkeys(destinations))
        self.max_datagram = max_datagram
        self.max_reads = max_reads
        sysid = swarm.vehicles[indices[0]].system_id
        self.codec = Codec(sysid, COMPONENT_ID)
        self.table = PeerTable(sysid, max_peers, peer_timeout_s)
        self.sock: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.local: Addr | None = None
        self.rx_datagrams = 0
        self.tx_datagrams = 0
        self.send_errors = 0
        self.tx_dropped = 0

    # the table's state under the names the socket always had
    @property
    def heard_s(self) -> dict[Addr, float]:
        return self.table.heard_s

    @property
    def decoders(self) -> Mapping[Addr, Codec]:
        return self.table.decoders

    @property
    def peers_expired(self) -> int:
        return self.table.expired

    @property
    def peers_evicted(self) -> int:
        return self.table.evicted

    def open(self, host: str, port: int) -> None:
        """Bind ``host:port`` (0: an ephemeral port) and start reading on the running loop."""
        family, _, _, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            sock.bind(addr)
        except OSError:
            sock.close()
            raise
        self.sock = sock
        self.local = sock.getsockname()[:2]
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(sock.fileno(), self._readable)

    def close(self) -> None:
        if self.sock is None:
            return
        if self._loop is not None and not self._loop.is_closed():
            self._loop.remove_reader(self.sock.fileno())
        self.sock.close()
        self.sock = None

    def _readable(self) -> None:
        sock = self.sock
        for _ in range(self.max_reads):
            if sock is None:
                return
            try:
                data, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # e.g. ICMP port unreachable reported on this socket
                self.error_received(exc)
                continue
            self.datagram_received(data, addr)

    @property
    def peers(self) -> list[Addr]:
        """Where this socket sends: its destinations, then the senders it answers."""
        return self.destinations + [p for p in self.heard_s if p not in self.destinations]

    def datagram_received(self, data: bytes, addr: Any) -> None:
        peer: Addr = (addr[0], addr[1])
        self.rx_datagrams += 1
        try:
            msgs = self.table.decode(peer, data, time.monotonic())
        except Exception as exc:  # the codec should not raise; if it does, drop the datagram
            log.warning(
                "udp %s: undecodable datagram from %s:%d dropped (%s: %s)",
                self.local,
                peer[0],
                peer[1],
                type(exc).__name__,
                exc,
            )
            return
        if not msgs:
            return
        sw = self.sw
        for msg in msgs:
            for i in self.indices:
                sw.handle(i, msg)  # contains its own faults (Swarm.handle)
        self.flush()

    def error_received(self, exc: Exception) -> None:
        self.send_errors += 1  # ICMP port unreachable for a destination nobody listens on

    def flush(self) -> None:
        """Encode and send everything the vehicles of this socket have queued."""
        if self.sock is None:
            return
        now = time.monotonic()
        if now >= self.table.next_expiry_s:
            self.table.expire(now)
        sw = self.sw
        chunks: list[bytes] = []
        size = 0
        encode = self.codec.encode_frame
        max_datagram = self.max_datagram
        for i in self.indices:
            if not sw.has_queued(i):  # nothing queued (most vehicles at most steps)
                continue
            msgs = sw.drain(i)
            n_autopilot = len(msgs)
            if sw.cameras:  # then the camera's, as component 100 (sim.camera)
                msgs += sw.drain_camera(i)
            if not msgs:
                continue
            v = sw.vehicles[i]
            sysid = v.system_id
            for k, m in enumerate(msgs):
                compid = COMPONENT_ID if k < n_autopilot else CAMERA_COMPONENT_ID
                try:
                    buf = encode(m, src_system=sysid, src_component=compid)
                except Exception as exc:  # drop this message only
                    sw.fault(v, f"encoding {m.get_type()}", exc)
                    continue
                if size + len(buf) > max_datagram and chunks:
                    self._send(b"".join(chunks))
                    chunks, size = [], 0
                chunks.append(buf)
                size += len(buf)
        if chunks:
            self._send(b"".join(chunks))

    def _send(self, data: bytes) -> None:
        sock = self.sock
        assert sock is not None
        peers = self.destinations if not self.heard_s else self.peers
        for peer in peers:
            try:
                sock.sendto(data, peer)
            except (BlockingIOError, InterruptedError):
                self.tx_dropped += 1  # the socket buffer is full: UDP drops it
                continue
            except OSError as exc:
                self.error_received(exc)
                continue
            self.tx_datagrams += 1


class SimServer:
    """Binds the vehicles' sockets and runs the simulation loop until :meth:`stop`."""

    def __init__(self, swarm: Swarm, ports: PortConfig) -> None:
        self.sw = swarm
        self.ports = ports
        self.sockets: list[VehicleSocket] = []
        self._stop = asyncio.Event()
        self.wall_start_s = 0.0
        self.cpu_start_s = 0.0
        self.warnings: list[str] = []

    async def start(self) -> None:
        pc = self.ports
        groups: list[tuple[list[int], int, list[Addr]]] = []
        if pc.shared_port is not None:
            dests = []
            if pc.gcs_port:
                dests.append((pc.target_host, pc.gcs_port))
            if pc.api_base:
                dests.append((pc.target_host, pc.api_base))
            groups.append((list(range(self.sw.n)), pc.shared_port, dests))
        else:
            local_ports = {pc.local_base + i for i in range(self.sw.n)} if pc.local_base else set()
            skipped = []
            for i in range(self.sw.n):
                dests = []
                if pc.api_base:
                    api = pc.api_base + i
                    if api == pc.gcs_port or api in local_ports:
                        # e.g. vehicle 11 with the defaults: 14540 + 10 is the GCS port
                        skipped.append(self.sw.vehicles[i].system_id)
                    else:
                        dests.append((pc.target_host, api))
                if pc.gcs_port:
                    dests.append((pc.target_host, pc.gcs_port))
                groups.append(([i], pc.local_base + i if pc.local_base else 0, dests))
            if skipped:
                self.warnings.append(
                    f"no API link for system(s) {skipped}: api-port-base + i would hit the GCS "
                    "port or a vehicle's own port (use --api-port-base or --shared-port)"
                )
        for indices, port, dests in groups:
            ep = VehicleSocket(
                self.sw, indices, dests, pc.max_datagram, pc.max_peers, pc.peer_timeout_s
            )
            try:
                ep.open(pc.bind_host, port)
            except OSError:
                self.close()
                raise
            self.sockets.append(ep)

    def describe(self) -> list[str]:
        """One line per socket: who binds where and sends where."""
        lines = []
        for ep in self.sockets:
            ids = ", ".join(
                f"{self.sw.vehicles[i].system_id} ({self.sw.vehicles[i].p.name})"
                for i in ep.indices
            )
            dests = ", ".join(f"{h}:{p}" for h, p in ep.peers) or "(replies only)"
            local = f"{ep.local[0]}:{ep.local[1]}" if ep.local else "?"
            lines.append(f"system {ids}: udp {local} -> {dests}")
        return lines

    def stop(self) -> None:
        self._stop.set()

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    async def run(self, duration_s: float | None = None) -> None:
        """Step the swarm in pace with the wall clock until stopped (or ``duration_s`` of
        simulated time has passed)."""
        _freeze_gc(+1)
        try:
            await self._run(duration_s)
        finally:
            _freeze_gc(-1)

    async def _run(self, duration_s: float | None) -> None:
        sw = self.sw
        clock = sw.clock
        pacer = Pacer(clock)
        self.wall_start_s = time.monotonic()
        self.cpu_start_s = time.process_time()
        end_steps = (clock.steps + round(duration_s / clock.dt_s)) if duration_s else None
        unpaced = math.isinf(clock.speedup)
        # unpaced: at least a few steps per turn of the event loop, more while the turn has
        # taken less than WAKE_S of wall time (a fast small swarm: fewer turns, same latency)
        batch = 2 * sw.cfg.control_every if unpaced else 0
        step = sw.step
        while not self._stop.is_set():
            n = batch or pacer.steps_due()
            t0 = time.monotonic()
            done = 0
            while done < n:
                step()
                done += 1
                if end_steps is not None and clock.steps >= end_steps:
                    self._stop.set()
                    break
                if unpaced and done == n and n < MAX_BATCH and time.monotonic() - t0 < WAKE_S:
                    n += batch
            if done:
                queued = sw.has_queued
                for ep in self.sockets:
                    if any(queued(i) for i in ep.indices):  # most sockets, most steps: nothing
                        ep.flush()
            if unpaced:
                await asyncio.sleep(0)
            else:
                # at a high speedup the next step is due within microseconds: wait a little
                # longer and run the steps due by then in one turn of the loop
                sleep_s = pacer.sleep_s()
                await asyncio.sleep(WAKE_S if 0.0 < sleep_s < WAKE_S else sleep_s)

    def close(self) -> None:
        """Close the sockets; the socket objects (and their counters, for :meth:`stats`)
        stay."""
        for ep in self.sockets:
            ep.close()

    def stats(self) -> dict[str, float]:
        wall = max(time.monotonic() - self.wall_start_s, 1e-9)
        cpu = time.process_time() - self.cpu_start_s
        return {
            "sim_time_s": self.sw.clock.now_s,
            "wall_s": wall,
            "real_time_factor": self.sw.clock.now_s / wall,
            "cpu_fraction": cpu / wall,
            "tx_datagrams": float(sum(ep.tx_datagrams for ep in self.sockets)),
            "rx_datagrams": float(sum(ep.rx_datagrams for ep in self.sockets)),
        }
