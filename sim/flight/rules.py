"""The two autopilots' rules: how ArduCopter and PX4 differ in what the controller and the
MAVLink node decide, each a strategy object chosen once per vehicle (:func:`rules_for`).

The interface is :class:`sim.flight.base.AutopilotRules` (data flags, the texts, and methods
that read the vehicle); the controller asks ``self.rules`` instead of branching on the
autopilot. References are those of :mod:`sim.vehicle` and :mod:`sim.node`: ArduCopter's
``ModeGuided``/``ModeAuto``/``ModeLand``/``ModeRTL``, ``AP_Arming`` and
``GCS_MAVLINK::handle_*``; PX4's Commander, Navigator and ``MavlinkReceiver``.
"""

from __future__ import annotations

import math

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MissionItem
from mavswarm.mavlink.targeting import Message
from sim.flight import manual, pilot
from sim.flight.base import (
    ACCEPTED,
    LANDED_IN_AIR,
    LANDED_TAKEOFF,
    AutopilotRules,
    FloatArray,
    Goal,
    TargetFix,
    Texts,
    VehicleBase,
)
from sim.flight.follow import SYSID_TIMEOUT_S, copter_follow_goal, px4_follow_goal
from sim.flight.rc import Sticks
from sim.personality import Behaviour, ModeSpec, Personality


class ArduCopterRules(AutopilotRules):
    """ArduCopter 4.5: takeoff in GUIDED, item 0 is home, FAILED refusals, parameters in cm."""

    text = Texts(
        reason_severity=mav.MAV_SEVERITY_WARNING,
        mode_needs_position="Mode change failed: requires position",
        arm_in_air="Arm: vehicle in air",
        arm_no_fix="PreArm: Need 3D Fix",
        arm_low_battery="PreArm: Battery below minimum",
        arm_mode="Arm: Mode not armable ({mode})",
        armed="Arming motors",
        disarm_in_air="Disarm: not landed",
        disarmed="Disarming motors",
        landed="Land complete",
        mission_complete="Mission complete",
        param_denied="Param write denied ({name})",
    )
    unknown_mode_result = mav.MAV_RESULT_FAILED
    guided_takeoff = True
    disarm_at_touchdown = True
    guided_needs_takeoff = True
    position_setpoint_faces_target = True
    takeoff_alt_is_amsl = False
    loiter_unlim_holds = False
    mission_start_empty_result = mav.MAV_RESULT_FAILED
    param_encoding = "cast"
    ignores_nonfinite_param_set = True
    serves_data_streams = True
    heartbeat_interval_fixed = False
    # GCS_MAVLINK::set_message_interval / handle_command_request_message: an id without an
    # ap_message is FAILED
    unknown_message_result = mav.MAV_RESULT_FAILED
    mission_timeout_s, mission_item_timeout_s, mission_retries = 8.0, 1.0, 8
    injects_failures = False  # Copter 4.5 answers MAV_CMD_INJECT_FAILURE UNSUPPORTED
    # GCS_MAVLINK::handle_command_long_packet hands DO_DIGICAM_CONTROL, DO_SET_CAM_TRIGG_DIST
    # and IMAGE_START/STOP_CAPTURE to AP_Camera::handle_command, which drives the camera
    forwards_camera_commands = True
    gps_loss_stops_global_position = False  # the EKF keeps reporting its dead-reckoned position
    crash_text = "Crash: Disarming"  # Copter's crash_check
    # GCS_MAVLINK_Copter SET_ATTITUDE_TARGET: without GUID_OPTIONS bit 3 the thrust is a climb
    # rate (0.5: none, 1: WPNAV_SPEED_UP, 0: WPNAV_SPEED_DN)
    attitude_thrust_is_climb_rate = True
    follows_global_position = True  # AP_Follow::handle_msg reads the lead's GLOBAL_POSITION_INT
    follow_target_reads_caps = True  # AP_Follow::handle_follow_target_message

    def follow_accepts(self, v: VehicleBase, system_id: int | None) -> bool:
        """AP_Follow::handle_msg: nothing while FOLL_ENABLE is 0; only FOLL_SYSID, or (0) the
        first system heard, forgotten after 10 s without a position from it."""
        if v.param("FOLL_ENABLE") < 0.5:
            return False
        if system_id is None:
            return True
        wanted = int(v.param("FOLL_SYSID"))
        if wanted:
            return system_id == wanted
        current = v.follow_sysid
        if current and system_id != current:
            fix = v.follow_fix
            if fix is None or v.now - fix.t_s > SYSID_TIMEOUT_S:
                v.follow_sysid = 0  # the next one heard is followed
            return False
        v.follow_sysid = system_id
        return True

    def follow_goal(self, v: VehicleBase, fix: TargetFix | None) -> Goal:
        return copter_follow_goal(v, fix)

    def limits(self, v: VehicleBase) -> tuple[float, float, float, float, float, float]:
        p = v.param
        return (
            max(p("WPNAV_SPEED"), 20.0) / 100.0,
            max(p("WPNAV_SPEED_UP"), 10.0) / 100.0,
            max(p("WPNAV_SPEED_DN"), 10.0) / 100.0,
            max(p("WPNAV_ACCEL"), 50.0) / 100.0,
            max(p("WPNAV_ACCEL_Z"), 50.0) / 100.0,
            math.radians(max(p("ATC_SLEW_YAW"), 500.0) / 100.0),
        )

    def cruise_speed(self, v: VehicleBase) -> float:
        return v.param("WPNAV_SPEED") / 100.0

    def reposition_speed(self, v: VehicleBase, requested_m_s: float) -> float:
        # GCS_MAVLINK_Copter::handle_command_int_do_reposition calls
        # mode_guided.set_destination() without a speed: param1 is not read, and the target is
        # flown at GUIDED's waypoint speed (WPNAV_SPEED, or the last DO_CHANGE_SPEED).
        return v.cruise_speed_m_s()

    def acceptance_radius(self, v: VehicleBase, item: MissionItem | None = None) -> float:
        return max(v.param("WPNAV_RADIUS") / 100.0, 0.05)  # item param2 is ignored, as Copter

    def land_speed(self, v: VehicleBase) -> float:
        if v.alt_rel_m > v.param("LAND_ALT_LOW") / 100.0:
            high = v.param("LAND_SPEED_HIGH")
            return (high if high > 0 else v.param("WPNAV_SPEED_DN")) / 100.0
        return max(v.param("LAND_SPEED"), 30.0) / 100.0

    def takeoff_speed(self, v: VehicleBase) -> float:
        return v.param("WPNAV_SPEED_UP") / 100.0

    def alt_radius(self, v: VehicleBase) -> float:
        return 0.5

    def offboard_loss_s(self, v: VehicleBase) -> float:
        return 1.0  # no offboard failsafe; only the streaming check reads it

    def mode_refusal(self, v: VehicleBase, spec: ModeSpec) -> str | None:
        if spec.behaviour is Behaviour.FOLLOW and v.param("FOLL_ENABLE") < 0.5:
            return "Set FOLL_ENABLE = 1"  # ModeFollow::init
        if (
            spec.behaviour is Behaviour.MISSION
            and v.armed
            and v.landed
            and not v.mission_starts_with_takeoff()
        ):
            return "Auto: Missing Takeoff Cmd"
        return None

    def arm_refusal(self, v: VehicleBase) -> str | None:
        if v.mode.behaviour is Behaviour.MISSION and not v.mission_starts_with_takeoff():
            return "Arm: Auto mode requires mission with takeoff"
        return None

    def auto_disarm(self, v: VehicleBase) -> tuple[float, str]:
        return v.param("DISARM_DELAY"), "Disarming: auto disarm"

    def takeoff(self, v: VehicleBase, alt_rel_m: float) -> int:
        """MAV_CMD_NAV_TAKEOFF: only armed, landed and in GUIDED; the climb starts at once."""
        if v.mode.behaviour is not Behaviour.GUIDED or not v.armed or not v.landed:
            reason = (
                "Takeoff: not armed"
                if not v.armed
                else "Takeoff: already flying"
                if not v.landed
                else "Takeoff: mode not GUIDED"
            )
            v.text(mav.MAV_SEVERITY_CRITICAL, reason)
            return v.p.refuse_result
        if not math.isfinite(alt_rel_m) or alt_rel_m > 10_000:
            return mav.MAV_RESULT_DENIED
        alt = max(alt_rel_m, 0.5)
        v.takeoff_alt_m = alt
        pos = v.est_pos
        v.goal = Goal(
            pos=np.array([pos[0], pos[1], v.home_ned[2] - alt]),
            yaw_rad=v.yaw,
            speed_up_m_s=self.takeoff_speed(v),
        )
        v.landed_state = LANDED_TAKEOFF
        v.flight_started_s = v.now
        return ACCEPTED

    def rtl_alt(self, v: VehicleBase) -> float:
        return max(v.alt_rel_m, v.param("RTL_ALT") / 100.0)

    def rtl_speed(self, v: VehicleBase) -> float:
        return v.param("RTL_SPEED") / 100.0

    def rtl_loiter_alt(self, v: VehicleBase) -> float | None:
        return None

    def rtl_loiter_s(self, v: VehicleBase) -> float:
        return v.param("RTL_LOIT_TIME") / 1000.0

    def rtl_final_alt(self, v: VehicleBase) -> float:
        return v.param("RTL_ALT_FINAL") / 100.0

    def reports_item(self, item: MissionItem) -> bool:
        return item.command < mav.MAV_CMD_NAV_LAST  # navigation items only

    def mission_takeoff_alt(self, v: VehicleBase) -> float | None:
        return None  # a waypoint does not take a landed vehicle off

    def waypoint_yaw(self, v: VehicleBase, item: MissionItem) -> float | None:
        return None

    def waypoint_faces_travel(self, v: VehicleBase) -> bool:
        return v.param("WP_YAW_BEHAVIOR") != 0  # 0: never turn towards the next waypoint

    def waypoint_reached(self, v: VehicleBase, err: FloatArray, item: MissionItem) -> bool:
        return float(np.linalg.norm(err)) <= self.acceptance_radius(v, item)

    def mission_end(self, v: VehicleBase) -> None:
        v.goal = Goal(pos=v.stop_point(), yaw_rad=v.yaw)  # stays in AUTO, holding

    def reposition_mode(self, v: VehicleBase) -> int:
        if v.mode.behaviour is not Behaviour.GUIDED:
            return v.try_mode(v.p.mode(v.p.guided_mode).custom_mode)
        return ACCEPTED

    def guided_update(self, v: VehicleBase) -> None:
        """The end of a GUIDED takeoff, and GUID_TIMEOUT: velocity commands expire, the vehicle
        stops and holds."""
        if (
            v.landed_state == LANDED_TAKEOFF
            and v.takeoff_alt_m is not None
            and v.alt_rel_m >= v.takeoff_alt_m - 0.1
        ):
            v.takeoff_alt_m = None
            v.landed_state = LANDED_IN_AIR
        if (
            v.guided_velocity_active
            and v.last_velocity_setpoint_s is not None
            and v.now - v.last_velocity_setpoint_s > v.param("GUID_TIMEOUT")
        ):
            v.guided_velocity_active = False
            v.goal = Goal(pos=v.stop_point(), yaw_rad=v.yaw)

    def position_loss(self, v: VehicleBase) -> None:
        """The EKF failsafe (``ekf_check.cpp``): FS_EKF_ACTION 1 (default) and 3 land,
        2 switches to ALT_HOLD."""
        target = "ALT_HOLD" if v.param("FS_EKF_ACTION") == 2 else v.p.land_mode
        v.set_mode(target, reason=f"EKF Failsafe: changed to {target} mode")

    def battery_failsafe(self, v: VehicleBase, volts: float, remaining: float) -> None:
        """AP_BattMonitor: below BATT_LOW_VOLT (0: off) for BATT_LOW_TIMER seconds the battery
        is low; Copter then acts per BATT_FS_LOW_ACT (0 none, 1 land, 2 RTL, 3 SmartRTL or RTL,
        4 SmartRTL or land, 5 terminate, 6 Auto DO_LAND_START or RTL: RTL, the stub has no
        DO_LAND_START), once, and not when landed."""
        low_v = v.param("BATT_LOW_VOLT")
        if v.battery_failsafe_level > 0 or low_v <= 0:
            return
        if volts >= low_v:
            v.battery_low_since_s = None
            return
        if v.battery_low_since_s is None:
            v.battery_low_since_s = v.now
        if v.now - v.battery_low_since_s < v.param("BATT_LOW_TIMER"):
            return
        v.battery_failsafe_level = 1
        v.text(mav.MAV_SEVERITY_CRITICAL, f"Battery 1 is low {volts:.2f}V")
        action = int(v.param("BATT_FS_LOW_ACT"))
        if action == 0 or v.landed:
            return
        if action == 5:
            v.disarm(force=True, reason="Battery failsafe: terminating")
            return
        target = v.p.rtl_mode if action in (2, 3, 6) and v.has_position else v.p.land_mode
        if v.mode.name != v.p.land_mode and v.mode.name != target:
            v.set_mode(target, reason=f"Battery failsafe: changed to {target} mode")

    # manual control (RC): sim.flight.pilot; SR0_RC_CHAN defaults to 0 (GCS_Mavlink.cpp)
    rc_channels_interval_s = 0.0

    def pilot_input(self, v: VehicleBase, msg: Message) -> None:
        pilot.copter_pilot_input(v, msg)

    def pilot_sticks(self, v: VehicleBase) -> Sticks | None:
        return pilot.copter_sticks(v)

    def pilot_command(self, v: VehicleBase, kind: str, sticks: Sticks) -> manual.PilotCommand:
        return manual.copter_command(kind, sticks, v.param)

    def rc_check(self, v: VehicleBase) -> None:
        pilot.copter_rc_check(v)

    def rc_channels(self, v: VehicleBase) -> tuple[int, list[int], int] | None:
        return pilot.copter_rc_channels(v)


class PX4Rules(AutopilotRules):
    """PX4 v1.14: AUTO.TAKEOFF, OFFBOARD with a setpoint stream, TEMPORARILY_REJECTED refusals,
    parameters in SI units."""

    text = Texts(
        reason_severity=mav.MAV_SEVERITY_INFO,
        mode_needs_position="No valid global position estimate",
        arm_in_air="Arming denied: vehicle in air",
        arm_no_fix="Arming denied: no valid global position",
        arm_low_battery="Arming denied: low battery",
        arm_mode="Arming denied: not in an armable mode",
        armed="Armed by external command",
        disarm_in_air="Disarming denied: not landed",
        disarmed="Disarmed by external command",
        landed="Landing detected",
        mission_complete="Mission finished, loitering",
        param_denied=None,
    )
    unknown_mode_result = mav.MAV_RESULT_UNSUPPORTED
    guided_takeoff = False
    disarm_at_touchdown = False
    guided_needs_takeoff = False
    position_setpoint_faces_target = False
    takeoff_alt_is_amsl = True
    loiter_unlim_holds = True
    mission_start_empty_result = mav.MAV_RESULT_DENIED
    param_encoding = "bytewise"
    ignores_nonfinite_param_set = False
    serves_data_streams = False
    heartbeat_interval_fixed = True
    # MavlinkReceiver::handle_request_message_command: no stream of that id, DENIED (the stub
    # answers SET_MESSAGE_INTERVAL so too; docs/sim.md)
    unknown_message_result = mav.MAV_RESULT_DENIED
    mission_timeout_s, mission_item_timeout_s, mission_retries = 5.0, 0.25, 20
    injects_failures = True
    forwards_camera_commands = False  # MAVSDK and QGC address PX4's camera component itself
    gps_loss_stops_global_position = True  # no valid global position: the stream stops
    crash_text = "Critical failure detected: lockdown"
    attitude_thrust_is_climb_rate = False  # collective thrust; MPC_THR_HOVER 0.5 holds height
    follows_global_position = False  # follow-me is fed by FOLLOW_TARGET only
    follow_target_reads_caps = False  # MavlinkReceiver::handle_message_follow_target

    def follow_accepts(self, v: VehicleBase, system_id: int | None) -> bool:
        return True  # MavlinkReceiver takes FOLLOW_TARGET from any sender

    def follow_goal(self, v: VehicleBase, fix: TargetFix | None) -> Goal:
        return px4_follow_goal(v, fix)

    def limits(self, v: VehicleBase) -> tuple[float, float, float, float, float, float]:
        p = v.param
        return (
            max(p("MPC_XY_VEL_MAX"), 0.5),
            max(p("MPC_Z_VEL_MAX_UP"), 0.5),
            max(p("MPC_Z_VEL_MAX_DN"), 0.5),
            max(p("MPC_ACC_HOR"), 0.5),
            max(p("MPC_ACC_UP_MAX"), 0.5),
            math.radians(max(p("MPC_YAWRAUTO_MAX"), 5.0)),
        )

    def cruise_speed(self, v: VehicleBase) -> float:
        return v.param("MPC_XY_CRUISE")

    def reposition_speed(self, v: VehicleBase, requested_m_s: float) -> float:
        # Navigator (VEHICLE_CMD_DO_REPOSITION): param1 > 0 is the cruising speed, else -1
        # ("default"), which FlightTaskAuto flies at MPC_XY_CRUISE, not at MPC_XY_VEL_MAX.
        if math.isfinite(requested_m_s) and requested_m_s > 0:
            return float(requested_m_s)
        return max(v.param("MPC_XY_CRUISE"), 0.5)

    def acceptance_radius(self, v: VehicleBase, item: MissionItem | None = None) -> float:
        if item is not None and item.param2 > 0:
            return float(item.param2)
        return max(v.param("NAV_ACC_RAD"), 0.05)

    def land_speed(self, v: VehicleBase) -> float:
        if v.alt_rel_m > v.param("MPC_LAND_ALT1"):
            return v.param("MPC_Z_VEL_MAX_DN")
        return max(v.param("MPC_LAND_SPEED"), 0.1)

    def takeoff_speed(self, v: VehicleBase) -> float:
        return v.param("MPC_TKO_SPEED")

    def alt_radius(self, v: VehicleBase) -> float:
        return max(v.param("NAV_MC_ALT_RAD"), 0.1)

    def offboard_loss_s(self, v: VehicleBase) -> float:
        return v.param("COM_OF_LOSS_T")

    def mode_refusal(self, v: VehicleBase, spec: ModeSpec) -> str | None:
        if spec.behaviour is Behaviour.GUIDED and not v.offboard_streaming():
            return "Switching to Offboard is currently not available: no offboard signal"
        return None

    def arm_refusal(self, v: VehicleBase) -> str | None:
        return None

    def auto_disarm(self, v: VehicleBase) -> tuple[float, str]:
        if v.flight_started_s is not None:
            return v.param("COM_DISARM_LAND"), "Disarmed by landing"
        return v.param("COM_DISARM_PRFLT"), "Disarmed by auto preflight disarming"

    def takeoff(self, v: VehicleBase, alt_rel_m: float) -> int:
        """MAV_CMD_NAV_TAKEOFF switches to AUTO.TAKEOFF; an armed, landed vehicle then climbs."""
        if not v.has_position:
            v.text(mav.MAV_SEVERITY_CRITICAL, "Takeoff denied: no valid position")
            return v.p.refuse_result
        if not v.landed:
            v.text(mav.MAV_SEVERITY_CRITICAL, "Takeoff denied: already in air")
            return v.p.refuse_result
        if math.isfinite(alt_rel_m) and alt_rel_m > 10_000:
            return mav.MAV_RESULT_DENIED
        v.takeoff_alt_m = (
            alt_rel_m if math.isfinite(alt_rel_m) and alt_rel_m > 0 else v.param("MIS_TAKEOFF_ALT")
        )
        assert v.p.takeoff_mode is not None
        v.set_mode(v.p.takeoff_mode)
        return ACCEPTED

    def rtl_alt(self, v: VehicleBase) -> float:
        far = float(np.hypot(*(v.est_pos[:2] - v.home_ned[:2]))) > self.acceptance_radius(v)
        return max(v.alt_rel_m, v.param("RTL_RETURN_ALT")) if far else v.alt_rel_m

    def rtl_speed(self, v: VehicleBase) -> float:
        return 0.0

    def rtl_loiter_alt(self, v: VehicleBase) -> float | None:
        return min(v.rtl_alt_m, v.param("RTL_DESCEND_ALT"))

    def rtl_loiter_s(self, v: VehicleBase) -> float:
        return max(v.param("RTL_LAND_DELAY"), 0.0)

    def rtl_final_alt(self, v: VehicleBase) -> float:
        return 0.0

    def reports_item(self, item: MissionItem) -> bool:
        return True  # the navigator reports every item (MAVSDK's "mission finished" needs it)

    def mission_takeoff_alt(self, v: VehicleBase) -> float | None:
        return v.param("MIS_TAKEOFF_ALT")  # climbs there before a first waypoint

    def waypoint_yaw(self, v: VehicleBase, item: MissionItem) -> float | None:
        if (
            item.command == mav.MAV_CMD_NAV_WAYPOINT
            and math.isfinite(item.param4)
            and item.param4 != 0
        ):
            return math.radians(item.param4)
        return None

    def waypoint_faces_travel(self, v: VehicleBase) -> bool:
        return True

    def waypoint_reached(self, v: VehicleBase, err: FloatArray, item: MissionItem) -> bool:
        return float(np.hypot(err[0], err[1])) <= self.acceptance_radius(v, item) and abs(
            float(err[2])
        ) <= self.alt_radius(v)

    def mission_end(self, v: VehicleBase) -> None:
        if not v.landed:
            v.set_mode(v.p.hold_mode)

    def reposition_mode(self, v: VehicleBase) -> int:
        if v.mode.name != v.p.hold_mode:
            v.set_mode(v.p.hold_mode)
        return ACCEPTED

    def guided_update(self, v: VehicleBase) -> None:
        """COM_OF_LOSS_T without a setpoint: the offboard failsafe (AUTO.LOITER)."""
        last = v.setpoint_times[-1] if v.setpoint_times else -math.inf
        if v.now - last > v.param("COM_OF_LOSS_T"):
            assert v.p.offboard_fallback_mode is not None
            v.set_mode(
                v.p.offboard_fallback_mode, reason="Failsafe activated: offboard signal lost, Hold"
            )

    def position_loss(self, v: VehicleBase) -> None:
        """The failsafe of a mode that cannot run without a global position: descend and
        land (reported as AUTO.LAND)."""
        v.set_mode(v.p.land_mode, reason="Failsafe activated: no global position, Land")

    def battery_failsafe(self, v: VehicleBase, volts: float, remaining: float) -> None:
        """The battery warning from the remaining share (BAT_CRIT_THR 0.07, BAT_EMERGEN_THR
        0.05) and the failsafe's COM_LOW_BAT_ACT: 0 warn only, 2 land at critical, 3 return
        at critical and land at emergency; not when landed."""
        level = 2 if remaining < 0.05 else 1 if remaining < 0.07 else 0
        if level <= v.battery_failsafe_level:
            return
        v.battery_failsafe_level = level
        name = "Emergency" if level == 2 else "Critical"
        act = int(v.param("COM_LOW_BAT_ACT"))
        target: str | None = None
        if act == 2 or (act == 3 and level == 2):
            target = v.p.land_mode
        elif act == 3:
            target = v.p.rtl_mode if v.has_position else v.p.land_mode
        if target is None or v.landed or v.mode.name in (target, v.p.land_mode):
            v.text(mav.MAV_SEVERITY_CRITICAL, f"{name} battery level!")
            return
        word = "Land" if target == v.p.land_mode else "Return"
        v.set_mode(target, reason=f"Failsafe activated: {name.lower()} battery level, {word}")

    # manual control (RC): sim.flight.pilot; RC_CHANNELS at 5 Hz (mavlink_main.cpp, normal
    # link), sent only for an RC receiver's input_rc, which the stub's PX4 does not have
    rc_channels_interval_s = 0.2

    def pilot_input(self, v: VehicleBase, msg: Message) -> None:
        pilot.px4_pilot_input(v, msg)

    def pilot_sticks(self, v: VehicleBase) -> Sticks | None:
        return pilot.px4_sticks(v)

    def pilot_command(self, v: VehicleBase, kind: str, sticks: Sticks) -> manual.PilotCommand:
        return manual.px4_command(kind, sticks, v.param)

    def rc_check(self, v: VehicleBase) -> None:
        pilot.px4_rc_check(v)

    def rc_channels(self, v: VehicleBase) -> tuple[int, list[int], int] | None:
        return None


RULES: dict[str, AutopilotRules] = {"ardupilot": ArduCopterRules(), "px4": PX4Rules()}


def rules_for(personality: Personality) -> AutopilotRules:
    """The strategy of a personality (by its name)."""
    return RULES[personality.name]
