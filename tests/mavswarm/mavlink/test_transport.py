"""Transports: connection strings, UDP/TCP over loopback, serial over a pty pair, seeded loss."""

from __future__ import annotations

import asyncio
import os
import sys

import pytest

from mavswarm.errors import InputError
from mavswarm.mavlink.errors import ConnectionStringError, TransportClosed, TransportError
from mavswarm.mavlink.transport import (
    DEFAULT_BAUD,
    Endpoint,
    LossConfig,
    open_transport,
    parse_connection_string,
)


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("udpin:0.0.0.0:14550", Endpoint("udpin", "0.0.0.0", 14550)),
        ("udp:127.0.0.1:14550", Endpoint("udpin", "127.0.0.1", 14550)),
        ("udpout:10.0.0.2:14550", Endpoint("udpout", "10.0.0.2", 14550)),
        ("tcp:127.0.0.1:5760", Endpoint("tcp", "127.0.0.1", 5760)),
        ("tcpin:0.0.0.0:5760", Endpoint("tcpin", "0.0.0.0", 5760)),
        ("tcpin::5760", Endpoint("tcpin", "0.0.0.0", 5760)),
        ("serial:/dev/ttyUSB0:921600", Endpoint("serial", device="/dev/ttyUSB0", baud=921600)),
        ("serial:/dev/ttyUSB0", Endpoint("serial", device="/dev/ttyUSB0", baud=DEFAULT_BAUD)),
        ("/dev/ttyACM0,115200", Endpoint("serial", device="/dev/ttyACM0", baud=115200)),
        ("udpin://0.0.0.0:14540", Endpoint("udpin", "0.0.0.0", 14540)),
        ("udp://:14540", Endpoint("udpin", "0.0.0.0", 14540)),
        ("udpout://192.168.1.12:14550", Endpoint("udpout", "192.168.1.12", 14550)),
        ("tcpout://127.0.0.1:5760", Endpoint("tcp", "127.0.0.1", 5760)),
        ("tcp://127.0.0.1:5760", Endpoint("tcp", "127.0.0.1", 5760)),
        ("tcpin://0.0.0.0:5760", Endpoint("tcpin", "0.0.0.0", 5760)),
        ("serial:///dev/ttyACM0:57600", Endpoint("serial", device="/dev/ttyACM0", baud=57600)),
        ("udpin:[::1]:14550", Endpoint("udpin", "::1", 14550)),
        ("  udpin:127.0.0.1:0 ", Endpoint("udpin", "127.0.0.1", 0)),
    ],
)
def test_parse_connection_strings(url: str, expected: Endpoint) -> None:
    assert parse_connection_string(url) == expected


@pytest.mark.parametrize(
    ("url", "problem"),
    [
        ("", "empty"),
        ("udpx:1.2.3.4:5", "unknown kind 'udpx'"),
        ("ftp://host:21", "unknown scheme"),
        ("udpin:127.0.0.1", "HOST:PORT"),
        ("udpin:127.0.0.1:abc", "not an integer"),
        ("udpout:127.0.0.1:70000", "out of range"),
        ("udpout::14550", "needs a host"),
        ("tcp:127.0.0.1:0", "needs a port"),
        ("serial:/dev/ttyUSB0,fast", "baud rate 'fast'"),
        ("serial:", "needs a device"),
        ("udpin://0.0.0.0:14540/path", "unexpected path"),
    ],
)
def test_bad_connection_strings_name_the_problem(url: str, problem: str) -> None:
    with pytest.raises(ConnectionStringError, match=problem) as info:
        parse_connection_string(url)
    assert isinstance(info.value, InputError)
    assert info.value.url == url


def test_endpoint_str_round_trips() -> None:
    for url in (
        "udpin:0.0.0.0:14550",
        "tcp:127.0.0.1:5760",
        "serial:/dev/ttyS0:57600",
        "udpout:[::1]:9",
    ):
        assert str(parse_connection_string(url)) == url


async def test_udpin_learns_peers_and_answers_each() -> None:
    server = await open_transport("udpin:127.0.0.1:0")
    addr = server.local_address
    assert addr is not None
    a = await open_transport(f"udpout:127.0.0.1:{addr[1]}")
    b = await open_transport(f"udpout:localhost:{addr[1]}")
    try:
        server.send(b"nobody yet")
        assert server.stats.no_peer == 1
        a.send(b"from a")
        data, peer_a = await asyncio.wait_for(server.recv_from(), 5)
        assert data == b"from a"
        b.send(b"from b")
        data, peer_b = await asyncio.wait_for(server.recv_from(), 5)
        assert data == b"from b"
        assert server.peers == [peer_a, peer_b]
        server.send(b"to all")
        assert await asyncio.wait_for(a.recv(), 5) == b"to all"
        assert await asyncio.wait_for(b.recv(), 5) == b"to all"
        server.send(b"only b", peer_b)
        assert await asyncio.wait_for(b.recv(), 5) == b"only b"
        await asyncio.sleep(0.05)
        assert a.recv_nowait() == []
        assert server.stats.packets_out == 3
    finally:
        for t in (server, a, b):
            t.close()


async def test_close_wakes_receivers_and_send_after_close_raises() -> None:
    t = await open_transport("udpin:127.0.0.1:0")
    waiter = asyncio.ensure_future(t.recv())
    await asyncio.sleep(0)
    t.close()
    with pytest.raises(TransportClosed):
        await asyncio.wait_for(waiter, 5)
    with pytest.raises(TransportClosed):
        await t.recv()
    with pytest.raises(TransportClosed):
        t.send(b"x")


async def test_bind_failure_is_a_transport_error() -> None:
    first = await open_transport("udpin:127.0.0.1:0")
    try:
        addr = first.local_address
        assert addr is not None
        with pytest.raises(TransportError, match="cannot open"):
            await open_transport(f"udpin:127.0.0.1:{addr[1]}")
    finally:
        first.close()


async def test_tcpin_and_tcp() -> None:
    server = await open_transport("tcpin:127.0.0.1:0")
    addr = server.local_address
    assert addr is not None
    c1 = await open_transport(f"tcp:127.0.0.1:{addr[1]}")
    c2 = await open_transport(f"tcpout://127.0.0.1:{addr[1]}")
    try:
        c1.send(b"hello ")
        c1.send(b"world")
        got = b""
        while len(got) < 11:
            data, peer1 = await asyncio.wait_for(server.recv_from(), 5)
            got += data
        assert got == b"hello world"
        c2.send(b"two")
        data, peer2 = await asyncio.wait_for(server.recv_from(), 5)
        assert data == b"two"
        assert peer1 != peer2
        assert sorted(map(str, server.peers)) == sorted(map(str, [peer1, peer2]))
        server.send(b"both")
        assert await asyncio.wait_for(c1.recv(), 5) == b"both"
        assert await asyncio.wait_for(c2.recv(), 5) == b"both"
        server.close()
        with pytest.raises(TransportClosed):
            await asyncio.wait_for(c1.recv(), 5)
    finally:
        for t in (server, c1, c2):
            t.close()


async def test_tcp_connect_refused() -> None:
    probe = await open_transport("tcpin:127.0.0.1:0")
    addr = probe.local_address
    assert addr is not None
    probe.close()
    await asyncio.sleep(0.01)
    with pytest.raises(TransportError, match="cannot open TCP"):
        await open_transport(f"tcp:127.0.0.1:{addr[1]}")


@pytest.mark.skipif(sys.platform == "win32", reason="pty pairs are POSIX")
async def test_serial_over_a_pty_pair() -> None:
    master, slave = os.openpty()
    name = os.ttyname(slave)
    t = await open_transport(f"serial:{name}:115200")
    try:
        os.write(master, b"\xfd\x09abc")
        got = b""
        while len(got) < 5:
            got += await asyncio.wait_for(t.recv(), 5)
        assert got == b"\xfd\x09abc"
        t.send(b"reply" * 100)
        out = b""
        loop = asyncio.get_running_loop()
        while len(out) < 500:
            out += await loop.run_in_executor(None, os.read, master, 1024)
        assert out == b"reply" * 100
        assert t.peers == [name]
    finally:
        t.close()
        os.close(master)
        os.close(slave)


async def test_serial_missing_device_is_a_transport_error() -> None:
    with pytest.raises(TransportError, match="cannot open serial"):
        await open_transport("serial:/dev/does-not-exist-mavswarm:57600")


async def test_seeded_loss_both_directions_is_reproducible() -> None:
    async def run(seed: int) -> tuple[int, int, int]:
        server = await open_transport("udpin:127.0.0.1:0", loss=LossConfig(0.3, seed=seed))
        addr = server.local_address
        assert addr is not None
        client = await open_transport(f"udpout:127.0.0.1:{addr[1]}")
        try:
            for i in range(200):
                client.send(i.to_bytes(2, "little"))
            received = 0
            for _ in range(500):  # until every datagram arrived or was dropped (<= 5 s)
                received += len(server.recv_nowait())
                if received + server.stats.dropped_in == 200:
                    break
                await asyncio.sleep(0.01)
            for _ in range(200):
                server.send(b"x")
            return received, server.stats.dropped_in, server.stats.dropped_out
        finally:
            server.close()
            client.close()

    first = await run(7)
    assert first == await run(7)
    received, dropped_in, dropped_out = first
    assert received + dropped_in == 200
    assert 30 < dropped_in < 90
    assert 30 < dropped_out < 90
    with pytest.raises(ValueError, match="drop_rate"):
        LossConfig(1.0)
