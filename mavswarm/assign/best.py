"""The flight default of task assignment: the best of several methods within a time budget.

What is best per millisecond depends on the instance (``docs/assign.md``, "Results"): on the
paper's 5 x 5 grid the shipped policies are within 1 % of the optimum in a few milliseconds;
with 50 PoI in metres the classical local search is better and faster than a policy; with 4
to 8 drones OR-Tools' routing solver beats both when it gets a few seconds. So the commands
that fly (``mavswarm fly``, ``mavswarm mission plan``) do not bet on one method:
:func:`best_assignment` runs, in this order,

1. the policy's orders on the min-max split (:func:`mavswarm.assign.multi.min_makespan`
   with the policy decoding greedily over the 8 symmetries), each drone's order then
   polished by class-respecting 2-opt/or-opt;
2. the classical min-max local search;
3. with several drones, the neural min-makespan decoder
   (:mod:`mavswarm.assign.policies.makespan`, the packaged checkpoint): the best of its 8
   symmetric greedy decodings as the start of the min-max local search;
4. OR-Tools (:mod:`mavswarm.assign.ortools_ref`) with what is left of ``budget_s``, when it
   is installed and at least :data:`MIN_ORTOOLS_S` is left,

and keeps the smallest makespan (ties: fewer total steps, then the earlier method). The
result carries the label of the method that won and every candidate's makespan and time, so
the commands can print what they fly and why.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from mavswarm.assign import multi, ortools_ref
from mavswarm.assign.classical import polish_order
from mavswarm.assign.multi import Assignment, evaluate
from mavswarm.assign.problem import Instance

AUTO = "auto"  #: the policy name that selects :func:`best_assignment`
MIN_ORTOOLS_S = 0.2  #: OR-Tools is not started with less time than this


@dataclass(frozen=True)
class Candidate:
    """One method's result: its label, makespan and total steps, and its wall time."""

    label: str
    makespan: float
    steps: float
    seconds: float


@dataclass(frozen=True)
class BestAssignment:
    """The kept assignment, the label of the method that gave it, and every candidate."""

    assignment: Assignment
    label: str
    candidates: tuple[Candidate, ...]

    def describe(self) -> str:
        """One line: the winner, then each candidate's makespan and milliseconds."""
        others = ", ".join(
            f"{c.label} {c.makespan:.1f} in {c.seconds * 1e3:.0f} ms" for c in self.candidates
        )
        return f"{self.label} (of: {others})"


def polish(inst: Instance, a: Assignment) -> Assignment:
    """Each drone's order improved by class-respecting 2-opt/or-opt from its own start."""
    orders: list[list[int]] = []
    for d, order in enumerate(a.orders):
        if len(order) < 3:
            orders.append(list(order))
            continue
        sub = inst.subset(list(order), start=d)
        orders.append([order[int(k)] for k in polish_order(sub, np.arange(len(order)))])
    return evaluate(inst, orders)


@contextmanager
def one_torch_thread() -> Iterator[None]:
    """Torch on one thread meanwhile: the policies decode a few rows, whose small operators
    only wait on each other with more threads (on the 2-core machine, beside other work, the
    first 8-copy decoding of a 25-PoI instance took 0.3-0.8 s on two threads, 16 ms on one)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def best_assignment(
    inst: Instance, *, policy: str = "pointer", budget_s: float = 1.0
) -> BestAssignment:
    """The best of the methods in the module docstring for ``inst`` (any number of drones),
    OR-Tools getting what is left of ``budget_s`` seconds. Raises ValueError for an unknown
    policy."""
    from mavswarm.assign.solvers import NEURAL, NeuralSolver, get_solver, load_policy

    if policy not in NEURAL:
        raise ValueError(f"policy {policy!r} is not one of the neural policies {NEURAL}")
    t_start = time.perf_counter()
    neural = NeuralSolver(load_policy(policy), decode="greedy", augment=True)
    local = get_solver("local-search")
    methods: list[tuple[str, Callable[[], Assignment]]] = [
        (f"{policy} greedy+aug8 +2-opt/or-opt", lambda: polish(inst, multi.assign(inst, neural))),
        ("min-max local-search", lambda: multi.assign(inst, local)),
    ]
    if inst.n_agents > 1:
        from mavswarm.assign.policies.makespan import load_makespan, neural_makespan

        net = load_makespan()
        methods.append(
            (
                "neural makespan greedy+aug8 +search",
                lambda: neural_makespan(inst, net, augment=8, polish="search"),
            )
        )
    results: list[tuple[Candidate, Assignment]] = []
    with one_torch_thread():
        for label, run in methods:
            t0 = time.perf_counter()
            a = run()
            results.append((Candidate(label, a.makespan, a.steps, time.perf_counter() - t0), a))
    left_s = budget_s - (time.perf_counter() - t_start)
    if left_s >= MIN_ORTOOLS_S and ortools_ref.ortools_available():
        t0 = time.perf_counter()
        if inst.n_agents == 1:
            a = evaluate(inst, [ortools_ref.ortools_order(inst, left_s).tolist()])
        else:
            a = multi.ortools_makespan(inst, left_s)
        label = f"OR-Tools {left_s:.1f} s"
        results.append((Candidate(label, a.makespan, a.steps, time.perf_counter() - t0), a))
    best_c, best_a = min(results, key=lambda r: (r[0].makespan, r[0].steps))
    return BestAssignment(best_a, best_c.label, tuple(c for c, _ in results))
