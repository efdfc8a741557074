"""The saturating message builder every message of the stub goes through: each field of a
pymavlink message class is clamped to its wire type (integers to their range, floats to
float32, NaN kept where MAVLink means "unknown"), so no vehicle state can make packing fail.

Reference: the MAVLink serialization rules (https://mavlink.io/en/guide/serialization.html)
and pymavlink's generated ``fieldnames``/``fieldtypes``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from mavswarm.mavlink.targeting import Message

_INT_RANGES: dict[str, tuple[int, int]] = {
    "uint8_t": (0, 0xFF),
    "int8_t": (-0x80, 0x7F),
    "uint16_t": (0, 0xFFFF),
    "int16_t": (-0x8000, 0x7FFF),
    "uint32_t": (0, 0xFFFF_FFFF),
    "int32_t": (-0x8000_0000, 0x7FFF_FFFF),
    "uint64_t": (0, 0xFFFF_FFFF_FFFF_FFFF),
    "int64_t": (-0x8000_0000_0000_0000, 0x7FFF_FFFF_FFFF_FFFF),
}


FLOAT32_MAX = 3.4028234663852886e38


def saturate(value: Any, wire_type: str, field: str = "?") -> Any:
    """``value`` clamped to the range of the MAVLink ``wire_type`` (``"int16_t"``, ``"float"``,
    ...); integers are truncated towards zero, as a C cast of an in-range value is. Float fields
    keep NaN and infinities (they are valid IEEE values on the wire); an integer field has no
    place for NaN and raises ``ValueError`` naming ``field``."""
    return _SATURATORS[wire_type](value, field)


def _int_saturator(wire_type: str) -> Callable[[Any, str], Any]:
    lo, hi = _INT_RANGES[wire_type]
    fits_by_dtype: dict[np.dtype[Any], bool] = {}  # integer dtype -> all its values fit this type

    def sat(value: Any, field: str) -> Any:
        if type(value) is int:
            return value if lo <= value <= hi else (lo if value < lo else hi)
        if isinstance(value, np.ndarray) and value.dtype.kind in "iu":
            fits = fits_by_dtype.get(value.dtype)
            if fits is None:
                info = np.iinfo(value.dtype)
                fits = fits_by_dtype[value.dtype] = lo <= info.min and info.max <= hi
            if fits:  # every value of the dtype fits the field
                return value.tolist()
        if isinstance(value, list | tuple | np.ndarray):
            # elements: an int in range as is, anything else through this saturator
            return [x if type(x) is int and lo <= x <= hi else sat(x, field) for x in value]
        if isinstance(value, np.integer):
            return max(lo, min(hi, int(value)))
        x = float(value)
        if x != x:
            raise ValueError(f"field {field} ({wire_type}) cannot carry NaN")
        if x <= lo:
            return lo
        if x >= hi:
            return hi
        return int(x)

    return sat


def _float_saturator(value: Any, field: str) -> Any:
    if isinstance(value, list | tuple | np.ndarray):
        return [_float_saturator(x, field) for x in value]
    x = float(value)
    if -FLOAT32_MAX <= x <= FLOAT32_MAX or x != x or math.isinf(x):
        return x
    return FLOAT32_MAX if x > 0 else -FLOAT32_MAX


def _double_saturator(value: Any, field: str) -> Any:
    if isinstance(value, list | tuple | np.ndarray):
        return [float(x) for x in value]
    return float(value)


def _as_is(value: Any, field: str) -> Any:
    return value


_SATURATORS: dict[str, Callable[[Any, str], Any]] = {
    **{t: _int_saturator(t) for t in _INT_RANGES},
    "float": _float_saturator,
    "double": _double_saturator,
    "char": _as_is,
}


_PLANS: dict[type, tuple[tuple[str, Callable[[Any, str], Any]], ...]] = {}
_FAST: dict[type, Callable[..., Message]] = {}


def _plan(cls: type) -> tuple[tuple[str, Callable[[Any, str], Any]], ...]:
    plan = _PLANS.get(cls)
    if plan is None:
        fields: Any = cls  # a pymavlink message class: fieldnames, fieldtypes
        plan = tuple(
            (name, _SATURATORS[wire])
            for name, wire in zip(fields.fieldnames, fields.fieldtypes, strict=True)
        )
        _PLANS[cls] = plan
    return plan


def _inline(k: int, wire: str, names: list[str]) -> str:
    """The expression that saturates argument ``a{k}``: the common in-range cases inline (an
    int in range kept, a float in range truncated / kept), everything else through the
    field's saturator ``s{k}``, so the result is always the saturator's."""
    a, slow = f"a{k}", f"s{k}(a{k}, {names[k]!r})"
    if wire in _INT_RANGES:
        lo, hi = _INT_RANGES[wire]
        return (
            f"({a} if type({a}) is int and {lo} <= {a} <= {hi} else "
            f"int({a}) if type({a}) is float and {lo} < {a} < {hi} else {slow})"
        )
    if wire == "float":
        return f"({a} if type({a}) is float and -FMAX <= {a} <= FMAX else {slow})"
    if wire == "double":
        return f"({a} if type({a}) is float else {slow})"
    return a  # char: as is


def _fast_builder(cls: type) -> Callable[..., Message]:
    """``cls`` built from all its fields in order, each saturated as :func:`saturate` does
    (generated once per class from its ``fieldtypes``)."""
    fn = _FAST.get(cls)
    if fn is None:
        fields: Any = cls
        names = list(fields.fieldnames)
        args = ", ".join(f"a{k}" for k in range(len(names)))
        body = ", ".join(_inline(k, w, names) for k, w in enumerate(fields.fieldtypes))
        src = f"def build({args}):\n    return cls({body})\n"
        scope: dict[str, Any] = {"cls": cls, "FMAX": FLOAT32_MAX}
        for k, (_, sat) in enumerate(_plan(cls)):
            scope[f"s{k}"] = sat
        exec(compile(src, f"<build {fields.__name__}>", "exec"), scope)  # from metadata only
        fn = _FAST[cls] = scope["build"]
    return fn


def build(cls: type, *args: Any, optional: dict[str, Any] | None = None) -> Message:
    """An instance of the pymavlink message class ``cls`` from its fields in definition order
    (``cls.fieldnames``), each saturated to its wire type (lists element by element).

    ``optional`` holds extension fields that only newer dialects define (TIMESYNC's
    ``target_system``): they are set when ``cls`` has them and left out otherwise."""
    plan = _plan(cls)
    if optional is None and len(args) == len(plan):
        return _fast_builder(cls)(*args)
    values = list(args)
    if optional:
        names = [name for name, _ in plan]
        for name, value in optional.items():
            if name in names:
                k = names.index(name)
                values.extend([0] * (k - len(values)))
                if len(values) == k:
                    values.append(value)
    if len(values) > len(plan):
        raise TypeError(f"{cls.__name__} has {len(plan)} fields, got {len(values)} values")
    return cls(*[sat(value, name) for (name, sat), value in zip(plan, values, strict=False)])
