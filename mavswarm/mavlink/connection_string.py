"""Connection strings: which transport a pymavlink- or MAVSDK-style string names.

References: pymavlink's ``mavutil.mavlink_connection`` strings (``udpin:HOST:PORT``,
``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``) and MAVSDK's URLs
(``udpin://HOST:PORT``, ``udpout://HOST:PORT``, ``tcpin://HOST:PORT``, ``tcpout://HOST:PORT``,
``serial:///dev/ttyUSB0:57600``, and the legacy ``udp://[HOST]:PORT`` = listen,
``tcp://HOST:PORT`` = connect).

=====================  =====================================================================
``udpin:HOST:PORT``    bind and listen; every address that sent us a datagram becomes a peer;
                       ``send(data)`` goes to every peer (``send(data, peer)`` to one)
``udpout:HOST:PORT``   send to HOST:PORT from an ephemeral port; replies are accepted
``tcp:HOST:PORT``      connect to a TCP server
``tcpin:HOST:PORT``    listen for TCP clients; each client is a peer
``serial:DEV:BAUD``    a serial port (pyserial, POSIX; BAUD defaults to 57600); one peer
=====================  =====================================================================

Errors are :class:`~mavswarm.mavlink.errors.ConnectionStringError` (an ``InputError`` naming
the string and the problem). :mod:`mavswarm.mavlink.transport` opens what they name and
re-exports these names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from mavswarm.mavlink.errors import ConnectionStringError

Kind = Literal["udpin", "udpout", "tcp", "tcpin", "serial"]
KINDS: tuple[Kind, ...] = ("udpin", "udpout", "tcp", "tcpin", "serial")
DEFAULT_BAUD = 57600

# scheme -> kind, for "kind:..." (pymavlink) and "scheme://..." (MAVSDK) forms
_PLAIN: dict[str, Kind] = {
    "udpin": "udpin",
    "udp": "udpin",
    "udpout": "udpout",
    "udpbcast": "udpout",
    "tcp": "tcp",
    "tcpout": "tcp",
    "tcpin": "tcpin",
    "serial": "serial",
}
_URL: dict[str, Kind] = {
    "udpin": "udpin",
    "udp": "udpin",
    "udpout": "udpout",
    "tcp": "tcp",
    "tcpout": "tcp",
    "tcpin": "tcpin",
    "serial": "serial",
}
_LISTENING = ("udpin", "tcpin")


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection string."""

    kind: Kind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.device}:{self.baud}"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.kind}:{host}:{self.port}"


def parse_connection_string(url: str) -> Endpoint:
    """Parse a pymavlink- or MAVSDK-style connection string; raises ConnectionStringError."""
    if not isinstance(url, str) or not url.strip():
        raise ConnectionStringError(str(url), "empty connection string")
    text = url.strip()
    if "://" in text:
        scheme, rest = text.split("://", 1)
        kind = _URL.get(scheme.lower())
        if kind is None:
            raise ConnectionStringError(
                url,
                f"unknown scheme {scheme!r}://; expected one of "
                + ", ".join(f"{s}://" for s in _URL),
            )
    elif text.startswith("/") or text.upper().startswith("COM"):
        kind, rest = "serial", text  # a bare device path, as pymavlink accepts
    else:
        scheme, sep, rest = text.partition(":")
        kind = _PLAIN.get(scheme.lower()) if sep else None
        if kind is None:
            raise ConnectionStringError(
                url,
                f"unknown kind {scheme!r}; expected KIND:... with KIND one of "
                + ", ".join(KINDS)
                + " (or MAVSDK's udpin://, udpout://, tcpin://, tcpout://, "
                "serial://)",
            )
    if kind == "serial":
        return _parse_serial(url, rest)
    host, port = _split_host_port(url, rest)
    if not host:
        if kind in _LISTENING:
            host = "0.0.0.0"
        else:
            raise ConnectionStringError(url, f"{kind} needs a host to send to (HOST:PORT)")
    if port == 0 and kind not in _LISTENING:
        raise ConnectionStringError(url, f"{kind} needs a port 1..65535, got 0")
    return Endpoint(kind, host=host, port=port)


def _split_host_port(url: str, rest: str) -> tuple[str, int]:
    if rest.startswith("["):  # [IPv6]:port
        host, sep, port_text = rest[1:].partition("]:")
        if not sep:
            raise ConnectionStringError(url, "expected [IPV6]:PORT")
    else:
        host, sep, port_text = rest.rpartition(":")
        if not sep:
            raise ConnectionStringError(url, f"expected HOST:PORT, got {rest!r}")
    if "/" in port_text or "?" in port_text:
        raise ConnectionStringError(url, f"unexpected path or query after the port: {port_text!r}")
    try:
        port = int(port_text)
    except ValueError:
        raise ConnectionStringError(url, f"port {port_text!r} is not an integer") from None
    if not 0 <= port <= 65535:
        raise ConnectionStringError(url, f"port {port} out of range 0..65535")
    return host, port


def _parse_serial(url: str, rest: str) -> Endpoint:
    # DEVICE[:BAUD] or DEVICE[,BAUD]; a device may contain ':' only on exotic systems
    device, baud_text = rest, ""
    for sep in (",", ":"):
        head, found, tail = rest.rpartition(sep)
        if found and tail.isdigit():
            device, baud_text = head, tail
            break
        if found and sep == ",":
            raise ConnectionStringError(url, f"baud rate {tail!r} is not an integer")
    if not device:
        raise ConnectionStringError(url, "serial needs a device (serial:/dev/ttyUSB0:57600)")
    baud = int(baud_text) if baud_text else DEFAULT_BAUD
    if baud <= 0:
        raise ConnectionStringError(url, f"baud rate must be > 0, got {baud}")
    return Endpoint("serial", device=device, baud=baud)
