"""The single-vehicle physics step gives the bits of the vectorised one."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from sim import physics
from sim.physics_one import step_one

CFG = physics.PhysicsConfig()


def _same_bits(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> bool:
    """Equal bit for bit (so +0.0 differs from -0.0), any NaN equal to any NaN."""
    nan = np.isnan(a) & np.isnan(b)
    return a.shape == b.shape and bool(np.all((a.view(np.uint64) == b.view(np.uint64)) | nan))


def _random_case(
    rng: np.random.Generator, k: int
) -> tuple[physics.State, physics.Targets, physics.Limits]:
    scale = float(rng.choice([0.01, 1.0, 30.0, 1e4]))
    pos = rng.normal(0.0, scale, (1, 3))
    if k % 4 == 0:
        pos[0, 2] = rng.choice([0.0, 0.005, -0.001])  # on or near the ground
    state = physics.State(
        pos_ned_m=pos,
        vel_ned_m_s=rng.normal(0.0, 3.0, (1, 3)),
        acc_ned_m_s2=np.zeros((1, 3)),
        yaw_rad=rng.uniform(-4.0, 4.0, 1),
        yaw_rate_rad_s=np.zeros(1),
    )
    lim = physics.Limits.uniform(1)
    lim.speed_xy_m_s[:] = rng.uniform(0.5, 15.0)
    lim.accel_xy_m_s2[:] = rng.choice([0.0, 1.0, 2.5, 8.0])
    tgt = physics.Targets.idle(state, lim)
    tgt.pos_ned_m[:] = pos + rng.normal(0.0, scale, (1, 3))
    tgt.pos_mask[:] = rng.random((1, 3)) < 0.7
    tgt.vel_ned_m_s[:] = rng.normal(0.0, 2.0, (1, 3)) * (rng.random() < 0.5)
    tgt.yaw_rad[:] = rng.uniform(-10.0, 10.0)
    tgt.yaw_rate_mode[:] = rng.random() < 0.3
    tgt.yaw_rate_rad_s[:] = rng.normal(0.0, 2.0)
    tgt.motors_on[:] = rng.random() < 0.8
    tgt.speed_up_m_s[:] = rng.uniform(0.1, 3.0)
    if k % 50 == 7:  # values a client might smuggle in
        tgt.pos_ned_m[0, rng.integers(3)] = rng.choice([np.nan, np.inf, -np.inf])
    if k % 50 == 9:
        tgt.yaw_rad[:] = np.nan
    return state, tgt, lim


def test_step_one_equals_the_vectorised_step() -> None:
    rng = np.random.default_rng(11)
    for k in range(600):
        state, tgt, lim = _random_case(rng, k)
        for _ in range(3):  # a few steps from there
            with np.errstate(invalid="ignore"):
                want = physics.step(state, tgt, lim, CFG)
                got = step_one(state, tgt, lim, CFG)
            for name in ("pos_ned_m", "vel_ned_m_s", "acc_ned_m_s2", "yaw_rad", "yaw_rate_rad_s"):
                assert _same_bits(getattr(got, name), getattr(want, name)), (k, name)
            state = want


def test_a_flight_stays_identical() -> None:
    lim = physics.Limits.uniform(1)
    state = physics.initial_state(np.zeros((1, 3)))
    tgt = physics.Targets.idle(state, lim)
    tgt.motors_on[:] = True
    tgt.pos_mask[:] = True
    tgt.pos_ned_m[:] = [[120.0, -40.0, -15.0]]
    tgt.yaw_rad[:] = 2.5
    vec, one = state, state
    for _ in range(1500):
        vec = physics.step(vec, tgt, lim, CFG)
        one = step_one(one, tgt, lim, CFG)
    assert _same_bits(one.pos_ned_m, vec.pos_ned_m)
    assert np.hypot(vec.pos_ned_m[0, 0], vec.pos_ned_m[0, 1]) > 100.0  # it did fly
    assert abs(vec.yaw_rad[0] - 2.5) < 1e-6  # and turn
