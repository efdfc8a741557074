"""What the onboard loops of one swarm send each other: pose, state, mapped PoI and liveness,
and their wire encodings (a compact binary pose, JSON for the rest), checked on decode.

Positions are geodetic (WGS-84 latitude/longitude, altitude AMSL), the one frame all vehicles
share. Topics, payloads and the rules: ``docs/bus.md``; the transports: :mod:`.bus`.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from typing import Any

from mavswarm.errors import MavswarmError

STATUSES = ("starting", "flying", "returning", "done", "failed", "lost")
"""``starting``: connected, not yet flying its task; ``flying``: working on its task;
``returning``: RTL/LAND of the mission's end (with PoI left: it gave up early); ``done``: landed
with its task complete; ``failed``: the loop stopped with an error (its PoI are to be taken
over); ``lost``: written by the last will, never by a vehicle about itself."""


TERMINAL = frozenset({"done", "failed", "lost"})


Geo = tuple[float, float, float]  # latitude deg, longitude deg, altitude AMSL m


VERSION = 1


POSE_FORMAT = struct.Struct("<BBddddffff")  # version, sysid, t, lat, lon, alt, vn, ve, vd, sigma


DEFAULT_KEEPALIVE_S = 2.0


DEFAULT_LOST_AFTER_S = 3.0


class BusError(MavswarmError):
    """A bus that cannot be opened (bad URL, unknown scheme, missing dependency)."""


class DecodeError(ValueError):
    """A payload from another vehicle that is not a valid bus message (counted, dropped)."""


@dataclass(frozen=True)
class PoseMsg:
    """Where a vehicle is: sent often, best effort (QoS 0, not retained)."""

    sysid: int
    t_unix_s: float  # sender's clock when the pose was valid
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_ned_m_s: tuple[float, float, float]
    sigma_m: float  # 1-sigma horizontal position uncertainty of the sender's estimate


@dataclass(frozen=True)
class StateMsg:
    """What a vehicle is doing and what is left of its task (retained, QoS 1).

    ``pois``: the PoI it still has to visit, in visiting order (those it has mapped are not in
    it); ``high``: True per PoI of ``pois`` for high priority (empty: all low); ``anchor``:
    where its own task ends (the last PoI of the mission it was given, or its home when it had
    none): constant during a flight, the take-over rule plans from there.
    """

    sysid: int
    t_unix_s: float
    status: str
    pois: tuple[Geo, ...] = ()
    high: tuple[bool, ...] = ()
    anchor: Geo | None = None

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        if self.high and len(self.high) != len(self.pois):
            raise ValueError(f"high has {len(self.high)} entries for {len(self.pois)} PoI")


@dataclass(frozen=True)
class MappedMsg:
    """A PoI a vehicle has mapped (kept by the bus as the vehicle's mapped history)."""

    sysid: int
    t_unix_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def _check_geo(lat: float, lon: float, alt: float, what: str) -> None:
    if not _finite(lat, lon, alt) or not -90.0 <= lat <= 90.0 or not -180.0 <= lon <= 180.0:
        raise DecodeError(f"{what}: bad position ({lat}, {lon}, {alt})")


def encode_pose(m: PoseMsg) -> bytes:
    """50 bytes, little-endian: version, sysid, t, lat, lon, alt (float64), vel NED, sigma
    (float32)."""
    vn, ve, vd = m.vel_ned_m_s
    return POSE_FORMAT.pack(
        VERSION, m.sysid, m.t_unix_s, m.lat_deg, m.lon_deg, m.alt_amsl_m, vn, ve, vd, m.sigma_m
    )


def decode_pose(payload: bytes) -> PoseMsg:
    if len(payload) != POSE_FORMAT.size:
        raise DecodeError(f"pose: {len(payload)} bytes, expected {POSE_FORMAT.size}")
    v, sysid, t, lat, lon, alt, vn, ve, vd, sigma = POSE_FORMAT.unpack(payload)
    if v != VERSION:
        raise DecodeError(f"pose: version {v}, expected {VERSION}")
    _check_geo(lat, lon, alt, "pose")
    if not _finite(t, vn, ve, vd, sigma) or sigma < 0:
        raise DecodeError("pose: non-finite time/velocity or bad sigma")
    return PoseMsg(sysid, t, lat, lon, alt, (vn, ve, vd), sigma)


def _json(payload: bytes, what: str) -> dict[str, Any]:
    try:
        doc = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise DecodeError(f"{what}: not JSON: {e}") from None
    if not isinstance(doc, dict):
        raise DecodeError(f"{what}: not a JSON object")
    if doc.get("v") != VERSION:
        raise DecodeError(f"{what}: version {doc.get('v')!r}, expected {VERSION}")
    return doc


def _num(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise DecodeError(f"{what}: not a finite number: {v!r}")
    return float(v)


def _sysid(v: Any, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 255:
        raise DecodeError(f"{what}: sysid must be 1..255, got {v!r}")
    return v


def _geo(v: Any, what: str) -> Geo:
    if not isinstance(v, list) or len(v) != 3:
        raise DecodeError(f"{what}: expected [lat, lon, alt], got {v!r}")
    lat, lon, alt = (_num(x, what) for x in v)
    _check_geo(lat, lon, alt, what)
    return lat, lon, alt


def _compact(doc: dict[str, Any]) -> bytes:
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()


def encode_state(m: StateMsg) -> bytes:
    doc: dict[str, Any] = {
        "v": VERSION,
        "sysid": m.sysid,
        "t": m.t_unix_s,
        "status": m.status,
        "pois": [list(p) for p in m.pois],
    }
    if m.high:
        doc["high"] = [1 if h else 0 for h in m.high]
    if m.anchor is not None:
        doc["anchor"] = list(m.anchor)
    return _compact(doc)


def decode_state(payload: bytes) -> StateMsg:
    d = _json(payload, "state")
    status = d.get("status")
    if status not in STATUSES:
        raise DecodeError(f"state: unknown status {status!r}")
    pois_raw = d.get("pois", [])
    if not isinstance(pois_raw, list):
        raise DecodeError("state: pois is not a list")
    pois = tuple(_geo(p, f"state.pois[{i}]") for i, p in enumerate(pois_raw))
    high_raw = d.get("high", [])
    if (
        not isinstance(high_raw, list)
        or (high_raw and len(high_raw) != len(pois))
        or any(h not in (0, 1) or isinstance(h, float) for h in high_raw)
    ):
        raise DecodeError("state: high must be a list of 0/1, one per PoI")
    anchor = _geo(d["anchor"], "state.anchor") if d.get("anchor") is not None else None
    return StateMsg(
        _sysid(d.get("sysid"), "state"),
        _num(d.get("t"), "state.t"),
        status,
        pois,
        tuple(bool(h) for h in high_raw),
        anchor,
    )


def encode_mapped(history: list[MappedMsg]) -> bytes:
    """A vehicle's whole mapped history: ``{"v":1,"sysid":S,"mapped":[[t,lat,lon,alt],...]}``."""
    sysid = history[0].sysid if history else 0
    return _compact(
        {
            "v": VERSION,
            "sysid": sysid,
            "mapped": [[m.t_unix_s, m.lat_deg, m.lon_deg, m.alt_amsl_m] for m in history],
        }
    )


def decode_mapped(payload: bytes) -> list[MappedMsg]:
    d = _json(payload, "mapped")
    raw = d.get("mapped")
    if not isinstance(raw, list):
        raise DecodeError("mapped: 'mapped' is not a list")
    if not raw:
        return []
    sysid = _sysid(d.get("sysid"), "mapped")
    out = []
    for i, e in enumerate(raw):
        if not isinstance(e, list) or len(e) != 4:
            raise DecodeError(f"mapped[{i}]: expected [t, lat, lon, alt]")
        t = _num(e[0], f"mapped[{i}].t")
        lat, lon, alt = _geo(e[1:], f"mapped[{i}]")
        out.append(MappedMsg(sysid, t, lat, lon, alt))
    return out


def encode_alive(sysid: int, t_unix_s: float, alive: bool) -> bytes:
    return _compact({"v": VERSION, "sysid": sysid, "t": t_unix_s, "alive": alive})


def decode_alive(payload: bytes) -> tuple[int, float, bool]:
    d = _json(payload, "alive")
    alive = d.get("alive")
    if not isinstance(alive, bool):
        raise DecodeError("alive: 'alive' is not a boolean")
    return _sysid(d.get("sysid"), "alive"), _num(d.get("t"), "alive.t"), alive
