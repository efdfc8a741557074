"""The root of mavswarm's exception hierarchy.

Every error the library raises on purpose derives from :class:`MavswarmError`, so callers can
catch one type. Errors carry their data as attributes (the file, the field, the MAVLink result)
rather than only in the message text.
"""

from __future__ import annotations

from typing import Any


class MavswarmError(Exception):
    """Base class of every error raised on purpose by mavswarm."""


class InputError(MavswarmError, ValueError):
    """Bad user input (a scenario, an instance file, a mission file).

    ``source`` names the file (or ``"<memory>"``), ``field`` the path of the offending field in
    dotted/indexed form (``"obstacles[2].max"``), or a line number for line-based formats.
    The message is one line: newlines in ``problem`` are replaced by spaces.
    """

    def __init__(self, problem: str, *, source: str = "<memory>", field: str = "") -> None:
        problem = " ".join(problem.splitlines())
        self.problem = problem
        self.source = source
        self.field = field
        where = f"{source}: {field}: " if field else f"{source}: "
        super().__init__(where + problem)


def brief(value: Any, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters, for error messages about user values (a
    401-digit integer or a 10 MB string must not flood the terminal)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**limit:
        try:
            return f"an integer of {len(str(abs(value)))} digits"
        except ValueError:  # beyond Python's int-to-str digit limit
            return "an integer of more than 4300 digits"
    text = repr(value)
    if len(text) <= limit:
        return text
    return text[: limit - 3] + "..."
