"""Parameters of the MAVLink parameter protocol and how ``PARAM_VALUE``/``PARAM_SET`` carry
them.

Reference: the MAVLink developer guide, "Parameter Protocol"
(https://mavlink.io/en/services/parameter.html), and MAVSDK's ``ParamValue`` for the two ways
autopilots carry integer parameters in the float ``param_value`` field:

* ``"bytewise"`` (PX4, ``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``): the integer's own
  little-endian bytes, zero-padded to four, reinterpreted as a float32;
* ``"cast"`` (ArduPilot, ``..._PARAM_ENCODE_C_CAST``): the integer converted to float (exact up
  to 2**24).

Limits: 64-bit types (``UINT64``/``INT64``/``REAL64``) do not fit ``PARAM_VALUE`` and are
refused. With ``"bytewise"``, the int32/uint32 values whose bit pattern is a signalling NaN
(about 8.4 million of the 4.3 billion) are changed by pymavlink's float field (Python quiets the
NaN), so they are refused too (:func:`encodable`).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any, Literal

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ParamError
from mavswarm.mavlink.targeting import Message

Encoding = Literal["bytewise", "cast"]
Value = int | float

REAL32: int = mav.MAV_PARAM_TYPE_REAL32

# param type -> (struct format, low, high) for the integer types
_INT_TYPES: dict[int, tuple[str, int, int]] = {
    mav.MAV_PARAM_TYPE_UINT8: ("<B", 0, 0xFF),
    mav.MAV_PARAM_TYPE_INT8: ("<b", -0x80, 0x7F),
    mav.MAV_PARAM_TYPE_UINT16: ("<H", 0, 0xFFFF),
    mav.MAV_PARAM_TYPE_INT16: ("<h", -0x8000, 0x7FFF),
    mav.MAV_PARAM_TYPE_UINT32: ("<I", 0, 0xFFFFFFFF),
    mav.MAV_PARAM_TYPE_INT32: ("<i", -0x80000000, 0x7FFFFFFF),
}
SUPPORTED_TYPES: tuple[int, ...] = (*_INT_TYPES, REAL32)
MAX_NAME_LEN = 16


class InvalidParam(ParamError, ValueError):
    """Caller misuse: a parameter that cannot be described or carried by the protocol."""


class ParamRejected(ParamError):
    """The vehicle answered a PARAM_SET with another value: ``current`` is what it kept."""

    def __init__(self, name: str, requested: Value, current: Value) -> None:
        self.requested = requested
        self.current = current
        super().__init__(name, f"set to {requested!r} refused, value stays {current!r}")


def _f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def _is_f32_snan(bits: bytes) -> bool:
    (u,) = struct.unpack("<I", bits)
    return (u & 0x7F800000) == 0x7F800000 and (u & 0x007FFFFF) != 0 and not (u & 0x00400000)


def encode_value(value: Value, param_type: int, encoding: Encoding) -> float:
    """The float carried in ``param_value`` for ``value`` of ``param_type``."""
    if param_type == REAL32:
        return _f32(float(value))
    fmt, _, _ = _INT_TYPES[param_type]
    if encoding == "cast":
        return float(value)
    raw = struct.pack(fmt, int(value)).ljust(4, b"\x00")
    return float(struct.unpack("<f", raw)[0])


def decode_value(wire: float, param_type: int, encoding: Encoding) -> Value | None:
    """The value carried by ``wire`` (None when it does not decode to a value of the type)."""
    if param_type == REAL32:
        return _f32(wire)
    if param_type not in _INT_TYPES:
        return None
    fmt, lo, hi = _INT_TYPES[param_type]
    if encoding == "cast":
        if not math.isfinite(wire):
            return None
        value = round(wire)
        return value if lo <= value <= hi else None
    raw = struct.pack("<f", wire)
    return int(struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0])


def encodable(value: Value, param_type: int, encoding: Encoding) -> bool:
    """Whether ``value`` survives ``PARAM_VALUE``/``PARAM_SET`` unchanged."""
    if param_type == REAL32:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if param_type not in _INT_TYPES or not isinstance(value, int) or isinstance(value, bool):
        return False
    fmt, lo, hi = _INT_TYPES[param_type]
    if not lo <= value <= hi:
        return False
    if encoding == "cast":
        return _f32(float(value)) == value  # float32: exact below 2**24, or a multiple of 2**k
    return not _is_f32_snan(struct.pack(fmt, value).ljust(4, b"\x00"))


@dataclass(frozen=True)
class Param:
    """One parameter: ``name`` (at most 16 ASCII characters), ``value`` (int for the integer
    types, float for REAL32), ``type`` (MAV_PARAM_TYPE)."""

    name: str
    value: Value
    type: int = REAL32

    def check(self, encoding: Encoding) -> None:
        if (
            not isinstance(self.name, str)
            or not 0 < len(self.name) <= MAX_NAME_LEN
            or not self.name.isascii()
            or "\x00" in self.name
        ):
            raise InvalidParam(str(self.name), f"name must be 1..{MAX_NAME_LEN} ASCII characters")
        if self.type not in SUPPORTED_TYPES:
            raise InvalidParam(self.name, f"MAV_PARAM_TYPE {self.type} is not supported")
        if not encodable(self.value, self.type, encoding):
            raise InvalidParam(
                self.name,
                f"value {self.value!r} cannot be carried as type {self.type} ({encoding})",
            )


def normalise(p: Param) -> Param:
    """``p`` with a REAL32 value rounded to float32 (``p`` itself when it already is)."""
    if p.type == REAL32:
        v = _f32(float(p.value))
        return p if isinstance(p.value, float) and v == p.value else Param(p.name, v, p.type)
    return p


def param_name(raw: Any) -> str:
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]


def same_value(a: Value, b: Value) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)


def value_message(p: Param, index: int, count: int, encoding: Encoding) -> Message:
    return mav.MAVLink_param_value_message(
        param_id=p.name.encode("ascii"),
        param_value=encode_value(p.value, p.type, encoding),
        param_type=p.type,
        param_count=count,
        param_index=index,
    )
