"""Flight modes and arming: mode changes and their checks, what entering a mode does,
arming and disarming with the autopilots' refusals, and auto-disarm on the ground."""

from __future__ import annotations

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from sim.flight.base import (
    ACCEPTED,
    LANDED_ON_GROUND,
    Goal,
    VehicleBase,
)
from sim.personality import Behaviour, ModeSpec


class ModesMixin(VehicleBase):
    """Modes, arming, disarming and auto-disarm."""

    def set_mode(self, name: str, *, reason: str = "") -> None:
        """Switch mode unconditionally (the checks live in :meth:`try_mode`)."""
        new = self.p.mode(name)
        old = self.mode
        self.mode = new
        self.mode_changes.append((self.now, name))
        self._enter(new, old)
        if reason:
            self.text(self.rules.text.reason_severity, reason)

    def try_mode(self, custom_mode: int) -> int:
        """MAV_RESULT of a mode-change request; on success the mode has changed."""
        spec = self.p.mode_by_number(custom_mode)
        if spec is None:
            return self.rules.unknown_mode_result
        refuse = self.p.refuse_result
        if spec.needs_rc and self.rules.pilot_sticks(self) is None:  # manual control (RC)
            self.text(
                mav.MAV_SEVERITY_CRITICAL,
                f"Switching to {spec.name} is currently not available: no RC",
            )
            return refuse
        if spec.needs_position and not self.has_position:
            self.text(mav.MAV_SEVERITY_CRITICAL, self.rules.text.mode_needs_position)
            return refuse
        refusal = self.rules.mode_refusal(self, spec)
        if refusal is not None:
            self.text(mav.MAV_SEVERITY_CRITICAL, refusal)
            return refuse
        if spec is not self.mode:
            self.set_mode(spec.name)
        return ACCEPTED

    def _enter(self, new: ModeSpec, old: ModeSpec) -> None:
        b = new.behaviour
        pos = self.est_pos
        if b in (Behaviour.HOLD, Behaviour.MANUAL, Behaviour.BRAKE):
            self.goal = Goal(pos=self.stop_point(), yaw_rad=self.yaw)
        elif b is Behaviour.GUIDED:
            self.goal = Goal(pos=self.stop_point(), yaw_rad=self.yaw)
            self.guided_velocity_active = False
            self.attitude_sp = None
        elif b is Behaviour.LAND:
            self.land_xy = pos[:2].copy()
        elif b is Behaviour.RTL:
            self._start_rtl()
        elif b is Behaviour.MISSION:
            self.start_mission()
        elif b is Behaviour.CIRCLE:
            self._circle_enter()
        elif b is Behaviour.ORBIT:
            self._orbit_enter()
        elif b is Behaviour.FOLLOW:
            self._follow_enter()
        elif b is Behaviour.TAKEOFF:
            if self.takeoff_alt_m is None:
                self.takeoff_alt_m = self.param("MIS_TAKEOFF_ALT")
            self.goal = Goal(
                pos=np.array([pos[0], pos[1], self.home_ned[2] - self.takeoff_alt_m]),
                yaw_rad=self.yaw,
                speed_up_m_s=self.rules.takeoff_speed(self),
            )
        if b is not Behaviour.TAKEOFF and not (b is Behaviour.GUIDED and self.rules.guided_takeoff):
            self.takeoff_alt_m = None  # a takeoff in progress ends with the mode
        if (
            old.behaviour is Behaviour.MISSION
            and b is not Behaviour.MISSION
            and self.mission_state != mav.MISSION_STATE_COMPLETE
        ):
            self.mission_state = (
                mav.MISSION_STATE_PAUSED
                if self.mission_store.items()
                else mav.MISSION_STATE_NO_MISSION
            )

    def arm(self, force: bool = False) -> int:
        refuse = self.p.refuse_result
        if self.armed:
            return ACCEPTED  # both autopilots acknowledge arming an armed vehicle
        if not force:
            if not self.on_ground:
                # disarmed in the air (forced disarm, free fall): neither autopilot re-arms
                self.text(mav.MAV_SEVERITY_CRITICAL, self.rules.text.arm_in_air)
                return refuse
            if self.mode.needs_position and not self.has_position:
                self.text(mav.MAV_SEVERITY_CRITICAL, self.rules.text.arm_no_fix)
                return refuse
            if self.body.battery_remaining() < 0.1:
                self.text(mav.MAV_SEVERITY_CRITICAL, self.rules.text.arm_low_battery)
                return refuse
            if (
                self.mode.behaviour is Behaviour.LAND
                or self.mode.behaviour is Behaviour.RTL
                or self.mode.prevents_arming
            ):
                self.text(
                    mav.MAV_SEVERITY_CRITICAL, self.rules.text.arm_mode.format(mode=self.mode.name)
                )
                return refuse
            refusal = self.rules.arm_refusal(self)
            if refusal is not None:
                self.text(mav.MAV_SEVERITY_CRITICAL, refusal)
                return refuse
        self.armed = True
        self.armed_since_s = self.now
        self.flight_started_s = None
        self.text(mav.MAV_SEVERITY_INFO, self.rules.text.armed)
        if self.mode.behaviour is Behaviour.MISSION:
            self.start_mission()
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "") -> int:
        if not self.armed:
            return ACCEPTED
        if not force and not self.landed:
            self.text(mav.MAV_SEVERITY_CRITICAL, self.rules.text.disarm_in_air)
            return self.p.refuse_result
        self.armed = False
        self.armed_since_s = None
        self.takeoff_alt_m = None
        self.text(mav.MAV_SEVERITY_INFO, reason or self.rules.text.disarmed)
        return ACCEPTED

    def _disarm_landed(self) -> None:
        """Touchdown at the end of LAND, RTL or a NAV_LAND item."""
        if self.rules.disarm_at_touchdown:
            self.disarm(force=True, reason="Disarming motors (landed)")

    def _auto_disarm_check(self) -> None:
        """ArduCopter DISARM_DELAY / PX4 COM_DISARM_PRFLT (never took off) and
        COM_DISARM_LAND (after landing)."""
        if not self.armed or not self.landed or self.armed_since_s is None:
            return
        if self.landed_state != LANDED_ON_GROUND:
            return
        idle = self.now - self.armed_since_s
        delay, reason = self.rules.auto_disarm(self)
        if delay > 0 and idle >= delay:
            self.disarm(force=True, reason=reason)
