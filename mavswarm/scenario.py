"""Scenario files: the one world description shared by the SITL stub, the planners and the bridge.

A scenario is a JSON document (prose and schema: ``docs/scenario.md``).
Positions are in a local frame anchored at ``home``: ``north_m``, ``east_m`` and, in 3D,
``alt_m`` (metres above home, positive up). MAVLink's LOCAL_NED is the same frame with
``down = -alt``.

Every error names the file and the field (``pois[3].position: expected 2 or 3 numbers``); a
scenario is validated completely before anything is built from it.

Supported sizes (``docs/robustness.md``), refused at once beyond: a file of at most
:data:`MAX_SCENARIO_BYTES`, at most :data:`MAX_POIS` PoI and :data:`MAX_OBSTACLES` obstacles,
every coordinate and size within :data:`MAX_COORD_M` of home (the flat-earth local frame of
``mavswarm.geo`` is meant for a site, not a continent). A PoI or a spawn point strictly inside
an obstacle is an error: no drone can map such a PoI, and a drone spawned there collides at
once.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from mavswarm.errors import InputError, brief
from mavswarm.files import read_json

Autopilot = Literal["ardupilot", "px4"]
AUTOPILOTS: tuple[Autopilot, ...] = ("ardupilot", "px4")
FloatArray = npt.NDArray[np.float64]

MAX_SCENARIO_BYTES = 8 * 1024 * 1024  #: file size limit (10,000 PoI take about 1 MB)
MAX_POIS = 10_000
MAX_OBSTACLES = 10_000
MAX_COORD_M = 100_000.0  #: |coordinate| and sizes, metres from home


@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL


@dataclass(frozen=True)
class Box:
    """Axis-aligned box. In 2D scenarios ``min_m[2]``/``max_m[2]`` span the whole area height."""

    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]

    @property
    def height_m(self) -> float:
        return self.max_m[2] - self.min_m[2]


@dataclass(frozen=True)
class Column:
    """Vertical cylinder standing on the ground."""

    center_m: tuple[float, float]
    radius_m: float
    height_m: float

    def bounding_box(self) -> Box:
        n, e = self.center_m
        r = self.radius_m
        return Box((n - r, e - r, 0.0), (n + r, e + r, self.height_m))


Obstacle = Box | Column


@dataclass(frozen=True)
class Vehicle:
    system_id: int
    spawn_m: tuple[float, float, float]  # north, east, alt above home (alt normally 0)
    autopilot: Autopilot


@dataclass(frozen=True)
class Poi:
    position_m: tuple[float, float, float]  # north, east, alt (alt = cruise alt in 2D)
    high_priority: bool


#: fault names of a scenario's ``faults`` list (docs/scenario.md); ``link_loss`` needs a
#: ``duration_s``, the others take one optionally (the matching ``_ok`` follows then)
FAULTS: tuple[str, ...] = (
    "gps_off",
    "gps_ok",
    "motor_off",
    "motor_ok",
    "battery_off",
    "battery_ok",
    "mag_off",
    "mag_ok",
    "baro_off",
    "baro_ok",
    "link_loss",
)
MAX_FAULTS = 10_000


@dataclass(frozen=True)
class Fault:
    """One entry of the timed fault list: ``fault`` hits vehicle ``vehicle`` (system id) at
    ``t_s`` simulated seconds, for ``duration_s`` (None: until a later entry undoes it)."""

    t_s: float
    vehicle: int
    fault: str
    duration_s: float | None = None


@dataclass(frozen=True)
class Scenario:
    name: str
    dims: Literal[2, 3]
    home: Home
    area_min_m: tuple[float, float, float]
    area_max_m: tuple[float, float, float]
    obstacles: tuple[Obstacle, ...]
    vehicles: tuple[Vehicle, ...]
    pois: tuple[Poi, ...]
    params: Mapping[str, float] = field(default_factory=dict)
    source: str = "<memory>"
    faults: tuple[Fault, ...] = ()

    def poi_array(self) -> FloatArray:
        """(P, 3) PoI positions (north, east, alt)."""
        return np.array([p.position_m for p in self.pois], dtype=float).reshape(-1, 3)

    def priority_array(self) -> npt.NDArray[np.bool_]:
        return np.array([p.high_priority for p in self.pois], dtype=bool)

    def spawn_array(self) -> FloatArray:
        return np.array([v.spawn_m for v in self.vehicles], dtype=float).reshape(-1, 3)

    def box_array(self) -> FloatArray:
        """(K, 2, 3) min/max corners of every obstacle (columns by their bounding box)."""
        boxes = [o if isinstance(o, Box) else o.bounding_box() for o in self.obstacles]
        return np.array([[b.min_m, b.max_m] for b in boxes], dtype=float).reshape(-1, 2, 3)

    def param(self, name: str, default: float) -> float:
        return float(self.params.get(name, default))

    def inside_obstacle(self, points_m: FloatArray, margin_m: float = 0.0) -> npt.NDArray[np.bool_]:
        """Which of the (N, 3) points lie inside (or within ``margin_m`` of) any obstacle."""
        pts = np.asarray(points_m, dtype=float).reshape(-1, 3)
        hit = np.zeros(len(pts), dtype=bool)
        for o in self.obstacles:
            if isinstance(o, Box):
                lo = np.asarray(o.min_m) - margin_m
                hi = np.asarray(o.max_m) + margin_m
                hit |= np.all((pts >= lo) & (pts <= hi), axis=1)
            else:
                d = np.hypot(pts[:, 0] - o.center_m[0], pts[:, 1] - o.center_m[1])
                hit |= (d <= o.radius_m + margin_m) & (pts[:, 2] <= o.height_m + margin_m)
        return hit

    def to_dict(self) -> dict[str, Any]:
        """The JSON document :func:`parse_scenario` reads back to an equal scenario."""
        n = self.dims

        def obstacle(o: Obstacle) -> dict[str, Any]:
            if isinstance(o, Box):
                return {"type": "box", "min": list(o.min_m[:n]), "max": list(o.max_m[:n])}
            return {
                "type": "column",
                "center": list(o.center_m),
                "radius_m": o.radius_m,
                "height_m": o.height_m,
            }

        return {
            "name": self.name,
            "dims": self.dims,
            "home": {
                "lat_deg": self.home.lat_deg,
                "lon_deg": self.home.lon_deg,
                "alt_m": self.home.alt_m,
            },
            "area": {"min": list(self.area_min_m[:n]), "max": list(self.area_max_m[:n])},
            "obstacles": [obstacle(o) for o in self.obstacles],
            "vehicles": [
                {"system_id": v.system_id, "spawn": list(v.spawn_m), "autopilot": v.autopilot}
                for v in self.vehicles
            ],
            "pois": [
                {
                    "position": list(p.position_m[:n]),
                    "priority": "high" if p.high_priority else "low",
                }
                for p in self.pois
            ],
            "params": dict(self.params),
            **(
                {
                    "faults": [
                        {"t_s": f.t_s, "vehicle": f.vehicle, "fault": f.fault}
                        | ({} if f.duration_s is None else {"duration_s": f.duration_s})
                        for f in self.faults
                    ]
                }
                if self.faults
                else {}
            ),
        }


class _Reader:
    """Small helper that knows where it is in the document, for error messages."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, problem: str) -> InputError:
        return InputError(problem, source=self.source, field=path)

    def obj(self, value: Any, path: str, allowed: set[str]) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(path, f"expected an object, got {type(value).__name__}")
        unknown = set(value) - allowed
        if unknown:
            raise self.fail(path, f"unknown field(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
        return value

    def num(
        self, value: Any, path: str, *, positive: bool = False, limit: float | None = None
    ) -> float:
        """A finite number; ``limit``: its magnitude must not exceed it (metres)."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(path, f"expected a number, got {brief(value)}")
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            raise self.fail(path, f"expected a finite number, got {brief(value)}")
        if positive and x <= 0:
            raise self.fail(path, f"must be > 0, got {brief(value)}")
        if limit is not None and abs(x) > limit:
            raise self.fail(
                path, f"expected a number within +-{limit:g} m of home, got {brief(value)}"
            )
        return x

    def vec(self, value: Any, path: str, lengths: Sequence[int]) -> tuple[float, ...]:
        """A position: 2 or 3 numbers, each within :data:`MAX_COORD_M`."""
        if not isinstance(value, list) or len(value) not in lengths:
            want = " or ".join(str(n) for n in lengths)
            raise self.fail(path, f"expected a list of {want} numbers, got {brief(value)}")
        return tuple(self.num(v, f"{path}[{i}]", limit=MAX_COORD_M) for i, v in enumerate(value))

    def lst(self, value: Any, path: str, max_len: int | None = None) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(path, f"expected a list, got {type(value).__name__}")
        if max_len is not None and len(value) > max_len:
            raise self.fail(
                path, f"{len(value)} entries; at most {max_len} are supported (docs/robustness.md)"
            )
        return value


DEFAULT_HOME = Home(lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0)  # PX4 SITL's default


def parse_scenario(doc: Any, *, source: str = "<memory>") -> Scenario:
    """Validate a decoded JSON document and build a :class:`Scenario`."""
    r = _Reader(source)
    top = r.obj(
        doc,
        "<root>",
        {
            "name",
            "dims",
            "home",
            "area",
            "obstacles",
            "vehicles",
            "pois",
            "params",
            "description",
            "faults",
        },
    )
    for required in ("dims", "area", "vehicles", "pois"):
        if required not in top:
            raise r.fail(required, "missing required field")
    name = top.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise r.fail("name", "expected a string")
    dims = top["dims"]
    if isinstance(dims, bool) or dims not in (2, 3):
        raise r.fail("dims", f"expected 2 or 3, got {brief(dims)}")
    n = 3 if dims == 3 else 2
    raw_params = top.get("params", {})
    if not isinstance(raw_params, Mapping):
        raise r.fail("params", f"expected an object, got {type(raw_params).__name__}")
    params = {str(k): r.num(v, f"params.{k}") for k, v in raw_params.items()}

    home = DEFAULT_HOME
    if "home" in top:
        h = r.obj(top["home"], "home", {"lat_deg", "lon_deg", "alt_m"})
        lat = r.num(h.get("lat_deg"), "home.lat_deg")
        lon = r.num(h.get("lon_deg"), "home.lon_deg")
        if not -90 <= lat <= 90:
            raise r.fail("home.lat_deg", f"latitude out of range: {lat}")
        if not -180 <= lon <= 180:
            raise r.fail("home.lon_deg", f"longitude out of range: {lon}")
        home = Home(lat, lon, r.num(h.get("alt_m", 0.0), "home.alt_m", limit=MAX_COORD_M))

    a = r.obj(top["area"], "area", {"min", "max"})
    amin = r.vec(a.get("min"), "area.min", (n,))
    amax = r.vec(a.get("max"), "area.max", (n,))
    if dims == 2:
        ceiling = params.get("ceiling_m", 50.0)
        if not 0 < ceiling <= MAX_COORD_M:
            raise r.fail(
                "params.ceiling_m", f"expected 0 < ceiling_m <= {MAX_COORD_M:g}, got {ceiling:g}"
            )
        amin, amax = (*amin, 0.0), (*amax, ceiling)
    for i, axis in enumerate(("north", "east", "alt")[:n]):
        if amax[i] <= amin[i]:
            raise r.fail(f"area.max[{i}]", f"{axis} max must exceed min ({amax[i]} <= {amin[i]})")
    area_min = (amin[0], amin[1], amin[2])
    area_max = (amax[0], amax[1], amax[2])

    def inside(p: tuple[float, ...], path: str) -> None:
        for i in range(n):
            if not area_min[i] <= p[i] <= area_max[i]:
                raise r.fail(path, f"position {list(p)} lies outside the area")

    obstacles: list[Obstacle] = []
    for i, o in enumerate(r.lst(top.get("obstacles", []), "obstacles", MAX_OBSTACLES)):
        path = f"obstacles[{i}]"
        kind = o.get("type") if isinstance(o, Mapping) else None
        if kind == "box":
            ob = r.obj(o, path, {"type", "min", "max"})
            lo = r.vec(ob.get("min"), f"{path}.min", (n,))
            hi = r.vec(ob.get("max"), f"{path}.max", (n,))
            if dims == 2:
                lo, hi = (*lo, area_min[2]), (*hi, area_max[2])
            for k in range(3):
                if hi[k] <= lo[k]:
                    raise r.fail(f"{path}.max[{k}]", f"max must exceed min ({hi[k]} <= {lo[k]})")
            obstacles.append(Box((lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2])))
        elif kind == "column":
            oc = r.obj(o, path, {"type", "center", "radius_m", "height_m"})
            c = r.vec(oc.get("center"), f"{path}.center", (2,))
            rad = r.num(oc.get("radius_m"), f"{path}.radius_m", positive=True, limit=MAX_COORD_M)
            height = (
                r.num(oc.get("height_m"), f"{path}.height_m", positive=True, limit=MAX_COORD_M)
                if dims == 3 or "height_m" in oc
                else area_max[2]
            )
            obstacles.append(Column((c[0], c[1]), rad, height))
        else:
            raise r.fail(f"{path}.type", f"expected 'box' or 'column', got {brief(kind)}")

    vehicles: list[Vehicle] = []
    seen_ids: set[int] = set()
    vlist = r.lst(top["vehicles"], "vehicles")
    if not vlist:
        raise r.fail("vehicles", "at least one vehicle is required")
    for i, v in enumerate(vlist):
        path = f"vehicles[{i}]"
        vo = r.obj(v, path, {"system_id", "spawn", "autopilot"})
        sysid = vo.get("system_id", i + 1)
        if isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= 254:
            raise r.fail(f"{path}.system_id", f"expected an integer 1..254, got {brief(sysid)}")
        if sysid in seen_ids:
            raise r.fail(f"{path}.system_id", f"duplicate system id {sysid}")
        seen_ids.add(sysid)
        sp = r.vec(vo.get("spawn"), f"{path}.spawn", (2, 3))
        spawn = (sp[0], sp[1], sp[2] if len(sp) == 3 else 0.0)
        inside(spawn, f"{path}.spawn")
        ap = vo.get("autopilot", "ardupilot")
        if ap not in AUTOPILOTS:
            raise r.fail(
                f"{path}.autopilot", f"expected one of {list(AUTOPILOTS)}, got {brief(ap)}"
            )
        vehicles.append(Vehicle(sysid, spawn, ap))

    cruise = params.get("cruise_alt_m", 5.0)

    pois: list[Poi] = []
    for i, p in enumerate(r.lst(top["pois"], "pois", MAX_POIS)):
        path = f"pois[{i}]"
        po = r.obj(p, path, {"position", "priority"})
        pos = r.vec(po.get("position"), f"{path}.position", (n,))
        pos3 = (pos[0], pos[1], pos[2] if dims == 3 else cruise)
        inside(pos3, f"{path}.position")
        prio = po.get("priority", "low")
        if prio not in ("high", "low", 0, 1) or isinstance(prio, bool):
            raise r.fail(
                f"{path}.priority", f"expected 'high' or 'low' (or 1/0), got {brief(prio)}"
            )
        pois.append(Poi(pos3, prio in ("high", 1)))

    faults = _parse_faults(r, top.get("faults", []), seen_ids)

    _check_not_inside(r, dims, obstacles, [v.spawn_m for v in vehicles], "vehicles", "spawn")
    _check_not_inside(r, dims, obstacles, [p.position_m for p in pois], "pois", "position")

    return Scenario(
        name=name,
        dims=3 if dims == 3 else 2,
        home=home,
        area_min_m=area_min,
        area_max_m=area_max,
        obstacles=tuple(obstacles),
        vehicles=tuple(vehicles),
        pois=tuple(pois),
        params=params,
        source=source,
        faults=faults,
    )


def _parse_faults(r: _Reader, value: Any, vehicle_ids: set[int]) -> tuple[Fault, ...]:
    """The timed fault list: each entry's time (>= 0), vehicle (a system id of ``vehicles``),
    fault name (:data:`FAULTS`) and duration (> 0; required for ``link_loss``)."""
    faults: list[Fault] = []
    for i, f in enumerate(r.lst(value, "faults", MAX_FAULTS)):
        path = f"faults[{i}]"
        fo = r.obj(f, path, {"t_s", "vehicle", "fault", "duration_s"})
        for required in ("t_s", "vehicle", "fault"):
            if required not in fo:
                raise r.fail(f"{path}.{required}", "missing required field")
        t = r.num(fo["t_s"], f"{path}.t_s")
        if t < 0:
            raise r.fail(f"{path}.t_s", f"must be >= 0 (simulated seconds), got {brief(fo['t_s'])}")
        vid = fo["vehicle"]
        if isinstance(vid, bool) or not isinstance(vid, int) or vid not in vehicle_ids:
            raise r.fail(
                f"{path}.vehicle",
                f"expected the system id of a vehicle {sorted(vehicle_ids)}, got {brief(vid)}",
            )
        name = fo["fault"]
        if name not in FAULTS:
            raise r.fail(
                f"{path}.fault", f"unknown fault {brief(name)}; expected one of {list(FAULTS)}"
            )
        duration = None
        if "duration_s" in fo:
            duration = r.num(fo["duration_s"], f"{path}.duration_s", positive=True)
            if name.endswith("_ok"):
                raise r.fail(f"{path}.duration_s", f"{name} takes no duration")
        elif name == "link_loss":
            raise r.fail(f"{path}.duration_s", "link_loss needs a duration_s")
        faults.append(Fault(t, vid, str(name), duration))
    return tuple(faults)


def _check_not_inside(
    r: _Reader,
    dims: int,
    obstacles: Sequence[Obstacle],
    points: Sequence[tuple[float, float, float]],
    what: str,
    key: str,
) -> None:
    """No point strictly inside an obstacle (on its surface is allowed; in 2D only the
    horizontal position counts, obstacles spanning the whole height). The points are sorted
    by north once; each obstacle checks only those within its north extent (searchsorted), so
    10,000 PoI and 10,000 obstacles take a fraction of a second."""
    if not points or not obstacles:
        return
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    order = np.argsort(pts[:, 0], kind="stable")
    north = pts[order, 0]
    lo_n = np.array(
        [o.min_m[0] if isinstance(o, Box) else o.center_m[0] - o.radius_m for o in obstacles]
    )
    hi_n = np.array(
        [o.max_m[0] if isinstance(o, Box) else o.center_m[0] + o.radius_m for o in obstacles]
    )
    first = np.searchsorted(north, lo_n, side="right")
    last = np.searchsorted(north, hi_n, side="left")
    for k in np.nonzero(last > first)[0]:
        o = obstacles[int(k)]
        idx = order[first[k] : last[k]]
        q = pts[idx]
        if isinstance(o, Box):
            inside = (q[:, 1] > o.min_m[1]) & (q[:, 1] < o.max_m[1])
            if dims == 3:
                inside &= (q[:, 2] > o.min_m[2]) & (q[:, 2] < o.max_m[2])
        else:
            inside = np.hypot(q[:, 0] - o.center_m[0], q[:, 1] - o.center_m[1]) < o.radius_m
            if dims == 3:
                inside &= q[:, 2] < o.height_m
        if inside.any():
            i = int(idx[inside].min())
            shown = [float(v) for v in pts[i, : 3 if dims == 3 else 2]]
            raise r.fail(f"{what}[{i}].{key}", f"{shown} lies inside obstacles[{int(k)}]")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file. Raises :class:`InputError` naming file and field."""
    return parse_scenario(read_json(path, max_bytes=MAX_SCENARIO_BYTES), source=str(path))


def save_scenario(scenario: Scenario, path: str | Path) -> None:
    Path(path).write_text(json.dumps(scenario.to_dict(), indent=2) + "\n", encoding="utf-8")
