"""The state of one simulated vehicle's flight controller and what every concern reads from it.

:class:`VehicleBase` holds the controller's state (mode, arming, landed state, the current
:class:`Goal`, mission progress, guided/offboard bookkeeping) and the convenience views every
part of the controller uses (time, the position estimate, parameters, STATUSTEXT). The parts
are mixins in this package, one per concern, each a subclass of :class:`VehicleBase`:
:mod:`~sim.flight.modes` (modes, arming, auto-disarm), :mod:`~sim.flight.manoeuvres` (takeoff,
land, RTL), :mod:`~sim.flight.mission` (AUTO mission execution), :mod:`~sim.flight.guided`
(external setpoints, GUIDED/OFFBOARD, reposition), :mod:`~sim.flight.follow` (the follow
modes) and :mod:`~sim.flight.actuation` (physics glue: limits and targets).
:class:`sim.vehicle.Vehicle` combines them. The methods one concern calls in another are
declared here (they raise ``NotImplementedError`` until a mixin provides them), so that each
part type-checks alone and no part imports another.

Where ArduCopter and PX4 differ, the parts ask :attr:`VehicleBase.rules`, an
:class:`AutopilotRules` strategy chosen once per vehicle (:mod:`sim.flight.rules` has the two);
the interface lives here so that the strategies can take the vehicle as an argument without an
import cycle. The vehicle sees the simulation around it only through
:class:`sim.services.VehicleServices`.

Layers (each imports only those below it): ``sim.vehicle`` -> the mixins and ``rules`` ->
``base`` -> ``sim.services``, ``sim.personality``.
"""

from __future__ import annotations

import abc
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MissionItem
from mavswarm.mavlink.targeting import Message
from sim.flight.manual import PilotCommand
from sim.flight.rc import RcInput, Sticks
from sim.personality import ModeSpec, Personality
from sim.services import VehicleServices

FloatArray = npt.NDArray[np.float64]

TM_X, TM_Y, TM_Z = 1, 2, 4
TM_VX, TM_VY, TM_VZ = 8, 16, 32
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


@dataclass(frozen=True)
class TargetFix:
    """The newest position of a followed target (FOLLOW_TARGET or a GLOBAL_POSITION_INT), in
    the vehicle's estimate frame (NED metres from the swarm's origin), as :mod:`sim.flight.follow`
    keeps it."""

    t_s: float  # when it was heard (simulated time)
    pos_ned_m: FloatArray  # (3,)
    vel_ned_m_s: FloatArray  # (3,) zero when the sender gave none
    heading_rad: float | None  # None: unknown
    system_id: int  # who sent it


@dataclass(frozen=True)
class Texts:
    """The STATUSTEXTs in which the autopilots word the same event differently."""

    reason_severity: int  # of the text that comes with a mode change the vehicle made itself
    mode_needs_position: str
    arm_in_air: str
    arm_no_fix: str
    arm_low_battery: str
    arm_mode: str  # "{mode}": the mode's name
    armed: str
    disarm_in_air: str
    disarmed: str
    landed: str
    mission_complete: str
    param_denied: str | None  # "{name}"; None: a refused PARAM_SET says nothing


class AutopilotRules(abc.ABC):
    """Where ArduCopter and PX4 differ, as one strategy object per autopilot
    (:mod:`sim.flight.rules`); the controller and the node ask it instead of branching on the
    autopilot. Flags and numbers are class attributes; decisions that read the vehicle are
    methods taking it."""

    text: Texts
    unknown_mode_result: int  # MAV_RESULT for a custom mode the autopilot does not have
    guided_takeoff: bool  # takes off in GUIDED (a takeoff in progress survives entering it)
    disarm_at_touchdown: bool  # disarms when LAND / RTL / a NAV_LAND item touches down
    guided_needs_takeoff: bool  # setpoints do not move a landed vehicle (takeoff first)
    position_setpoint_faces_target: bool  # a position setpoint without yaw turns towards it
    takeoff_alt_is_amsl: bool  # NAV_TAKEOFF param7 is AMSL (else relative to home)
    loiter_unlim_holds: bool  # MAV_CMD_NAV_LOITER_UNLIM as a command switches to hold
    mission_start_empty_result: int  # MAV_CMD_MISSION_START without a mission
    param_encoding: Literal["cast", "bytewise"]  # the ParamServer's encoding
    ignores_nonfinite_param_set: bool  # PARAM_SET with NaN/inf: no answer at all
    serves_data_streams: bool  # REQUEST_DATA_STREAM (ArduPilot's stream groups)
    heartbeat_interval_fixed: bool  # SET_MESSAGE_INTERVAL(HEARTBEAT) answers FAILED
    unknown_message_result: int  # SET_MESSAGE_INTERVAL / REQUEST_MESSAGE of an id it lacks
    mission_timeout_s: float  # the vehicle side of the mission protocol: whole transfer
    mission_item_timeout_s: float  # ... re-request interval
    mission_retries: int
    injects_failures: bool  # MAV_CMD_INJECT_FAILURE (PX4, behind SYS_FAILURE_EN)
    forwards_camera_commands: bool  # camera commands to the autopilot go to its camera
    gps_loss_stops_global_position: bool  # no GLOBAL_POSITION_INT without a GPS (PX4)
    crash_text: str  # the text of the disarm after a crash
    attitude_thrust_is_climb_rate: bool  # SET_ATTITUDE_TARGET thrust: climb rate (else accel.)
    follows_global_position: bool  # a lead's GLOBAL_POSITION_INT feeds follow (AP_Follow)
    follow_target_reads_caps: bool  # FOLLOW_TARGET: position with est_capabilities bit 0 only,
    # velocity with bit 1 only (else both are read whatever the bits)

    @abc.abstractmethod
    def follow_accepts(self, v: VehicleBase, system_id: int | None) -> bool:
        """Whether a target position from ``system_id`` is taken (FOLL_ENABLE, FOLL_SYSID);
        None: whether any could be."""

    @abc.abstractmethod
    def follow_goal(self, v: VehicleBase, fix: TargetFix | None) -> Goal:
        """The follow mode's manoeuvre towards the (extrapolated) target ``fix``, or without
        one (None: lost or never heard)."""

    @abc.abstractmethod
    def position_loss(self, v: VehicleBase) -> None:
        """The failsafe of an armed, airborne vehicle that has lost its position estimate in a
        mode that needs one (ArduCopter's EKF failsafe, PX4's position-loss failsafe)."""

    @abc.abstractmethod
    def battery_failsafe(self, v: VehicleBase, volts: float, remaining: float) -> None:
        """The low-battery check of an armed vehicle, run at the controller rate."""

    @abc.abstractmethod
    def limits(self, v: VehicleBase) -> tuple[float, float, float, float, float, float]:
        """Physics limits from the parameters: horizontal speed, climb, descent (m/s),
        horizontal and vertical acceleration (m/s/s), yaw rate (rad/s)."""

    @abc.abstractmethod
    def cruise_speed(self, v: VehicleBase) -> float:
        """Mission speed (m/s) before any DO_CHANGE_SPEED."""

    @abc.abstractmethod
    def reposition_speed(self, v: VehicleBase, requested_m_s: float) -> float:
        """Horizontal speed (m/s) of a MAV_CMD_DO_REPOSITION whose param1 is
        ``requested_m_s`` (NaN or -1: none given)."""

    @abc.abstractmethod
    def acceptance_radius(self, v: VehicleBase, item: MissionItem | None = None) -> float:
        """Horizontal waypoint acceptance radius (m)."""

    @abc.abstractmethod
    def land_speed(self, v: VehicleBase) -> float:
        """Descent rate (m/s) at the vehicle's altitude while landing."""

    @abc.abstractmethod
    def takeoff_speed(self, v: VehicleBase) -> float:
        """Climb rate (m/s) of a takeoff."""

    @abc.abstractmethod
    def alt_radius(self, v: VehicleBase) -> float:
        """Vertical acceptance (m) of a takeoff or waypoint altitude."""

    @abc.abstractmethod
    def offboard_loss_s(self, v: VehicleBase) -> float:
        """How old the newest setpoint may be for the stream to count as alive (s)."""

    @abc.abstractmethod
    def mode_refusal(self, v: VehicleBase, spec: ModeSpec) -> str | None:
        """Why a switch to ``spec`` is refused beyond the common checks (RC, position)."""

    @abc.abstractmethod
    def arm_refusal(self, v: VehicleBase) -> str | None:
        """Why arming is refused beyond the common pre-arm checks."""

    @abc.abstractmethod
    def auto_disarm(self, v: VehicleBase) -> tuple[float, str]:
        """Idle time on the ground before auto-disarm (s; <= 0: never), and its text."""

    @abc.abstractmethod
    def takeoff(self, v: VehicleBase, alt_rel_m: float) -> int:
        """MAV_CMD_NAV_TAKEOFF to ``alt_rel_m`` above home (NaN: the default); MAV_RESULT."""

    @abc.abstractmethod
    def rtl_alt(self, v: VehicleBase) -> float:
        """Altitude above home RTL climbs to before returning."""

    @abc.abstractmethod
    def rtl_speed(self, v: VehicleBase) -> float:
        """Return speed (m/s; 0: the cruise speed)."""

    @abc.abstractmethod
    def rtl_loiter_alt(self, v: VehicleBase) -> float | None:
        """Altitude above home to descend to over home before landing (None: stay)."""

    @abc.abstractmethod
    def rtl_loiter_s(self, v: VehicleBase) -> float:
        """Time over home before the final descent (s)."""

    @abc.abstractmethod
    def rtl_final_alt(self, v: VehicleBase) -> float:
        """Altitude to stop at instead of landing (m; 0: land)."""

    @abc.abstractmethod
    def reports_item(self, item: MissionItem) -> bool:
        """Whether completing ``item`` sends MISSION_ITEM_REACHED."""

    @abc.abstractmethod
    def mission_takeoff_alt(self, v: VehicleBase) -> float | None:
        """Altitude a landed vehicle climbs to before a first waypoint (None: it waits)."""

    @abc.abstractmethod
    def waypoint_yaw(self, v: VehicleBase, item: MissionItem) -> float | None:
        """Heading a waypoint item asks for (rad; None: none)."""

    @abc.abstractmethod
    def waypoint_faces_travel(self, v: VehicleBase) -> bool:
        """Whether the vehicle turns towards the waypoint it flies to."""

    @abc.abstractmethod
    def waypoint_reached(self, v: VehicleBase, err: FloatArray, item: MissionItem) -> bool:
        """Whether the vehicle, ``err`` (NED m) short of ``item``, has arrived."""

    @abc.abstractmethod
    def mission_end(self, v: VehicleBase) -> None:
        """What the vehicle does after the last item (it has announced the end)."""

    @abc.abstractmethod
    def reposition_mode(self, v: VehicleBase) -> int:
        """Enter the mode DO_REPOSITION flies in; MAV_RESULT."""

    @abc.abstractmethod
    def guided_update(self, v: VehicleBase) -> None:
        """The periodic GUIDED / OFFBOARD checks (timeouts and failsafes)."""

    # manual control (RC): sim.flight.pilot has both autopilots' rules
    rc_channels_interval_s: float  # default RC_CHANNELS stream interval (0: on request)

    @abc.abstractmethod
    def pilot_input(self, v: VehicleBase, msg: Message) -> None:
        """MANUAL_CONTROL or RC_CHANNELS_OVERRIDE as this autopilot takes it."""

    @abc.abstractmethod
    def pilot_sticks(self, v: VehicleBase) -> Sticks | None:
        """The pilot's live sticks (None: no pilot input counts now)."""

    @abc.abstractmethod
    def pilot_command(self, v: VehicleBase, kind: str, sticks: Sticks) -> PilotCommand:
        """What the sticks ask for in a pilot mode of ``kind`` (:mod:`sim.flight.manual`)."""

    @abc.abstractmethod
    def rc_check(self, v: VehicleBase) -> None:
        """RC presence and the RC-loss failsafe, at the controller rate."""

    @abc.abstractmethod
    def rc_channels(self, v: VehicleBase) -> tuple[int, list[int], int] | None:
        """RC_CHANNELS content: (chancount, 18 PWM values, rssi); None: nothing to send."""


class VehicleBase:
    """State and shared views of one vehicle's controller (see the module docstring)."""

    def __init__(
        self,
        services: VehicleServices,
        system_id: int,
        personality: Personality,
        params: dict[str, float],
        home_ned: FloatArray,
        rules: AutopilotRules,
    ) -> None:
        self.services = services
        self.rules = rules  # the autopilot's strategy, chosen once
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
        # vehicle time from which the autopilot's EKF uses the GPS (sim.telemetry's EKF report)
        self.ekf_ready_s = 0.0
        self.home_ned = np.array(home_ned, dtype=float)  # where it stands at boot (truth)
        self.home_set = True
        self.goal = Goal()
        self.statustexts: deque[tuple[int, str]] = deque(maxlen=32)
        self.flight_started_s: float | None = None
        self.armed_since_s: float | None = None
        self.touchdown_since_s: float | None = None
        # guided / offboard
        self.setpoint_times: deque[float] = deque(maxlen=8)
        self.last_velocity_setpoint_s: float | None = None
        self.guided_velocity_active = False
        # SET_ATTITUDE_TARGET: (roll, pitch, yaw rad, thrust 0..1), when it arrived, and the
        # controller time of its last integration step
        self.attitude_sp: tuple[float, float, float, float] | None = None
        self.attitude_sp_s = 0.0
        self.attitude_step_s = 0.0
        self.takeoff_alt_m: float | None = None  # relative to home, while taking off
        # CIRCLE: centre (NED, estimate frame), radius (m), speed (m/s, > 0 clockwise)
        self.circle_centre: FloatArray | None = None
        self.circle_radius_m = 0.0
        self.circle_speed_m_s = 0.0
        # PX4 Orbit (sim.flight.manoeuvres): ORBIT_YAW_BEHAVIOUR, the heading when commanded,
        # and whether the vehicle is still approaching the circle
        self.orbit_yaw_behaviour = 0
        self.orbit_initial_yaw_rad = 0.0
        self.orbit_approach = False
        # follow (sim.flight.follow): the newest target position, the lead heard first
        # (FOLL_SYSID 0), the offset ArduCopter captures when none is set, PX4's follow angle
        self.follow_fix: TargetFix | None = None
        self.follow_sysid = 0
        self.follow_offset_ned_m: FloatArray | None = None
        self.follow_angle_rad: float | None = None
        self.follow_step_s = 0.0  # the controller time of the last follow step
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
        self.failed = False  # its controller raised: it no longer runs (Swarm.fault)
        # injected faults (sim.flight.faults): what is broken, and the controller's reaction
        self.gps_failed = False
        self.motors_failed: set[int] = set()  # motor numbers (1-based); 0: all motors
        self.battery_failed = False  # the battery reads empty
        self.sensors_failed = 0  # SYS_STATUS sensor bits reported unhealthy (mag, baro)
        self.crashed = False
        self.position_lost_since_s: float | None = None
        self.battery_low_since_s: float | None = None
        self.battery_failsafe_level = 0  # 0 none, 1 low (ArduCopter) / critical, 2 emergency
        self.fault_events: list[tuple[float, str, str]] = []  # (time, kind, value) for the log
        # manual control (RC): the pilot input received, and the pilot modes' hold points
        self.rc = RcInput()
        self.pilot_mode = ""  # the pilot mode the state below belongs to
        self.pilot_active = False
        self.pilot_step_s = 0.0
        self.pilot_hold_xy: FloatArray | None = None
        self.pilot_hold_z: float | None = None
        self.pilot_hold_yaw: float | None = None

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
        """For callers outside the controller (the controller asks :attr:`rules`)."""
        return self.p.name == "ardupilot"

    def param(self, name: str) -> float:
        return float(self.params[name])

    def text(self, severity: int, message: str) -> None:
        self.statustexts.append((severity, message[:50]))
        self.events.append((self.now, message))

    @property
    def has_position(self) -> bool:
        return self.gps_fix_type >= mav.GPS_FIX_TYPE_3D_FIX

    @property
    def thrust_lost(self) -> bool:
        """A quadcopter with a failed motor cannot stay up: no thrust at all (sim.flight.faults)."""
        return bool(self.motors_failed)

    def cruise_speed_m_s(self) -> float:
        """Mission speed: the last DO_CHANGE_SPEED, else the autopilot's cruise parameter."""
        if self.mission_speed_m_s is not None:
            return self.mission_speed_m_s
        return self.rules.cruise_speed(self)

    def stop_point(self) -> FloatArray:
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

    def _circle_enter(self) -> None:
        raise NotImplementedError  # manoeuvres

    def _circle_update(self) -> None:
        raise NotImplementedError  # manoeuvres

    def _orbit_enter(self) -> None:
        raise NotImplementedError  # manoeuvres

    def _follow_enter(self) -> None:
        raise NotImplementedError  # follow

    def start_mission(self) -> None:
        raise NotImplementedError  # mission

    def mission_starts_with_takeoff(self) -> bool:
        raise NotImplementedError  # mission

    def offboard_streaming(self) -> bool:
        raise NotImplementedError  # guided

    def set_home(self, use_current: float, lat: float, lon: float, alt: float) -> int:
        raise NotImplementedError  # mission

    def _disarm_landed(self) -> None:
        raise NotImplementedError  # modes

    def sim_params_changed(self) -> None:
        raise NotImplementedError  # faults
