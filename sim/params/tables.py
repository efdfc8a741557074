"""Reading the generated parameter tables (``*.tsv`` beside this module) and merging them with
the personalities' hand-written entries."""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import replace
from importlib import resources

from mavswarm.mavlink.dialect import mavlink as mav
from sim.params.spec import ParamSpec

PX4_TABLE = "px4_v1_14.tsv"
COPTER_TABLE = "copter_4_5.tsv"

_TYPES = {
    "INT8": mav.MAV_PARAM_TYPE_INT8,
    "INT16": mav.MAV_PARAM_TYPE_INT16,
    "INT32": mav.MAV_PARAM_TYPE_INT32,
    "REAL32": mav.MAV_PARAM_TYPE_REAL32,
}


def _bound(text: str) -> float | None:
    return float(text) if text else None


def parse_table(text: str) -> tuple[ParamSpec, ...]:
    """The rows of a table (``#`` lines are comments): name, type, default, min, max, unit."""
    out = []
    for line in text.splitlines():
        if not line or line.startswith("#"):
            continue
        name, typ, default, lo, hi, unit = line.split("\t")
        out.append(ParamSpec(name, float(default), _TYPES[typ], _bound(lo), _bound(hi), unit))
    return tuple(out)


@functools.cache
def load_table(filename: str) -> tuple[ParamSpec, ...]:
    """One generated table, read once per process (the specs are shared by every vehicle)."""
    text = resources.files("sim.params").joinpath(filename).read_text(encoding="utf-8")
    return parse_table(text)


def merged(
    table: Iterable[ParamSpec],
    hand: Iterable[ParamSpec],
    sitl_defaults: Iterable[tuple[str, float]] = (),
) -> tuple[ParamSpec, ...]:
    """The hand entries first, in their order (a hand entry wins over the table's, taking the
    table's unit when it names none), then the rest of the table in its order, with the
    defaults the autopilot's SITL start-up sets (:mod:`sim.params.sitl`) over the firmware's."""
    published = {p.name: p for p in table}
    for name, value in sitl_defaults:
        published[name] = replace(published[name], value=value)
    out: list[ParamSpec] = []
    for p in hand:
        pub = published.get(p.name)
        out.append(replace(p, unit=pub.unit) if pub is not None and not p.unit else p)
    have = {p.name for p in out}
    out.extend(p for p in published.values() if p.name not in have)
    return tuple(out)
