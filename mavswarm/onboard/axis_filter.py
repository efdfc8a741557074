"""The estimator's GPS + velocity filter, factored per axis: the loop's integrity check.

:mod:`mavswarm.onboard.estimator` is one 9-state filter (position, velocity, GPS bias, NED).
Without its range rows (which couple north and east) every model it uses is independent per
axis: the process (constant velocity, white acceleration, a Gauss-Markov bias per axis), the
position fix ``z_k = p_k + b_k + w`` with ``R = w^2 I`` and the velocity fix ``z_k = v_k + n``
with ``R = s^2 I``, and the landed and barometric measurements of the down coordinate. A covariance
that starts block-diagonal per axis (as :func:`estimator.init` makes it) stays so, and north
and east, which get the same accuracy (``h_acc``) and the same model, keep the *same* 3x3
block. So the filter is three 3-state Kalman filters sharing two covariances (horizontal,
vertical), and each step is a few dozen float operations instead of 9x9 matrix products:
about a fifth of the cost in the loop, where this filter runs beside the range-aided one on
every position message (``VehicleLoop._check_integrity``).

Everything is the estimator's math restated (Bar-Shalom et al. 2001, sec. 6.2.2 and 5.4, as
cited there): the same gate (the 3-dof NIS is the sum of the axes' when ``S`` is diagonal),
the same lock-out reset, the same landed gate. :func:`to_state` returns the equivalent
:class:`estimator.EstimatorState`; the tests check every step against the 9-state functions.

Pure functions on a frozen :class:`AxisState`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavswarm.onboard import estimator as est

# a symmetric 3x3 covariance as its six distinct entries: (pp, pv, pb, vv, vb, bb) for the
# per-axis state (position, velocity, bias)
Cov = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class AxisState:
    t_s: float
    x: tuple[float, ...]  # (9,) as in EstimatorState: position, velocity, bias (NED)
    P_h: Cov  # north's and east's (identical) block
    P_v: Cov  # down's block
    bias_sigma_m: tuple[float, float]  # stationary bias sigma: horizontal, vertical
    rejections: int = 0


def _floats3(v: Sequence[float], name: str) -> list[float]:
    """3 finite floats (the estimator's ``_vec3`` check, without the array round trip)."""
    try:
        out = [float(a) for a in v]
    except (TypeError, ValueError):
        out = []
    if len(out) != 3 or not all(map(math.isfinite, out)):
        raise ValueError(f"{name} must be 3 finite numbers (NED), got {v!r}")
    return out


def _bias_sigma(
    h_acc_m: float | None, v_acc_m: float | None, cfg: est.EstimatorConfig
) -> tuple[float, float]:
    """:func:`estimator._bias_sigma` on floats: (horizontal, vertical)."""
    h = cfg.gps_bias_sigma_m if h_acc_m is None or not math.isfinite(h_acc_m) else h_acc_m
    if v_acc_m is None or not math.isfinite(v_acc_m):
        v = h * cfg.gps_bias_vertical_factor
    else:
        v = v_acc_m
    floor = cfg.pos_sigma_floor_m
    return float(max(h, floor)), float(max(v, floor))


def _init_cov(sb: float, cfg: est.EstimatorConfig) -> Cov:
    vb = sb * sb
    return (vb + cfg.pos_white_sigma_m**2, 0.0, -vb, cfg.vel_sigma_floor_m_s**2, 0.0, vb)


def init(
    t_s: float,
    pos_ned_m: Sequence[float],
    vel_ned_m_s: Sequence[float],
    cfg: est.EstimatorConfig,
    *,
    h_acc_m: float | None = None,
    v_acc_m: float | None = None,
) -> AxisState:
    """:func:`estimator.init` (the same validation)."""
    z = _floats3(pos_ned_m, "pos_ned_m")
    v = _floats3(vel_ned_m_s, "vel_ned_m_s")
    sh, sv = _bias_sigma(h_acc_m, v_acc_m, cfg)
    return AxisState(
        float(t_s), (*z, *v, 0.0, 0.0, 0.0), _init_cov(sh, cfg), _init_cov(sv, cfg), (sh, sv), 0
    )


def _predict_cov(P: Cov, dt: float, a: float, q: float, sb: float) -> Cov:
    """``F P F^T + Q`` for ``F = [[1, dt, 0], [0, 1, 0], [0, 0, a]]`` and the estimator's
    ``Q`` (white acceleration of density ``q``, the bias's ``sb^2 (1 - a^2)``)."""
    pp, pv, pb, vv, vb, bb = P
    return (
        pp + 2.0 * dt * pv + dt * dt * vv + q * dt**3 / 3.0,
        pv + dt * vv + q * dt * dt / 2.0,
        a * (pb + dt * vb),
        vv + q * dt,
        a * vb,
        a * a * bb + sb * sb * (1.0 - a * a),
    )


def predict(s: AxisState, t_s: float, cfg: est.EstimatorConfig) -> AxisState:
    """:func:`estimator.predict`: unchanged when ``t_s <= s.t_s``."""
    dt = float(t_s) - s.t_s
    if not dt > 0.0:
        return s
    dt = round(dt, 6)  # as the estimator's cached transition
    a = math.exp(-dt / cfg.gps_bias_tau_s)
    q = cfg.accel_psd_scale * cfg.max_accel_m_s2**2
    x = s.x
    nx = (
        x[0] + dt * x[3],
        x[1] + dt * x[4],
        x[2] + dt * x[5],
        x[3],
        x[4],
        x[5],
        a * x[6],
        a * x[7],
        a * x[8],
    )
    sh, sv = s.bias_sigma_m
    return AxisState(
        float(t_s),
        nx,
        _predict_cov(s.P_h, dt, a, q, sh),
        _predict_cov(s.P_v, dt, a, q, sv),
        s.bias_sigma_m,
        s.rejections,
    )


def _gain(
    P: Cov, h: tuple[float, float, float], r: float
) -> tuple[tuple[float, float, float], float]:
    """``P h`` and ``S = h^T P h + r`` for one scalar row ``h`` of a 3-state axis."""
    pp, pv, pb, vv, vb, bb = P
    ph = (
        pp * h[0] + pv * h[1] + pb * h[2],
        pv * h[0] + vv * h[1] + vb * h[2],
        pb * h[0] + vb * h[1] + bb * h[2],
    )
    return ph, ph[0] * h[0] + ph[1] * h[1] + ph[2] * h[2] + r


def _updated_cov(P: Cov, ph: tuple[float, float, float], S: float) -> Cov:
    """``P - (P h)(P h)^T / S``."""
    g0, g1, g2 = ph[0] / S, ph[1] / S, ph[2] / S
    pp, pv, pb, vv, vb, bb = P
    return (
        pp - g0 * ph[0],
        pv - g0 * ph[1],
        pb - g0 * ph[2],
        vv - g1 * ph[1],
        vb - g1 * ph[2],
        bb - g2 * ph[2],
    )


_H_POS = (1.0, 0.0, 1.0)
_H_VEL = (0.0, 1.0, 0.0)


def _update3(
    s: AxisState,
    z: list[float],
    h: tuple[float, float, float],
    r_var: float,
    cfg: est.EstimatorConfig,
    bias_sigma_m: tuple[float, float],
) -> tuple[AxisState, bool]:
    """One 3-axis fix with the same scalar row ``h`` on every axis (position: ``p + b``;
    velocity: ``v``), gated on the joint NIS."""
    ph_h, S_h = _gain(s.P_h, h, r_var)
    ph_v, S_v = _gain(s.P_v, h, r_var)
    x = s.x
    ys = [z[k] - (h[0] * x[k] + h[1] * x[3 + k] + h[2] * x[6 + k]) for k in range(3)]
    nis = (
        ys[0] ** 2 / S_h + ys[1] ** 2 / S_h + ys[2] ** 2 / S_v if S_h > 0 and S_v > 0 else math.inf
    )
    if not nis <= cfg.gate_chi2:
        return AxisState(s.t_s, s.x, s.P_h, s.P_v, bias_sigma_m, s.rejections + 1), False
    nx = list(x)
    for k, (ph, S) in enumerate(((ph_h, S_h), (ph_h, S_h), (ph_v, S_v))):
        w = ys[k] / S
        nx[k] += ph[0] * w
        nx[3 + k] += ph[1] * w
        nx[6 + k] += ph[2] * w
    return (
        AxisState(
            s.t_s,
            tuple(nx),
            _updated_cov(s.P_h, ph_h, S_h),
            _updated_cov(s.P_v, ph_v, S_v),
            bias_sigma_m,
            0,
        ),
        True,
    )


def update_position(
    s: AxisState, pos_ned_m: list[float], h_acc_m: float, v_acc_m: float, cfg: est.EstimatorConfig
) -> tuple[AxisState, bool]:
    """:func:`estimator.update_position` (gate, lock-out reset)."""
    z = _floats3(pos_ned_m, "pos_ned_m")
    sb = _bias_sigma(h_acc_m, v_acc_m, cfg)
    out, ok = _update3(s, z, _H_POS, cfg.pos_white_sigma_m**2, cfg, sb)
    if not ok and out.rejections >= cfg.max_rejections:
        return init(s.t_s, z, s.x[3:6], cfg, h_acc_m=h_acc_m, v_acc_m=v_acc_m), True
    return out, ok


def update_velocity(
    s: AxisState, vel_ned_m_s: list[float], acc_m_s: float, cfg: est.EstimatorConfig
) -> tuple[AxisState, bool]:
    """:func:`estimator.update_velocity`."""
    z = _floats3(vel_ned_m_s, "vel_ned_m_s")
    sig = acc_m_s if math.isfinite(acc_m_s) else cfg.vel_sigma_floor_m_s
    sig = max(sig, cfg.vel_sigma_floor_m_s)
    out, ok = _update3(s, z, _H_VEL, sig * sig, cfg, s.bias_sigma_m)
    # as in the estimator: only position fixes count towards (and clear) the lock-out
    return AxisState(out.t_s, out.x, out.P_h, out.P_v, out.bias_sigma_m, s.rejections), ok


def update_landed(
    s: AxisState, ground_down_m: float, cfg: est.EstimatorConfig
) -> tuple[AxisState, bool]:
    """:func:`estimator.update_landed`: the down axis only."""
    if not math.isfinite(ground_down_m):
        raise ValueError(f"ground_down_m must be a finite number, got {ground_down_m!r}")
    return _down_update(s, float(ground_down_m), cfg.landed_sigma_m**2, cfg.gate_chi2)


def update_height(s: AxisState, down_m: float, cfg: est.EstimatorConfig) -> tuple[AxisState, bool]:
    """:func:`estimator.update_height`: the down axis only."""
    if not math.isfinite(down_m):
        return s, False
    return _down_update(s, float(down_m), cfg.baro_sigma_m**2, cfg.range_gate_chi2)


def _down_update(s: AxisState, z: float, r_var: float, gate: float) -> tuple[AxisState, bool]:
    ph, S = _gain(s.P_v, (1.0, 0.0, 0.0), r_var)
    y = z - s.x[2]
    if y * y / S > gate:
        return s, False
    w = y / S
    nx = list(s.x)
    nx[2] += ph[0] * w
    nx[5] += ph[1] * w
    nx[8] += ph[2] * w
    return AxisState(
        s.t_s, tuple(nx), s.P_h, _updated_cov(s.P_v, ph, S), s.bias_sigma_m, s.rejections
    ), True


def position_ned_m(s: AxisState) -> tuple[float, float, float]:
    return s.x[0], s.x[1], s.x[2]


def position_sigma_m(s: AxisState) -> float:
    """:func:`estimator.position_sigma_m`: sqrt of the N/E position variances' sum."""
    return math.sqrt(max(2.0 * s.P_h[0], 0.0))


def _full(P: Cov) -> np.ndarray:
    pp, pv, pb, vv, vb, bb = P
    return np.array([[pp, pv, pb], [pv, vv, vb], [pb, vb, bb]])


def to_state(s: AxisState) -> est.EstimatorState:
    """The equivalent 9-state :class:`estimator.EstimatorState`."""
    P = np.zeros((9, 9))
    blocks = (_full(s.P_h), _full(s.P_h), _full(s.P_v))
    for k, B in enumerate(blocks):
        idx = [k, 3 + k, 6 + k]
        P[np.ix_(idx, idx)] = B
    sh, sv = s.bias_sigma_m
    return est.EstimatorState(
        s.t_s, np.array(s.x, dtype=float), P, np.array([sh, sh, sv]), s.rejections
    )
