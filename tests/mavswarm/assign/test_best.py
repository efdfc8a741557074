"""The flight default: the best of the policy, the local search and OR-Tools, labelled."""

from __future__ import annotations

import pytest

from mavswarm.assign import best, multi
from mavswarm.assign.families import Family, family_instances, multi_family


def covers(inst: object, a: multi.Assignment) -> bool:
    return sorted(i for o in a.orders for i in o) == list(range(inst.n_pois))  # type: ignore[attr-defined]


@pytest.mark.parametrize("drones", [1, 3])
def test_keeps_the_smallest_makespan_of_its_candidates_and_names_it(drones: int) -> None:
    inst = family_instances(multi_family(drones, n_pois=20, n_high=4), 1, seed=5)[0]
    got = best.best_assignment(inst, policy="pointer", budget_s=4.0)  # room under load
    labels = [c.label for c in got.candidates]
    # the policy, the local search, (several drones) the makespan decoder, OR-Tools
    assert len(labels) == (3 if drones == 1 else 4)
    assert labels[-1].startswith("OR-Tools")
    assert ("neural makespan greedy+aug8 +search" in labels) == (drones > 1)
    assert got.label in labels
    winner = got.candidates[labels.index(got.label)]
    assert got.assignment.makespan == winner.makespan
    assert got.assignment.makespan == min(c.makespan for c in got.candidates)
    assert got.assignment.priority_respecting
    assert covers(inst, got.assignment)
    assert got.label in got.describe()


def test_no_budget_left_means_no_ortools() -> None:
    inst = family_instances(Family("c", 12, 3), 1, seed=2)[0]
    got = best.best_assignment(inst, budget_s=0.0)
    assert [c.label for c in got.candidates] == [
        "pointer greedy+aug8 +2-opt/or-opt",
        "min-max local-search",
    ]


def test_polish_never_lengthens_a_route() -> None:
    inst = family_instances(multi_family(2, n_pois=30, n_high=6), 1, seed=9)[0]
    # PoI by index parity, high ones first, otherwise in index order: far from short
    orders = [sorted(range(d, inst.n_pois, 2), key=lambda k: not inst.high[k]) for d in (0, 1)]
    a = multi.evaluate(inst, orders)
    assert a.priority_respecting
    p = best.polish(inst, a)
    assert p.priority_respecting
    assert covers(inst, p)
    assert p.steps <= a.steps + 1e-9
    assert p.steps < 0.8 * a.steps


def test_unknown_policy_is_refused_by_name() -> None:
    inst = family_instances(Family("c", 5, 1), 1, seed=1)[0]
    with pytest.raises(ValueError, match="'bogus'"):
        best.best_assignment(inst, policy="bogus")


def test_the_candidates_run_on_one_torch_thread_and_the_setting_comes_back() -> None:
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with best.one_torch_thread():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
        with pytest.raises(RuntimeError), best.one_torch_thread():
            raise RuntimeError("a candidate failed")
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
