"""The sorted-sweep vehicle contact search finds exactly the pairs of the all-pairs
definition (closer than two radii, one of them airborne, upper triangle)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from sim import world


def _all_pairs(
    pos: npt.NDArray[np.float64], radius_m: float, airborne: npt.NDArray[np.bool_]
) -> npt.NDArray[np.bool_]:
    diff = pos[:, None, :] - pos[None, :, :]
    close = np.einsum("ijk,ijk->ij", diff, diff) < (2.0 * radius_m) ** 2
    close &= airborne[:, None] | airborne[None, :]
    return np.triu(close, k=1)


def test_sweep_equals_all_pairs_on_random_swarms() -> None:
    rng = np.random.default_rng(1)
    found = 0
    for trial in range(200):
        n = int(rng.integers(0, 40))
        pos = rng.uniform(-5.0, 5.0, (n, 3)) * rng.choice([0.1, 1.0, 3.0])
        if trial % 5 == 0 and n:
            pos[:, 0] = 0.0  # all on one line: the sweep takes the other axis
        if trial % 7 == 0 and n > 3:
            pos[1] = pos[0]  # coincident vehicles
        airborne = rng.random(n) < 0.7
        radius = float(rng.uniform(0.1, 2.0))
        expected = _all_pairs(pos, radius, airborne)
        assert np.array_equal(world.vehicle_contacts(pos, radius, airborne), expected), trial
        found += int(expected.sum())
    assert found > 100  # the trials do contain contacts


def test_grid_neighbours_touch_only_when_closer_than_two_radii() -> None:
    pos = np.array([[i // 10 * 1.0, i % 10 * 1.0, -5.0] for i in range(100)])
    airborne = np.ones(100, dtype=bool)
    assert not world.vehicle_contacts(pos, 0.5, airborne).any()  # exactly 1 m apart: not < 1 m
    touching = world.vehicle_contacts(pos, 0.51, airborne)
    assert int(touching.sum()) == 2 * 10 * 9  # each row and column neighbour pair once
