"""``mavswarm assign`` / ``mavswarm train`` command lines and the shipped checkpoints."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mavswarm.assign.cli import assign_main, train_main
from mavswarm.assign.env import GridSetting, random_instances
from mavswarm.assign.policies.base import make_batch, rollout
from mavswarm.assign.problem import load_instances, order_cost, save_instances
from mavswarm.assign.solvers import NEURAL, get_solver, load_policy, shipped_checkpoint


def write_instances(tmp_path, n_pois: int):
    grid = 5 if n_pois == 25 else 4
    insts = random_instances(3, GridSetting(grid, n_pois, 5, 2), 1)
    path = tmp_path / "in.json"
    save_instances(insts, path)
    return path, insts


@pytest.mark.parametrize(
    ("policy", "extra"),
    [
        ("nearest", []),
        ("local-search", ["--multi", "plug"]),
        ("exact", ["--agents", "1"]),
        ("transformer", ["--decode", "sample:4"]),
        ("pointer", ["--decode", "beam:3"]),
        ("seq2seq", ["--agents", "1", "--augment"]),
        ("seq2seq-attn", []),
    ],
)
def test_assign_round_trips_its_json(policy, extra, tmp_path):
    n_pois = 16 if policy == "exact" else 25
    path, insts = write_instances(tmp_path, n_pois)
    out = tmp_path / "out.json"
    assert assign_main([str(path), "--policy", policy, "--out", str(out), *extra]) == 0
    res = json.loads(out.read_text())
    assert len(res) == len(insts)
    m = 1 if "--agents" in extra else 2
    for inst, r in zip(load_instances(path), res, strict=True):
        assert len(r["orders"]) == m
        assert sorted(i for o in r["orders"] for i in o) == list(range(n_pois))
        assert r["priority_respecting"] is True
        costs = [order_cost(inst, o, d) for d, o in enumerate(r["orders"])]
        if "plug" in extra:  # wasted legs (target mapped by the other drone) count too
            assert r["makespan"] >= max(c.steps for c in costs)
        else:
            assert r["makespan"] == max(c.steps for c in costs)
        assert r["high_done"] >= max(c.high_done for c in costs) - 1e-9
        if m == 1:
            assert r["steps"] == costs[0].steps


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        (
            [
                {"grid": 5, "starts": [[0, 0]], "pois": [[1, 1, 1]]},
                {"grid": 5, "starts": [[0, 0]], "pois": [[1, 7, 0]]},
            ],
            "instances[1].pois[0][1]",
        ),
        ([{"grid": 5, "starts": [[0, 0]], "pois": [[1, 1, "high"]]}], "instances[0].pois[0][2]"),
        ([{"grid": 5, "pois": [[1, 1, 1]]}], "instances[0].starts"),
    ],
)
def test_assign_rejects_malformed_input_and_writes_nothing(doc, needle, tmp_path, capsys):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "out.json"
    assert assign_main([str(path), "--policy", "nearest", "--out", str(out)]) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()


def test_assign_rejects_too_few_starts_and_invalid_json(tmp_path, capsys):
    path = tmp_path / "one.json"
    path.write_text(json.dumps([{"grid": 5, "starts": [[0, 0]], "pois": [[1, 1, 1]]}]))
    out = tmp_path / "out.json"
    assert assign_main([str(path), "--policy", "nearest", "--agents", "2", "--out", str(out)]) == 2
    assert "instances[0].starts" in capsys.readouterr().err
    path.write_text("[{")
    assert assign_main([str(path), "--policy", "nearest", "--out", str(out)]) == 2
    assert "line 1" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(SystemExit):
        assign_main([str(path), "--policy", "nearest", "--decode", "top:3", "--out", str(out)])


@pytest.mark.parametrize("name", NEURAL)
def test_shipped_checkpoints_load_and_decode_well(name):
    path = shipped_checkpoint(name)
    assert path.is_file()
    assert path.stat().st_size < 3_000_000
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["policy"] == name
    assert meta["train_wall_s"] > 0
    net = load_policy(name)
    assert net.n_parameters() == meta["parameters"]
    insts = random_instances(20, GridSetting(), 77)
    pois = np.stack([i.pois_xy for i in insts])
    high = np.stack([i.high for i in insts])
    starts = np.stack([i.starts_xy[0] for i in insts])
    with torch.inference_mode():
        orders = rollout(net, make_batch(pois, high, starts), greedy=True).orders.numpy()
    steps = [order_cost(i, o).steps for i, o in zip(insts, orders, strict=True)]
    nearest = [order_cost(i, get_solver("nearest").solve(i)).steps for i in insts]
    # trained: far better than a random order (about 59.5 steps) and than nearest neighbour
    assert np.mean(steps) < np.mean(nearest)


def test_train_cli_writes_checkpoint_json_and_curve(tmp_path, capsys):
    out = tmp_path / "ck"
    assert (
        train_main(
            [
                "--policy",
                "pointer",
                "--grid",
                "3",
                "--iterations",
                "2",
                "--batch",
                "4",
                "--augment",
                "2",
                "--hidden",
                "16",
                "--val-size",
                "8",
                "--quiet",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert (out / "pointer.pt").is_file()
    assert (out / "pointer-curve.png").stat().st_size > 1000
    meta = json.loads((out / "pointer.json").read_text())
    assert meta["iterations"] == 2
    assert meta["train_config"]["n_pois"] == 9
    assert load_policy("pointer", out / "pointer.pt").n_parameters() == meta["parameters"]
    assert json.loads(capsys.readouterr().out)["policy"] == "pointer"


def _hostile(tmp_path, text: str):
    path = tmp_path / "hostile.json"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '[{"grid": null, "starts": [[0, 0]], "pois": [[1e308, 1e308, 1], [5, 1, 0]]}]',
            "instances[0].pois[0][0]: expected |x| <= 1e+09, got 1e+308",
        ),
        (
            '[{"grid": null, "step": 1e-320, "starts": [[0, 0]], "pois": [[1, 2, 1], [5, 1, 0]]}]',
            "instances[0].step: the instance spans 5 / step 9.99989e-321 = inf steps; at most 1e+07 "  # noqa: E501
            "are supported (use a larger step)",
        ),
        (
            '[{"grid": null, "starts": [[0, 0]], "pois": [[' + "9" * 401 + ", 2, 1]]}]",
            "instances[0].pois[0][0]: expected a finite number, got an integer of 401 digits",
        ),
        (
            '[{"grid": 1000000000000000000, "starts": [[0, 0]], '
            '"pois": [[999999999999999999, 2, 1]]}]',
            "instances[0].grid: expected an integer 1..100000 or null, got 1000000000000000000",
        ),
        (
            json.dumps(
                [
                    {
                        "grid": 40,
                        "starts": [[0, 0]],
                        "pois": [[i % 40, i // 40, 0] for i in range(1001)],
                    }
                ]
            ),
            "instances[0].pois: 1001 PoI; mavswarm assign supports at most 1000 per instance",
        ),
        (
            json.dumps(
                [
                    {
                        "grid": 20,
                        "starts": [[i % 20, i // 20] for i in range(101)],
                        "pois": [[1, 1, 0]],
                    }
                ]
            ),
            "instances[0].starts: 101 starts; mavswarm assign supports at most 100 drones",
        ),
        ("[" * 50_000 + "]" * 50_000, "nested too deeply"),
    ],
)
def test_hostile_instances_get_one_clear_line(text, message, tmp_path, capsys):
    path = _hostile(tmp_path, text)
    out = tmp_path / "out.json"
    assert assign_main([str(path), "--policy", "nearest", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"mavswarm assign: {path}: ")
    assert message in err
    assert "\n" not in err
    assert not out.exists()


@pytest.mark.parametrize("where", ["missing/out.json", "."])
def test_out_destination_is_checked_before_the_work(where, tmp_path, capsys):
    path, _ = write_instances(tmp_path, 25)
    target = tmp_path / where
    assert assign_main([str(path), "--policy", "nearest", "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert f"{target}: --out: " in err
    assert ("does not exist" in err) if where != "." else ("is a directory" in err)
    assert "instance(s) with" not in err  # nothing was computed


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--grid", "100000"], "--grid must be within 1..31, got 100000"),
        (["--batch", "100000000"], "--batch must be within 1..4096, got 1e+08"),
        (["--minutes", "-1"], "--minutes must be within 0.01..10080, got -1"),
        (["--lr", "nan"], "--lr must be within 1e-09..10, got nan"),
        (["--val-size", "0"], "--val-size must be within 1..100000, got 0"),
    ],
)
def test_train_refuses_unbounded_options_at_once(args, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        train_main(
            ["--policy", "pointer", "--iterations", "1", "--out", str(tmp_path / "c"), *args]
        )
    assert info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_a_file_that_is_not_a_checkpoint_is_named(tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_text("[]")
    assert (
        train_main(
            [
                "--policy",
                "pointer",
                "--init",
                str(bad),
                "--iterations",
                "1",
                "--out",
                str(tmp_path / "c"),
            ]
        )
        == 2
    )
    assert f"{bad}: --init: not a mavswarm checkpoint (torch.load: " in capsys.readouterr().err
    path, _ = write_instances(tmp_path, 25)
    out = tmp_path / "o.json"
    assert (
        assign_main([str(path), "--policy", "pointer", "--checkpoint", str(bad), "--out", str(out)])
        == 2
    )
    assert f"{bad}: --checkpoint: not a mavswarm checkpoint" in capsys.readouterr().err
    assert not out.exists()
