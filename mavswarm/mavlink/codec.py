"""Per-link MAVLink codec on top of pymavlink's generated ``MAVLink`` class (used only as a codec).

Reference: the MAVLink developer guide, "Serialization" and "Message Signing"; pymavlink's
generated ``dialects/v20/ardupilotmega.py``.

- **Out**: always MAVLink 2. Sequence numbers are kept per sender ``(src_system, src_component)``
  on this link, so one codec can speak for many systems (the SITL stub sends for every vehicle
  through one port) and each sender's sequence stays contiguous, as a receiver expects.
- **In**: a stream parser that accepts MAVLink 1 and 2 frames, split or concatenated anyhow.
  Bad bytes never raise: bad CRC, bad length, garbage between frames and unknown message ids
  are dropped and counted in :attr:`Codec.stats`.
- **Signing**: with a :class:`~mavswarm.mavlink.signing.SigningConfig` every outgoing frame is
  signed; incoming signed frames are verified (signature, then per-stream timestamp). When the
  config requires signing, unsigned, badly signed and replayed frames are dropped and counted,
  and never returned.

The codec is sans-IO: ``encode`` returns bytes, ``decode`` takes bytes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from mavswarm.mavlink import fastpack
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.signing import SigningConfig, SigningState, Verdict

_BAD_DATA = mav.MAVLINK_MSG_ID_BAD_DATA
_UNKNOWN = mav.MAVLINK_MSG_ID_UNKNOWN


@dataclass
class CodecStats:
    """Counters of one codec (mutable, updated in place)."""

    frames_out: int = 0
    bytes_out: int = 0
    frames_in: int = 0  # frames returned by decode
    bytes_in: int = 0
    bad_frames: int = 0  # bad CRC / length / flags
    bad_bytes: int = 0  # bytes discarded while resynchronising (garbage, bad frames)
    unknown_msgid: int = 0  # well-formed frames of a message id outside the dialect
    seq_gaps: int = 0  # frames missing according to the senders' sequence numbers
    unsigned_rejected: int = 0
    bad_signature: int = 0
    replayed: int = 0
    parser_resets: int = 0  # unexpected parser failures recovered by resetting the parser

    def as_dict(self) -> dict[str, int]:
        return asdict(self)

    @property
    def rejected_signing(self) -> int:
        """Frames dropped by the signing policy (unsigned, bad signature, replay)."""
        return self.unsigned_rejected + self.bad_signature + self.replayed


class Codec:
    """Encode and decode MAVLink for one link.

    ``system_id``/``component_id`` are the default source ids of encoded frames; ``encode`` may
    override them per message (``src_system``/``src_component``).
    """

    def __init__(
        self,
        system_id: int,
        component_id: int,
        *,
        signing: SigningConfig | None = None,
    ) -> None:
        if not (0 <= system_id <= 255 and 0 <= component_id <= 255):
            raise ValueError(f"source ids must be 0..255, got {system_id}/{component_id}")
        self.system_id = system_id
        self.component_id = component_id
        self.stats = CodecStats()
        self._signing = SigningState(signing) if signing is not None else None
        self._out = mav.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        if signing is not None:
            self._out.signing.secret_key = signing.secret_key
            self._out.signing.link_id = signing.link_id
            self._out.signing.sign_outgoing = True
        self._in = self._new_parser()
        self._default_key = (system_id, component_id)
        self._cur_key = self._default_key  # the sender whose sequence lives in self._out.seq
        self._seq_out: dict[tuple[int, int], int] = {}
        self._seq_in: dict[int, int] = {}  # (sysid << 8 | compid) -> last seq

    @staticmethod
    def _new_parser() -> mav.MAVLink:
        parser = mav.MAVLink(None)
        parser.robust_parsing = True  # bad data comes back as BAD_DATA messages, never raises
        return parser

    @property
    def signing(self) -> SigningConfig | None:
        return self._signing.config if self._signing is not None else None

    @property
    def signing_state(self) -> SigningState | None:
        return self._signing

    # -- out ---------------------------------------------------------------------------------

    def encode(
        self,
        msg: mav.MAVLink_message,
        *,
        src_system: int | None = None,
        src_component: int | None = None,
    ) -> bytes:
        """Serialise ``msg`` as one MAVLink 2 frame (signed when signing is configured).

        The message object's header is updated (pymavlink packs in place), so ``msg.get_seq()``
        and ``msg.get_srcSystem()`` afterwards tell what was sent.
        """
        if self._signing is not None:
            return self._encode_pymavlink(msg, src_system, src_component)
        frame = self.encode_frame(msg, src_system=src_system, src_component=src_component)
        hdr = msg._header
        msg._header = mav.MAVLink_header(
            hdr.msgId,
            mlen=frame[1],
            seq=frame[4],
            srcSystem=frame[5],
            srcComponent=frame[6],
        )
        msg._payload = frame[10:-2]
        msg._msgbuf = bytearray(frame)
        msg._crc = frame[-2] | frame[-1] << 8
        return frame

    def encode_frame(
        self,
        msg: mav.MAVLink_message,
        *,
        src_system: int | None = None,
        src_component: int | None = None,
    ) -> bytes:
        """Like :meth:`encode`, but the message object is left as it was (no header update):
        the sender's hot path. Unsigned frames are packed by :mod:`mavswarm.mavlink.fastpack`
        (pymavlink's bytes, several times faster); signed frames and message classes it has no
        packer for go through pymavlink's ``pack``."""
        if self._signing is not None:
            return self._encode_pymavlink(msg, src_system, src_component)
        packer = fastpack.packer_for(type(msg))
        if packer is None:
            return self._encode_pymavlink(msg, src_system, src_component)
        sysid = self.system_id if src_system is None else src_system
        compid = self.component_id if src_component is None else src_component
        key = self._cur_key
        if key[0] != sysid or key[1] != compid:
            self._switch_sender(sysid, compid)
        out = self._out
        buf = packer(msg, out.seq, sysid, compid)
        out.seq = (out.seq + 1) & 0xFF
        stats = self.stats
        stats.frames_out += 1
        stats.bytes_out += len(buf)
        return buf

    def _encode_pymavlink(
        self, msg: mav.MAVLink_message, src_system: int | None, src_component: int | None
    ) -> bytes:
        out = self._out
        if src_system is not None or src_component is not None:
            self._switch_sender(
                self.system_id if src_system is None else src_system,
                self.component_id if src_component is None else src_component,
            )
        elif self._cur_key is not self._default_key:
            self._switch_sender(self.system_id, self.component_id)
        if self._signing is not None:
            out.signing.timestamp = self._signing.next_timestamp()
        buf: bytes = msg.pack(out)
        out.seq = (out.seq + 1) & 0xFF
        stats = self.stats
        stats.frames_out += 1
        stats.bytes_out += len(buf)
        return buf

    def _switch_sender(self, sysid: int, compid: int) -> None:
        """Make ``(sysid, compid)`` the sender whose sequence lives in ``self._out.seq``."""
        key = (sysid, compid)
        if key == self._cur_key:
            return
        out = self._out
        self._seq_out[self._cur_key] = out.seq
        if key == self._default_key:
            key = self._default_key  # the identical object: keeps the fast path's `is` test
        out.seq = self._seq_out.get(key, 0)
        out.srcSystem, out.srcComponent = key
        self._cur_key = key

    # -- in ----------------------------------------------------------------------------------

    def decode(self, data: bytes | bytearray | memoryview) -> list[mav.MAVLink_message]:
        """Feed received bytes; return the complete, valid, accepted messages in arrival order.

        Never raises on any input. Partial frames are kept until the rest arrives.
        """
        stats = self.stats
        stats.bytes_in += len(data)
        parser = self._in
        try:
            # parse_buffer, minus its extra parse pass when the buffer is already empty (the
            # usual case: one datagram, one frame)
            m = parser.parse_char(data if isinstance(data, bytes) else bytes(data))
            if m is None:
                return []
            msgs = [m]
            while len(parser.buf) > parser.buf_index:
                m = parser.parse_char(b"")
                if m is None:
                    break
                msgs.append(m)
        except Exception:  # pymavlink bug on odd input: recover, never propagate
            stats.parser_resets += 1
            stats.bad_bytes += parser.buf_len()
            self._in = self._new_parser()
            return []
        signing = self._signing
        seq_in = self._seq_in
        out: list[mav.MAVLink_message] | None = None  # built only once something is dropped
        for i, m in enumerate(msgs):
            hdr = m._header
            if hdr.msgId < 0 or (signing is not None and not self._accept_signed(m, signing)):
                if hdr.msgId < 0:
                    self._count_bad(m)
                if out is None:
                    out = msgs[:i]
                continue
            key = hdr.srcSystem << 8 | hdr.srcComponent
            seq = hdr.seq
            last = seq_in.get(key)
            if last is not None:
                gap = (seq - last - 1) & 0xFF
                if gap and gap < 128:  # ignore duplicates and wildly old frames
                    stats.seq_gaps += gap
            seq_in[key] = seq
            if out is not None:
                out.append(m)
        if out is None:
            out = msgs
        stats.frames_in += len(out)
        return out

    def _count_bad(self, m: mav.MAVLink_message) -> None:
        stats = self.stats
        if m._header.msgId == _BAD_DATA:
            stats.bad_bytes += len(m.data)
            if m.reason != "Bad prefix":
                stats.bad_frames += 1
        else:
            stats.unknown_msgid += 1

    def decode_datagram(self, data: bytes | bytearray | memoryview) -> list[mav.MAVLink_message]:
        """Like :meth:`decode` for a transport that keeps message boundaries (UDP): a frame never
        spans datagrams, so a partial frame left at the end is discarded (and counted in
        ``bad_bytes``) instead of swallowing the start of the next datagram."""
        out = self.decode(data)
        parser = self._in
        if len(parser.buf) > parser.buf_index:
            self.reset_parser()
        return out

    def _accept_signed(self, m: mav.MAVLink_message, signing: SigningState) -> bool:
        cfg = signing.config
        stats = self.stats
        hdr = m._header
        if not hdr.incompat_flags & mav.MAVLINK_IFLAG_SIGNED:
            if cfg.require and hdr.msgId not in cfg.accept_unsigned_msgids:
                stats.unsigned_rejected += 1
                return False
            return True
        verdict = signing.check(m._msgbuf, hdr.srcSystem, hdr.srcComponent)
        if verdict is Verdict.ACCEPTED:
            m._signed = True
            m._link_id = m._msgbuf[-13]
            return True
        if verdict is Verdict.REPLAY:
            stats.replayed += 1
        else:
            stats.bad_signature += 1
        return False

    @property
    def pending_bytes(self) -> int:
        """Bytes held by the parser: the start of a frame whose rest has not arrived."""
        return int(self._in.buf_len())

    def reset_parser(self) -> None:
        """Forget any partial frame (e.g. after a serial port reopened)."""
        self.stats.bad_bytes += self._in.buf_len()
        self._in = self._new_parser()
