"""The policy checkpoint file: ``NAME.pt`` holds the network's name, its constructor config and
its weights (``torch.save`` of ``{"name", "config", "state_dict"}``).

Inference (:mod:`mavswarm.assign.solvers`) reads checkpoints here and training
(:mod:`mavswarm.assign.train`) writes them here, so loading a policy never imports the
training code (its REINFORCE loop, optimiser and SciPy t-test).
"""

from __future__ import annotations

from pathlib import Path

import torch

from mavswarm.assign.policies.base import Policy
from mavswarm.assign.policies.networks import build


def save_weights(policy: Policy, path: str | Path) -> None:
    """Write ``policy`` (name, config, a detached copy of the weights) to ``path``."""
    torch.save(
        {
            "name": policy.name,
            "config": policy.config,
            "state_dict": {k: v.detach().clone() for k, v in policy.state_dict().items()},
        },
        Path(path),
    )


def load_checkpoint(path: str | Path) -> Policy:
    """The policy in a checkpoint file, in eval mode (weights only: nothing is unpickled)."""
    data = torch.load(Path(path), map_location="cpu", weights_only=True)
    pol = build(data["name"], **data["config"])
    pol.load_state_dict(data["state_dict"])
    pol.eval()
    return pol
