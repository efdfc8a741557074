"""REINFORCE baselines: the value a sampled order's cost is compared with in training.

The policy gradient of REINFORCE (Williams 1992) weights each sampled order's log-probability
by its cost minus a baseline, which lowers the variance without biasing the gradient. Three
baselines, chosen by :attr:`mavswarm.assign.train.TrainConfig.baseline`:

* ``pomo`` (:func:`pomo_baseline`; Kwon et al. 2020): the mean cost over all samples of all
  symmetric copies of the same instance;
* ``ema`` (:class:`EmaBaseline`; Bello et al. 2017): an exponential moving average of the
  batch's mean cost;
* ``rollout`` (:class:`RolloutBaseline`; Kool et al. 2019): the cost of the greedy order of a
  frozen copy of the policy, replaced by the trained policy when a one-sided paired t-test on a
  fixed validation set says that it is better.

These are training baselines only. The classical order solvers (exact DP, nearest neighbour,
local search), to which the policies are compared, are :mod:`mavswarm.assign.classical`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch

from mavswarm.assign.policies.base import Batch, Policy, rollout

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
REINFORCE_BASELINES = ("pomo", "ema", "rollout")


def pomo_baseline(cost: FloatArray, group: int) -> FloatArray:
    """Each cost's baseline: the mean of its group, the ``group`` consecutive costs of one
    instance (all its symmetric copies and samples, instance-major)."""
    return np.repeat(cost.reshape(-1, group).mean(1), group)


@dataclass
class EmaBaseline:
    """``value <- beta * value + (1 - beta) * mean(cost)`` per batch (the first batch's mean to
    start); every cost of the batch gets the updated value."""

    beta: float
    value: float | None = None

    def __call__(self, cost: FloatArray) -> FloatArray:
        mean = float(cost.mean())
        self.value = mean if self.value is None else self.beta * self.value + (1 - self.beta) * mean
        return np.full_like(cost, self.value)


class RolloutBaseline:
    """The greedy rollout of a frozen copy of the policy, and its validation steps."""

    def __init__(
        self, policy: Policy, validate: Callable[[Policy], FloatArray], p_value: float
    ) -> None:
        self.policy = copy.deepcopy(policy).eval()
        self.val_steps = validate(self.policy)
        self.p_value = p_value
        self.updates = 0

    def __call__(
        self, batch: Batch, costs_of: Callable[[IntArray], FloatArray], samples: int
    ) -> FloatArray:
        """Baselines for ``samples`` sampled orders per row of ``batch`` (sample-major within
        a row): the cost (``costs_of``) of the frozen policy's greedy order of that row."""
        with torch.inference_mode():
            dec = rollout(self.policy, batch, greedy=True)
        return np.repeat(costs_of(dec.orders.numpy()), samples)

    def consider(self, policy: Policy, val_steps: FloatArray) -> bool:
        """Freeze a copy of ``policy`` as the new baseline if its validation steps are lower
        on average and a one-sided paired t-test gives p < ``p_value``."""
        if not (val_steps - self.val_steps).mean() < 0:
            return False
        from scipy.stats import ttest_rel

        p = float(ttest_rel(val_steps, self.val_steps, alternative="less").pvalue)
        if p >= self.p_value:
            return False
        self.policy = copy.deepcopy(policy).eval()
        self.val_steps = val_steps
        self.updates += 1
        return True
