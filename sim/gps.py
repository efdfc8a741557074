"""Geodetic conversion around home and GPS-like position noise for the SITL stub.

Conversion: a local tangent plane on the WGS-84 ellipsoid (meridional and prime-vertical radii
of curvature at the home latitude), accurate to centimetres over the few kilometres a swarm
scenario spans; this is the same flat-earth approximation ArduPilot uses for its EKF origin
(``Location::get_distance_NE``) up to the choice of radii.

Noise: each vehicle's reported position error is a first-order Gauss-Markov process (GPS error
is strongly correlated over seconds, not white) with stationary standard deviation
``sigma_m`` horizontally and ``1.5 sigma_m`` vertically, and time constant ``tau_s``.

Barometer: the pressure altitude's error is a scalar process of the same kind per vehicle
(:class:`BaroNoiseConfig`, off by default): a barometer's error is drift (weather,
temperature, the rotors' downwash on its port) correlated over tens of seconds, a few
decimetres over a flight, and does not share the GPS's vertical error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True)
class GeoFrame:
    """Local NED frame anchored at a home position (degrees, metres AMSL)."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float

    @property
    def _radii_m(self) -> tuple[float, float]:
        lat = math.radians(self.lat0_deg)
        s2 = math.sin(lat) ** 2
        r_n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2)  # prime vertical
        r_m = r_n * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2)  # meridional
        return r_m, r_n * math.cos(lat)

    def to_geodetic(self, ned_m: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(N, 3) NED metres -> latitude deg, longitude deg, altitude m AMSL."""
        ned = np.asarray(ned_m, dtype=float).reshape(-1, 3)
        r_m, r_e = self._radii_m
        lat = self.lat0_deg + np.degrees(ned[:, 0] / r_m)
        lon = self.lon0_deg + np.degrees(ned[:, 1] / r_e)
        return lat, lon, self.alt0_m - ned[:, 2]

    def to_ned(
        self,
        lat_deg: FloatArray | float,
        lon_deg: FloatArray | float,
        alt_amsl_m: FloatArray | float,
    ) -> FloatArray:
        """Geodetic -> (N, 3) NED metres."""
        r_m, r_e = self._radii_m
        lat = np.atleast_1d(np.asarray(lat_deg, dtype=float))
        lon = np.atleast_1d(np.asarray(lon_deg, dtype=float))
        alt = np.atleast_1d(np.asarray(alt_amsl_m, dtype=float))
        north = np.radians(lat - self.lat0_deg) * r_m
        east = np.radians(lon - self.lon0_deg) * r_e
        lat_b, _ = np.broadcast_arrays(north, alt)
        return np.stack([north, east, np.broadcast_to(self.alt0_m - alt, lat_b.shape)], axis=1)


@dataclass(frozen=True)
class GpsNoiseConfig:
    sigma_m: float = 0.0  # stationary horizontal standard deviation
    tau_s: float = 5.0  # correlation time
    vertical_factor: float = 1.5
    velocity_sigma_m_s: float = 0.05


def noise_step(
    err_m: FloatArray, cfg: GpsNoiseConfig, dt_s: float, rng: np.random.Generator
) -> FloatArray:
    """Advance the (N, 3) position error by ``dt_s``; pure apart from drawing from ``rng``."""
    if cfg.sigma_m <= 0.0:
        return np.zeros_like(err_m)
    a = math.exp(-dt_s / cfg.tau_s)
    scale = np.array([1.0, 1.0, cfg.vertical_factor]) * cfg.sigma_m * math.sqrt(1.0 - a * a)
    return np.asarray(a * err_m + rng.standard_normal(err_m.shape) * scale)


def initial_noise(n: int, cfg: GpsNoiseConfig, rng: np.random.Generator) -> FloatArray:
    """A draw from the stationary distribution, so that noise does not start at zero."""
    if cfg.sigma_m <= 0.0:
        return np.zeros((n, 3))
    scale = np.array([1.0, 1.0, cfg.vertical_factor]) * cfg.sigma_m
    return np.asarray(rng.standard_normal((n, 3)) * scale)


@dataclass(frozen=True)
class BaroNoiseConfig:
    sigma_m: float = 0.0  # stationary standard deviation of the pressure altitude's error
    tau_s: float = 30.0  # correlation time


def baro_noise_step(
    err_m: FloatArray, cfg: BaroNoiseConfig, dt_s: float, rng: np.random.Generator
) -> FloatArray:
    """Advance the (N,) pressure-altitude error by ``dt_s``; pure apart from drawing from
    ``rng``. Off (``sigma_m`` 0): ``err_m`` itself, the zeros it started as (no work on
    the physics step)."""
    if cfg.sigma_m <= 0.0:
        return err_m
    a = math.exp(-dt_s / cfg.tau_s)
    return np.asarray(
        a * err_m + rng.standard_normal(err_m.shape) * cfg.sigma_m * math.sqrt(1.0 - a * a)
    )


def initial_baro_noise(n: int, cfg: BaroNoiseConfig, rng: np.random.Generator) -> FloatArray:
    """A draw from the stationary distribution."""
    if cfg.sigma_m <= 0.0:
        return np.zeros(n)
    return np.asarray(rng.standard_normal(n) * cfg.sigma_m)
