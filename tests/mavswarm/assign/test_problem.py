"""Order objective, priority check and instance JSON validation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mavswarm.assign.problem import (
    Instance,
    batch_steps,
    is_priority_respecting,
    load_instances,
    order_cost,
    parse_instances,
)
from mavswarm.errors import InputError


def grid_instance() -> Instance:
    # start (0,0); PoI 0 (3,1) low, 1 (1,1) high, 2 (0,4) low
    return Instance(
        np.array([[0.0, 0.0]]),
        np.array([[3.0, 1.0], [1.0, 1.0], [0.0, 4.0]]),
        np.array([False, True, False]),
        grid=5,
    )


def test_chebyshev_steps_high_done_and_priority():
    inst = grid_instance()
    c = order_cost(inst, [1, 0, 2])
    # (0,0)->(1,1): 1, ->(3,1): 2, ->(0,4): 3
    assert c.steps == 6.0
    assert c.high_done == 1.0
    assert c.priority_respecting
    c2 = order_cost(inst, [0, 1, 2])
    assert c2.steps == 3.0 + 2.0 + 3.0
    assert c2.high_done == 5.0
    assert not c2.priority_respecting
    assert not is_priority_respecting(inst.high, [0, 1, 2])


def test_continuous_steps_are_euclidean_over_step_length():
    inst = Instance(
        np.array([[0.0, 0.0]]),
        np.array([[3.0, 4.0], [3.0, 0.0]]),
        np.array([True, False]),
        grid=None,
        step=0.5,
    )
    c = order_cost(inst, [0, 1])
    assert c.steps == pytest.approx((5.0 + 4.0) / 0.5)


def test_batch_steps_matches_order_cost():
    rng = np.random.default_rng(0)
    inst = grid_instance()
    orders = np.array([rng.permutation(3) for _ in range(6)])
    got = batch_steps(
        np.repeat(inst.pois_xy[None], 6, 0), np.repeat(inst.starts_xy, 6, 0), orders, 5
    )
    assert got.tolist() == [order_cost(inst, o).steps for o in orders]


def test_order_must_not_repeat():
    with pytest.raises(ValueError, match="distinct"):
        order_cost(grid_instance(), [1, 1, 2])


def test_json_round_trip(tmp_path):
    inst = grid_instance()
    path = tmp_path / "i.json"
    path.write_text(
        json.dumps(
            [
                inst.to_dict(),
                {"grid": None, "starts": [[0.5, 1.5]], "pois": [[1.25, 2.0, 1]], "step": 0.5},
            ]
        )
    )
    a, b = load_instances(path)
    assert a.to_dict() == inst.to_dict()
    assert b.grid is None
    assert b.step == 0.5
    assert b.high.tolist() == [True]


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        (
            [
                {"grid": 5, "starts": [[0, 0]], "pois": [[1, 1, 1]]},
                {"grid": 5, "starts": [[0, 0]], "pois": [[1, 1, 2]]},
            ],
            "instances[1].pois[0][2]",
        ),
        ([{"grid": 5, "starts": [[0, 9]], "pois": [[1, 1, 1]]}], "instances[0].starts[0][1]"),
        ([{"grid": 5, "starts": [], "pois": [[1, 1, 1]]}], "instances[0].starts"),
        ([{"grid": 5, "starts": [[0, 0]]}], "instances[0].pois"),
        ([{"grid": 0, "starts": [[0, 0]], "pois": [[1, 1, 1]]}], "instances[0].grid"),
        ([{"grid": 5, "starts": [[0, 0]], "pois": [[1, 1.5, 1]]}], "instances[0].pois[0][1]"),
        ([{"grid": None, "starts": [[0, 0]], "pois": [[1, "x", 1]]}], "instances[0].pois[0][1]"),
        ([{"grid": 5, "starts": [[0, 0]], "pois": [[1, 1, 1]], "colour": 3}], "instances[0]"),
        ({"grid": 5}, "<root>"),
    ],
)
def test_malformed_input_names_instance_and_field(doc, field):
    with pytest.raises(InputError) as info:
        parse_instances(doc, source="f.json")
    assert info.value.field == field
    assert str(info.value).startswith(f"f.json: {field}: ")
