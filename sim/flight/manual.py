"""What the pilot's sticks ask for in each manual mode: pure functions from the normalised
sticks (:class:`sim.flight.rc.Sticks`) and the autopilot's parameters to a
:class:`PilotCommand` (velocity or tilt, climb rate or thrust, yaw rate).

The models are simple and take the autopilots' parameters:

- PX4 v1.14 (``FlightTaskManualPosition`` / ``StickAccelerationXY``, ``FlightTaskManualAltitude``,
  ``StickYaw``, ``mc_pos_control_params.c``): POSCTL sticks give a horizontal velocity up to
  ``MPC_VEL_MANUAL`` (the stick vector limited to unit length); ALTCTL, STABILIZED and MANUAL
  give a tilt up to ``MPC_MAN_TILT_MAX``; in POSCTL and ALTCTL the throttle stick gives a climb
  rate up to ``MPC_Z_VEL_MAX_UP`` / ``MPC_Z_VEL_MAX_DN`` around its centre; STABILIZED and
  MANUAL pass the throttle as collective thrust (``MPC_THR_HOVER`` 0.5 at the centre); the yaw
  stick gives a yaw rate up to ``MPC_MAN_Y_MAX``. Every stick has the ``MPC_HOLD_DZ`` dead zone;
  PX4's expo curves (``MPC_XY_MAN_EXPO``, ``MPC_Z_MAN_EXPO``, ``MPC_YAW_EXPO``) are left out
  (linear sticks).
- ArduCopter 4.5: LOITER and POSHOLD sticks give a velocity up to ``LOIT_SPEED``
  (``AC_Loiter``; the stub flies the velocity directly, without Loiter's lean-angle
  acceleration shaping or PosHold's braking angles); ALT_HOLD and STABILIZE give a lean angle
  up to ``ANGLE_MAX`` (``Mode::get_pilot_desired_lean_angles``); the throttle is a climb rate
  in LOITER, POSHOLD and ALT_HOLD (``Copter::get_pilot_desired_climb_rate``: ``THR_DZ``
  around mid-stick, ``PILOT_SPEED_UP``, ``PILOT_SPEED_DN`` or, when 0, ``PILOT_SPEED_UP``)
  and raw thrust in STABILIZE (mid-stick is the hover thrust, ``get_pilot_desired_throttle``);
  the yaw stick gives a rate up to ``PILOT_Y_RATE``. The RC dead zones are applied when the
  channels are read (:func:`sim.flight.rc.copter_sticks`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from sim.flight.rc import Sticks

VELOCITY, ALTITUDE, STABILIZED = "velocity", "altitude", "stabilized"

# pilot modes by name (the two personalities' names do not overlap) -> what the sticks fly
PILOT_MODES: dict[str, str] = {
    "POSCTL": VELOCITY,
    "ALTCTL": ALTITUDE,
    "STABILIZED": STABILIZED,
    "MANUAL": STABILIZED,
    "LOITER": VELOCITY,
    "POSHOLD": VELOCITY,
    "ALT_HOLD": ALTITUDE,
    "STABILIZE": STABILIZED,
}

Param = Callable[[str], float]


@dataclass(frozen=True)
class PilotCommand:
    """One controller step's pilot demand in the body frame (forward, right, up).

    ``kind`` VELOCITY: fly ``vel_fwd_m_s`` / ``vel_right_m_s`` (``hold_xy``: sticks centred,
    hold the position). ALTITUDE and STABILIZED: lean ``pitch_fwd_rad`` (positive: nose down,
    accelerating forward) and ``roll_rad`` (positive: right). ``thrust`` is the collective
    (0..1, 0.5 hovers) in STABILIZED, else None and ``climb_m_s`` (up positive; ``hold_z``:
    throttle centred, hold the altitude) applies. ``yaw_rate_rad_s`` 0 holds the heading."""

    kind: str
    vel_fwd_m_s: float = 0.0
    vel_right_m_s: float = 0.0
    hold_xy: bool = False
    pitch_fwd_rad: float = 0.0
    roll_rad: float = 0.0
    climb_m_s: float = 0.0
    hold_z: bool = False
    thrust: float | None = None
    yaw_rate_rad_s: float = 0.0


def deadzone(x: float, dz: float) -> float:
    """PX4's ``math::deadzone``: 0 inside +-dz, rescaled to reach +-1 at the ends."""
    dz = min(max(dz, 0.0), 0.99)
    mag = max(abs(x) - dz, 0.0) / (1.0 - dz)
    return math.copysign(min(mag, 1.0), x)


def _unit_limited(a: float, b: float) -> tuple[float, float]:
    n = math.hypot(a, b)
    return (a / n, b / n) if n > 1.0 else (a, b)


def _demand(
    kind: str,
    fwd: float,
    right: float,
    *,
    limit: float,
    climb_m_s: float,
    hold_z: bool,
    throttle: float,
    yaw_rate_rad_s: float,
) -> PilotCommand:
    """The demand of a pilot mode from unit stick deflections: in the VELOCITY modes a velocity
    up to ``limit`` m/s (centred sticks hold the point), else a tilt up to ``limit`` rad, with
    the raw throttle as thrust in STABILIZED. Both autopilots shape it this way, each with its
    own parameters (only the one ``kind`` needs is read)."""
    if kind == VELOCITY:
        return PilotCommand(
            VELOCITY,
            vel_fwd_m_s=fwd * limit,
            vel_right_m_s=right * limit,
            hold_xy=fwd == 0.0 and right == 0.0,
            climb_m_s=climb_m_s,
            hold_z=hold_z,
            yaw_rate_rad_s=yaw_rate_rad_s,
        )
    return PilotCommand(
        kind,
        pitch_fwd_rad=fwd * limit,
        roll_rad=right * limit,
        climb_m_s=climb_m_s,
        hold_z=hold_z,
        thrust=throttle if kind == STABILIZED else None,
        yaw_rate_rad_s=yaw_rate_rad_s,
    )


def px4_command(kind: str, s: Sticks, p: Param) -> PilotCommand:
    """PX4's demand in a manual mode of ``kind`` (:data:`PILOT_MODES`)."""
    dz = p("MPC_HOLD_DZ")
    fwd, right = _unit_limited(deadzone(s.pitch, dz), deadzone(s.roll, dz))
    yaw_rate = math.radians(deadzone(s.yaw, dz) * p("MPC_MAN_Y_MAX"))
    thr = deadzone(2.0 * s.throttle - 1.0, dz)  # -1..1 as PX4's manual_control_setpoint
    climb = thr * (p("MPC_Z_VEL_MAX_UP") if thr > 0 else p("MPC_Z_VEL_MAX_DN"))
    return _demand(
        kind,
        fwd,
        right,
        limit=p("MPC_VEL_MANUAL") if kind == VELOCITY else math.radians(p("MPC_MAN_TILT_MAX")),
        climb_m_s=climb,
        hold_z=thr == 0.0,
        throttle=s.throttle,
        yaw_rate_rad_s=yaw_rate,
    )


def copter_climb_rate_m_s(throttle: float, p: Param) -> float:
    """``Copter::get_pilot_desired_climb_rate`` for a throttle of 0..1 (control_in 0..1000)."""
    ctrl = min(max(throttle, 0.0), 1.0) * 1000.0
    mid, dz = 500.0, min(max(p("THR_DZ"), 0.0), 300.0)
    up = p("PILOT_SPEED_UP")
    dn = p("PILOT_SPEED_DN") or up
    if ctrl < mid - dz:
        return dn * (ctrl - (mid - dz)) / (mid - dz) / 100.0
    if ctrl > mid + dz:
        return up * (ctrl - (mid + dz)) / (1000.0 - (mid + dz)) / 100.0
    return 0.0


def copter_command(kind: str, s: Sticks, p: Param) -> PilotCommand:
    """ArduCopter's demand in a pilot mode of ``kind`` (:data:`PILOT_MODES`)."""
    fwd, right = _unit_limited(s.pitch, s.roll)
    yaw_rate = math.radians(s.yaw * p("PILOT_Y_RATE"))
    climb = copter_climb_rate_m_s(s.throttle, p)
    return _demand(
        kind,
        fwd,
        right,
        limit=(
            p("LOIT_SPEED") / 100.0 if kind == VELOCITY else math.radians(p("ANGLE_MAX") / 100.0)
        ),
        climb_m_s=climb,
        hold_z=climb == 0.0,
        throttle=s.throttle,
        yaw_rate_rad_s=yaw_rate,
    )
