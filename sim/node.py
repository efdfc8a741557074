"""The MAVLink face of one simulated vehicle: the protocol core's vehicle roles (missions,
commands, parameters, message intervals) wired to the :class:`~sim.vehicle.Vehicle` controller,
plus the messages the core leaves to the vehicle (SET_MODE, SET_POSITION_TARGET_*, TIMESYNC,
REQUEST_DATA_STREAM) and the telemetry schedule.

The node is sans-IO like the core: :meth:`VehicleNode.handle` takes a decoded message,
:meth:`VehicleNode.telemetry` queues what is due, :meth:`VehicleNode.drain` hands out the
messages to send (the server encodes them with this vehicle's system id, component 1).

Commands are answered by :class:`sim.commands.VehicleCommands` (one handler per command on the
core's CommandDispatcher); the node uses only the vehicle's public methods.

References: the MAVLink command, mission, parameter and message-interval microservices;
ArduPilot's stream groups (``GCS_MAVLINK::handle_request_data_stream``) for
REQUEST_DATA_STREAM.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from mavswarm.mavlink import command as mcmd
from mavswarm.mavlink import ftp as mftp
from mavswarm.mavlink import intervals as mint
from mavswarm.mavlink import logs as mlogs
from mavswarm.mavlink import mission as mmis
from mavswarm.mavlink import params as mpar
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.targeting import Message
from sim import ftp_files
from sim import telemetry as tm
from sim.calibration import Calibration
from sim.commands import VehicleCommands
from sim.flight.base import AutopilotRules
from sim.logs.store import VehicleLogStore
from sim.params import ParamSpec
from sim.personality import Behaviour
from sim.vehicle import UNSUPPORTED, Vehicle

COMPONENT_ID = mav.MAV_COMP_ID_AUTOPILOT1


class NodeContext(tm.Sources, Protocol):
    """What a node needs from the swarm around it: the telemetry sources and fault
    containment (:class:`sim.swarm.Swarm` is one)."""

    def fault(self, v: Vehicle, where: str, exc: BaseException, *, fatal: bool = False) -> None:
        """Record an exception raised for ``v`` (``where``: what it was doing)."""
        ...


# ArduPilot's stream groups (GCS_Common.cpp, ap_message lists), reduced to what the stub sends
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mav.MAV_DATA_STREAM_RAW_SENSORS: (
        mav.MAVLINK_MSG_ID_RAW_IMU,
        mav.MAVLINK_MSG_ID_SCALED_PRESSURE,
    ),
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: (
        mav.MAVLINK_MSG_ID_SYS_STATUS,
        mav.MAVLINK_MSG_ID_GPS_RAW_INT,
        mav.MAVLINK_MSG_ID_MISSION_CURRENT,
        mav.MAVLINK_MSG_ID_BATTERY_STATUS,
        mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    mav.MAV_DATA_STREAM_POSITION: (
        mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    mav.MAV_DATA_STREAM_RC_CHANNELS: (mav.MAVLINK_MSG_ID_RC_CHANNELS,),
    mav.MAV_DATA_STREAM_EXTRA1: (mav.MAVLINK_MSG_ID_ATTITUDE,),
    mav.MAV_DATA_STREAM_EXTRA2: (mav.MAVLINK_MSG_ID_VFR_HUD,),
    mav.MAV_DATA_STREAM_EXTRA3: (
        mav.MAVLINK_MSG_ID_SYSTEM_TIME,
        mav.MAVLINK_MSG_ID_OBSTACLE_DISTANCE,
        mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    ),
}


# The vehicle side of the mission protocol gives up later than the guide's ground-side
# defaults, as the autopilots do (the numbers are the rules'): PX4's MavlinkMissionManager
# re-requests every 250 ms until its 5 s protocol timeout; ArduPilot's MissionItemProtocol
# re-requests after 1 s and allows 8 s for an upload.
def _mission_timing(rules: AutopilotRules) -> mmis.MissionConfig:
    return mmis.MissionConfig(
        timeout_s=rules.mission_timeout_s,
        item_timeout_s=rules.mission_item_timeout_s,
        retries=rules.mission_retries,
    )


def _typed(value: float, param_type: int) -> int | float:
    return float(value) if param_type == mav.MAV_PARAM_TYPE_REAL32 else round(value)


_DEFAULT_PARAMS: dict[tuple[str, int, float], mpar.Param] = {}


def _param(spec: ParamSpec, value: float) -> mpar.Param:
    """The core's Param for a vehicle's value; a value at its default is one Param object
    shared by every vehicle (Params are immutable; a PARAM_SET replaces the vehicle's own)."""
    if value != spec.value:
        return mpar.Param(spec.name, _typed(value, spec.type), spec.type)
    key = (spec.name, spec.type, spec.value)
    shared = _DEFAULT_PARAMS.get(key)
    if shared is None:
        shared = mpar.Param(spec.name, _typed(value, spec.type), spec.type)
        if spec.type == mav.MAV_PARAM_TYPE_REAL32:
            shared = mpar.Param(spec.name, float(np.float32(shared.value)), spec.type)
        shared = _DEFAULT_PARAMS.setdefault(key, shared)
    return shared


class VehicleNode:
    """Protocol machines and telemetry of one vehicle."""

    def __init__(
        self,
        context: NodeContext,
        vehicle: Vehicle,
        *,
        min_interval_s: float,
        log_store: VehicleLogStore | None = None,
    ) -> None:
        self.sw = context
        self.v = vehicle
        self.has_orbit = any(m.behaviour is Behaviour.ORBIT for m in vehicle.p.modes)
        sysid = vehicle.system_id
        self.system_id = sysid
        self.out: list[Message] = []
        self.mission = mmis.MissionServer(
            system_id=sysid,
            component_id=COMPONENT_ID,
            validator=self._validate_mission,
            config=_mission_timing(vehicle.rules),
            autopilot=vehicle.p.autopilot,
        )
        self.params = mpar.ParamServer(
            [_param(p, vehicle.params[p.name]) for p in vehicle.p.params],
            system_id=sysid,
            component_id=COMPONENT_ID,
            on_set=self._on_param_set,
            encoding=vehicle.rules.param_encoding,
            autopilot=vehicle.p.autopilot,
        )
        builders = self._builders()
        defaults_s = dict(tm.DEFAULT_INTERVALS_S)
        defaults_s[mav.MAVLINK_MSG_ID_RC_CHANNELS] = vehicle.rules.rc_channels_interval_s
        self.intervals = mint.MessageIntervals(
            {
                k: (round(v * 1e6) if v > 0 else mint.DISABLED)
                for k, v in defaults_s.items()
                if k in builders  # a message this personality sends
            },
            supported=set(builders),
            min_interval_us=round(min_interval_s * 1e6),
        )
        self.command_handler = VehicleCommands(
            vehicle, self.mission, self.intervals, context, self.queue
        )
        self.commands = mcmd.CommandServer(
            self.command_handler,
            system_id=sysid,
            component_id=COMPONENT_ID,
            autopilot=vehicle.p.autopilot,
        )
        # MAVLink FTP (sim/ftp_files.py): the flight logs are listed there too
        self.log_store = log_store
        self.files = ftp_files.files_for(
            vehicle.p.autopilot, self.params.params, self.mission.items, log_store
        )
        self.ftp = mftp.FtpServer(
            self.files,
            system_id=sysid,
            component_id=COMPONENT_ID,
            config=ftp_files.server_config(vehicle.p.autopilot),
        )
        self.calibration = Calibration(
            vehicle, system_id=sysid, component_id=COMPONENT_ID, autopilot=vehicle.p.autopilot
        )
        self.machines: tuple[Any, ...] = (
            self.mission,
            self.commands,
            self.params,
            self.ftp,
            self.calibration,
        )
        if log_store is not None:  # LOG_* (docs/sim.md, "Flight logs")
            self.logs = mlogs.LogServer(
                log_store,
                system_id=sysid,
                component_id=COMPONENT_ID,
                autopilot=vehicle.p.autopilot,
                armed=lambda: vehicle.armed,
            )
            self.machines += (self.logs,)
        self._builder_table: dict[int, Any] | None = None  # _builders(), made once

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
        if kind == "SET_ATTITUDE_TARGET":
            if msg.target_component in (0, COMPONENT_ID):
                self.v.setpoint_attitude(msg)
            return
        if kind in ("MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE"):  # manual control (RC)
            self.v.pilot_input(msg)
            return
        if kind in ("FOLLOW_TARGET", "GLOBAL_POSITION_INT"):
            self.overhear(msg.get_srcSystem(), msg)
            return
        if kind == "HEARTBEAT":
            return  # no GCS failsafe (docs/sim.md): a ground station's heartbeat changes nothing
        if kind == "SET_MODE":
            self._on_set_mode(msg)
            return
        if kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request; a reply (tc1 != 0) is for whoever asked
                self.out.append(tm.timesync_reply(now, msg))
            return
        if (
            kind == "PARAM_SET"
            and self.v.rules.ignores_nonfinite_param_set
            and not math.isfinite(msg.param_value)
        ):
            return  # GCS_MAVLINK::handle_param_set ignores NaN and infinities: no answer
        if kind == "REQUEST_DATA_STREAM" and self.v.rules.serves_data_streams:
            self._on_request_data_stream(msg)
            return
        if self.calibration.takes(msg):  # answered by sim/calibration.py, not the CommandServer
            self.calibration.handle(msg, now)
            self._collect()
            return
        for machine in self.machines:
            for event in machine.handle(msg, now):
                self._on_event(event)
        self._collect()

    def overhear(self, system_id: int, msg: Message) -> None:
        """A target position for the follow modes: a FOLLOW_TARGET (ArduCopter needs the
        position bit 0 of ``est_capabilities`` and takes the velocity with bit 1; PX4 reads
        position and velocity whatever the bits) or another system's GLOBAL_POSITION_INT
        (ArduCopter's lead; the swarm relays those of its own vehicles here,
        :meth:`sim.swarm.Swarm`)."""
        if msg.get_type() == "FOLLOW_TARGET":
            caps = int(msg.est_capabilities)
            reads_caps = self.v.rules.follow_target_reads_caps
            if reads_caps and not caps & 1:
                return
            vel = tuple(float(x) for x in msg.vel[:3])
            given = caps & 2 or not reads_caps
            self.v.hear_follow_target(
                system_id,
                msg.lat / 1e7,
                msg.lon / 1e7,
                float(msg.alt),
                (vel[0], vel[1], vel[2]) if given else None,
            )
        else:
            self.v.hear_global_position(
                system_id,
                msg.lat / 1e7,
                msg.lon / 1e7,
                msg.alt / 1000.0,
                msg.relative_alt / 1000.0,
                (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0),
                msg.hdg / 100.0 if msg.hdg <= 36000 else None,
            )

    def _on_event(self, event: Any) -> None:
        if (
            isinstance(event, mmis.MissionReplaced | mmis.MissionCleared)
            and event.mission_type == mmis.MISSION
        ):
            self.v.mission_replaced()
        elif isinstance(event, mmis.CurrentChanged):
            self.v.mission_current_changed(event.seq)
        elif isinstance(event, mpar.ParamChanged) and self.log_store is not None:
            p = event.param
            self.log_store.recorder.param_changed(self.v.i, self.sw.clock.now_s, p.name, p.value)

    def _collect(self) -> None:
        out = self.out
        for machine in self.machines:
            sent = machine.drain()
            if sent:
                out.extend(sent)
        sent = self.intervals.drain()
        if sent:
            out.extend(sent)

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
        builders = self._builder_table
        if builders is None:  # the lambdas read the vehicle at call time: one table will do
            builders = self._builder_table = self._builders()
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
            if self.log_store is not None:
                self.log_store.recorder.text(self.v.i, self.sw.clock.now_s, severity, text)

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
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda: (
                None
                if v.gps_failed and v.rules.gps_loss_stops_global_position
                else tm.global_position_int(v, sw)
            ),
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda: tm.local_position_ned(v, sw),
            mav.MAVLINK_MSG_ID_ATTITUDE: lambda: tm.attitude(v, sw),
            mav.MAVLINK_MSG_ID_VFR_HUD: lambda: tm.vfr_hud(v, sw),
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda: tm.extended_sys_state(v),
            mav.MAVLINK_MSG_ID_HOME_POSITION: lambda: (
                tm.home_position(v, sw) if v.home_set else None
            ),
            mav.MAVLINK_MSG_ID_MISSION_CURRENT: lambda: self.mission.current_message(
                v.mission_state, 0
            ),
            mav.MAVLINK_MSG_ID_SYSTEM_TIME: lambda: tm.system_time(sw),
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda: tm.autopilot_version(v),
            mav.MAVLINK_MSG_ID_OBSTACLE_DISTANCE: lambda: None,
            mav.MAVLINK_MSG_ID_HIGHRES_IMU: lambda: tm.highres_imu(v, sw),
            mav.MAVLINK_MSG_ID_SCALED_IMU: lambda: tm.scaled_imu(v, sw),
            mav.MAVLINK_MSG_ID_RAW_IMU: lambda: tm.raw_imu(v, sw),
            mav.MAVLINK_MSG_ID_SCALED_PRESSURE: lambda: tm.scaled_pressure(v, sw),
            mav.MAVLINK_MSG_ID_RC_CHANNELS: lambda: tm.rc_channels(v, sw),
            # EKF_STATUS_REPORT is ardupilotmega.xml's: only where the dialect has it
            **(
                {mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: lambda: tm.ekf_status_report(v, sw)}
                if v.p.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
                and hasattr(mav, "MAVLink_ekf_status_report_message")
                else {}
            ),
            **(
                {mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS: lambda: tm.estimator_status(v, sw)}
                if v.p.autopilot == mav.MAV_AUTOPILOT_PX4
                else {}
            ),
            **(
                {
                    mav.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS: lambda: tm.orbit_execution_status(
                        v, sw
                    )
                }
                if self.has_orbit
                else {}
            ),
        }

    def queue(self, msg: Message) -> None:
        """Send ``msg`` with the next batch."""
        self.out.append(msg)

    def drain(self) -> list[Message]:
        out, self.out = self.out, []
        return out

    # -- vehicle-side decisions for the core -------------------------------------------------

    def _validate_mission(self, mission_type: int, items: tuple[mmis.MissionItem, ...]) -> int:
        if mission_type != mmis.MISSION:
            return int(mav.MAV_MISSION_ACCEPTED)
        for it in items:
            if it.command < mav.MAV_CMD_NAV_LAST and it.frame not in (
                mav.MAV_FRAME_GLOBAL,
                mav.MAV_FRAME_GLOBAL_INT,
                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
                mav.MAV_FRAME_LOCAL_NED,
                mav.MAV_FRAME_LOCAL_ENU,
                mav.MAV_FRAME_MISSION,
            ):
                return int(mav.MAV_MISSION_UNSUPPORTED_FRAME)
        return int(mav.MAV_MISSION_ACCEPTED)

    def _on_param_set(self, name: str, value: float) -> bool:
        """The veto of the core's ParamServer: the vehicle takes the value or refuses it
        (outside the published range); the core then answers PARAM_VALUE with the value the
        vehicle holds."""
        return self.v.set_param(name, value)

    def _on_set_mode(self, msg: Message) -> None:
        if msg.target_system != self.system_id:
            return
        custom = self.v.p.requested_mode(msg.base_mode, msg.custom_mode, math.nan)
        result = UNSUPPORTED if custom is None else self.v.try_mode(custom)
        self.out.append(
            tm.command_ack(
                mav.MAVLINK_MSG_ID_SET_MODE, result, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _on_request_data_stream(self, msg: Message) -> None:
        if msg.target_system != self.system_id:
            return
        groups = (
            list(STREAM_GROUPS)
            if msg.req_stream_id == mav.MAV_DATA_STREAM_ALL
            else [msg.req_stream_id]
        )
        rate = msg.req_message_rate if msg.start_stop else 0
        for g in groups:
            for msgid in STREAM_GROUPS.get(g, ()):
                self.intervals.set_interval_us(
                    msgid, max(1, round(1e6 / rate)) if rate > 0 else mint.DISABLED
                )
