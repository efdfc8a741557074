"""The root of mavswarm's exception hierarchy.

Every error the library raises on purpose derives from :class:`MavswarmError`, so callers can
catch one type. Errors carry their data as attributes (the file, the field, the MAVLink result)
rather than only in the message text.
"""

from __future__ import annotations


class MavswarmError(Exception):
    """Base class of every error raised on purpose by mavswarm."""


class InputError(MavswarmError, ValueError):
    """Bad user input (a scenario, an instance file, a mission file).

    ``source`` names the file (or ``"<memory>"``), ``field`` the path of the offending field in
    dotted/indexed form (``"obstacles[2].max"``), or a line number for line-based formats.
    """

    def __init__(self, problem: str, *, source: str = "<memory>", field: str = "") -> None:
        self.problem = problem
        self.source = source
        self.field = field
        where = f"{source}: {field}: " if field else f"{source}: "
        super().__init__(where + problem)
