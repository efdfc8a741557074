"""Autopilot personalities: how an ArduCopter-like and a PX4-like vehicle present themselves on
MAVLink (HEARTBEAT fields, flight-mode numbers, parameter sets, result codes, texts).

References:
- ArduCopter: ``ArduCopter/mode.h`` (mode numbers), ``GCS_MAVLINK_Copter::base_mode()`` (the
  base_mode bits: STABILIZE_ENABLED and MANUAL_INPUT_ENABLED always, GUIDED_ENABLED in the
  position-controlled modes, SAFETY_ARMED when armed, CUSTOM_MODE_ENABLED; ArduCopter never sets
  AUTO_ENABLED), the Copter 4.5 parameter reference (defaults, and the ``@Range``/``@Values``
  metadata used as the accepted ranges below), and ``GCS_MAVLINK::handle_command_*`` (refusals
  answer ``MAV_RESULT_FAILED``).
- PX4: ``src/modules/commander/px4_custom_mode.h`` (``custom_mode = main_mode << 16 |
  sub_mode << 24``), ``mavlink_messages.cpp::get_mavlink_navigation_mode`` (base_mode bits),
  the v1.14 parameter reference (defaults, and ``[min, max]`` as the accepted ranges), and
  ``Commander::handle_command`` (refusals answer ``MAV_RESULT_TEMPORARILY_REJECTED``).

Parameters: each personality serves its generated table (:mod:`sim.params`: PX4 v1.14 and
ArduCopter 4.5, from the firmware's own metadata) merged with the hand entries below, which
win (the stub's behaviour parameters, SITL defaults and SITL-only ``SIM_*``).

Parameter ranges: neither firmware checks the published metadata on PARAM_SET (ArduPilot's
``GCS_MAVLINK::handle_param_set`` drops NaN/inf and otherwise stores any value, integer types
clamped to the C type; PX4's ``MavlinkParametersManager`` stores any value of the right type);
the ground station is expected to. The stub checks them itself, so that a careless or hostile
client cannot drive its physics outside what the autopilot is specified for, and refuses a value
outside them in the autopilot's own way of refusing a write (see :mod:`sim.node`); the default
itself is always taken.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from mavswarm.mavlink.dialect import mavlink as mav
from sim.params import COPTER_TABLE, PX4_TABLE, ParamSpec, load_table, merged
from sim.params.sitl import COPTER_SITL_DEFAULTS, PX4_SITL_DEFAULTS


class Behaviour(Enum):
    """What the controller does in a mode (shared by both personalities)."""

    MANUAL = "manual"  # pilot modes; without RC the stub holds position when airborne
    HOLD = "hold"  # loiter at a point
    GUIDED = "guided"  # external setpoints (ArduCopter GUIDED, PX4 OFFBOARD)
    MISSION = "mission"
    RTL = "rtl"
    LAND = "land"
    TAKEOFF = "takeoff"  # PX4 AUTO.TAKEOFF
    BRAKE = "brake"
    CIRCLE = "circle"  # ArduCopter CIRCLE: round a point ahead at CIRCLE_RADIUS, CIRCLE_RATE
    ORBIT = "orbit"  # PX4 Orbit (MAV_CMD_DO_ORBIT): round a commanded centre
    FOLLOW = "follow"  # ArduCopter FOLLOW, PX4 AUTO.FOLLOW_TARGET (sim.flight.follow)


@dataclass(frozen=True)
class ModeSpec:
    name: str  # as the autopilot names it (MAVSDK/MAVProxy/QGC spelling)
    custom_mode: int
    behaviour: Behaviour
    needs_position: bool
    needs_rc: bool = False  # PX4 manual modes refuse without RC
    # arming refused in this mode (PX4's mode_req_prevent_arming; ArduCopter's allows_arming())
    prevents_arming: bool = False


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 5, 6, 7
PX4_SUB_READY, PX4_SUB_TAKEOFF, PX4_SUB_LOITER, PX4_SUB_MISSION = 1, 2, 3, 4
PX4_SUB_RTL, PX4_SUB_LAND = 5, 6
PX4_SUB_FOLLOW_TARGET = 8
PX4_SUB_POSCTL_ORBIT = 1  # POSCTL's sub mode (px4_custom_mode.h PX4_CUSTOM_SUB_MODE_POSCTL_ORBIT)

R32 = mav.MAV_PARAM_TYPE_REAL32
I8 = mav.MAV_PARAM_TYPE_INT8
I16 = mav.MAV_PARAM_TYPE_INT16
I32 = mav.MAV_PARAM_TYPE_INT32


def _version(major: int, minor: int, patch: int) -> int:
    return (major << 24) | (minor << 16) | (patch << 8) | mav.FIRMWARE_VERSION_TYPE_OFFICIAL


@dataclass(frozen=True)
class Personality:
    name: str  # "ardupilot" | "px4"
    autopilot: int  # MAV_AUTOPILOT
    mav_type: int
    modes: tuple[ModeSpec, ...]
    initial_mode: str
    guided_mode: str  # where SET_POSITION_TARGET_* are acted on
    hold_mode: str
    land_mode: str
    rtl_mode: str
    mission_mode: str
    takeoff_mode: str | None  # PX4 only; ArduCopter takes off in GUIDED
    offboard_fallback_mode: str | None  # PX4 COM_OF_LOSS_T failsafe target
    refuse_result: int  # MAV_RESULT for a refused command
    mission_home_item: bool  # ArduPilot keeps home as mission item 0
    capabilities: int
    flight_sw_version: int
    params: tuple[ParamSpec, ...]
    sysid_param: str  # the parameter that holds the system id
    vendor_id: int  # AUTOPILOT_VERSION vendor_id / product_id (the flight controller's USB ids)
    product_id: int
    # HEARTBEAT base_mode of a mode (armed or not), and the custom_mode a DO_SET_MODE
    # (param1..3) or SET_MODE asks for (None: unsupported): the autopilot's mode mapping
    base_mode_bits: Callable[[ModeSpec, bool], int]
    custom_mode_of: Callable[[float, float], int]

    def mode(self, name: str) -> ModeSpec:
        for m in self.modes:
            if m.name == name:
                return m
        raise KeyError(name)

    def mode_by_number(self, custom_mode: int) -> ModeSpec | None:
        for m in self.modes:
            if m.custom_mode == custom_mode:
                return m
        return None

    def base_mode(self, mode: ModeSpec, armed: bool) -> int:
        return self.base_mode_bits(mode, armed)

    def requested_mode(self, base_mode: float, custom: float, sub: float) -> int | None:
        """custom_mode asked for by DO_SET_MODE (param1..3) or SET_MODE; None if unsupported."""
        if not int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return self.custom_mode_of(custom, sub)

    def param_spec(self, name: str) -> ParamSpec:
        return _spec_index(self.params)[name]


_SPEC_INDEX: dict[int, tuple[tuple[ParamSpec, ...], dict[str, ParamSpec]]] = {}


def _spec_index(params: tuple[ParamSpec, ...]) -> dict[str, ParamSpec]:
    """name -> spec of a personality's parameters, built once per parameter tuple (the tuple
    is kept with its index, so its id cannot be reused by another)."""
    hit = _SPEC_INDEX.get(id(params))
    if hit is None or hit[0] is not params:
        hit = _SPEC_INDEX[id(params)] = (params, {p.name: p for p in params})
    return hit[1]


def _copter_base_mode(mode: ModeSpec, armed: bool) -> int:
    """``GCS_MAVLINK_Copter::base_mode()``."""
    bits = (
        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        | mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    )
    if armed:
        bits |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    if mode.behaviour not in (Behaviour.MANUAL, Behaviour.LAND):
        bits |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
    return bits


def _copter_custom_mode(custom: float, sub: float) -> int:
    return int(custom)  # the mode number itself


def _px4_base_mode(mode: ModeSpec, armed: bool) -> int:
    """``get_mavlink_navigation_mode()``."""
    bits = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        bits |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    if mode.behaviour in (Behaviour.MANUAL, Behaviour.ORBIT):  # Orbit is a POSCTL sub mode
        bits |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode.name in ("POSCTL", "ORBIT"):
            bits |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
    else:
        bits |= (
            mav.MAV_MODE_FLAG_AUTO_ENABLED
            | mav.MAV_MODE_FLAG_GUIDED_ENABLED
            | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        )
    return bits


def _px4_custom_mode(custom: float, sub: float) -> int:
    if int(custom) >= 1 << 16:  # SET_MODE carries the packed value
        return int(custom)
    return _px4(int(custom), int(sub) if math.isfinite(sub) else 0)  # main and sub mode


_COPTER_MODES = (
    ModeSpec("STABILIZE", 0, Behaviour.MANUAL, False),
    ModeSpec("ALT_HOLD", 2, Behaviour.MANUAL, False),
    ModeSpec("AUTO", 3, Behaviour.MISSION, True),
    ModeSpec("GUIDED", 4, Behaviour.GUIDED, True),
    ModeSpec("LOITER", 5, Behaviour.HOLD, True),
    ModeSpec("RTL", 6, Behaviour.RTL, True),
    ModeSpec("LAND", 9, Behaviour.LAND, False),
    ModeSpec("POSHOLD", 16, Behaviour.HOLD, True),
    ModeSpec("BRAKE", 17, Behaviour.BRAKE, True),
    ModeSpec("CIRCLE", 7, Behaviour.CIRCLE, True),
    # ModeFollow (a ModeGuided): needs FOLL_ENABLE and a position; allows_arming() is false
    ModeSpec("FOLLOW", 23, Behaviour.FOLLOW, True, prevents_arming=True),
)

# Copter 4.5 defaults and @Range / @Values (ardupilot.org/copter/docs/parameters.html)
_COPTER_PARAMS = (
    ParamSpec("WPNAV_SPEED", 1000.0, R32, 20, 2000),  # cm/s, horizontal speed in AUTO/GUIDED
    ParamSpec("WPNAV_SPEED_UP", 250.0, R32, 10, 1000),  # cm/s
    ParamSpec("WPNAV_SPEED_DN", 150.0, R32, 10, 500),  # cm/s
    ParamSpec("WPNAV_ACCEL", 250.0, R32, 50, 500),  # cm/s/s
    ParamSpec("WPNAV_ACCEL_Z", 100.0, R32, 50, 500),  # cm/s/s
    ParamSpec("WPNAV_RADIUS", 200.0, R32, 5, 1000),  # cm, waypoint acceptance radius
    ParamSpec("PILOT_SPEED_UP", 250.0, I16, 50, 500),  # cm/s
    ParamSpec("PILOT_SPEED_DN", 0.0, I16, 0, 500),  # cm/s, 0 = PILOT_SPEED_UP
    ParamSpec("LAND_SPEED", 50.0, I16, 30, 200),  # cm/s, final descent
    ParamSpec("LAND_SPEED_HIGH", 0.0, I16, 0, 500),  # cm/s, 0 = WPNAV_SPEED_DN
    ParamSpec("LAND_ALT_LOW", 1000.0, I16, 100, 10000),  # cm, where the final descent starts
    ParamSpec("RTL_ALT", 1500.0, I32, 200, 300000),  # cm
    ParamSpec("RTL_ALT_FINAL", 0.0, I16, 0, 1000),  # cm, 0 = land
    ParamSpec("RTL_SPEED", 0.0, I16, 0, 2000),  # cm/s, 0 = WPNAV_SPEED
    ParamSpec("RTL_LOIT_TIME", 5000.0, I32, 0, 60000),  # ms above home before descending
    ParamSpec("CIRCLE_RADIUS", 1000.0, R32, 0, 200000),  # cm, CIRCLE mode
    ParamSpec("CIRCLE_RATE", 20.0, R32, -90, 90),  # deg/s, positive clockwise
    ParamSpec("GUID_TIMEOUT", 3.0, R32, 0.1, 5),  # s, guided velocity commands expire
    ParamSpec("DISARM_DELAY", 10.0, I8, 0, 127),  # s, auto-disarm on the ground
    ParamSpec("ARMING_CHECK", 1.0, I32),  # bitmask
    ParamSpec("ATC_SLEW_YAW", 6000.0, R32, 500, 18000),  # cdeg/s
    ParamSpec("WP_YAW_BEHAVIOR", 2.0, I8, 0, 3),
    ParamSpec("SYSID_THISMAV", 1.0, I16, 1, 255),
    ParamSpec("SYSID_MYGCS", 255.0, I16, 1, 255),
    ParamSpec("FS_GCS_ENABLE", 0.0, I8, 0, 7),
    ParamSpec("BATT_CAPACITY", 5000.0, I32),  # mAh (no range published)
    ParamSpec("BATT_LOW_VOLT", 10.5, R32),  # V (no range published)
    ParamSpec("FRAME_CLASS", 1.0, I8, 0, 17),
    ParamSpec("FRAME_TYPE", 1.0, I8, 0, 19),
    ParamSpec("BATT_LOW_TIMER", 10.0, I8, 0, 120),  # s below BATT_LOW_VOLT before the failsafe
    ParamSpec("BATT_FS_LOW_ACT", 0.0, I8, 0, 6),  # 0 none, 1 land, 2 RTL, 3/4 SmartRTL, 5 term.
    ParamSpec("FS_EKF_ACTION", 1.0, I8, 1, 3),  # 1 land, 2 AltHold, 3 land even in manual
    # manual control (RC): pilot modes (AC_Loiter, AP_MultiCopter, Copter Parameters.cpp), the
    # radio failsafe (FS_THR_*, RC_FS_TIMEOUT), GCS overrides (RC_OVERRIDE_TIME: @Range 0..120;
    # its description also gives -1 "never time out", which is allowed) and SITL's RC failure
    ParamSpec("LOIT_SPEED", 1250.0, R32, 20, 3500),  # cm/s, LOITER / POSHOLD stick speed
    ParamSpec("ANGLE_MAX", 3000.0, I16, 1000, 8000),  # cdeg, lean angle in ALT_HOLD / STABILIZE
    ParamSpec("THR_DZ", 100.0, I16, 0, 300),  # PWM, throttle dead zone around mid-stick
    ParamSpec("PILOT_Y_RATE", 202.5, R32, 1, 360),  # deg/s, yaw stick rate
    ParamSpec("FS_THR_ENABLE", 1.0, I8, 0, 7),  # 1 RTL, 3 land, 4/5 SmartRTL, 6 RTL, 7 brake
    ParamSpec("FS_THR_VALUE", 975.0, I16, 910, 1100),  # PWM, throttle below it: failsafe
    ParamSpec("RC_FS_TIMEOUT", 1.0, R32, 0.5, 10),  # s without an RC frame: radio failsafe
    ParamSpec("RC_OVERRIDE_TIME", 3.0, R32, -1, 120),  # s an override lasts (0 off, -1 forever)
    ParamSpec("SIM_RC_FAIL", 0.0, I8, 0, 2),  # SITL receiver: 1 no pulses, 2 neutral, thr 950
    # ArduPilot SITL's own parameters (libraries/SITL/SITL.cpp as built for Copter 4.5; no
    # @Range published for them: the stub's limits keep its physics sane)
    ParamSpec("SIM_GPS_DISABLE", 0.0, I8, 0, 1),  # 1: the simulated GPS 1 stops (4.5 name)
    ParamSpec("SIM_BATT_VOLTAGE", 12.6, R32, 0, 60),  # V, the simulated pack at full charge
    ParamSpec("SIM_ENGINE_FAIL", 0.0, I32, 0, 2**31 - 1),  # bitmask of failed motors (bit 0: 1)
    ParamSpec("SIM_ENGINE_MUL", 1.0, R32, 0, 1),  # thrust multiplier of the failed motors
    # orbit and follow: AP_Follow (libraries/AP_Follow/AP_Follow.cpp var_info, Copter 4.5)
    ParamSpec("FOLL_ENABLE", 0.0, I8, 0, 1),  # FOLLOW mode refused while 0
    ParamSpec("FOLL_SYSID", 0.0, I16, 0, 255),  # lead's system id; 0: the first one heard
    ParamSpec("FOLL_DIST_MAX", 100.0, R32, 1, 1000),  # m, a farther lead is ignored
    ParamSpec("FOLL_OFS_TYPE", 0.0, I8, 0, 1),  # 0 NED offsets, 1 relative to the lead's heading
    ParamSpec("FOLL_OFS_X", 0.0, R32, -100, 100),  # m, north / forward of the lead
    ParamSpec("FOLL_OFS_Y", 0.0, R32, -100, 100),  # m, east / right
    ParamSpec("FOLL_OFS_Z", 0.0, R32, -100, 100),  # m, down
    ParamSpec("FOLL_YAW_BEHAVE", 1.0, I8, 0, 3),  # 0 none, 1 face lead, 2 lead's heading, 3 travel
    ParamSpec("FOLL_POS_P", 0.1, R32, 0.01, 1),  # 1/s, position error gain
    ParamSpec("FOLL_ALT_TYPE", 1.0, I8, 0, 1),  # 0 AMSL, 1 relative (the lead's relative_alt)
)

ARDUCOPTER = Personality(
    name="ardupilot",
    autopilot=mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
    mav_type=mav.MAV_TYPE_QUADROTOR,
    modes=_COPTER_MODES,
    initial_mode="STABILIZE",
    guided_mode="GUIDED",
    hold_mode="LOITER",
    land_mode="LAND",
    rtl_mode="RTL",
    mission_mode="AUTO",
    takeoff_mode=None,
    offboard_fallback_mode=None,
    refuse_result=mav.MAV_RESULT_FAILED,
    mission_home_item=True,
    capabilities=(
        mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    ),
    flight_sw_version=_version(4, 5, 7),
    params=merged(load_table(COPTER_TABLE), _COPTER_PARAMS, COPTER_SITL_DEFAULTS),  # hand wins
    sysid_param="SYSID_THISMAV",
    vendor_id=0x1209,
    product_id=0x5741,
    base_mode_bits=_copter_base_mode,
    custom_mode_of=_copter_custom_mode,
)

_PX4_MODES = (
    ModeSpec("MANUAL", _px4(PX4_MAIN_MANUAL), Behaviour.MANUAL, False, needs_rc=True),
    ModeSpec("ALTCTL", _px4(PX4_MAIN_ALTCTL), Behaviour.MANUAL, False, needs_rc=True),
    ModeSpec("POSCTL", _px4(PX4_MAIN_POSCTL), Behaviour.MANUAL, True, needs_rc=True),
    ModeSpec("STABILIZED", _px4(PX4_MAIN_STABILIZED), Behaviour.MANUAL, False, needs_rc=True),
    ModeSpec("AUTO.TAKEOFF", _px4(PX4_MAIN_AUTO, PX4_SUB_TAKEOFF), Behaviour.TAKEOFF, True),
    ModeSpec("AUTO.LOITER", _px4(PX4_MAIN_AUTO, PX4_SUB_LOITER), Behaviour.HOLD, True),
    ModeSpec("AUTO.MISSION", _px4(PX4_MAIN_AUTO, PX4_SUB_MISSION), Behaviour.MISSION, True),
    ModeSpec("AUTO.RTL", _px4(PX4_MAIN_AUTO, PX4_SUB_RTL), Behaviour.RTL, True),
    ModeSpec("AUTO.LAND", _px4(PX4_MAIN_AUTO, PX4_SUB_LAND), Behaviour.LAND, False),
    ModeSpec("OFFBOARD", _px4(PX4_MAIN_OFFBOARD), Behaviour.GUIDED, True),
    # mode_requirements.cpp: local position, and mode_req_prevent_arming for both
    ModeSpec(
        "ORBIT",
        _px4(PX4_MAIN_POSCTL, PX4_SUB_POSCTL_ORBIT),
        Behaviour.ORBIT,
        True,
        prevents_arming=True,
    ),
    ModeSpec(
        "AUTO.FOLLOW_TARGET",
        _px4(PX4_MAIN_AUTO, PX4_SUB_FOLLOW_TARGET),
        Behaviour.FOLLOW,
        True,
        prevents_arming=True,
    ),
)

# PX4 v1.14 defaults and [min, max] (docs.px4.io/v1.14/en/advanced_config/parameter_reference)
_PX4_PARAMS = (
    ParamSpec("MPC_XY_VEL_MAX", 12.0, R32, 0, 20),  # m/s
    ParamSpec("MPC_XY_CRUISE", 5.0, R32, 3, 20),  # m/s, mission speed
    ParamSpec("MPC_Z_VEL_MAX_UP", 3.0, R32, 0.5, 8),  # m/s
    ParamSpec("MPC_Z_VEL_MAX_DN", 1.5, R32, 0.5, 4),  # m/s
    ParamSpec("MPC_ACC_HOR", 3.0, R32, 2, 15),  # m/s/s
    ParamSpec("MPC_ACC_UP_MAX", 4.0, R32, 2, 15),  # m/s/s
    ParamSpec("MPC_ACC_DOWN_MAX", 3.0, R32, 2, 15),  # m/s/s
    ParamSpec("MPC_LAND_SPEED", 0.7, R32, 0.6, None),  # m/s, final descent (min only)
    ParamSpec("MPC_LAND_ALT1", 10.0, R32, 0, 122),  # m, below it the descent slows down
    ParamSpec("MPC_TKO_SPEED", 1.5, R32, 1, 5),  # m/s
    ParamSpec("MPC_YAWRAUTO_MAX", 45.0, R32, 0, 360),  # deg/s
    ParamSpec("MIS_TAKEOFF_ALT", 2.5, R32, 0, 80),  # m
    ParamSpec("NAV_ACC_RAD", 2.0, R32, 0.05, 200),  # m (rc.mc_defaults)
    ParamSpec("NAV_MC_ALT_RAD", 0.8, R32, 0.05, 200),  # m
    ParamSpec("COM_OF_LOSS_T", 1.0, R32, 0, 60),  # s
    ParamSpec("COM_OBL_RC_ACT", 0.0, I32, 0, 7),
    ParamSpec("COM_DISARM_LAND", 2.0, R32),  # s
    ParamSpec("COM_DISARM_PRFLT", 10.0, R32),  # s
    ParamSpec("RTL_RETURN_ALT", 60.0, R32, 0, None),  # m
    ParamSpec("RTL_DESCEND_ALT", 30.0, R32, 0, None),  # m
    ParamSpec("RTL_LAND_DELAY", 0.0, R32, -1, None),  # s
    ParamSpec("MAV_SYS_ID", 1.0, I32, 1, 250),
    ParamSpec("SYS_AUTOSTART", 10015.0, I32, 0, 9999999),
    ParamSpec("BAT1_CAPACITY", 5000.0, R32, -1, 100000),  # mAh
    ParamSpec("NAV_DLL_ACT", 0.0, I32, 0, 6),
    ParamSpec("SYS_FAILURE_EN", 0.0, I32, 0, 1),  # MAV_CMD_INJECT_FAILURE allowed
    ParamSpec("COM_LOW_BAT_ACT", 0.0, I32, 0, 3),  # 0 warn, 2 land, 3 RTL then land
    # manual control (RC): commander_params.c (COM_RC_IN_MODE 1 is PX4 SITL's rcS default, 3
    # the firmware's), mc_pos_control_params.c
    ParamSpec("COM_RC_IN_MODE", 1.0, I32, 0, 4),  # 0 RC, 1 joystick, 2 both, 3 first, 4 none
    ParamSpec("COM_RC_LOSS_T", 0.5, R32, 0, 35),  # s without stick input: RC lost
    ParamSpec("NAV_RCL_ACT", 2.0, I32, 1, 6),  # RC loss: 1 hold, 2 RTL, 3 land, 5 term., 6 disarm
    ParamSpec("COM_RCL_EXCEPT", 0.0, I32, 0, 31),  # RC loss ignored in: 1 mission, 2 hold, 4 offb.
    ParamSpec("MPC_VEL_MANUAL", 10.0, R32, 3, 20),  # m/s, POSCTL stick speed
    ParamSpec("MPC_MAN_TILT_MAX", 35.0, R32, 0, 90),  # deg, ALTCTL / STABILIZED stick tilt
    ParamSpec("MPC_MAN_Y_MAX", 150.0, R32, 0, 400),  # deg/s, yaw stick rate
    ParamSpec("MPC_HOLD_DZ", 0.1, R32, 0, 1),  # stick dead zone (share of full deflection)
    # orbit and follow: FlightTaskAutoFollowTarget (follow_target_params.c, v1.14)
    ParamSpec("FLW_TGT_HT", 8.0, R32, 8, None),  # m above home (or the target), min only
    ParamSpec("FLW_TGT_DST", 8.0, R32, 1, None),  # m from the target, min only
    ParamSpec("FLW_TGT_FA", 180.0, R32, -180, 180),  # deg from the target's course, 180 behind
    ParamSpec("FLW_TGT_ALT_M", 0.0, I32, 0, 2),  # 0 above home, 1 above terrain, 2 track target
    ParamSpec("FLW_TGT_MAX_VEL", 5.0, R32, 0, 20),  # m/s, tangential speed of angle changes
    ParamSpec("FLW_TGT_RS", 0.1, R32, 0, 1),  # target estimator responsiveness
)

PX4 = Personality(
    name="px4",
    autopilot=mav.MAV_AUTOPILOT_PX4,
    mav_type=mav.MAV_TYPE_QUADROTOR,
    modes=_PX4_MODES,
    initial_mode="AUTO.LOITER",
    guided_mode="OFFBOARD",
    hold_mode="AUTO.LOITER",
    land_mode="AUTO.LAND",
    rtl_mode="AUTO.RTL",
    mission_mode="AUTO.MISSION",
    takeoff_mode="AUTO.TAKEOFF",
    offboard_fallback_mode="AUTO.LOITER",
    refuse_result=mav.MAV_RESULT_TEMPORARILY_REJECTED,
    mission_home_item=False,
    capabilities=(
        mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    ),
    flight_sw_version=_version(1, 14, 3),
    params=merged(load_table(PX4_TABLE), _PX4_PARAMS, PX4_SITL_DEFAULTS),  # hand wins
    sysid_param="MAV_SYS_ID",
    vendor_id=0x26AC,
    product_id=0x0011,
    base_mode_bits=_px4_base_mode,
    custom_mode_of=_px4_custom_mode,
)

PERSONALITIES: dict[str, Personality] = {"ardupilot": ARDUCOPTER, "px4": PX4}

_DISPLAY = {"ardupilot": "ArduCopter", "px4": "PX4"}


def param_problem(name: str, value: float) -> str | None:
    """Why ``value`` cannot be set for ``name`` on a personality that has that parameter (None
    when every personality that has it accepts it, or none has it)."""
    for pers in PERSONALITIES.values():
        try:
            spec = pers.param_spec(name)
        except KeyError:
            continue
        problem = spec.problem(value)
        if problem is not None:
            return f"{problem} ({_DISPLAY[pers.name]} range)"
    return None
