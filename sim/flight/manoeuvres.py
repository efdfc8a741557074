"""Takeoff, landing and return to launch: the manoeuvres both personalities fly outside a
mission (and inside one, for NAV_TAKEOFF, NAV_LAND and NAV_RETURN_TO_LAUNCH items)."""

from __future__ import annotations

import math

import numpy as np

from sim.flight.base import (
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    Goal,
    VehicleBase,
)
from sim.physics import PhysicsConfig

VELOCITY_LAG_S = PhysicsConfig.velocity_lag_s  # the physics' velocity response (s)


class ManoeuvresMixin(VehicleBase):
    """Takeoff, land and RTL."""

    def takeoff(self, alt_rel_m: float) -> int:
        """MAV_CMD_NAV_TAKEOFF to ``alt_rel_m`` above home (NaN: the default); MAV_RESULT."""
        return self.rules.takeoff(self, alt_rel_m)

    def _takeoff_mode_update(self) -> None:
        if self.landed and self.landed_state == LANDED_ON_GROUND and self.takeoff_alt_m:
            pos = self.est_pos
            self.goal = Goal(
                pos=np.array([pos[0], pos[1], self.home_ned[2] - self.takeoff_alt_m]),
                yaw_rad=self.yaw,
                speed_up_m_s=self.rules.takeoff_speed(self),
            )
            self.landed_state = LANDED_TAKEOFF
            self.flight_started_s = self.now
        if (
            self.takeoff_alt_m is not None
            and self.alt_rel_m >= self.takeoff_alt_m - self.rules.alt_radius(self)
        ):
            target_down = float(self.home_ned[2] - self.takeoff_alt_m)
            self.takeoff_alt_m = None
            self.set_mode(self.p.hold_mode)
            if self.goal.pos is not None:
                self.goal.pos[2] = target_down  # hold at the takeoff altitude

    def _start_rtl(self) -> None:
        pos = self.est_pos
        if self.landed:
            self.rtl_phase = "done"
            return
        self.rtl_alt_m = self.rules.rtl_alt(self)
        self.rtl_phase = "climb"
        self.rtl_phase_since_s = self.now
        self.goal = Goal(
            pos=np.array([pos[0], pos[1], self.home_ned[2] - self.rtl_alt_m]), yaw_rad=self.yaw
        )

    def _rtl_update(self) -> bool:
        """Advance RTL; True when the vehicle has landed (RTL complete)."""
        pos = self.est_pos
        now = self.now
        home = self.home_ned
        if self.rtl_phase == "climb":
            if self.alt_rel_m >= self.rtl_alt_m - 0.3:
                self.rtl_phase, self.rtl_phase_since_s = "return", now
                speed = self.rules.rtl_speed(self)
                self.goal = Goal(
                    pos=np.array([home[0], home[1], home[2] - self.rtl_alt_m]),
                    face_travel=True,
                    speed_xy_m_s=speed if speed > 0 else self.cruise_speed_m_s(),
                )
        elif self.rtl_phase == "return":
            if float(np.hypot(*(pos[:2] - home[:2]))) <= 0.5:
                self.rtl_phase, self.rtl_phase_since_s = "loiter", now
                descend = self.rules.rtl_loiter_alt(self)
                if descend is not None:
                    self.goal = Goal(
                        pos=np.array([home[0], home[1], home[2] - descend]), yaw_rad=self.yaw
                    )
        elif self.rtl_phase == "loiter":
            wait = self.rules.rtl_loiter_s(self)
            settled = (
                abs(float(self.goal.pos[2] - pos[2])) < 0.3 if self.goal.pos is not None else True
            )
            if settled and now - self.rtl_phase_since_s >= wait:
                final = self.rules.rtl_final_alt(self)
                if final > 0:
                    self.rtl_phase = "final"
                    self.goal = Goal(
                        pos=np.array([home[0], home[1], home[2] - final]), yaw_rad=self.yaw
                    )
                else:
                    self.rtl_phase = "land"
                    self.land_xy = home[:2].copy()
        elif self.rtl_phase == "land":
            return self._land_update()
        return self.rtl_phase == "done"

    def _land_update(self) -> bool:
        """Descend at the landing speed over ``land_xy``; True once landed."""
        pos = self.est_pos
        xy = self.land_xy if self.land_xy is not None else pos[:2]
        self.goal = Goal(
            pos=np.array([xy[0], xy[1], pos[2]]),
            pos_mask=(True, True, False),
            vel=np.array([0.0, 0.0, self.rules.land_speed(self)]),
            yaw_rad=self.yaw,
        )
        if not self.landed:
            self.landed_state = LANDED_LANDING
        return self.landed

    # -- ArduCopter CIRCLE ---------------------------------------------------------------------

    def _circle_enter(self) -> None:
        """AC_Circle::init: the centre is CIRCLE_RADIUS ahead of the stopping point along the
        heading; the speed is CIRCLE_RATE (deg/s, > 0 clockwise) times the radius, limited to
        WPNAV_SPEED and to sqrt(0.5 WPNAV_ACCEL r) (AC_Circle::calc_velocities)."""
        stop = self.stop_point()
        r = max(self.param("CIRCLE_RADIUS"), 0.0) / 100.0
        ahead = np.array([math.cos(self.yaw), math.sin(self.yaw), 0.0]) * r
        self.circle_centre = stop + ahead
        self.circle_radius_m = r
        lim = self.body.limits
        vmax = float(lim.speed_xy_m_s[self.i])
        if r > 0:
            vmax = min(vmax, math.sqrt(0.5 * float(lim.accel_xy_m_s2[self.i]) * r))
        speed = math.radians(self.param("CIRCLE_RATE")) * r
        self.circle_speed_m_s = max(-vmax, min(vmax, speed))
        self.goal = Goal(pos=stop, yaw_rad=self.yaw)

    def _circle_update(self) -> None:
        """Fly the circle: the tangential speed plus a radial correction towards the radius
        (1/s), at the centre's altitude, facing the centre; radius 0 turns in place at
        CIRCLE_RATE (a panorama)."""
        c = self.circle_centre
        if c is None:
            return
        r = self.circle_radius_m
        if r < 0.1:
            self.goal = Goal(pos=c.copy(), yaw_rate_rad_s=math.radians(self.param("CIRCLE_RATE")))
            return
        d = self.est_pos[:2] - c[:2]
        dist = float(np.hypot(d[0], d[1]))
        u = d / dist if dist > 1e-3 else np.array([1.0, 0.0])
        tangent = np.array([-u[1], u[0]])  # clockwise seen from above (north -> east)
        vel_xy = tangent * self.circle_speed_m_s + (r - dist) * u
        # lead the turn by the velocity response (PhysicsConfig.velocity_lag_s, 0.25 s), the
        # centripetal feed-forward a velocity command can carry: no outward drift
        a = self.circle_speed_m_s / r * VELOCITY_LAG_S
        ca, sa = math.cos(a), math.sin(a)
        vel_xy = np.array([ca * vel_xy[0] - sa * vel_xy[1], sa * vel_xy[0] + ca * vel_xy[1]])
        self.goal = Goal(
            pos=np.array([0.0, 0.0, float(c[2])]),
            pos_mask=(False, False, True),
            vel=np.array([vel_xy[0], vel_xy[1], 0.0]),
            yaw_rad=math.atan2(-float(d[1]), -float(d[0])) if dist > 0.5 else self.yaw,
        )
