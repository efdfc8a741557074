"""Geodetic projection: round trip and known distances."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from mavswarm.geo import (
    EARTH_RADIUS_M,
    deg_to_e7,
    latlon_to_ne,
    latlon_to_ne_float,
    ne_to_latlon,
    ne_to_latlon_float,
)

HOME = (47.397742, 8.545594)


@given(st.floats(-5000, 5000), st.floats(-5000, 5000), st.floats(-80, 80), st.floats(-179, 179))
def test_round_trip(north: float, east: float, lat0: float, lon0: float) -> None:
    lat, lon = ne_to_latlon(north, east, lat0, lon0)
    n2, e2 = latlon_to_ne(lat, lon, lat0, lon0)
    assert abs(float(n2) - north) < 1e-3
    assert abs(float(e2) - east) < 1e-3


def test_one_degree_of_latitude() -> None:
    lat, lon = ne_to_latlon(np.radians(1.0) * EARTH_RADIUS_M, 0.0, *HOME)
    assert abs(float(lat) - (HOME[0] + 1.0)) < 1e-9
    assert abs(float(lon) - HOME[1]) < 1e-9


def test_vectorised_and_origin() -> None:
    lat, lon = ne_to_latlon(np.zeros(3), np.array([0.0, 10.0, -10.0]), *HOME)
    assert lat.shape == (3,)
    assert float(lat[0]) == HOME[0]
    assert float(lon[1]) > HOME[1] > float(lon[2])


def test_e7_rounding() -> None:
    assert deg_to_e7(47.3977421).tolist() == 473977421
    assert deg_to_e7(-0.00000005).tolist() in (0, -1)


def test_the_float_conversion_equals_the_array_one() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        lat0, lon0 = float(rng.uniform(-80, 80)), float(rng.uniform(-180, 180))
        lat = lat0 + float(rng.normal(0, 0.02))
        lon = lon0 + float(rng.normal(0, 0.02))
        n, e = latlon_to_ne(np.array([lat]), np.array([lon]), lat0, lon0)
        nf, ef = latlon_to_ne_float(lat, lon, lat0, lon0)
        assert abs(nf - float(n[0])) < 1e-6
        assert abs(ef - float(e[0])) < 1e-6
    assert latlon_to_ne_float(10.0, 20.0, 10.0, 20.0) == (0.0, 0.0)


def test_the_float_inverse_equals_the_array_one_and_the_frame_uses_it() -> None:
    from mavswarm.onboard.task import LocalFrame
    from mavswarm.scenario import Home

    rng = np.random.default_rng(4)
    for _ in range(200):
        lat0, lon0 = float(rng.uniform(-80, 80)), float(rng.uniform(-180, 180))
        n1, e1 = (float(v) for v in rng.normal(0.0, 2000.0, 2))
        lat, lon = ne_to_latlon(np.array([n1]), np.array([e1]), lat0, lon0)
        lat_f, lon_f = ne_to_latlon_float(n1, e1, lat0, lon0)
        assert abs(lat_f - float(lat[0])) < 1e-12
        assert abs(lon_f - float(lon[0])) < 1e-12
        frame = LocalFrame(Home(lat0, lon0, 100.0))
        g = frame.to_geodetic(np.array([n1, e1, -5.0]))
        assert (float(g[0]), float(g[1]), float(g[2])) == (lat_f, lon_f, 105.0)
        np.testing.assert_allclose(frame.to_ned(lat_f, lon_f, 105.0), [n1, e1, -5.0], atol=1e-6)
    assert ne_to_latlon_float(0.0, 0.0, 10.0, 20.0) == (10.0, 20.0)
