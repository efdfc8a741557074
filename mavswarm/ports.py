"""Free loopback ports that no other socket's ``bind(port 0)`` can take before they are used.

The usual idiom, bind to port 0, read the number, close, hand it on, has a race: the number
comes from the kernel's ephemeral range (``/proc/sys/net/ipv4/ip_local_port_range``, 32768-60999
on Linux), and between the close and the moment the intended owner binds it, any socket that
binds port 0, in this process (the stub's own vehicle sockets) or another, may be given the same
number. A test then fails with ``EADDRINUSE`` once in a few thousand starts.

The ports here are drawn at random from *below* the ephemeral range, where the kernel never
hands out a port on its own, and checked by binding them. Only a program that asks for that
exact number can still collide, and two runs drawing at random rarely pick the same one; within
one process a port once handed out is not handed out again (for the next 4096 draws), so two
ports chosen for the same test, one not yet bound, never coincide. The
MAVLink defaults (14540-14600, 18570) are left out, so a real SITL or ground station on the same
machine is never disturbed.
"""

from __future__ import annotations

import random
import socket
import threading
from collections import deque
from pathlib import Path

LOOPBACK = "127.0.0.1"
LOW_PORT = 20000
EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
_RESERVED = (range(14540, 14601), range(18570, 18571))
_rng = random.SystemRandom()
_handed: deque[int] = deque(maxlen=4096)
_lock = threading.Lock()


class NoFreePortError(OSError):
    """No free port (or block of ports) was found below the ephemeral range."""


def ephemeral_low() -> int:
    """The first port the kernel hands out for ``bind(port 0)`` (32768 where it cannot be read:
    the Linux default, below macOS's and Windows' 49152)."""
    try:
        low = int(EPHEMERAL_RANGE_FILE.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768
    return low if low > LOW_PORT + 1000 else 32768


def _reserved(port: int) -> bool:
    return any(port in r for r in _RESERVED)


def _bindable(kind: socket.SocketKind, ports: range, host: str) -> bool:
    socks: list[socket.socket] = []
    try:
        for port in ports:
            s = socket.socket(socket.AF_INET, kind)
            socks.append(s)
            s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


def free_port_block(
    n: int = 1, *, kind: socket.SocketKind = socket.SOCK_DGRAM, host: str = LOOPBACK
) -> int:
    """A base port with ``base .. base + n - 1`` all free for ``kind`` on ``host``."""
    if n < 1:
        raise ValueError(f"free_port_block: n must be at least 1, got {n}")
    high = ephemeral_low() - n
    for _ in range(200):
        base = _rng.randrange(LOW_PORT, high)
        block = range(base, base + n)
        with _lock:
            if any(_reserved(p) or p in _handed for p in block):
                continue
            if _bindable(kind, block, host):
                _handed.extend(block)
                return base
    raise NoFreePortError(f"no block of {n} free ports in {LOW_PORT}-{ephemeral_low() - 1}")


def free_udp_ports(n: int = 1, *, host: str = LOOPBACK) -> list[int]:
    """``n`` distinct free UDP ports (not necessarily contiguous)."""
    return [free_port_block(1, host=host) for _ in range(n)]


def free_udp_port(*, host: str = LOOPBACK) -> int:
    """One free UDP port."""
    return free_port_block(1, host=host)


def free_tcp_port(*, host: str = LOOPBACK) -> int:
    """One free TCP port (for a test broker's listener)."""
    return free_port_block(1, kind=socket.SOCK_STREAM, host=host)
