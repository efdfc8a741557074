"""Losses against finite differences; the adaptive-delta formula at known points."""

import numpy as np
import pytest

from mavswarm.planning.costs import LOSSES, loss_grad, loss_value
from mavswarm.planning.delta import adaptive_delta, fov_overlap

E = np.array([-3.7, -1.2, -0.999, -0.6, -0.3, -0.01, 0.02, 0.4, 0.55, 0.8, 1.3, 2.5, 10.0])


@pytest.mark.parametrize("name", LOSSES)
@pytest.mark.parametrize("delta", [0.5, 1.0, 2.0])
def test_gradient_matches_finite_differences(name, delta):
    h = 1e-6
    # keep away from the kinks (0 for L1, +-delta for Huber)
    e = E[(np.abs(E) > 1e-3) & (np.abs(np.abs(E) - delta) > 1e-3)]
    fd = (loss_value(e + h, name, delta) - loss_value(e - h, name, delta)) / (2 * h)
    np.testing.assert_allclose(loss_grad(e, name, delta), fd, rtol=1e-5, atol=1e-6)


def test_paper_forms():
    np.testing.assert_allclose(loss_value([2.0], "mse"), [4.0])  # (x - y)^2, no 1/2
    np.testing.assert_allclose(loss_value([0.5, 3.0], "huber", 1.0), [0.125, 2.5])
    np.testing.assert_allclose(loss_value([0.0, 1.0], "logcosh"), [0.0, np.log(np.cosh(1.0))])
    np.testing.assert_allclose(loss_value([800.0], "logcosh"), [800.0 - np.log(2.0)])  # no inf
    assert loss_grad([0.0], "l1")[0] == 0.0
    # Huber is continuous at |e| = delta
    d = 0.7
    assert loss_value([d - 1e-9], "huber", d)[0] == pytest.approx(loss_value([d], "huber", d)[0])


def test_huber_per_element_delta_broadcasts():
    g = loss_grad(np.array([[3.0, 3.0], [3.0, 0.1]]), "huber", np.array([[0.5], [1.0]]))
    np.testing.assert_allclose(g, [[0.5, 0.5], [1.0, 0.1]])


def test_unknown_loss_is_rejected():
    with pytest.raises(ValueError, match="unknown loss"):
        loss_value([1.0], "l3")  # type: ignore[arg-type]


@pytest.mark.parametrize("dims", [2, 3])
@pytest.mark.parametrize(("alpha", "beta"), [(1, 1), (2, 1), (4, 1), (1, 2)])
def test_delta_without_obstacle_is_half_the_fov_edge(dims, alpha, beta):
    for d in (1.0, 2.0, 5.0):
        assert adaptive_delta(0.0, d, dims, alpha, beta) == pytest.approx(d / 2)


def test_delta_known_values():
    # 2D, d = 2, F = 4
    assert adaptive_delta(4.0, 2.0, 2, 1, 1) == pytest.approx(4 / 8 * 1.0)
    assert adaptive_delta(2.0, 2.0, 2, 4, 1) == pytest.approx(4 / 12)
    assert adaptive_delta(0.5, 2.0, 2, 1, 2) == pytest.approx(4 / 4.25)
    # beta = 2 shrinks delta *less* than beta = 1 when F∩O < 1
    assert adaptive_delta(0.5, 2.0, 2, 1, 2) > adaptive_delta(0.5, 2.0, 2, 1, 1)
    # 3D, d = 2, F = 8; and the paper's K = 1 cube (d = 1)
    assert adaptive_delta(8.0, 2.0, 3, 4, 1) == pytest.approx(8 / 40)
    assert adaptive_delta(1.0, 1.0, 3, 1, 1) == pytest.approx(0.25)
    # monotone decreasing in the overlap
    o = np.linspace(0, 4, 50)
    assert (np.diff(adaptive_delta(o, 2.0, 2, 2, 1)) < 0).all()


def test_fov_overlap_area_and_volume():
    boxes2 = np.array(
        [
            [[0.5, 0.5], [1.5, 1.5]],  # fully inside a FoV at (1, 1), edge 2
            [[1.5, -5.0], [9.0, 5.0]],  # cut to 0.5 x 2
            [[5.0, 5.0], [6.0, 6.0]],
        ]
    )  # outside
    ov = fov_overlap([[1.0, 1.0]], boxes2, 2.0, 2)
    np.testing.assert_allclose(ov, [[1.0, 1.0, 0.0]])
    boxes3 = np.array([[[0.0, 0.0, 0.0], [1.0, 1.0, 10.0]]])
    np.testing.assert_allclose(fov_overlap([[0.5, 0.5, 5.0]], boxes3, 2.0, 3), [[2.0]])
    with pytest.raises(ValueError, match="dims"):
        fov_overlap([[0.0, 0.0]], boxes2, 2.0, 4)
