"""What both roles of the MAVLink command protocol share: the MAV_RESULT codes they test,
the caller-misuse error, a command's name for messages.

Reference: the MAVLink developer guide, "Command Protocol"
(https://mavlink.io/en/services/command.html).
"""

from __future__ import annotations

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ProtocolError

ACCEPTED: int = mav.MAV_RESULT_ACCEPTED
IN_PROGRESS: int = mav.MAV_RESULT_IN_PROGRESS


class InvalidCommand(ProtocolError, ValueError):
    """Caller misuse: a parameter list, reply or request that MAVLink cannot carry."""


def command_name(command: int) -> str:
    entry = mav.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else str(command)
