"""Calibrating a policy's distance prior on seeded validation sets.

The decoder's distance prior (:meth:`mavswarm.assign.policies.base.Policy.set_distance_prior`)
subtracts ``beta * d * sqrt(N)`` from the logits, ``d`` the normalised distance to each PoI.
It is the test-time half of distance-aware attention reshaping (Wang et al. 2024, "Distance-aware
attention reshaping: enhance generalization of neural solver for large-scale vehicle routing
problems"): a network trained mostly on 20-25 PoI spreads its attention too thin on 50, and a
fixed preference for near PoI brings it back. ``beta`` is not learned; this module picks it
per checkpoint:

* every ``beta`` of a grid is decoded greedily on the calibration sets (the families of
  :data:`mavswarm.assign.train_mix.VAL_FAMILIES`, seeded apart from the training validation and
  from the benchmarks' instances) and scored by its mean gap to the local search;
* the ``beta`` kept is the one with the smallest mean gap among those whose gap on the paper's
  5 x 5 set is not above the gap without a prior (the paper's setting must stay as good).

``python -m mavswarm.assign.prior --checkpoint IN.pt --out OUT.pt`` writes the checkpoint
with the calibrated prior and ``OUT.json`` with the table of every ``beta``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mavswarm.assign.policies.base import Policy
from mavswarm.assign.policies.checkpoint import save_weights
from mavswarm.assign.solvers import read_checkpoint
from mavswarm.assign.train_mix import ValSet, validation_gaps, validation_sets

#: the calibration sets' seed: apart from train_mix's validation (31 337) and the benchmarks'
CALIBRATION_SEED = 777
DEFAULT_BETAS: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0)


@dataclass(frozen=True)
class Calibration:
    beta: float  # the prior kept
    gaps: dict[float, dict[str, float]]  # beta -> family -> greedy gap % to the local search
    paper: str  # the family whose gap may not rise (the paper's 5 x 5 set)

    def mean(self, beta: float) -> float:
        return float(np.mean(list(self.gaps[beta].values())))


def calibrate(
    policy: Policy, sets: Sequence[ValSet], betas: Sequence[float] = DEFAULT_BETAS
) -> Calibration:
    """Score every ``beta`` on ``sets`` (the first is the paper's, whose gap may not rise
    above the gap at ``beta = 0``) and pick one; ``policy`` keeps its own prior after."""
    if not betas or any(b < 0 for b in betas):
        raise ValueError("betas must be a non-empty list of values >= 0")
    grid = sorted({0.0, *map(float, betas)})
    own = policy.distance_prior
    gaps: dict[float, dict[str, float]] = {}
    try:
        for beta in grid:
            policy.set_distance_prior(beta)
            gaps[beta] = validation_gaps(policy, sets)
    finally:
        policy.set_distance_prior(own)
    paper = sets[0].family.name
    allowed = [b for b in grid if gaps[b][paper] <= gaps[0.0][paper]]
    best = min(allowed, key=lambda b: (float(np.mean(list(gaps[b].values()))), b))
    return Calibration(best, gaps, paper)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m mavswarm.assign.prior",
        description="calibrate a policy checkpoint's distance prior on seeded validation sets",
    )
    ap.add_argument("--checkpoint", required=True, help="the policy checkpoint (NAME.pt)")
    ap.add_argument("--out", required=True, help="where to write it with the prior (OUT.pt)")
    ap.add_argument("--betas", default=",".join(f"{b:g}" for b in DEFAULT_BETAS))
    ap.add_argument("--size", type=int, default=48, help="instances per family")
    ap.add_argument("--paper-size", type=int, default=128, help="instances of the 5 x 5 set")
    ap.add_argument("--seed", type=int, default=CALIBRATION_SEED)
    args = ap.parse_args(argv)
    try:
        betas = [float(b) for b in args.betas.split(",") if b.strip()]
    except ValueError:
        ap.error(f"--betas: not a comma-separated list of numbers: {args.betas!r}")
    if not betas or any(not (b >= 0 and np.isfinite(b)) for b in betas):
        ap.error("--betas: values must be finite and >= 0")
    if args.size < 1 or args.paper_size < 1:
        ap.error("--size and --paper-size must be >= 1")
    torch.set_num_threads(1)
    policy = read_checkpoint(args.checkpoint)
    print(f"building the calibration sets (seed {args.seed})...", file=sys.stderr, flush=True)
    sets = validation_sets(args.size, args.seed, args.paper_size)
    cal = calibrate(policy, sets, betas)
    names = [vs.family.name for vs in sets]
    print("beta    " + " ".join(f"{n:>14}" for n in names) + "      mean")
    for beta, row in cal.gaps.items():
        mark = "  <- kept" if beta == cal.beta else ""
        print(
            f"{beta:<7g} "
            + " ".join(f"{row[n]:13.2f}%" for n in names)
            + f" {cal.mean(beta):8.2f}%{mark}"
        )
    policy.set_distance_prior(cal.beta)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_weights(policy, out)
    record = {
        "source": str(args.checkpoint),
        "distance_prior": cal.beta,
        "calibration": {
            "seed": args.seed,
            "size": args.size,
            "paper_size": args.paper_size,
            "rule": f"smallest mean greedy gap to the local search; {cal.paper} not above beta 0",
            "gaps_pct": {
                f"{b:g}": {k: round(v, 3) for k, v in r.items()} for b, r in cal.gaps.items()
            },
        },
    }
    out.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"kept distance prior {cal.beta:g}; wrote {out} and {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
