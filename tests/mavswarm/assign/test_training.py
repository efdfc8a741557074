"""The trainers' shared loop: the budget and learning-rate schedule, the best weights kept and
put back, the JSON record beside a checkpoint and the progress line."""

from __future__ import annotations

import io
import json
import math
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

from mavswarm.assign.training import (
    BestWeights,
    Budget,
    ProgressLine,
    UpdateLoop,
    cosine_lr,
    eval_mode,
    mean_gap_pct,
    run_fields,
    write_record,
)


def test_cosine_lr_runs_from_the_rate_to_its_final_fraction() -> None:
    assert cosine_lr(1e-3, 0.1, 0.0) == pytest.approx(1e-3)
    assert cosine_lr(1e-3, 0.1, 0.5) == pytest.approx(0.55e-3)
    assert cosine_lr(1e-3, 0.1, 1.0) == pytest.approx(1e-4)


def test_best_weights_keep_the_smallest_eligible_validation_and_put_it_back() -> None:
    net = nn.Linear(2, 1)
    best = BestWeights(net)
    with torch.no_grad():
        net.weight.fill_(1.0)
    assert best.offer(net, 5.0)
    with torch.no_grad():
        net.weight.fill_(2.0)
    assert not best.offer(net, 6.0)  # worse
    assert not best.offer(net, 1.0, eligible=False)  # better but not eligible
    best.restore(net)
    assert best.value == 5.0
    assert net.weight.tolist() == [[1.0, 1.0]]
    # nothing offered: restore puts back the initial weights
    again = BestWeights(nn.Linear(2, 1))
    again.restore(net)
    assert again.value == math.inf
    assert torch.equal(net.weight, again.state["weight"])


def test_update_loop_spends_the_update_budget_with_a_cosine_rate_per_group() -> None:
    torch.manual_seed(0)
    net = nn.Linear(3, 1)
    groups: list[dict[str, Any]] = [
        {"params": [net.weight], "scale": 10.0},
        {"params": [net.bias]},
    ]
    opt = torch.optim.SGD(groups, lr=1.0)
    calls: list[tuple[float, int]] = []

    def evaluate(elapsed_s: float, it: int) -> float:
        calls.append((elapsed_s, it))
        return float(it)

    budget = Budget(
        lr=0.1, lr_final_fraction=0.1, clip_grad=1.0, minutes=1e6, iterations=4, eval_every_s=1e9
    )
    loop = UpdateLoop(net.parameters(), opt, budget, evaluate)
    assert loop.start() == 0.0
    fracs, rates = [], []
    for frac in loop:
        fracs.append(frac)
        rates.append([g["lr"] for g in opt.param_groups])
        before = net.weight.detach().clone()
        loss = net(torch.ones(2, 3)).sum() * 100.0
        elapsed_s, val = loop.step(loss, instances=3)
        assert val is None
        assert elapsed_s >= 0.0
        # the clipped gradient: the step is at most lr x clip_grad
        step = float((net.weight.detach() - before).norm())
        assert step <= rates[-1][0] * budget.clip_grad + 1e-6
    loop.finish(net, None)
    assert fracs == [0.0, 0.25, 0.5, 0.75]
    for frac, (w_lr, b_lr) in zip(fracs, rates, strict=True):
        assert b_lr == pytest.approx(cosine_lr(0.1, 0.1, frac))
        assert w_lr == pytest.approx(10.0 * b_lr)
    assert loop.iteration == 4
    assert loop.instances_seen == 12
    assert [it for _, it in calls] == [0, 4]  # before and after training, not in between
    assert calls[-1][0] == loop.wall_s
    assert loop.cpu_s > 0.0


def test_update_loop_validates_every_eval_every_s() -> None:
    net = nn.Linear(1, 1)
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    seen: list[int] = []

    def evaluate(elapsed_s: float, it: int) -> float:
        seen.append(it)
        return -1.0

    budget = Budget(0.1, 0.1, 1.0, minutes=1e6, iterations=3, eval_every_s=0.0)
    loop = UpdateLoop(net.parameters(), opt, budget, evaluate)
    loop.start()
    vals = [loop.step(net(torch.ones(1, 1)).sum(), 1)[1] for _ in loop]
    assert vals == [-1.0, -1.0, -1.0]
    loop.finish(net, BestWeights(net))
    assert not net.training
    assert seen == [0, 1, 2, 3, 3]


def test_write_record_puts_the_network_first_and_extra_last(tmp_path) -> None:
    class Net:
        def __init__(self) -> None:
            self.name = "toy"
            self.config = {"hidden": 4}

        def n_parameters(self) -> int:
            return 7

    meta = write_record(tmp_path / "toy.pt", Net(), {"iterations": 3}, {"init": None})
    text = (tmp_path / "toy.json").read_text(encoding="utf-8")
    assert text.endswith("\n")
    assert json.loads(text) == meta
    assert list(meta) == ["policy", "network_config", "parameters", "iterations", "torch", "init"]
    assert meta["policy"] == "toy"
    assert meta["parameters"] == 7
    assert meta["torch"] == torch.__version__


def test_progress_line_keeps_the_last_validation_and_is_silent_when_quiet() -> None:
    out = io.StringIO()
    line = ProgressLine(out, iterations=10, minutes=1.0)
    line.show(5, 2.0, "cost 1.000", 3.5)
    line.show(6, 3.0, "cost 0.900", None)
    line.end()
    last = out.getvalue().split("\r")[-1]
    assert last.startswith("[" + "#" * 18 + " " * 12 + "] it     6")
    assert last.endswith("cost 0.900 val gap   3.50 %\n")
    quiet = io.StringIO()
    line = ProgressLine(quiet, iterations=0, minutes=1.0, quiet=True)
    line.show(1, 1.0, "x", 2.0)
    line.end()
    assert quiet.getvalue() == ""
    assert line.val == 2.0


def test_run_fields_hold_the_config_and_the_totals_in_record_order() -> None:
    budget = Budget(0.1, 0.1, 1.0, minutes=2.0, iterations=0, eval_every_s=60.0)
    assert Budget.of(budget) == budget
    fields = run_fields(budget, 12.345, 7, 70, cpu_s=9.87)
    assert list(fields) == [
        "train_config",
        "train_wall_s",
        "train_cpu_s",
        "iterations",
        "instances_seen",
    ]
    assert fields["train_config"]["minutes"] == 2.0
    assert (fields["train_wall_s"], fields["train_cpu_s"]) == (12.3, 9.9)
    assert "train_cpu_s" not in run_fields(budget, 1.0, 1, 1)


def test_eval_mode_puts_the_training_flag_back_and_gaps_are_per_instance() -> None:
    net = nn.Linear(1, 1)
    for flag in (True, False):
        net.train(flag)
        with eval_mode(net):
            assert not net.training
        assert net.training is flag
    # (11 - 10) / 10 and (3 - 4) / 4: +10 % and -25 %, mean -7.5 %
    assert mean_gap_pct(np.array([11.0, 3.0]), np.array([10.0, 4.0])) == pytest.approx(-7.5)
