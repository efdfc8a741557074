"""The loop the three REINFORCE trainers share: budget, learning rate, best weights, record.

References: Williams (1992) REINFORCE; Bello et al. (2017) gradient clipping; Loshchilov and
Hutter (2017) the cosine learning-rate decay. The trainers (:mod:`mavswarm.assign.train`,
:mod:`mavswarm.assign.train_mix`, :mod:`mavswarm.assign.train_makespan`) keep what is their own
(instance generator, rollout and cost, validation); here is what is the same in all three:

* :class:`UpdateLoop`: the time or update budget, the cosine decay of the learning rate over
  it, one gradient step (clipped) per update, a validation every ``eval_every_s`` and once
  before and once after training, the wall and CPU times;
* :func:`eval_mode` and :func:`mean_gap_pct` for the validations;
* :class:`BestWeights`: a copy of the weights of the best validation so far, put back at the
  end;
* :func:`write_record`: the ``NAME.json`` training record beside a checkpoint ``NAME.pt``;
* :func:`plot_set_curves`: each validation set's curve and their mean against training time;
* the command lines' shared parts: :func:`add_budget_options`, :class:`ProgressLine`,
  :func:`command_line`.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import multiprocessing
import resource
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol, TextIO

import numpy as np
import torch
from torch import nn


class Network(Protocol):
    """What a checkpoint record needs of a network: its name, constructor config, size."""

    @property
    def name(self) -> str: ...

    @property
    def config(self) -> dict[str, Any]: ...

    def n_parameters(self) -> int: ...


def cosine_lr(lr: float, final_fraction: float, frac: float) -> float:
    """The learning rate at ``frac`` (0..1) of the budget: ``lr`` decayed along a half cosine
    to ``final_fraction * lr``."""
    return lr * (final_fraction + (1 - final_fraction) * 0.5 * (1 + math.cos(math.pi * frac)))


@contextmanager
def eval_mode(net: nn.Module) -> Iterator[nn.Module]:
    """``net`` in eval mode for the block; its training flag is put back after."""
    was_training = net.training
    net.eval()
    try:
        yield net
    finally:
        net.train(was_training)


def mean_gap_pct(values: np.ndarray, ref: np.ndarray) -> float:
    """The mean relative gap (%) of ``values`` to ``ref``, instance by instance."""
    return float(100 * np.mean((values - ref) / ref))


class BestWeights:
    """A copy of a network's weights: its initial ones, then those of each validation better
    (smaller) than all before it."""

    def __init__(self, net: nn.Module) -> None:
        self.value = math.inf
        self.state = copy.deepcopy(net.state_dict())

    def offer(self, net: nn.Module, value: float, eligible: bool = True) -> bool:
        """Keep ``net``'s weights if ``value`` is below the best so far (and ``eligible``)."""
        if value < self.value and eligible:
            self.value = value
            self.state = copy.deepcopy(net.state_dict())
            return True
        return False

    def restore(self, net: nn.Module) -> None:
        net.load_state_dict(self.state)


class BudgetConfig(Protocol):
    """The fields of a trainer's config that :meth:`Budget.of` reads."""

    @property
    def lr(self) -> float: ...
    @property
    def lr_final_fraction(self) -> float: ...
    @property
    def clip_grad(self) -> float: ...
    @property
    def minutes(self) -> float: ...
    @property
    def iterations(self) -> int: ...
    @property
    def eval_every_s(self) -> float: ...


@dataclass(frozen=True)
class Budget:
    """How long a trainer runs and how its learning rate and validations go."""

    lr: float
    lr_final_fraction: float
    clip_grad: float
    minutes: float
    iterations: int  # 0: until the time budget is spent
    eval_every_s: float

    @classmethod
    def of(cls, cfg: BudgetConfig) -> Budget:
        """The budget fields of a trainer's config."""
        return cls(
            cfg.lr,
            cfg.lr_final_fraction,
            cfg.clip_grad,
            cfg.minutes,
            cfg.iterations,
            cfg.eval_every_s,
        )


#: a validation: (seconds since the start, updates so far) -> the value to report, or None
Evaluate = Callable[[float, int], float | None]


class UpdateLoop:
    """One REINFORCE run's skeleton. Iterating yields, before each update, the fraction of the
    budget spent (the learning rate of every parameter group is already set to the cosine
    schedule, times the group's ``"scale"`` where it has one); :meth:`step` takes the update's
    loss. The clock starts at construction; :meth:`start` validates once before the first
    update, :meth:`finish` once after the last (and puts the best weights back)."""

    def __init__(
        self,
        params: Sequence[nn.Parameter] | Iterator[nn.Parameter],
        opt: torch.optim.Optimizer,
        budget: Budget,
        evaluate: Evaluate,
    ) -> None:
        self.t0, self.c0 = time.monotonic(), time.process_time()
        self.params = list(params)
        self.opt = opt
        self.budget = budget
        self.evaluate = evaluate
        self.iteration = 0
        self.instances_seen = 0
        self.wall_s = 0.0
        self.cpu_s = 0.0
        self._last_eval = self.t0

    def elapsed_s(self) -> float:
        return time.monotonic() - self.t0

    def start(self) -> float | None:
        """The validation before training (its time counts as training time)."""
        val = self.evaluate(self.elapsed_s(), self.iteration)
        self._last_eval = time.monotonic()
        return val

    def __iter__(self) -> Iterator[float]:
        b = self.budget
        budget_s = b.minutes * 60.0
        while True:
            elapsed = self.elapsed_s()
            if b.iterations > 0 and self.iteration >= b.iterations:
                return
            if b.iterations <= 0 and elapsed >= budget_s:
                return
            frac = (
                min(1.0, self.iteration / b.iterations) if b.iterations > 0 else elapsed / budget_s
            )
            lr = cosine_lr(b.lr, b.lr_final_fraction, frac)
            for group in self.opt.param_groups:
                group["lr"] = lr * group["scale"] if "scale" in group else lr
            yield frac

    def step(self, loss: torch.Tensor, instances: int) -> tuple[float, float | None]:
        """One clipped gradient step on ``loss``; a validation if ``eval_every_s`` has passed
        since the last. Returns the seconds since the start and that validation's value."""
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params, self.budget.clip_grad)
        self.opt.step()
        self.iteration += 1
        self.instances_seen += instances
        now = time.monotonic()
        val = None
        if now - self._last_eval >= self.budget.eval_every_s:
            val = self.evaluate(now - self.t0, self.iteration)
            self._last_eval = time.monotonic()
        return now - self.t0, val

    def finish(self, net: nn.Module, best: BestWeights | None) -> None:
        """Stop the clocks (``wall_s`` before, ``cpu_s`` after the last validation), put the
        ``best`` weights back into ``net`` (when given) and leave it in eval mode."""
        self.wall_s = self.elapsed_s()
        self.evaluate(self.wall_s, self.iteration)
        self.cpu_s = time.process_time() - self.c0
        if best is not None:
            best.restore(net)
        net.eval()


def run_fields(
    config: Any, wall_s: float, iterations: int, instances_seen: int, cpu_s: float | None = None
) -> dict[str, Any]:
    """The record's fields every trainer writes: its config (a dataclass), the wall time
    (and the CPU time when given), the updates and the instances seen."""
    fields: dict[str, Any] = {"train_config": asdict(config), "train_wall_s": round(wall_s, 1)}
    if cpu_s is not None:
        fields["train_cpu_s"] = round(cpu_s, 1)
    fields.update(iterations=iterations, instances_seen=instances_seen)
    return fields


def write_record(
    path_pt: str | Path,
    net: Network,
    fields: Mapping[str, Any],
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``NAME.json`` beside ``path_pt``: the network's name, config and size, then
    ``fields``, the torch version and ``extra``; return what was written."""
    meta: dict[str, Any] = {
        "policy": net.name,
        "network_config": net.config,
        "parameters": net.n_parameters(),
        **fields,
        "torch": torch.__version__,
    }
    if extra:
        meta.update(extra)
    Path(path_pt).with_suffix(".json").write_text(
        json.dumps(meta, indent=1) + "\n", encoding="utf-8"
    )
    return meta


#: a validation curve with one value per set: (elapsed s, iteration, mean, {set: value})
SetCurve = Sequence[tuple[float, int, float, Mapping[str, float]]]


def set_curve_record(curve: SetCurve) -> list[list[Any]]:
    """The curve as the JSON record holds it (seconds to 0.1, values to 0.001)."""
    return [
        [round(s, 1), i, round(m, 3), {k: round(v, 3) for k, v in g.items()}]
        for s, i, m, g in curve
    ]


def plot_set_curves(curve: SetCurve, path: str | Path, title: str, ylabel: str) -> None:
    """Each validation set's value and their mean against training time (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    minutes = [c[0] / 60 for c in curve]
    for name in curve[0][3]:
        ax.plot(minutes, [c[3][name] for c in curve], marker=".", lw=1, label=name)
    ax.plot(minutes, [c[2] for c in curve], "k-", lw=2, label="mean")
    ax.axhline(0.0, color="k", ls="--", lw=0.8)
    ax.set_xlabel("training time (min, wall)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(Path(path), dpi=90)
    plt.close(fig)


def add_budget_options(ap: argparse.ArgumentParser, minutes: float) -> None:
    """``--minutes`` (wall-time budget, default ``minutes``) and ``--iterations``."""
    ap.add_argument("--minutes", type=float, default=minutes)
    ap.add_argument("--iterations", type=int, default=0)


def add_validation_options(ap: argparse.ArgumentParser, eval_every_s: float, val_size: int) -> None:
    """``--eval-every`` (seconds between validations) and ``--val-size``."""
    ap.add_argument("--eval-every", type=float, default=eval_every_s)
    ap.add_argument("--val-size", type=int, default=val_size)


def command_line(prog: str, argv: Sequence[str] | None, sys_argv: Sequence[str]) -> str:
    """The command as the JSON record holds it: ``prog`` and its arguments."""
    return prog + " " + " ".join(sys_argv[1:] if argv is None else argv)


class ProgressLine:
    """A one-line progress bar a command line redraws on ``stream`` after each update: the
    share of the budget spent, the update, the seconds, the trainer's own text and the last
    validation value (``val_format``). Nothing is written when ``quiet``."""

    def __init__(
        self,
        stream: TextIO,
        iterations: int,
        minutes: float,
        *,
        val_format: str = "val gap {:6.2f} %",
        quiet: bool = False,
    ) -> None:
        self.stream = stream
        self.iterations = iterations
        self.minutes = minutes
        self.val_format = val_format
        self.quiet = quiet
        self.val = float("nan")

    def show(self, iteration: int, elapsed_s: float, text: str, val: float | None) -> None:
        """Redraw after update ``iteration`` (``val``: a validation's value, if it had one)."""
        if val is not None:
            self.val = val
        if self.quiet:
            return
        frac = iteration / self.iterations if self.iterations else elapsed_s / (60 * self.minutes)
        bar = "#" * int(30 * min(1.0, frac))
        self.stream.write(
            f"\r[{bar:<30s}] it {iteration:5d} {elapsed_s:6.0f} s {text} "
            + self.val_format.format(self.val)
        )
        self.stream.flush()

    def end(self) -> None:
        """End the line (after the last update)."""
        if not self.quiet:
            self.stream.write("\n")


class SpawnedWorkers:
    """``workers`` spawned processes (no pool for 0) for a teacher that solves the next
    update's instances meanwhile (``train_mix``, ``train_makespan``), and the CPU seconds
    they used."""

    def __init__(self, workers: int) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.pool = ProcessPoolExecutor(workers, mp_context=ctx) if workers > 0 else None
        self._cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)

    def close(self) -> float:
        """Stop the workers; their CPU seconds (0 without a pool)."""
        if self.pool is None:
            return 0.0
        self.pool.shutdown(wait=True, cancel_futures=True)
        now = resource.getrusage(resource.RUSAGE_CHILDREN)
        return (now.ru_utime - self._cpu0.ru_utime) + (now.ru_stime - self._cpu0.ru_stime)
