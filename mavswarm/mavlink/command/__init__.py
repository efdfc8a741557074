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

The package, by role: :mod:`.common` (result codes, the shared error), :mod:`.server`
(:class:`CommandServer`, the vehicle role), :mod:`.client` (:class:`CommandClient`, the ground
role). Every public name is re-exported here.
"""

from mavswarm.mavlink.command.client import (
    CommandAccepted,
    CommandBusy,
    CommandClient,
    CommandConfig,
    CommandEvent,
    CommandFinished,
    CommandProgress,
)
from mavswarm.mavlink.command.common import ACCEPTED, IN_PROGRESS, InvalidCommand
from mavswarm.mavlink.command.server import (
    CommandDispatcher,
    CommandHandled,
    CommandNotPending,
    CommandReply,
    CommandRequest,
    CommandServer,
    Handler,
)

__all__ = [
    "ACCEPTED",
    "IN_PROGRESS",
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
