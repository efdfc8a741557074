"""tools/bench_assign_families.py: which networks a run compares."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import torch

from mavswarm.assign.solvers import shipped_checkpoint


def test_a_checkpoint_dir_adds_checkpoints_and_keeps_the_shipped_policies(
    load_tool: Callable[[str], ModuleType], tmp_path: Path
) -> None:
    """``--checkpoint-dir`` holding only new checkpoints: the ``--policies`` rows still get
    the shipped networks, the named checkpoints come from the folder, an unknown name is
    skipped."""
    bench = load_tool("bench_assign_families")
    shutil.copy(shipped_checkpoint("pointer-mix"), tmp_path / "mine.pt")
    nets = bench.load_nets(["pointer"], ["mine", "nowhere"], str(tmp_path))
    assert sorted(nets) == ["mine", "pointer"]
    shipped = bench.load_nets(["pointer"], ["pointer-mix"], None)
    for key in ("pointer", "mine"):
        other = shipped["pointer" if key == "pointer" else "pointer-mix"]
        for a, b in zip(nets[key].parameters(), other.parameters(), strict=True):
            assert torch.equal(a, b)
