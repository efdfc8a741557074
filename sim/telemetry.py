"""Telemetry messages of a simulated vehicle, built from its state, and their default rates.

Message contents follow the MAVLink common.xml definitions and what ArduCopter / PX4 put in
them (reported position = truth + GPS error; ``relative_alt`` above home; velocities in cm/s;
headings in cdeg; GPS_RAW_INT with fix type, satellites and accuracies; SYS_STATUS sensor bits
present/enabled/healthy as MAVSDK's health check reads them; EXTENDED_SYS_STATE landed state,
which MAVSDK uses for "in air"; AUTOPILOT_VERSION with the personality's capability bits).

Default intervals (seconds) are those of the stub (set per message by SET_MESSAGE_INTERVAL
through the core's interval table); ``0`` means "only on request".

Every message the stub builds goes through :func:`build`, which saturates each value to the
range of its field's wire type (MAVLink's ``uint8_t`` .. ``int64_t`` and float32, from the
message class pymavlink generates): a vehicle 700 m/s fast reports ``vel = 65535`` cm/s in
GPS_RAW_INT instead of failing to pack, as a C autopilot's saturating casts would.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.targeting import Message
from sim import world
from sim.clock import SimClock
from sim.gps import GeoFrame, GpsNoiseConfig
from sim.personality import Behaviour
from sim.physics import GRAVITY_M_S2, State
from sim.wire import (
    build,
)

if TYPE_CHECKING:
    from sim.vehicle import Vehicle


class Sources(Protocol):
    """What the builders read besides the vehicle itself (:class:`sim.swarm.Swarm` is one)."""

    @property
    def clock(self) -> SimClock: ...

    @property
    def geo(self) -> GeoFrame: ...

    @property
    def gps_cfg(self) -> GpsNoiseConfig: ...

    @property
    def world_cfg(self) -> world.WorldConfig: ...

    @property
    def baro_err_m(self) -> npt.NDArray[np.float64]:
        """(N,) the barometers' pressure-altitude errors (m)."""
        ...

    @property
    def state(self) -> State: ...

    @property
    def roll_rad(self) -> npt.NDArray[np.float64]: ...

    @property
    def pitch_rad(self) -> npt.NDArray[np.float64]: ...

    @property
    def battery_used_mah(self) -> npt.NDArray[np.float64]: ...

    def battery(self, v: Vehicle) -> tuple[float, float, float]:
        """(volts, amps, remaining 0..1)."""
        ...

    @property
    def telemetry_view(self) -> TelemetryView | None:
        """The kinematics of all vehicles for the telemetry of this step, while it is being
        built (None otherwise: the builders then read the vehicle)."""
        ...


class TelemetryView:
    """What the position messages of every vehicle read, computed for all vehicles at once
    (one vectorised geodetic conversion instead of three per vehicle) and held as Python
    floats, which the saturating builders take without conversion. Row ``i`` holds the same
    numbers the vehicle's own properties give (``est_pos``, ``vel``, ``yaw``): the same IEEE
    operations, element by element."""

    __slots__ = (
        "alt",
        "alt_array",
        "est",
        "est_array",
        "lat",
        "lat_array",
        "lon",
        "lon_array",
        "prebuilt",
        "vel",
        "vel_array",
        "yaw",
        "yaw_array",
    )

    def __init__(
        self,
        est_ned_m: npt.NDArray[np.float64],
        vel_ned_m_s: npt.NDArray[np.float64],
        yaw_rad: npt.NDArray[np.float64],
        geo: GeoFrame,
    ) -> None:
        lat, lon, alt = geo.to_geodetic(est_ned_m)
        self.est_array, self.vel_array, self.yaw_array = est_ned_m, vel_ned_m_s, yaw_rad
        self.lat_array, self.lon_array, self.alt_array = lat, lon, alt
        self.est: list[list[float]] = est_ned_m.tolist()
        self.vel: list[list[float]] = vel_ned_m_s.tolist()
        self.yaw: list[float] = yaw_rad.tolist()
        self.lat: list[float] = lat.tolist()
        self.lon: list[float] = lon.tolist()
        self.alt: list[float] = alt.tolist()
        # messages built for many vehicles at once (sim.batch): msgid -> vehicle index -> msg
        self.prebuilt: dict[int, dict[int, Message]] = {}

    def take(self, msgid: int, index: int) -> Message | None:
        """The prebuilt message ``msgid`` of vehicle ``index`` (once), None if there is none."""
        row = self.prebuilt.get(msgid)
        return None if row is None else row.pop(index, None)


def _prebuilt(msgid: int, v: Vehicle, sw: Sources) -> Message | None:
    view = sw.telemetry_view
    return None if view is None else view.take(msgid, v.i)


def _row(v: Vehicle, sw: Sources) -> tuple[TelemetryView, int]:
    """The view and row of vehicle ``v``: the swarm's during its telemetry pass, else one
    made of ``v`` alone (a message built on request or by a test)."""
    view = sw.telemetry_view
    if view is not None:
        return view, v.i
    return TelemetryView(v.est_pos[None], v.vel[None], np.array([v.yaw]), sw.geo), 0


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
    mav.MAVLINK_MSG_ID_HIGHRES_IMU: 0.0,  # on request (MAVSDK's set_rate_imu)
    mav.MAVLINK_MSG_ID_SCALED_IMU: 0.0,
    mav.MAVLINK_MSG_ID_RAW_IMU: 0.0,
    mav.MAVLINK_MSG_ID_SCALED_PRESSURE: 0.0,
    mav.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS: 0.5,  # PX4 (2 Hz, only while in Orbit)
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,  # ArduPilot only
    mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 2.0,  # PX4 only
}

_SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mav.MAV_SYS_STATUS_AHRS
    | mav.MAV_SYS_STATUS_SENSOR_BATTERY
    | mav.MAV_SYS_STATUS_PREARM_CHECK
)
_GPS_DEPENDENT = mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_PREARM_CHECK


def _round(x: float) -> float:
    """Round half away from zero where the value is finite (saturation handles the rest)."""
    return float(round(x)) if math.isfinite(x) else x


def heartbeat(v: Vehicle) -> Message:
    status = mav.MAV_STATE_ACTIVE if v.armed else mav.MAV_STATE_STANDBY
    return build(
        mav.MAVLink_heartbeat_message,
        v.p.mav_type,
        v.p.autopilot,
        v.p.base_mode(v.mode, v.armed),
        v.mode.custom_mode,
        status,
        3,
    )


def sys_status(v: Vehicle, sw: Sources) -> Message:
    health = _SENSORS if v.has_position else _SENSORS & ~_GPS_DEPENDENT
    health &= ~v.sensors_failed  # injected mag / baro failures
    volt, cur, rem = sw.battery(v)
    return build(
        mav.MAVLink_sys_status_message,
        _SENSORS,
        _SENSORS,
        health,
        150,
        volt * 1000,
        cur * 100,
        rem * 100,
        0,
        0,
        0,
        0,
        0,
        0,
    )


def battery_status(v: Vehicle, sw: Sources) -> Message:
    volt, cur, rem = sw.battery(v)
    cells = 4
    per_cell = volt * 1000 / cells
    voltages = [per_cell] * cells + [0xFFFF] * (10 - cells)
    used_mah = float(sw.battery_used_mah[v.i])
    return build(
        mav.MAVLink_battery_status_message,
        0,
        mav.MAV_BATTERY_FUNCTION_ALL,
        mav.MAV_BATTERY_TYPE_LIPO,
        0x7FFF,
        voltages,
        cur * 100,
        used_mah,
        used_mah * 3.6 * volt / 100,
        rem * 100,
        0,
        mav.MAV_BATTERY_CHARGE_STATE_OK,
        [0, 0, 0, 0],
        0,
        0,
    )


def _geo(v: Vehicle, sw: Sources) -> tuple[float, float, float]:
    view, i = _row(v, sw)
    return view.lat[i], view.lon[i], view.alt[i]


def gps_raw_int(v: Vehicle, sw: Sources) -> Message:
    pre = _prebuilt(mav.MAVLINK_MSG_ID_GPS_RAW_INT, v, sw)
    if pre is not None:
        return pre
    view, i = _row(v, sw)
    lat, lon, alt = view.lat[i], view.lon[i], view.alt[i]
    fix = v.gps_fix_type
    vel = view.vel[i]
    gs = math.hypot(vel[0], vel[1])
    cog = (math.degrees(math.atan2(vel[1], vel[0])) % 360.0) if gs > 0.2 else 0.0
    sigma = max(sw.gps_cfg.sigma_m, 0.3)
    if fix < mav.GPS_FIX_TYPE_2D_FIX:
        return build(
            mav.MAVLink_gps_raw_int_message,
            sw.clock.unix_usec,
            fix,
            0,
            0,
            0,
            0xFFFF,
            0xFFFF,
            0,
            0,
            0 if fix == 0 else 3,
        )
    return build(
        mav.MAVLink_gps_raw_int_message,
        sw.clock.unix_usec,
        fix,
        lat * 1e7,
        lon * 1e7,
        alt * 1000,
        80 + 40 * sigma,
        120 + 60 * sigma,
        gs * 100,
        cog * 100,
        v.satellites,
        alt * 1000 + 47000,
        sigma * 1000,
        1.5 * sigma * 1000,
        200,
        0,
        0,
    )


def global_position_int(v: Vehicle, sw: Sources) -> Message:
    pre = _prebuilt(mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, v, sw)
    if pre is not None:
        return pre
    view, i = _row(v, sw)
    vel = view.vel[i]
    hdg = _round(math.degrees(view.yaw[i]) % 360.0 * 100) % 36000
    alt_rel_m = float(v.home_ned[2]) - view.est[i][2]  # Vehicle.alt_rel_m
    return build(
        mav.MAVLink_global_position_int_message,
        sw.clock.time_boot_ms,
        view.lat[i] * 1e7,
        view.lon[i] * 1e7,
        view.alt[i] * 1000,
        alt_rel_m * 1000,
        _round(vel[0] * 100),
        _round(vel[1] * 100),
        _round(vel[2] * 100),
        hdg,
    )


def local_position_ned(v: Vehicle, sw: Sources) -> Message:
    pre = _prebuilt(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, v, sw)
    if pre is not None:
        return pre
    view, i = _row(v, sw)
    p = view.est[i]
    vel = view.vel[i]
    return build(
        mav.MAVLink_local_position_ned_message,
        sw.clock.time_boot_ms,
        p[0],
        p[1],
        p[2],
        vel[0],
        vel[1],
        vel[2],
    )


def attitude(v: Vehicle, sw: Sources) -> Message:
    pre = _prebuilt(mav.MAVLINK_MSG_ID_ATTITUDE, v, sw)
    if pre is not None:
        return pre
    i = v.i
    view, row = _row(v, sw)
    return build(
        mav.MAVLink_attitude_message,
        sw.clock.time_boot_ms,
        float(sw.roll_rad[i]),
        float(sw.pitch_rad[i]),
        view.yaw[row],
        0.0,
        0.0,
        float(sw.state.yaw_rate_rad_s[i]),
    )


def vfr_hud(v: Vehicle, sw: Sources) -> Message:
    pre = _prebuilt(mav.MAVLINK_MSG_ID_VFR_HUD, v, sw)
    if pre is not None:
        return pre
    view, i = _row(v, sw)
    vel = view.vel[i]
    gs = math.hypot(vel[0], vel[1])
    throttle = 0 if not v.armed else (15 if v.landed else 50)
    return build(
        mav.MAVLink_vfr_hud_message,
        gs,
        gs,
        math.degrees(view.yaw[i]) % 360.0,
        throttle,
        view.alt[i],
        -vel[2],
    )


def extended_sys_state(v: Vehicle) -> Message:
    return build(
        mav.MAVLink_extended_sys_state_message, mav.MAV_VTOL_STATE_UNDEFINED, v.landed_state
    )


def home_position(v: Vehicle, sw: Sources) -> Message:
    lat, lon, alt = sw.geo.to_geodetic(v.home_ned[None])
    h = v.home_ned
    return build(
        mav.MAVLink_home_position_message,
        lat[0] * 1e7,
        lon[0] * 1e7,
        alt[0] * 1000,
        h[0],
        h[1],
        h[2],
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        sw.clock.time_usec,
    )


# -- inertial sensors (HIGHRES_IMU, SCALED_IMU, RAW_IMU, SCALED_PRESSURE) -----------------------
# Built from the truth state: the accelerometer reads the specific force (acceleration minus
# gravity) in the body frame FRD, so a vehicle at rest reads z = -g; the gyroscope the body
# rates of the yaw rate (the small-tilt model has no roll/pitch rates); the magnetometer a
# fixed earth field rotated into the body; the barometer the ISA pressure of the true altitude.
EARTH_FIELD_NED_GAUSS = np.array([0.21, 0.0, 0.43])  # no declination, about 64 deg inclination
HIGHRES_ALL_FIELDS = 0x1FFF  # HIGHRES_IMU_UPDATED_ALL (acc, gyro, mag, pressures, temperature)
_HIGHRES_MAG = 0x01C0  # xmag, ymag, zmag
_HIGHRES_BARO = 0x1E00  # abs/diff pressure, pressure altitude, temperature
IMU_TEMPERATURE_C = 35.0  # a warm board


def _body_dcm(roll: float, pitch: float, yaw: float) -> npt.NDArray[np.float64]:
    """Rotation body FRD -> NED (ZYX Euler angles)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
            [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def imu_sample(
    v: Vehicle, sw: Sources
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64], float, float]:
    """(specific force m/s/s, body rates rad/s, field gauss) in FRD, pressure hPa and pressure
    altitude m (ISA) of vehicle ``v`` now, the barometer's error (``sw.baro_err_m``)
    included."""
    i = v.i
    roll, pitch = float(sw.roll_rad[i]), float(sw.pitch_rad[i])
    st = sw.state
    r = _body_dcm(roll, pitch, float(st.yaw_rad[i]))
    acc = np.asarray(st.acc_ned_m_s2[i], dtype=float) - np.array([0.0, 0.0, GRAVITY_M_S2])
    f_body = r.T @ acc
    yr = float(st.yaw_rate_rad_s[i])
    rates = np.array(
        [
            -yr * math.sin(pitch),
            yr * math.sin(roll) * math.cos(pitch),
            yr * math.cos(roll) * math.cos(pitch),
        ]
    )
    mag = r.T @ EARTH_FIELD_NED_GAUSS
    alt = sw.geo.alt0_m - float(st.pos_ned_m[i, 2]) + float(sw.baro_err_m[i])
    press = 1013.25 * max(1.0 - 2.25577e-5 * alt, 1e-6) ** 5.25588
    return f_body, rates, mag, press, alt


def _failed_fields(v: Vehicle) -> int:
    failed = 0
    if v.sensors_failed & mav.MAV_SYS_STATUS_SENSOR_3D_MAG:
        failed |= _HIGHRES_MAG
    if v.sensors_failed & mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE:
        failed |= _HIGHRES_BARO
    return failed


def highres_imu(v: Vehicle, sw: Sources) -> Message:
    """HIGHRES_IMU (SI units); an injected mag / baro failure leaves those fields 0 and their
    ``fields_updated`` bits clear."""
    f, w, m, press, alt = imu_sample(v, sw)
    failed = _failed_fields(v)
    if failed & _HIGHRES_MAG:
        m = np.zeros(3)
    baro = (0.0, 0.0, 0.0, 0.0) if failed & _HIGHRES_BARO else (press, 0.0, alt, IMU_TEMPERATURE_C)
    return build(
        mav.MAVLink_highres_imu_message,
        sw.clock.time_usec,
        *f,
        *w,
        *m,
        *baro,
        HIGHRES_ALL_FIELDS & ~failed,
    )


def _milli(v: Vehicle, sw: Sources) -> list[float]:
    """SCALED_IMU / RAW_IMU fields: mG, mrad/s, mgauss (ArduPilot fills RAW_IMU so too)."""
    f, w, m, _, _ = imu_sample(v, sw)
    if _failed_fields(v) & _HIGHRES_MAG:
        m = np.zeros(3)
    return [_round(x) for x in (*(f / GRAVITY_M_S2 * 1000.0), *(w * 1000.0), *(m * 1000.0))]


def scaled_imu(v: Vehicle, sw: Sources) -> Message:
    return build(mav.MAVLink_scaled_imu_message, sw.clock.time_boot_ms, *_milli(v, sw))


def raw_imu(v: Vehicle, sw: Sources) -> Message:
    return build(mav.MAVLink_raw_imu_message, sw.clock.time_usec, *_milli(v, sw))


def scaled_pressure(v: Vehicle, sw: Sources) -> Message | None:
    """SCALED_PRESSURE (hPa, cdegC); none while the barometer is failed."""
    if _failed_fields(v) & _HIGHRES_BARO:
        return None
    _, _, _, press, _ = imu_sample(v, sw)
    return build(
        mav.MAVLink_scaled_pressure_message,
        sw.clock.time_boot_ms,
        press,
        0.0,
        _round(IMU_TEMPERATURE_C * 100.0),
    )


# The EKF's solution flags, by common.xml's names (ESTIMATOR_STATUS_FLAGS; the low ten bits
# are the same in ArduPilot's EKF_STATUS_FLAGS): attitude and the vertical always; with the
# GPS in use also the horizontal velocity, the relative and absolute horizontal position and
# their predictions.
_EKF_ALWAYS = mav.ESTIMATOR_ATTITUDE | mav.ESTIMATOR_VELOCITY_VERT | mav.ESTIMATOR_POS_VERT_ABS
_EKF_WITH_GPS = (
    mav.ESTIMATOR_VELOCITY_HORIZ
    | mav.ESTIMATOR_POS_HORIZ_REL
    | mav.ESTIMATOR_POS_HORIZ_ABS
    | mav.ESTIMATOR_PRED_POS_HORIZ_REL
    | mav.ESTIMATOR_PRED_POS_HORIZ_ABS
)


def ekf_solution(v: Vehicle, sw: Sources) -> tuple[int, float, float, float, float]:
    """The EKF as the stub reports it: (flags, velocity, horizontal and vertical position,
    compass test ratios). The GPS is used from ``ekf_ready_s`` (the fix, then the alignment)
    while there is a 3D fix; without it the horizontal solution is gone and ArduPilot's EKF
    holds a constant position. Ratios are the innovation over its gate (healthy: well under
    1); a failed compass reports 1.5."""
    flags = _EKF_ALWAYS
    using_gps = v.has_position and v.now >= v.ekf_ready_s
    flags |= _EKF_WITH_GPS if using_gps else mav.ESTIMATOR_CONST_POS_MODE
    sigma = max(sw.gps_cfg.sigma_m, 0.3)
    pos_h = min(0.9, 0.05 + 0.04 * sigma) if using_gps else 0.0
    mag = 1.5 if v.sensors_failed & mav.MAV_SYS_STATUS_SENSOR_3D_MAG else 0.05
    return flags, 0.08 if using_gps else 0.0, pos_h, 0.1, mag


def ekf_status_report(v: Vehicle, sw: Sources) -> Message:
    """ArduPilot's EKF_STATUS_REPORT (its EXTRA3 stream)."""
    flags, vel, pos_h, pos_v, mag = ekf_solution(v, sw)
    return build(mav.MAVLink_ekf_status_report_message, flags, vel, pos_h, pos_v, mag, 0.0, 0.0)


def estimator_status(v: Vehicle, sw: Sources) -> Message:
    """PX4's ESTIMATOR_STATUS (0.5 Hz in its normal stream), accuracies from the GPS's."""
    flags, vel, pos_h, pos_v, mag = ekf_solution(v, sw)
    sigma = max(sw.gps_cfg.sigma_m, 0.3)
    using_gps = bool(flags & mav.ESTIMATOR_POS_HORIZ_ABS)
    return build(
        mav.MAVLink_estimator_status_message,
        sw.clock.time_usec,
        flags,
        vel,
        pos_h,
        pos_v,
        mag,
        0.0,
        0.0,
        sigma if using_gps else 0.0,
        1.5 * sigma,
    )


def system_time(sw: Sources) -> Message:
    return build(mav.MAVLink_system_time_message, sw.clock.unix_usec, sw.clock.time_boot_ms)


def autopilot_version(v: Vehicle) -> Message:
    uid = 0x5157_0000_0000_0000 + v.system_id
    return build(
        mav.MAVLink_autopilot_version_message,
        v.p.capabilities,
        v.p.flight_sw_version,
        0,
        0,
        0,
        [0] * 8,
        [0] * 8,
        [0] * 8,
        v.p.vendor_id,
        v.p.product_id,
        uid,
        [0] * 18,
    )


def obstacle_distance(v: Vehicle, sw: Sources, distances_cm: np.ndarray) -> Message:
    cfg = sw.world_cfg
    return build(
        mav.MAVLink_obstacle_distance_message,
        sw.clock.time_usec,
        mav.MAV_DISTANCE_SENSOR_LASER,
        distances_cm,
        int(world.SECTOR_DEG),
        _round(cfg.range_min_m * 100),
        _round(cfg.range_max_m * 100),
        float(world.SECTOR_DEG),
        0.0,
        mav.MAV_FRAME_BODY_FRD,
    )


def statustext(severity: int, text: str) -> Message:
    return build(mav.MAVLink_statustext_message, severity, text.encode()[:50], 0, 0)


def timesync_reply(now_s: float, request: Message) -> Message:
    """The answer to a TIMESYNC request (``tc1 == 0``), as both autopilots give it: ``tc1`` the
    vehicle's time in nanoseconds, ``ts1`` the request's; ArduPilot and PX4 builds with the
    2023+ message also address it to the requester (extension fields, set when the dialect has
    them)."""
    return build(
        mav.MAVLink_timesync_message,
        now_s * 1e9,
        request.ts1,
        optional={
            "target_system": request.get_srcSystem(),
            "target_component": request.get_srcComponent(),
        },
    )


def command_ack(command: int, result: int, target_system: int, target_component: int) -> Message:
    return build(
        mav.MAVLink_command_ack_message, command, result, 0, 0, target_system, target_component
    )


def rc_channels(v: Vehicle, sw: Sources) -> Message | None:
    """RC_CHANNELS: the channel values the autopilot reads (PWM us), ``chancount`` and
    ``rssi`` (255: unknown), as the vehicle's rules give them (``AutopilotRules.rc_channels``;
    None: the autopilot has nothing to send)."""
    content = v.rules.rc_channels(v)
    if content is None:
        return None
    count, pwm, rssi = content
    return build(mav.MAVLink_rc_channels_message, sw.clock.time_boot_ms, count, *pwm[:18], rssi)


def orbit_execution_status(v: Vehicle, sw: Sources) -> Message | None:
    """ORBIT_EXECUTION_STATUS while the vehicle is in PX4's Orbit mode (None otherwise), as
    ``FlightTaskOrbit::sendTelemetry`` publishes it: the radius signed by the direction (> 0
    clockwise), MAV_FRAME_GLOBAL, the centre's latitude/longitude (degE7) and AMSL altitude."""
    c = v.circle_centre
    if v.mode.behaviour is not Behaviour.ORBIT or c is None:
        return None
    lat, lon, alt = sw.geo.to_geodetic(c[None])
    radius = v.circle_radius_m if v.circle_speed_m_s >= 0 else -v.circle_radius_m
    return build(
        mav.MAVLink_orbit_execution_status_message,
        sw.clock.now_s * 1e6,
        radius,
        mav.MAV_FRAME_GLOBAL,
        float(lat[0]) * 1e7,
        float(lon[0]) * 1e7,
        float(alt[0]),
    )
