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


def test_several_makespan_checkpoints_get_rows_of_their_own(
    load_tool: Callable[[str], ModuleType], tmp_path: Path
) -> None:
    """``--makespan-checkpoint A,B`` compares both decoders in one run, each row labelled by
    its file; '' is the packaged one under the old labels, ``None`` no such rows."""
    bench = load_tool("bench_assign_families")
    from mavswarm.assign.policies.makespan import MakespanNet, save_makespan

    save_makespan(
        MakespanNet(hidden=32, blocks=1, heads=4, ff=64, per_drone=True), tmp_path / "a.pt"
    )
    shutil.copy(tmp_path / "a.pt", tmp_path / "b.pt")
    nets = bench.load_makespan_nets(f"{tmp_path / 'a.pt'},{tmp_path / 'b.pt'}")
    assert list(nets) == ["neural makespan [a]", "neural makespan [b]"]
    assert all(n.per_drone for n in nets.values())
    assert list(bench.load_makespan_nets("")) == ["neural makespan"]
    assert bench.load_makespan_nets(None) == {}
    rows = bench.multi_family_rows(
        2, 1, {}, 0.1, {"neural makespan [a]": nets["neural makespan [a]"]}
    )
    labels = [r["method"] for r in rows["rows"]]
    assert "neural makespan [a] greedy" in labels
    assert "neural makespan [a] greedy+aug8, batch of 1" in labels
    assert all(r["respecting_pct"] == 100.0 for r in rows["rows"])
