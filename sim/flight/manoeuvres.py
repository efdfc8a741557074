"""Takeoff, landing and return to launch: the manoeuvres both personalities fly outside a
mission (and inside one, for NAV_TAKEOFF, NAV_LAND and NAV_RETURN_TO_LAUNCH items)."""

from __future__ import annotations

import math

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from sim.flight.base import (
    ACCEPTED,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    Goal,
    VehicleBase,
)
from sim.personality import Behaviour


class ManoeuvresMixin(VehicleBase):
    """Takeoff, land and RTL."""

    def takeoff(self, alt_rel_m: float) -> int:
        refuse = self.p.refuse_result
        if self.is_ardupilot:
            if self.mode.behaviour is not Behaviour.GUIDED or not self.armed or not self.landed:
                reason = ("Takeoff: not armed" if not self.armed else "Takeoff: already flying"
                          if not self.landed else "Takeoff: mode not GUIDED")
                self.text(mav.MAV_SEVERITY_CRITICAL, reason)
                return refuse
            if not math.isfinite(alt_rel_m) or alt_rel_m > 10_000:
                return mav.MAV_RESULT_DENIED
            alt = max(alt_rel_m, 0.5)
            self.takeoff_alt_m = alt
            pos = self.est_pos
            self.goal = Goal(pos=np.array([pos[0], pos[1], self.home_ned[2] - alt]),
                             yaw_rad=self.yaw, speed_up_m_s=self._takeoff_speed())
            self.landed_state = LANDED_TAKEOFF
            self.flight_started_s = self.now
            return ACCEPTED
        # PX4: NAV_TAKEOFF switches to AUTO.TAKEOFF; an armed, landed vehicle then climbs
        if not self.has_position:
            self.text(mav.MAV_SEVERITY_CRITICAL, "Takeoff denied: no valid position")
            return refuse
        if not self.landed:
            self.text(mav.MAV_SEVERITY_CRITICAL, "Takeoff denied: already in air")
            return refuse
        if math.isfinite(alt_rel_m) and alt_rel_m > 10_000:
            return mav.MAV_RESULT_DENIED
        self.takeoff_alt_m = alt_rel_m if math.isfinite(alt_rel_m) and alt_rel_m > 0 \
            else self.param("MIS_TAKEOFF_ALT")
        assert self.p.takeoff_mode is not None
        self.set_mode(self.p.takeoff_mode)
        return ACCEPTED

    def _takeoff_mode_update(self) -> None:
        if self.landed and self.landed_state == LANDED_ON_GROUND and self.takeoff_alt_m:
            pos = self.est_pos
            self.goal = Goal(pos=np.array([pos[0], pos[1], self.home_ned[2] - self.takeoff_alt_m]),
                             yaw_rad=self.yaw, speed_up_m_s=self._takeoff_speed())
            self.landed_state = LANDED_TAKEOFF
            self.flight_started_s = self.now
        if self.takeoff_alt_m is not None and \
                self.alt_rel_m >= self.takeoff_alt_m - self._alt_radius():
            target_down = float(self.home_ned[2] - self.takeoff_alt_m)
            self.takeoff_alt_m = None
            self.set_mode(self.p.hold_mode)
            if self.goal.pos is not None:
                self.goal.pos[2] = target_down  # hold at the takeoff altitude

    def _start_rtl(self) -> None:
        pos = self.est_pos
        alt = self.alt_rel_m
        if self.landed:
            self.rtl_phase = "done"
            return
        if self.is_ardupilot:
            self.rtl_alt_m = max(alt, self.param("RTL_ALT") / 100.0)
        else:
            far = float(np.hypot(*(pos[:2] - self.home_ned[:2]))) > self.acceptance_radius_m()
            self.rtl_alt_m = max(alt, self.param("RTL_RETURN_ALT")) if far else alt
        self.rtl_phase = "climb"
        self.rtl_phase_since_s = self.now
        self.goal = Goal(pos=np.array([pos[0], pos[1], self.home_ned[2] - self.rtl_alt_m]),
                         yaw_rad=self.yaw)

    def _rtl_update(self) -> bool:
        """Advance RTL; True when the vehicle has landed (RTL complete)."""
        pos = self.est_pos
        now = self.now
        home = self.home_ned
        if self.rtl_phase == "climb":
            if self.alt_rel_m >= self.rtl_alt_m - 0.3:
                self.rtl_phase, self.rtl_phase_since_s = "return", now
                speed = self.param("RTL_SPEED") / 100.0 if self.is_ardupilot else 0.0
                self.goal = Goal(pos=np.array([home[0], home[1], home[2] - self.rtl_alt_m]),
                                 face_travel=True,
                                 speed_xy_m_s=speed if speed > 0 else self.cruise_speed_m_s())
        elif self.rtl_phase == "return":
            if float(np.hypot(*(pos[:2] - home[:2]))) <= 0.5:
                self.rtl_phase, self.rtl_phase_since_s = "loiter", now
                if not self.is_ardupilot:
                    descend = min(self.rtl_alt_m, self.param("RTL_DESCEND_ALT"))
                    self.goal = Goal(pos=np.array([home[0], home[1], home[2] - descend]),
                                     yaw_rad=self.yaw)
        elif self.rtl_phase == "loiter":
            wait = (self.param("RTL_LOIT_TIME") / 1000.0 if self.is_ardupilot
                    else max(self.param("RTL_LAND_DELAY"), 0.0))
            settled = abs(float(self.goal.pos[2] - pos[2])) < 0.3 if self.goal.pos is not None \
                else True
            if settled and now - self.rtl_phase_since_s >= wait:
                final = self.param("RTL_ALT_FINAL") / 100.0 if self.is_ardupilot else 0.0
                if final > 0:
                    self.rtl_phase = "final"
                    self.goal = Goal(pos=np.array([home[0], home[1], home[2] - final]),
                                     yaw_rad=self.yaw)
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
        self.goal = Goal(pos=np.array([xy[0], xy[1], pos[2]]), pos_mask=(True, True, False),
                         vel=np.array([0.0, 0.0, self.land_speed_m_s()]), yaw_rad=self.yaw)
        if not self.landed:
            self.landed_state = LANDED_LANDING
        return self.landed
