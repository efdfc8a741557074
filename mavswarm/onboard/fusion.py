"""One position message's fusion, as the onboard loop runs it on every GLOBAL_POSITION_INT.

Two filters run side by side, both fed the same fix (position with the GPS's reported
accuracy, velocity, and the barometric height or, on the known ground, the ground's height):

* the **range-aided filter** (:mod:`mavswarm.onboard.estimator`, filterpy's Kalman filter with
  a GPS bias state), which the range scans also update between fixes: the loop's pose;
* the **integrity check's filter**, the same model without the range rows, per axis
  (:mod:`mavswarm.onboard.axis_filter`, the same math at a fifth of the cost).

The range rows are linearised about the estimate: from metres off (the first scans after
take-off, or returns of another drone that happen to match a box) they can pull the estimate to
a wrong place with a sigma of 0.1-0.2 m (measured on the stub: errors of 2-4 m at sigma
0.2-0.6 m in 8-drone flights). The distance ``d`` between the two estimates is at most the sum
of their errors, so the range-aided error is at least ``d - sigma_gps``: :func:`check_integrity`
returns that bound, which the loop uses (its maximum with the filter's own sigma) for its
margins and publishes on the bus. Beyond ``reset_k`` GPS sigmas (p ~ 1e-4 for a consistent
pair) the range-aided filter restarts from the GPS one and converges again on the following
scans.

Pure functions of the states and the fix (``step(state, inputs, cfg) -> state``); the loop
keeps the states and counts the outcomes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from mavswarm.onboard import axis_filter as af
from mavswarm.onboard import estimator as est

FloatArray = npt.NDArray[np.float64]

#: accuracies assumed when GPS_RAW_INT reports none (0: unknown): horizontal metres, the
#: vertical one as a multiple of it, and the velocity's m/s
DEFAULT_H_ACC_M = 2.0
DEFAULT_V_ACC_FACTOR = 1.5
DEFAULT_VEL_ACC_M_S = 0.3


class Fix(NamedTuple):
    """One position message's measurements in the loop's NED frame, with the accuracies of
    the newest GPS_RAW_INT (always finite: see :meth:`of`)."""

    t_s: float  # vehicle time
    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    h_acc_m: float
    v_acc_m: float
    vel_acc_m_s: float

    @classmethod
    def of(
        cls,
        t_s: float,
        pos_ned_m: FloatArray,
        vel_ned_m_s: FloatArray,
        h_acc_m: float,
        v_acc_m: float,
        vel_acc_m_s: float,
    ) -> Fix:
        """A fix whose unknown (NaN) accuracies take the defaults above."""
        h = h_acc_m if math.isfinite(h_acc_m) else DEFAULT_H_ACC_M
        v = v_acc_m if math.isfinite(v_acc_m) else DEFAULT_V_ACC_FACTOR * h
        w = vel_acc_m_s if math.isfinite(vel_acc_m_s) else DEFAULT_VEL_ACC_M_S
        return cls(t_s, pos_ned_m, vel_ned_m_s, h, v, w)


class Fused(NamedTuple):
    state: est.EstimatorState
    restarted: bool  # the gate's lock-out restart (a fix it took leaves no bias estimate)
    baro_fused: bool | None  # the barometric height: None not offered, else fused or not


def fuse_fix(
    s: est.EstimatorState | None,
    fix: Fix,
    cfg: est.EstimatorConfig,
    *,
    ground_down_m: float | None = None,
    baro_m: float | None = None,
) -> Fused:
    """The range-aided filter after one fix: predict, the gated position and velocity
    updates, then the known ground's height (``ground_down_m``: the vehicle reports itself
    landed there) or else the barometric height ``baro_m``. A filter that does not exist yet,
    or one more than a second ahead of the fix (the vehicle rebooted), starts from the fix
    with the accuracies it reports."""
    t = fix.t_s
    if s is None or t < s.t_s - 1.0:
        state = est.init(
            t, fix.pos_ned_m, fix.vel_ned_m_s, cfg, h_acc_m=fix.h_acc_m, v_acc_m=fix.v_acc_m
        )
        return Fused(state, False, None)
    s = est.predict(s, t, cfg)
    dropped = s.rejections
    s, ok = est.update_position(s, fix.pos_ned_m, fix.h_acc_m, fix.v_acc_m, cfg)
    restarted = bool(ok and dropped + 1 >= cfg.max_rejections and not s.x[6:9].any())
    s, _ = est.update_velocity(s, fix.vel_ned_m_s, fix.vel_acc_m_s, cfg)
    baro_fused = None
    if ground_down_m is not None:
        s, _ = est.update_landed(s, ground_down_m, cfg)
    elif baro_m is not None:
        s, baro_fused = est.update_height(s, baro_m, cfg)
    return Fused(s, restarted, baro_fused)


def fuse_gps(
    s: af.AxisState | None,
    fix: Fix,
    cfg: est.EstimatorConfig,
    *,
    ground_down_m: float | None = None,
    baro_m: float | None = None,
) -> af.AxisState:
    """The integrity check's filter after one fix: :func:`fuse_fix` without the range rows.
    The barometric height goes in too: a restart of the range-aided filter from this one
    keeps a height that is not the GPS's."""
    z, v = fix.pos_ned_m.tolist(), fix.vel_ned_m_s.tolist()
    if s is None or fix.t_s < s.t_s - 1.0:
        return af.init(fix.t_s, z, v, cfg, h_acc_m=fix.h_acc_m, v_acc_m=fix.v_acc_m)
    s = af.predict(s, fix.t_s, cfg)
    s, _ = af.update_position(s, z, fix.h_acc_m, fix.v_acc_m, cfg)
    s, _ = af.update_velocity(s, v, fix.vel_acc_m_s, cfg)
    if ground_down_m is not None:
        s, _ = af.update_landed(s, ground_down_m, cfg)
    elif baro_m is not None:
        s, _ = af.update_height(s, baro_m, cfg)
    return s


class Integrity(NamedTuple):
    state: est.EstimatorState  # the range-aided filter, restarted from the GPS one on a reset
    sigma_m: float  # the lower bound on its horizontal error (0 after a reset)
    reset: bool


def check_integrity(main: est.EstimatorState, gps: af.AxisState, reset_k: float) -> Integrity:
    """Compare the range-aided estimate with the GPS one (see the module docstring)."""
    gx, gy, _ = af.position_ned_m(gps)
    d = math.hypot(float(main.x[0]) - gx, float(main.x[1]) - gy)
    sg = af.position_sigma_m(gps)
    if d > reset_k * sg:
        return Integrity(af.to_state(gps), 0.0, True)
    return Integrity(main, max(0.0, d - sg), False)
