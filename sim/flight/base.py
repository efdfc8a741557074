"""The state of one simulated vehicle's flight controller and what every concern reads from it.

:class:`VehicleBase` holds the controller's state (mode, arming, landed state, the current
:class:`Goal`, mission progress, guided/offboard bookkeeping) and the convenience views every
part of the controller uses (time, the position estimate, parameters, STATUSTEXT). The parts
are mixins in this package, one per concern, each a subclass of :class:`VehicleBase`:
:mod:`~sim.flight.modes` (modes, arming, auto-disarm), :mod:`~sim.flight.manoeuvres` (takeoff,
land, RTL), :mod:`~sim.flight.mission` (AUTO mission execution), :mod:`~sim.flight.guided`
(external setpoints, GUIDED/OFFBOARD, reposition) and :mod:`~sim.flight.actuation` (physics
glue: limits and targets). :class:`sim.vehicle.Vehicle` combines them. The methods one concern
calls in another are declared here (they raise ``NotImplementedError`` until a mixin provides
them), so that each part type-checks alone and no part imports another.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MissionItem
from sim.personality import ModeSpec, Personality
from sim.services import VehicleServices

FloatArray = npt.NDArray[np.float64]
Message = Any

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


class VehicleBase:
    """State and shared views of one vehicle's controller (see the module docstring)."""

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

    def _takeoff_speed(self) -> float:
        if self.is_ardupilot:
            return self.param("WPNAV_SPEED_UP") / 100.0
        return self.param("MPC_TKO_SPEED")

    def _alt_radius(self) -> float:
        return 0.5 if self.is_ardupilot else max(self.param("NAV_MC_ALT_RAD"), 0.1)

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

    # -- provided by the concern mixins -----------------------------------------------------

    def set_mode(self, name: str, *, reason: str = "") -> None:
        raise NotImplementedError  # modes

    def try_mode(self, custom_mode: int) -> int:
        raise NotImplementedError  # modes

    def disarm(self, force: bool = False, reason: str = "") -> int:
        raise NotImplementedError  # modes

    def _start_rtl(self) -> None:
        raise NotImplementedError  # manoeuvres

    def _rtl_update(self) -> bool:
        raise NotImplementedError  # manoeuvres

    def _land_update(self) -> bool:
        raise NotImplementedError  # manoeuvres

    def _start_mission(self) -> None:
        raise NotImplementedError  # mission

    def _mission_starts_with_takeoff(self) -> bool:
        raise NotImplementedError  # mission

    def offboard_streaming(self) -> bool:
        raise NotImplementedError  # guided

    def set_home(self, use_current: float, lat: float, lon: float, alt: float) -> int:
        raise NotImplementedError  # mission

    def _auto_disarm_after_landing(self) -> None:
        raise NotImplementedError  # modes
