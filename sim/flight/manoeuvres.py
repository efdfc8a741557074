"""Takeoff, landing and return to launch: the manoeuvres both personalities fly outside a
mission (and inside one, for NAV_TAKEOFF, NAV_LAND and NAV_RETURN_TO_LAUNCH items); and the two
circles: ArduCopter's CIRCLE mode and PX4's Orbit mode.

PX4 Orbit follows ``FlightTaskOrbit`` (PX4 v1.14, src/modules/flight_mode_manager/tasks/Orbit):
``activate()`` starts a 1 m, 1 m/s clockwise circle around the current position;
``applyCommandParameters()`` takes MAV_CMD_DO_ORBIT's radius (param1, its sign the direction),
tangential speed (param2), yaw behaviour (param3, ORBIT_YAW_BEHAVIOUR) and centre (param5/6 and
the AMSL altitude param7; NaN keeps the current value); ``_sanitizeParams()`` clamps the radius
to 1..1000 m and the speed to 10 m/s, and lowers the speed below sqrt(2 m/s/s * r); away from
the circle (more than 2 m off the radius or NAV_MC_ALT_RAD off the altitude) the vehicle first
flies to the closest point of it at MPC_XY_CRUISE, facing the centre, then rounds it with
``_generate_circle_setpoints()``'s law.
"""

from __future__ import annotations

import math

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from sim.flight.base import (
    ACCEPTED,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    FloatArray,
    Goal,
    VehicleBase,
)
from sim.personality import Behaviour
from sim.physics import PhysicsConfig

VELOCITY_LAG_S = PhysicsConfig.velocity_lag_s  # the physics' velocity response (s)

# FlightTaskOrbit's limits (constants in v1.14, not parameters)
ORBIT_RADIUS_MIN_M, ORBIT_RADIUS_MAX_M = 1.0, 1000.0
ORBIT_SPEED_MAX_M_S = 10.0
ORBIT_ACCEL_MAX_M_S2 = 2.0  # centripetal
ORBIT_ON_CIRCLE_M = 2.0  # _horizontal_acceptance_radius of _is_position_on_circle()
ORBIT_YAW_FACE_CENTRE, ORBIT_YAW_INITIAL, ORBIT_YAW_UNCONTROLLED = 0, 1, 2
ORBIT_YAW_TANGENT, ORBIT_YAW_RC = 3, 4
MAX_CENTRE_RANGE_M = 50_000.0  # the stub's containment (as DO_REPOSITION's)


def orbit_sanitize(radius_m: float, speed_m_s: float) -> tuple[float, float]:
    """``FlightTaskOrbit::_sanitizeParams``: radius within 1..1000 m, speed within +-10 m/s
    and below the centripetal limit sqrt(a r) (a small radius wins over a high speed)."""
    r = min(max(radius_m, ORBIT_RADIUS_MIN_M), ORBIT_RADIUS_MAX_M)
    v = min(max(speed_m_s, -ORBIT_SPEED_MAX_M_S), ORBIT_SPEED_MAX_M_S)
    if v * v >= ORBIT_ACCEL_MAX_M_S2 * r:
        v = math.copysign(math.sqrt(ORBIT_ACCEL_MAX_M_S2 * r), v) if v else 0.0
    return r, v


class ManoeuvresMixin(VehicleBase):
    """Takeoff, land and RTL; ArduCopter CIRCLE and PX4 Orbit."""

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
        self.goal = self._round_goal(c, r, ORBIT_YAW_FACE_CENTRE)

    def _round_goal(self, c: FloatArray, r: float, yaw_behaviour: int) -> Goal:
        """The circle law of both modes (PX4 ``_generate_circle_setpoints``): tangential speed
        ``circle_speed_m_s`` (> 0 clockwise) plus the radial error times 1/s, at the centre's
        altitude; the heading per ORBIT_YAW_BEHAVIOUR (CIRCLE: facing the centre)."""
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
        yaw: float | None = self.yaw
        if yaw_behaviour == ORBIT_YAW_INITIAL:
            yaw = self.orbit_initial_yaw_rad
        elif yaw_behaviour == ORBIT_YAW_TANGENT:
            sign = 1.0 if self.circle_speed_m_s >= 0 else -1.0
            yaw = math.atan2(sign * float(d[0]), -sign * float(d[1]))
        elif yaw_behaviour not in (ORBIT_YAW_UNCONTROLLED, ORBIT_YAW_RC) and dist > 0.5:
            yaw = math.atan2(-float(d[1]), -float(d[0]))  # front to the centre (the default)
        return Goal(
            pos=np.array([0.0, 0.0, float(c[2])]),
            pos_mask=(False, False, True),
            vel=np.array([vel_xy[0], vel_xy[1], 0.0]),
            yaw_rad=yaw,
        )

    # -- PX4 Orbit -----------------------------------------------------------------------------

    def orbit(
        self,
        radius_m: float,
        speed_m_s: float,
        yaw_behaviour: float,
        lat: float,
        lon: float,
        alt_amsl_m: float,
    ) -> int:
        """MAV_CMD_DO_ORBIT (PX4 Commander): switch to Orbit (refused as any switch to it is:
        TEMPORARILY_REJECTED and ``Orbit command rejected``), then hand the parameters to the
        orbit task (``FlightTaskOrbit::applyCommandParameters``); NaN keeps a value. A centre
        beyond the stub's 50 km or a latitude/longitude outside the globe is DENIED."""
        orbit_mode = next(m for m in self.p.modes if m.behaviour is Behaviour.ORBIT)
        centre_ne: tuple[float, float] | None = None
        if math.isfinite(lat) and math.isfinite(lon):
            if abs(lat) > 90 or abs(lon) > 180:
                return mav.MAV_RESULT_DENIED
            ned = self.geo.to_ned(lat, lon, self.geo.alt0_m)[0]
            centre_ne = (float(ned[0]), float(ned[1]))
            if math.dist(centre_ne, (float(self.est_pos[0]), float(self.est_pos[1]))) > (
                MAX_CENTRE_RANGE_M
            ):
                return mav.MAV_RESULT_DENIED
        down = self.geo.alt0_m - alt_amsl_m if math.isfinite(alt_amsl_m) else None
        if down is not None and abs(down) > 10_000:
            return mav.MAV_RESULT_DENIED
        result = self.try_mode(orbit_mode.custom_mode)
        if result != ACCEPTED:
            self.text(mav.MAV_SEVERITY_CRITICAL, "Orbit command rejected")
            return result
        clockwise = self.circle_speed_m_s > 0
        r = self.circle_radius_m
        speed = abs(self.circle_speed_m_s)
        if math.isfinite(radius_m):
            clockwise = radius_m > 0  # the sign of the radius is the direction (MAVLink)
            r = abs(radius_m)
        if math.isfinite(speed_m_s):
            speed = speed_m_s
        self.circle_radius_m, self.circle_speed_m_s = orbit_sanitize(
            r, speed if clockwise else -speed
        )
        if math.isfinite(yaw_behaviour) and abs(yaw_behaviour) < 256:
            self.orbit_yaw_behaviour = int(yaw_behaviour)
        self.orbit_initial_yaw_rad = self.yaw
        c = self.circle_centre if self.circle_centre is not None else self.est_pos.copy()
        if centre_ne is not None:
            c[0], c[1] = centre_ne
        if down is not None:
            c[2] = down
        self.circle_centre = c
        self.orbit_approach = not self._on_orbit()
        return ACCEPTED

    def _orbit_enter(self) -> None:
        """``FlightTaskOrbit::activate``: 1 m radius, 1 m/s clockwise, around the current
        position (at its altitude), facing the centre."""
        self.circle_centre = self.est_pos.copy()
        self.circle_radius_m, self.circle_speed_m_s = orbit_sanitize(ORBIT_RADIUS_MIN_M, 1.0)
        self.orbit_yaw_behaviour = ORBIT_YAW_FACE_CENTRE
        self.orbit_initial_yaw_rad = self.yaw
        self.orbit_approach = False
        self.goal = Goal(pos=self.stop_point(), yaw_rad=self.yaw)

    def _on_orbit(self) -> bool:
        """``_is_position_on_circle``: within 2 m of the radius and NAV_MC_ALT_RAD of the
        altitude."""
        c = self.circle_centre
        if c is None:
            return False
        p = self.est_pos
        dist = float(np.hypot(p[0] - c[0], p[1] - c[1]))
        return abs(dist - self.circle_radius_m) < ORBIT_ON_CIRCLE_M and abs(
            float(p[2] - c[2])
        ) < self.rules.alt_radius(self)

    def _orbit_update(self) -> None:
        """Approach the circle (straight to its closest point at MPC_XY_CRUISE, facing the
        centre) or round it; a landed vehicle stays where it is (no takeoff in Orbit)."""
        c = self.circle_centre
        if c is None or self.landed:
            return
        on = self._on_orbit()
        if on:
            self.orbit_approach = False
        elif not self.orbit_approach:
            self.orbit_approach = True  # pushed off the circle: approach it again
        if not self.orbit_approach:
            self.goal = self._round_goal(c, self.circle_radius_m, self.orbit_yaw_behaviour)
            return
        p = self.est_pos
        d = p[:2] - c[:2]
        dist = float(np.hypot(d[0], d[1]))
        u = d / dist if dist > 1e-3 else np.array([1.0, 0.0])
        target = c[:2] + u * self.circle_radius_m
        self.goal = Goal(
            pos=np.array([target[0], target[1], float(c[2])]),
            yaw_rad=math.atan2(-float(d[1]), -float(d[0])) if dist > 0.5 else self.yaw,
            speed_xy_m_s=max(self.param("MPC_XY_CRUISE"), 0.5),
        )
