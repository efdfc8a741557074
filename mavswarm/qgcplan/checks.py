"""What every mission-file reader checks: typed access to decoded JSON with errors naming the
file and the JSON path, and the checks every item passes (known command and frame, positions
in range, values MISSION_ITEM_INT can carry).
"""

from __future__ import annotations

import math
from typing import Any

from mavswarm.errors import InputError
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import (
    GLOBAL_FRAMES,
    MissionItem,
    coordinate_from_int,
)


def reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not JSON (QGroundControl writes null for NaN)")


def is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class JsonReader:
    """Typed access to a decoded JSON document with errors naming the file and the path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, problem: str) -> InputError:
        return InputError(problem, source=self.source, field=path)

    def obj(self, v: object, path: str) -> dict[str, Any]:
        if not isinstance(v, dict):
            raise self.fail(path, f"expected an object, got {kind_of(v)}")
        return v

    def arr(self, v: object, path: str, n: int | None = None) -> list[Any]:
        if not isinstance(v, list):
            raise self.fail(path, f"expected an array, got {kind_of(v)}")
        if n is not None and len(v) != n:
            raise self.fail(path, f"expected {n} values, got {len(v)}")
        return v

    def key(self, d: dict[str, Any], name: str, path: str) -> Any:
        if name not in d:
            raise self.fail(path, f"missing key {name!r}")
        return d[name]

    def num(self, v: object, path: str, *, null: bool = False) -> float:
        if v is None and null:
            return math.nan
        if not is_number(v):
            wanted = "a number or null" if null else "a number"
            raise self.fail(path, f"expected {wanted}, got {kind_of(v)}")
        assert isinstance(v, int | float)
        return float(v)

    def int_(self, v: object, path: str) -> int:
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if not isinstance(v, int) or isinstance(v, bool):
            raise self.fail(path, f"expected an integer, got {kind_of(v)}")
        return v

    def bool_(self, v: object, path: str) -> bool:
        if not isinstance(v, bool):
            raise self.fail(path, f"expected true or false, got {kind_of(v)}")
        return v

    def latlon(self, v: object, path: str, *, alt: bool) -> tuple[float, ...]:
        a = self.arr(v, path, 3 if alt else 2)
        lat = self.num(a[0], f"{path}[0]")
        lon = self.num(a[1], f"{path}[1]")
        check_latlon(lat, lon, source=self.source, field=path)
        if not alt:
            return lat, lon
        return lat, lon, self.num(a[2], f"{path}[2]")


def kind_of(v: object) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, str):
        return f"the string {v!r}"
    if isinstance(v, dict):
        return "an object"
    if isinstance(v, list):
        return "an array"
    return repr(v)


def check_latlon(lat: float, lon: float, *, source: str, field: str) -> None:
    if not -90.0 <= lat <= 90.0:
        raise InputError(f"latitude {lat} outside [-90, 90]", source=source, field=field)
    if not -180.0 <= lon <= 180.0:
        raise InputError(f"longitude {lon} outside [-180, 180]", source=source, field=field)


def check_item(item: MissionItem, *, source: str, field: str) -> None:
    """Checks every item read from any file: a known command and frame, finite x/y/z
    coordinates in range for global frames, values MISSION_ITEM_INT can carry."""
    if item.command not in mav.enums["MAV_CMD"]:
        raise InputError(f"unknown command id {item.command}", source=source, field=field)
    if item.frame not in mav.enums["MAV_FRAME"]:
        raise InputError(f"unknown frame {item.frame}", source=source, field=field)
    if item.frame in GLOBAL_FRAMES:
        check_latlon(
            coordinate_from_int(item.frame, item.x),
            coordinate_from_int(item.frame, item.y),
            source=source,
            field=field,
        )
    for name in ("param1", "param2", "param3", "param4", "z"):
        if math.isinf(getattr(item, name)):
            raise InputError(f"{name} is infinite", source=source, field=field)
    try:
        item.check()
    except ValueError as exc:
        raise InputError(str(exc), source=source, field=field) from exc
