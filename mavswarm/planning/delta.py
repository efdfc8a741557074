"""Adaptive Huber delta from the obstacle area (2D) or volume (3D) inside the field of view.

Reference: Ganesan et al., sections "Adaptively Choosing delta - 2D" and "- 3D":
``delta = F / (F + alpha * (F ∩ O)^beta) * d / 2`` where the field of view (FoV) is the square
(2D) or cube (3D) of edge ``d`` centred on the drone, ``F = d^dims`` its area or volume and
``F ∩ O`` the area/volume of the obstacle boxes clipped to it. Obstacles are assumed not to
overlap each other (their clipped measures are summed).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def fov_overlap(
    pos_m: npt.ArrayLike, boxes_m: npt.ArrayLike, fov_m: float, dims: int
) -> FloatArray:
    """(N, K) area (dims=2) or volume (dims=3) of each box clipped to each drone's FoV.

    ``pos_m`` is (N, >=dims), ``boxes_m`` (K, 2, >=dims) min/max corners; only the first
    ``dims`` coordinates are used.
    """
    if dims not in (2, 3):
        raise ValueError(f"dims must be 2 or 3, got {dims}")
    if fov_m <= 0:
        raise ValueError(f"fov_m must be > 0, got {fov_m}")
    x = np.atleast_2d(np.asarray(pos_m, dtype=float))[:, :dims]
    b = np.asarray(boxes_m, dtype=float)
    if b.size == 0:
        return np.zeros((len(x), 0))
    b = b.reshape(-1, 2, b.shape[-1])[:, :, :dims]
    h = 0.5 * fov_m
    lo = np.maximum(x[:, None, :] - h, b[None, :, 0, :])
    hi = np.minimum(x[:, None, :] + h, b[None, :, 1, :])
    return np.prod(np.clip(hi - lo, 0.0, None), axis=2)


def adaptive_delta(
    overlap: npt.ArrayLike, fov_m: float, dims: int, alpha: float, beta: float
) -> FloatArray:
    """The paper's delta for a total obstacle measure ``overlap`` (= F ∩ O) inside the FoV."""
    if dims not in (2, 3):
        raise ValueError(f"dims must be 2 or 3, got {dims}")
    if fov_m <= 0 or alpha < 0 or beta <= 0:
        raise ValueError(f"need fov_m > 0, alpha >= 0, beta > 0; got {fov_m}, {alpha}, {beta}")
    f = fov_m**dims
    o = np.clip(np.asarray(overlap, dtype=float), 0.0, f)
    return np.asarray(f / (f + alpha * o**beta) * (0.5 * fov_m), dtype=float)
