"""Onboard pose estimator: a linear Kalman filter with a Gauss-Markov GPS-bias state.

References: Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to Tracking and
Navigation* (2001): the discretised continuous white-noise-acceleration model (sec. 6.2.2)
and the chi-square innovation gate (sec. 5.4); Maybeck, *Stochastic Models, Estimation and
Control* vol. 1 (1979), sec. 4.9: a first-order Gauss-Markov process as a shaping filter
(the "coloured measurement noise as an augmented state" construction). The predict step is
filterpy's functional ``filterpy.kalman.predict`` on ``(x, P)`` with the cached fixed ``F``
and ``Q``, written out as its two products (``F x``, ``F P F^T + Q``: the same result to the
bit, tested against filterpy, without its generic argument handling). The position and
velocity updates, which run on every tick, are the same Kalman update in closed
form for their selection ``H`` (slices instead of products, a 3x3 adjugate instead of
``inv``), and so are the landed and barometric rows on the down coordinate (a scalar
``S``): they equal filterpy's ``update`` (Joseph form) to ~1e-12, which the tests check on
random inputs against :func:`_gated_update` (the gate + filterpy); filterpy's generic path
costs several times more in numpy call overhead at this size
(``docs/onboard-performance.md``).

Why a bias state: a GPS position error is correlated over seconds (the SITL stub draws it
from a first-order Gauss-Markov process with tau = 5 s, ``sim/gps.py``; real receivers
behave alike), so a filter that treats each fix as independent white noise just follows the
error. The reported velocity, on the other hand, is not biased with the position (Doppler
velocity on a real receiver, the true velocity in the stub), so integrating it is
truth-relative: the filter separates "where I am" from "how wrong the fix is" by comparing the
fixes with the integrated velocity over many correlation times.

State layout (NED, metres and m/s), ``x`` of shape (9,)::

    x[0:3]  position of the vehicle (the truth the filter estimates)
    x[3:6]  velocity
    x[6:9]  GPS position error (bias): a reported fix is z = position + bias + white noise

Models:
- process: constant velocity with white acceleration of spectral density
  ``max_accel_m_s2**2 * accel_psd_scale`` (per second; Bar-Shalom's ``q``), independent per
  axis; the bias decays as ``exp(-dt / gps_bias_tau_s)`` with its stationary standard
  deviation held at the latest reported accuracy (``h_acc`` horizontally, ``v_acc``
  vertically, floored at ``pos_sigma_floor_m``);
- position update: ``H = [I 0 I]``, white noise ``pos_white_sigma_m`` (quantisation, multipath
  jitter); the reported accuracy describes the *total* error and so sets the bias's variance;
- velocity update: ``H = [0 I 0]``, noise ``max(acc_m_s, vel_sigma_floor_m_s)``;
- gate: an update whose normalised innovation squared ``y^T S^-1 y`` exceeds ``gate_chi2`` is
  dropped (the state is returned unchanged and ``False``); after ``max_rejections`` position
  fixes dropped in a row (velocity fixes in between neither count nor clear the count) the next
  one is accepted with its covariance reset around it, so a filter that became overconfident,
  or whose source jumped for good (an autopilot's EKF resetting its position), cannot lock
  itself out.

Ranges (optional): the returns of a horizontally scanning range sensor (OBSTACLE_DISTANCE)
against a known obstacle map are fixes free of the GPS bias; their fusion into this
filter's state is :mod:`mavswarm.onboard.range_fusion`.

On the ground (optional, :func:`update_landed`): a vehicle that reports it is landed where it
took off stands at that ground's height, so its true down coordinate is known. With the true
(Doppler) vertical velocity that knowledge carries into the flight: the vertical estimate
starts exact instead of at the GPS's vertical error, and the filter only slowly gives weight
back to the biased fixes. (Autopilots do the same: ArduPilot's EKF3 and PX4's EKF2 constrain
height and velocity while their land detector says landed.) The caller passes the ground's
down coordinate (the home's, for a vehicle on its home) and only while it is sure of it.

In the air (optional, :func:`update_height`): a barometer measures height changes without the
GPS's vertical error (1.5 times the horizontal one, correlated over seconds). Against a
reference taken on that same ground it is a measurement of the true down coordinate, noise
``baro_sigma_m``, which makes the vertical bias state observable in flight as the range rows
make the horizontal one. Its slow drift (weather, temperature: of the order of 1 m per 10
minutes) is not modelled as a state; ``baro_sigma_m`` is meant to cover it over a flight of
minutes.

Time is the vehicle's (``time_boot_ms / 1000``): ``predict`` to a time before the state's is a
no-op (a late message is fused at the state's time), never a backwards step.

Everything is pure: functions take an :class:`EstimatorState` and return a new one.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from filterpy.kalman import update as kf_update

FloatArray = npt.NDArray[np.float64]

_I3 = np.eye(3)
_Z3 = np.zeros((3, 3))
H_POS = np.hstack([_I3, _Z3, _I3])
H_VEL = np.hstack([_Z3, _I3, _Z3])


@dataclass(frozen=True)
class EstimatorConfig:
    max_accel_m_s2: float = 3.0  # process noise from the vehicle's max acceleration
    pos_sigma_floor_m: float = 0.5  # floor on the reported h_acc/v_acc
    vel_sigma_floor_m_s: float = 0.1  # floor on the reported velocity accuracy
    gps_bias_tau_s: float = 5.0  # Gauss-Markov time constant of the GPS error (bias state)
    gps_bias_sigma_m: float = 1.5  # stationary bias sigma until an accuracy is reported
    gps_bias_vertical_factor: float = 1.5  # vertical / horizontal, until v_acc is reported
    gate_chi2: float = 16.27  # chi-square gate, 3 degrees of freedom, p = 0.001
    pos_white_sigma_m: float = 0.05  # white part of a fix (quantisation, jitter)
    accel_psd_scale: float = 0.5  # q = scale * max_accel^2 (m^2/s^3)
    max_rejections: int = 10  # position fixes dropped in a row before one forces a reset
    range_sigma_m: float = 0.1  # range return vs the map's ray cast (rounding, sub-rays)
    yaw_sigma_rad: float = 0.03  # heading error, turned into range error at grazing incidence
    range_gate_chi2: float = 9.0  # per return, 1 degree of freedom (3 sigma)
    max_range_rows: int = 12  # returns fused per scan (spread over the scan)
    sector_subrays: int = 3  # sub-rays per sector in the ray cast (the sector's minimum)
    landed_sigma_m: float = 0.05  # a landed vehicle's height above the ground it stands on
    baro_sigma_m: float = 0.3  # a barometric height against its ground reference (update_height)
    occluder_radius_m: float = 0.5  # another drone's body as the range sensor sees it
    occluder_sigma_k: float = 3.0  # its disc grows by this many relative-position sigmas
    match_above_sigma_m: float = 0.4  # scan matching before the update above this sigma
    match_step_m: float = 0.5  # its coarse grid (then a 0.1 m refinement)
    match_max_m: float = 6.0  # the largest offset it tries per axis (besides 3 sigma)
    match_endpoint_sigma_m: float = 0.25  # a return's end point vs the map (sector width)
    match_inlier_m: float = 0.6  # an end point farther from every box is an outlier
    match_min_inliers: int = 4  # fewer: nothing is fused
    match_margin: float = 9.0  # cost gap to the best offset more than 1 m away
    match_cov_scale: float = 4.0  # the match's covariance, inflated (end points correlate)
    match_max_misses: int = 2  # sectors the map says see a box but saw nothing, allowed ...
    match_min_extent_m: float = 1.0  # only runs of returns wider than a drone are matched
    match_max_miss_frac: float = 0.25  # ... or this share of the predicted ones, if more

    def __post_init__(self) -> None:
        for name in (
            "max_accel_m_s2",
            "pos_sigma_floor_m",
            "vel_sigma_floor_m_s",
            "gps_bias_tau_s",
            "gps_bias_sigma_m",
            "gps_bias_vertical_factor",
            "gate_chi2",
            "pos_white_sigma_m",
            "accel_psd_scale",
            "range_sigma_m",
            "yaw_sigma_rad",
            "range_gate_chi2",
            "landed_sigma_m",
            "baro_sigma_m",
            "occluder_radius_m",
            "occluder_sigma_k",
            "match_step_m",
            "match_max_m",
            "match_endpoint_sigma_m",
            "match_inlier_m",
            "match_margin",
            "match_cov_scale",
            "match_max_miss_frac",
            "match_min_extent_m",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"EstimatorConfig.{name} must be a finite number > 0, got {v!r}")
        if not self.match_above_sigma_m >= 0:
            raise ValueError(
                "EstimatorConfig.match_above_sigma_m must be >= 0 (0: always, inf: never), "
                f"got {self.match_above_sigma_m!r}"
            )
        if self.match_min_inliers < 1 or self.match_max_misses < 0:
            raise ValueError(
                "EstimatorConfig.match_min_inliers must be >= 1 and match_max_misses >= 0, got "
                f"{self.match_min_inliers} and {self.match_max_misses}"
            )
        if self.max_range_rows < 1 or self.sector_subrays < 1:
            raise ValueError("EstimatorConfig.max_range_rows and sector_subrays must be >= 1")
        if self.max_rejections < 1:
            raise ValueError(
                f"EstimatorConfig.max_rejections must be >= 1, got {self.max_rejections}"
            )


@dataclass(frozen=True)
class EstimatorState:
    t_s: float  # vehicle time (time_boot_ms / 1000) of the last predict/update
    x: FloatArray  # (9,) position, velocity, GPS bias (NED), see the module docstring
    P: FloatArray  # (9, 9)
    bias_sigma_m: FloatArray = field(
        default_factory=lambda: np.array([1.5, 1.5, 2.25])
    )  # stationary bias sigma per axis
    rejections: int = 0  # position fixes dropped by the gate in a row


def _bias_sigma(h_acc_m: float | None, v_acc_m: float | None, cfg: EstimatorConfig) -> FloatArray:
    h = cfg.gps_bias_sigma_m if h_acc_m is None or not math.isfinite(h_acc_m) else h_acc_m
    if v_acc_m is None or not math.isfinite(v_acc_m):
        v = h * cfg.gps_bias_vertical_factor
    else:
        v = v_acc_m
    floor = cfg.pos_sigma_floor_m
    return np.array([max(h, floor), max(h, floor), max(v, floor)])


def _vec3(v: npt.ArrayLike, name: str) -> FloatArray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not all(map(math.isfinite, a.tolist())):
        raise ValueError(f"{name} must be 3 finite numbers (NED), got {v!r}")
    return a


def init(
    t_s: float,
    pos_ned_m: npt.ArrayLike,
    vel_ned_m_s: npt.ArrayLike,
    cfg: EstimatorConfig,
    *,
    h_acc_m: float | None = None,
    v_acc_m: float | None = None,
) -> EstimatorState:
    """A filter started at a fix: position = fix, bias 0, with the bias's full variance on
    both and the exact anticorrelation ``z = position + bias`` between them."""
    z = _vec3(pos_ned_m, "pos_ned_m")
    v = _vec3(vel_ned_m_s, "vel_ned_m_s")
    sb = _bias_sigma(h_acc_m, v_acc_m, cfg)
    var_b = np.diag(sb**2)
    w2 = cfg.pos_white_sigma_m**2
    P = np.zeros((9, 9))
    P[0:3, 0:3] = var_b + w2 * _I3
    P[6:9, 6:9] = var_b
    P[0:3, 6:9] = -var_b
    P[6:9, 0:3] = -var_b
    P[3:6, 3:6] = (cfg.vel_sigma_floor_m_s**2) * _I3
    return EstimatorState(float(t_s), np.concatenate([z, v, np.zeros(3)]), P, sb, 0)


_TRANSITIONS: dict[
    tuple[int, float, tuple[float, ...]], tuple[EstimatorConfig, FloatArray, FloatArray]
] = {}


def transition(
    dt_s: float, cfg: EstimatorConfig, bias_sigma_m: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(F, Q) for a step of ``dt_s`` seconds (cached: telemetry comes at a few fixed rates;
    keyed by the config's identity, as hashing a 16-field dataclass every tick costs more than
    the lookup)."""
    dt = round(float(dt_s), 6)
    sb = tuple(
        bias_sigma_m.tolist()
        if isinstance(bias_sigma_m, np.ndarray) and bias_sigma_m.dtype == np.float64
        else np.asarray(bias_sigma_m, dtype=float).tolist()
    )
    key = (id(cfg), dt, sb)
    hit = _TRANSITIONS.get(key)
    if hit is None or hit[0] is not cfg:
        if len(_TRANSITIONS) > 256:
            _TRANSITIONS.clear()
        hit = (cfg, *_transition(dt, cfg, sb))
        _TRANSITIONS[key] = hit
    return hit[1], hit[2]


@functools.lru_cache(maxsize=64)
def _transition(
    dt_s: float, cfg: EstimatorConfig, bias_sigma_m: tuple[float, ...]
) -> tuple[FloatArray, FloatArray]:
    sb = np.asarray(bias_sigma_m)
    a = math.exp(-dt_s / cfg.gps_bias_tau_s)
    F = np.eye(9)
    F[0:3, 3:6] = dt_s * _I3
    F[6:9, 6:9] = a * _I3
    q = cfg.accel_psd_scale * cfg.max_accel_m_s2**2
    Q = np.zeros((9, 9))
    Q[0:3, 0:3] = q * dt_s**3 / 3.0 * _I3
    Q[0:3, 3:6] = Q[3:6, 0:3] = q * dt_s**2 / 2.0 * _I3
    Q[3:6, 3:6] = q * dt_s * _I3
    Q[6:9, 6:9] = np.diag(sb**2 * (1.0 - a * a))
    F.setflags(write=False)
    Q.setflags(write=False)
    return F, Q


def predict(s: EstimatorState, t_s: float, cfg: EstimatorConfig) -> EstimatorState:
    """The state propagated to vehicle time ``t_s`` (unchanged when ``t_s <= s.t_s``)."""
    dt = float(t_s) - s.t_s
    if not dt > 0.0:
        return s
    F, Q = transition(dt, cfg, s.bias_sigma_m)
    # filterpy's ``predict(x, P, F=F, Q=Q)`` without its generic parts (the scalar check, the
    # zero control input, the fading factor 1.0): the same products, so the same result to
    # the bit (tested against filterpy)
    return EstimatorState(float(t_s), F @ s.x, F @ s.P @ F.T + Q, s.bias_sigma_m, s.rejections)


def _innovation(
    s: EstimatorState, z: FloatArray, R: FloatArray, H: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(y, S) for the two selection-type H matrices, by slicing instead of products."""
    P, x = s.P, s.x
    if H is H_VEL:
        return z - x[3:6], P[3:6, 3:6] + R
    if H is H_POS:
        S = P[0:3, 0:3] + P[0:3, 6:9] + P[6:9, 0:3] + P[6:9, 6:9] + R
        return z - x[0:3] - x[6:9], S
    return z - H @ x, H @ P @ H.T + R


def _solve3(S: FloatArray, y: FloatArray) -> FloatArray:
    """S^-1 y for a symmetric 3x3 S by its adjugate (numpy's solve costs more than the math at
    this size)."""
    a, b, c = S[0]
    _, e, f = S[1]
    i = S[2, 2]
    A, B, C = e * i - f * f, c * f - b * i, b * f - c * e
    det = a * A + b * B + c * C
    if det == 0.0:
        raise ZeroDivisionError
    E, F, I_ = a * i - c * c, b * c - a * f, a * e - b * b
    y0, y1, y2 = y
    return (
        np.array([A * y0 + B * y1 + C * y2, B * y0 + E * y1 + F * y2, C * y0 + F * y1 + I_ * y2])
        / det
    )


def _gated_update(
    s: EstimatorState, z: FloatArray, R: FloatArray, H: FloatArray, cfg: EstimatorConfig
) -> tuple[EstimatorState, bool, float]:
    """The gate and filterpy's ``update`` (Joseph form) for any ``H``: the reference that
    :func:`_gated_update_sel` is tested against."""
    y, S = _innovation(s, z, R, H)
    try:
        nis = float(y @ _solve3(S, y)) if len(y) == 3 else float(y @ np.linalg.solve(S, y))
    except ZeroDivisionError:
        nis = math.inf
    if not nis <= cfg.gate_chi2:
        return EstimatorState(s.t_s, s.x, s.P, s.bias_sigma_m, s.rejections + 1), False, nis
    x, P = kf_update(s.x, s.P, z, R, H)
    P = np.asarray(P)
    return (
        EstimatorState(s.t_s, np.asarray(x).reshape(-1), 0.5 * (P + P.T), s.bias_sigma_m, 0),
        True,
        nis,
    )


def _inv3(S: FloatArray) -> list[list[float]] | None:
    """The inverse of a symmetric 3x3 matrix by its adjugate, on floats (None if singular)."""
    return _inv3_list(S.tolist())


def _inv3_list(S: list[list[float]]) -> list[list[float]] | None:
    """:func:`_inv3` of the matrix as nested lists."""
    (a, b, c), (_, e, f), (_, _, i) = S
    A, B, C = e * i - f * f, c * f - b * i, b * f - c * e
    det = a * A + b * B + c * C
    if det == 0.0 or not math.isfinite(det):
        return None
    E, F, I_ = a * i - c * c, b * c - a * f, a * e - b * b
    r = 1.0 / det
    return [[A * r, B * r, C * r], [B * r, E * r, F * r], [C * r, F * r, I_ * r]]


def _gated_update_sel(
    s: EstimatorState,
    z: FloatArray,
    r_var: float,
    H: FloatArray,
    cfg: EstimatorConfig,
    bias_sigma_m: FloatArray | None = None,
) -> tuple[EstimatorState, bool, float]:
    """:func:`_gated_update` for the two selection matrices ``H_POS`` / ``H_VEL`` with
    ``R = r_var * I``, in closed form: ``P H^T`` and ``S`` by slicing, ``S^-1`` by its
    adjugate, ``x + K y`` and ``P - K S K^T`` (equal to filterpy's Joseph form for the optimal
    gain; the two agree to ~1e-12, tested). Five small numpy products instead of filterpy's
    ~15 calls; this runs twice per control tick. ``bias_sigma_m``: the new state's (default
    ``s``'s)."""
    P, x = s.P, s.x
    sb = s.bias_sigma_m if bias_sigma_m is None else bias_sigma_m
    # S and y on floats (the same sums in the same order as on arrays)
    zl, xl = z.tolist(), x.tolist()
    if H is H_POS:
        PHt = P[:, 0:3] + P[:, 6:9]  # (9, 3)
        Sl = (PHt[0:3] + PHt[6:9]).tolist()
        yl = [zl[k] - xl[k] - xl[6 + k] for k in range(3)]
    else:
        PHt = P[:, 3:6]
        Sl = PHt[3:6].tolist()
        yl = [zl[k] - xl[3 + k] for k in range(3)]
    Sl[0][0] += r_var
    Sl[1][1] += r_var
    Sl[2][2] += r_var
    Si = _inv3_list(Sl)
    if Si is None:
        nis = math.inf
    else:
        w = [Si[k][0] * yl[0] + Si[k][1] * yl[1] + Si[k][2] * yl[2] for k in range(3)]
        nis = yl[0] * w[0] + yl[1] * w[1] + yl[2] * w[2]
    if not nis <= cfg.gate_chi2:
        return EstimatorState(s.t_s, s.x, s.P, sb, s.rejections + 1), False, nis
    assert Si is not None  # a finite NIS came from it
    # one product for the gain and the correction: P H^T [S^-1 | S^-1 y] = [K | K y]
    KG = PHt @ np.array([[*Si[0], w[0]], [*Si[1], w[1]], [*Si[2], w[2]]])  # (9, 4)
    K = KG[:, 0:3]
    P_new = P - K @ PHt.T
    return EstimatorState(s.t_s, x + KG[:, 3], 0.5 * (P_new + P_new.T), sb, 0), True, nis


def update_position(
    s: EstimatorState,
    pos_ned_m: npt.ArrayLike,
    h_acc_m: float,
    v_acc_m: float,
    cfg: EstimatorConfig,
) -> tuple[EstimatorState, bool]:
    """Fuse a reported fix (NED about the estimator's frame) with its reported accuracy;
    ``False`` when the gate dropped it. Call :func:`predict` to the fix's time first."""
    z = _vec3(pos_ned_m, "pos_ned_m")
    sb = _bias_sigma(h_acc_m, v_acc_m, cfg)
    out, ok, _ = _gated_update_sel(s, z, cfg.pos_white_sigma_m**2, H_POS, cfg, sb)
    if not ok and out.rejections >= cfg.max_rejections:
        # locked out: restart around this fix, keeping the velocity estimate
        fresh = init(s.t_s, z, s.x[3:6], cfg, h_acc_m=h_acc_m, v_acc_m=v_acc_m)
        return fresh, True
    return out, ok


def update_velocity(
    s: EstimatorState, vel_ned_m_s: npt.ArrayLike, acc_m_s: float, cfg: EstimatorConfig
) -> tuple[EstimatorState, bool]:
    """Fuse a reported NED velocity with its accuracy (floored); ``False`` when gated out."""
    z = _vec3(vel_ned_m_s, "vel_ned_m_s")
    sig = acc_m_s if math.isfinite(acc_m_s) else cfg.vel_sigma_floor_m_s
    sig = max(sig, cfg.vel_sigma_floor_m_s)
    out, ok, _ = _gated_update_sel(s, z, sig * sig, H_VEL, cfg)
    # ``rejections`` counts position fixes dropped in a row: a velocity fix, accepted or not,
    # leaves it alone (clearing it here, every tick between two fixes, kept a filter that a
    # persistent jump of the fix had locked out from ever reaching the reset)
    return EstimatorState(out.t_s, out.x, out.P, out.bias_sigma_m, s.rejections), ok


def update_landed(
    s: EstimatorState, ground_down_m: float, cfg: EstimatorConfig
) -> tuple[EstimatorState, bool]:
    """Fuse "the vehicle stands on the ground at down = ``ground_down_m``" (a pseudo
    measurement of the true position's down coordinate, noise ``landed_sigma_m``, gated at
    ``gate_chi2``); ``False`` (state unchanged) when the gate rejects it, e.g. a vehicle that
    is not where the caller thinks."""
    if not math.isfinite(ground_down_m):
        raise ValueError(f"ground_down_m must be a finite number, got {ground_down_m!r}")
    return _down_update(s, float(ground_down_m), cfg.landed_sigma_m, cfg.gate_chi2)


def update_height(
    s: EstimatorState, down_m: float, cfg: EstimatorConfig
) -> tuple[EstimatorState, bool]:
    """Fuse a barometric height: a measurement of the true position's down coordinate, free
    of the GPS bias, with white noise ``baro_sigma_m`` (the caller turns the pressure
    altitude into ``down_m`` against a reference taken on the ground). ``False`` (state
    unchanged) when ``down_m`` is not a finite number or the 1-dof gate
    (``range_gate_chi2``, 3 sigma) rejects it: a barometer that jumps (a gust on its port, a
    failing sensor) is not followed."""
    if not math.isfinite(down_m):
        return EstimatorState(s.t_s, s.x, s.P, s.bias_sigma_m, s.rejections), False
    return _down_update(s, float(down_m), cfg.baro_sigma_m, cfg.range_gate_chi2)


def pressure_altitude_m(press_hpa: float) -> float:
    """The ISA pressure altitude (m) of a static pressure in hPa (SCALED_PRESSURE's
    ``press_abs``): 44330.8 m (1 - (p / 1013.25)^0.190263), the troposphere's law; NaN for
    a value that is no pressure of the lower atmosphere (not finite, <= 100 hPa or above
    1100 hPa), so a broken sensor's 0 or a saturated field is never fused."""
    if not (math.isfinite(press_hpa) and 100.0 < press_hpa <= 1100.0):
        return math.nan
    return 44330.77 * (1.0 - (press_hpa / 1013.25) ** 0.190263)


class BaroState(NamedTuple):
    """The barometer as a height source: its ground reference (the ground's down + the
    pressure altitude there, averaged over up to ``BARO_REF_SAMPLES`` samples) and its newest
    height in the air (down, vehicle time), with the time of the last one fused."""

    ref_m: float = math.nan
    ref_n: int = 0
    down_m: float = math.nan
    t_s: float = -math.inf
    fused_t_s: float = -math.inf


BARO_REF_SAMPLES = 10


def baro_absorb(b: BaroState, alt_m: float, t_s: float, ground_down_m: float | None) -> BaroState:
    """One pressure altitude ``alt_m`` (:func:`pressure_altitude_m`): with ``ground_down_m``
    (the vehicle stands on that known ground) into the reference; otherwise, once there is
    a reference, the height it gives, ``ref - alt`` (the weather's offset cancels). A NaN
    altitude changes nothing."""
    if not math.isfinite(alt_m):
        return b
    if ground_down_m is not None:
        n = min(b.ref_n + 1, BARO_REF_SAMPLES)
        sample = ground_down_m + alt_m
        ref = sample if n == 1 else b.ref_m + (sample - b.ref_m) / n
        return b._replace(ref_m=ref, ref_n=n, down_m=math.nan)
    if math.isfinite(b.ref_m):
        return b._replace(down_m=b.ref_m - alt_m, t_s=t_s)
    return b


def baro_height(b: BaroState, t_s: float, vel_down_m_s: float, max_age_s: float) -> float | None:
    """The newest height carried to ``t_s`` with the vertical velocity, if it is at most
    ``max_age_s`` old and not fused yet (then mark it with ``b._replace(fused_t_s=b.t_s)``);
    else None."""
    age = t_s - b.t_s
    if not (math.isfinite(b.down_m) and 0.0 <= age <= max_age_s and b.t_s > b.fused_t_s):
        return None
    return b.down_m + vel_down_m_s * age


def _down_update(
    s: EstimatorState, down_m: float, sigma_m: float, gate: float
) -> tuple[EstimatorState, bool]:
    """The 1-row update on the down coordinate (``H = e_2``) in closed form: ``S`` is a
    scalar, ``K = P[:, 2] / S``, ``P - K S K^T`` (equal to filterpy's Joseph-form ``update``
    for the optimal gain, tested); it runs on every position message in the air."""
    p2 = s.P[:, 2]
    S = float(p2[2]) + sigma_m * sigma_m
    y = down_m - float(s.x[2])
    if not (S > 0 and y * y / S <= gate):
        return EstimatorState(s.t_s, s.x, s.P, s.bias_sigma_m, s.rejections), False
    K = p2 / S
    P = s.P - np.multiply.outer(K, p2)
    return EstimatorState(s.t_s, s.x + K * y, 0.5 * (P + P.T), s.bias_sigma_m, s.rejections), True


def position_ned_m(s: EstimatorState) -> FloatArray:
    """(3,) estimated position, NED metres."""
    return np.asarray(s.x[0:3].copy())


def velocity_ned_m_s(s: EstimatorState) -> FloatArray:
    """(3,) estimated velocity, NED m/s."""
    return np.asarray(s.x[3:6].copy())


def bias_ned_m(s: EstimatorState) -> FloatArray:
    """(3,) estimated GPS error (reported fix minus position)."""
    return np.asarray(s.x[6:9].copy())


def position_sigma_m(s: EstimatorState) -> float:
    """Horizontal 1-sigma radius of the position estimate (sqrt of the trace of the N/E
    block): what the planner and the safety filter inflate clearances with."""
    return float(math.sqrt(max(s.P[0, 0] + s.P[1, 1], 0.0)))
