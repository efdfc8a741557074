"""External control: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT and SET_ATTITUDE_TARGET
setpoints, PX4's offboard stream check and loss failsafe, ArduCopter's GUID_TIMEOUT, and
DO_REPOSITION."""

from __future__ import annotations

import math

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.targeting import Message
from sim.flight.base import (
    ACCEPTED,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    TM_VX,
    TM_VY,
    TM_VZ,
    TM_X,
    TM_Y,
    TM_YAW,
    TM_YAW_RATE,
    TM_Z,
    FloatArray,
    Goal,
    VehicleBase,
)
from sim.personality import Behaviour

GRAVITY_M_S2 = 9.80665
HOVER_THRUST = 0.5  # PX4 MPC_THR_HOVER default: the thrust that holds height
MAX_TILT_RAD = math.radians(45.0)  # PX4 MPC_TILTMAX_AIR / ArduCopter ANGLE_MAX (4500 cdeg)
AT_RATES_IGNORE = 0b0000_0111  # ATTITUDE_TARGET_TYPEMASK_BODY_*_RATE_IGNORE
AT_YAW_RATE_IGNORE = 0b0000_0100
AT_THROTTLE_IGNORE = 0b0100_0000
AT_ATTITUDE_IGNORE = 0b1000_0000


def euler_from_quaternion(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad, ZYX) of the unit quaternion (w, x, y, z)."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


class GuidedMixin(VehicleBase):
    """GUIDED / OFFBOARD setpoints and reposition."""

    def offboard_streaming(self) -> bool:
        """PX4's offboard availability: the setpoint stream is fresh and faster than 2 Hz.

        The newest setpoint must be younger than 0.5 s (and than ``COM_OF_LOSS_T``), and when
        two or more arrived in the last second, their mean interval must be below 0.5 s. A
        single fresh setpoint passes, as it does on PX4 1.14 (MAVSDK sets one setpoint and
        calls ``start()`` at once, streaming at 20 Hz from then on).
        """
        now = self.now
        t = [s for s in self.setpoint_times if now - s <= 1.0]
        if not t:
            return False
        loss = self.rules.offboard_loss_s(self)
        if now - t[-1] > min(loss, 0.5):
            return False
        return len(t) < 2 or (t[-1] - t[0]) / (len(t) - 1) < 0.5

    def setpoint_local(self, msg: Message) -> None:
        frame = msg.coordinate_frame
        if frame not in (
            mav.MAV_FRAME_LOCAL_NED,
            mav.MAV_FRAME_LOCAL_OFFSET_NED,
            mav.MAV_FRAME_BODY_NED,
            mav.MAV_FRAME_BODY_OFFSET_NED,
        ):
            return
        self._setpoint(
            msg.type_mask,
            np.array([msg.x, msg.y, msg.z]),
            np.array([msg.vx, msg.vy, msg.vz]),
            msg.yaw,
            msg.yaw_rate,
            frame,
        )

    def setpoint_global(self, msg: Message) -> None:
        frame = msg.coordinate_frame
        if frame not in (
            mav.MAV_FRAME_GLOBAL,
            mav.MAV_FRAME_GLOBAL_INT,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
            mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
        ):
            return
        pos = np.zeros(3)
        if not msg.type_mask & (TM_X | TM_Y | TM_Z):
            if frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
                alt_amsl = float(msg.alt)
            else:
                alt_amsl = self.geo.alt0_m - float(self.home_ned[2]) + float(msg.alt)
            pos = self.geo.to_ned(msg.lat_int / 1e7, msg.lon_int / 1e7, alt_amsl)[0]
        self._setpoint(
            msg.type_mask,
            pos,
            np.array([msg.vx, msg.vy, msg.vz]),
            msg.yaw,
            msg.yaw_rate,
            mav.MAV_FRAME_LOCAL_NED,
        )

    def setpoint_attitude(self, msg: Message) -> None:
        """SET_ATTITUDE_TARGET: an offboard signal on PX4 (counted as the position setpoints
        are); in GUIDED / OFFBOARD the attitude and thrust the vehicle flies (see
        :meth:`_attitude_step`). NaN or a degenerate quaternion: ignored."""
        now = self.now
        self.setpoint_times.append(now)
        if self.mode.behaviour is not Behaviour.GUIDED or not self.armed:
            return
        if self.landed and self.rules.guided_needs_takeoff:
            return  # ArduCopter GUIDED does not move a landed vehicle (takeoff first)
        mask = int(msg.type_mask)
        q = [float(c) for c in msg.q]
        thrust = float(msg.thrust)
        yaw_rate = float(msg.body_yaw_rate)
        if mask & AT_ATTITUDE_IGNORE:
            roll, pitch, yaw = 0.0, 0.0, self.yaw
        else:
            norm = math.sqrt(sum(c * c for c in q)) if all(map(math.isfinite, q)) else 0.0
            if not 0.5 < norm < 2.0:
                return
            roll, pitch, yaw = euler_from_quaternion(*(c / norm for c in q))
        if mask & AT_THROTTLE_IGNORE or not math.isfinite(thrust):
            thrust = HOVER_THRUST
        thrust = min(max(thrust, 0.0), 1.0)
        if not mask & AT_YAW_RATE_IGNORE and math.isfinite(yaw_rate):
            self.goal.yaw_rate_rad_s = yaw_rate
            self.goal.yaw_rad = None
        else:
            self.goal.yaw_rad = yaw
            self.goal.yaw_rate_rad_s = None
        if self.attitude_sp is None:  # from the velocity the vehicle has
            self.goal = Goal(
                pos=None,
                pos_mask=(False, False, False),
                vel=self.vel.copy(),
                yaw_rad=self.goal.yaw_rad,
                yaw_rate_rad_s=self.goal.yaw_rate_rad_s,
            )
            self.attitude_step_s = now
        self.attitude_sp = (roll, pitch, yaw, thrust)
        self.attitude_sp_s = now
        self.guided_velocity_active = False

    def _attitude_step(self) -> None:
        """The attitude model: a tilt of the thrust gives a horizontal acceleration of
        g tan(tilt) (up to 45 deg), integrated into the velocity the physics tracks (which
        applies the acceleration and speed limits); vertically PX4's thrust is an
        acceleration g (thrust / hover - 1) around the hover thrust 0.5, ArduCopter's a climb
        rate. ArduCopter levels out (climb 0) after GUID_TIMEOUT without a new target."""
        sp = self.attitude_sp
        if sp is None or self.goal.vel is None:
            return
        now = self.now
        dt = max(now - self.attitude_step_s, 0.0)
        self.attitude_step_s = now
        roll, pitch, _, thrust = sp
        cc = self.rules.attitude_thrust_is_climb_rate
        if cc and now - self.attitude_sp_s > self.param("GUID_TIMEOUT"):
            roll, pitch, thrust = 0.0, 0.0, HOVER_THRUST
        tilt = (
            max(-MAX_TILT_RAD, min(MAX_TILT_RAD, pitch)),
            max(-MAX_TILT_RAD, min(MAX_TILT_RAD, roll)),
        )
        a_fwd = -GRAVITY_M_S2 * math.tan(tilt[0])  # nose down (pitch < 0): forward
        a_right = GRAVITY_M_S2 * math.tan(tilt[1])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        vel = self.goal.vel.astype(float)
        vel[0] += (c * a_fwd - s * a_right) * dt
        vel[1] += (s * a_fwd + c * a_right) * dt
        lim = self.body.limits
        vmax = float(lim.speed_xy_m_s[self.i])
        h = math.hypot(vel[0], vel[1])
        if h > vmax:  # no wind-up beyond what the vehicle can fly
            vel[:2] *= vmax / h
        up, dn = float(lim.speed_up_m_s[self.i]), float(lim.speed_dn_m_s[self.i])
        if cc:  # thrust 0.5: hold height, 1: WPNAV_SPEED_UP, 0: WPNAV_SPEED_DN
            vel[2] = -(thrust - 0.5) * 2.0 * up if thrust >= 0.5 else (0.5 - thrust) * 2.0 * dn
        else:
            vel[2] += GRAVITY_M_S2 * (1.0 - thrust / HOVER_THRUST) * dt
            vel[2] = min(max(vel[2], -up), dn)
        self.goal.vel = vel
        if self.landed and self.landed_state == LANDED_ON_GROUND and vel[2] < -0.1:
            self.landed_state = LANDED_TAKEOFF  # enough thrust lifts it off
            self.flight_started_s = now

    def _setpoint(
        self, mask: int, pos: FloatArray, vel: FloatArray, yaw: float, yaw_rate: float, frame: int
    ) -> None:
        now = self.now
        self.setpoint_times.append(now)
        if self.mode.behaviour is not Behaviour.GUIDED:
            return  # ArduCopter ignores them outside GUIDED; PX4 only counts them
        use_pos = tuple(not mask & b for b in (TM_X, TM_Y, TM_Z))
        vel_axes = tuple(not mask & b for b in (TM_VX, TM_VY, TM_VZ))
        if not any(use_pos) and not any(vel_axes):
            return  # acceleration-only or empty setpoint: a keep-alive
        used = [x for x, u in zip((*pos, *vel), (*use_pos, *vel_axes), strict=True) if u]
        if not all(math.isfinite(float(x)) and abs(float(x)) < 1e6 for x in used):
            return  # NaN/inf or absurd values in a used field: ignored
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        body = frame in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED)
        offset = frame != mav.MAV_FRAME_LOCAL_NED
        p = np.where(use_pos, pos.astype(float), 0.0)  # ignored fields may hold anything
        v = np.where(vel_axes, vel.astype(float), 0.0)
        if body:
            p[:2] = [c * p[0] - s * p[1], s * p[0] + c * p[1]]
            v[:2] = [c * v[0] - s * v[1], s * v[0] + c * v[1]]
        cur = self.est_pos
        if offset:
            p = p + cur
        if self.landed and self.armed and self.rules.guided_needs_takeoff:
            return  # ArduCopter GUIDED does not move a landed vehicle (takeoff first)
        if not self.armed:
            return
        target = np.where(use_pos, p, cur)
        yaw_t: float | None = None
        rate_t: float | None = None
        face = False
        if not mask & TM_YAW and math.isfinite(yaw):
            yaw_t = float(yaw)
        elif not mask & TM_YAW_RATE and math.isfinite(yaw_rate):
            rate_t = float(yaw_rate)
        else:
            yaw_t = self.goal.yaw_rad if self.goal.yaw_rad is not None else self.yaw
            face = self.rules.position_setpoint_faces_target and any(use_pos)
        self.attitude_sp = None  # a position / velocity setpoint replaces an attitude target
        self.goal = Goal(
            pos=target,
            pos_mask=(bool(use_pos[0]), bool(use_pos[1]), bool(use_pos[2])),
            vel=v,
            yaw_rad=yaw_t,
            yaw_rate_rad_s=rate_t,
            face_travel=face,
        )
        self.guided_velocity_active = not all(use_pos) and any(vel_axes)
        if self.guided_velocity_active:
            self.last_velocity_setpoint_s = now
        if self.landed and (v[2] < -0.1 or (use_pos[2] and p[2] < cur[2] - 0.3)):
            self.landed_state = LANDED_TAKEOFF  # PX4 offboard can take off
            self.flight_started_s = now

    def reposition(
        self, lat: float, lon: float, alt_amsl: float, speed: float, yaw_deg: float
    ) -> int:
        """MAV_CMD_DO_REPOSITION (PX4: go there in AUTO.LOITER; ArduCopter: GUIDED target), at
        the autopilot's reposition speed (``AutopilotRules.reposition_speed``)."""
        if not self.armed or self.landed:
            return self.p.refuse_result
        cur = self.est_pos
        n, e = float(cur[0]), float(cur[1])
        if math.isfinite(lat) and math.isfinite(lon):
            if abs(lat) > 90 or abs(lon) > 180:
                return mav.MAV_RESULT_DENIED
            ned = self.geo.to_ned(lat, lon, self.geo.alt0_m)[0]
            n, e = float(ned[0]), float(ned[1])
            if math.hypot(n - float(cur[0]), e - float(cur[1])) > 50_000.0:
                return mav.MAV_RESULT_DENIED
        down = float(cur[2]) if not math.isfinite(alt_amsl) else self.geo.alt0_m - alt_amsl
        if abs(down) > 10_000:
            return mav.MAV_RESULT_DENIED
        result = self.rules.reposition_mode(self)  # ArduCopter: GUIDED; PX4: AUTO.LOITER
        if result != ACCEPTED:
            return result
        self.goal = Goal(
            pos=np.array([n, e, down]),
            face_travel=not math.isfinite(yaw_deg),
            yaw_rad=math.radians(yaw_deg) if math.isfinite(yaw_deg) else None,
            speed_xy_m_s=self.rules.reposition_speed(self, speed),
        )
        self.guided_velocity_active = False
        self.attitude_sp = None
        return ACCEPTED

    def condition_yaw(self, angle_deg: float, direction: float, *, relative: bool) -> int:
        """MAV_CMD_CONDITION_YAW in GUIDED: turn to ``angle_deg`` (relative: by it, clockwise
        unless ``direction`` < 0); MAV_RESULT."""
        if self.mode.behaviour is not Behaviour.GUIDED or not self.armed:
            return self.p.refuse_result
        if not math.isfinite(angle_deg):
            return mav.MAV_RESULT_DENIED
        target = math.radians(angle_deg)
        if relative:
            target = self.yaw + (target if direction >= 0 else -target)
        self.goal.yaw_rad = target
        self.goal.yaw_rate_rad_s = None
        self.goal.face_travel = False
        return ACCEPTED

    def _guided_update(self) -> None:
        self._attitude_step()
        self.rules.guided_update(self)  # ArduCopter GUID_TIMEOUT, PX4 COM_OF_LOSS_T
