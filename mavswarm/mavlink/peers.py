"""One decoding :class:`~mavswarm.mavlink.codec.Codec` per peer address (sans-IO).

Reference: the MAVLink developer guide, "Serialization" (a receiver parses each link's byte
stream on its own and tracks each sender's sequence numbers) and "Routing" (a link is whatever
the transport tells apart: a UDP address, a TCP client). Bytes of two peers must never meet in
one parser: a frame split across two UDP senders, or a sequence gap counted between them, would
be nonsense.

:class:`PeerDecoders` is the table both IO layers keep: the core's asyncio runner
(:class:`mavswarm.mavlink.node.Node`, which admits every peer it hears) and the SITL stub's
sockets (``sim.server.PeerTable``, which admits only the senders it answers and bounds and
expires them). The table knows nothing of sockets or time; who is admitted is the caller's
policy:

- ``decode(peer, data)`` decodes with the peer's own codec once the peer is admitted;
- a peer not yet admitted gets a fresh codec for this one call, kept only if the caller then
  calls ``admit(peer)`` (so one-shot senders and random bytes cannot grow the table);
- with ``admit_all=True`` every peer is admitted on its first data (the Node's policy);
- ``forget(peer)`` drops a peer's codec; its counters stay in :attr:`PeerDecoders.stats`.
"""

from __future__ import annotations

from collections.abc import Hashable, KeysView, Mapping
from dataclasses import fields
from types import MappingProxyType
from typing import Generic, TypeVar

from mavswarm.mavlink.codec import Codec, CodecStats
from mavswarm.mavlink.signing import SigningConfig
from mavswarm.mavlink.targeting import Message

P = TypeVar("P", bound=Hashable)

_STAT_NAMES = tuple(f.name for f in fields(CodecStats))


def _add_into(total: CodecStats, part: CodecStats) -> None:
    for name in _STAT_NAMES:
        setattr(total, name, getattr(total, name) + getattr(part, name))


class PeerDecoders(Generic[P]):
    """A decoding codec per peer, created on demand (see the module docstring for the policy).

    ``system_id``/``component_id``/``signing`` configure every codec (signing: each peer's codec
    verifies its own streams' timestamps). ``datagram``: the transport keeps message boundaries
    (UDP), so each call is one whole datagram and a partial frame left at its end is discarded
    (:meth:`Codec.decode_datagram`); otherwise the bytes are a stream and a partial frame waits
    for its rest in the peer's codec (:meth:`Codec.decode`). ``admit_all``: every peer is
    admitted on its first data, and the table grows with every address heard (bound it by
    admitting yourself: leave it False and call :meth:`admit`).
    """

    def __init__(
        self,
        system_id: int,
        component_id: int,
        *,
        signing: SigningConfig | None = None,
        datagram: bool = True,
        admit_all: bool = False,
    ) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.signing = signing
        self.datagram = datagram
        self.admit_all = admit_all
        self._codecs: dict[P, Codec] = {}
        self._trial: tuple[P, Codec] | None = None  # the last peer decoded but not admitted
        self._retired = CodecStats()  # counters of forgotten peers and discarded trials
        if not (0 <= system_id <= 255 and 0 <= component_id <= 255):  # as Codec: now, not later
            raise ValueError(f"source ids must be 0..255, got {system_id}/{component_id}")

    def _new_codec(self) -> Codec:
        return Codec(self.system_id, self.component_id, signing=self.signing)

    # -- decoding ----------------------------------------------------------------------------

    def decode(self, peer: P, data: bytes | bytearray | memoryview) -> list[Message]:
        """The valid, accepted messages in ``data`` received from ``peer``, in arrival order.

        Never raises on bad bytes (the codec counts them). A peer not admitted is decoded with a
        fresh codec that :meth:`admit` keeps if called next for this peer; otherwise it is
        dropped by the next such call (its counters stay in :attr:`stats`).
        """
        codec = self._codecs.get(peer)
        if codec is None:
            codec = self._new_codec()
            if self.admit_all:
                self._codecs[peer] = codec
            else:
                self._discard_trial()
                self._trial = (peer, codec)
        return codec.decode_datagram(data) if self.datagram else codec.decode(data)

    def _discard_trial(self) -> None:
        if self._trial is not None:
            _add_into(self._retired, self._trial[1].stats)
            self._trial = None

    # -- the caller's admission policy -------------------------------------------------------

    def admit(self, peer: P) -> Codec:
        """Keep a codec for ``peer`` from now on and return it: the one that decoded its last
        data if :meth:`decode` was the last call for a peer not admitted and was for this one,
        else a fresh one. Admitting an admitted peer changes nothing."""
        codec = self._codecs.get(peer)
        if codec is not None:
            return codec
        trial = self._trial
        if trial is not None and trial[0] == peer:
            codec = trial[1]
            self._trial = None
        else:
            codec = self._new_codec()
        self._codecs[peer] = codec
        return codec

    def forget(self, peer: P) -> None:
        """Drop ``peer``'s codec (a partial frame it held is lost); no-op for a peer not
        admitted. Its counters stay in :attr:`stats`."""
        codec = self._codecs.pop(peer, None)
        if codec is not None:
            _add_into(self._retired, codec.stats)

    # -- what is there -----------------------------------------------------------------------

    def __contains__(self, peer: object) -> bool:
        return peer in self._codecs

    def __len__(self) -> int:
        return len(self._codecs)

    @property
    def peers(self) -> KeysView[P]:
        """The admitted peers, in admission order (a live view)."""
        return self._codecs.keys()

    @property
    def codecs(self) -> Mapping[P, Codec]:
        """The admitted peers' codecs (a live, read-only view)."""
        return MappingProxyType(self._codecs)

    def codec(self, peer: P) -> Codec | None:
        """The codec of an admitted peer, else None."""
        return self._codecs.get(peer)

    @property
    def stats(self) -> CodecStats:
        """Decoding counters summed over every codec this table has used: the admitted peers',
        the forgotten ones', and those of data from peers never admitted (a new object each
        time)."""
        total = CodecStats()
        _add_into(total, self._retired)
        for codec in self._codecs.values():
            _add_into(total, codec.stats)
        if self._trial is not None:
            _add_into(total, self._trial[1].stats)
        return total
