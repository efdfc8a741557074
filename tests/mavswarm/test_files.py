"""File reading errors name the file (and the JSON line); hostile files give one clear error."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavswarm.errors import InputError, brief
from mavswarm.files import read_json, read_text


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        read_text(tmp_path / "nope.json")
    assert info.value.source.endswith("nope.json")
    assert "cannot read" in info.value.problem


def test_directory_is_not_a_file(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        read_text(tmp_path)
    assert "cannot read" in info.value.problem


def test_binary_file(tmp_path: Path) -> None:
    path = tmp_path / "bin.json"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError) as info:
        read_json(path)
    assert info.value.problem == "cannot read: not UTF-8 text (byte 0)"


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


def test_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "bom.json"
    path.write_bytes(b'\xef\xbb\xbf{"x": 1}')
    assert read_json(path) == {"x": 1}
    assert read_text(path) == '{"x": 1}'


def test_too_large_is_refused_before_reading(tmp_path: Path) -> None:
    path = tmp_path / "big.json"
    path.write_bytes(b" " * 5000 + b"[]")
    with pytest.raises(InputError) as info:
        read_json(path, max_bytes=4096)
    assert info.value.problem == (
        "file too large (5002 bytes); the limit for this kind of file is 4096 bytes"
    )
    assert read_json(path, max_bytes=5002) == []


def test_deep_nesting_is_an_input_error(tmp_path: Path) -> None:
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(InputError) as info:
        read_json(path)
    assert "nested too deeply" in info.value.problem


def test_integer_beyond_the_digit_limit(tmp_path: Path) -> None:
    path = tmp_path / "digits.json"
    path.write_text("[" + "9" * 5000 + "]")
    with pytest.raises(InputError) as info:
        read_json(path)
    assert info.value.problem == "invalid input: a number has more than 4300 digits"


def test_brief_shortens_hostile_values() -> None:
    assert brief(10**400) == "an integer of 401 digits"
    assert brief("x" * 100) == "'" + "x" * 36 + "..."
    assert brief([1, 2]) == "[1, 2]"


def test_messages_are_one_line() -> None:
    err = InputError("two\nlines", source="f.json", field="a")
    assert str(err) == "f.json: a: two lines"
