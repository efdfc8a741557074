"""File reading errors name the file (and the JSON line)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavswarm.errors import InputError
from mavswarm.files import read_json, read_text


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        read_text(tmp_path / "nope.json")
    assert info.value.source.endswith("nope.json")
    assert "cannot read" in info.value.problem


def test_binary_file(tmp_path: Path) -> None:
    path = tmp_path / "bin.json"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError) as info:
        read_json(path)
    assert info.value.problem == "cannot read: not UTF-8 text"


def test_json_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "bad.json"
    path.write_text('[\n  {"a": 1},\n  {"b": }\n]\n')
    with pytest.raises(InputError) as info:
        read_json(path)
    assert info.value.field == "line 3 column 9"


def test_good_json(tmp_path: Path) -> None:
    path = tmp_path / "ok.json"
    path.write_text('{"x": [1, 2]}')
    assert read_json(path) == {"x": [1, 2]}
