"""The vehicle role of the MAVLink parameter protocol as a sans-IO state machine.

Reference: the MAVLink developer guide, "Parameter Protocol"
(https://mavlink.io/en/services/parameter.html).

Vehicle role, :class:`ParamServer`: ``PARAM_REQUEST_LIST`` queues every parameter as
``PARAM_VALUE`` (with ``param_index``/``param_count``); ``PARAM_REQUEST_READ`` reads by name
(``param_index == -1``) or by index; ``PARAM_SET`` checks the name, the type (must equal the
stored type; with ``autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA`` the message's type is ignored and
the value taken as the stored type, as ArduPilot does), the range of integer types and the
``on_set(name, value) -> bool`` veto hook, and answers ``PARAM_VALUE`` with the new value, or
with the current value when it refuses (as PX4 and ArduPilot do). Unknown names or indices get
no answer. Addressing (:mod:`mavswarm.mavlink.targeting`): by default (and with
``autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA``) the routing rule, so a broadcast (``target_system``
0) request or set is served, as ArduPilot serves it; with ``autopilot=MAV_AUTOPILOT_PX4`` only
``target_system`` equal to the own id, as PX4's ``MavlinkParametersManager``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.params.values import (
    Encoding,
    InvalidParam,
    Param,
    Value,
    decode_value,
    normalise,
    param_name,
    same_value,
    value_message,
)
from mavswarm.mavlink.targeting import (
    Address,
    Message,
    TargetRule,
    for_me,
    rule_for,
    source_of,
)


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


@functools.lru_cache(maxsize=8192)
def _check(p: Param, value_type: str, encoding: Encoding) -> None:
    """``p.check(encoding)``, once per distinct parameter (``value_type`` keeps 1 and 1.0
    apart); a swarm's vehicles mostly hold the same defaults."""
    p.check(encoding)


@functools.lru_cache(maxsize=64)
def _index_of(names: tuple[str, ...]) -> Mapping[str, int]:
    """name -> index of a parameter list, read-only and shared by every server with the same
    names (a swarm of one personality holds one index, not one per vehicle)."""
    index: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in index:
            raise InvalidParam(name, "duplicate name")
        index[name] = i
    return MappingProxyType(index)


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
        # ArduPilot's GCS_Param::handle_param_set looks the parameter up by name and sets it
        # with its own stored type, ignoring the message's param_type; PX4 refuses a mismatch
        self._any_type = autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        for p in params:
            _check(p, type(p.value).__name__, encoding)
        self._params: list[Param] = [normalise(p) for p in params]
        self._index = _index_of(tuple(p.name for p in self._params))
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
        self._params[i] = normalise(new)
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
        return value_message(self._params[i], i, len(self._params), self.encoding)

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
                i = self._index.get(param_name(msg.param_id))
            else:
                i = msg.param_index if 0 <= msg.param_index < len(self._params) else None
            if i is not None:
                self._out.append(self._value(i))
            return []
        return self._on_set(msg)

    def _on_set(self, msg: Message) -> list[ParamChanged | ParamSetRefused]:
        name = param_name(msg.param_id)
        i = self._index.get(name)
        if i is None:
            return []
        source = source_of(msg)
        current = self._params[i]
        reason = ""
        value: Value | None = None
        if msg.param_type != current.type and not self._any_type:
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
        self._params[i] = normalise(new)
        self._out.append(self._value(i))
        if same_value(current.value, self._params[i].value):
            return []
        return [ParamChanged(self._params[i], i, current.value, source)]
