"""MAVLink 2 message signing: configuration, timestamps and signature checks.

Reference: the MAVLink developer guide, "Message Signing"
(https://mavlink.io/en/guide/message_signing.html).
A signed frame carries a 13-byte trailer: ``link_id`` (1 byte), a 48-bit timestamp in units of
10 µs since 2015-01-01 00:00 UTC, and the first 6 bytes of
``SHA-256(secret_key + header + payload + crc + link_id + timestamp)``.

Rules implemented here (the guide's recommendations):

- The outgoing timestamp is monotonic per link: ``max(last + 1, clock())``, and it also never
  falls behind the newest timestamp accepted from a peer.
- An incoming frame is accepted when its signature matches and its timestamp is newer than the
  last one accepted on the same stream ``(link_id, src_system, src_component)``; a new stream is
  accepted when its timestamp is at most one minute behind our current timestamp (replay guard).

This module never does IO; :class:`SigningState` is the per-link mutable part used by
:class:`mavswarm.mavlink.codec.Codec`.
"""

from __future__ import annotations

import enum
import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from mavswarm.mavlink.errors import SigningError

EPOCH_2015_UNIX_S = 1_420_070_400  # 2015-01-01T00:00:00Z
TICKS_PER_S = 100_000  # one tick is 10 µs
MAX_TIMESTAMP = (1 << 48) - 1
NEW_STREAM_WINDOW_TICKS = 60 * TICKS_PER_S  # one minute
SIGNATURE_BLOCK_LEN = 13
KEY_LEN = 32


def timestamp_from_unix(unix_s: float) -> int:
    """Signing timestamp (10 µs ticks since 2015-01-01) for a Unix time in seconds."""
    ticks = int((unix_s - EPOCH_2015_UNIX_S) * TICKS_PER_S)
    return min(max(ticks, 0), MAX_TIMESTAMP)


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key MAVProxy and QGroundControl derive from a passphrase (its SHA-256)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def signature(secret_key: bytes, signed_part: bytes | bytearray) -> bytes:
    """The 6-byte signature of a frame; ``signed_part`` is the frame without its last 6 bytes."""
    h = hashlib.sha256(secret_key)
    h.update(signed_part)
    return h.digest()[:6]


@dataclass(frozen=True)
class SigningConfig:
    """How one link signs and checks frames.

    ``secret_key``: 32 bytes shared by both ends. ``link_id``: 0..255, written into every frame
    this side signs. ``require``: drop (and count) unsigned and badly signed frames; when
    ``False`` unsigned frames are accepted but a frame that *is* signed must still verify.
    ``clock``: Unix seconds, the timestamp source (``time.time`` by default; tests pass a fake
    clock). ``accept_unsigned_msgids``: message ids accepted unsigned even when ``require`` is
    set (the guide suggests RADIO_STATUS for radios that cannot sign).
    """

    secret_key: bytes
    link_id: int = 0
    require: bool = True
    clock: Callable[[], float] = field(default=time.time, compare=False)
    accept_unsigned_msgids: frozenset[int] = frozenset()

    def __post_init__(self) -> None:
        if not isinstance(self.secret_key, bytes | bytearray) or len(self.secret_key) != KEY_LEN:
            got = len(self.secret_key) if isinstance(self.secret_key, bytes | bytearray) else None
            raise SigningError(f"secret_key must be {KEY_LEN} bytes, got {got!r}")
        if (
            isinstance(self.link_id, bool)
            or not isinstance(self.link_id, int)
            or not (0 <= self.link_id <= 255)
        ):
            raise SigningError(f"link_id must be an integer 0..255, got {self.link_id!r}")
        object.__setattr__(self, "secret_key", bytes(self.secret_key))


class Verdict(enum.Enum):
    """Outcome of checking one incoming frame."""

    ACCEPTED = "accepted"
    UNSIGNED = "unsigned"  # no signature; accepted or not depending on the config
    BAD_SIGNATURE = "bad_signature"
    REPLAY = "replay"  # timestamp not newer than the stream's last one, or too old a new stream


class SigningState:
    """Per-link signing state: the outgoing timestamp and the last timestamp of every stream."""

    __slots__ = ("config", "streams", "timestamp")

    def __init__(self, config: SigningConfig) -> None:
        self.config = config
        self.timestamp = 0  # the newest timestamp sent or accepted
        self.streams: dict[tuple[int, int, int], int] = {}

    def now(self) -> int:
        """Our current timestamp without consuming it."""
        return max(self.timestamp, timestamp_from_unix(self.config.clock()))

    def next_timestamp(self) -> int:
        """A timestamp for the next outgoing frame (strictly increasing on this link)."""
        ts = min(max(self.timestamp + 1, timestamp_from_unix(self.config.clock())), MAX_TIMESTAMP)
        self.timestamp = ts
        return ts

    def check(self, frame: bytes | bytearray, src_system: int, src_component: int) -> Verdict:
        """Verify a complete signed MAVLink 2 frame (header to signature)."""
        if len(frame) < SIGNATURE_BLOCK_LEN + 12:
            return Verdict.BAD_SIGNATURE
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        if signature(self.config.secret_key, frame[:-6]) != bytes(frame[-6:]):
            return Verdict.BAD_SIGNATURE
        key = (link_id, src_system, src_component)
        last = self.streams.get(key)
        if last is None:
            if ts + NEW_STREAM_WINDOW_TICKS < self.now():
                return Verdict.REPLAY
        elif ts <= last:
            return Verdict.REPLAY
        self.streams[key] = ts
        if ts > self.timestamp:
            self.timestamp = ts
        return Verdict.ACCEPTED
