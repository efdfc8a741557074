"""The stub's frames stay byte for byte what they were before the fast encoder and the batched
telemetry: a seeded in-process scenario (``tools/sim_frames_digest.py``: four vehicles of
both personalities flying, GPS noise, range sensor, inertial streams) against the digest that
script printed for the code before (commit c43495e), and the codec's fast packer against
pymavlink's ``pack`` frame by frame."""

from __future__ import annotations

import importlib.util
import itertools
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]

# `PYTHONPATH=<tree of c43495e> python tools/sim_frames_digest.py` (1500 steps, pymavlink)
RECORDED_DIGEST = "b5a466c657e1387cc249d47bcb41cdf082ce2ea5c9a2be9a0e49af5d2e9aa521"
RECORDED_FRAMES = 3397


def _tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "sim_frames_digest", ROOT / "tools" / "sim_frames_digest.py"
    )
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_frames_match_the_recorded_digest_of_the_previous_code() -> None:
    assert _tool().digest(encoder="fast") == (RECORDED_DIGEST, RECORDED_FRAMES)


def test_fast_encoder_equals_pymavlink_frame_by_frame() -> None:
    tool = _tool()
    pairs = itertools.zip_longest(
        tool.frames(600, encoder="fast"), tool.frames(600, encoder="pymavlink")
    )
    n = 0
    for n, (fast, slow) in enumerate(pairs, 1):
        assert fast == slow, f"frame {n} differs"
    assert n > 1000
