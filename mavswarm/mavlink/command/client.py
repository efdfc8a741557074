"""The ground role of the MAVLink command protocol as a sans-IO state machine.

Reference: the MAVLink developer guide, "Command Protocol"
(https://mavlink.io/en/services/command.html).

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
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

from mavswarm.mavlink.command.common import ACCEPTED, IN_PROGRESS, InvalidCommand, command_name
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import CommandFailed, ProtocolError, ProtocolTimeout
from mavswarm.mavlink.targeting import (
    ROUTING,
    Address,
    Message,
    for_me,
    source_of,
    targeted,
)


class CommandBusy(ProtocolError):
    """The same command to the same target is already in flight."""

    def __init__(self, key: tuple[int, int, int]) -> None:
        self.key = key
        super().__init__(f"command {key[2]} to {key[0]}/{key[1]} is already in flight")


@dataclass(frozen=True)
class CommandConfig:
    timeout_s: float = 1.0
    retries: int = 3
    progress_timeout_s: float = 3.0
    resend_in_progress: bool = False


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
            error = ProtocolTimeout(f"command {command_name(key[2])}", retries=p.sent - 1)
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
