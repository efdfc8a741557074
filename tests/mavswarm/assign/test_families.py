"""Instance families: seeded, inside their bounds, the counts they name."""

from __future__ import annotations

import numpy as np
import pytest

from mavswarm.assign.families import BENCH_FAMILIES, Family, family_instances, multi_family


@pytest.mark.parametrize("family", [*BENCH_FAMILIES, multi_family(4)], ids=lambda f: f.name)
def test_instances_are_seeded_and_match_the_family(family: Family) -> None:
    a = family_instances(family, 5, seed=11)
    b = family_instances(family, 5, seed=11)
    c = family_instances(family, 5, seed=12)
    for x, y in zip(a, b, strict=True):
        assert x.to_dict() == y.to_dict()
    assert any(x.to_dict() != z.to_dict() for x, z in zip(a, c, strict=True))
    for inst in a:
        assert inst.n_pois == family.n_pois
        assert inst.n_agents == family.n_agents
        assert int(inst.high.sum()) == family.n_high
        assert inst.grid == family.grid
        hi = family.side_m if family.grid is None else family.grid - 1
        assert inst.pois_xy.min() >= 0
        assert inst.pois_xy.max() <= hi
        if family.grid is not None:
            cells = {(int(x), int(y)) for x, y in inst.pois_xy}
            assert len(cells) == family.n_pois  # distinct cells


def test_continuous_steps_are_metres_flown() -> None:
    inst = family_instances(Family("c", 3, 1, side_m=50.0, step_m=2.0), 1, seed=3)[0]
    dm = inst.dist_matrix()
    d01 = float(np.hypot(*(inst.pois_xy[0] - inst.starts_xy[0])))
    assert dm[0, 1] == pytest.approx(d01 / 2.0)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"n_pois": 5, "n_high": 6}, "bad counts"),
        ({"n_pois": 5, "n_high": 1, "n_agents": 0}, "bad counts"),
        ({"n_pois": 20, "n_high": 1, "grid": 4}, "on a 4"),
        ({"n_pois": 5, "n_high": 1, "step_m": 0.0}, "positive"),
    ],
)
def test_bad_families_are_refused_by_name(kw: dict[str, int | float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Family("bad", **kw)  # type: ignore[arg-type]
