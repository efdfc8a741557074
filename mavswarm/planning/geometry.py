"""Vectorised segment tests used by the simulation and the safety filter.

Drones are points against obstacles: a move collides when its straight segment enters the
*open* interior of a box (sliding along a face or through a corner does not). Between drones,
the closest approach of two points moving linearly over the same tick is exact.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
_EPS = 1e-9


def segments_hit_boxes(p0: FloatArray, p1: FloatArray, boxes_m: FloatArray) -> BoolArray:
    """(M, K): does segment m (p0[m] -> p1[m], (M, D)) enter the open interior of box k?"""
    m, dims = p0.shape
    b = np.asarray(boxes_m, dtype=float)
    if not b.size:
        return np.zeros((m, 0), dtype=bool)
    lo = b[:, 0, :dims][None]
    hi = b[:, 1, :dims][None]
    a = p0[:, None, :]
    v = (p1 - p0)[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - a) / v
        t2 = (hi - a) / v
    still = np.abs(v) < _EPS
    inside = (a > lo + _EPS) & (a < hi - _EPS)
    tmin = np.where(still, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    tmax = np.where(still, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    enter = np.maximum(tmin.max(axis=2), 0.0)
    leave = np.minimum(tmax.min(axis=2), 1.0)
    return np.asarray(leave - enter > _EPS)


def closest_approach(a0: FloatArray, a1: FloatArray, b0: FloatArray, b1: FloatArray) -> FloatArray:
    """Minimum distance over t in [0, 1] between a(t) = a0 + t (a1 - a0) and b(t) (broadcast)."""
    r0 = a0 - b0
    dr = (a1 - a0) - (b1 - b0)
    den = np.sum(dr * dr, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(den > _EPS, -np.sum(r0 * dr, axis=-1) / den, 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.asarray(np.linalg.norm(r0 + t[..., None] * dr, axis=-1))
