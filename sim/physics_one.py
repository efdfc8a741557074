"""The physics step of :mod:`sim.physics` for a swarm of one vehicle, in Python floats.

For one vehicle numpy's per-call overhead (about 70 array operations per step) costs several
times the arithmetic; this is the same law, operation for operation, on scalars, and gives
the same bits: ``+ - * /`` and ``sqrt`` are IEEE-exact in both, :func:`numpy.hypot` is called
on the scalars (Python's :func:`math.hypot` rounds differently in rare cases), the minimum and
maximum propagate NaN as :func:`numpy.minimum` / :func:`numpy.maximum` do, and the remainder is
Python's, which :func:`numpy.remainder` follows. ``tests/sim/test_sim_physics_one.py`` holds
the two to equality on random states.

The law itself and its references are documented in :mod:`sim.physics`.
"""

from __future__ import annotations

import math

import numpy as np

from sim.physics import GRAVITY_M_S2, Limits, PhysicsConfig, State, Targets

_hypot = np.hypot
_TWO_PI = 2.0 * np.pi
_PI = float(np.pi)


def _max(a: float, b: float) -> float:
    """``numpy.maximum`` on two floats (NaN if either is NaN)."""
    return a if a >= b or a != a else b


def _min(a: float, b: float) -> float:
    """``numpy.minimum`` on two floats (NaN if either is NaN)."""
    return a if a <= b or a != a else b


def _shape(err: float, gain: float, accel: float) -> float:
    """:func:`sim.physics._sqrt_shape` of one value."""
    acc = _max(accel, 1e-6)
    lin_dist = acc / (gain * gain)
    mag = abs(err)
    far = math.sqrt(_max(2.0 * acc * (mag - 0.5 * lin_dist), 0.0))
    return math.copysign(gain * mag if mag <= lin_dist else far, err)


def _wrap_pi(a: float) -> float:
    return (a + _PI) % _TWO_PI - _PI


def step_one(state: State, tgt: Targets, lim: Limits, cfg: PhysicsConfig) -> State:
    """:func:`sim.physics.step` for ``state.n == 1``."""
    (px, py, pz), (vx, vy, vz) = state.pos_ned_m[0].tolist(), state.vel_ned_m_s[0].tolist()
    (tx, ty, tz), (fx, fy, fz) = tgt.pos_ned_m[0].tolist(), tgt.vel_ned_m_s[0].tolist()
    mx, my, mz = tgt.pos_mask[0].tolist()
    lag, gain, dt = cfg.velocity_lag_s, cfg.position_gain_1_s, cfg.dt_s
    acc_xy, acc_z = lim.accel_xy_m_s2.item(0), lim.accel_z_m_s2.item(0)
    # velocity_command
    ex, ey, ez = tx - (px + vx * lag), ty - (py + vy * lag), tz - (pz + vz * lag)
    mask_xy = mx and my
    dist = float(_hypot(ex, ey))
    shaped_xy, shaped_z = _shape(dist, gain, acc_xy), _shape(ez, gain, acc_z)
    cx, cy, cz = fx, fy, fz
    if mask_xy:
        k = shaped_xy / _max(dist, 1e-9)
        cx, cy = ex * k + fx, ey * k + fy
    elif mx or my:  # a single masked horizontal axis: per-axis law
        if mx:
            cx = _shape(ex, gain, acc_xy) + fx
        if my:
            cy = _shape(ey, gain, acc_xy) + fy
    cz = cz + (shaped_z if mz else 0.0)
    vmax = _min(tgt.speed_xy_m_s.item(0), lim.speed_xy_m_s.item(0))
    norm = float(_hypot(cx, cy))
    scale = vmax / _max(norm, 1e-9) if norm > vmax else 1.0
    cx, cy = cx * scale, cy * scale
    dn = _min(tgt.speed_dn_m_s.item(0), lim.speed_dn_m_s.item(0))
    up = _min(tgt.speed_up_m_s.item(0), lim.speed_up_m_s.item(0))
    cz = _max(_min(cz, dn), -up)
    # step
    ax, ay, az = (cx - vx) / lag, (cy - vy) / lag, (cz - vz) / lag
    a_xy = float(_hypot(ax, ay))
    s = acc_xy / _max(a_xy, 1e-9) if a_xy > acc_xy else 1.0
    ax, ay = ax * s, ay * s
    az = _max(_min(az, acc_z), -acc_z)
    off = not tgt.motors_on.item(0)
    if off:
        ax, ay, az = -cfg.horizontal_drag_1_s * vx, -cfg.horizontal_drag_1_s * vy, GRAVITY_M_S2
    nvx, nvy, nvz = vx + ax * dt, vy + ay * dt, vz + az * dt
    npx, npy, npz = px + nvx * dt, py + nvy * dt, pz + nvz * dt
    ground = npz >= cfg.ground_down_m
    if ground:
        npz = cfg.ground_down_m
        nvz = _min(nvz, 0.0)
        if off or cz >= 0.0:
            nvx = nvy = 0.0
            npx, npy = px, py
        az = 0.0
    yaw, yaw_max = state.yaw_rad.item(0), lim.yaw_rate_rad_s.item(0)
    if tgt.yaw_rate_mode.item(0):
        rate = tgt.yaw_rate_rad_s.item(0)
    else:
        rate = cfg.yaw_gain_1_s * _wrap_pi(tgt.yaw_rad.item(0) - yaw)
    rate = _max(_min(rate, yaw_max), -yaw_max)
    if off and ground:
        rate = 0.0
    return State(
        pos_ned_m=np.array([[npx, npy, npz]]),
        vel_ned_m_s=np.array([[nvx, nvy, nvz]]),
        acc_ned_m_s2=np.array([[ax, ay, az]]),
        yaw_rad=np.array([_wrap_pi(yaw + rate * dt)]),
        yaw_rate_rad_s=np.array([rate]),
    )
