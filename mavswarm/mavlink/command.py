"""The MAVLink command protocol, both roles, as sans-IO state machines.

Reference: the MAVLink developer guide, "Command Protocol"
(https://mavlink.io/en/services/command.html): ``COMMAND_LONG`` / ``COMMAND_INT`` answered by
``COMMAND_ACK``; the sender retries after a timeout, incrementing ``confirmation`` (COMMAND_LONG
only; COMMAND_INT has no such field); ``MAV_RESULT_IN_PROGRESS`` acks report progress of a
long-running command, and a final ack follows. Addressing (:mod:`mavswarm.mavlink.targeting`):
by default, and for ``autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA``, the guide's routing rule (a
command is for this system/component when ``target_system`` is its id or 0 and
``target_component`` is its id or 0), so a broadcast command is executed, as ArduPilot executes
it; for ``autopilot=MAV_AUTOPILOT_PX4`` PX4's ``evaluate_target_ok``: ``target_system`` must be
the own id, except for MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES and
MAV_CMD_REQUEST_PROTOCOL_VERSION, which are also taken as a broadcast, for any component.

Ground role, :class:`CommandClient`: ``send_long``/``send_int`` return a request id; one command
per (target system, target component, command id) may be in flight at a time (the ack names
only the command id), a second raises :class:`CommandBusy`. Each request ends in exactly one
:class:`CommandFinished` event: :class:`CommandAccepted` (a subclass) for ``MAV_RESULT_ACCEPTED``,
otherwise ``error`` holds a :class:`~mavswarm.mavlink.errors.CommandFailed` carrying the
MAV_RESULT, or a :class:`~mavswarm.mavlink.errors.ProtocolTimeout` (``result`` is None).
An IN_PROGRESS ack emits :class:`CommandProgress`, stops retransmission (as the guide asks) and
extends the deadline to ``progress_timeout_s`` after the latest IN_PROGRESS; with
``resend_in_progress=True`` the client resends (with a higher confirmation) when that deadline
passes, which a :class:`CommandServer` answers without re-running the command.

Vehicle role, :class:`CommandServer`: ``CommandServer(handler)`` with
``handler(CommandRequest) -> CommandReply``. Real autopilots (ArduPilot, PX4) simply execute
every command they receive; the server does the same, except where re-running would do harm:

* while a command is IN_PROGRESS, a repeat of it is answered with the IN_PROGRESS ack and does
  not start it a second time (a different command with the same id is TEMPORARILY_REJECTED);
* a COMMAND_LONG with ``confirmation > 0`` (a retry whose ack was lost) and the same parameters
  as a command that was ACCEPTED within ``retry_window_s`` of its last activity is answered with
  the recorded ack instead of running again.

Anything else runs the handler again: a repeat after a DENIED or FAILED answer gets a fresh
answer, and a repeated COMMAND_INT or ``confirmation == 0`` command (which carries no retry
marker) is executed like a new one, as the autopilots do. The record of a command is kept only
for ``retry_window_s`` after its last activity.

``retry_window_s`` (15 s) must exceed the client's whole retry span (with the defaults, four
sends ``progress_timeout_s`` = 3 s apart once IN_PROGRESS was seen); retries are measured from
the record's last activity (a receipt or an ack sent).

A handler may answer ``MAV_RESULT_IN_PROGRESS``: the server then resends that ack every
``progress_interval_s`` until the vehicle code reports the outcome with
:meth:`CommandServer.update`.
A different command with the same id from the same source while one is in progress gets
``MAV_RESULT_TEMPORARILY_REJECTED``.
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import CommandFailed, ProtocolError, ProtocolTimeout
from mavswarm.mavlink.targeting import (
    ROUTING,
    Address,
    Message,
    for_me,
    rule_for,
    source_of,
    targeted,
)

ACCEPTED: int = mav.MAV_RESULT_ACCEPTED
IN_PROGRESS: int = mav.MAV_RESULT_IN_PROGRESS


class CommandBusy(ProtocolError):
    """The same command to the same target is already in flight."""

    def __init__(self, key: tuple[int, int, int]) -> None:
        self.key = key
        super().__init__(f"command {key[2]} to {key[0]}/{key[1]} is already in flight")


class InvalidCommand(ProtocolError, ValueError):
    """Caller misuse: a parameter list, reply or request that MAVLink cannot carry."""


class CommandNotPending(ProtocolError):
    """``CommandServer.update`` for a command that is not in progress."""


def _command_name(command: int) -> str:
    entry = mav.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else str(command)


@dataclass(frozen=True)
class CommandConfig:
    timeout_s: float = 1.0
    retries: int = 3
    progress_timeout_s: float = 3.0
    resend_in_progress: bool = False


# --------------------------------------------------------------------------------------------
# Vehicle role
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CommandRequest:
    """A received command. For COMMAND_INT, ``param5``/``param6`` are the int ``x``/``y`` and
    ``param7`` is ``z``; ``frame`` is None for COMMAND_LONG."""

    command: int
    param1: float
    param2: float
    param3: float
    param4: float
    param5: float
    param6: float
    param7: float
    source_system: int
    source_component: int
    target_system: int
    target_component: int
    confirmation: int = 0
    frame: int | None = None

    @property
    def is_int(self) -> bool:
        return self.frame is not None

    @property
    def params(self) -> tuple[float, float, float, float, float, float, float]:
        return (
            self.param1,
            self.param2,
            self.param3,
            self.param4,
            self.param5,
            self.param6,
            self.param7,
        )

    @property
    def source(self) -> Address:
        """``(source_system, source_component)``: the station that sent the command (the
        ``source`` of the vehicle-side events)."""
        return (self.source_system, self.source_component)

    @property
    def key(self) -> tuple[int, int, int]:
        """(source system, source component, command): what an ack can be matched by."""
        return (self.source_system, self.source_component, self.command)

    @classmethod
    def from_message(cls, msg: Message) -> CommandRequest:
        src_sys, src_comp = source_of(msg)
        if msg.get_type() == "COMMAND_INT":
            return cls(
                msg.command,
                msg.param1,
                msg.param2,
                msg.param3,
                msg.param4,
                msg.x,
                msg.y,
                msg.z,
                src_sys,
                src_comp,
                msg.target_system,
                msg.target_component,
                0,
                msg.frame,
            )
        return cls(
            msg.command,
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.param5,
            msg.param6,
            msg.param7,
            src_sys,
            src_comp,
            msg.target_system,
            msg.target_component,
            msg.confirmation,
            None,
        )


@dataclass(frozen=True)
class CommandReply:
    """A handler's answer: a MAV_RESULT, the progress (0..100) for IN_PROGRESS, and
    ``result_param2`` (int32, command specific)."""

    result: int
    progress: int = 0
    result_param2: int = 0

    def check(self) -> None:
        if not (isinstance(self.result, int) and 0 <= self.result <= 0xFF):
            raise InvalidCommand(f"MAV_RESULT {self.result!r} is not a uint8")
        if not (isinstance(self.progress, int) and 0 <= self.progress <= 0xFF):
            raise InvalidCommand(f"progress {self.progress!r} is not a uint8")
        if not (isinstance(self.result_param2, int) and -(2**31) <= self.result_param2 < 2**31):
            raise InvalidCommand(f"result_param2 {self.result_param2!r} is not an int32")


Handler = Callable[[CommandRequest], CommandReply]


class CommandDispatcher:
    """A handler that dispatches on the command id; unknown ids go to ``fallback`` or are
    answered ``MAV_RESULT_UNSUPPORTED``."""

    def __init__(self, fallback: Handler | None = None) -> None:
        self._handlers: dict[int, Handler] = {}
        self.fallback = fallback

    def register(self, command: int, handler: Handler) -> None:
        self._handlers[command] = handler

    def __call__(self, request: CommandRequest) -> CommandReply:
        handler = self._handlers.get(request.command, self.fallback)
        if handler is None:
            return CommandReply(mav.MAV_RESULT_UNSUPPORTED)
        return handler(request)


@dataclass(frozen=True)
class CommandHandled:
    """Vehicle: the handler ran for ``request`` and answered ``reply``."""

    request: CommandRequest
    reply: CommandReply


@dataclass
class _Record:
    request: CommandRequest
    signature: tuple[Any, ...]
    reply: CommandReply
    last_confirmation: int
    first_rx_s: float
    last_activity_s: float
    next_progress_s: float | None = None  # set while IN_PROGRESS

    @property
    def in_progress(self) -> bool:
        return self.next_progress_s is not None


def _signature(msg: Message) -> tuple[Any, ...]:
    if msg.get_type() == "COMMAND_INT":
        return (
            "int",
            msg.frame,
            msg.current,
            msg.autocontinue,
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.x,
            msg.y,
            msg.z,
        )
    return (
        "long",
        msg.param1,
        msg.param2,
        msg.param3,
        msg.param4,
        msg.param5,
        msg.param6,
        msg.param7,
    )


def _same(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    # NaN parameters are common ("leave unchanged"), and NaN != NaN
    return len(a) == len(b) and all(
        x == y or (x != x and y != y) for x, y in zip(a, b, strict=True)
    )


class CommandServer:
    """Vehicle role: answers COMMAND_LONG/COMMAND_INT for this system/component."""

    def __init__(
        self,
        handler: Handler,
        *,
        system_id: int = 1,
        component_id: int = 1,
        retry_window_s: float = 15.0,
        progress_interval_s: float = 1.0,
        autopilot: int | None = None,
    ) -> None:
        self.handler = handler
        self.system_id = system_id
        self.component_id = component_id
        self.autopilot = autopilot
        self.retry_window_s = retry_window_s
        self.progress_interval_s = progress_interval_s
        self._records: dict[tuple[int, int, int], _Record] = {}
        self._out: list[Message] = []

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_deadline(self) -> float | None:
        times = [r.next_progress_s for r in self._records.values() if r.next_progress_s is not None]
        return min(times) if times else None

    def pending(self) -> list[CommandRequest]:
        """The commands currently IN_PROGRESS."""
        return [r.request for r in self._records.values() if r.in_progress]

    def tick(self, now_s: float) -> list[CommandHandled]:
        for rec in self._records.values():
            if rec.next_progress_s is not None and rec.next_progress_s <= now_s:
                rec.next_progress_s = now_s + self.progress_interval_s
                rec.last_activity_s = now_s
                self._ack(rec.request, rec.reply)
        return []

    def update(self, request: CommandRequest, reply: CommandReply, now_s: float) -> None:
        """Report progress (``IN_PROGRESS``) or the final result of a long-running command."""
        reply.check()
        rec = self._records.get(request.key)
        if rec is None or not rec.in_progress:
            raise CommandNotPending(f"{_command_name(request.command)} is not in progress")
        rec.reply = reply
        rec.last_activity_s = now_s
        rec.next_progress_s = (
            now_s + self.progress_interval_s if reply.result == IN_PROGRESS else None
        )
        self._ack(rec.request, reply)

    def _ack(self, request: CommandRequest, reply: CommandReply) -> None:
        self._out.append(
            targeted(
                mav.MAVLink_command_ack_message,
                request.source,
                command=request.command,
                result=reply.result,
                progress=reply.progress,
                result_param2=reply.result_param2,
            )
        )

    def handle(self, msg: Message, now_s: float) -> list[CommandHandled]:
        kind = msg.get_type()
        if kind not in ("COMMAND_LONG", "COMMAND_INT"):
            return []
        rule = rule_for(self.autopilot, "command", int(msg.command))
        if not for_me(msg, self, rule):
            return []
        request = CommandRequest.from_message(msg)
        signature = _signature(msg)
        rec = self._records.get(request.key)
        if rec is not None and self._is_duplicate(rec, request, signature, now_s):
            rec.last_activity_s = now_s
            rec.last_confirmation = max(rec.last_confirmation, request.confirmation)
            self._ack(rec.request, rec.reply)
            return []
        if rec is not None and rec.in_progress:
            self._ack(request, CommandReply(mav.MAV_RESULT_TEMPORARILY_REJECTED))
            return []
        reply = self.handler(request)
        reply.check()
        self._prune(now_s)
        self._records[request.key] = _Record(
            request,
            signature,
            reply,
            request.confirmation,
            now_s,
            now_s,
            now_s + self.progress_interval_s if reply.result == IN_PROGRESS else None,
        )
        self._ack(request, reply)
        return [CommandHandled(request, reply)]

    def _is_duplicate(
        self, rec: _Record, request: CommandRequest, signature: tuple[Any, ...], now_s: float
    ) -> bool:
        if not _same(rec.signature, signature):
            return False
        if rec.in_progress:
            return True
        return (
            not request.is_int
            and request.confirmation > 0
            and rec.reply.result == mav.MAV_RESULT_ACCEPTED
            and now_s - rec.last_activity_s <= self.retry_window_s
        )

    def _prune(self, now_s: float) -> None:
        horizon = self.retry_window_s
        if len(self._records) < 64:
            return
        for key in [
            k
            for k, r in self._records.items()
            if not r.in_progress and now_s - r.last_activity_s > horizon
        ]:
            del self._records[key]


# --------------------------------------------------------------------------------------------
# Ground role
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CommandProgress:
    """Ground: an IN_PROGRESS ack arrived (``progress`` 0..100, 255 = unknown)."""

    request_id: int
    command: int
    target_system: int
    target_component: int
    progress: int


@dataclass(frozen=True)
class CommandFinished:
    """Ground: the request ended. ``error`` is None only for MAV_RESULT_ACCEPTED (then the
    event is a :class:`CommandAccepted`); ``result`` is None after a timeout."""

    request_id: int
    command: int
    target_system: int
    target_component: int
    result: int | None
    result_param2: int = 0
    error: CommandFailed | ProtocolTimeout | None = None

    @property
    def accepted(self) -> bool:
        return self.error is None


@dataclass(frozen=True)
class CommandAccepted(CommandFinished):
    """Ground: the request ended with MAV_RESULT_ACCEPTED."""


CommandEvent = CommandProgress | CommandFinished


@dataclass
class _Pending:
    request_id: int
    key: tuple[int, int, int]
    message: Message
    retries_left: int
    retries: int
    timeout_s: float
    deadline_s: float
    in_progress: bool = False
    sent: int = 1


class CommandClient:
    """Ground role: sends commands, retries them, and reports their acks as events."""

    def __init__(
        self,
        *,
        system_id: int = 255,
        component_id: int = 190,
        config: CommandConfig | None = None,
    ) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.config = config or CommandConfig()
        self._pending: dict[tuple[int, int, int], _Pending] = {}
        self._ids = itertools.count(1)
        self._out: list[Message] = []

    def in_flight(self) -> list[int]:
        return [p.request_id for p in self._pending.values()]

    def send_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        target_system: int,
        target_component: int = 1,
        now_s: float,
        timeout_s: float | None = None,
        retries: int | None = None,
    ) -> int:
        """Send a COMMAND_LONG (``params`` are param1..7, missing ones 0) and return its id."""
        if len(params) > 7:
            raise InvalidCommand(f"COMMAND_LONG takes 7 params, got {len(params)}")
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        msg = targeted(
            mav.MAVLink_command_long_message,
            (target_system, target_component),
            command=command,
            confirmation=0,
            param1=p[0],
            param2=p[1],
            param3=p[2],
            param4=p[3],
            param5=p[4],
            param6=p[5],
            param7=p[6],
        )
        return self._start(msg, target_system, target_component, command, now_s, timeout_s, retries)

    def send_int(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        frame: int = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        x: int = 0,
        y: int = 0,
        z: float = 0.0,
        current: int = 0,
        autocontinue: int = 0,
        target_system: int,
        target_component: int = 1,
        now_s: float,
        timeout_s: float | None = None,
        retries: int | None = None,
    ) -> int:
        """Send a COMMAND_INT (``params`` are param1..4) and return its id."""
        if len(params) > 4:
            raise InvalidCommand(f"COMMAND_INT takes 4 float params, got {len(params)}")
        for name, value in (("x", x), ("y", y)):
            if not isinstance(value, int) or not -(2**31) <= value < 2**31:
                raise InvalidCommand(f"COMMAND_INT {name}={value!r} is not an int32")
        p = [float(v) for v in params] + [0.0] * (4 - len(params))
        msg = targeted(
            mav.MAVLink_command_int_message,
            (target_system, target_component),
            frame=frame,
            command=command,
            current=current,
            autocontinue=autocontinue,
            param1=p[0],
            param2=p[1],
            param3=p[2],
            param4=p[3],
            x=x,
            y=y,
            z=float(z),
        )
        return self._start(msg, target_system, target_component, command, now_s, timeout_s, retries)

    def _start(
        self,
        msg: Message,
        target_system: int,
        target_component: int,
        command: int,
        now_s: float,
        timeout_s: float | None,
        retries: int | None,
    ) -> int:
        for name, value, hi in (
            ("target_system", target_system, 0xFF),
            ("target_component", target_component, 0xFF),
            ("command", command, 0xFFFF),
        ):
            if not isinstance(value, int) or not 0 <= value <= hi:
                raise InvalidCommand(f"{name}={value!r} out of range")
        key = (target_system, target_component, command)
        if key in self._pending:
            raise CommandBusy(key)
        t = self.config.timeout_s if timeout_s is None else timeout_s
        r = self.config.retries if retries is None else retries
        request_id = next(self._ids)
        self._pending[key] = _Pending(request_id, key, msg, r, r, t, now_s + t)
        self._out.append(msg)
        return request_id

    def cancel(self, request_id: int) -> bool:
        """Forget a request (no event, nothing sent). True if it was in flight."""
        for key, p in self._pending.items():
            if p.request_id == request_id:
                del self._pending[key]
                return True
        return False

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_deadline(self) -> float | None:
        return min((p.deadline_s for p in self._pending.values()), default=None)

    def tick(self, now_s: float) -> list[CommandEvent]:
        events: list[CommandEvent] = []
        for key, p in list(self._pending.items()):
            if p.deadline_s > now_s:
                continue
            may_resend = not p.in_progress or self.config.resend_in_progress
            if p.retries_left > 0 and may_resend:
                p.retries_left -= 1
                p.sent += 1
                p.message = copy.copy(p.message)  # the drained one may still be queued
                if p.message.get_type() == "COMMAND_LONG":
                    p.message.confirmation = min(p.message.confirmation + 1, 0xFF)
                p.deadline_s = now_s + (
                    self.config.progress_timeout_s if p.in_progress else p.timeout_s
                )
                self._out.append(p.message)
                continue
            del self._pending[key]
            error = ProtocolTimeout(f"command {_command_name(key[2])}", retries=p.sent - 1)
            events.append(CommandFinished(p.request_id, key[2], key[0], key[1], None, 0, error))
        return events

    def _find(self, src: Address, command: int) -> _Pending | None:
        """The request an ack from ``src`` answers: one sent to ``src``, to its system with
        component 0, or as a broadcast (old autopilots answer those too)."""
        for key in (
            (src[0], src[1], command),
            (src[0], 0, command),
            (0, src[1], command),
            (0, 0, command),
        ):
            p = self._pending.get(key)
            if p is not None:
                return p
        return None

    def handle(self, msg: Message, now_s: float) -> list[CommandEvent]:
        if msg.get_type() != "COMMAND_ACK":
            return []
        # old autopilots leave the ack's target at 0
        if not for_me(msg, self, ROUTING):
            return []
        p = self._find(source_of(msg), msg.command)
        if p is None:
            return []
        ts, tc, command = p.key
        if msg.result == IN_PROGRESS:
            p.in_progress = True
            p.retries_left = p.retries
            p.deadline_s = now_s + self.config.progress_timeout_s
            return [CommandProgress(p.request_id, command, ts, tc, msg.progress)]
        del self._pending[p.key]
        if msg.result == ACCEPTED:
            return [CommandAccepted(p.request_id, command, ts, tc, ACCEPTED, msg.result_param2)]
        error = CommandFailed(command, msg.result, result_param2=msg.result_param2)
        return [
            CommandFinished(p.request_id, command, ts, tc, msg.result, msg.result_param2, error)
        ]


__all__ = [
    "CommandAccepted",
    "CommandBusy",
    "CommandClient",
    "CommandConfig",
    "CommandDispatcher",
    "CommandEvent",
    "CommandFinished",
    "CommandHandled",
    "CommandNotPending",
    "CommandProgress",
    "CommandReply",
    "CommandRequest",
    "CommandServer",
    "Handler",
    "InvalidCommand",
]
