"""The per-axis GPS + velocity filter equals the 9-state estimator without range rows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavswarm.onboard import axis_filter as af
from mavswarm.onboard import estimator as est

CFG = est.EstimatorConfig()


def _close(a: af.AxisState, b: est.EstimatorState, tol: float = 1e-9) -> None:
    full = af.to_state(a)
    assert full.t_s == b.t_s
    assert full.rejections == b.rejections
    np.testing.assert_allclose(full.x, b.x, atol=tol, rtol=0)
    np.testing.assert_allclose(full.P, b.P, atol=tol, rtol=0)
    np.testing.assert_allclose(full.bias_sigma_m, b.bias_sigma_m, atol=0, rtol=0)
    assert math.isclose(af.position_sigma_m(a), est.position_sigma_m(b), abs_tol=tol)
    np.testing.assert_allclose(af.position_ned_m(a), est.position_ned_m(b), atol=tol, rtol=0)


@pytest.mark.parametrize("seed", range(6))
def test_random_sequences_match_the_9_state_filter(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p0, v0 = rng.normal(0, 20, 3), rng.normal(0, 2, 3)
    h0 = float(rng.uniform(0.3, 3))
    s9 = est.init(1.0, p0, v0, CFG, h_acc_m=h0, v_acc_m=1.5 * h0)
    sa = af.init(1.0, p0.tolist(), v0.tolist(), CFG, h_acc_m=h0, v_acc_m=1.5 * h0)
    _close(sa, s9)
    t = 1.0
    truth = p0.copy()
    rejected = 0
    for k in range(300):
        t += float(rng.choice([0.1, 0.1, 0.2, 0.033, 0.0]))
        truth += v0 * 0.1
        s9, sa = est.predict(s9, t, CFG), af.predict(sa, t, CFG)
        h = float(rng.uniform(0.3, 3.0))
        vacc = float(rng.uniform(0.3, 4.0))
        # now and then a wild fix, to exercise the gate and the lock-out reset
        wild = rng.random() < 0.08
        z = truth + rng.normal(0, 50.0 if wild else h, 3)
        s9, ok9 = est.update_position(s9, z, h, vacc, CFG)
        sa, oka = af.update_position(sa, z.tolist(), h, vacc, CFG)
        assert ok9 == oka
        rejected += not ok9
        vel = v0 + rng.normal(0, 0.2, 3) + (rng.normal(0, 30, 3) if rng.random() < 0.05 else 0)
        acc = float(rng.uniform(0.05, 0.5)) if k % 7 else math.nan
        s9, ok9 = est.update_velocity(s9, vel, acc, CFG)
        sa, oka = af.update_velocity(sa, vel.tolist(), acc, CFG)
        assert ok9 == oka
        if k % 11 == 0:
            g = float(truth[2] + rng.normal(0, 0.5 if k % 3 else 20.0))
            s9, ok9 = est.update_landed(s9, g, CFG)
            sa, oka = af.update_landed(sa, g, CFG)
            assert ok9 == oka
        if k % 5 == 2:
            zh = float(truth[2] + rng.normal(0, 0.3 if k % 4 else 10.0))
            s9, ok9 = est.update_height(s9, zh, CFG)
            sa, oka = af.update_height(sa, zh, CFG)
            assert ok9 == oka
        _close(sa, s9, tol=1e-7)
    assert rejected > 0  # the gate was exercised


def test_bad_input_is_refused_like_the_estimator() -> None:
    s = af.init(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], CFG)
    with pytest.raises(ValueError, match="pos_ned_m"):
        af.update_position(s, [0.0, math.nan, 0.0], 1.0, 1.0, CFG)
    with pytest.raises(ValueError, match="vel_ned_m_s"):
        af.update_velocity(s, [0.0, 0.0], 0.1, CFG)
    with pytest.raises(ValueError, match="ground_down_m"):
        af.update_landed(s, math.inf, CFG)
    assert af.update_height(s, math.nan, CFG) == (s, False)
    assert af.predict(s, -1.0, CFG) is s


def test_a_persistent_jump_resets_the_filter_between_velocity_fixes() -> None:
    """The estimator's lock-out rule per axis: velocity fixes between the dropped position
    fixes do not clear their count."""
    s = af.init(0.0, [0.0, 0.0, -10.0], [0.0, 0.0, 0.0], CFG, h_acc_m=1.5, v_acc_m=2.25)
    t = 0.0
    for _ in range(100):
        t += 0.1
        s = af.predict(s, t, CFG)
        s, _ = af.update_position(s, [0.0, 0.0, -10.0], 1.5, 2.25, CFG)
        s, _ = af.update_velocity(s, [0.0, 0.0, 0.0], 0.2, CFG)
    oks = []
    for _ in range(CFG.max_rejections + 2):
        t += 0.1
        s = af.predict(s, t, CFG)
        s, ok = af.update_position(s, [15.0, 0.0, -10.0], 1.5, 2.25, CFG)
        oks.append(ok)
        s, _ = af.update_velocity(s, [0.0, 0.0, 0.0], 0.2, CFG)
    assert oks == [False] * (CFG.max_rejections - 1) + [True] * 3
    assert abs(af.position_ned_m(s)[0] - 15.0) < 0.5
