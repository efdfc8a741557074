"""Shared helpers of the MAVLink core tests: hypothesis strategies for dialect messages."""

from __future__ import annotations

import math
import struct
from typing import Any

from hypothesis import strategies as st

from mavswarm.mavlink.dialect import mavlink as mav

_INT_RANGES: dict[str, tuple[int, int]] = {
    "uint8_t": (0, 0xFF),
    "int8_t": (-0x80, 0x7F),
    "uint16_t": (0, 0xFFFF),
    "int16_t": (-0x8000, 0x7FFF),
    "uint32_t": (0, 0xFFFFFFFF),
    "int32_t": (-0x80000000, 0x7FFFFFFF),
    "uint64_t": (0, 0xFFFFFFFFFFFFFFFF),
    "int64_t": (-0x8000000000000000, 0x7FFFFFFFFFFFFFFF),
}

ALL_MESSAGE_CLASSES: list[type[mav.MAVLink_message]] = sorted(
    mav.mavlink_map.values(), key=lambda c: c.id
)


def _scalar(ftype: str) -> st.SearchStrategy[Any]:
    if ftype in _INT_RANGES:
        lo, hi = _INT_RANGES[ftype]
        return st.integers(lo, hi)
    if ftype == "float":
        return st.floats(width=32, allow_nan=False, allow_infinity=False)
    if ftype == "double":
        return st.floats(allow_nan=False, allow_infinity=False)
    raise AssertionError(ftype)


def field_strategy(cls: type[mav.MAVLink_message], index: int) -> st.SearchStrategy[Any]:
    """Values for ``cls.fieldnames[index]`` that survive a wire round trip unchanged."""
    ftype = cls.fieldtypes[index]
    length = cls.array_lengths[cls.orders[index]]
    if ftype == "char":
        # trailing NULs are stripped on decode, so generate none at the end
        return st.binary(min_size=0, max_size=max(length, 1)).map(lambda b: b.rstrip(b"\x00"))
    if length:
        return st.lists(_scalar(ftype), min_size=length, max_size=length)
    return _scalar(ftype)


@st.composite
def message_of(draw: st.DrawFn, cls: type[mav.MAVLink_message]) -> mav.MAVLink_message:
    values = [draw(field_strategy(cls, i)) for i in range(len(cls.fieldnames))]
    return cls(*values)


messages: st.SearchStrategy[mav.MAVLink_message] = st.sampled_from(ALL_MESSAGE_CLASSES).flatmap(
    message_of
)


def same_fields(a: mav.MAVLink_message, b: mav.MAVLink_message) -> bool:
    """Field-by-field equality (floats compared after float32 rounding where the wire is f32)."""
    if a.get_type() != b.get_type():
        return False
    for i, name in enumerate(a.fieldnames):
        va, vb = getattr(a, name), getattr(b, name)
        if a.fieldtypes[i] == "float":
            va = _f32(va)
        if va != vb and not (isinstance(va, float) and math.isnan(va) and math.isnan(vb)):
            return False
    return True


def _f32(v: Any) -> Any:
    if isinstance(v, list):
        return [_f32(x) for x in v]
    return struct.unpack("<f", struct.pack("<f", v))[0]


class FakeClock:
    """A settable clock (seconds)."""

    def __init__(self, t_s: float = 0.0) -> None:
        self.t_s = t_s

    def __call__(self) -> float:
        return self.t_s

    def advance(self, dt_s: float) -> None:
        self.t_s += dt_s
