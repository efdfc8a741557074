"""External control: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT setpoints, PX4's offboard
stream check and loss failsafe, ArduCopter's GUID_TIMEOUT, and DO_REPOSITION."""

from __future__ import annotations

import math

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from sim.flight.base import (
    ACCEPTED,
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
    Message,
    VehicleBase,
)
from sim.personality import Behaviour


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
        self.rules.guided_update(self)  # ArduCopter GUID_TIMEOUT, PX4 COM_OF_LOSS_T
