"""One simulated vehicle's flight controller: modes, arming, takeoff, landing, RTL, AUTO missions
and external setpoints, as ArduCopter and PX4 behave from the outside.

The vehicle owns one row of the swarm's physics arrays (:mod:`sim.physics`) and writes its
:class:`~sim.physics.Targets` row at the controller rate; the protocol state machines of the
MAVLink core (:mod:`mavswarm.mavlink`) serve missions, commands, parameters and message
intervals, and this module supplies their vehicle-side decisions.

Behaviour references (from the outside, as documented by the projects):
- ArduCopter: GUIDED (``ModeGuided``: SET_POSITION_TARGET_* accepted only in GUIDED, velocity
  and acceleration targets expire after ``GUID_TIMEOUT``, no motion while landed until
  MAV_CMD_NAV_TAKEOFF), AUTO (``ModeAuto``: item 0 is home, execution starts at item 1, refusing
  AUTO when armed on the ground unless the mission starts with a takeoff, MISSION_ITEM_REACHED
  on arrival before any hold time, loiter at the last item when the mission ends), LAND
  (``LAND_SPEED_HIGH`` above ``LAND_ALT_LOW``, then ``LAND_SPEED``; disarm on touchdown), RTL
  (climb to ``RTL_ALT``, return, loiter ``RTL_LOIT_TIME``, land), ``DISARM_DELAY``.
- PX4: Commander/Navigator (AUTO.TAKEOFF to ``MIS_TAKEOFF_ALT`` then AUTO.LOITER, OFFBOARD
  only while setpoints stream faster than 2 Hz, ``COM_OF_LOSS_T`` failsafe to AUTO.LOITER,
  mission acceptance ``NAV_ACC_RAD``/item param2 and ``NAV_MC_ALT_RAD``, AUTO.LOITER after the
  last item, RTL to ``RTL_RETURN_ALT``, ``COM_DISARM_LAND`` and ``COM_DISARM_PRFLT``).

Simplifications (documented in docs/sim.md): no RC (manual modes hold position when airborne),
acceleration-only setpoints are ignored, waypoints are flown as straight lines with a stop-free
square-root approach, DO_* mission items execute instantly in sequence.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MissionItem
from sim.personality import Behaviour, ModeSpec, Personality
from sim.services import VehicleServices

FloatArray = npt.NDArray[np.float64]
Message = Any

M = mav
TM_X, TM_Y, TM_Z = 1, 2, 4
TM_VX, TM_VY, TM_VZ = 8, 16, 32
TM_AX, TM_AY, TM_AZ = 64, 128, 256
TM_YAW, TM_YAW_RATE = 1024, 2048

ACCEPTED = mav.MAV_RESULT_ACCEPTED
UNSUPPORTED = mav.MAV_RESULT_UNSUPPORTED
DENIED = mav.MAV_RESULT_DENIED
FAILED = mav.MAV_RESULT_FAILED
TEMP_REJECTED = mav.MAV_RESULT_TEMPORARILY_REJECTED

LANDED_ON_GROUND = mav.MAV_LANDED_STATE_ON_GROUND
LANDED_IN_AIR = mav.MAV_LANDED_STATE_IN_AIR
LANDED_TAKEOFF = mav.MAV_LANDED_STATE_TAKEOFF
LANDED_LANDING = mav.MAV_LANDED_STATE_LANDING

FORCE_MAGIC = 21196.0  # param2 of COMPONENT_ARM_DISARM that skips checks (both autopilots)


@dataclass
class Goal:
    """The controller's current manoeuvre in the estimate frame (NED metres)."""

    pos: FloatArray | None = None  # (3,) position target
    pos_mask: tuple[bool, bool, bool] = (True, True, True)
    vel: FloatArray | None = None  # (3,) velocity target / feed-forward
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    face_travel: bool = False  # turn towards the horizontal position target
    speed_xy_m_s: float | None = None  # manoeuvre speed (None: the vehicle limit)
    speed_up_m_s: float | None = None  # climb rate of the manoeuvre (None: the limit)


class Vehicle:
    """The controller of one vehicle (system id ``system_id``); ``services`` is all it sees of
    the simulation around it (:mod:`sim.services`)."""

    def __init__(self, services: VehicleServices, system_id: int, personality: Personality,
                 params: dict[str, float], home_ned: FloatArray) -> None:
        self.services = services
        self.clock = services.clock
        self.geo = services.geo
        self.body = services.body
        self.mission_store = services.mission
        self.i = services.body.index
        self.system_id = system_id
        self.p = personality
        self.params = params  # name -> value (the ParamServer keeps it in sync)
        self.mode: ModeSpec = personality.mode(personality.initial_mode)
        self.armed = False
        self.landed_state = LANDED_ON_GROUND
        self.gps_fix_type = mav.GPS_FIX_TYPE_3D_FIX
        self.satellites = 14
        self.home_ned = np.array(home_ned, dtype=float)  # where it stands at boot (truth)
        self.home_set = True
        self.goal = Goal()
        self.statustexts: deque[tuple[int, str]] = deque(maxlen=32)
        self.flight_started_s: float | None = None
        self.armed_since_s: float | None = None
        self.touchdown_since_s: float | None = None
        self.mode_entered_s = 0.0
        # guided / offboard
        self.setpoint_times: deque[float] = deque(maxlen=8)
        self.last_velocity_setpoint_s: float | None = None
        self.guided_velocity_active = False
        self.takeoff_alt_m: float | None = None  # relative to home, while taking off
        # mission execution
        self.mission_seq = 0
        self.mission_reached_seq = -1
        self.mission_item_started_s: float | None = None
        self.mission_hold_until_s: float | None = None
        self.mission_speed_m_s: float | None = None
        self.mission_finished = False
        self.mission_paused = False
        self.mission_sub: str = ""  # "takeoff", "wp", "land", "rtl" of the current item
        self.mission_state = mav.MISSION_STATE_NO_MISSION
        # rtl
        self.rtl_phase = ""
        self.rtl_alt_m = 0.0
        self.rtl_phase_since_s = 0.0
        self.land_xy: FloatArray | None = None
        self.events: list[tuple[float, str]] = []  # (time, text) for the log
        self.mode_changes: list[tuple[float, str]] = []
        self.on_mode_change: list[Any] = []
        self.failed = False  # its controller raised: it no longer runs (Swarm.fault)

    # -- convenience -----------------------------------------------------------------------

    @property
    def now(self) -> float:
        return self.clock.now_s

    @property
    def est_pos(self) -> FloatArray:
        """The vehicle's own position estimate (truth + GPS error), NED metres."""
        return self.body.est_pos()

    @property
    def vel(self) -> FloatArray:
        return self.body.vel()

    @property
    def yaw(self) -> float:
        return self.body.yaw()

    @property
    def alt_rel_m(self) -> float:
        return float(self.home_ned[2] - self.est_pos[2])

    @property
    def on_ground(self) -> bool:
        return self.body.on_ground()

    @property
    def landed(self) -> bool:
        return self.landed_state == LANDED_ON_GROUND

    @property
    def is_ardupilot(self) -> bool:
        return self.p.name == "ardupilot"

    def param(self, name: str) -> float:
        return float(self.params[name])

    def text(self, severity: int, message: str) -> None:
        self.statustexts.append((severity, message[:50]))
        self.events.append((self.now, message))

    @property
    def has_position(self) -> bool:
        return self.gps_fix_type >= mav.GPS_FIX_TYPE_3D_FIX

    # -- limits from parameters --------------------------------------------------------------

    def apply_limits(self) -> None:
        """Write the parameter-derived limits into this vehicle's row of the limit arrays."""
        lim = self.body.limits
        i = self.i
        if self.is_ardupilot:
            lim.speed_xy_m_s[i] = max(self.param("WPNAV_SPEED"), 20.0) / 100.0
            lim.speed_up_m_s[i] = max(self.param("WPNAV_SPEED_UP"), 10.0) / 100.0
            lim.speed_dn_m_s[i] = max(self.param("WPNAV_SPEED_DN"), 10.0) / 100.0
            lim.accel_xy_m_s2[i] = max(self.param("WPNAV_ACCEL"), 50.0) / 100.0
            lim.accel_z_m_s2[i] = max(self.param("WPNAV_ACCEL_Z"), 50.0) / 100.0
            lim.yaw_rate_rad_s[i] = math.radians(max(self.param("ATC_SLEW_YAW"), 500.0) / 100.0)
        else:
            lim.speed_xy_m_s[i] = max(self.param("MPC_XY_VEL_MAX"), 0.5)
            lim.speed_up_m_s[i] = max(self.param("MPC_Z_VEL_MAX_UP"), 0.5)
            lim.speed_dn_m_s[i] = max(self.param("MPC_Z_VEL_MAX_DN"), 0.5)
            lim.accel_xy_m_s2[i] = max(self.param("MPC_ACC_HOR"), 0.5)
            lim.accel_z_m_s2[i] = max(self.param("MPC_ACC_UP_MAX"), 0.5)
            lim.yaw_rate_rad_s[i] = math.radians(max(self.param("MPC_YAWRAUTO_MAX"), 5.0))

    def cruise_speed_m_s(self) -> float:
        if self.mission_speed_m_s is not None:
            return self.mission_speed_m_s
        if self.is_ardupilot:
            return self.param("WPNAV_SPEED") / 100.0
        return self.param("MPC_XY_CRUISE")

    def acceptance_radius_m(self, item: MissionItem | None = None) -> float:
        if self.is_ardupilot:
            return max(self.param("WPNAV_RADIUS") / 100.0, 0.05)
        if item is not None and item.param2 > 0:
            return float(item.param2)
        return max(self.param("NAV_ACC_RAD"), 0.05)

    def land_speed_m_s(self) -> float:
        alt = self.alt_rel_m
        if self.is_ardupilot:
            if alt > self.param("LAND_ALT_LOW") / 100.0:
                high = self.param("LAND_SPEED_HIGH")
                return (high if high > 0 else self.param("WPNAV_SPEED_DN")) / 100.0
            return max(self.param("LAND_SPEED"), 30.0) / 100.0
        if alt > self.param("MPC_LAND_ALT1"):
            return self.param("MPC_Z_VEL_MAX_DN")
        return max(self.param("MPC_LAND_SPEED"), 0.1)

    # -- modes -------------------------------------------------------------------------------

    def set_mode(self, name: str, *, reason: str = "") -> None:
        """Switch mode unconditionally (the checks live in :meth:`try_mode`)."""
        new = self.p.mode(name)
        old = self.mode
        self.mode = new
        self.mode_entered_s = self.now
        self.mode_changes.append((self.now, name))
        self._enter(new, old)
        for cb in self.on_mode_change:
            cb(self)
        if reason:
            self.text(mav.MAV_SEVERITY_WARNING if self.is_ardupilot else mav.MAV_SEVERITY_INFO,
                      reason)

    def try_mode(self, custom_mode: int) -> int:
        """MAV_RESULT of a mode-change request; on success the mode has changed."""
        spec = self.p.mode_by_number(custom_mode)
        if spec is None:
            return UNSUPPORTED if not self.is_ardupilot else FAILED
        refuse = self.p.refuse_result
        if spec.needs_rc:
            self.text(mav.MAV_SEVERITY_CRITICAL, f"Switching to {spec.name} is currently not "
                      "available: no RC")
            return refuse
        if spec.needs_position and not self.has_position:
            self.text(mav.MAV_SEVERITY_CRITICAL, "Mode change failed: requires position"
                      if self.is_ardupilot else "No valid global position estimate")
            return refuse
        if spec.behaviour is Behaviour.GUIDED and not self.is_ardupilot \
                and not self.offboard_streaming():
            self.text(mav.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not "
                      "available: no offboard signal")
            return refuse
        if spec.behaviour is Behaviour.MISSION and self.is_ardupilot and self.armed \
                and self.landed and not self._mission_starts_with_takeoff():
            self.text(mav.MAV_SEVERITY_CRITICAL, "Auto: Missing Takeoff Cmd")
            return refuse
        if spec is not self.mode:
            self.set_mode(spec.name)
        return ACCEPTED

    def _enter(self, new: ModeSpec, old: ModeSpec) -> None:
        b = new.behaviour
        pos = self.est_pos
        if b in (Behaviour.HOLD, Behaviour.MANUAL, Behaviour.BRAKE):
            self.goal = Goal(pos=self._stop_point(), yaw_rad=self.yaw)
        elif b is Behaviour.GUIDED:
            self.goal = Goal(pos=self._stop_point(), yaw_rad=self.yaw)
            self.guided_velocity_active = False
        elif b is Behaviour.LAND:
            self.land_xy = pos[:2].copy()
        elif b is Behaviour.RTL:
            self._start_rtl()
        elif b is Behaviour.MISSION:
            self._start_mission()
        elif b is Behaviour.TAKEOFF:
            if self.takeoff_alt_m is None:
                self.takeoff_alt_m = self.param("MIS_TAKEOFF_ALT")
            self.goal = Goal(pos=np.array([pos[0], pos[1], self.home_ned[2] - self.takeoff_alt_m]),
                             yaw_rad=self.yaw, speed_up_m_s=self._takeoff_speed())
        if b is not Behaviour.TAKEOFF and not (b is Behaviour.GUIDED and self.is_ardupilot):
            self.takeoff_alt_m = None  # a takeoff in progress ends with the mode
        if old.behaviour is Behaviour.MISSION and b is not Behaviour.MISSION \
                and self.mission_state != mav.MISSION_STATE_COMPLETE:
            self.mission_state = (mav.MISSION_STATE_PAUSED if self.mission_store.items() else
                                  mav.MISSION_STATE_NO_MISSION)

    def _stop_point(self) -> FloatArray:
        """Where the vehicle can stop from its current velocity (ArduPilot's stopping point)."""
        pos = self.est_pos.copy()
        if self.landed:
            return pos
        v = self.vel
        lim = self.body.limits
        a = float(lim.accel_xy_m_s2[self.i])
        sp = float(np.hypot(v[0], v[1]))
        if sp > 0.1:
            pos[:2] += v[:2] / sp * (sp * sp / (2.0 * a))
        az = float(lim.accel_z_m_s2[self.i])
        pos[2] += float(v[2]) * abs(float(v[2])) / (2.0 * az)
        return pos

    # -- arming ------------------------------------------------------------------------------

    def arm(self, force: bool = False) -> int:
        refuse = self.p.refuse_result
        if self.armed:
            return ACCEPTED  # both autopilots acknowledge arming an armed vehicle
        if not force:
            if not self.on_ground:
                # disarmed in the air (forced disarm, free fall): neither autopilot re-arms
                self.text(mav.MAV_SEVERITY_CRITICAL, "Arm: vehicle in air" if self.is_ardupilot
                          else "Arming denied: vehicle in air")
                return refuse
            if self.mode.needs_position and not self.has_position:
                self.text(mav.MAV_SEVERITY_CRITICAL, "PreArm: Need 3D Fix" if self.is_ardupilot
                          else "Arming denied: no valid global position")
                return refuse
            if self.body.battery_remaining() < 0.1:
                self.text(mav.MAV_SEVERITY_CRITICAL, "PreArm: Battery below minimum"
                          if self.is_ardupilot else "Arming denied: low battery")
                return refuse
            if self.mode.behaviour is Behaviour.LAND or self.mode.behaviour is Behaviour.RTL:
                self.text(mav.MAV_SEVERITY_CRITICAL, f"Arm: Mode not armable ({self.mode.name})"
                          if self.is_ardupilot else "Arming denied: not in an armable mode")
                return refuse
            if self.mode.behaviour is Behaviour.MISSION and self.is_ardupilot \
                    and not self._mission_starts_with_takeoff():
                self.text(mav.MAV_SEVERITY_CRITICAL, "Arm: Auto mode requires mission with "
                          "takeoff")
                return refuse
        self.armed = True
        self.armed_since_s = self.now
        self.flight_started_s = None
        self.text(mav.MAV_SEVERITY_INFO, "Arming motors" if self.is_ardupilot else "Armed by "
                  "external command")
        if self.mode.behaviour is Behaviour.MISSION:
            self._start_mission()
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "") -> int:
        if not self.armed:
            return ACCEPTED
        if not force and not self.landed:
            self.text(mav.MAV_SEVERITY_CRITICAL, "Disarm: not landed" if self.is_ardupilot
                      else "Disarming denied: not landed")
            return self.p.refuse_result
        self.armed = False
        self.armed_since_s = None
        self.takeoff_alt_m = None
        self.text(mav.MAV_SEVERITY_INFO, reason or ("Disarming motors" if self.is_ardupilot
                                                    else "Disarmed by external command"))
        return ACCEPTED

    # -- takeoff / land / rtl ----------------------------------------------------------------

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

    # -- missions ----------------------------------------------------------------------------

    def _mission_items(self) -> tuple[MissionItem, ...]:
        return self.mission_store.items()

    def _first_seq(self) -> int:
        return 1 if self.p.mission_home_item else 0

    def _mission_starts_with_takeoff(self) -> bool:
        items = self._mission_items()
        first = self._first_seq()
        nav = [it for it in items[first:] if it.command < mav.MAV_CMD_NAV_LAST]
        return bool(nav) and nav[0].command == mav.MAV_CMD_NAV_TAKEOFF

    def _start_mission(self) -> None:
        items = self._mission_items()
        first = self._first_seq()
        self.mission_finished = False
        self.mission_paused = False
        self.mission_item_started_s = None
        self.mission_hold_until_s = None
        self.goal = Goal(pos=self._stop_point(), yaw_rad=self.yaw)
        if len(items) <= first:
            self.mission_state = mav.MISSION_STATE_NO_MISSION
            self.mission_finished = True
            return
        seq = self.mission_store.current_seq()
        if seq < first or seq >= len(items):
            seq = first
        self.mission_seq = seq
        self.mission_state = mav.MISSION_STATE_ACTIVE
        self.mission_store.set_current(seq, self.mission_state)
        self.mission_sub = ""

    def mission_replaced(self) -> None:
        """A new mission was uploaded: AUTO restarts it from the first item."""
        self.mission_speed_m_s = None
        self.mission_state = mav.MISSION_STATE_NOT_STARTED
        if self.mode.behaviour is Behaviour.MISSION:
            self._start_mission()

    def mission_current_changed(self, seq: int) -> None:
        """MISSION_SET_CURRENT from a ground station."""
        self.mission_seq = seq
        self.mission_sub = ""
        self.mission_item_started_s = None
        self.mission_hold_until_s = None
        if self.mode.behaviour is Behaviour.MISSION:
            self.mission_finished = False
            self.mission_state = mav.MISSION_STATE_ACTIVE

    def _item_pos(self, it: MissionItem, default_alt_rel: float | None = None) -> FloatArray:
        """A mission item's position in the NED estimate frame (0/0 lat/lon: here)."""
        pos = self.est_pos
        frame = it.frame
        if frame in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_ENU):
            n, e, z = it.x / 1e4, it.y / 1e4, float(it.z)
            return (np.array([n, e, z]) if frame == mav.MAV_FRAME_LOCAL_NED
                    else np.array([e, n, -z]))
        if it.x == 0 and it.y == 0:
            n, e = float(pos[0]), float(pos[1])
        else:
            ned = self.geo.to_ned(it.x / 1e7, it.y / 1e7, self.geo.alt0_m)[0]
            n, e = float(ned[0]), float(ned[1])
        z = float(it.z)
        if frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
            down = self.geo.alt0_m - z
        else:  # relative (and terrain, flat world)
            alt = z if (z != 0.0 or default_alt_rel is None) else default_alt_rel
            down = self.home_ned[2] - alt
        return np.array([n, e, down])

    def _mission_update(self) -> None:
        items = self._mission_items()
        if self.mission_finished or not self.armed:
            return
        if self.mission_paused:
            return
        guard = 0
        while guard < 16:  # DO_ items run instantly; at most a few per update
            guard += 1
            if self.mission_seq >= len(items):
                self._mission_end()
                return
            it = items[self.mission_seq]
            if not self._run_item(it):
                return
            # ArduCopter reports navigation items only; PX4's navigator reports every item
            reportable = it.command < mav.MAV_CMD_NAV_LAST or not self.is_ardupilot
            if reportable and self.mission_reached_seq != self.mission_seq:
                self.mission_store.item_reached(self.mission_seq)
            self.events.append((self.now, f"mission item {self.mission_seq} done"))
            self.mission_seq += 1
            self.mission_sub = ""
            self.mission_item_started_s = None
            self.mission_hold_until_s = None
            if self.mission_seq < len(items):
                self.mission_store.set_current(self.mission_seq, self.mission_state)
            elif not self.armed:
                self._mission_end()  # landed by the last item
                return
            if not self.armed or self.mode.behaviour is not Behaviour.MISSION:
                return

    def _mission_end(self) -> None:
        self.mission_finished = True
        self.mission_state = mav.MISSION_STATE_COMPLETE
        self.text(mav.MAV_SEVERITY_INFO, "Mission complete" if self.is_ardupilot
                  else "Mission finished, loitering")
        if self.is_ardupilot:
            self.goal = Goal(pos=self._stop_point(), yaw_rad=self.yaw)  # AUTO, holding
        elif not self.landed:
            self.set_mode(self.p.hold_mode)
        self.mission_store.set_current(max(len(self._mission_items()) - 1, 0),
                                    self.mission_state)

    def _run_item(self, it: MissionItem) -> bool:
        """Fly one mission item; True when it is complete."""
        now = self.now
        cmd = it.command
        if self.mission_item_started_s is None:
            self.mission_item_started_s = now
            self.mission_sub = ""
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            target = self._item_pos(it)
            alt = self.home_ned[2] - target[2]
            if self.mission_sub == "":
                self.mission_sub = "takeoff"
                pos = self.est_pos
                if self.alt_rel_m >= alt - 0.3:
                    return True
                self.goal = Goal(pos=np.array([pos[0], pos[1], target[2]]), yaw_rad=self.yaw,
                                 speed_up_m_s=self._takeoff_speed())
                if self.landed:
                    self.landed_state = LANDED_TAKEOFF
                    self.flight_started_s = now
            return self.alt_rel_m >= alt - self._alt_radius()
        if cmd in (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_TIME,
                   mav.MAV_CMD_NAV_LOITER_UNLIM, mav.MAV_CMD_NAV_SPLINE_WAYPOINT):
            if self.landed:
                # PX4 takes off to MIS_TAKEOFF_ALT before the first waypoint; ArduCopter does not
                if self.is_ardupilot:
                    return False
                target = self.est_pos.copy()
                target[2] = self.home_ned[2] - self.param("MIS_TAKEOFF_ALT")
                self.goal = Goal(pos=target, yaw_rad=self.yaw)
                self.landed_state = LANDED_TAKEOFF
                self.flight_started_s = now
                return False
            target = self._item_pos(it, default_alt_rel=self.alt_rel_m)
            if self.mission_sub == "":
                self.mission_sub = "wp"
                yaw = (math.radians(it.param4) if cmd == mav.MAV_CMD_NAV_WAYPOINT
                       and math.isfinite(it.param4) and it.param4 != 0 and not self.is_ardupilot
                       else None)
                # ArduCopter WP_YAW_BEHAVIOR 0: never turn towards the next waypoint
                face = yaw is None and not (self.is_ardupilot
                                            and self.param("WP_YAW_BEHAVIOR") == 0)
                self.goal = Goal(pos=target, yaw_rad=yaw if yaw is not None else self.yaw,
                                 face_travel=face,
                                 speed_xy_m_s=self.cruise_speed_m_s())
            if self.mission_hold_until_s is None:
                err = target - self.est_pos
                reached = (float(np.linalg.norm(err)) <= self.acceptance_radius_m(it)
                           if self.is_ardupilot else
                           float(np.hypot(err[0], err[1])) <= self.acceptance_radius_m(it)
                           and abs(float(err[2])) <= self._alt_radius())
                if not reached:
                    return False
                if cmd == mav.MAV_CMD_NAV_LOITER_UNLIM:
                    self.mission_hold_until_s = math.inf
                else:
                    self.mission_hold_until_s = now + max(float(it.param1), 0.0)
                if self.mission_hold_until_s > now:
                    # arrival is reported before the hold time, as both autopilots do
                    self.mission_store.item_reached(self.mission_seq)
                    self.mission_reached_seq = self.mission_seq
                    self.goal = Goal(pos=target, yaw_rad=self.yaw)
            return now >= self.mission_hold_until_s
        if cmd == mav.MAV_CMD_NAV_LAND:
            if self.mission_sub == "":
                self.mission_sub = "land"
                target = self._item_pos(it)
                self.land_xy = target[:2].copy()
            if self._land_update():
                self._auto_disarm_after_landing()
                return True
            return False
        if cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if self.mission_sub == "":
                self.mission_sub = "rtl"
                self._start_rtl()
            if self._rtl_update():
                self._auto_disarm_after_landing()
                return True
            return False
        if cmd == mav.MAV_CMD_DO_CHANGE_SPEED:
            self._change_speed(float(it.param2))
            return True
        if cmd == mav.MAV_CMD_CONDITION_YAW:
            self.goal.yaw_rad = math.radians(float(it.param1))
            self.goal.face_travel = False
            return True
        if cmd == mav.MAV_CMD_DO_SET_HOME:
            self.set_home(it.param1, it.x / 1e7, it.y / 1e7, float(it.z))
            return True
        # other DO_/CONDITION_ commands: skipped (they have no effect on this vehicle)
        return True

    def _takeoff_speed(self) -> float:
        if self.is_ardupilot:
            return self.param("WPNAV_SPEED_UP") / 100.0
        return self.param("MPC_TKO_SPEED")

    def _alt_radius(self) -> float:
        return 0.5 if self.is_ardupilot else max(self.param("NAV_MC_ALT_RAD"), 0.1)

    def _change_speed(self, speed_m_s: float) -> None:
        if math.isfinite(speed_m_s) and speed_m_s > 0:
            self.mission_speed_m_s = speed_m_s
            if self.goal.speed_xy_m_s is not None:
                self.goal.speed_xy_m_s = speed_m_s

    def set_home(self, use_current: float, lat: float, lon: float, alt: float) -> int:
        """MAV_CMD_DO_SET_HOME: here (param1 = 1) or at lat/lon/alt (AMSL)."""
        if use_current >= 0.5:
            self.home_ned = self.est_pos.copy()
        elif all(math.isfinite(x) for x in (lat, lon, alt)) and abs(lat) <= 90 \
                and abs(lon) <= 180:
            home = self.geo.to_ned(lat, lon, alt)[0]
            if not np.isfinite(home).all() or float(np.hypot(*(home[:2] - self.est_pos[:2]))) \
                    > 50_000.0:
                return mav.MAV_RESULT_DENIED
            self.home_ned = home
        else:
            return mav.MAV_RESULT_DENIED
        self.home_set = True
        self.services.report.home_changed()
        return ACCEPTED

    def _auto_disarm_after_landing(self) -> None:
        if self.is_ardupilot:
            self.disarm(force=True, reason="Disarming motors (landed)")

    # -- guided / offboard setpoints ---------------------------------------------------------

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
        loss = self.param("COM_OF_LOSS_T") if not self.is_ardupilot else 1.0
        if now - t[-1] > min(loss, 0.5):
            return False
        return len(t) < 2 or (t[-1] - t[0]) / (len(t) - 1) < 0.5

    def setpoint_local(self, msg: Message) -> None:
        frame = msg.coordinate_frame
        if frame not in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_OFFSET_NED,
                         mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED):
            return
        self._setpoint(msg.type_mask, np.array([msg.x, msg.y, msg.z]),
                       np.array([msg.vx, msg.vy, msg.vz]), msg.yaw, msg.yaw_rate, frame)

    def setpoint_global(self, msg: Message) -> None:
        frame = msg.coordinate_frame
        if frame not in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT,
                         mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                         mav.MAV_FRAME_GLOBAL_TERRAIN_ALT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
            return
        pos = np.zeros(3)
        if not msg.type_mask & (TM_X | TM_Y | TM_Z):
            if frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
                alt_amsl = float(msg.alt)
            else:
                alt_amsl = self.geo.alt0_m - float(self.home_ned[2]) + float(msg.alt)
            pos = self.geo.to_ned(msg.lat_int / 1e7, msg.lon_int / 1e7, alt_amsl)[0]
        self._setpoint(msg.type_mask, pos, np.array([msg.vx, msg.vy, msg.vz]), msg.yaw,
                       msg.yaw_rate, mav.MAV_FRAME_LOCAL_NED)

    def _setpoint(self, mask: int, pos: FloatArray, vel: FloatArray, yaw: float,
                  yaw_rate: float, frame: int) -> None:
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
        if self.landed and self.armed and self.is_ardupilot:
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
            face = self.is_ardupilot and any(use_pos)
        self.goal = Goal(pos=target, pos_mask=(bool(use_pos[0]), bool(use_pos[1]),
                                               bool(use_pos[2])),
                         vel=v, yaw_rad=yaw_t, yaw_rate_rad_s=rate_t, face_travel=face)
        self.guided_velocity_active = not all(use_pos) and any(vel_axes)
        if self.guided_velocity_active:
            self.last_velocity_setpoint_s = now
        if self.landed and (v[2] < -0.1 or (use_pos[2] and p[2] < cur[2] - 0.3)):
            self.landed_state = LANDED_TAKEOFF  # PX4 offboard can take off
            self.flight_started_s = now

    def reposition(self, lat: float, lon: float, alt_amsl: float, speed: float,
                   yaw_deg: float) -> int:
        """MAV_CMD_DO_REPOSITION (PX4: go there in AUTO.LOITER; ArduCopter: GUIDED target)."""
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
        if self.is_ardupilot:
            if self.mode.behaviour is not Behaviour.GUIDED:
                result = self.try_mode(self.p.mode("GUIDED").custom_mode)
                if result != ACCEPTED:
                    return result
        elif self.mode.name != self.p.hold_mode:
            self.set_mode(self.p.hold_mode)
        self.goal = Goal(pos=np.array([n, e, down]), face_travel=not math.isfinite(yaw_deg),
                         yaw_rad=math.radians(yaw_deg) if math.isfinite(yaw_deg) else None,
                         speed_xy_m_s=speed if math.isfinite(speed) and speed > 0 else None)
        self.guided_velocity_active = False
        return ACCEPTED

    # -- the periodic update -----------------------------------------------------------------

    def update(self) -> None:
        """Run the mode logic once (controller rate) and write the targets row."""
        now = self.now
        b = self.mode.behaviour
        ground = self.on_ground
        # landed-state bookkeeping from the ground contact
        if ground and self.armed and self.landed_state in (LANDED_IN_AIR, LANDED_LANDING):
            if self.touchdown_since_s is None:
                self.touchdown_since_s = now
            if now - self.touchdown_since_s >= 0.5:
                self.landed_state = LANDED_ON_GROUND
                self.touchdown_since_s = None
                self.text(mav.MAV_SEVERITY_INFO, "Landing detected" if not self.is_ardupilot
                          else "Land complete")
                self.armed_since_s = now
        else:
            self.touchdown_since_s = None
        if not ground and self.landed_state == LANDED_TAKEOFF and self.alt_rel_m > 0.5:
            self.landed_state = LANDED_IN_AIR
        if not self.armed and not ground:
            self.landed_state = LANDED_IN_AIR
        elif not self.armed and ground:
            self.landed_state = LANDED_ON_GROUND

        if self.armed:
            if b is Behaviour.GUIDED:
                self._guided_update()
            elif b is Behaviour.MISSION:
                self._mission_update()
            elif b is Behaviour.RTL:
                if self._rtl_update() and self.landed:
                    self._disarm_landed()
            elif b is Behaviour.LAND and self._land_update():
                self._disarm_landed()
            elif b is Behaviour.TAKEOFF:
                self._takeoff_mode_update()
            elif b is Behaviour.BRAKE and self.goal.pos is None:
                self.goal.pos = self.est_pos.copy()
            self._auto_disarm_check()
        self._write_targets()

    def _disarm_landed(self) -> None:
        if self.is_ardupilot:
            self.disarm(force=True, reason="Disarming motors (landed)")

    def _auto_disarm_check(self) -> None:
        """ArduCopter DISARM_DELAY / PX4 COM_DISARM_PRFLT (never took off) and
        COM_DISARM_LAND (after landing)."""
        if not self.armed or not self.landed or self.armed_since_s is None:
            return
        if self.landed_state != LANDED_ON_GROUND:
            return
        idle = self.now - self.armed_since_s
        if self.is_ardupilot:
            delay = self.param("DISARM_DELAY")
        else:
            delay = (self.param("COM_DISARM_LAND") if self.flight_started_s is not None
                     else self.param("COM_DISARM_PRFLT"))
        if delay > 0 and idle >= delay:
            px4_text = ("Disarmed by landing" if self.flight_started_s is not None
                        else "Disarmed by auto preflight disarming")
            self.disarm(force=True, reason="Disarming: auto disarm" if self.is_ardupilot
                        else px4_text)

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

    def _guided_update(self) -> None:
        now = self.now
        if self.is_ardupilot:
            if self.landed_state == LANDED_TAKEOFF and self.takeoff_alt_m is not None \
                    and self.alt_rel_m >= self.takeoff_alt_m - 0.1:
                self.takeoff_alt_m = None
                self.landed_state = LANDED_IN_AIR
            if self.guided_velocity_active and self.last_velocity_setpoint_s is not None and \
                    now - self.last_velocity_setpoint_s > self.param("GUID_TIMEOUT"):
                # ArduCopter: velocity commands expire; the vehicle stops and holds
                self.guided_velocity_active = False
                self.goal = Goal(pos=self._stop_point(), yaw_rad=self.yaw)
            return
        # PX4 offboard loss
        last = self.setpoint_times[-1] if self.setpoint_times else -math.inf
        if now - last > self.param("COM_OF_LOSS_T"):
            assert self.p.offboard_fallback_mode is not None
            self.set_mode(self.p.offboard_fallback_mode,
                          reason="Failsafe activated: offboard signal lost, Hold")

    def _write_targets(self) -> None:
        lim = self.body.limits
        t = self.body.targets
        i = self.i
        t.motors_on[i] = self.armed
        g = self.goal
        est = self.est_pos
        if not self.armed or (self.landed and self.landed_state == LANDED_ON_GROUND):
            t.pos_mask[i] = False
            t.vel_ned_m_s[i] = 0.0
            if self.armed:
                t.vel_ned_m_s[i, 2] = 0.3  # idle thrust keeps it pressed to the ground
            t.yaw_rate_mode[i] = False
            t.yaw_rad[i] = self.yaw
            return
        if g.pos is not None:
            t.pos_ned_m[i] = g.pos
            t.pos_mask[i] = g.pos_mask
        else:
            t.pos_mask[i] = False
        t.vel_ned_m_s[i] = 0.0 if g.vel is None else g.vel
        t.speed_xy_m_s[i] = g.speed_xy_m_s if g.speed_xy_m_s else lim.speed_xy_m_s[i]
        t.speed_up_m_s[i] = g.speed_up_m_s if g.speed_up_m_s else lim.speed_up_m_s[i]
        t.speed_dn_m_s[i] = lim.speed_dn_m_s[i]
        if g.vel is not None and not g.pos_mask[2] and g.vel[2] > 0:
            t.speed_dn_m_s[i] = max(float(g.vel[2]), float(lim.speed_dn_m_s[i]))
        if g.yaw_rate_rad_s is not None:
            t.yaw_rate_mode[i] = True
            t.yaw_rate_rad_s[i] = g.yaw_rate_rad_s
        else:
            t.yaw_rate_mode[i] = False
            yaw = g.yaw_rad if g.yaw_rad is not None else self.yaw
            if g.face_travel and g.pos is not None:
                d = g.pos[:2] - est[:2]
                if float(np.hypot(d[0], d[1])) > 2.0:
                    yaw = math.atan2(d[1], d[0])
                    g.yaw_rad = yaw
            t.yaw_rad[i] = yaw
