"""One position message's fusion: both filters on the same fixes, the outcomes the loop
counts, and the integrity bound and reset."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mavswarm.onboard import axis_filter as af
from mavswarm.onboard import estimator as est
from mavswarm.onboard import fusion
from mavswarm.onboard.loop_types import LoopConfig

CFG = LoopConfig().estimator


def fixes(n: int, seed: int = 0) -> list[fusion.Fix]:
    """A vehicle flying north at 2 m/s, fixes at 10 Hz with 1.5 m of white noise."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = 10.0 + 0.1 * k
        truth = np.array([2.0 * (t - 10.0), 5.0, -10.0])
        out.append(
            fusion.Fix.of(
                t, truth + rng.normal(0.0, 1.5, 3), np.array([2.0, 0.0, 0.0]), 1.5, 2.2, 0.3
            )
        )
    return out


def test_unknown_accuracies_take_the_defaults() -> None:
    f = fusion.Fix.of(1.0, np.zeros(3), np.zeros(3), math.nan, math.nan, math.nan)
    assert (f.h_acc_m, f.v_acc_m, f.vel_acc_m_s) == (2.0, 3.0, 0.3)
    f = fusion.Fix.of(1.0, np.zeros(3), np.zeros(3), 0.8, math.nan, 0.1)
    assert (f.h_acc_m, f.v_acc_m, f.vel_acc_m_s) == pytest.approx((0.8, 1.2, 0.1))


def test_both_filters_follow_the_fixes_and_agree_without_range_rows() -> None:
    main, gps = None, None
    for f in fixes(80):
        fused = fusion.fuse_fix(main, f, CFG)
        assert fused.baro_fused is None
        main = fused.state
        gps = fusion.fuse_gps(gps, f, CFG)
    assert main is not None
    assert gps is not None
    assert main.t_s == gps.t_s == pytest.approx(17.9)
    np.testing.assert_allclose(est.position_ned_m(main), af.position_ned_m(gps), atol=1e-6)
    assert abs(float(est.position_ned_m(main)[0]) - 15.8) < 1.5
    # the bound: consistent filters, d well under a sigma
    check = fusion.check_integrity(main, gps, reset_k=4.0)
    assert not check.reset
    assert check.state is main
    assert check.sigma_m == 0.0


def test_a_reboot_restarts_the_filter_from_the_fix() -> None:
    state = None
    for f in fixes(5):
        state = fusion.fuse_fix(state, f, CFG).state
    assert state is not None
    assert state.t_s == pytest.approx(10.4)
    back = fusion.Fix.of(1.0, np.array([3.0, 4.0, -2.0]), np.zeros(3), 1.0, 1.5, 0.3)
    fused = fusion.fuse_fix(state, back, CFG)  # 10.4 s -> 1.0 s: the vehicle rebooted
    assert fused.state.t_s == 1.0
    np.testing.assert_allclose(est.position_ned_m(fused.state), [3.0, 4.0, -2.0])
    late = fusion.fuse_fix(state, fixes(6)[5], CFG)  # the next fix in order: no restart
    assert late.state.t_s == pytest.approx(10.5)
    assert math.dist(est.position_ned_m(late.state).tolist(), [1.0, 5.0, -10.0]) < 4.0


def test_the_ground_s_height_comes_before_the_barometer() -> None:
    state = fusion.fuse_fix(None, fixes(1)[0], CFG).state
    nxt = fixes(2)[1]
    on_ground = fusion.fuse_fix(state, nxt, CFG, ground_down_m=-10.0, baro_m=3.0)
    assert on_ground.baro_fused is None  # the barometer is not offered on the known ground
    in_air = fusion.fuse_fix(state, nxt, CFG, baro_m=float(state.x[2]))
    assert in_air.baro_fused is True
    wild = fusion.fuse_fix(state, nxt, CFG, baro_m=float(state.x[2]) + 500.0)
    assert wild.baro_fused is False  # gated out


def test_an_estimate_pulled_away_is_bounded_then_reset() -> None:
    main, gps = None, None
    for f in fixes(40):
        main = fusion.fuse_fix(main, f, CFG).state
        gps = fusion.fuse_gps(gps, f, CFG)
    assert main is not None
    assert gps is not None
    sg = af.position_sigma_m(gps)
    off = dataclasses.replace(main, x=main.x + np.r_[2.0 * sg, 0.0, np.zeros(7)])
    check = fusion.check_integrity(off, gps, reset_k=4.0)
    assert not check.reset
    d = math.dist(est.position_ned_m(off)[:2].tolist(), af.position_ned_m(gps)[:2])
    assert check.sigma_m == pytest.approx(d - sg)
    far = dataclasses.replace(main, x=main.x + np.r_[5.0 * sg, 0.0, np.zeros(7)])
    check = fusion.check_integrity(far, gps, reset_k=4.0)
    assert check.reset
    assert check.sigma_m == 0.0
    np.testing.assert_allclose(est.position_ned_m(check.state), af.position_ned_m(gps))
