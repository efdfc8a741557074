"""The vehicle role of the MAVLink command protocol as a sans-IO state machine.

Reference: the MAVLink developer guide, "Command Protocol"
(https://mavlink.io/en/services/command.html); ArduPilot's
``GCS_MAVLINK::handle_command_*`` and PX4's ``evaluate_target_ok`` for what the guide leaves to
the autopilot (addressing: :mod:`mavswarm.mavlink.targeting`).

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

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mavswarm.mavlink.command.common import IN_PROGRESS, InvalidCommand, command_name
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ProtocolError
from mavswarm.mavlink.targeting import (
    Address,
    Message,
    for_me,
    rule_for,
    source_of,
    targeted,
)


class CommandNotPending(ProtocolError):
    """``CommandServer.update`` for a command that is not in progress."""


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
            raise CommandNotPending(f"{command_name(request.command)} is not in progress")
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
