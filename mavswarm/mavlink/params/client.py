"""The ground role of the MAVLink parameter protocol as a sans-IO state machine.

Reference: the MAVLink developer guide, "Parameter Protocol"
(https://mavlink.io/en/services/parameter.html).

Ground role, :class:`ParamClient`: ``start_list`` collects the whole list; when the stream stops
(``gap_timeout_s``) it re-requests the missing indices one by one with ``PARAM_REQUEST_READ``
and fails only after ``retries`` rounds in a row bring nothing new. ``start_read`` and
``start_set`` retry every ``timeout_s``; a set is confirmed by a ``PARAM_VALUE`` carrying the
requested value, and a ``PARAM_VALUE`` with another value ends it with :class:`ParamRejected`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ParamError, ProtocolTimeout
from mavswarm.mavlink.params.values import (
    REAL32,
    SUPPORTED_TYPES,
    Encoding,
    InvalidParam,
    Param,
    ParamRejected,
    Value,
    decode_value,
    encode_value,
    normalise,
    param_name,
    same_value,
)
from mavswarm.mavlink.targeting import (
    Address,
    Message,
    source_of,
    targeted,
    targets_answered_by,
)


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
        p = normalise(p)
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
                targeted(
                    mav.MAVLink_param_request_read_message, op.target, param_id=b"", param_index=i
                )
            )
        op.deadline_s = now_s + max(self.config.gap_timeout_s, self.config.timeout_s / 2)

    def handle(self, msg: Message, now_s: float) -> list[ParamEvent]:
        if msg.get_type() != "PARAM_VALUE":
            return []
        answered = targets_answered_by(source_of(msg))
        events: list[ParamEvent] = []
        name = param_name(msg.param_id)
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
                if msg.param_type == op.param_type and same_value(value, op.requested):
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
