"""The MAVLink face of one simulated vehicle: the protocol core's vehicle roles (missions,
commands, parameters, message intervals) wired to the :class:`~sim.vehicle.Vehicle` controller,
plus the messages the core leaves to the vehicle (SET_MODE, SET_POSITION_TARGET_*, TIMESYNC,
REQUEST_DATA_STREAM) and the telemetry schedule.

The node is sans-IO like the core: :meth:`VehicleNode.handle` takes a decoded message,
:meth:`VehicleNode.telemetry` queues what is due, :meth:`VehicleNode.drain` hands out the
messages to send (the server encodes them with this vehicle's system id, component 1).

References: the MAVLink command, mission, parameter and message-interval microservices;
ArduPilot's ``GCS_MAVLINK::handle_command_*`` and PX4's ``Commander::handle_command`` for the
answers to each command; ArduPilot's stream groups (``GCS_MAVLINK::handle_request_data_stream``)
for REQUEST_DATA_STREAM.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from mavswarm.mavlink import command as mcmd
from mavswarm.mavlink import intervals as mint
from mavswarm.mavlink import mission as mmis
from mavswarm.mavlink import params as mpar
from mavswarm.mavlink.dialect import mavlink as mav
from sim import telemetry as tm
from sim.flight.base import AutopilotRules
from sim.personality import Behaviour
from sim.vehicle import ACCEPTED, FAILED, FORCE_MAGIC, UNSUPPORTED, Vehicle

Message = Any
COMPONENT_ID = mav.MAV_COMP_ID_AUTOPILOT1


class NodeContext(tm.Sources, Protocol):
    """What a node needs from the swarm around it: the telemetry sources and fault
    containment (:class:`sim.swarm.Swarm` is one)."""

    def fault(self, v: Vehicle, where: str, exc: BaseException, *, fatal: bool = False) -> None:
        """Record an exception raised for ``v`` (``where``: what it was doing)."""
        ...

# ArduPilot's stream groups (GCS_Common.cpp, ap_message lists), reduced to what the stub sends
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: (
        mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_GPS_RAW_INT,
        mav.MAVLINK_MSG_ID_MISSION_CURRENT, mav.MAVLINK_MSG_ID_BATTERY_STATUS,
        mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    mav.MAV_DATA_STREAM_POSITION: (
        mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    mav.MAV_DATA_STREAM_EXTRA1: (mav.MAVLINK_MSG_ID_ATTITUDE,),
    mav.MAV_DATA_STREAM_EXTRA2: (mav.MAVLINK_MSG_ID_VFR_HUD,),
    mav.MAV_DATA_STREAM_EXTRA3: (mav.MAVLINK_MSG_ID_SYSTEM_TIME,
                                 mav.MAVLINK_MSG_ID_OBSTACLE_DISTANCE),
}


# The vehicle side of the mission protocol gives up later than the guide's ground-side
# defaults, as the autopilots do (the numbers are the rules'): PX4's MavlinkMissionManager
# re-requests every 250 ms until its 5 s protocol timeout; ArduPilot's MissionItemProtocol
# re-requests after 1 s and allows 8 s for an upload.
def _mission_timing(rules: AutopilotRules) -> mmis.MissionConfig:
    return mmis.MissionConfig(timeout_s=rules.mission_timeout_s,
                              item_timeout_s=rules.mission_item_timeout_s,
                              retries=rules.mission_retries)


def _typed(value: float, param_type: int) -> int | float:
    return float(value) if param_type == mav.MAV_PARAM_TYPE_REAL32 else round(value)


class VehicleNode:
    """Protocol machines and telemetry of one vehicle."""

    def __init__(self, context: NodeContext, vehicle: Vehicle, *, min_interval_s: float) -> None:
        self.sw = context
        self.v = vehicle
        sysid = vehicle.system_id
        self.system_id = sysid
        self.out: list[Message] = []
        self.mission = mmis.MissionServer(system_id=sysid, component_id=COMPONENT_ID,
                                          validator=self._validate_mission,
                                          config=_mission_timing(vehicle.rules),
                                          autopilot=vehicle.p.autopilot)
        self.commands = mcmd.CommandServer(self._on_command, system_id=sysid,
                                           component_id=COMPONENT_ID,
                                           autopilot=vehicle.p.autopilot)
        self.params = mpar.ParamServer(
            [mpar.Param(p.name, _typed(vehicle.params[p.name], p.type), p.type)
             for p in vehicle.p.params],
            system_id=sysid, component_id=COMPONENT_ID, on_set=self._on_param_set,
            encoding=vehicle.rules.param_encoding,
            autopilot=vehicle.p.autopilot)
        self.intervals = mint.MessageIntervals(
            {k: (round(v * 1e6) if v > 0 else mint.DISABLED)
             for k, v in tm.DEFAULT_INTERVALS_S.items()},
            supported=set(self._builders()),
            min_interval_us=round(min_interval_s * 1e6))
        self.machines: tuple[Any, ...] = (self.mission, self.commands, self.params)
        self.last_gcs_heartbeat_s: float | None = None
        self.last_statustext = 0

    # -- incoming ----------------------------------------------------------------------------

    def accepts(self, msg: Message) -> bool:
        """Whether a message is for this vehicle (untargeted, or targeted at its system id)."""
        ts = getattr(msg, "target_system", 0)
        return ts in (0, self.system_id)

    def handle(self, msg: Message) -> None:
        if not self.accepts(msg):
            return
        now = self.sw.clock.now_s
        kind = msg.get_type()
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            if msg.target_component not in (0, COMPONENT_ID):
                return
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                self.v.setpoint_local(msg)
            else:
                self.v.setpoint_global(msg)
            return
        if kind == "HEARTBEAT":
            if msg.type == mav.MAV_TYPE_GCS:
                self.last_gcs_heartbeat_s = now
            return
        if kind == "SET_MODE":
            self._on_set_mode(msg)
            return
        if kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request; a reply (tc1 != 0) is for whoever asked
                self.out.append(tm.timesync_reply(now, msg))
            return
        if kind == "PARAM_SET" and self.v.rules.ignores_nonfinite_param_set \
                and not math.isfinite(msg.param_value):
            return  # GCS_MAVLINK::handle_param_set ignores NaN and infinities: no answer
        if kind == "REQUEST_DATA_STREAM" and self.v.rules.serves_data_streams:
            self._on_request_data_stream(msg)
            return
        for machine in self.machines:
            for event in machine.handle(msg, now):
                self._on_event(event)
        self._collect()

    def _on_event(self, event: Any) -> None:
        if isinstance(event, mmis.MissionReplaced | mmis.MissionCleared) \
                and event.mission_type == mmis.MISSION:
            self.v.mission_replaced()
        elif isinstance(event, mmis.CurrentChanged):
            self.v.mission_current_changed(event.seq)

    def _collect(self) -> None:
        for machine in self.machines:
            self.out.extend(machine.drain())
        self.out.extend(self.intervals.drain())

    # -- time --------------------------------------------------------------------------------

    def tick(self) -> None:
        now = self.sw.clock.now_s
        for machine in self.machines:
            deadline = machine.next_deadline()
            if deadline is not None and deadline <= now:
                for event in machine.tick(now):
                    self._on_event(event)
        self._collect()

    def due(self) -> list[int]:
        """The message ids due now (streams and one-shot requests); call :meth:`telemetry`
        with them."""
        return self.intervals.due(self.sw.clock.now_s)

    def telemetry(self, msgids: list[int], obstacle_cm: np.ndarray | None = None) -> None:
        """Queue the messages ``msgids`` (from :meth:`due`) and pending STATUSTEXTs."""
        builders = self._builders()
        for msgid in msgids:
            try:
                if msgid == mav.MAVLINK_MSG_ID_OBSTACLE_DISTANCE:
                    if obstacle_cm is not None:
                        self.out.append(tm.obstacle_distance(self.v, self.sw, obstacle_cm))
                    continue
                build = builders.get(msgid)
                if build is not None:
                    msg = build()
                    if msg is not None:
                        self.out.append(msg)
            except Exception as exc:  # this message is dropped, the stream goes on
                self.sw.fault(self.v, f"building message {msgid}", exc)
        self.flush_texts()

    def flush_texts(self) -> None:
        texts = self.v.statustexts
        while texts:
            severity, text = texts.popleft()
            self.out.append(tm.statustext(severity, text))

    def next_telemetry_s(self) -> float:
        d = self.intervals.next_due_s()
        if self.v.statustexts:
            return -math.inf
        return math.inf if d is None else d

    def _builders(self) -> dict[int, Any]:
        v, sw = self.v, self.sw
        return {
            mav.MAVLINK_MSG_ID_HEARTBEAT: lambda: tm.heartbeat(v),
            mav.MAVLINK_MSG_ID_SYS_STATUS: lambda: tm.sys_status(v, sw),
            mav.MAVLINK_MSG_ID_BATTERY_STATUS: lambda: tm.battery_status(v, sw),
            mav.MAVLINK_MSG_ID_GPS_RAW_INT: lambda: tm.gps_raw_int(v, sw),
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda: tm.global_position_int(v, sw),
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda: tm.local_position_ned(v, sw),
            mav.MAVLINK_MSG_ID_ATTITUDE: lambda: tm.attitude(v, sw),
            mav.MAVLINK_MSG_ID_VFR_HUD: lambda: tm.vfr_hud(v, sw),
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda: tm.extended_sys_state(v),
            mav.MAVLINK_MSG_ID_HOME_POSITION: lambda: (tm.home_position(v, sw) if v.home_set
                                                       else None),
            mav.MAVLINK_MSG_ID_MISSION_CURRENT: lambda: self.mission.current_message(
                v.mission_state, 0),
            mav.MAVLINK_MSG_ID_SYSTEM_TIME: lambda: tm.system_time(sw),
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda: tm.autopilot_version(v),
            mav.MAVLINK_MSG_ID_OBSTACLE_DISTANCE: lambda: None,
        }

    def drain(self) -> list[Message]:
        out, self.out = self.out, []
        return out

    # -- vehicle-side decisions for the core -------------------------------------------------

    def _validate_mission(self, mission_type: int, items: tuple[mmis.MissionItem, ...]) -> int:
        if mission_type != mmis.MISSION:
            return int(mav.MAV_MISSION_ACCEPTED)
        for it in items:
            if it.command < mav.MAV_CMD_NAV_LAST and it.frame not in (
                    mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT,
                    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
                    mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_ENU, mav.MAV_FRAME_MISSION):
                return int(mav.MAV_MISSION_UNSUPPORTED_FRAME)
        return int(mav.MAV_MISSION_ACCEPTED)

    def _on_param_set(self, name: str, value: float) -> bool:
        """The veto of the core's ParamServer: values outside the published range are refused.

        The core then answers PARAM_VALUE with the unchanged value (the PARAM_SET answer both
        autopilots give when they do not take a value); the ArduCopter personality also says
        ``Param write denied (NAME)`` at WARNING, as ArduPilot does for a write it refuses."""
        if name not in self.v.params:
            return False
        problem = self.v.p.param_spec(name).problem(float(value))
        if problem is not None:
            denied = self.v.rules.text.param_denied
            if denied is not None:
                self.v.text(mav.MAV_SEVERITY_WARNING, denied.format(name=name))
            return False
        self.v.params[name] = float(value)
        self.v.apply_limits()
        return True

    def _on_set_mode(self, msg: Message) -> None:
        if msg.target_system != self.system_id:
            return
        custom = self.v.p.requested_mode(msg.base_mode, msg.custom_mode, math.nan)
        result = UNSUPPORTED if custom is None else self.v.try_mode(custom)
        self.out.append(tm.command_ack(mav.MAVLINK_MSG_ID_SET_MODE, result, msg.get_srcSystem(),
                                       msg.get_srcComponent()))

    def _on_request_data_stream(self, msg: Message) -> None:
        if msg.target_system != self.system_id:
            return
        groups = list(STREAM_GROUPS) if msg.req_stream_id == mav.MAV_DATA_STREAM_ALL \
            else [msg.req_stream_id]
        rate = msg.req_message_rate if msg.start_stop else 0
        for g in groups:
            for msgid in STREAM_GROUPS.get(g, ()):
                self.intervals.set_interval_us(
                    msgid, max(1, round(1e6 / rate)) if rate > 0 else mint.DISABLED)

    def _on_command(self, req: mcmd.CommandRequest) -> mcmd.CommandReply:
        try:
            result = self._command(req)
        except (ValueError, OverflowError):
            result = mav.MAV_RESULT_DENIED
        return mcmd.CommandReply(int(result))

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
        if req.is_int and req.frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) \
                and math.isfinite(alt):
            alt = self.sw.geo.alt0_m - float(self.v.home_ned[2]) + alt
        return lat, lon, alt

    def _command(self, req: mcmd.CommandRequest) -> int:
        v = self.v
        c = req.command
        p = req.params
        if c == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            force = abs(p[1] - FORCE_MAGIC) < 0.5
            return v.arm(force) if p[0] >= 0.5 else v.disarm(force)
        if c == mav.MAV_CMD_DO_SET_MODE:
            custom = v.p.requested_mode(p[0], p[1], p[2])
            return UNSUPPORTED if custom is None else v.try_mode(custom)
        if c == mav.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            if v.rules.takeoff_alt_is_amsl or (req.is_int and req.frame in (
                    mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT)):
                # PX4 reads param7 as AMSL altitude (NaN: MIS_TAKEOFF_ALT)
                home_amsl = self.sw.geo.alt0_m - float(v.home_ned[2])
                alt = alt - home_amsl if math.isfinite(alt) else math.nan
            return v.takeoff(alt)
        if c == mav.MAV_CMD_NAV_LAND:
            return v.try_mode(v.p.mode(v.p.land_mode).custom_mode)
        if c == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return v.try_mode(v.p.mode(v.p.rtl_mode).custom_mode)
        if c == mav.MAV_CMD_NAV_LOITER_UNLIM and v.rules.loiter_unlim_holds:
            return v.try_mode(v.p.mode(v.p.hold_mode).custom_mode)
        if c == mav.MAV_CMD_DO_CHANGE_SPEED:
            if not math.isfinite(p[1]) or p[1] > 100:
                return mav.MAV_RESULT_DENIED
            if p[1] > 0:
                v.mission_speed_m_s = float(p[1])
                if v.goal.speed_xy_m_s is not None or v.mode.behaviour is Behaviour.GUIDED:
                    v.goal.speed_xy_m_s = float(p[1])
            return ACCEPTED
        if c == mav.MAV_CMD_MISSION_START:
            first = int(p[0]) if math.isfinite(p[0]) else 0
            items = self.mission.items(mmis.MISSION)
            if not items:
                return v.rules.mission_start_empty_result
            if 0 < first < len(items):
                self.mission.set_current(first)
            result = v.try_mode(v.p.mode(v.p.mission_mode).custom_mode)
            if result == ACCEPTED and v.armed:
                v.mission_current_changed(self.mission.current_seq)
                v._start_mission()
            return result
        if c == mav.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(p[0])
            if not 0 <= seq < len(self.mission.items(mmis.MISSION)):
                return mav.MAV_RESULT_DENIED
            self.mission.set_current(seq)
            v.mission_current_changed(seq)
            return ACCEPTED
        if c == mav.MAV_CMD_DO_PAUSE_CONTINUE:
            if v.mode.behaviour is not Behaviour.MISSION:
                return v.p.refuse_result
            if p[0] < 0.5:
                v.mission_paused = True
                v.goal = type(v.goal)(pos=v._stop_point(), yaw_rad=v.yaw)
            else:
                v.mission_paused = False
                v.mission_sub = ""
                v.mission_hold_until_s = None
            return ACCEPTED
        if c == mav.MAV_CMD_DO_REPOSITION:
            lat, lon, alt = self._latlon(req)
            return v.reposition(lat, lon, alt, p[0], p[3])
        if c == mav.MAV_CMD_DO_SET_HOME:
            lat, lon, alt = self._latlon(req)
            return v.set_home(p[0], lat, lon, alt)
        if c == mav.MAV_CMD_CONDITION_YAW:
            if v.mode.behaviour is not Behaviour.GUIDED or not v.armed:
                return v.p.refuse_result
            if not math.isfinite(p[0]):
                return mav.MAV_RESULT_DENIED
            target = math.radians(p[0])
            if p[3] >= 0.5:
                target = v.yaw + (target if p[2] >= 0 else -target)
            v.goal.yaw_rad = target
            v.goal.yaw_rate_rad_s = None
            v.goal.face_travel = False
            return ACCEPTED
        if c == mav.MAV_CMD_GET_HOME_POSITION:
            if not v.home_set:
                return FAILED
            self.out.append(tm.home_position(v, self.sw))
            return ACCEPTED
        if c == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.out.append(tm.autopilot_version(v))
            return ACCEPTED
        if c in (mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_CMD_GET_MESSAGE_INTERVAL,
                 mav.MAV_CMD_REQUEST_MESSAGE):
            return self._interval_command(req)
        return UNSUPPORTED

    def _interval_command(self, req: mcmd.CommandRequest) -> int:
        if req.command == mav.MAV_CMD_REQUEST_MESSAGE and not self.v.home_set \
                and req.param1 == mav.MAVLINK_MSG_ID_HOME_POSITION:
            return FAILED  # no home before the first fix (both autopilots refuse)
        if req.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL \
                and self.v.rules.heartbeat_interval_fixed \
                and req.param1 == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return FAILED  # PX4's MavlinkReceiver::set_message_interval: HEARTBEAT is fixed
        reply = self.intervals.handle_command(req)
        return int(reply.result) if reply is not None else UNSUPPORTED
