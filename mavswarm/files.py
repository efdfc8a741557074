"""Reading user files with errors that name the file (and, for JSON, the line and column).

Every user file (scenario, instance list, waypoint file) goes through :func:`read_text`: it
refuses a file larger than the caller's limit before reading it (a 200 MB file must not stall
a command for minutes), accepts UTF-8 with or without a byte-order mark (Windows editors and
Mission Planner write one) and names the file in every error. :func:`read_json` adds the JSON
errors the standard library reports as tracebacks rather than as :class:`json.JSONDecodeError`:
nesting deeper than the parser's recursion limit (``RecursionError``) and integers longer than
Python's 4300-digit conversion limit (``ValueError``). JSON is RFC 8259; ``NaN`` and
``Infinity`` are not JSON and are refused by the fields that read numbers.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from mavswarm.errors import InputError

#: Default size limit of a user file (bytes); formats pass their own (docs/robustness.md).
MAX_FILE_BYTES = 64 * 1024 * 1024


def _size(n: int) -> str:
    return f"{n / 1024 / 1024:.1f} MiB" if n >= 1024 * 1024 else f"{n} bytes"


def read_text(path: str | Path, *, max_bytes: int = MAX_FILE_BYTES) -> str:
    """The file's text; :class:`InputError` naming the file when it cannot be read, is not
    UTF-8 or is larger than ``max_bytes``. A leading UTF-8 byte-order mark is dropped."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = fh.read(max_bytes + 1)  # never more, even from a pipe or a device
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", source=str(p)) from exc
    if len(data) > max_bytes:
        try:
            total = _size(p.stat().st_size)
        except OSError:
            total = f"more than {_size(max_bytes)}"
        raise InputError(
            f"file too large ({total}); the limit for this kind of file is {_size(max_bytes)}",
            source=str(p),
        )
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"cannot read: not UTF-8 text (byte {exc.start})", source=str(p)) from exc


def parse_json(text: str, *, source: str = "<memory>") -> Any:
    """The decoded JSON document of ``text``; every failure is an :class:`InputError`."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"invalid JSON: {exc.msg}", source=source, field=f"line {exc.lineno} column {exc.colno}"
        ) from exc
    except RecursionError as exc:
        raise InputError(
            "invalid input: arrays/objects nested too deeply for the JSON parser "
            "(no mavswarm file nests more than a few levels)",
            source=source,
        ) from exc
    except ValueError as exc:  # int() refuses integers of more than 4300 digits
        raise InputError(
            "invalid input: a number has more than 4300 digits", source=source
        ) from exc


def read_json(path: str | Path, *, max_bytes: int = MAX_FILE_BYTES) -> Any:
    """The decoded JSON document; errors name the file and the line/column."""
    return parse_json(read_text(path, max_bytes=max_bytes), source=str(path))


def check_output(path: str | Path, option: str) -> None:
    """Refuse an output path that cannot be written (a directory, a missing or unwritable
    directory), so that a command fails before its work rather than after it."""
    p = Path(path)
    parent = p.parent
    if p.is_dir():
        raise InputError("is a directory; give a file name", source=str(p), field=option)
    if not parent.is_dir():
        raise InputError(f"directory {str(parent)!r} does not exist", source=str(p), field=option)
    if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise InputError("not writable", source=str(p), field=option)
