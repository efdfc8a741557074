"""Shared by the tests of ``tools/``: the scripts there are files, not a package, so a test
loads the one it checks by path."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _load(name: str) -> ModuleType:
    tools = str(ROOT / "tools")
    if tools not in sys.path:  # a script's own imports of the scripts beside it
        sys.path.insert(0, tools)
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def load_tool() -> Callable[[str], ModuleType]:
    """``load_tool("bench_wake")``: ``tools/bench_wake.py`` as a fresh module."""
    return _load
