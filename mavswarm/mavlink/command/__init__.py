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

Ground role: :class:`CommandClient` (retries, IN_PROGRESS, one command per target and id in
flight); vehicle role: :class:`CommandServer` (executes what it receives, except where
re-running would do harm). Each role is described in full in its module.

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
