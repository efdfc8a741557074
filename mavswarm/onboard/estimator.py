"""Onboard pose estimator: a linear Kalman filter with a Gauss-Markov GPS-bias state.

References: Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to Tracking and
Navigation* (2001): the discretised continuous white-noise-acceleration model (sec. 6.2.2)
and the chi-square innovation gate (sec. 5.4); Maybeck, *Stochastic Models, Estimation and
Control* vol. 1 (1979), sec. 4.9: a first-order Gauss-Markov process as a shaping filter
(the "coloured measurement noise as an augmented state" construction). The predict step is
filterpy's functional ``filterpy.kalman.predict`` on ``(x, P)`` with the cached fixed ``F``
and ``Q``, written out as its two products (``F x``, ``F P F^T + Q``: the same result to the
bit, tested against filterpy, without its generic argument handling); the range updates
are filterpy's ``filterpy.kalman.update``. The
position and velocity updates, which run on every tick, are the same Kalman update in closed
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

Ranges (optional, :func:`update_ranges`): the returns of a horizontally scanning range
sensor (OBSTACLE_DISTANCE) are measured from the *true* vehicle, so against a known obstacle
map they are truth-relative position fixes, free of the GPS bias. Each sector's return is
modelled as the minimum over ``sector_subrays`` rays across the sector of a 2D slab ray cast
from the estimated position into the map's boxes (those spanning the vehicle's altitude); the
innovation is linearised as an EKF row ``dr/dp = -n / (n . u)`` (face normal ``n``, ray ``u``),
with noise ``range_sigma_m`` plus the heading error's effect at the hit's incidence. Returns
that the map does not explain (other drones, unknown obstacles) fail a per-return 1-dof gate;
the caller may also name discs that are not in the map (the other drones' poses from the bus:
:func:`occluded`), whose returns are left out. At most ``max_range_rows`` returns, spread over
the scan, are fused per scan (adjacent sectors' model errors are correlated). References:
Thrun, Burgard & Fox, *Probabilistic Robotics* (2005), sec. 6.3 (beam model, here its Gaussian
hit part) and sec. 7.4 (EKF localisation with a known map).

The rows are linear only near the truth: from a GPS-level estimate a return is often compared
with the wrong face. Above ``match_above_sigma_m`` a scan is therefore first matched to the
map over the estimate's uncertainty (:func:`match_scan`, a correlative scan match after Olson,
ICRA 2009) and fused as one position fix with the match's own covariance; a scan that fits two
places, or too few returns, is not fused at all. Below it (the filter has locked on) the rows
above are fused.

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
from dataclasses import dataclass, field, replace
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


class ScanLayout(NamedTuple):
    """Where an OBSTACLE_DISTANCE's sectors point (:func:`scan_layout`)."""

    increment_deg: float  # between adjacent sectors; positive clockwise
    offset_deg: float  # sector 0's bearing from the reference
    from_heading: bool  # True: from the vehicle's heading (body FRD); False: from north
    sectors: int  # the first this many entries of ``distances`` make up the scan


# MAV_FRAME values (common.xml) that OBSTACLE_DISTANCE's ``frame`` may take here
_FRAME_GLOBAL, _FRAME_LOCAL_NED, _FRAME_BODY_FRD = 0, 1, 12


def scan_layout(
    increment: int, increment_f: float, angle_offset: float, frame: int, n_distances: int = 72
) -> ScanLayout | None:
    """How one OBSTACLE_DISTANCE lays out its sectors, by common.xml: ``increment_f`` when it
    is non-zero (negative: counter-clockwise), else the whole-degree ``increment``; sector
    ``k`` at ``angle_offset + k * increment`` from the heading in ``MAV_FRAME_BODY_FRD``, from
    north in ``MAV_FRAME_GLOBAL`` (the field's default) or ``MAV_FRAME_LOCAL_NED``; at most a
    full turn of sectors. None for a message no bearing can be given to: both increments 0,
    a non-finite ``increment_f`` or ``angle_offset``, or another frame."""
    if frame == _FRAME_BODY_FRD:
        from_heading = True
    elif frame in (_FRAME_GLOBAL, _FRAME_LOCAL_NED):
        from_heading = False
    else:
        return None
    inc_f, off = float(increment_f), float(angle_offset)
    if not (math.isfinite(inc_f) and math.isfinite(off)):
        return None
    inc = inc_f if inc_f != 0.0 else float(increment)
    if inc == 0.0:
        return None
    sectors = min(n_distances, max(1, int(360.0 / abs(inc) + 0.5)))
    return ScanLayout(inc, math.remainder(off, 360.0), from_heading, sectors)


def ranges_from_obstacle_distance(
    distances_cm: npt.ArrayLike,
    increment_deg: float,
    angle_offset_deg: float,
    min_distance_cm: int,
    max_distance_cm: int,
    yaw_rad: float,
) -> tuple[FloatArray, FloatArray]:
    """An OBSTACLE_DISTANCE message in MAV_FRAME_BODY_FRD (common.xml: sector ``k`` points
    ``angle_offset + k * increment`` degrees clockwise from the heading; ``max_distance + 1``
    = nothing in range; ``UINT16_MAX`` = not measured) -> (ranges m with ``inf`` for no
    return, NED bearings in radians). ``yaw_rad`` is the vehicle's heading (ATTITUDE.yaw)."""
    d = np.asarray(distances_cm, dtype=float).reshape(-1)
    valid = (d >= min_distance_cm) & (d <= max_distance_cm) & (d != 65535)
    ranges = np.where(valid, d / 100.0, np.inf)
    k = np.arange(len(d))
    bearings = yaw_rad + np.radians(angle_offset_deg + k * increment_deg)
    return ranges, np.asarray(bearings)


def range_points_ned(
    pos_ned_m: npt.ArrayLike, ranges_m: npt.ArrayLike, bearings_rad: npt.ArrayLike
) -> FloatArray:
    """(K, 3) world NED points of the finite returns, at the position's depth."""
    p = np.asarray(pos_ned_m, dtype=float).reshape(3)
    r = np.asarray(ranges_m, dtype=float)
    b = np.asarray(bearings_rad, dtype=float)
    ok = np.isfinite(r)
    r, b = r[ok], b[ok]
    return np.stack([p[0] + r * np.cos(b), p[1] + r * np.sin(b), np.full(len(r), p[2])], axis=1)


def raycast_boxes_reference(
    p_ne: FloatArray, angles_rad: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """:func:`raycast_boxes` as first written, on (R, B, 2) arrays (the tests' reference)."""
    u = np.stack([np.cos(angles_rad), np.sin(angles_rad)], axis=1)  # (R, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / u
        t1 = (lo[None, :, :] - p_ne[None, None, :]) * inv[:, None, :]  # (R, B, 2)
        t2 = (hi[None, :, :] - p_ne[None, None, :]) * inv[:, None, :]
    t1 = np.nan_to_num(t1, nan=-np.inf)
    t2 = np.nan_to_num(t2, nan=np.inf)
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    axis = np.argmax(tmin, axis=2)  # (R, B): the slab entered last gives the face
    t_in = np.max(tmin, axis=2)
    t_out = np.min(tmax, axis=2)
    hit = (t_out >= t_in) & (t_in > 1e-9)
    t = np.where(hit, t_in, np.inf)
    best = np.argmin(t, axis=1)
    rows = np.arange(len(angles_rad))
    r = t[rows, best]
    ax = axis[rows, best]
    n = np.zeros((len(angles_rad), 2))
    n[rows, ax] = -np.sign(u[rows, ax])
    n[~np.isfinite(r)] = 0.0
    return r, n


def raycast_boxes(
    p_ne: FloatArray, angles_rad: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(ranges (R,), outward face normals (R, 2)) of rays from ``p_ne`` along ``angles_rad``
    into the 2D boxes ``lo``/``hi`` (B, 2) (slab method; ``inf`` and zero normal on a miss or
    when the origin is inside a box). Per axis on (R, B) arrays (reductions over a trailing
    axis of 2 cost more than the elementwise min/max); equal to
    :func:`raycast_boxes_reference`."""
    ang = np.asarray(angles_rad, dtype=float)
    c, s = np.cos(ang), np.sin(ang)
    with np.errstate(divide="ignore", invalid="ignore"):
        ix, iy = (1.0 / c)[:, None], (1.0 / s)[:, None]
        t1x, t2x = (lo[:, 0] - p_ne[0])[None, :] * ix, (hi[:, 0] - p_ne[0])[None, :] * ix
        t1y, t2y = (lo[:, 1] - p_ne[1])[None, :] * iy, (hi[:, 1] - p_ne[1])[None, :] * iy
    # an axis-parallel ray from a slab's plane: 0 * inf = nan, read as the reference does
    if not c.all() and ((lo[:, 0] == p_ne[0]).any() or (hi[:, 0] == p_ne[0]).any()):
        t1x, t2x = np.nan_to_num(t1x, nan=-np.inf), np.nan_to_num(t2x, nan=np.inf)
    if not s.all() and ((lo[:, 1] == p_ne[1]).any() or (hi[:, 1] == p_ne[1]).any()):
        t1y, t2y = np.nan_to_num(t1y, nan=-np.inf), np.nan_to_num(t2y, nan=np.inf)
    tminx, tminy = np.minimum(t1x, t2x), np.minimum(t1y, t2y)
    t_in = np.maximum(tminx, tminy)
    t_out = np.minimum(np.maximum(t1x, t2x), np.maximum(t1y, t2y))
    t = np.where((t_out >= t_in) & (t_in > 1e-9), t_in, np.inf)
    rows = np.arange(len(ang))
    best = np.argmin(t, axis=1) if t.shape[1] else np.zeros(len(ang), dtype=np.intp)
    r = t[rows, best] if t.shape[1] else np.full(len(ang), np.inf)
    n = np.zeros((len(ang), 2))
    if t.shape[1]:
        on_y = tminy[rows, best] > tminx[rows, best]  # argmax of (tmin_x, tmin_y): x on ties
        hit = np.isfinite(r)
        n[:, 0] = np.where(hit & ~on_y, -np.sign(c), 0.0)
        n[:, 1] = np.where(hit & on_y, -np.sign(s), 0.0)
    return r, n


_SUBRAY_OFFSETS: dict[tuple[int, float], FloatArray] = {}


def _subray_offsets(m: int, width_rad: float) -> FloatArray:
    """The ``m`` sub-ray bearings across a sector of ``width_rad``, about its centre (cached:
    a loop's scans all have the same sector width)."""
    key = (m, width_rad)
    hit = _SUBRAY_OFFSETS.get(key)
    if hit is not None:
        return hit
    offs = np.asarray((np.arange(m) - (m - 1) / 2.0) * (width_rad / m), dtype=np.float64)
    offs.setflags(write=False)
    if len(_SUBRAY_OFFSETS) < 64:
        _SUBRAY_OFFSETS[key] = offs
    return offs


def update_ranges(
    s: EstimatorState,
    ranges_m: npt.ArrayLike,
    bearings_rad: npt.ArrayLike,
    boxes_ned_m: npt.ArrayLike,
    cfg: EstimatorConfig,
    *,
    sector_width_rad: float | None = None,
    occluders_ne_m: npt.ArrayLike | None = None,
    occluder_radius_m: npt.ArrayLike | None = None,
    range_max_m: float = math.inf,
) -> tuple[EstimatorState, int]:
    """Fuse a horizontal range scan against the known obstacle boxes ((B, 2, 3) NED min/max
    corners); returns the new state and how many returns were fused (0: unchanged). See the
    module docstring for the model.

    ``ranges_m`` holds every sector of the scan, inf where nothing was in range; with the
    sensor's ``range_max_m`` a scan match is also checked against the sectors without a
    return (:func:`free_space_misses`).

    ``occluders_ne_m`` ((K, 2) north/east, e.g. the other drones' poses from the bus) with
    ``occluder_radius_m`` (scalar or (K,): the body plus the relative position's uncertainty)
    are discs the map does not hold: a return whose sector meets one, no farther than its far
    side, may be that disc and is not fused (:func:`occluded`)."""
    r = np.asarray(ranges_m, dtype=float).reshape(-1)
    b = np.asarray(bearings_rad, dtype=float).reshape(-1)
    boxes = np.asarray(boxes_ned_m, dtype=float).reshape(-1, 2, 3)
    if len(r) != len(b):
        raise ValueError(f"ranges_m ({len(r)}) and bearings_rad ({len(b)}) differ in length")
    if not len(boxes) or not len(r):
        return s, 0
    width = (
        sector_width_rad
        if sector_width_rad is not None
        else (float(np.median(np.abs(np.diff(b)))) if len(b) > 1 else np.radians(5.0))
    )
    finite = np.isfinite(r) & np.isfinite(b)  # (a NaN heading from the link: not a bearing)
    if not finite.any():  # nothing in range: nothing to fuse
        return s, 0
    r_all, b_all = r, b
    if not finite.all():  # only sectors with a return are fused: cast only those
        r, b = r[finite], b[finite]
    p = s.x[0:3]
    # boxes that the horizontal scan plane cuts (0.5 m away from their top and bottom)
    cut = (boxes[:, 0, 2] < p[2] - 0.5) & (boxes[:, 1, 2] > p[2] + 0.5)
    if not cut.any():
        return s, 0
    lo, hi = boxes[cut, 0, :2], boxes[cut, 1, :2]
    Ppp = s.P[0:2, 0:2]
    if _largest_sigma_m(Ppp) > cfg.match_above_sigma_m:
        wide = extended_returns(r_all, b_all, width, cfg.match_min_extent_m)
        if int(wide.sum()) < cfg.match_min_inliers:
            return s, 0
        m = match_scan(p[:2], Ppp, r_all[wide], b_all[wide], lo, hi, cfg)
        if m is None:
            return s, 0
        if math.isfinite(range_max_m):
            ok_b = np.isfinite(b_all)
            misses, predicted = free_space_misses(
                p[:2] + m.offset, r_all[ok_b], b_all[ok_b], lo, hi, width, range_max_m, cfg
            )
            if misses > max(cfg.match_max_misses, cfg.match_max_miss_frac * predicted):
                return s, 0
        return _fuse_match(s, m, cfg)
    if occluders_ne_m is not None:
        hidden = occluded(p[:2], r, b, occluders_ne_m, occluder_radius_m, width)
        if hidden.any():
            r, b = r[~hidden], b[~hidden]
            if not len(r):
                return s, 0
    m_sub = cfg.sector_subrays
    ang = (b[:, None] + _subray_offsets(m_sub, width)[None, :]).reshape(-1)
    rr, nn = raycast_boxes(p[:2], ang, lo, hi)
    rr = rr.reshape(len(b), m_sub)
    k_min = np.argmin(rr, axis=1)
    rows = np.arange(len(b))
    r_hat = rr[rows, k_min]
    n = nn.reshape(len(b), m_sub, 2)[rows, k_min]
    a = ang.reshape(len(b), m_sub)[rows, k_min]
    cos_inc = -(n[:, 0] * np.cos(a) + n[:, 1] * np.sin(a))  # of the incidence (> 0: a hit)
    ok = np.isfinite(r) & np.isfinite(r_hat) & (cos_inc > 0.2)
    if not ok.any():
        return s, 0
    idx = np.nonzero(ok)[0]
    J = n[idx] / cos_inc[idx, None]  # (K, 2) dr/dp = -n / (n . u)
    y = r[idx] - r_hat[idx]
    tan_inc = np.sqrt(np.maximum(1.0 - cos_inc[idx] ** 2, 0.0)) / cos_inc[idx]
    sig = cfg.range_sigma_m + cfg.yaw_sigma_rad * r[idx] * tan_inc
    S = np.einsum("ij,ij->i", J @ Ppp, J) + sig * sig
    keep = y * y / S <= cfg.range_gate_chi2
    idx, J, y, sig = idx[keep], J[keep], y[keep], sig[keep]
    if not len(idx):
        return s, 0
    if len(idx) > cfg.max_range_rows:
        pick = np.linspace(0, len(idx) - 1, cfg.max_range_rows).round().astype(int)
        J, y, sig = J[pick], y[pick], sig[pick]
    x, P = _range_update(s.x, s.P, J, y, sig * sig)
    return replace(s, x=x, P=P), len(y)


def _largest_sigma_m(P2: FloatArray) -> float:
    """The 1-sigma length of a 2x2 covariance's major axis."""
    a, b, c = float(P2[0, 0]), float(P2[0, 1]), float(P2[1, 1])
    return math.sqrt(max(0.5 * (a + c) + math.sqrt(0.25 * (a - c) ** 2 + b * b), 0.0))


def endpoint_distance(
    pts_ne_m: FloatArray, dirs: FloatArray, lo: FloatArray, hi: FloatArray
) -> FloatArray:
    """How far range returns' end points (``pts_ne_m`` ``(..., K, 2)``, their rays' unit
    directions ``dirs`` (K, 2)) are from ending on the 2D boxes ``lo``/``hi`` (B, 2): outside
    every box the distance to the nearest one, unless that box lies behind the end point
    along the ray (the ray would have met it first: inf); inside a box the distance back
    along the ray to where it entered (an end point near a box's far face is ~a box width
    off, not near). ``(..., K)``; inf without boxes."""
    if not len(lo):
        return np.full(pts_ne_m.shape[:-1], np.inf)
    px, py = pts_ne_m[..., 0, None], pts_ne_m[..., 1, None]
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)  # (B, 2) centres and half sizes
    ax, ay = px - c[:, 0], py - c[:, 1]  # (..., K, B) from the centres
    ox = np.maximum(np.abs(ax) - h[:, 0], 0.0)  # outside by, per axis
    oy = np.maximum(np.abs(ay) - h[:, 1], 0.0)
    # (K, 1): broadcast over the boxes; an axis-parallel ray never leaves by that axis
    ux = np.where(dirs[:, 0] == 0.0, 1e-12, dirs[:, 0])[:, None]
    uy = np.where(dirs[:, 1] == 0.0, 1e-12, dirs[:, 1])[:, None]
    iux, iuy = 1.0 / ux, 1.0 / uy
    # inside: back along the ray to the face it entered by (the one facing the sensor)
    back = np.minimum(
        (ax + np.where(ux > 0, h[:, 0], -h[:, 0])) * iux,
        (ay + np.where(uy > 0, h[:, 1], -h[:, 1])) * iuy,
    )
    d = np.sqrt(ox * ox + oy * oy)
    outside = d > 0
    # outside, the box's nearest point must not lie behind the end point along the ray (by
    # more than a return's rounding): the ray would have ended on that box first
    behind = np.copysign(ox, ax) * ux + np.copysign(oy, ay) * uy > 0.1
    d = np.where(outside, np.where(behind, np.inf, d), back)
    out: FloatArray = d.min(axis=-1)
    return out


@dataclass(frozen=True)
class ScanMatch:
    """A scan match (:func:`match_scan`): offsets from the estimate it started from."""

    offset: FloatArray  # (2,) the best offset (with the prior)
    inliers: npt.NDArray[np.bool_]  # (N,) the returns that end on a box there
    fix_offset: FloatArray  # (2,) the scan's own position fix: its likelihood's mean ...
    fix_cov: FloatArray  # (2, 2) ... and covariance (inflated by match_cov_scale)


_MATCH_FINE = np.stack(
    np.meshgrid(np.arange(-4, 5) * 0.1, np.arange(-4, 5) * 0.1, indexing="ij"), axis=-1
).reshape(-1, 2)
_MATCH_POINTS = 36  # end points scored on the coarse grid (spread over the scan)


def match_scan(
    p_ne_m: FloatArray,
    P_ne: FloatArray,
    ranges_m: FloatArray,
    bearings_rad: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    cfg: EstimatorConfig,
) -> ScanMatch | None:
    """Where in the position's uncertainty the scan fits the map (:class:`ScanMatch`), or
    None when no place is clearly best or too few returns fit.

    A correlative scan match (Olson, "Real-time correlative scan matching", ICRA 2009): the
    returns' end points are shifted over a grid of offsets within 3 sigma of the estimate
    (``match_step_m``, at most ``match_max_m``), each offset scored by a truncated quadratic
    of the end points' distances to the boxes (``match_endpoint_sigma_m``, cut at
    ``match_inlier_m``: a return the map does not explain, another drone's, costs the same
    wherever it lands) plus the prior's Mahalanobis term; the best cell is refined on a
    0.1 m grid. The match is refused when another local minimum of the cost more than 1 m
    away is within ``match_margin`` of the best (two places fit: repeated boxes), and when
    fewer than ``match_min_inliers`` returns fit.

    Why: the range rows are linearised about the estimate. From a GPS-level estimate (1-2 m
    off) a sector's return is often compared with another face or box than the one it hit,
    and the update can settle on a wrong place with a small sigma (measured on the stub:
    errors of 2-6 m at sigma 0.1-0.9 m for 10-25 s after the first scans of a box). The
    match finds which faces the returns hit first; the update is then linearised there."""
    n = len(ranges_m)
    if n < cfg.match_min_inliers:
        return None
    U = np.empty((n, 2))
    U[:, 0], U[:, 1] = np.cos(bearings_rad), np.sin(bearings_rad)
    E = p_ne_m[None, :] + ranges_m[:, None] * U
    sn, se = math.sqrt(max(float(P_ne[0, 0]), 0.0)), math.sqrt(max(float(P_ne[1, 1]), 0.0))
    hn, he = min(3.0 * sn, cfg.match_max_m), min(3.0 * se, cfg.match_max_m)
    # only the boxes that an end point could reach
    reach = max(hn, he) + cfg.match_inlier_m
    e_lo, e_hi = E.min(axis=0) - reach, E.max(axis=0) + reach
    near = (hi[:, 0] >= e_lo[0]) & (lo[:, 0] <= e_hi[0]) & (hi[:, 1] >= e_lo[1])
    near &= lo[:, 1] <= e_hi[1]
    if not near.any():
        return None
    lo, hi = lo[near], hi[near]
    step = cfg.match_step_m
    kn, ke = math.ceil(hn / step), math.ceil(he / step)
    gn = np.arange(-kn, kn + 1) * step
    ge = np.arange(-ke, ke + 1) * step
    grid = np.stack(np.meshgrid(gn, ge, indexing="ij"), axis=-1).reshape(-1, 2)
    try:
        Pinv = np.linalg.inv(P_ne)
    except np.linalg.LinAlgError:
        return None
    s2 = cfg.match_endpoint_sigma_m**2
    c2 = cfg.match_inlier_m**2

    def fit(offsets: FloatArray, pts: FloatArray, dirs: FloatArray) -> FloatArray:
        d = endpoint_distance(pts[None, :, :] + offsets[:, None, :], dirs, lo, hi)
        out: FloatArray = np.minimum(d * d, c2).sum(axis=1) / s2
        return out

    def prior(offsets: FloatArray) -> FloatArray:
        out: FloatArray = np.einsum("gi,ij,gj->g", offsets, Pinv, offsets)
        return out

    sub, sub_u = E, U
    if n > _MATCH_POINTS:
        pick = np.linspace(0, n - 1, _MATCH_POINTS).round().astype(int)
        sub, sub_u = E[pick], U[pick]
    fit_c = fit(grid, sub, sub_u) * (n / len(sub))
    c = fit_c + prior(grid)
    best = int(np.argmin(c))
    # another local minimum (lower than its 8 neighbours) more than 1 m away, nearly as good
    cg = np.pad(c.reshape(len(gn), len(ge)), 1, constant_values=np.inf)
    core = cg[1:-1, 1:-1]
    is_min = np.ones(core.shape, dtype=bool)
    for dn in (-1, 0, 1):
        for de in (-1, 0, 1):
            if dn or de:
                is_min &= core <= cg[1 + dn : cg.shape[0] - 1 + dn, 1 + de : cg.shape[1] - 1 + de]
    far = np.hypot(*(grid - grid[best]).T) > 1.0
    rivals = c[is_min.reshape(-1) & far]
    if len(rivals) and float(rivals.min()) - float(c[best]) < cfg.match_margin:
        return None
    fine = grid[best] + _MATCH_FINE
    fit_f = fit(fine, E, U)
    offset = fine[int(np.argmin(fit_f + prior(fine)))]
    inliers = endpoint_distance(E + offset, U, lo, hi) <= cfg.match_inlier_m
    if int(inliers.sum()) < cfg.match_min_inliers:
        return None
    # the measurement: mean and covariance of the fit's likelihood (no prior) over both grids
    # (Olson 2009, sec. IV-C), each cell weighted by its area; the coarse cells the fine grid
    # covers are left out
    outer = (np.abs(grid - grid[best]) > 0.45).any(axis=1)
    pts = np.concatenate([fine, grid[outer]])
    f = np.concatenate([fit_f, fit_c[outer]])
    w = np.exp(-0.5 * (f - f.min())) * np.concatenate(
        [np.full(len(fine), 0.01), np.full(int(outer.sum()), step * step)]
    )
    w /= w.sum()
    mu = w @ pts
    dev = pts - mu
    cov = (dev * w[:, None]).T @ dev
    cov = cov * cfg.match_cov_scale + np.eye(2) * 0.05**2
    return ScanMatch(offset=offset, inliers=inliers, fix_offset=mu, fix_cov=cov)


def occluded(
    origin_ne_m: npt.ArrayLike,
    ranges_m: FloatArray,
    bearings_rad: FloatArray,
    centres_ne_m: npt.ArrayLike,
    radius_m: npt.ArrayLike | None,
    sector_width_rad: float,
) -> npt.NDArray[np.bool_]:
    """Which returns (``ranges_m``, ``bearings_rad`` (N,), from ``origin_ne_m``) may come from
    one of the discs (``centres_ne_m`` (K, 2), ``radius_m`` scalar or (K,)): the sector (its
    bearing +- half ``sector_width_rad``) meets the disc's angular extent and the return is no
    farther than the disc's far side. A disc that holds the origin hides every return up to
    its far side.

    Why: another drone in the scan is a return the box map cannot explain, and the per-return
    gate does not catch one that is short of a box by less than 3 sigma: several adjacent
    sectors of one close drone then pull the estimate towards it together. The drones' poses
    are on the bus, so their returns can be left out before the update instead (measured on
    the stub, these discs alone, before the scan match existed: 8- and 16-drone flights went
    from 0.45 and 0.46 x the raw error to 0.30 and 0.37 x). The loop passes them only once the
    estimate has locked on: from a GPS-level sigma the discs would be 5-7 m wide."""
    c = np.asarray(centres_ne_m, dtype=float).reshape(-1, 2)
    n = len(ranges_m)
    if not len(c) or not n:
        return np.zeros(n, dtype=bool)
    rad = np.broadcast_to(np.asarray(0.5 if radius_m is None else radius_m, dtype=float), (len(c),))
    o = np.asarray(origin_ne_m, dtype=float).reshape(2)
    dn, de = c[:, 0] - o[0], c[:, 1] - o[1]
    dist = np.hypot(dn, de)
    phi = np.arctan2(de, dn)
    half = np.where(dist > rad, np.arcsin(np.minimum(rad / np.maximum(dist, 1e-9), 1.0)), math.pi)
    off = np.abs((bearings_rad[:, None] - phi[None, :] + math.pi) % (2.0 * math.pi) - math.pi)
    hit = (off <= half[None, :] + 0.5 * sector_width_rad) & (
        ranges_m[:, None] <= (dist + rad)[None, :]
    )
    out: npt.NDArray[np.bool_] = hit.any(axis=1)
    return out


def extended_returns(
    ranges_m: FloatArray, bearings_rad: FloatArray, sector_width_rad: float, min_extent_m: float
) -> npt.NDArray[np.bool_]:
    """Which returns of a scan (every sector in order, inf where nothing) belong to a run of
    adjacent sectors (range steps under 1 m; around the end when the scan covers a full turn)
    whose sure width, ``(sectors - 2) x sector width x mean range``, is at least
    ``min_extent_m``: something wider than a drone.

    Why: a drone 0.5 m in radius fills up to three 5-degree sectors at 9 m; a scan match fed
    only such returns could place them on box faces from some offset of a GPS-level estimate
    (seen on the stub: four returns of two drones, no box in range, fitted 3.5 m off, a wrong
    lock that stayed for 20 s). The match uses the wide runs only: boxes seen over a metre and
    more."""
    n = len(ranges_m)
    out = np.zeros(n, dtype=bool)
    fin = np.isfinite(ranges_m) & np.isfinite(bearings_rad)
    if not fin.any():
        return out
    circular = n * sector_width_rad >= 2.0 * math.pi - 1e-6
    r = ranges_m.tolist()
    ok = fin.tolist()
    # runs of adjacent returns; a circular scan starts after a gap (if it has one)
    start = 0
    if circular and not all(ok):
        start = (ok.index(False) + 1) % n
    idx = [(start + k) % n for k in range(n)] if circular else list(range(n))
    run: list[int] = []

    def close(run: list[int]) -> None:
        if len(run) >= 3:
            mean_r = sum(r[i] for i in run) / len(run)
            if (len(run) - 2) * sector_width_rad * mean_r >= min_extent_m:
                out[run] = True

    for i in idx:
        if ok[i] and run and abs(r[i] - r[run[-1]]) < 1.0:
            run.append(i)
        else:
            close(run)
            run = [i] if ok[i] else []
    close(run)
    return out


def free_space_misses(
    p_ne_m: FloatArray,
    ranges_m: FloatArray,
    bearings_rad: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    sector_width_rad: float,
    range_max_m: float,
    cfg: EstimatorConfig,
) -> tuple[int, int]:
    """(sectors where the map, seen from ``p_ne_m``, puts a box in range but the scan has no
    return there or one beyond it by more than ``match_inlier_m``; sectors where the map puts a
    box in range). A return short of the box is no contradiction (something in front of it).

    Why: the scan match scores where the returns end, not where they do not. Returns of other
    drones alone could be placed on box faces by some offset of a GPS-level estimate (seen on
    the stub: four returns of two drones 9-10 m away, no box in range, fitted 3.5 m off); from
    such a place the map predicts boxes in sectors that saw nothing."""
    m = cfg.sector_subrays
    ang = (bearings_rad[:, None] + _subray_offsets(m, sector_width_rad)[None, :]).reshape(-1)
    rr, _ = raycast_boxes(p_ne_m, ang, lo, hi)
    r_hat = rr.reshape(len(bearings_rad), m).min(axis=1)
    predicted = r_hat < range_max_m - cfg.match_inlier_m
    misses = predicted & ~(ranges_m <= r_hat + cfg.match_inlier_m)  # inf: no return
    return int(misses.sum()), int(predicted.sum())


def _fuse_match(
    s: EstimatorState, m: ScanMatch, cfg: EstimatorConfig
) -> tuple[EstimatorState, int]:
    """The scan match as a north/east position fix of the vehicle (truth-relative like every
    range return: ``H = [I2 0]``, no bias), gated like a GPS fix; returns the state and the
    number of returns behind the fix (0: dropped)."""
    y = m.fix_offset  # z - H x: the fix is the estimate plus the offset
    if not (np.isfinite(y).all() and np.isfinite(m.fix_cov).all()):
        return s, 0
    PHt = s.P[:, 0:2]
    S = PHt[0:2] + m.fix_cov
    try:
        Sinv_y = np.linalg.solve(S, y)
    except np.linalg.LinAlgError:
        return s, 0
    if float(y @ Sinv_y) > cfg.gate_chi2:
        return s, 0
    K = np.linalg.solve(S, PHt.T).T  # P H^T S^-1 (S symmetric)
    P_new = s.P - K @ PHt.T
    return replace(s, x=s.x + K @ y, P=0.5 * (P_new + P_new.T)), int(m.inliers.sum())


def _range_update(
    x: FloatArray, P: FloatArray, J: FloatArray, y: FloatArray, r_var: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The Kalman update with ``H = [J 0]`` (rows touch only north/east: ``J`` (K, 2)), the
    innovation ``y`` (K,) and ``R = diag(r_var)``, in information form on the 2 x 2 block:
    with ``L = J^T R^-1 J`` and ``b = J^T R^-1 y``, the push-through identity
    ``J^T (J P_nn J^T + R)^-1 = (I + L P_nn)^-1 J^T R^-1`` turns the gain's K x K solve
    into the inverse of ``M = I + L P_nn`` (2 x 2, invertible: ``L`` is semidefinite and
    ``P_nn`` definite): ``x + P_:n M^-1 b`` and ``P - P_:n M^-1 L P_n:``, symmetrised. That
    is filterpy's ``update`` (Joseph form) for the optimal gain, to ~1e-12 (tested), in a
    few numpy calls on (9, 2) arrays whatever the number of rows."""
    w = 1.0 / r_var
    Jw = J * w[:, None]
    (l00, l01), (_, l11) = (Jw.T @ J).tolist()
    b0, b1 = (Jw.T @ y).tolist()
    (p00, p01), (p10, p11) = P[0:2, 0:2].tolist()
    # M = I + L P_nn and its inverse, on floats
    m00, m01 = 1.0 + l00 * p00 + l01 * p10, l00 * p01 + l01 * p11
    m10, m11 = l01 * p00 + l11 * p10, 1.0 + l01 * p01 + l11 * p11
    det = m00 * m11 - m01 * m10
    i00, i01, i10, i11 = m11 / det, -m01 / det, -m10 / det, m00 / det
    # G = M^-1 L (2 x 2) and M^-1 b
    G = np.array(
        [
            [i00 * l00 + i01 * l01, i00 * l01 + i01 * l11],
            [i10 * l00 + i11 * l01, i10 * l01 + i11 * l11],
        ]
    )
    Pn = P[:, 0:2]  # (9, 2): P H2^T
    dx = Pn @ np.array([i00 * b0 + i01 * b1, i10 * b0 + i11 * b1])
    P_new = P - Pn @ G @ Pn.T
    return x + dx, 0.5 * (P_new + P_new.T)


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
