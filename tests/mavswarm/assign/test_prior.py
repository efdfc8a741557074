"""The distance prior's calibration: the rule that picks beta, and the command that writes the
calibrated checkpoint."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mavswarm.assign.families import Family
from mavswarm.assign.policies.checkpoint import load_checkpoint, save_weights
from mavswarm.assign.policies.networks import build
from mavswarm.assign.prior import calibrate, main
from mavswarm.assign.train_mix import ValSet, validation_sets

torch.set_num_threads(1)

FAMILIES = (Family("paper-5x5", 25, 5, grid=5), Family("continuous-30", 30, 6))


def small_sets() -> list[ValSet]:
    return validation_sets(4, 5, 4, FAMILIES)


def test_calibration_scores_every_beta_and_keeps_the_policy_s_own_prior() -> None:
    torch.manual_seed(0)
    net = build("pointer", hidden=16, distance_prior=0.3).eval()
    cal = calibrate(net, small_sets(), (2.0, 0.5))
    assert sorted(cal.gaps) == [0.0, 0.5, 2.0]  # beta 0 is always scored: the 5 x 5 bound
    assert net.distance_prior == 0.3
    assert cal.paper == "paper-5x5"
    ok = [b for b in cal.gaps if cal.gaps[b]["paper-5x5"] <= cal.gaps[0.0]["paper-5x5"]]
    assert cal.beta in ok
    assert cal.mean(cal.beta) == min(cal.mean(b) for b in ok)
    # an untrained network is far from the local search; a strong nearest-first prior is
    # much closer on 30 continuous PoI (nearest neighbour is ~25 % above it)
    assert cal.gaps[2.0]["continuous-30"] < cal.gaps[0.0]["continuous-30"]


def test_calibration_never_trades_the_paper_setting_away(monkeypatch) -> None:
    """A beta with the best mean but a worse 5 x 5 gap is not kept."""
    table = {
        0.0: {"paper-5x5": 1.0, "continuous-30": 9.0},
        1.0: {"paper-5x5": 1.5, "continuous-30": 2.0},  # best mean, worse grid
        2.0: {"paper-5x5": 0.9, "continuous-30": 6.0},
    }
    net = build("pointer", hidden=8)
    monkeypatch.setattr(
        "mavswarm.assign.prior.validation_gaps", lambda policy, sets: table[policy.distance_prior]
    )
    empty = (np.zeros((0, 1, 2)), np.zeros((0, 1)), np.zeros((0, 2)), np.zeros(0))
    sets = [ValSet(f, *empty) for f in FAMILIES]
    assert calibrate(net, sets, (1.0, 2.0)).beta == 2.0
    with pytest.raises(ValueError, match="betas"):
        calibrate(net, sets, (-1.0,))


def test_the_command_writes_the_calibrated_checkpoint_and_its_table(tmp_path, capsys) -> None:
    torch.manual_seed(1)
    src = tmp_path / "in.pt"
    save_weights(build("transformer", hidden=16, offsets=True), src)
    out = tmp_path / "cal" / "out.pt"
    args = ["--checkpoint", str(src), "--out", str(out), "--betas", "0,3", "--size", "3"]
    assert main([*args, "--paper-size", "3", "--seed", "9"]) == 0
    record = json.loads(out.with_suffix(".json").read_text())
    kept = record["distance_prior"]
    assert kept in (0.0, 3.0)
    assert load_checkpoint(out).distance_prior == kept
    assert set(record["calibration"]["gaps_pct"]) == {"0", "3"}
    assert "<- kept" in capsys.readouterr().out
    for bad in ("-1", "x", "nan"):
        with pytest.raises(SystemExit):
            main(["--checkpoint", str(src), "--out", str(out), "--betas", bad])
