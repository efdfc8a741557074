"""The MAVLink parameter protocol, both roles, as sans-IO state machines.

Reference: the MAVLink developer guide, "Parameter Protocol"
(https://mavlink.io/en/services/parameter.html), and MAVSDK's ``ParamValue`` for the two ways
autopilots carry integer parameters in the float ``param_value`` field:

* ``"bytewise"`` (PX4, ``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``): the integer's own
  little-endian bytes, zero-padded to four, reinterpreted as a float32;
* ``"cast"`` (ArduPilot, ``..._PARAM_ENCODE_C_CAST``): the integer converted to float (exact up
  to 2**24).

Vehicle role, :class:`ParamServer`: ``PARAM_REQUEST_LIST`` queues every parameter as
``PARAM_VALUE`` (with ``param_index``/``param_count``); ``PARAM_REQUEST_READ`` reads by name
(``param_index == -1``) or by index; ``PARAM_SET`` checks the name, the type (must equal the
stored type), the range of integer types and the ``on_set(name, value) -> bool`` veto hook, and
answers ``PARAM_VALUE`` with the new value, or with the current value when it refuses (as PX4 and
ArduPilot do). Unknown names or indices get no answer. Addressing
(:mod:`mavswarm.mavlink.targeting`): by default (and with ``autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA``)
the routing rule, so a broadcast (``target_system`` 0) request or set is served, as ArduPilot
serves it; with ``autopilot=MAV_AUTOPILOT_PX4`` only ``target_system`` equal to the own id, as
PX4's ``MavlinkParametersManager``.

Ground role, :class:`ParamClient`: ``start_list`` collects the whole list; when the stream stops
(``gap_timeout_s``) it re-requests the missing indices one by one with ``PARAM_REQUEST_READ``
and fails only after ``retries`` rounds in a row bring nothing new. ``start_read`` and
``start_set`` retry every ``timeout_s``; a set is confirmed by a ``PARAM_VALUE`` carrying the
requested value, and a ``PARAM_VALUE`` with another value ends it with :class:`ParamRejected`.

Limits: 64-bit types (``UINT64``/``INT64``/``REAL64``) do not fit ``PARAM_VALUE`` and are
refused. With ``"bytewise"``, the int32/uint32 values whose bit pattern is a signalling NaN
(about 8.4 million of the 4.3 billion) are changed by pymavlink's float field (Python quiets the
NaN), so they are refused too (:func:`encodable`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ParamError, ProtocolTimeout
from mavswarm.mavlink.targeting import (
    Address,
    Message,
    TargetRule,
    for_me,
    rule_for,
    source_of,
    targeted,
    targets_answered_by,
)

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


def _normalise(p: Param) -> Param:
    if p.type == REAL32:
        return Param(p.name, _f32(float(p.value)), p.type)
    return p


def _name(raw: Any) -> str:
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]


def _same_value(a: Value, b: Value) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)


def _value_message(p: Param, index: int, count: int, encoding: Encoding) -> Message:
    return mav.MAVLink_param_value_message(
        param_id=p.name.encode("ascii"),
        param_value=encode_value(p.value, p.type, encoding),
        param_type=p.type,
        param_count=count,
        param_index=index,
    )


# --------------------------------------------------------------------------------------------
# Vehicle role
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ParamChanged:
    """Vehicle: a PARAM_SET changed a parameter."""

    param: Param
    index: int
    previous: Value
    source: Address


@dataclass(frozen=True)
class ParamSetRefused:
    """Vehicle: a PARAM_SET for a known parameter was refused (type, range or veto)."""

    name: str
    reason: str  # "type" | "range" | "veto"
    source: Address


VetoHook = Callable[[str, Value], bool]


class ParamServer:
    """Vehicle role: a fixed, ordered set of parameters (index = position)."""

    def __init__(
        self,
        params: Sequence[Param],
        *,
        system_id: int = 1,
        component_id: int = 1,
        encoding: Encoding = "bytewise",
        on_set: VetoHook | None = None,
        autopilot: int | None = None,
        target_rule: TargetRule | None = None,
    ) -> None:
        if encoding not in ("bytewise", "cast"):
            raise InvalidParam(
                "<encoding>", f"encoding must be 'bytewise' or 'cast', got {encoding!r}"
            )
        self.system_id = system_id
        self.component_id = component_id
        self.encoding: Encoding = encoding
        self.on_set = on_set
        self.autopilot = autopilot
        self.target_rule = target_rule or rule_for(autopilot, "param")
        self._params: list[Param] = []
        self._index: dict[str, int] = {}
        for p in params:
            p.check(encoding)
            if p.name in self._index:
                raise InvalidParam(p.name, "duplicate name")
            self._index[p.name] = len(self._params)
            self._params.append(_normalise(p))
        if len(self._params) > 0xFFFF:
            raise InvalidParam("<list>", "more than 65535 parameters")
        self._out: list[Message] = []

    # -- vehicle-side API ----------------------------------------------------------------

    def params(self) -> tuple[Param, ...]:
        return tuple(self._params)

    def get(self, name: str) -> Param:
        try:
            return self._params[self._index[name]]
        except KeyError:
            raise InvalidParam(name, "no such parameter") from None

    def set_local(self, name: str, value: Value, *, notify: bool = True) -> None:
        """Change a parameter from the vehicle side (no veto); ``notify`` queues a PARAM_VALUE."""
        old = self.get(name)
        new = Param(name, value, old.type)
        new.check(self.encoding)
        i = self._index[name]
        self._params[i] = _normalise(new)
        if notify:
            self._out.append(self._value(i))

    # -- machine interface ---------------------------------------------------------------

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_deadline(self) -> float | None:
        return None

    def tick(self, now_s: float) -> list[ParamChanged | ParamSetRefused]:
        return []

    def _value(self, i: int) -> Message:
        return _value_message(self._params[i], i, len(self._params), self.encoding)

    def handle(self, msg: Message, now_s: float) -> list[ParamChanged | ParamSetRefused]:
        kind = msg.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            return []
        if not for_me(msg, self, self.target_rule):
            return []
        if kind == "PARAM_REQUEST_LIST":
            self._out.extend(self._value(i) for i in range(len(self._params)))
            return []
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index == -1:
                i = self._index.get(_name(msg.param_id))
            else:
                i = msg.param_index if 0 <= msg.param_index < len(self._params) else None
            if i is not None:
                self._out.append(self._value(i))
            return []
        return self._on_set(msg)

    def _on_set(self, msg: Message) -> list[ParamChanged | ParamSetRefused]:
        name = _name(msg.param_id)
        i = self._index.get(name)
        if i is None:
            return []
        source = source_of(msg)
        current = self._params[i]
        reason = ""
        value: Value | None = None
        if msg.param_type != current.type:
            reason = "type"
        else:
            value = decode_value(msg.param_value, current.type, self.encoding)
            if value is None:
                reason = "range"
            elif self.on_set is not None and not self.on_set(name, value):
                reason = "veto"
        if reason or value is None:
            self._out.append(self._value(i))
            return [ParamSetRefused(name, reason or "range", source)]
        new = Param(name, value, current.type)
        self._params[i] = _normalise(new)
        self._out.append(self._value(i))
        if _same_value(current.value, self._params[i].value):
            return []
        return [ParamChanged(self._params[i], i, current.value, source)]


# --------------------------------------------------------------------------------------------
# Ground role
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ParamConfig:
    timeout_s: float = 1.0  # read/set retry interval, and the wait for a list to start
    gap_timeout_s: float = 0.3  # a list stream counts as stopped after this silence
    retries: int = 3
    max_reads_per_round: int = 64  # missing indices re-requested per round


@dataclass(frozen=True)
class ParamListComplete:
    target_system: int
    target_component: int
    params: tuple[Param, ...]  # by index


@dataclass(frozen=True)
class ParamReadComplete:
    target_system: int
    target_component: int
    param: Param
    index: int
    count: int


@dataclass(frozen=True)
class ParamSetComplete:
    target_system: int
    target_component: int
    param: Param


@dataclass(frozen=True)
class ParamTransferFailed:
    target_system: int
    target_component: int
    operation: str  # "list" | "read" | "set"
    name: str  # the parameter ("" for a list, "#<index>" for a read by index)
    error: ParamError | ProtocolTimeout


ParamEvent = ParamListComplete | ParamReadComplete | ParamSetComplete | ParamTransferFailed


@dataclass
class _Op:
    operation: str
    target: Address
    name: str
    deadline_s: float
    retries_left: int
    message: Message | None = None  # what a retry resends (read/set)
    index: int = -1  # read by index
    requested: Value = 0  # set
    param_type: int = REAL32  # set
    encoding: Encoding = "bytewise"
    received: dict[int, Param] = field(default_factory=dict)  # list
    count: int = -1  # list
    progress: bool = False  # list: something new arrived since the last round


class ParamClient:
    """Ground role: list, read and set parameters on any number of vehicles."""

    def __init__(
        self,
        *,
        system_id: int = 255,
        component_id: int = 190,
        encoding: Encoding = "bytewise",
        config: ParamConfig | None = None,
    ) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.encoding: Encoding = encoding
        self.config = config or ParamConfig()
        self._ops: dict[tuple[Address, str, str], _Op] = {}
        self._out: list[Message] = []

    def _add(self, op: _Op) -> None:
        key = (op.target, op.operation, op.name)
        if key in self._ops:
            raise ParamError(op.name or "<list>", f"a {op.operation} is already running")
        self._ops[key] = op

    def start_list(
        self,
        *,
        target_system: int,
        target_component: int = 1,
        now_s: float,
        encoding: Encoding | None = None,
    ) -> None:
        op = _Op(
            "list",
            (target_system, target_component),
            "",
            now_s + self.config.timeout_s,
            self.config.retries,
            encoding=encoding or self.encoding,
        )
        op.message = targeted(mav.MAVLink_param_request_list_message, op.target)
        self._add(op)
        self._out.append(op.message)

    def start_read(
        self,
        name_or_index: str | int,
        *,
        target_system: int,
        target_component: int = 1,
        now_s: float,
        encoding: Encoding | None = None,
    ) -> None:
        if isinstance(name_or_index, int):
            if not 0 <= name_or_index <= 0x7FFF:
                raise InvalidParam(f"#{name_or_index}", "index outside 0..32767")
            name, index, raw = f"#{name_or_index}", name_or_index, b""
        else:
            Param(name_or_index, 0.0).check("bytewise")
            name, index, raw = name_or_index, -1, name_or_index.encode("ascii")
        op = _Op(
            "read",
            (target_system, target_component),
            name,
            now_s + self.config.timeout_s,
            self.config.retries,
            index=index,
            encoding=encoding or self.encoding,
        )
        op.message = targeted(
            mav.MAVLink_param_request_read_message, op.target, param_id=raw, param_index=index
        )
        self._add(op)
        self._out.append(op.message)

    def start_set(
        self,
        name: str,
        value: Value,
        param_type: int = REAL32,
        *,
        target_system: int,
        target_component: int = 1,
        now_s: float,
        encoding: Encoding | None = None,
    ) -> None:
        enc = encoding or self.encoding
        p = Param(name, value, param_type)
        p.check(enc)
        p = _normalise(p)
        op = _Op(
            "set",
            (target_system, target_component),
            name,
            now_s + self.config.timeout_s,
            self.config.retries,
            requested=p.value,
            param_type=param_type,
            encoding=enc,
        )
        op.message = targeted(
            mav.MAVLink_param_set_message,
            op.target,
            param_id=name.encode("ascii"),
            param_value=encode_value(p.value, param_type, enc),
            param_type=param_type,
        )
        self._add(op)
        self._out.append(op.message)

    def cancel(
        self, operation: str, name: str = "", *, target_system: int, target_component: int = 1
    ) -> bool:
        """Forget a running operation (``"list"``, ``"read"`` with the name or ``"#<index>"``,
        ``"set"`` with the name); no event, nothing sent. True if it was running."""
        key = ((target_system, target_component), operation, name)
        return self._ops.pop(key, None) is not None

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_deadline(self) -> float | None:
        return min((op.deadline_s for op in self._ops.values()), default=None)

    def busy(self) -> bool:
        return bool(self._ops)

    def tick(self, now_s: float) -> list[ParamEvent]:
        events: list[ParamEvent] = []
        for key, op in list(self._ops.items()):
            if op.deadline_s > now_s:
                continue
            if op.operation == "list" and op.count >= 0:
                self._list_round(key, op, now_s, events)
                continue
            if op.retries_left <= 0:
                del self._ops[key]
                error = ProtocolTimeout(
                    f"param {op.operation} {op.name}".rstrip(), retries=self.config.retries
                )
                events.append(ParamTransferFailed(*op.target, op.operation, op.name, error))
                continue
            op.retries_left -= 1
            op.deadline_s = now_s + self.config.timeout_s
            self._out.append(op.message)
        return events

    def _list_round(
        self, key: tuple[Address, str, str], op: _Op, now_s: float, events: list[ParamEvent]
    ) -> None:
        if op.progress:
            op.progress = False
            op.retries_left = self.config.retries
        elif op.retries_left <= 0:
            del self._ops[key]
            missing = op.count - len(op.received)
            error = ProtocolTimeout(
                f"param list ({missing} of {op.count} missing)", retries=self.config.retries
            )
            events.append(ParamTransferFailed(*op.target, "list", "", error))
            return
        else:
            op.retries_left -= 1
        missing_idx = [i for i in range(op.count) if i not in op.received]
        for i in missing_idx[: self.config.max_reads_per_round]:
            self._out.append(
                targeted(mav.MAVLink_param_request_read_message, op.target, param_id=b"",
                         param_index=i)
            )
        op.deadline_s = now_s + max(self.config.gap_timeout_s, self.config.timeout_s / 2)

    def handle(self, msg: Message, now_s: float) -> list[ParamEvent]:
        if msg.get_type() != "PARAM_VALUE":
            return []
        answered = targets_answered_by(source_of(msg))
        events: list[ParamEvent] = []
        name = _name(msg.param_id)
        for key, op in list(self._ops.items()):
            if op.target not in answered:
                continue
            if msg.param_type not in SUPPORTED_TYPES:
                continue
            value = decode_value(msg.param_value, msg.param_type, op.encoding)
            if value is None or not name:
                continue
            param = Param(name, value, msg.param_type)
            if op.operation == "list":
                self._on_list_value(key, op, param, msg, now_s, events)
            elif op.operation == "read":
                if (op.index >= 0 and msg.param_index == op.index) or (
                    op.index < 0 and name == op.name
                ):
                    del self._ops[key]
                    events.append(
                        ParamReadComplete(*op.target, param, msg.param_index, msg.param_count)
                    )
            elif name == op.name:
                del self._ops[key]
                if msg.param_type == op.param_type and _same_value(value, op.requested):
                    events.append(ParamSetComplete(*op.target, param))
                else:
                    error = ParamRejected(name, op.requested, value)
                    events.append(ParamTransferFailed(*op.target, "set", name, error))
        return events

    def _on_list_value(
        self,
        key: tuple[Address, str, str],
        op: _Op,
        param: Param,
        msg: Message,
        now_s: float,
        events: list[ParamEvent],
    ) -> None:
        if op.count < 0:
            if msg.param_count == 0:
                del self._ops[key]
                events.append(ParamListComplete(*op.target, ()))
                return
            op.count = msg.param_count
            op.retries_left = self.config.retries
        if msg.param_count != op.count or msg.param_index >= op.count:
            return  # an answer outside this list (PX4 uses index 65535 for such)
        if msg.param_index not in op.received:
            op.received[msg.param_index] = param
            op.progress = True
        op.deadline_s = now_s + self.config.gap_timeout_s
        if len(op.received) == op.count:
            del self._ops[key]
            events.append(
                ParamListComplete(*op.target, tuple(op.received[i] for i in range(op.count)))
            )
