"""Vectorised multicopter kinematics for the SITL stub: a point mass that tracks a commanded
velocity through a first-order lag, with speed, climb, descent, acceleration and yaw-rate
limits, ground contact and free fall when the motors are off.

Every array has the vehicles on its first axis (N). Positions are LOCAL_NED metres relative to
home (``down`` is positive towards the ground, the ground is ``down = 0``). Nothing here knows
about MAVLink; :mod:`sim.vehicle` fills the :class:`Targets` and reads the :class:`State`.

References for the default limits (the personalities pass their parameter values in):
ArduCopter ``WPNAV_SPEED`` 1000 cm/s, ``WPNAV_SPEED_UP`` 250 cm/s, ``WPNAV_SPEED_DN`` 150 cm/s,
``WPNAV_ACCEL`` 250 cm/s/s (ArduPilot parameter reference, Copter 4.5); PX4 ``MPC_XY_VEL_MAX``
12 m/s, ``MPC_Z_VEL_MAX_UP`` 3 m/s, ``MPC_Z_VEL_MAX_DN`` 1.5 m/s, ``MPC_ACC_HOR`` 3 m/s/s
(PX4 parameter reference, v1.14). The position loop is a square-root (jerk-free deceleration)
shaper like ArduPilot's ``sqrt_controller``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class PhysicsConfig:
    """Gains shared by every vehicle."""

    dt_s: float = 0.01  # physics step (100 Hz)
    velocity_lag_s: float = 0.25  # first-order time constant of the velocity response
    position_gain_1_s: float = 1.0  # P gain of the position loop (1/s)
    yaw_gain_1_s: float = 2.0  # P gain of the yaw loop (1/s)
    ground_down_m: float = 0.0  # the ground plane in LOCAL_NED (flat world)
    horizontal_drag_1_s: float = 0.5  # drag of an unpowered vehicle


@dataclass(frozen=True)
class State:
    """Truth state of N vehicles."""

    pos_ned_m: FloatArray  # (N, 3)
    vel_ned_m_s: FloatArray  # (N, 3)
    acc_ned_m_s2: FloatArray  # (N, 3) acceleration of the last step
    yaw_rad: FloatArray  # (N,) heading, 0 = north, clockwise positive
    yaw_rate_rad_s: FloatArray  # (N,)

    @property
    def n(self) -> int:
        return int(self.pos_ned_m.shape[0])

    def on_ground(self, cfg: PhysicsConfig, tol_m: float = 0.02) -> BoolArray:
        return np.asarray(self.pos_ned_m[:, 2] >= cfg.ground_down_m - tol_m)


def initial_state(pos_ned_m: FloatArray, yaw_rad: FloatArray | None = None) -> State:
    pos = np.array(pos_ned_m, dtype=float).reshape(-1, 3)
    n = pos.shape[0]
    return State(
        pos_ned_m=pos,
        vel_ned_m_s=np.zeros((n, 3)),
        acc_ned_m_s2=np.zeros((n, 3)),
        yaw_rad=np.zeros(n) if yaw_rad is None else np.array(yaw_rad, dtype=float),
        yaw_rate_rad_s=np.zeros(n),
    )


@dataclass
class Limits:
    """Per-vehicle limits (each (N,)); mutable so a parameter change can update one vehicle."""

    speed_xy_m_s: FloatArray
    speed_up_m_s: FloatArray
    speed_dn_m_s: FloatArray
    accel_xy_m_s2: FloatArray
    accel_z_m_s2: FloatArray
    yaw_rate_rad_s: FloatArray

    @classmethod
    def uniform(
        cls,
        n: int,
        *,
        speed_xy_m_s: float = 10.0,
        speed_up_m_s: float = 2.5,
        speed_dn_m_s: float = 1.5,
        accel_xy_m_s2: float = 2.5,
        accel_z_m_s2: float = 2.5,
        yaw_rate_rad_s: float = np.pi / 2,
    ) -> Limits:
        return cls(
            speed_xy_m_s=np.full(n, speed_xy_m_s),
            speed_up_m_s=np.full(n, speed_up_m_s),
            speed_dn_m_s=np.full(n, speed_dn_m_s),
            accel_xy_m_s2=np.full(n, accel_xy_m_s2),
            accel_z_m_s2=np.full(n, accel_z_m_s2),
            yaw_rate_rad_s=np.full(n, yaw_rate_rad_s),
        )


@dataclass
class Targets:
    """What the controllers ask for, per vehicle and axis (mutable; one row per vehicle).

    On an axis where ``pos_mask`` is set the vehicle flies to ``pos_ned_m`` with ``vel_ned_m_s``
    as feed-forward; elsewhere it tracks ``vel_ned_m_s``. ``motors_on`` false means disarmed
    (no thrust: the vehicle falls and rests on the ground). ``yaw_rate_mode`` selects tracking
    ``yaw_rate_rad_s`` instead of the heading ``yaw_rad``.
    """

    pos_ned_m: FloatArray  # (N, 3)
    pos_mask: BoolArray  # (N, 3)
    vel_ned_m_s: FloatArray  # (N, 3)
    yaw_rad: FloatArray  # (N,)
    yaw_rate_rad_s: FloatArray  # (N,)
    yaw_rate_mode: BoolArray  # (N,)
    motors_on: BoolArray  # (N,)
    speed_xy_m_s: FloatArray  # (N,) speed limit of this manoeuvre (<= the vehicle limit)
    speed_up_m_s: FloatArray  # (N,) climb limit of this manoeuvre
    speed_dn_m_s: FloatArray  # (N,) descent limit of this manoeuvre

    @classmethod
    def idle(cls, state: State, limits: Limits) -> Targets:
        n = state.n
        return cls(
            pos_ned_m=state.pos_ned_m.copy(),
            pos_mask=np.zeros((n, 3), dtype=bool),
            vel_ned_m_s=np.zeros((n, 3)),
            yaw_rad=state.yaw_rad.copy(),
            yaw_rate_rad_s=np.zeros(n),
            yaw_rate_mode=np.zeros(n, dtype=bool),
            motors_on=np.zeros(n, dtype=bool),
            speed_xy_m_s=limits.speed_xy_m_s.copy(),
            speed_up_m_s=limits.speed_up_m_s.copy(),
            speed_dn_m_s=limits.speed_dn_m_s.copy(),
        )


def _sqrt_shape(err: FloatArray, gain: float, accel: FloatArray) -> FloatArray:
    """Speed towards a target ``err`` away: linear near it, sqrt(2 a |e|) farther out
    (ArduPilot's ``sqrt_controller``; the two laws meet with equal slope at ``a / k^2``)."""
    acc = np.maximum(accel, 1e-6)
    lin_dist = acc / (gain * gain)
    mag = np.abs(err)
    far = np.sqrt(np.maximum(2.0 * acc * (mag - 0.5 * lin_dist), 0.0))
    return np.asarray(np.copysign(np.where(mag <= lin_dist, gain * mag, far), err))


def velocity_command(state: State, tgt: Targets, lim: Limits, cfg: PhysicsConfig) -> FloatArray:
    """Desired NED velocity (N, 3) from the targets, with the speed limits applied."""
    # the error from where the lag will take the vehicle, so the shaped speed leaves room for
    # the velocity response (without this the lag makes every stop overshoot)
    err = tgt.pos_ned_m - (state.pos_ned_m + state.vel_ned_m_s * cfg.velocity_lag_s)
    # horizontal: shape the distance as a vector so that the vehicle flies straight lines;
    # one shaping call for [horizontal distance, vertical error]
    n = err.shape[0]
    mask_xy = tgt.pos_mask[:, 0] & tgt.pos_mask[:, 1]
    e2 = np.empty((n, 2))
    e2[:, 0] = np.hypot(err[:, 0], err[:, 1])
    e2[:, 1] = err[:, 2]
    a2 = np.empty((n, 2))
    a2[:, 0] = lim.accel_xy_m_s2
    a2[:, 1] = lim.accel_z_m_s2
    shaped = _sqrt_shape(e2, cfg.position_gain_1_s, a2)
    # unit vector times shaped speed (0 at the target: the shaped speed is 0 there too)
    pos_vel_xy = err[:, :2] * (shaped[:, 0] / np.maximum(e2[:, 0], 1e-9))[:, None]
    cmd = tgt.vel_ned_m_s.copy()
    cmd[:, :2] = np.where(
        mask_xy[:, None], pos_vel_xy + tgt.vel_ned_m_s[:, :2], tgt.vel_ned_m_s[:, :2]
    )
    # a single masked horizontal axis (unusual type masks): per-axis law
    single = tgt.pos_mask[:, :2] & ~mask_xy[:, None]
    if single.any():
        per_axis = _sqrt_shape(err[:, :2], cfg.position_gain_1_s, lim.accel_xy_m_s2[:, None])
        cmd[:, :2] = np.where(single, per_axis + tgt.vel_ned_m_s[:, :2], cmd[:, :2])
    cmd[:, 2] += np.where(tgt.pos_mask[:, 2], shaped[:, 1], 0.0)
    # limits: horizontal norm, climb (negative down) and descent
    vmax = np.minimum(tgt.speed_xy_m_s, lim.speed_xy_m_s)
    norm = np.hypot(cmd[:, 0], cmd[:, 1])
    scale = np.where(norm > vmax, vmax / np.maximum(norm, 1e-9), 1.0)
    cmd[:, :2] *= scale[:, None]
    cmd[:, 2] = np.maximum(
        np.minimum(cmd[:, 2], np.minimum(tgt.speed_dn_m_s, lim.speed_dn_m_s)),
        -np.minimum(tgt.speed_up_m_s, lim.speed_up_m_s),
    )
    return cmd


def wrap_pi(a: FloatArray) -> FloatArray:
    return np.asarray((a + np.pi) % (2.0 * np.pi) - np.pi)


def step(state: State, tgt: Targets, lim: Limits, cfg: PhysicsConfig) -> State:
    """Advance all vehicles by ``cfg.dt_s``; pure (returns a new :class:`State`)."""
    dt = cfg.dt_s
    v_cmd = velocity_command(state, tgt, lim, cfg)
    acc = (v_cmd - state.vel_ned_m_s) / cfg.velocity_lag_s
    # acceleration limits, horizontal as a vector
    a_xy = np.hypot(acc[:, 0], acc[:, 1])
    s = np.where(a_xy > lim.accel_xy_m_s2, lim.accel_xy_m_s2 / np.maximum(a_xy, 1e-9), 1.0)
    acc[:, :2] *= s[:, None]
    acc[:, 2] = np.maximum(np.minimum(acc[:, 2], lim.accel_z_m_s2), -lim.accel_z_m_s2)
    # motors off: gravity and drag only
    off = ~tgt.motors_on
    if off.any():
        acc[off, :2] = -cfg.horizontal_drag_1_s * state.vel_ned_m_s[off, :2]
        acc[off, 2] = GRAVITY_M_S2
    vel = state.vel_ned_m_s + acc * dt
    pos = state.pos_ned_m + vel * dt
    # ground contact: no penetration, no downward speed, friction stops sliding
    ground = pos[:, 2] >= cfg.ground_down_m
    if ground.any():
        pos[ground, 2] = cfg.ground_down_m
        vel[ground, 2] = np.minimum(vel[ground, 2], 0.0)
        resting = ground & (off | (v_cmd[:, 2] >= 0.0))
        vel[resting, :2] = 0.0
        pos[resting, :2] = state.pos_ned_m[resting, :2]
        acc[ground, 2] = 0.0
    # yaw: heading loop or rate, limited; frozen on the ground with motors off
    yaw_err = wrap_pi(tgt.yaw_rad - state.yaw_rad)
    rate = np.where(tgt.yaw_rate_mode, tgt.yaw_rate_rad_s, cfg.yaw_gain_1_s * yaw_err)
    rate = np.maximum(np.minimum(rate, lim.yaw_rate_rad_s), -lim.yaw_rate_rad_s)
    rate = np.where(off & ground, 0.0, rate)
    yaw = wrap_pi(state.yaw_rad + rate * dt)
    return State(pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc, yaw_rad=yaw, yaw_rate_rad_s=rate)


def attitude_rad(state: State) -> tuple[FloatArray, FloatArray]:
    """Roll and pitch (N,) a multicopter needs for its current acceleration (small tilt model)."""
    c, s = np.cos(state.yaw_rad), np.sin(state.yaw_rad)
    a_fwd = c * state.acc_ned_m_s2[:, 0] + s * state.acc_ned_m_s2[:, 1]
    a_right = -s * state.acc_ned_m_s2[:, 0] + c * state.acc_ned_m_s2[:, 1]
    pitch = -np.arctan2(a_fwd, GRAVITY_M_S2)
    roll = np.arctan2(a_right, GRAVITY_M_S2)
    return roll, pitch
