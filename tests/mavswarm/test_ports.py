"""Free loopback ports drawn below the kernel's ephemeral range (``mavswarm.ports``)."""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Any

import pytest

from mavswarm import ports


def test_ports_are_distinct_bindable_and_below_the_ephemeral_range() -> None:
    got = ports.free_udp_ports(64)
    assert len(set(got)) == 64
    low = ports.ephemeral_low()
    assert all(ports.LOW_PORT <= p < low for p in got)
    assert not any(14540 <= p <= 14600 or p == 18570 for p in got)
    socks = []
    try:
        for p in got:  # every one can be bound, here and now
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind((ports.LOOPBACK, p))
    finally:
        for s in socks:
            s.close()


def test_a_block_is_contiguous_and_free() -> None:
    base = ports.free_port_block(6)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(6)]
    try:
        for k, s in enumerate(socks):
            s.bind((ports.LOOPBACK, base + k))
    finally:
        for s in socks:
            s.close()


def test_a_tcp_port_can_listen() -> None:
    port = ports.free_tcp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((ports.LOOPBACK, port))
        s.listen()


class _Scripted:
    """Stands in for the module's random source: the given numbers, then the fallback."""

    def __init__(self, seq: list[int], fallback: int) -> None:
        self.seq = list(seq)
        self.fallback = fallback

    def randrange(self, _a: int, _b: int) -> int:
        return self.seq.pop(0) if self.seq else self.fallback


def test_a_port_in_use_is_skipped(monkeypatch: pytest.MonkeyPatch) -> None:
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind((ports.LOOPBACK, ports.free_udp_port()))
    try:
        taken = busy.getsockname()[1]
        other = ports.free_udp_port()
        ports._handed.remove(other)  # let it be drawn once more
        monkeypatch.setattr(ports, "_rng", _Scripted([taken, 14550], other))
        assert ports.free_udp_port() == other
    finally:
        busy.close()


def test_a_port_handed_out_is_not_handed_out_again(monkeypatch: pytest.MonkeyPatch) -> None:
    first = ports.free_udp_port()  # not bound by anyone yet: only the record keeps it apart
    second = ports.free_udp_port()
    ports._handed.remove(second)
    monkeypatch.setattr(ports, "_rng", _Scripted([first, first], second))
    assert ports.free_udp_port() == second


def test_nothing_free_is_an_error_that_names_the_range(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ports, "_bindable", lambda *_a: False)
    with pytest.raises(ports.NoFreePortError, match="no block of 3 free ports in 20000-"):
        ports.free_port_block(3)
    with pytest.raises(ValueError, match="n must be at least 1"):
        ports.free_port_block(0)


@pytest.mark.parametrize(
    ("text", "low"), [("40000\t60999\n", 40000), ("", 32768), ("1024 65535", 32768)]
)
def test_the_ephemeral_range_is_read_from_the_kernel(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, text: str, low: int
) -> None:
    f = tmp_path / "ip_local_port_range"
    f.write_text(text)
    monkeypatch.setattr(ports, "EPHEMERAL_RANGE_FILE", f)
    assert ports.ephemeral_low() == low
    monkeypatch.setattr(ports, "EPHEMERAL_RANGE_FILE", tmp_path / "missing")
    assert ports.ephemeral_low() == 32768


def test_the_stub_helpers_use_it() -> None:
    from tests.sim import sim_helpers

    got: Any = sim_helpers.free_udp_ports(3)
    assert all(ports.LOW_PORT <= p < ports.ephemeral_low() for p in got)
