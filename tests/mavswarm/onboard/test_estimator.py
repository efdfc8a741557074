"""The onboard estimator on synthetic Gauss-Markov GPS data (seeded): it beats the raw fix,
its gate drops an outlier, and its covariance is consistent (NEES)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update
from scipy.stats import chi2

from mavswarm.onboard import estimator as est
from tests.mavswarm.onboard.estimator_data import (
    DT_S,
    SIGMA_H,
    SIGMA_V,
    Track,
    h_rms,
    random_state,
    run,
    synthetic,
)


def test_filter_beats_the_raw_fix_by_a_margin() -> None:
    cfg = est.EstimatorConfig()
    raw, filt = [], []
    for seed in range(3):
        tr = synthetic(seed, 120.0)
        pos, _ = run(tr, cfg)
        raw.append(tr.fix - tr.truth)
        filt.append(pos - tr.truth)
    ratio = h_rms(np.vstack(filt)) / h_rms(np.vstack(raw))
    # measured 0.41 over 120 s (the bias is averaged over ~24 correlation times); a filter
    # without the bias state stays near 0.7
    assert ratio < 0.5, ratio


def test_gate_drops_an_injected_outlier() -> None:
    cfg = est.EstimatorConfig()
    tr = synthetic(7, 30.0)
    _, states = run(tr, cfg)
    s = est.predict(states[-1], tr.t_s[-1] + DT_S, cfg)
    before = est.position_ned_m(s)
    jump = tr.fix[-1] + np.array([25.0, -10.0, 0.0])
    s2, ok = est.update_position(s, jump, SIGMA_H, SIGMA_V, cfg)
    assert not ok
    assert np.allclose(est.position_ned_m(s2), before)
    assert s2.rejections == 1
    # an ordinary fix is still accepted afterwards
    _, ok = est.update_position(s2, tr.fix[-1] + tr.vel[-1] * DT_S, SIGMA_H, SIGMA_V, cfg)
    assert ok


def test_a_filter_locked_out_by_its_gate_resets_on_the_fixes() -> None:
    cfg = est.EstimatorConfig(max_rejections=3)
    s = est.init(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], cfg)
    moved = np.array([100.0, 0.0, 0.0])  # e.g. a wrong initial fix, then the true ones
    oks = []
    for k in range(1, 4):
        s = est.predict(s, 0.1 * k, cfg)
        s, ok = est.update_position(s, moved, SIGMA_H, SIGMA_V, cfg)
        oks.append(ok)
    assert oks == [False, False, True]
    assert np.allclose(est.position_ned_m(s), moved)


def test_a_persistent_jump_of_the_fix_resets_the_filter_between_velocity_fixes() -> None:
    """As the loop fuses them, a velocity fix between two position fixes: a fix that jumped
    for good (an autopilot's EKF resetting its position) is dropped ``max_rejections - 1``
    times and then taken, and a rejected velocity fix does not count towards the reset."""
    cfg = est.EstimatorConfig()
    s = est.init(0.0, [0.0, 0.0, -10.0], [0.0, 0.0, 0.0], cfg, h_acc_m=SIGMA_H, v_acc_m=SIGMA_V)
    t = 0.0
    for _ in range(100):  # settle at the first place
        t += DT_S
        s = est.predict(s, t, cfg)
        s, _ = est.update_position(s, [0.0, 0.0, -10.0], SIGMA_H, SIGMA_V, cfg)
        s, _ = est.update_velocity(s, [0.0, 0.0, 0.0], 0.2, cfg)
    moved = np.array([15.0, 0.0, -10.0])
    oks = []
    for k in range(cfg.max_rejections + 3):
        t += DT_S
        s = est.predict(s, t, cfg)
        s, ok = est.update_position(s, moved, SIGMA_H, SIGMA_V, cfg)
        oks.append(ok)
        # a wild velocity fix once: dropped, and neither counted nor clearing the count
        s, vok = est.update_velocity(s, [0.0, 40.0 if k == 2 else 0.0, 0.0], 0.2, cfg)
        assert vok == (k != 2)
    n = cfg.max_rejections
    assert oks == [False] * (n - 1) + [True] * 4
    assert np.allclose(est.position_ned_m(s), moved, atol=0.5)
    assert s.rejections == 0


def test_covariance_is_consistent_nees() -> None:
    """Average position NEES over independent runs inside the two-sided 99 % chi-square
    interval (Bar-Shalom sec. 5.4), sampled after the start-up transient, 10 s apart (two
    correlation times, so that the samples are about independent)."""
    cfg = est.EstimatorConfig()
    runs = 16
    nees = []
    for seed in range(100, 100 + runs):
        tr = synthetic(seed, 20.5)
        pos, states = run(tr, cfg)
        for k in (100, 200):
            e = pos[k] - tr.truth[k]
            nees.append(float(e @ np.linalg.solve(states[k].P[0:3, 0:3], e)))
    n = len(nees)
    lo, hi = chi2.ppf([0.005, 0.995], 3 * n) / n
    assert lo <= np.mean(nees) <= hi, (np.mean(nees), lo, hi)


def test_time_never_steps_back_and_bad_input_is_refused() -> None:
    cfg = est.EstimatorConfig()
    s = est.init(10.0, [1.0, 2.0, -3.0], [0.5, 0.0, 0.0], cfg)
    assert est.predict(s, 9.5, cfg) is s  # a late message is fused at the state's time
    s1 = est.predict(s, 11.0, cfg)
    assert s1.t_s == 11.0
    assert est.position_ned_m(s1)[0] == pytest.approx(1.5)
    with pytest.raises(ValueError, match="pos_ned_m"):
        est.update_position(s1, [np.nan, 0.0, 0.0], 1.0, 1.0, cfg)
    with pytest.raises(ValueError, match="vel_ned_m_s"):
        est.init(0.0, [0, 0, 0], [1.0, 2.0], cfg)
    with pytest.raises(ValueError, match="gps_bias_tau_s"):
        est.EstimatorConfig(gps_bias_tau_s=0.0)


def test_reported_accuracy_sets_the_bias_and_is_floored() -> None:
    cfg = est.EstimatorConfig(pos_sigma_floor_m=0.5)
    s = est.init(0.0, [0, 0, 0], [0, 0, 0], cfg, h_acc_m=0.1, v_acc_m=3.0)
    assert np.allclose(s.bias_sigma_m, [0.5, 0.5, 3.0])
    assert est.position_sigma_m(s) == pytest.approx(np.sqrt(2 * (0.25 + 0.05**2)))


def _down_errors(
    tr: Track,
    cfg: est.EstimatorConfig,
    extra: Callable[[int, est.EstimatorState], est.EstimatorState] | None = None,
) -> tuple[list[float], est.EstimatorState]:
    """The GPS + velocity filter over ``tr``, with ``extra(k, s)`` after each step's
    updates; its down errors against the truth from step 1 on, and the last state."""
    s = est.init(0.0, tr.fix[0], tr.vel[0], cfg, h_acc_m=SIGMA_H, v_acc_m=SIGMA_V)
    e = []
    for k in range(1, len(tr.t_s)):
        s = est.predict(s, tr.t_s[k], cfg)
        s, _ = est.update_position(s, tr.fix[k], SIGMA_H, SIGMA_V, cfg)
        s, _ = est.update_velocity(s, tr.vel[k], 0.1, cfg)
        if extra is not None:
            s = extra(k, s)
        e.append(float(est.position_ned_m(s)[2] - tr.truth[k, 2]))
    return e, s


def _rms(e: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def test_landed_at_home_fixes_the_height_and_it_carries_into_the_flight() -> None:
    cfg = est.EstimatorConfig()
    tr = synthetic(11, 40.0)
    tr.truth[:, 2] -= tr.truth[0, 2]  # the ground is at down = 0
    ground_k = 30  # the first 3 s: the true height is known (as on the ground at home)

    def on_ground(k: int, s: est.EstimatorState) -> est.EstimatorState:
        if k < ground_k:
            s, ok = est.update_landed(s, float(tr.truth[k, 2]), cfg)
            assert ok
        return s

    plain, _ = _down_errors(tr, cfg)
    landed, s = _down_errors(tr, cfg, on_ground)
    assert _rms(landed[ground_k:]) < 0.5 * _rms(plain[ground_k:])
    # a vehicle that is not on the ground it is said to be on is refused
    s, ok = est.update_landed(s, float(s.x[2]) + 50.0, cfg)
    assert not ok


def test_a_barometric_height_holds_the_vertical_error_down_in_flight() -> None:
    """Without a height measurement the vertical estimate rests on the GPS's vertical error
    (2.25 m sigma, correlated over seconds) and the integrated velocity; a barometric height
    with a few decimetres of noise keeps it well below that."""
    cfg = est.EstimatorConfig()
    rng = np.random.default_rng(5)
    tr = synthetic(12, 60.0)

    def baro(k: int, s: est.EstimatorState) -> est.EstimatorState:
        s, _ = est.update_height(s, float(tr.truth[k, 2] + rng.normal(0.0, cfg.baro_sigma_m)), cfg)
        return s

    plain, _ = _down_errors(tr, cfg)
    fused, s = _down_errors(tr, cfg, baro)
    errs = {False: _rms(plain[50:]), True: _rms(fused[50:])}
    assert errs[True] < 0.4 * errs[False], errs
    assert errs[True] < 0.2  # the barometer's noise, averaged
    assert math.sqrt(float(s.P[2, 2])) < cfg.baro_sigma_m
    # a jump of the barometer is not followed, nor a value that is no number
    s2, ok = est.update_height(s, float(s.x[2]) + 5.0, cfg)
    assert not ok
    assert s2.x is s.x
    s2, ok = est.update_height(s, math.nan, cfg)
    assert not ok
    assert np.array_equal(s2.x, s.x)


@pytest.mark.parametrize("which", ["position", "velocity"])
def test_closed_form_update_equals_filterpy_on_random_inputs(which: str) -> None:
    """The per-tick position and velocity updates (closed form, selection H) against the
    reference: the same gate and filterpy's ``update`` in Joseph form."""
    cfg = est.EstimatorConfig()
    rng = np.random.default_rng(5)
    H = est.H_POS if which == "position" else est.H_VEL
    accepted = rejected = 0
    for _ in range(300):
        s = random_state(rng)
        z = H @ s.x + rng.normal(0.0, rng.choice([0.1, 1.0, 10.0, 30.0]), 3)
        r_var = float(rng.uniform(1e-4, 1.0))
        ref, ok_ref, nis_ref = est._gated_update(s, z, r_var * np.eye(3), H, cfg)
        fast, ok, nis = est._gated_update_sel(s, z, r_var, H, cfg)
        assert ok == ok_ref
        assert nis == pytest.approx(nis_ref, rel=1e-9)
        assert fast.rejections == ref.rejections
        scale = float(np.abs(s.P).max())
        np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9 * max(1.0, scale))
        np.testing.assert_allclose(fast.P, ref.P, rtol=0, atol=1e-9 * scale)
        np.testing.assert_array_equal(fast.P, fast.P.T)
        accepted += ok
        rejected += not ok
    assert accepted > 50  # both branches are exercised
    assert rejected > 20


def test_down_updates_equal_filterpy_on_random_inputs() -> None:
    """The landed and barometric rows (closed form, ``H = e_2``) against the gate and
    filterpy's ``update`` in Joseph form."""
    cfg = est.EstimatorConfig()
    rng = np.random.default_rng(6)
    H = np.zeros((1, 9))
    H[0, 2] = 1.0
    accepted = rejected = 0
    for k in range(300):
        s = random_state(rng)
        z = float(s.x[2] + rng.normal(0.0, rng.choice([0.1, 1.0, 10.0])))
        baro = k % 2 == 0
        sigma, gate = (
            (cfg.baro_sigma_m, cfg.range_gate_chi2) if baro else (cfg.landed_sigma_m, cfg.gate_chi2)
        )
        S = float(s.P[2, 2]) + sigma**2
        ok_ref = (z - float(s.x[2])) ** 2 / S <= gate
        fast, ok = est.update_height(s, z, cfg) if baro else est.update_landed(s, z, cfg)
        assert ok == ok_ref
        if ok:
            x_ref, P_ref = kf_update(s.x, s.P, np.array([z]), np.array([[sigma**2]]), H)
        else:
            x_ref, P_ref = s.x, s.P
        scale = float(np.abs(s.P).max())
        np.testing.assert_allclose(fast.x, x_ref, rtol=0, atol=1e-9 * max(1.0, scale))
        np.testing.assert_allclose(fast.P, P_ref, rtol=0, atol=1e-9 * scale)
        np.testing.assert_array_equal(fast.P, fast.P.T)
        assert fast.rejections == s.rejections
        accepted += ok
        rejected += not ok
    assert accepted > 50
    assert rejected > 20


def test_fast_filter_run_equals_the_filterpy_run(monkeypatch: pytest.MonkeyPatch) -> None:
    """A whole noisy run (predict, position, velocity, landed, ranges) through the public
    functions, with the closed-form updates and with filterpy's update everywhere."""
    cfg = est.EstimatorConfig()

    def run() -> list[np.ndarray]:
        rng = np.random.default_rng(9)
        s = est.init(0.0, [0.0, 0.0, -10.0], np.zeros(3), cfg, h_acc_m=1.5, v_acc_m=2.0)
        out = []
        for k in range(200):
            t = 0.1 * (k + 1)
            truth = np.array([2.0 * t, 0.5 * t, -10.0])
            s = est.predict(s, t, cfg)
            s, _ = est.update_position(s, truth + rng.normal(0, 1.5, 3), 1.5, 2.0, cfg)
            s, _ = est.update_velocity(
                s, np.array([2.0, 0.5, 0.0]) + rng.normal(0, 0.1, 3), 0.2, cfg
            )
            out.append(np.concatenate([s.x, s.P.ravel()]))
        return out

    fast = run()

    def reference(
        s: est.EstimatorState,
        z: np.ndarray,
        r: float,
        H: np.ndarray,
        c: est.EstimatorConfig,
        sb: np.ndarray | None = None,
    ) -> tuple[est.EstimatorState, bool, float]:
        s = s if sb is None else replace(s, bias_sigma_m=sb)
        return est._gated_update(s, z, r * np.eye(3), H, c)

    monkeypatch.setattr(est, "_gated_update_sel", reference)
    ref = run()
    np.testing.assert_allclose(np.array(fast), np.array(ref), rtol=1e-8, atol=1e-10)


def test_predict_equals_filterpy_predict_bit_for_bit() -> None:
    """The predict step written out against filterpy's ``predict`` with the same F, Q."""
    cfg = est.EstimatorConfig()
    rng = np.random.default_rng(13)
    for _ in range(200):
        s = random_state(rng)
        dt = float(rng.choice([0.05, 0.1, 0.2, rng.uniform(0.01, 1.0)]))
        out = est.predict(s, s.t_s + dt, cfg)
        F, Q = est.transition(out.t_s - s.t_s, cfg, s.bias_sigma_m)
        x_ref, P_ref = kf_predict(s.x, s.P, F=F, Q=Q)
        np.testing.assert_array_equal(out.x, x_ref)
        np.testing.assert_array_equal(out.P, P_ref)
        assert out.rejections == s.rejections
        assert out.bias_sigma_m is s.bias_sigma_m
