"""tools/bench_assign_families.py: which networks a run compares."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path
from types import ModuleType

import torch

from mavswarm.assign.solvers import shipped_checkpoint

ROOT = Path(__file__).resolve().parents[2]


def _bench() -> ModuleType:
    sys.path.insert(0, str(ROOT / "tools"))
    spec = importlib.util.spec_from_file_location(
        "bench_assign_families", ROOT / "tools" / "bench_assign_families.py"
    )
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_checkpoint_dir_adds_checkpoints_and_keeps_the_shipped_policies(tmp_path: Path) -> None:
    """``--checkpoint-dir`` holding only new checkpoints: the ``--policies`` rows still get
    the shipped networks, the named checkpoints come from the folder, an unknown name is
    skipped."""
    bench = _bench()
    shutil.copy(shipped_checkpoint("pointer-mix"), tmp_path / "mine.pt")
    nets = bench.load_nets(["pointer"], ["mine", "nowhere"], str(tmp_path))
    assert sorted(nets) == ["mine", "pointer"]
    shipped = bench.load_nets(["pointer"], ["pointer-mix"], None)
    for key in ("pointer", "mine"):
        other = shipped["pointer" if key == "pointer" else "pointer-mix"]
        for a, b in zip(nets[key].parameters(), other.parameters(), strict=True):
            assert torch.equal(a, b)
