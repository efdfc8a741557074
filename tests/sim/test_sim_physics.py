"""Unit tests of the vectorised kinematics (sim/physics.py), the clock and the geodetic frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import gps, physics
from sim.clock import Pacer, SimClock

CFG = physics.PhysicsConfig()


def fly(
    state: physics.State, tgt: physics.Targets, lim: physics.Limits, seconds: float
) -> tuple[physics.State, list[physics.State]]:
    trace = []
    for _ in range(round(seconds / CFG.dt_s)):
        state = physics.step(state, tgt, lim, CFG)
        trace.append(state)
    return state, trace


def airborne(n: int, alt_m: float = 10.0) -> tuple[physics.State, physics.Targets, physics.Limits]:
    st = physics.initial_state(np.array([[0.0, 5.0 * i, -alt_m] for i in range(n)]))
    lim = physics.Limits.uniform(n)
    tgt = physics.Targets.idle(st, lim)
    tgt.motors_on[:] = True
    return st, tgt, lim


def test_velocity_tracking_has_a_first_order_lag_and_the_accel_limit() -> None:
    st, tgt, lim = airborne(1)
    tgt.vel_ned_m_s[0] = [0.5, 0.0, 0.0]  # small step: lag-limited, not accel-limited
    st, trace = fly(st, tgt, lim, 3.0)
    v_at_tau = trace[round(CFG.velocity_lag_s / CFG.dt_s) - 1].vel_ned_m_s[0, 0]
    assert v_at_tau == pytest.approx(0.5 * (1 - math.exp(-1)), rel=0.05)
    assert st.vel_ned_m_s[0, 0] == pytest.approx(0.5, abs=1e-3)
    # a big step is acceleration-limited (WPNAV_ACCEL 2.5 m/s/s default here)
    st, tgt, lim = airborne(1)
    tgt.vel_ned_m_s[0] = [8.0, 0.0, 0.0]
    _, trace = fly(st, tgt, lim, 1.0)
    assert trace[-1].vel_ned_m_s[0, 0] == pytest.approx(2.5, abs=0.05)
    acc = np.array([s.acc_ned_m_s2[0, 0] for s in trace])
    assert acc.max() <= 2.5 + 1e-9


def test_speed_climb_and_descent_limits_per_vehicle() -> None:
    st, tgt, lim = airborne(3, alt_m=50.0)
    lim.speed_xy_m_s[:] = [3.0, 6.0, 12.0]
    tgt.vel_ned_m_s[:] = [20.0, 20.0, 0.0]  # asks for 28 m/s horizontally
    tgt.speed_xy_m_s[:] = 100.0  # no manoeuvre limit: the vehicle limit applies
    st, _ = fly(st, tgt, lim, 10.0)
    speeds = np.hypot(st.vel_ned_m_s[:, 0], st.vel_ned_m_s[:, 1])
    assert speeds == pytest.approx([3.0, 6.0, 12.0], abs=1e-6)
    # straight lines: the direction is kept when the norm is limited
    assert st.vel_ned_m_s[:, 0] == pytest.approx(st.vel_ned_m_s[:, 1])
    st, tgt, lim = airborne(2, alt_m=50.0)
    tgt.vel_ned_m_s[:] = [[0, 0, -10.0], [0, 0, 10.0]]
    st, _ = fly(st, tgt, lim, 5.0)
    assert st.vel_ned_m_s[:, 2] == pytest.approx([-2.5, 1.5])  # climb 2.5, descend 1.5


def test_position_target_is_reached_without_overshoot() -> None:
    st, tgt, lim = airborne(1)
    tgt.pos_ned_m[0] = [30.0, -20.0, -15.0]
    tgt.pos_mask[0] = True
    st, trace = fly(st, tgt, lim, 40.0)
    assert st.pos_ned_m[0] == pytest.approx([30.0, -20.0, -15.0], abs=0.05)
    north = np.array([s.pos_ned_m[0, 0] for s in trace])
    assert north.max() <= 30.0 + 0.3  # sqrt shaping decelerates in time
    # straight line: east/north ratio constant on the way
    mid = trace[len(trace) // 8].pos_ned_m[0]
    assert mid[1] / mid[0] == pytest.approx(-20.0 / 30.0, rel=0.02)


def test_ground_contact_and_free_fall_with_motors_off() -> None:
    st, tgt, lim = airborne(2, alt_m=20.0)
    tgt.motors_on[1] = False
    tgt.vel_ned_m_s[0] = [0.0, 0.0, 1.0]
    st, _ = fly(st, tgt, lim, 3.0)
    # vehicle 1 fell ~ g t^2 / 2 = 44 m, so it sits on the ground
    assert st.pos_ned_m[1, 2] == pytest.approx(0.0)
    assert st.vel_ned_m_s[1] == pytest.approx([0.0, 0.0, 0.0])
    assert st.pos_ned_m[0, 2] < 0  # vehicle 0 descends at 1 m/s, still airborne
    st, _ = fly(st, tgt, lim, 20.0)
    assert st.pos_ned_m[0, 2] == pytest.approx(0.0)  # landed, not below ground
    assert st.on_ground(CFG).all()


def test_yaw_rate_limit_and_wrap() -> None:
    st, tgt, lim = airborne(1)
    st = physics.State(
        st.pos_ned_m, st.vel_ned_m_s, st.acc_ned_m_s2, np.array([3.0]), st.yaw_rate_rad_s
    )
    tgt.yaw_rad[0] = -3.0  # shortest way is through +-pi: 0.28 rad
    st, trace = fly(st, tgt, lim, 3.0)
    assert st.yaw_rad[0] == pytest.approx(-3.0, abs=1e-3)
    assert all(s.yaw_rate_rad_s[0] >= 0 for s in trace)  # turned the short way
    lim.yaw_rate_rad_s[0] = math.radians(30)
    tgt.yaw_rad[0] = 0.0
    st, trace = fly(st, tgt, lim, 1.0)
    assert max(abs(s.yaw_rate_rad_s[0]) for s in trace) == pytest.approx(math.radians(30))


def test_attitude_follows_acceleration() -> None:
    st, tgt, lim = airborne(1)
    tgt.vel_ned_m_s[0] = [5.0, 0.0, 0.0]
    st, _ = fly(st, tgt, lim, 0.5)
    roll, pitch = physics.attitude_rad(st)
    assert pitch[0] < -0.1  # nose down to accelerate forward (north, yaw 0)
    assert abs(roll[0]) < 1e-6


def test_clock_and_pacer() -> None:
    clock = SimClock(dt_s=0.01, speedup=10.0)
    clock.advance(150)
    assert clock.now_s == pytest.approx(1.5)
    assert clock.time_boot_ms == 1500
    pacer = Pacer(clock, wall_start_s=100.0)
    assert pacer.steps_due(100.01) == 10  # 0.01 s wall = 0.1 s simulated at 10x
    with pytest.raises(ValueError, match="speedup"):
        SimClock(speedup=0)


def test_geodetic_round_trip_and_scale() -> None:
    geo = gps.GeoFrame(47.397742, 8.545594, 488.0)
    ned = np.array([[100.0, -50.0, -20.0], [0.0, 0.0, 0.0]])
    lat, lon, alt = geo.to_geodetic(ned)
    back = geo.to_ned(lat, lon, alt)
    assert back == pytest.approx(ned, abs=1e-6)
    assert alt[0] == pytest.approx(508.0)
    # one degree of latitude is about 111.2 km at 47 deg
    assert (lat[0] - 47.397742) * 1e5 == pytest.approx(100.0 / 1.112, rel=0.01)


def test_gps_noise_is_correlated_with_the_configured_sigma() -> None:
    cfg = gps.GpsNoiseConfig(sigma_m=2.0, tau_s=5.0)
    rng = np.random.default_rng(1)
    err = gps.initial_noise(400, cfg, rng)
    samples = []
    for _ in range(200):
        err = gps.noise_step(err, cfg, 0.05, rng)
        samples.append(err.copy())
    arr = np.array(samples)
    assert arr[:, :, 0].std() == pytest.approx(2.0, rel=0.1)
    assert arr[:, :, 2].std() == pytest.approx(3.0, rel=0.1)
    step = np.diff(arr[:, :, 0], axis=0).std()
    assert step < 0.5  # consecutive samples close: correlated, not white
    assert (gps.noise_step(err, gps.GpsNoiseConfig(), 0.05, rng) == 0).all()
