"""Follow-me: PX4's AUTO.FOLLOW_TARGET mode and ArduCopter's FOLLOW mode (23).

What feeds them (the node decodes the messages, :mod:`sim.node`):
- PX4: FOLLOW_TARGET from any sender, its position and velocity whatever
  ``est_capabilities`` says (``MavlinkReceiver::handle_message_follow_target``; MAVSDK's
  follow_me plugin sends one at once and then every second). ``TargetEstimator``
  extrapolates the target with its velocity and drops it after
  ``GNSS_MESSAGE_STALE_TIMEOUT_MS`` (3 s).
- ArduCopter (``AP_Follow::handle_msg``, Copter 4.5): with ``FOLL_ENABLE`` 1, the
  GLOBAL_POSITION_INT and FOLLOW_TARGET of the system ``FOLL_SYSID`` (0: the first one heard,
  forgotten after 10 s of silence), never its own; GLOBAL_POSITION_INT's altitude is
  ``relative_alt`` (above the lead's home, taken as above this vehicle's home) with
  ``FOLL_ALT_TYPE`` 1, AMSL with 0; FOLLOW_TARGET is AMSL and carries a velocity only with bit 1.
  The estimate is extrapolated with the velocity and lost after ``AP_FOLLOW_TIMEOUT_MS``
  (3 s). In the stub a vehicle of the swarm hears the others' GLOBAL_POSITION_INT as it would
  through a MAVLink router between SITL instances (:meth:`sim.swarm.Swarm` relays them).

The control laws, simplified:
- PX4 (``FlightTaskAutoFollowTarget``): the set point is ``FLW_TGT_DST`` from the target at
  ``FLW_TGT_FA`` from its course (0 in front, clockwise, 180 behind; the course follows the
  velocity above 0.1 m/s), ``FLW_TGT_HT`` above home (``FLW_TGT_ALT_M`` 0 and 1: the world is
  flat) or above the target (2), with the target's velocity as feed-forward, at up to
  MPC_XY_VEL_MAX; the follow angle turns at most ``FLW_TGT_MAX_VEL`` / ``FLW_TGT_DST`` rad/s
  (the tangential speed limit); the vehicle faces the target when more than 1 m away. Without a
  target it holds where it is. The estimator's filter (``FLW_TGT_RS``) is not modelled.
- ArduCopter (``ModeFollow::run``): velocity = lead velocity + ``FOLL_POS_P`` times the vector
  to the lead plus the offset (``FOLL_OFS_X/Y/Z``, NED or, with ``FOLL_OFS_TYPE`` 1, rotated by
  the lead's heading; all zero: the offset at the first fix is kept, as
  ``init_offsets_if_required`` does, in memory only), limited to WPNAV_SPEED horizontally and
  the climb/descent limits; a lead farther than ``FOLL_DIST_MAX`` is ignored; heading per
  ``FOLL_YAW_BEHAVE`` (0 none, 1 face the lead beyond 1 m, 2 the lead's heading, 3 the
  direction of travel above 1 m/s). Without a lead the velocity is zero (it stops and holds).

Neither mode takes off: a landed vehicle stays on the ground (and both refuse arming in them).
"""

from __future__ import annotations

import math

import numpy as np

from sim.flight.base import FloatArray, Goal, TargetFix, VehicleBase
from sim.physics import PhysicsConfig

TARGET_TIMEOUT_S = 3.0  # AP_FOLLOW_TIMEOUT_MS, PX4 GNSS_MESSAGE_STALE_TIMEOUT_MS
SYSID_TIMEOUT_S = 10.0  # AP_FOLLOW_SYSID_TIMEOUT_MS: FOLL_SYSID 0 forgets a silent lead
MAX_TARGET_RANGE_M = 50_000.0  # the stub's containment: a farther target is ignored
MAX_ALT_M = 10_000.0  # the stub's containment of heights and offsets
MIN_COURSE_SPEED_M_S = 0.1  # PX4 MINIMUM_SPEED_FOR_HEADING_CHANGE
VELOCITY_LAG_S = PhysicsConfig.velocity_lag_s  # the physics' velocity response (s)
MIN_YAW_DISTANCE_M = 1.0  # PX4 / ArduCopter: no yaw control closer to the target than this


def _finite3(vel: tuple[float, float, float] | None) -> FloatArray:
    if vel is None or not all(math.isfinite(x) for x in vel):
        return np.zeros(3)
    return np.clip(np.array(vel, dtype=float), -100.0, 100.0)  # no target is faster


class FollowMixin(VehicleBase):
    """Target positions in, the follow mode's goal out."""

    def hear_global_position(
        self,
        system_id: int,
        lat_deg: float,
        lon_deg: float,
        alt_amsl_m: float,
        rel_alt_m: float,
        vel_ned_m_s: tuple[float, float, float],
        heading_deg: float | None,
    ) -> None:
        """A GLOBAL_POSITION_INT of another system (ArduCopter's lead)."""
        if not self.rules.follows_global_position:
            return
        relative = self.param("FOLL_ALT_TYPE") >= 0.5
        down = float(self.home_ned[2]) - rel_alt_m if relative else self.geo.alt0_m - alt_amsl_m
        self._take_fix(system_id, lat_deg, lon_deg, down, _finite3(vel_ned_m_s), heading_deg)

    def hear_follow_target(
        self,
        system_id: int,
        lat_deg: float,
        lon_deg: float,
        alt_amsl_m: float,
        vel_ned_m_s: tuple[float, float, float] | None,
    ) -> None:
        """A FOLLOW_TARGET with a position (``vel_ned_m_s`` None: none given)."""
        self._take_fix(
            system_id,
            lat_deg,
            lon_deg,
            self.geo.alt0_m - alt_amsl_m,
            _finite3(vel_ned_m_s),
            None,
        )

    def _take_fix(
        self,
        system_id: int,
        lat_deg: float,
        lon_deg: float,
        down_m: float,
        vel: FloatArray,
        heading_deg: float | None,
    ) -> None:
        if system_id == self.system_id or not self.rules.follow_accepts(self, system_id):
            return
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(down_m)):
            return
        if (lat_deg == 0 and lon_deg == 0) or abs(lat_deg) > 90 or abs(lon_deg) > 180:
            return  # both autopilots ignore 0/0
        ne = self.geo.to_ned(lat_deg, lon_deg, self.geo.alt0_m)[0]
        pos = np.array([float(ne[0]), float(ne[1]), down_m])
        if float(np.linalg.norm(pos - self.est_pos)) > MAX_TARGET_RANGE_M:
            return
        heading = None
        if heading_deg is not None and math.isfinite(heading_deg):
            heading = math.radians(heading_deg)
        self.follow_fix = TargetFix(self.now, pos, vel, heading, system_id)

    def follow_estimate(self) -> TargetFix | None:
        """The target now: the newest fix moved on by its velocity, None once 3 s old."""
        fix = self.follow_fix
        if fix is None:
            return None
        age = self.now - fix.t_s
        if age > TARGET_TIMEOUT_S:
            return None
        return TargetFix(
            self.now,
            fix.pos_ned_m + fix.vel_ned_m_s * age,
            fix.vel_ned_m_s,
            fix.heading_rad,
            fix.system_id,
        )

    @property
    def listens_to_peers(self) -> bool:
        """Whether the swarm should relay the other vehicles' GLOBAL_POSITION_INT to it."""
        return self.rules.follows_global_position and self.rules.follow_accepts(self, None)

    def _follow_enter(self) -> None:
        self.follow_offset_ned_m = None  # AP_Follow::clear_offsets_if_required
        self.follow_angle_rad = None
        self.goal = Goal(pos=self.stop_point(), yaw_rad=self.yaw)

    def _follow_update(self) -> None:
        if self.landed:
            return  # no takeoff in a follow mode
        self.goal = self.rules.follow_goal(self, self.follow_estimate())


# -- the two laws (chosen by the autopilot's rules) ---------------------------------------------


def px4_follow_goal(v: VehicleBase, fix: TargetFix | None) -> Goal:
    """``FlightTaskAutoFollowTarget`` simplified (see the module docstring)."""
    pos = v.est_pos
    if fix is None:
        if v.goal.pos is None or not all(v.goal.pos_mask) or v.goal.vel is not None:
            return Goal(pos=v.stop_point(), yaw_rad=v.yaw)  # hold where it is
        return v.goal
    tgt = fix.pos_ned_m
    dist_m = min(max(v.param("FLW_TGT_DST"), 1.0), MAX_TARGET_RANGE_M)
    speed = float(np.hypot(fix.vel_ned_m_s[0], fix.vel_ned_m_s[1]))
    course = math.atan2(float(fix.vel_ned_m_s[1]), float(fix.vel_ned_m_s[0]))
    if v.follow_angle_rad is None:  # start from where the vehicle is
        v.follow_step_s = v.now
        rel = pos[:2] - tgt[:2]
        v.follow_angle_rad = math.atan2(float(rel[1]), float(rel[0]))
    if speed > MIN_COURSE_SPEED_M_S:
        wanted = course + math.radians(v.param("FLW_TGT_FA"))
        err = (wanted - v.follow_angle_rad + math.pi) % (2 * math.pi) - math.pi
        dt = min(max(v.now - v.follow_step_s, 0.0), 0.5)
        step = max(v.param("FLW_TGT_MAX_VEL"), 0.0) / dist_m * dt
        v.follow_angle_rad += max(-step, min(step, err))
    v.follow_step_s = v.now
    a = v.follow_angle_rad
    height = min(v.param("FLW_TGT_HT"), MAX_ALT_M)
    base_down = float(tgt[2]) if int(v.param("FLW_TGT_ALT_M")) == 2 else float(v.home_ned[2])
    goal_pos = np.array(
        [tgt[0] + dist_m * math.cos(a), tgt[1] + dist_m * math.sin(a), base_down - height]
    )
    to_target = tgt[:2] - pos[:2]
    yaw = v.yaw
    if float(np.hypot(to_target[0], to_target[1])) > MIN_YAW_DISTANCE_M:
        yaw = math.atan2(float(to_target[1]), float(to_target[0]))
    ff = fix.vel_ned_m_s.copy()
    ff[2] = ff[2] if int(v.param("FLW_TGT_ALT_M")) == 2 else 0.0
    # lead the set point by the physics' velocity response, the acceleration feed-forward
    # PX4's trajectory carries: no steady lag behind a target moving at constant velocity
    goal_pos += ff * VELOCITY_LAG_S
    return Goal(pos=goal_pos, vel=ff, yaw_rad=yaw)


def _copter_offset(
    v: VehicleBase, dist_vec: FloatArray, heading: float | None
) -> FloatArray | None:
    """AP_Follow::get_offsets_ned (with init_offsets_if_required for all-zero offsets)."""
    ofs = np.array([v.param("FOLL_OFS_X"), v.param("FOLL_OFS_Y"), v.param("FOLL_OFS_Z")])
    if not ofs.any():
        if v.follow_offset_ned_m is None:
            v.follow_offset_ned_m = -dist_vec  # keep today's geometry ("offset loaded")
        return v.follow_offset_ned_m
    if v.param("FOLL_OFS_TYPE") < 0.5:
        return ofs
    if heading is None:
        return None  # relative offsets need the lead's heading
    c, s = math.cos(heading), math.sin(heading)
    return np.array([ofs[0] * c - ofs[1] * s, ofs[1] * c + ofs[0] * s, ofs[2]])


def copter_follow_goal(v: VehicleBase, fix: TargetFix | None) -> Goal:
    """``ModeFollow::run`` with AP_Follow's estimate (see the module docstring)."""
    stop = Goal(vel=np.zeros(3), pos_mask=(False, False, False), yaw_rad=v.yaw)
    if fix is None:
        return stop
    dist_vec = fix.pos_ned_m - v.est_pos
    dist_max = v.param("FOLL_DIST_MAX")
    if dist_max > 0 and float(np.linalg.norm(dist_vec)) > dist_max:
        return stop
    ofs = _copter_offset(v, dist_vec, fix.heading_rad)
    if ofs is None:
        return stop
    kp = v.param("FOLL_POS_P")
    vel = fix.vel_ned_m_s + kp * (dist_vec + ofs)
    lim = v.body.limits
    vmax = float(lim.speed_xy_m_s[v.i])
    sp = float(np.hypot(vel[0], vel[1]))
    if sp > vmax:
        vel[:2] *= vmax / sp
    vel[2] = min(max(float(vel[2]), -float(lim.speed_up_m_s[v.i])), float(lim.speed_dn_m_s[v.i]))
    yaw = v.yaw
    behave = int(v.param("FOLL_YAW_BEHAVE"))
    if behave == 1 and float(np.hypot(dist_vec[0], dist_vec[1])) > MIN_YAW_DISTANCE_M:
        yaw = math.atan2(float(dist_vec[1]), float(dist_vec[0]))
    elif behave == 2 and fix.heading_rad is not None:
        yaw = fix.heading_rad
    elif behave == 3 and float(np.hypot(vel[0], vel[1])) > 1.0:
        yaw = math.atan2(float(vel[1]), float(vel[0]))
    return Goal(vel=vel, pos_mask=(False, False, False), yaw_rad=yaw)
