"""Telemetry messages of a simulated vehicle, built from its state, and their default rates.

Message contents follow the MAVLink common.xml definitions and what ArduCopter / PX4 put in
them (reported position = truth + GPS error; ``relative_alt`` above home; velocities in cm/s;
headings in cdeg; GPS_RAW_INT with fix type, satellites and accuracies; SYS_STATUS sensor bits
present/enabled/healthy as MAVSDK's health check reads them; EXTENDED_SYS_STATE landed state,
which MAVSDK uses for "in air"; AUTOPILOT_VERSION with the personality's capability bits).

Default intervals (seconds) are those of the stub (set per message by SET_MESSAGE_INTERVAL
through the core's interval table); ``0`` means "only on request".
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from sim import world

if TYPE_CHECKING:
    from sim.swarm import Swarm
    from sim.vehicle import Vehicle

Message = Any

DEFAULT_INTERVALS_S: dict[int, float] = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: 0.2,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.1,
    mav.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    mav.MAVLINK_MSG_ID_VFR_HUD: 0.25,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.5,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    mav.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    mav.MAVLINK_MSG_ID_OBSTACLE_DISTANCE: 0.2,
    mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: 0.0,
}

_SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mav.MAV_SYS_STATUS_AHRS
    | mav.MAV_SYS_STATUS_SENSOR_BATTERY | mav.MAV_SYS_STATUS_PREARM_CHECK
)
_GPS_DEPENDENT = mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_PREARM_CHECK


def _i16(x: float) -> int:
    return int(max(-32768, min(32767, round(x))))


def heartbeat(v: Vehicle) -> Message:
    status = mav.MAV_STATE_ACTIVE if v.armed else mav.MAV_STATE_STANDBY
    return mav.MAVLink_heartbeat_message(
        v.p.mav_type, v.p.autopilot, v.p.base_mode(v.mode, v.armed), v.mode.custom_mode,
        status, 3)


def sys_status(v: Vehicle, sw: Swarm) -> Message:
    health = _SENSORS if v.has_position else _SENSORS & ~_GPS_DEPENDENT
    volt, cur, rem = sw.battery(v)
    return mav.MAVLink_sys_status_message(
        _SENSORS, _SENSORS, health, 150, int(volt * 1000), int(cur * 100), int(rem * 100),
        0, 0, 0, 0, 0, 0)


def battery_status(v: Vehicle, sw: Swarm) -> Message:
    volt, cur, rem = sw.battery(v)
    cells = 4
    per_cell = int(volt * 1000 / cells)
    voltages = [per_cell] * cells + [0xFFFF] * (10 - cells)
    used_mah = float(sw.battery_used_mah[v.i])
    return mav.MAVLink_battery_status_message(
        0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 0x7FFF, voltages,
        int(cur * 100), int(used_mah), int(used_mah * 3.6 * volt / 100), int(rem * 100),
        0, mav.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)


def _geo(v: Vehicle, sw: Swarm) -> tuple[float, float, float]:
    lat, lon, alt = sw.geo.to_geodetic(v.est_pos[None])
    return float(lat[0]), float(lon[0]), float(alt[0])


def gps_raw_int(v: Vehicle, sw: Swarm) -> Message:
    lat, lon, alt = _geo(v, sw)
    fix = v.gps_fix_type
    vel = v.vel
    gs = math.hypot(vel[0], vel[1])
    cog = (math.degrees(math.atan2(vel[1], vel[0])) % 360.0) if gs > 0.2 else 0.0
    sigma = max(sw.gps_cfg.sigma_m, 0.3)
    if fix < mav.GPS_FIX_TYPE_2D_FIX:
        return mav.MAVLink_gps_raw_int_message(sw.clock.unix_usec, fix, 0, 0, 0, 0xFFFF, 0xFFFF,
                                               0, 0, 0 if fix == 0 else 3)
    return mav.MAVLink_gps_raw_int_message(
        sw.clock.unix_usec, fix, int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
        int(80 + 40 * sigma), int(120 + 60 * sigma), int(gs * 100), int(cog * 100),
        v.satellites, int(alt * 1000 + 47000), int(sigma * 1000), int(1.5 * sigma * 1000),
        200, 0, 0)


def global_position_int(v: Vehicle, sw: Swarm) -> Message:
    lat, lon, alt = _geo(v, sw)
    vel = v.vel
    hdg = round(math.degrees(v.yaw) % 360.0 * 100) % 36000
    return mav.MAVLink_global_position_int_message(
        sw.clock.time_boot_ms, int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
        int(v.alt_rel_m * 1000), _i16(vel[0] * 100), _i16(vel[1] * 100), _i16(vel[2] * 100), hdg)


def local_position_ned(v: Vehicle, sw: Swarm) -> Message:
    p = v.est_pos
    vel = v.vel
    return mav.MAVLink_local_position_ned_message(
        sw.clock.time_boot_ms, float(p[0]), float(p[1]), float(p[2]), float(vel[0]),
        float(vel[1]), float(vel[2]))


def attitude(v: Vehicle, sw: Swarm) -> Message:
    i = v.i
    return mav.MAVLink_attitude_message(
        sw.clock.time_boot_ms, float(sw.roll_rad[i]), float(sw.pitch_rad[i]), v.yaw, 0.0, 0.0,
        float(sw.state.yaw_rate_rad_s[i]))


def vfr_hud(v: Vehicle, sw: Swarm) -> Message:
    vel = v.vel
    gs = math.hypot(vel[0], vel[1])
    _, _, alt = _geo(v, sw)
    throttle = 0 if not v.armed else (15 if v.landed else 50)
    return mav.MAVLink_vfr_hud_message(gs, gs, int(math.degrees(v.yaw) % 360.0), throttle, alt,
                                       float(-vel[2]))


def extended_sys_state(v: Vehicle) -> Message:
    return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, v.landed_state)


def home_position(v: Vehicle, sw: Swarm) -> Message:
    lat, lon, alt = sw.geo.to_geodetic(v.home_ned[None])
    h = v.home_ned
    return mav.MAVLink_home_position_message(
        int(lat[0] * 1e7), int(lon[0] * 1e7), int(alt[0] * 1000), float(h[0]), float(h[1]),
        float(h[2]), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, sw.clock.time_usec)


def system_time(sw: Swarm) -> Message:
    return mav.MAVLink_system_time_message(sw.clock.unix_usec, sw.clock.time_boot_ms)


def autopilot_version(v: Vehicle) -> Message:
    uid = 0x5157_0000_0000_0000 + v.system_id
    return mav.MAVLink_autopilot_version_message(
        v.p.capabilities, v.p.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
        0x1209 if v.is_ardupilot else 0x26AC, 0x5741 if v.is_ardupilot else 0x0011, uid,
        [0] * 18)


def obstacle_distance(v: Vehicle, sw: Swarm, distances_cm: np.ndarray) -> Message:
    cfg = sw.world_cfg
    return mav.MAVLink_obstacle_distance_message(
        sw.clock.time_usec, mav.MAV_DISTANCE_SENSOR_LASER, [int(x) for x in distances_cm],
        int(world.SECTOR_DEG), round(cfg.range_min_m * 100),
        round(cfg.range_max_m * 100), float(world.SECTOR_DEG), 0.0,
        mav.MAV_FRAME_BODY_FRD)


def statustext(severity: int, text: str) -> Message:
    return mav.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)
