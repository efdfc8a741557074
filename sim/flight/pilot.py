"""Manual control: the pilot's input as each autopilot takes it, when RC counts as present,
the RC-loss failsafes, and flying the pilot modes from the sticks.

:class:`PilotMixin` is the controller's part (the stick demand of :mod:`sim.flight.manual`
turned into the vehicle's :class:`~sim.flight.base.Goal`); the ``copter_*`` and ``px4_*``
functions are the two autopilots' rules, which :mod:`sim.flight.rules` hands out.

References:
- PX4 v1.14: ``MavlinkReceiver::handle_message_manual_control`` (target 0 or the system id),
  ``ManualControlSelector`` (``COM_RC_IN_MODE``, ``COM_RC_LOSS_T``),
  ``RcAndDataLinkChecks::checkAndReport`` ("Manual control lost" / "Manual control regained
  after N s"), ``Failsafe::checkStateAndMode`` (the RC-loss failsafe acts only when RC was
  present after arming, not with ``COM_RC_IN_MODE`` 4, not in the modes ``COM_RCL_EXCEPT``
  excepts: bit 0 Mission, bit 1 Hold and Takeoff, bit 2 Offboard) and
  ``Failsafe::fromNavDllOrRclActParam`` (``NAV_RCL_ACT``: 1 Hold, 2 Return, 3 Land,
  5 Terminate, 6 Disarm); PX4's ``RC_CHANNELS`` stream sends ``input_rc`` (an RC receiver),
  which MAVLink joystick input is not: without a receiver nothing is sent.
- ArduCopter 4.5: ``GCS_MAVLINK::handle_manual_control`` / ``handle_rc_channels_override``
  (only from ``SYSID_MYGCS``), ``RC_Channels::read_input`` (an override is an RC frame),
  ``Copter::read_radio`` (no frame for ``RC_FS_TIMEOUT`` while armed: radio failsafe),
  ``Copter::set_throttle_and_failsafe`` (3 frames below ``FS_THR_VALUE``: failsafe; 3 good
  ones clear it, "Radio Failsafe Cleared"), ``Copter::failsafe_radio_on_event``
  (``FS_THR_ENABLE``: 1 and 2 RTL, 3 LAND, 4 SmartRTL or RTL, 5 SmartRTL or LAND, 6 DO_LAND_START
  or RTL, 7 BRAKE or LAND; landed: disarm, "Radio Failsafe - Disarming"; otherwise
  "Radio Failsafe"), ``GCS_MAVLINK::send_rc_channels`` (the channels as read, overrides
  included; rssi 255 without an RSSI source). The stub has no SmartRTL and no DO_LAND_START:
  those actions are RTL, or LAND without a position. ArduPilot SITL's receiver follows
  ``SIM_RC_FAIL`` (:func:`sim.flight.rc.sitl_receiver`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.targeting import Message
from sim.flight import manual
from sim.flight import rc as rcin
from sim.flight.base import (
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    Goal,
    VehicleBase,
)
from sim.flight.rc import Sticks

GRAVITY_M_S2 = 9.80665
HOVER_THRUST = 0.5  # PX4 MPC_THR_HOVER default; ArduCopter's mid-stick hover throttle
FS_COUNTER = 3  # Copter's low-throttle frames before the failsafe (and good ones to clear it)


class PilotMixin(VehicleBase):
    """Flies the pilot modes (:data:`sim.flight.manual.PILOT_MODES`) from the sticks."""

    def pilot_input(self, msg: Message) -> None:
        """MANUAL_CONTROL / RC_CHANNELS_OVERRIDE (the node's dispatch)."""
        self.rules.pilot_input(self, msg)

    def _pilot_update(self) -> None:
        """RC presence and failsafes, then, armed in a pilot mode with live sticks, the
        goal from the sticks; without sticks the mode keeps the stub's hold."""
        self.rules.rc_check(self)
        kind = manual.PILOT_MODES.get(self.mode.name)
        if self.pilot_mode != self.mode.name:
            self.pilot_mode = self.mode.name
            self.pilot_active = False
        sticks = self.rules.pilot_sticks(self) if kind is not None and self.armed else None
        if sticks is None or kind is None:
            if self.pilot_active:  # the sticks went away: hold where it can stop
                self.goal = Goal(pos=self.stop_point(), yaw_rad=self.yaw)
            self.pilot_active = False
            return
        if not self.pilot_active:
            self.pilot_active = True
            self.pilot_step_s = self.now
            self.pilot_hold_xy = self.pilot_hold_z = self.pilot_hold_yaw = None
            self.goal = Goal(pos=None, pos_mask=(False, False, False), vel=self.vel.copy())
        self._fly_pilot(self.rules.pilot_command(self, kind, sticks))

    def _fly_pilot(self, cmd: manual.PilotCommand) -> None:
        now = self.now
        dt = min(max(now - self.pilot_step_s, 0.0), 0.5)
        self.pilot_step_s = now
        g = self.goal
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        vel = self.vel.copy() if g.vel is None else g.vel.astype(float)
        lim = self.body.limits
        pos = self.est_pos
        hold = [False, False, False]
        target = pos.copy()
        if cmd.kind == manual.VELOCITY:
            if cmd.hold_xy:
                if self.pilot_hold_xy is None:
                    self.pilot_hold_xy = self.stop_point()[:2].copy()
                target[:2] = self.pilot_hold_xy
                hold[0] = hold[1] = True
                vel[:2] = 0.0
            else:
                self.pilot_hold_xy = None
                vel[0] = c * cmd.vel_fwd_m_s - s * cmd.vel_right_m_s
                vel[1] = s * cmd.vel_fwd_m_s + c * cmd.vel_right_m_s
        else:  # a lean angle: g tan(tilt) along it (the SET_ATTITUDE_TARGET model)
            a_fwd = GRAVITY_M_S2 * math.tan(cmd.pitch_fwd_rad)
            a_right = GRAVITY_M_S2 * math.tan(cmd.roll_rad)
            vel[0] += (c * a_fwd - s * a_right) * dt
            vel[1] += (s * a_fwd + c * a_right) * dt
            vmax = float(lim.speed_xy_m_s[self.i])
            h = math.hypot(vel[0], vel[1])
            if h > vmax:
                vel[:2] *= vmax / h
        up, dn = float(lim.speed_up_m_s[self.i]), float(lim.speed_dn_m_s[self.i])
        if cmd.thrust is not None:  # collective thrust around the hover thrust
            vel[2] += GRAVITY_M_S2 * (1.0 - cmd.thrust / HOVER_THRUST) * dt
            vel[2] = min(max(vel[2], -up), max(dn, up))
            self.pilot_hold_z = None
        elif cmd.hold_z:
            if self.pilot_hold_z is None:
                self.pilot_hold_z = float(self.stop_point()[2])
            target[2] = self.pilot_hold_z
            hold[2] = True
            vel[2] = 0.0
        else:
            self.pilot_hold_z = None
            vel[2] = -cmd.climb_m_s
        on_ground = self.landed and self.landed_state == LANDED_ON_GROUND
        if on_ground:
            if vel[2] < -0.1:  # the pilot takes off with the throttle
                self.landed_state = LANDED_TAKEOFF
                self.flight_started_s = now
            else:
                vel[:] = 0.0
        yaw_rad: float | None = None
        yaw_rate: float | None = None
        if cmd.yaw_rate_rad_s != 0.0:
            yaw_rate = cmd.yaw_rate_rad_s
            self.pilot_hold_yaw = None
        else:
            if self.pilot_hold_yaw is None:
                self.pilot_hold_yaw = self.yaw
            yaw_rad = self.pilot_hold_yaw
        self.goal = Goal(
            pos=target,
            pos_mask=(hold[0], hold[1], hold[2]),
            vel=np.asarray(vel, dtype=float),
            yaw_rad=yaw_rad,
            yaw_rate_rad_s=yaw_rate,
        )


# -- PX4 ---------------------------------------------------------------------------------------


def px4_pilot_input(v: VehicleBase, msg: Message) -> None:
    """MANUAL_CONTROL as joystick input (RC_CHANNELS_OVERRIDE is not modelled on PX4)."""
    if msg.get_type() != "MANUAL_CONTROL" or int(msg.target) not in (0, v.system_id):
        return
    sticks = rcin.px4_sticks(msg.x, msg.y, msg.z, msg.r)
    if sticks is not None:
        v.rc.joystick_sample(sticks, v.now)


def px4_sticks(v: VehicleBase) -> Sticks | None:
    r = v.rc
    if not r.joystick_valid(v.now, v.param("COM_RC_LOSS_T"), int(v.param("COM_RC_IN_MODE"))):
        return None
    return r.joystick


_PX4_EXCEPT = {"AUTO.MISSION": 1, "AUTO.LOITER": 2, "AUTO.TAKEOFF": 2, "OFFBOARD": 4}


def px4_rc_check(v: VehicleBase) -> None:
    """Manual control lost / regained, and the RC-loss failsafe (``NAV_RCL_ACT``)."""
    r = v.rc
    valid = px4_sticks(v) is not None
    now = v.now
    if valid:
        if not r.signal and r.lost_since_s is not None:
            v.text(
                mav.MAV_SEVERITY_INFO,
                f"Manual control regained after {now - r.lost_since_s:.1f} s",
            )
        r.signal, r.lost_since_s, r.lost_at_arming = True, None, False
        return
    if not v.armed:
        r.lost_at_arming = True  # (updateArmingState: lost when armed, no failsafe)
    if not r.signal:
        return
    r.signal, r.lost_since_s = False, now
    v.text(mav.MAV_SEVERITY_CRITICAL, "Manual control lost")
    excepted = int(v.param("COM_RCL_EXCEPT")) & _PX4_EXCEPT.get(v.mode.name, 0)
    if (
        not v.armed
        or r.lost_at_arming
        or excepted
        or int(v.param("COM_RC_IN_MODE")) == 4
        or v.landed
    ):
        return
    act = int(v.param("NAV_RCL_ACT"))
    if act in (5, 6):
        v.disarm(force=True, reason="Failsafe activated: manual control lost, Disarm")
        return
    target = {1: v.p.hold_mode, 2: v.p.rtl_mode}.get(act, v.p.land_mode)
    if not v.has_position:
        target = v.p.land_mode
    word = {v.p.hold_mode: "Hold", v.p.rtl_mode: "Return"}.get(target, "Land")
    v.set_mode(target, reason=f"Failsafe activated: manual control lost, {word}")


# -- ArduCopter ----------------------------------------------------------------------------------


def copter_pilot_input(v: VehicleBase, msg: Message) -> None:
    """MANUAL_CONTROL and RC_CHANNELS_OVERRIDE as RC overrides, from SYSID_MYGCS only."""
    if msg.get_srcSystem() != int(v.param("SYSID_MYGCS")):
        return
    if msg.get_type() == "MANUAL_CONTROL":
        if int(msg.target) != v.system_id:
            return
        channels = rcin.copter_manual_override(msg.x, msg.y, msg.z, msg.r)
        if channels is None:
            return
    else:
        raw = [getattr(msg, f"chan{i}_raw", rcin.UINT16_MAX) for i in range(1, 19)]
        channels = rcin.override_channels(raw)
    v.rc.override(channels, v.now)


def _copter_override_s(v: VehicleBase) -> float:
    return v.param("RC_OVERRIDE_TIME")


def _copter_receiver(v: VehicleBase) -> Sequence[int]:
    """What the receiver gives now: its values, its last ones when it has stopped, the
    trims before it ever sent."""
    receiver = rcin.sitl_receiver(int(v.param("SIM_RC_FAIL")))
    return receiver or v.rc.last_receiver_pwm or rcin.sitl_receiver(0) or ()


def copter_pwm(v: VehicleBase) -> list[int]:
    """The channel values Copter reads now: live overrides, else the receiver's."""
    return v.rc.copter_pwm(v.now, _copter_override_s(v), _copter_receiver(v))


def copter_sticks(v: VehicleBase) -> Sticks | None:
    """The sticks count while a stick channel is overridden (SITL's centred receiver alone
    leaves the stub's hold in place) and the radio failsafe is off."""
    if v.rc.failsafe or not v.rc.any_stick_override(v.now, _copter_override_s(v)):
        return None
    return rcin.copter_sticks(copter_pwm(v))


def copter_rc_check(v: VehicleBase) -> None:
    """``Copter::read_radio`` at the controller rate: frames, the throttle check, the
    RC_FS_TIMEOUT check and the failsafe's action."""
    r = v.rc
    now = v.now
    receiver = rcin.sitl_receiver(int(v.param("SIM_RC_FAIL")))
    frame = receiver is not None or r.override_msg_s > r.last_frame_s
    if receiver is not None:
        r.last_receiver_pwm = receiver
    enabled = int(v.param("FS_THR_ENABLE")) != 0
    if frame:
        r.last_frame_s = now
        r.signal = True
        thr = r.copter_value(rcin.THROTTLE_CH, now, _copter_override_s(v), _copter_receiver(v))
        if not enabled:
            return
        if thr < v.param("FS_THR_VALUE"):
            if not r.failsafe and v.armed:
                r.low_throttle_frames = min(r.low_throttle_frames + 1, FS_COUNTER)
                if r.low_throttle_frames >= FS_COUNTER:
                    _copter_failsafe(v)
        else:
            r.low_throttle_frames = max(r.low_throttle_frames - 1, 0)
            if r.low_throttle_frames == 0 and r.failsafe:
                r.failsafe = False
                v.text(mav.MAV_SEVERITY_WARNING, "Radio Failsafe Cleared")
        return
    if r.failsafe or now - r.last_frame_s < max(v.param("RC_FS_TIMEOUT"), 0.1):
        return
    r.signal = False
    if enabled and v.armed:
        _copter_failsafe(v)


def _copter_failsafe(v: VehicleBase) -> None:
    """``Copter::failsafe_radio_on_event``."""
    v.rc.failsafe = True
    if v.landed:
        v.text(mav.MAV_SEVERITY_WARNING, "Radio Failsafe - Disarming")
        v.disarm(force=True, reason="Disarming motors")
        return
    v.text(mav.MAV_SEVERITY_WARNING, "Radio Failsafe")
    act = int(v.param("FS_THR_ENABLE"))
    if act == 3:
        target = v.p.land_mode
    elif act == 7:
        target = "BRAKE" if v.has_position else v.p.land_mode
    elif act == 5:
        target = v.p.land_mode  # SmartRTL or LAND: the stub has no SmartRTL
    else:
        target = v.p.rtl_mode if v.has_position else v.p.land_mode
    if v.mode.name != target:
        v.set_mode(target)


def copter_rc_channels(v: VehicleBase) -> tuple[int, list[int], int] | None:
    """SITL's receiver reports ``SIM_RC_CHANCOUNT`` (16) channels, failed or not; no RSSI
    source (``RSSI_TYPE`` 0): 255."""
    return rcin.COPTER_CHANNELS, [*copter_pwm(v), 0, 0], 255
