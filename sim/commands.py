"""The vehicle's answers to COMMAND_LONG / COMMAND_INT: one handler per command, registered on
the protocol core's :class:`~mavswarm.mavlink.command.CommandDispatcher` (commands nobody
registered are answered ``MAV_RESULT_UNSUPPORTED`` by the dispatcher).

The handlers translate a command's parameters and call the vehicle's public methods; the
autopilot-specific choices are the vehicle's rules (:mod:`sim.flight.rules`). References:
ArduPilot's ``GCS_MAVLINK::handle_command_*`` and PX4's ``Commander::handle_command`` for the
answer to each command.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from mavswarm.mavlink import command as mcmd
from mavswarm.mavlink import intervals as mint
from mavswarm.mavlink import mission as mmis
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.targeting import Message
from sim import telemetry as tm
from sim.personality import Behaviour
from sim.vehicle import ACCEPTED, FAILED, FORCE_MAGIC, UNSUPPORTED, Vehicle

CommandHandler = Callable[[mcmd.CommandRequest], int]  # -> MAV_RESULT

CAMERA_COMMANDS = (  # what ArduCopter's autopilot passes on to its camera (AP_Camera)
    mav.MAV_CMD_DO_DIGICAM_CONTROL,
    mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
    mav.MAV_CMD_IMAGE_START_CAPTURE,
    mav.MAV_CMD_IMAGE_STOP_CAPTURE,
)
_INT32_MAX = 2**31 - 1
_NAN_AS_INT = 0x7FF80000


class VehicleCommands:
    """The command handler of one vehicle's :class:`~mavswarm.mavlink.command.CommandServer`.

    ``mission`` and ``intervals`` are the vehicle's protocol machines, ``sources`` what the
    telemetry builders read, ``send`` queues a message (HOME_POSITION, AUTOPILOT_VERSION)."""

    def __init__(
        self,
        vehicle: Vehicle,
        mission: mmis.MissionServer,
        intervals: mint.MessageIntervals,
        sources: tm.Sources,
        send: Callable[[Message], None],
    ) -> None:
        self.v = vehicle
        self.mission = mission
        self.intervals = intervals
        self.sources = sources
        self.send = send
        self.dispatcher = mcmd.CommandDispatcher()
        handlers: dict[int, CommandHandler] = {
            mav.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            mav.MAV_CMD_DO_SET_MODE: self.set_mode,
            mav.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            mav.MAV_CMD_NAV_LAND: self.land,
            mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.return_to_launch,
            mav.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            mav.MAV_CMD_MISSION_START: self.mission_start,
            mav.MAV_CMD_DO_SET_MISSION_CURRENT: self.set_mission_current,
            mav.MAV_CMD_DO_PAUSE_CONTINUE: self.pause_continue,
            mav.MAV_CMD_DO_REPOSITION: self.reposition,
            mav.MAV_CMD_DO_SET_HOME: self.set_home,
            mav.MAV_CMD_CONDITION_YAW: self.condition_yaw,
            mav.MAV_CMD_GET_HOME_POSITION: self.get_home_position,
            mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.autopilot_capabilities,
            mav.MAV_CMD_SET_MESSAGE_INTERVAL: self.message_interval,
            mav.MAV_CMD_GET_MESSAGE_INTERVAL: self.message_interval,
            mav.MAV_CMD_REQUEST_MESSAGE: self.message_interval,
        }
        if vehicle.rules.injects_failures:  # PX4's failure injection (SYS_FAILURE_EN)
            handlers[mav.MAV_CMD_INJECT_FAILURE] = self.inject_failure
        if vehicle.rules.forwards_camera_commands:  # ArduPilot's AP_Camera
            for cmd in CAMERA_COMMANDS:
                handlers[cmd] = self.camera_command
        if vehicle.rules.loiter_unlim_holds:  # PX4: "hold" as a command
            handlers[mav.MAV_CMD_NAV_LOITER_UNLIM] = self.loiter_unlim
        if any(m.behaviour is Behaviour.ORBIT for m in vehicle.p.modes):  # PX4's Orbit mode
            handlers[mav.MAV_CMD_DO_ORBIT] = self.orbit
        for command, handler in handlers.items():
            self.dispatcher.register(command, _as_reply(handler))

    def __call__(self, req: mcmd.CommandRequest) -> mcmd.CommandReply:
        try:
            return self.dispatcher(req)
        except (ValueError, OverflowError):  # a parameter no number can stand for
            return mcmd.CommandReply(int(mav.MAV_RESULT_DENIED))

    # -- helpers -----------------------------------------------------------------------------

    def _latlon(self, req: mcmd.CommandRequest) -> tuple[float, float, float]:
        """Latitude, longitude (deg) and altitude of a positional command (LONG or INT)."""
        if req.is_int:
            lat = req.param5 / 1e7 if req.param5 else math.nan
            lon = req.param6 / 1e7 if req.param6 else math.nan
        else:
            lat, lon = req.param5, req.param6
            if lat == 0 and lon == 0:
                lat = lon = math.nan
        alt = req.param7
        if (
            req.is_int
            and req.frame
            in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            and math.isfinite(alt)
        ):
            alt = self.sources.geo.alt0_m - float(self.v.home_ned[2]) + alt
        return lat, lon, alt

    def _switch(self, mode_name: str) -> int:
        return self.v.try_mode(self.v.p.mode(mode_name).custom_mode)

    # -- the handlers ------------------------------------------------------------------------

    def arm_disarm(self, req: mcmd.CommandRequest) -> int:
        force = abs(req.param2 - FORCE_MAGIC) < 0.5
        return self.v.arm(force) if req.param1 >= 0.5 else self.v.disarm(force)

    def set_mode(self, req: mcmd.CommandRequest) -> int:
        custom = self.v.p.requested_mode(req.param1, req.param2, req.param3)
        return UNSUPPORTED if custom is None else self.v.try_mode(custom)

    def takeoff(self, req: mcmd.CommandRequest) -> int:
        v = self.v
        alt = req.param7
        if v.rules.takeoff_alt_is_amsl or (
            req.is_int and req.frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT)
        ):
            # PX4 reads param7 as AMSL altitude (NaN: MIS_TAKEOFF_ALT)
            home_amsl = self.sources.geo.alt0_m - float(v.home_ned[2])
            alt = alt - home_amsl if math.isfinite(alt) else math.nan
        return v.takeoff(alt)

    def camera_command(self, req: mcmd.CommandRequest) -> int:
        """ArduCopter: a camera command to the autopilot drives its camera, as the mission item
        does (UNSUPPORTED without a camera; only when addressed to component 1, so that a
        broadcast the camera answers itself is not run twice)."""
        hook = self.v.mission_do_hook
        if hook is None or req.target_component != mav.MAV_COMP_ID_AUTOPILOT1:
            return UNSUPPORTED
        p5 = req.param5 if math.isfinite(req.param5) else 0.0
        it = mmis.MissionItem(
            frame=mav.MAV_FRAME_MISSION,
            command=req.command,
            param1=req.param1,
            param2=req.param2,
            param3=req.param3,
            param4=req.param4,
            x=int(max(-(2**31), min(2**31 - 1, round(p5)))),
            z=req.param7,
        )
        result = hook(it)
        return int(result) if isinstance(result, int) else FAILED

    def land(self, req: mcmd.CommandRequest) -> int:
        return self._switch(self.v.p.land_mode)

    def return_to_launch(self, req: mcmd.CommandRequest) -> int:
        return self._switch(self.v.p.rtl_mode)

    def loiter_unlim(self, req: mcmd.CommandRequest) -> int:
        return self._switch(self.v.p.hold_mode)

    def change_speed(self, req: mcmd.CommandRequest) -> int:
        return self.v.set_speed(req.param2)

    def mission_start(self, req: mcmd.CommandRequest) -> int:
        v = self.v
        first = int(req.param1) if math.isfinite(req.param1) else 0
        items = self.mission.items(mmis.MISSION)
        if not items:
            return v.rules.mission_start_empty_result
        if 0 < first < len(items):
            self.mission.set_current(first)
        result = self._switch(v.p.mission_mode)
        if result == ACCEPTED and v.armed:
            v.mission_current_changed(self.mission.current_seq)
            v.start_mission()
        return result

    def set_mission_current(self, req: mcmd.CommandRequest) -> int:
        seq = int(req.param1)
        if not 0 <= seq < len(self.mission.items(mmis.MISSION)):
            return mav.MAV_RESULT_DENIED
        self.mission.set_current(seq)
        self.v.mission_current_changed(seq)
        return ACCEPTED

    def pause_continue(self, req: mcmd.CommandRequest) -> int:
        return self.v.pause_mission(req.param1 < 0.5)

    def reposition(self, req: mcmd.CommandRequest) -> int:
        lat, lon, alt = self._latlon(req)
        return self.v.reposition(lat, lon, alt, req.param1, req.param4)

    def set_home(self, req: mcmd.CommandRequest) -> int:
        lat, lon, alt = self._latlon(req)
        return self.v.set_home(req.param1, lat, lon, alt)

    def condition_yaw(self, req: mcmd.CommandRequest) -> int:
        return self.v.condition_yaw(req.param1, req.param3, relative=req.param4 >= 0.5)

    def orbit(self, req: mcmd.CommandRequest) -> int:
        """MAV_CMD_DO_ORBIT (PX4 only; ArduCopter 4.5 has no handler: UNSUPPORTED). As PX4's
        MavlinkReceiver reads COMMAND_INT: x/y both INT32_MAX mean "no centre" (NaN), both
        0x7ff80000 (a NaN sent as an int) are DENIED, and ``z`` is taken as the AMSL altitude
        whatever the frame (MAVSDK's ``do_orbit`` sends GLOBAL_RELATIVE_ALT with an AMSL z)."""
        lat, lon = req.param5, req.param6
        if req.is_int:
            if req.param5 == _NAN_AS_INT and req.param6 == _NAN_AS_INT:
                return mav.MAV_RESULT_DENIED
            if req.param5 == _INT32_MAX and req.param6 == _INT32_MAX:
                lat = lon = math.nan
            else:
                lat, lon = req.param5 / 1e7, req.param6 / 1e7
        return self.v.orbit(req.param1, req.param2, req.param3, lat, lon, req.param7)

    def inject_failure(self, req: mcmd.CommandRequest) -> int:
        """PX4: DENIED while SYS_FAILURE_EN is 0 (Commander), else the simulated unit's answer
        (ACCEPTED, or UNSUPPORTED for a unit or type the stub does not simulate)."""
        if self.v.param("SYS_FAILURE_EN") < 0.5:
            return mav.MAV_RESULT_DENIED
        return self.v.inject_failure(int(req.param1), int(req.param2), int(req.param3))

    def get_home_position(self, req: mcmd.CommandRequest) -> int:
        if not self.v.home_set:
            return FAILED
        self.send(tm.home_position(self.v, self.sources))
        return ACCEPTED

    def autopilot_capabilities(self, req: mcmd.CommandRequest) -> int:
        self.send(tm.autopilot_version(self.v))
        return ACCEPTED

    def message_interval(self, req: mcmd.CommandRequest) -> int:
        """SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL and REQUEST_MESSAGE (the core's
        interval table), with the autopilots' exceptions."""
        if (
            req.command == mav.MAV_CMD_REQUEST_MESSAGE
            and not self.v.home_set
            and req.param1 == mav.MAVLINK_MSG_ID_HOME_POSITION
        ):
            return FAILED  # no home before the first fix (both autopilots refuse)
        if (
            req.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL
            and self.v.rules.heartbeat_interval_fixed
            and req.param1 == mav.MAVLINK_MSG_ID_HEARTBEAT
        ):
            return FAILED  # PX4's MavlinkReceiver::set_message_interval: HEARTBEAT is fixed
        msgid = req.param1
        if (
            req.command in (mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_CMD_REQUEST_MESSAGE)
            and math.isfinite(msgid)
            and msgid == int(msgid)
            and 0 <= msgid <= 0xFFFFFF
            and int(msgid) not in self.intervals.supported
        ):
            return self.v.rules.unknown_message_result  # a message this vehicle cannot produce
        reply = self.intervals.handle_command(req)
        return int(reply.result) if reply is not None else UNSUPPORTED


def _as_reply(handler: CommandHandler) -> mcmd.Handler:
    def reply(req: mcmd.CommandRequest) -> mcmd.CommandReply:
        return mcmd.CommandReply(int(handler(req)))

    return reply
