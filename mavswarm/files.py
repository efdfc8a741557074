"""Reading user files with errors that name the file (and, for JSON, the line and column)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mavswarm.errors import InputError


def read_text(path: str | Path) -> str:
    """The file's text; :class:`InputError` naming the file when it cannot be read."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        problem = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
        raise InputError(f"cannot read: {problem}", source=str(p)) from exc


def read_json(path: str | Path) -> Any:
    """The decoded JSON document; errors name the file and the line/column."""
    text = read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg}", source=str(path),
                         field=f"line {exc.lineno} column {exc.colno}") from exc
