"""The stub's frames stay byte for byte what they were before the fast encoder and the batched
telemetry: a seeded in-process scenario (``tools/sim_frames_digest.py``: vehicles of both
personalities flying, GPS noise and a lost fix, range sensor, inertial streams; 4 vehicles
for the per-vehicle builders, 10 for the batched ones) against the digests that script
printed for the code before (commit c43495e), and the codec's fast packer against pymavlink's
``pack`` frame by frame."""

from __future__ import annotations

import importlib.util
import itertools
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]

# `PYTHONPATH=<tree of c43495e> python tools/sim_frames_digest.py --vehicles N` (pymavlink)
RECORDED = {
    4: ("9e1f6bf14c20fe1f3e12da2bb379b28f0780af6bfbc6ba79ce87f0fb80d9feea", 2266),
    10: ("33630bd5e9fef024e7204888273ebbf2682c900ff70602f891b83fb6d345dd60", 5364),
}


def _tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "sim_frames_digest", ROOT / "tools" / "sim_frames_digest.py"
    )
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("vehicles", sorted(RECORDED))
def test_frames_match_the_recorded_digest_of_the_previous_code(vehicles: int) -> None:
    assert _tool().digest(encoder="fast", vehicles=vehicles) == RECORDED[vehicles]


def test_fast_encoder_equals_pymavlink_frame_by_frame() -> None:
    tool = _tool()
    pairs = itertools.zip_longest(
        tool.frames(600, encoder="fast"), tool.frames(600, encoder="pymavlink")
    )
    n = 0
    for n, (fast, slow) in enumerate(pairs, 1):
        assert fast == slow, f"frame {n} differs"
    assert n > 1000
