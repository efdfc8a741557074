"""Thin asyncio transports for MAVLink bytes, opened from connection strings.

The connection strings (pymavlink and MAVSDK forms) and what each opens are listed in
:mod:`mavswarm.mavlink.connection_string`.

A transport moves bytes only (no MAVLink knowledge): ``send(data, peer=None)``,
``await recv()`` / ``await recv_from() -> (data, peer)``, ``close()``. Stream transports (TCP,
serial) deliver chunks that a :class:`~mavswarm.mavlink.codec.Codec` reassembles; keep one
decoding codec per peer. Optional seeded packet loss (:class:`LossConfig`) is applied in both
directions, for tests and benchmarks.

The strings are parsed in :mod:`mavswarm.mavlink.connection_string` (``Endpoint``,
``parse_connection_string``, ``KINDS``, ``DEFAULT_BAUD``, ``Kind``, all importable from here).
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import os
import random
import socket
from collections.abc import Hashable
from dataclasses import asdict, dataclass
from typing import Any

from mavswarm.mavlink.connection_string import (
    DEFAULT_BAUD,
    KINDS,
    Endpoint,
    Kind,
    parse_connection_string,
)
from mavswarm.mavlink.errors import TransportClosed, TransportError

Peer = Hashable


@dataclass(frozen=True)
class LossConfig:
    """Seeded random packet loss, applied independently to each packet in each direction."""

    drop_rate: float
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.drop_rate < 1.0:
            raise ValueError(f"drop_rate must be in [0, 1), got {self.drop_rate}")


@dataclass
class TransportStats:
    packets_in: int = 0
    bytes_in: int = 0
    packets_out: int = 0
    bytes_out: int = 0
    dropped_in: int = 0  # by the loss model
    dropped_out: int = 0  # by the loss model
    overflow: int = 0  # received while the queue was full
    no_peer: int = 0  # send() with nobody to send to yet
    errors: int = 0  # OS-level send/receive errors (e.g. ICMP port unreachable)

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class Transport(abc.ABC):
    """Bytes in, bytes out, over one socket or port, to one or more peers.

    ``datagram`` is True when each received chunk is one whole datagram (UDP): decode it with
    :meth:`Codec.decode_datagram`; stream transports deliver arbitrary chunks.
    """

    datagram: bool = False

    def __init__(self, endpoint: Endpoint, *, loss: LossConfig | None, queue_size: int) -> None:
        self.endpoint = endpoint
        self.stats = TransportStats()
        self._loss = loss
        self._rng_in = random.Random(loss.seed * 2 + 1) if loss else None
        self._rng_out = random.Random(loss.seed * 2) if loss else None
        self._queue: asyncio.Queue[tuple[bytes, Peer] | None] = asyncio.Queue(queue_size)
        self._peers: dict[Peer, None] = {}
        self._closed = False

    # -- receiving side, called by protocols ---------------------------------------------------

    def _deliver(self, data: bytes, peer: Peer) -> None:
        if self._closed:
            return
        if (
            self._rng_in is not None
            and self._loss is not None
            and (self._rng_in.random() < self._loss.drop_rate)
        ):
            self.stats.dropped_in += 1
            return
        self.stats.packets_in += 1
        self.stats.bytes_in += len(data)
        try:
            self._queue.put_nowait((data, peer))
        except asyncio.QueueFull:
            self.stats.overflow += 1

    def _drop_out(self) -> bool:
        if (
            self._rng_out is not None
            and self._loss is not None
            and (self._rng_out.random() < self._loss.drop_rate)
        ):
            self.stats.dropped_out += 1
            return True
        return False

    def _count_out(self, n: int) -> None:
        self.stats.packets_out += 1
        self.stats.bytes_out += n

    def _mark_closed(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._queue.put_nowait(None)  # wakes pending recv calls
            except asyncio.QueueFull:  # make room for the wake-up sentinel
                self._queue.get_nowait()
                self._queue.put_nowait(None)

    # -- public API ----------------------------------------------------------------------------

    @property
    def peers(self) -> list[Peer]:
        """Everyone we can send to (udpin: every address heard from so far)."""
        return list(self._peers)

    @property
    def closed(self) -> bool:
        return self._closed

    @abc.abstractmethod
    def send(self, data: bytes, peer: Peer | None = None) -> None:
        """Send to ``peer``, or to every peer when None. Never blocks; never raises for a
        datagram that cannot be delivered (counted in ``stats``)."""

    async def recv_from(self) -> tuple[bytes, Peer]:
        """The next received chunk and who sent it. Raises TransportClosed once closed."""
        if self._closed and self._queue.empty():
            raise TransportClosed(f"{self.endpoint}: closed")
        item = await self._queue.get()
        if item is None:
            self._queue.put_nowait(None)  # wake other waiters too
            raise TransportClosed(f"{self.endpoint}: closed")
        return item

    async def recv(self) -> bytes:
        data, _ = await self.recv_from()
        return data

    def recv_nowait(self) -> list[tuple[bytes, Peer]]:
        """Everything already received, without waiting."""
        out: list[tuple[bytes, Peer]] = []
        while not self._queue.empty():
            item = self._queue.get_nowait()
            if item is None:
                self._queue.put_nowait(None)
                break
            out.append(item)
        return out

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The bound (host, port) of socket transports (useful after binding port 0)."""
        return None

    @abc.abstractmethod
    def close(self) -> None:
        """Close at once; pending ``recv`` calls raise TransportClosed."""

    async def __aenter__(self) -> Transport:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()


# -- UDP -------------------------------------------------------------------------------------


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpTransport) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        self.owner._on_datagram(data, (addr[0], addr[1]))

    def error_received(self, exc: Exception) -> None:
        self.owner.stats.errors += 1

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner._mark_closed()


class UdpTransport(Transport):
    """``udpin`` (listen; peers learnt from who sends) or ``udpout`` (one fixed peer)."""

    datagram = True

    def __init__(self, endpoint: Endpoint, *, loss: LossConfig | None, queue_size: int) -> None:
        super().__init__(endpoint, loss=loss, queue_size=queue_size)
        self._sock: asyncio.DatagramTransport | None = None
        if endpoint.kind == "udpout":
            self._peers[(endpoint.host, endpoint.port)] = None

    async def _open(self) -> None:
        loop = asyncio.get_running_loop()
        ep = self.endpoint
        try:
            if ep.kind == "udpin":
                sock, _ = await loop.create_datagram_endpoint(
                    lambda: _Datagram(self), local_addr=(ep.host, ep.port)
                )
            else:
                infos = await loop.getaddrinfo(ep.host, ep.port, type=socket.SOCK_DGRAM)
                family, addr = infos[0][0], infos[0][4]
                self._peers = {(addr[0], addr[1]): None}  # numeric, resolved once
                sock, _ = await loop.create_datagram_endpoint(
                    lambda: _Datagram(self),
                    local_addr=("::" if family == socket.AF_INET6 else "0.0.0.0", 0),
                    allow_broadcast=ep.host.endswith(".255"),
                )
        except OSError as exc:
            raise TransportError(f"{ep}: cannot open UDP socket: {exc.strerror or exc}") from exc
        self._sock = sock

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.endpoint.kind == "udpin" and addr not in self._peers:
            self._peers[addr] = None
        self._deliver(data, addr)

    def send(self, data: bytes, peer: Peer | None = None) -> None:
        sock = self._sock
        if sock is None or self._closed:
            raise TransportClosed(f"{self.endpoint}: closed")
        targets: list[Any] = list(self._peers) if peer is None else [peer]
        if not targets:
            self.stats.no_peer += 1
            return
        for addr in targets:
            if self._drop_out():
                continue
            sock.sendto(data, addr)
            self._count_out(len(data))

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._sock is None:
            return None
        name = self._sock.get_extra_info("sockname")
        return (name[0], name[1])

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._mark_closed()


# -- TCP -------------------------------------------------------------------------------------


class _Stream(asyncio.Protocol):
    def __init__(self, owner: TcpTransport) -> None:
        self.owner = owner
        self.transport: asyncio.Transport | None = None
        self.peer: tuple[str, int] = ("", 0)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        name = transport.get_extra_info("peername")
        self.peer = (name[0], name[1])
        self.owner._on_connect(self)

    def data_received(self, data: bytes) -> None:
        self.owner._deliver(data, self.peer)

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner._on_disconnect(self)


class TcpTransport(Transport):
    """``tcp`` (client: one peer; the transport closes when the server goes) or ``tcpin``
    (server: every connected client is a peer)."""

    def __init__(self, endpoint: Endpoint, *, loss: LossConfig | None, queue_size: int) -> None:
        super().__init__(endpoint, loss=loss, queue_size=queue_size)
        self._conns: dict[Peer, _Stream] = {}
        self._server: asyncio.Server | None = None

    async def _open(self) -> None:
        loop = asyncio.get_running_loop()
        ep = self.endpoint
        try:
            if ep.kind == "tcpin":
                self._server = await loop.create_server(lambda: _Stream(self), ep.host, ep.port)
            else:
                await loop.create_connection(lambda: _Stream(self), ep.host, ep.port)
        except OSError as exc:
            raise TransportError(f"{ep}: cannot open TCP: {exc.strerror or exc}") from exc

    def _on_connect(self, conn: _Stream) -> None:
        self._conns[conn.peer] = conn
        self._peers[conn.peer] = None

    def _on_disconnect(self, conn: _Stream) -> None:
        self._conns.pop(conn.peer, None)
        self._peers.pop(conn.peer, None)
        if self.endpoint.kind == "tcp":
            self._mark_closed()

    def send(self, data: bytes, peer: Peer | None = None) -> None:
        if self._closed:
            raise TransportClosed(f"{self.endpoint}: closed")
        conns = (
            list(self._conns.values())
            if peer is None
            else [c for c in (self._conns.get(peer),) if c is not None]
        )
        if not conns:
            self.stats.no_peer += 1
            return
        for conn in conns:
            if self._drop_out() or conn.transport is None or conn.transport.is_closing():
                continue
            conn.transport.write(data)
            self._count_out(len(data))

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._server is not None and self._server.sockets:
            name = self._server.sockets[0].getsockname()
            return (name[0], name[1])
        for conn in self._conns.values():
            if conn.transport is not None:
                name = conn.transport.get_extra_info("sockname")
                return (name[0], name[1])
        return None

    def close(self) -> None:
        if self._server is not None:
            self._server.close()
        for conn in list(self._conns.values()):
            if conn.transport is not None:
                conn.transport.close()
        self._conns.clear()
        self._peers.clear()
        self._mark_closed()


# -- serial ----------------------------------------------------------------------------------


class SerialTransport(Transport):
    """A serial port through pyserial, read and written with the event loop's fd callbacks
    (POSIX only). The single peer is the device path."""

    def __init__(self, endpoint: Endpoint, *, loss: LossConfig | None, queue_size: int) -> None:
        super().__init__(endpoint, loss=loss, queue_size=queue_size)
        self._port: Any = None
        self._fd = -1
        self._pending = bytearray()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._peers[endpoint.device] = None

    async def _open(self) -> None:
        try:
            import serial  # pyserial
        except ImportError as exc:  # pragma: no cover - pyserial is a dependency
            raise TransportError(f"{self.endpoint}: pyserial is not installed") from exc
        ep = self.endpoint
        loop = asyncio.get_running_loop()

        def open_port() -> Any:
            return serial.Serial(ep.device, ep.baud, timeout=0, write_timeout=0)

        try:
            self._port = await loop.run_in_executor(None, open_port)
        except (OSError, ValueError, serial.SerialException) as exc:
            raise TransportError(f"{ep}: cannot open serial port: {exc}") from exc
        self._fd = self._port.fileno()
        os.set_blocking(self._fd, False)
        self._loop = loop
        loop.add_reader(self._fd, self._on_readable)

    def _on_readable(self) -> None:
        try:
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return
        except OSError:
            self.stats.errors += 1
            self.close()
            return
        if not data:  # the other side hung up
            self.close()
            return
        self._deliver(data, self.endpoint.device)

    def _on_writable(self) -> None:
        try:
            n = os.write(self._fd, self._pending)
        except BlockingIOError:
            return
        except OSError:
            self.stats.errors += 1
            self.close()
            return
        del self._pending[:n]
        if not self._pending and self._loop is not None:
            self._loop.remove_writer(self._fd)

    def send(self, data: bytes, peer: Peer | None = None) -> None:
        if self._closed or self._fd < 0:
            raise TransportClosed(f"{self.endpoint}: closed")
        if self._drop_out():
            return
        self._count_out(len(data))
        if self._pending:
            self._pending += data
            return
        try:
            n = os.write(self._fd, data)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            self.stats.errors += 1
            raise TransportError(f"{self.endpoint}: write failed: {exc}") from exc
        if n < len(data) and self._loop is not None:
            self._pending += data[n:]
            self._loop.add_writer(self._fd, self._on_writable)

    def close(self) -> None:
        if self._fd >= 0 and self._loop is not None:
            self._loop.remove_reader(self._fd)
            self._loop.remove_writer(self._fd)
        if self._port is not None:
            with contextlib.suppress(Exception):
                self._port.close()
            self._port = None
        self._fd = -1
        self._mark_closed()


async def open_transport(
    url: str | Endpoint, *, loss: LossConfig | None = None, queue_size: int = 65536
) -> Transport:
    """Open the transport a connection string names (see the module docstring)."""
    ep = url if isinstance(url, Endpoint) else parse_connection_string(url)
    t: UdpTransport | TcpTransport | SerialTransport
    if ep.kind in ("udpin", "udpout"):
        t = UdpTransport(ep, loss=loss, queue_size=queue_size)
    elif ep.kind in ("tcp", "tcpin"):
        t = TcpTransport(ep, loss=loss, queue_size=queue_size)
    else:
        t = SerialTransport(ep, loss=loss, queue_size=queue_size)
    await t._open()
    return t


__all__ = [
    "DEFAULT_BAUD",
    "KINDS",
    "Endpoint",
    "Kind",
    "LossConfig",
    "Peer",
    "SerialTransport",
    "TcpTransport",
    "Transport",
    "TransportStats",
    "UdpTransport",
    "open_transport",
    "parse_connection_string",
]
