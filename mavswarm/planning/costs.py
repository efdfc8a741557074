"""Per-coordinate loss functions of the potential-field planner and their gradients.

Reference: Ganesan et al., section "Potential Field Planner - 2D", equations for the L1, MSE,
log-cosh and Huber losses. Every function works element-wise on the coordinate error
``e = x - y`` (any shape); the cost of a position is the *sum* over coordinates (see
``docs/planning.md`` for why the sum, not the mean). MSE is the paper's ``(x - y)^2`` (no 1/2);
Huber is the paper's ``0.5 e^2`` inside ``|e| < delta`` and ``delta (|e| - delta/2)`` outside.
``delta`` may be a scalar or an array that broadcasts against ``e``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
LossName = Literal["l1", "mse", "logcosh", "huber"]
LOSSES: tuple[LossName, ...] = ("l1", "mse", "logcosh", "huber")
_LOG2 = float(np.log(2.0))


def _check(name: str) -> None:
    if name not in LOSSES:
        raise ValueError(f"unknown loss {name!r}; expected one of {list(LOSSES)}")


def loss_value(e: npt.ArrayLike, name: LossName, delta: npt.ArrayLike = 1.0) -> FloatArray:
    """Element-wise loss of the coordinate error ``e``."""
    _check(name)
    x = np.asarray(e, dtype=float)
    if name == "l1":
        return np.abs(x)
    if name == "mse":
        return x * x
    if name == "logcosh":
        a = np.abs(x)
        return a + np.log1p(np.exp(-2.0 * a)) - _LOG2  # overflow-free log(cosh(x))
    d = np.asarray(delta, dtype=float)
    a = np.abs(x)
    return np.where(a < d, 0.5 * x * x, d * (a - 0.5 * d))


def loss_grad(e: npt.ArrayLike, name: LossName, delta: npt.ArrayLike = 1.0) -> FloatArray:
    """Element-wise derivative d loss / d e (L1 uses sign(0) = 0)."""
    _check(name)
    x = np.asarray(e, dtype=float)
    if name == "l1":
        return np.sign(x)
    if name == "mse":
        return 2.0 * x
    if name == "logcosh":
        return np.tanh(x)
    d = np.asarray(delta, dtype=float)
    return np.clip(x, -d, d)
