"""Errors of the MAVLink core. Each carries the protocol data it is about."""

from __future__ import annotations

from mavswarm.errors import InputError, MavswarmError


class ProtocolError(MavswarmError):
    """Base of every error raised by the MAVLink core."""


class ProtocolTimeout(ProtocolError, TimeoutError):
    """A transaction ran out of retries or time. ``what`` names it (``"mission upload"``)."""

    def __init__(self, what: str, *, retries: int = 0) -> None:
        self.what = what
        self.retries = retries
        super().__init__(f"{what}: timed out after {retries} retries")


class CommandFailed(ProtocolError):
    """A COMMAND_ACK other than MAV_RESULT_ACCEPTED. ``result`` is the MAV_RESULT value."""

    def __init__(self, command: int, result: int, *, result_param2: int = 0) -> None:
        from mavswarm.mavlink.dialect import mavlink as mav

        self.command = command
        self.result = result
        self.result_param2 = result_param2
        cmd = mav.enums["MAV_CMD"].get(command)
        res = mav.enums["MAV_RESULT"].get(result)
        super().__init__(f"{cmd.name if cmd else command} failed: {res.name if res else result}")


class MissionFailed(ProtocolError):
    """A mission transfer ended with a MISSION_ACK other than MAV_MISSION_ACCEPTED."""

    def __init__(self, mission_type: int, result: int, what: str = "mission transfer") -> None:
        from mavswarm.mavlink.dialect import mavlink as mav

        self.mission_type = mission_type
        self.result = result
        res = mav.enums["MAV_MISSION_RESULT"].get(result)
        super().__init__(f"{what} (type {mission_type}) failed: {res.name if res else result}")


class MissionConflict(MissionFailed):
    """An upload the vehicle ended, or holds, differently from what this station sent: another
    station with the same system and component ids was uploading at the same time (the vehicle
    cannot tell two such senders apart). ``problem`` says what did not match; ``result`` is
    ``MAV_MISSION_ERROR``. Give each ground station its own ids (docs/protocol-core.md)."""

    def __init__(self, mission_type: int, problem: str) -> None:
        from mavswarm.mavlink.dialect import mavlink as mav

        super().__init__(mission_type, int(mav.MAV_MISSION_ERROR), "mission upload")
        self.problem = problem
        self.args = (
            f"mission upload (type {mission_type}) failed: {problem}; is another "
            "ground station using the same system/component ids?",
        )


class SigningError(ProtocolError):
    """Bad signing configuration (key length, link id)."""


class ParamError(ProtocolError):
    """A parameter operation failed. ``name`` is the parameter id."""

    def __init__(self, name: str, problem: str) -> None:
        self.name = name
        super().__init__(f"parameter {name!r}: {problem}")


class LinkLost(ProtocolError):
    """No HEARTBEAT from a system within the configured silence. ``last_heard_s`` is when its
    last HEARTBEAT arrived (the connection's clock, ``loop.time()``), when known."""

    def __init__(
        self, system_id: int, silence_s: float, *, last_heard_s: float | None = None
    ) -> None:
        self.system_id = system_id
        self.silence_s = silence_s
        self.last_heard_s = last_heard_s
        super().__init__(f"system {system_id}: link lost after {silence_s:.1f} s of silence")


class ConnectionStringError(ProtocolError, InputError):
    """A connection string (``udpin:0.0.0.0:14550``) that cannot be parsed. ``source`` is the
    string, ``problem`` what is wrong with it."""

    def __init__(self, url: str, problem: str) -> None:
        self.url = url
        InputError.__init__(self, problem, source=repr(url))


class TransportError(ProtocolError, OSError):
    """A transport could not be opened or failed (bind, connect, serial port)."""


class TransportClosed(ProtocolError, ConnectionError):
    """The transport was closed (by us or by the peer) while waiting for data."""


class UnknownMode(ProtocolError, ValueError):
    """A flight-mode name the vehicle's autopilot does not have. ``known`` lists the names."""

    def __init__(self, name: str, autopilot: int, known: list[str]) -> None:
        self.name = name
        self.autopilot = autopilot
        self.known = known
        super().__init__(
            f"unknown flight mode {name!r} for autopilot {autopilot}; known: {', '.join(known)}"
        )


class VehicleNotFound(ProtocolError, LookupError):
    """A vehicle (system id) that has not been heard from."""

    def __init__(self, system_id: int) -> None:
        self.system_id = system_id
        super().__init__(f"no vehicle with system id {system_id} has been heard")
