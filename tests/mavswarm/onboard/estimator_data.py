"""Synthetic data for the estimator's tests: a vehicle track with the stub's GPS error model,
the filter run over it, and random filter states (shared by ``test_estimator.py`` and
``test_range_fusion.py``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavswarm.onboard import estimator as est

SIGMA_H = 1.5
SIGMA_V = 2.25
TAU_S = 5.0
DT_S = 0.1


@dataclass
class Track:
    t_s: np.ndarray
    truth: np.ndarray  # (T, 3)
    fix: np.ndarray  # (T, 3) truth + Gauss-Markov error
    vel: np.ndarray  # (T, 3) truth velocity + white noise


def synthetic(seed: int, duration_s: float, vel_noise_m_s: float = 0.1) -> Track:
    """A vehicle changing velocity every 5 s (|a| <= 3 m/s^2), with the stub's GPS error
    model (first-order Gauss-Markov, tau 5 s, 1.5 m horizontal / 2.25 m vertical)."""
    rng = np.random.default_rng(seed)
    n = int(duration_s / DT_S)
    a = np.exp(-DT_S / TAU_S)
    sig = np.array([SIGMA_H, SIGMA_H, SIGMA_V])
    b = rng.standard_normal(3) * sig
    p, v, tgt = np.zeros(3), np.zeros(3), np.zeros(3)
    out = np.zeros((4, n, 3))
    for k in range(n):
        if k % 50 == 0:
            tgt = rng.uniform(-3.0, 3.0, 3) * np.array([1.0, 1.0, 0.3])
        v = v + np.clip(tgt - v, -3.0 * DT_S, 3.0 * DT_S)
        p = p + v * DT_S
        b = a * b + rng.standard_normal(3) * sig * np.sqrt(1 - a * a)
        out[0, k], out[1, k], out[2, k] = p, p + b, v + rng.standard_normal(3) * vel_noise_m_s
    return Track(np.arange(n) * DT_S, out[0], out[1], out[2])


def run(tr: Track, cfg: est.EstimatorConfig) -> tuple[np.ndarray, list[est.EstimatorState]]:
    s = est.init(tr.t_s[0], tr.fix[0], tr.vel[0], cfg, h_acc_m=SIGMA_H, v_acc_m=SIGMA_V)
    states = [s]
    for k in range(1, len(tr.t_s)):
        s = est.predict(s, tr.t_s[k], cfg)
        s, _ = est.update_position(s, tr.fix[k], SIGMA_H, SIGMA_V, cfg)
        s, _ = est.update_velocity(s, tr.vel[k], 0.1, cfg)
        states.append(s)
    return np.array([est.position_ned_m(x) for x in states]), states


def h_rms(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1))))


def random_state(rng: np.random.Generator) -> est.EstimatorState:
    """A filter after a random history: a random SPD covariance of a realistic scale."""
    a = rng.normal(0.0, 1.0, (9, 9))
    P = a @ a.T * rng.uniform(0.01, 2.0) + 1e-3 * np.eye(9)
    return est.EstimatorState(
        rng.uniform(0, 100),
        rng.normal(0.0, 3.0, 9),
        P,
        rng.uniform(0.5, 3.0, 3),
        int(rng.integers(0, 3)),
    )
