"""The training mixture: draws stay inside their family, each family's cost is its own metric
(normalised by the instance's extent), a tiny mixture run takes its updates and round-trips,
and its policy's orders are priority-respecting on every family."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
import torch

from mavswarm.assign.families import Draw, Family, MixtureSpec, draw_arrays, draw_family
from mavswarm.assign.policies.checkpoint import load_checkpoint
from mavswarm.assign.problem import Instance, is_priority_respecting, order_cost
from mavswarm.assign.solvers import NeuralSolver
from mavswarm.assign.train_mix import (
    Job,
    MixConfig,
    MixProgress,
    TeacherPool,
    first_step_loss,
    instance_extent,
    main,
    mixture_costs,
    pomo_firsts,
    save_mix_checkpoint,
    teacher_orders,
    train_mixture,
)

torch.set_num_threads(1)


def test_draws_stay_inside_the_mixture_and_are_seeded() -> None:
    spec = MixtureSpec()
    draws = [draw_family(spec, np.random.default_rng(4)) for _ in range(2)]
    assert draws[0] == draws[1]
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(400):
        d = draw_family(spec, rng)
        seen.add("paper" if d.name == "paper" else ("grid" if d.grid else "continuous"))
        if d.name == "paper":
            assert (d.grid, d.n_pois, d.n_high) == (5, 25, 5)
            continue
        assert spec.n_min <= d.n_pois <= spec.n_max
        assert 1 <= d.n_high <= d.n_pois
        assert d.n_high <= max(1, round(spec.high_max_frac * d.n_pois))
        assert d.n_high >= min(round(spec.high_min_frac * d.n_pois), d.n_pois)
        if d.grid is not None:
            assert spec.grid_min <= d.grid <= spec.grid_max
            assert d.n_pois <= d.grid**2
            assert not d.start_outside
    assert seen == {"paper", "grid", "continuous"}
    capped = [draw_family(spec, rng, n_cap=15) for _ in range(100)]
    assert max(d.n_pois for d in capped if d.name != "paper") <= 15


def test_draw_arrays_match_the_draw() -> None:
    rng = np.random.default_rng(1)
    pois, high, starts = draw_arrays(Draw("g", 30, 6, 7), 5, rng)
    assert pois.shape == (5, 30, 2)
    assert high.shape == (5, 30)
    assert starts.shape == (5, 2)
    assert (high.sum(1) == 6).all()
    assert pois.min() >= 0
    assert pois.max() <= 6
    assert (pois == np.round(pois)).all()
    for p in pois:
        assert len({(int(x), int(y)) for x, y in p}) == 30  # distinct cells
    pois, high, starts = draw_arrays(Draw("c", 12, 2, None, True), 200, rng, side_m=50.0)
    assert pois.min() >= 0
    assert pois.max() <= 50.0
    assert (high.sum(1) == 2).all()
    outside = (starts < 0) | (starts > 50.0)
    assert outside.any(axis=1).mean() > 0.3  # the start may lie outside the PoI square


def test_each_family_costs_in_its_own_metric_divided_by_the_extent() -> None:
    pois = np.array([[[3.0, 4.0], [3.0, 0.0]]])
    starts = np.array([[0.0, 0.0]])
    order = np.array([[0, 1]])
    # grid: Chebyshev 4 + 4; continuous: Euclidean 5 + 4; the extent is 4 in both
    assert instance_extent(pois, starts).tolist() == [4.0]
    assert mixture_costs(Draw("g", 2, 1, 8), pois, starts, order).tolist() == [8.0 / 4]
    assert mixture_costs(Draw("c", 2, 1, None), pois, starts, order).tolist() == [9.0 / 4]
    # a mixture batch: scaling a continuous instance does not change its normalised cost
    rng = np.random.default_rng(2)
    p, _, s = draw_arrays(Draw("c", 9, 2, None), 4, rng)
    o = np.tile(np.arange(9), (4, 1))
    d = Draw("c", 9, 2, None)
    np.testing.assert_allclose(mixture_costs(d, p, s, o), mixture_costs(d, 7 * p, 7 * s, o))


def _tiny(**kw: Any) -> MixConfig:
    """A mixture run of a few updates on small instances, validated once at each end."""
    base: dict[str, Any] = dict(
        hidden=32, tokens=600, min_batch=2, val_size=3, paper_val_size=3, eval_every_s=1e9
    )
    return MixConfig(**(base | kw))


def test_a_tiny_mixture_run_updates_round_trips_and_respects_priority(tmp_path) -> None:
    cfg = _tiny(
        policy="transformer",
        augment=4,
        iterations=4,
        curriculum=0.5,
        mixture=MixtureSpec(n_min=6, n_max=14, grid_max=6),
        val_families=(Family("g4", 16, 3, grid=4), Family("c10", 10, 2)),
    )
    seen: list[MixProgress] = []
    res = train_mixture(cfg, on_progress=seen.append)
    assert res.iterations == 4
    assert [p.iteration for p in seen] == [1, 2, 3, 4]
    assert sum(res.family_updates.values()) == 4
    assert len(res.curve) == 2
    assert set(res.curve[0][3]) == {"g4", "c10"}
    assert all(np.isfinite(p.loss) and p.train_cost > 0 for p in seen)
    assert res.cpu_s > 0
    assert res.wall_s > 0
    meta = save_mix_checkpoint(res, tmp_path / "m.pt")
    assert meta["iterations"] == 4
    # the kept weights are those of one of the two validations, the start's or the end's
    kept = {0: 0, 4: 1}[meta["kept_at_iteration"]]
    assert meta["best_val_gap_pct"] == round(res.curve[kept][2], 3)
    assert meta["parameters"] == res.policy.n_parameters()
    pol = load_checkpoint(tmp_path / "m.pt")
    rng = np.random.default_rng(3)
    insts = []
    for draw in (Draw("g", 20, 4, 6), Draw("c", 17, 3, None, True), Draw("paper", 25, 5, 5)):
        p, h, s = draw_arrays(draw, 3, rng)
        insts += [Instance(s[i : i + 1], p[i], h[i], draw.grid) for i in range(3)]
    for solver in (NeuralSolver(pol), NeuralSolver(res.policy, augment=True)):
        for inst, order in zip(insts, solver.solve_many(insts), strict=True):
            assert sorted(order.tolist()) == list(range(inst.n_pois))
            assert is_priority_respecting(inst.high, order)
            assert order_cost(inst, order).priority_respecting


def test_pomo_firsts_are_distinct_allowed_starts() -> None:
    rng = np.random.default_rng(0)
    high = np.zeros((4, 10), bool)
    high[0, [1, 4, 7]] = True
    high[1, [0, 2, 3, 9]] = True
    high[2, [5, 6, 8]] = True  # instance 3 has no high PoI: any may start
    f = pomo_firsts(high, 8, rng)
    assert f.shape == (4, 3)  # the fewest any instance allows
    for i in range(3):
        assert set(f[i]) <= set(np.flatnonzero(high[i]))
    assert all(len(set(row)) == 3 for row in f)
    assert pomo_firsts(high, 2, rng).shape == (4, 2)


def test_first_step_loss_is_the_exact_expected_gradient() -> None:
    """sum_j pi_j (c_j - mean c): its gradient is E_pi[(c - mean c) grad log pi] over the
    candidates, computed here against the expectation written out."""
    torch.manual_seed(0)
    logits = torch.randn(2, 3, requires_grad=True)
    adv = torch.tensor([[1.0, -2.0, 0.5], [0.0, 3.0, -1.0]])
    lp = torch.log_softmax(logits, dim=1)
    first_step_loss(lp.reshape(-1), adv.reshape(-1), 3).backward()
    assert logits.grad is not None
    pi = torch.softmax(logits.detach(), dim=1)
    centred = adv - adv.mean(dim=1, keepdim=True)
    want = torch.zeros(2, 3)
    for b in range(2):
        for j in range(3):
            g = -pi[b] * pi[b, j]
            g[j] += pi[b, j]  # d pi_j / d logits
            want[b] += centred[b, j] * g
    torch.testing.assert_close(logits.grad, want / 2)


def test_a_tiny_pomo_run_takes_its_updates() -> None:
    cfg = _tiny(
        policy="pointer",
        augment=2,
        pomo_starts=3,
        iterations=3,
        mixture=MixtureSpec(n_min=10, n_max=14, grid_max=6),
        val_families=(Family("c10", 10, 2),),
    )
    seen: list[MixProgress] = []
    res = train_mixture(cfg, on_progress=seen.append)
    assert res.iterations == 3
    assert all(np.isfinite(p.loss) for p in seen)
    with pytest.raises(ValueError, match="pomo_starts"):
        MixConfig(pomo_starts=2, samples=2)


def test_teacher_orders_are_the_local_search_s_in_the_family_metric() -> None:
    from mavswarm.assign import classical

    rng = np.random.default_rng(5)
    for draw in (Draw("g", 14, 3, 6), Draw("c", 12, 3, None)):
        p, h, s = draw_arrays(draw, 3, rng)
        got = teacher_orders(draw, p, h, s, kicks=2)
        assert got.shape == (3, draw.n_pois)
        for b in range(3):
            inst = Instance(s[b : b + 1], p[b], h[b], draw.grid)
            assert got[b].tolist() == classical.local_search_order(inst, 2, b).tolist()
            assert is_priority_respecting(h[b], got[b])


def test_imitation_alone_brings_the_greedy_order_to_the_teacher_s() -> None:
    """Behaviour cloning with no REINFORCE term: on a small fixed family the greedy gap to the
    local search falls well below the untrained network's (11.9 % to 5.0 % when written)."""
    fam = Family("c8", 8, 2)
    cfg = _tiny(
        policy="pointer",
        augment=8,
        reinforce=False,
        imitation=1.0,
        lr=3e-3,
        iterations=40,
        tokens=640,
        curriculum=0.0,
        mixture=MixtureSpec(n_min=8, n_max=8, p_paper=0.0, p_grid=0.0, p_outside=0.0),
        val_families=(fam,),
        val_size=24,
        paper_val_size=24,
    )
    seen: list[MixProgress] = []
    res = train_mixture(cfg, on_progress=seen.append)
    assert res.iterations == 40
    first, last = res.curve[0][2], res.curve[-1][2]
    assert last < 0.6 * first, (first, last)
    assert all(p.train_cost > 0 for p in seen)  # the teacher's cost


def test_imitation_and_reinforce_together_take_their_updates() -> None:
    cfg = _tiny(
        policy="transformer",
        augment=2,
        samples=2,
        imitation=0.5,
        iterations=3,
        mixture=MixtureSpec(n_min=10, n_max=14, grid_max=6),
        val_families=(Family("c10", 10, 2),),
    )
    res = train_mixture(cfg)
    assert res.iterations == 3
    with pytest.raises(ValueError, match="without reinforce"):
        MixConfig(reinforce=False)
    with pytest.raises(ValueError, match="imitation, teacher_kicks and teacher_workers"):
        MixConfig(imitation=-1.0)
    with pytest.raises(ValueError, match="teacher_workers"):
        MixConfig(teacher_workers=-1)


def test_teacher_workers_give_the_serial_teacher_s_orders() -> None:
    """Two processes, each solving a slice of the batch with the kicks seeded by the
    instance's index in the whole batch: the orders of the serial teacher, row for row."""
    rng = np.random.default_rng(8)
    draw = Draw("c", 11, 2, None)
    p, h, s = draw_arrays(draw, 5, rng)
    pool = TeacherPool(2)
    try:
        job = pool.submit(Job(draw, p, h, s, 2))
        assert len(job.parts) == 2
        got = job.teacher()
    finally:
        cpu = pool.close()
    assert got.tolist() == teacher_orders(draw, p, h, s, 2).tolist()
    assert cpu > 0  # the workers' CPU is counted
    serial = TeacherPool(0)
    job = serial.submit(Job(draw, p, h, s, 2))
    assert job.parts == []
    assert job.teacher().tolist() == got.tolist()
    assert serial.close() == 0.0


def test_a_run_with_a_teacher_worker_takes_its_updates_and_records_its_cpu(tmp_path) -> None:
    cfg = _tiny(
        policy="pointer",
        augment=2,
        reinforce=False,
        imitation=1.0,
        teacher_workers=1,
        iterations=3,
        mixture=MixtureSpec(n_min=10, n_max=12, grid_max=6),
        val_families=(Family("c10", 10, 2),),
    )
    res = train_mixture(cfg)
    assert res.iterations == 3
    assert res.teacher_cpu_s > 0
    rec = save_mix_checkpoint(res, tmp_path / "w.pt")
    assert rec["teacher_workers_cpu_s"] == round(res.teacher_cpu_s, 1)


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="policy must be"):
        MixConfig(policy="nope")
    with pytest.raises(ValueError, match="augment must be"):
        MixConfig(augment=9)
    with pytest.raises(ValueError, match="paper_val_size must be"):
        MixConfig(paper_val_size=0)
    for bad in (-0.5, float("nan")):
        with pytest.raises(ValueError, match="distance_prior must be"):
            MixConfig(distance_prior=bad)
    with pytest.raises(ValueError, match="bad mixture sizes"):
        MixtureSpec(n_min=20, n_max=10)
    with pytest.raises(ValueError, match="bad mixture probabilities"):
        MixtureSpec(p_paper=0.7, p_grid=0.5)


def test_cli_passes_the_validation_sizes_into_the_recorded_config(tmp_path) -> None:
    rc = main(
        [
            "--policy",
            "pointer",
            "--iterations",
            "1",
            "--tokens",
            "200",
            "--val-size",
            "2",
            "--paper-val-size",
            "3",
            "--distance-prior",
            "0.5",
            "--quiet",
            "--name",
            "tiny",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 0
    meta = json.loads((tmp_path / "tiny.json").read_text())
    assert meta["train_config"]["paper_val_size"] == 3
    assert meta["train_config"]["val_size"] == 2
    assert meta["train_config"]["distance_prior"] == 0.5
    assert load_checkpoint(tmp_path / "tiny.pt").distance_prior == 0.5
    assert meta["iterations"] == 1


def test_the_best_mean_over_the_5x5_cap_is_written_apart(tmp_path, monkeypatch, capsys) -> None:
    """Validations whose means fall while their 5 x 5 gap stays over the cap: the kept
    checkpoint is the initial one (with the warning), the best mean goes to -uncapped.pt."""
    from mavswarm.assign import train_mix

    means = iter([5.0, 4.0, 3.0, 2.0, 1.0, 0.5, 0.4, 0.3])

    def gaps(policy, sets):
        m = next(means)
        return {vs.family.name: (9.0 if k == 0 else m) for k, vs in enumerate(sets)}

    monkeypatch.setattr(train_mix, "validation_gaps", gaps)
    args = ["--policy", "pointer", "--iterations", "3", "--tokens", "200", "--val-size", "2"]
    args += ["--paper-val-size", "2", "--paper-limit", "1.0", "--eval-every", "0"]
    rc = main([*args, "--quiet", "--name", "t", "--out", str(tmp_path)])
    assert rc == 0
    err = capsys.readouterr().err
    assert "holds the initial weights" in err
    assert "t-uncapped.pt" in err
    meta = json.loads((tmp_path / "t.json").read_text())
    assert meta["kept_at_iteration"] == -1
    up = meta["uncapped"]
    assert up["file"] == "t-uncapped.pt"
    assert up["paper_gap_pct"] == 9.0
    assert up["at_iteration"] == 3
    kept = load_checkpoint(tmp_path / "t.pt").state_dict()
    last = load_checkpoint(tmp_path / "t-uncapped.pt").state_dict()
    assert any(not torch.equal(kept[k], last[k]) for k in kept)


def test_the_curve_s_title_names_what_was_trained() -> None:
    from mavswarm.assign.train_mix import objective

    assert objective(MixConfig()) == "REINFORCE"
    assert objective(MixConfig(imitation=1.0)) == "REINFORCE + imitation"
    assert objective(MixConfig(imitation=1.0, reinforce=False)) == "imitation of the local search"
