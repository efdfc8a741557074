"""The MAVLink message-interval service, vehicle role.

Reference: the MAVLink developer guide, "Message Interval Protocol"
(https://mavlink.io/en/services/message_interval.html) and the ``MAV_CMD`` definitions in
``common.xml``:

* ``MAV_CMD_SET_MESSAGE_INTERVAL``: param1 = message id, param2 = interval in microseconds,
  ``-1`` disables the stream, ``0`` restores the default rate;
* ``MAV_CMD_GET_MESSAGE_INTERVAL`` (deprecated, still used): ACK, then ``MESSAGE_INTERVAL``;
* ``MAV_CMD_REQUEST_MESSAGE``: param1 = message id, sent once; ``param1 = 244``
  (``MESSAGE_INTERVAL``) with param2 = a message id is the modern form of GET.

``MESSAGE_INTERVAL.interval_us`` follows the spec: ``> 0`` the interval, ``-1`` disabled, ``0``
not available (not supported by this vehicle).

:class:`MessageIntervals` keeps the table; the vehicle asks :meth:`MessageIntervals.due` at each
step which message ids to send now (one-shot requests first, then streams by id) and builds
those messages itself. The defaults table (``msgid -> interval_us``, ``-1`` = off by default)
and the set of supported ids come from the caller. A request for an id outside ``supported``,
or with parameters that are not a valid id / interval, is answered ``MAV_RESULT_DENIED``
("supported command, invalid parameter value"). A stream more than one interval behind (the
caller skipped steps) is rescheduled from now instead of bursting.

Plug it into a :class:`~mavswarm.mavlink.command.CommandServer` with
``CommandServer(intervals.handler(other_handler))`` or ``intervals.install(dispatcher)``. It
sees only the commands the server accepted, so its addressing is the server's (the autopilot's
command rule, :mod:`mavswarm.mavlink.targeting`).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping

from mavswarm.mavlink.command import CommandDispatcher, CommandReply, CommandRequest, Handler
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ProtocolError

SET_MESSAGE_INTERVAL: int = mav.MAV_CMD_SET_MESSAGE_INTERVAL
GET_MESSAGE_INTERVAL: int = mav.MAV_CMD_GET_MESSAGE_INTERVAL
REQUEST_MESSAGE: int = mav.MAV_CMD_REQUEST_MESSAGE
MESSAGE_INTERVAL_ID: int = mav.MAVLINK_MSG_ID_MESSAGE_INTERVAL
COMMANDS: tuple[int, ...] = (SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE)

DISABLED = -1
NOT_AVAILABLE = 0
_INT32_MAX = 2**31 - 1
_TOLERANCE_S = 1e-6  # a stream is due up to 1 us early (float sums of intervals drift)


class InvalidInterval(ProtocolError, ValueError):
    """Caller misuse: a defaults table or interval that the protocol cannot express."""


def _msgid(x: float) -> int | None:
    if not math.isfinite(x) or x != int(x) or not 0 <= x <= 0xFFFF:
        return None
    return int(x)


class MessageIntervals:
    """The vehicle's table of message streams (intervals in microseconds)."""

    def __init__(
        self,
        defaults_us: Mapping[int, int],
        *,
        supported: Collection[int] | None = None,
        min_interval_us: int = 0,
    ) -> None:
        for msgid, interval in defaults_us.items():
            if not isinstance(msgid, int) or not 0 <= msgid <= 0xFFFF:
                raise InvalidInterval(f"message id {msgid!r} is not a uint16")
            if not isinstance(interval, int) or not (
                interval == DISABLED or 0 < interval <= _INT32_MAX
            ):
                raise InvalidInterval(
                    f"default interval {interval!r} for {msgid}: "
                    "expected -1 or a positive int32 (us)"
                )
        self.defaults_us = dict(defaults_us)
        self.supported = frozenset(supported) if supported is not None else frozenset(defaults_us)
        self.min_interval_us = min_interval_us
        self._interval_us: dict[int, int] = dict(self.defaults_us)
        self._next_s: dict[int, float | None] = {
            m: None for m, i in self._interval_us.items() if i > 0
        }
        self._once: list[int] = []
        self._out: list[mav.MAVLink_message] = []

    # -- queries -----------------------------------------------------------------------

    def interval_us(self, msgid: int) -> int:
        """The current interval (us), ``-1`` disabled, ``0`` not available."""
        if msgid not in self.supported:
            return NOT_AVAILABLE
        return self._interval_us.get(msgid, DISABLED)

    def streams(self) -> dict[int, int]:
        """The enabled streams: msgid -> interval (us)."""
        return {m: i for m, i in self._interval_us.items() if i > 0}

    # -- changes -----------------------------------------------------------------------

    def set_interval_us(self, msgid: int, interval_us: int) -> int:
        """Apply a SET_MESSAGE_INTERVAL; returns the MAV_RESULT."""
        if msgid not in self.supported or interval_us < DISABLED:
            return mav.MAV_RESULT_DENIED
        if interval_us == 0:
            interval_us = self.defaults_us.get(msgid, DISABLED)
        elif interval_us > 0:
            interval_us = min(max(interval_us, self.min_interval_us), _INT32_MAX)
        old = self._interval_us.get(msgid, DISABLED)
        self._interval_us[msgid] = interval_us
        if interval_us > 0:
            if old != interval_us or msgid not in self._next_s:
                self._next_s[msgid] = None  # due at the next call of due()
        else:
            self._next_s.pop(msgid, None)
        return mav.MAV_RESULT_ACCEPTED

    def request_once(self, msgid: int) -> int:
        """Apply a REQUEST_MESSAGE for ``msgid``; returns the MAV_RESULT."""
        if msgid not in self.supported:
            return mav.MAV_RESULT_DENIED
        if msgid not in self._once:
            self._once.append(msgid)
        return mav.MAV_RESULT_ACCEPTED

    def report(self, msgid: int) -> None:
        """Queue a MESSAGE_INTERVAL for ``msgid``."""
        self._out.append(
            mav.MAVLink_message_interval_message(
                message_id=msgid, interval_us=self.interval_us(msgid)
            )
        )

    # -- time --------------------------------------------------------------------------

    def due(self, now_s: float) -> list[int]:
        """The message ids to send at ``now_s`` (each at most once per call)."""
        out = list(self._once)
        self._once.clear()
        for msgid in sorted(self._next_s):
            t = self._next_s[msgid]
            interval_s = self._interval_us[msgid] * 1e-6
            if t is None or t <= now_s + _TOLERANCE_S:
                if msgid not in out:
                    out.append(msgid)
                nxt = (now_s if t is None else t) + interval_s
                if nxt <= now_s:  # more than one interval behind: no burst
                    nxt = now_s + interval_s
                self._next_s[msgid] = nxt
        return out

    def next_due_s(self) -> float | None:
        """When :meth:`due` next returns something (``-inf`` if something is due now)."""
        times = self._next_s.values()
        if self._once or None in times:
            return -math.inf
        return min(times) if times else None  # type: ignore[type-var]

    def drain(self) -> list[mav.MAVLink_message]:
        """The MESSAGE_INTERVAL messages to send (answers to GET / REQUEST_MESSAGE(244))."""
        out, self._out = self._out, []
        return out

    # -- command integration -----------------------------------------------------------

    def handle_command(self, request: CommandRequest) -> CommandReply | None:
        """Answer one of the three commands; None for any other command."""
        if request.command not in COMMANDS:
            return None
        msgid = _msgid(request.param1)
        if msgid is None:
            return CommandReply(mav.MAV_RESULT_DENIED)
        if request.command == SET_MESSAGE_INTERVAL:
            interval = request.param2
            if not math.isfinite(interval) or interval < -1 or interval > _INT32_MAX:
                return CommandReply(mav.MAV_RESULT_DENIED)
            return CommandReply(self.set_interval_us(msgid, round(interval)))
        if request.command == GET_MESSAGE_INTERVAL:
            self.report(msgid)
            return CommandReply(mav.MAV_RESULT_ACCEPTED)
        if msgid == MESSAGE_INTERVAL_ID:
            asked = _msgid(request.param2)
            if asked is None:
                return CommandReply(mav.MAV_RESULT_DENIED)
            self.report(asked)
            return CommandReply(mav.MAV_RESULT_ACCEPTED)
        return CommandReply(self.request_once(msgid))

    def handler(self, fallback: Handler | None = None) -> Handler:
        """A CommandServer handler: these three commands here, the rest to ``fallback``
        (``MAV_RESULT_UNSUPPORTED`` without one)."""

        def handle(request: CommandRequest) -> CommandReply:
            reply = self.handle_command(request)
            if reply is not None:
                return reply
            if fallback is None:
                return CommandReply(mav.MAV_RESULT_UNSUPPORTED)
            return fallback(request)

        return handle

    def install(self, dispatcher: CommandDispatcher) -> None:
        """Register the three commands with a dispatcher."""
        for command in COMMANDS:
            dispatcher.register(command, self._answer)

    def _answer(self, request: CommandRequest) -> CommandReply:
        reply = self.handle_command(request)
        return reply if reply is not None else CommandReply(mav.MAV_RESULT_UNSUPPORTED)
