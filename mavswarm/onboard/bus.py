"""The swarm bus: what the onboard loops of one swarm tell each other.

Every vehicle publishes its **pose** (often, best effort), its **state** (status and the PoI it
still has to visit, kept by the bus so a late joiner learns it) and the PoI it has **mapped**
(kept as a per-vehicle history). A vehicle that dies without saying goodbye is marked **lost**
by its last will (MQTT: a retained will the broker publishes when the client's keepalive runs
out; ``local``: the hub does the same when a participant's context exits with an exception) or
by the age of its last pose. Topics, payloads and the rules: ``docs/bus.md``.

Two transports behind one :class:`Bus` protocol, opened with :func:`open_bus`:

* ``local``: in-process, for several loops in one process (a :class:`LocalHub`, the module
  default unless one is given); needs nothing.
* ``mqtt://[user:pass@]HOST:PORT``: MQTT 3.1.1 through aiomqtt 2.x (any broker: Mosquitto,
  EMQX, HiveMQ, clustered ones included); see :mod:`mavswarm.onboard.bus_mqtt`.

Reference: MQTT Version 3.1.1, OASIS Standard (2014), sections 3.1.2.5 (will flag),
3.1.2.10 (keep alive: the server disconnects a client silent for 1.5 x keepalive and publishes
its will), 3.3.1.3 (retain: an empty retained payload deletes the retained message) and 4.6
(message ordering per topic).

Positions on the bus are geodetic (WGS-84 latitude/longitude, altitude AMSL), the one frame all
vehicles share: each autopilot's LOCAL_NED origin is its own.

Interface additions over the agreed one (extensions, nothing removed): :class:`StateMsg` has
two optional fields, ``high`` (priority per PoI) and ``anchor`` (where the vehicle's own task
ends), used by :mod:`mavswarm.onboard.takeover`; every bus has ``sysid``, ``swarm`` and
``decode_errors``; :meth:`Bus.left` lists vehicles that said goodbye.
"""

from __future__ import annotations

import json
import math
import struct
import time
from collections.abc import AsyncIterator, Callable
from contextlib import AbstractAsyncContextManager, asynccontextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol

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


class Bus(Protocol):
    """One vehicle's view of the swarm. Ages are by receipt time on this vehicle's clock."""

    sysid: int
    swarm: str

    @property
    def decode_errors(self) -> int:
        """Payloads from others that were not valid messages (counted and dropped)."""
        ...

    async def publish_pose(self, m: PoseMsg) -> None: ...
    async def publish_state(self, m: StateMsg) -> None: ...
    async def publish_mapped(self, m: MappedMsg) -> None: ...

    def neighbours(self, *, max_age_s: float) -> list[PoseMsg]:
        """The latest pose of every other vehicle received at most ``max_age_s`` ago and not
        lost, by sysid."""
        ...

    def states(self) -> dict[int, StateMsg]:
        """The latest state of every other vehicle (lost ones included: their last state is
        what the take-over rule needs)."""
        ...

    def mapped(self) -> list[MappedMsg]:
        """Every PoI mapped by anyone (this vehicle included), by (sysid, time)."""
        ...

    def lost(self) -> set[int]:
        """Other vehicles that are lost: their last will arrived, or their last pose is older
        than ``lost_after_s`` while their state is not ``done`` (a vehicle whose state says
        ``flying``/``returning`` and that sent no pose at all since this bus connected counts
        from the connection)."""
        ...

    def left(self) -> set[int]:
        """Other vehicles that closed their bus cleanly (a final state, then goodbye)."""
        ...


# ---------------------------------------------------------------------------------------------
# payloads (shared by every transport; the local hub passes the objects themselves)


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def _check_geo(lat: float, lon: float, alt: float, what: str) -> None:
    if not _finite(lat, lon, alt) or not -90.0 <= lat <= 90.0 or not -180.0 <= lon <= 180.0:
        raise DecodeError(f"{what}: bad position ({lat}, {lon}, {alt})")


def encode_pose(m: PoseMsg) -> bytes:
    """50 bytes, little-endian: version, sysid, t, lat, lon, alt (float64), vel NED, sigma
    (float32)."""
    vn, ve, vd = m.vel_ned_m_s
    return POSE_FORMAT.pack(VERSION, m.sysid, m.t_unix_s, m.lat_deg, m.lon_deg, m.alt_amsl_m,
                            vn, ve, vd, m.sigma_m)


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
    doc: dict[str, Any] = {"v": VERSION, "sysid": m.sysid, "t": m.t_unix_s,
                           "status": m.status, "pois": [list(p) for p in m.pois]}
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
    if not isinstance(high_raw, list) or (high_raw and len(high_raw) != len(pois)) or any(
            h not in (0, 1) or isinstance(h, float) for h in high_raw):
        raise DecodeError("state: high must be a list of 0/1, one per PoI")
    anchor = _geo(d["anchor"], "state.anchor") if d.get("anchor") is not None else None
    return StateMsg(_sysid(d.get("sysid"), "state"), _num(d.get("t"), "state.t"), status,
                    pois, tuple(bool(h) for h in high_raw), anchor)


def encode_mapped(history: list[MappedMsg]) -> bytes:
    """A vehicle's whole mapped history: ``{"v":1,"sysid":S,"mapped":[[t,lat,lon,alt],...]}``."""
    sysid = history[0].sysid if history else 0
    return _compact({"v": VERSION, "sysid": sysid,
                     "mapped": [[m.t_unix_s, m.lat_deg, m.lon_deg, m.alt_amsl_m]
                                for m in history]})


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


# ---------------------------------------------------------------------------------------------
# what a vehicle knows about the others (shared by the transports)


@dataclass
class PeerTable:
    """The received state of the other vehicles; every transport feeds one of these."""

    me: int
    lost_after_s: float
    clock: Callable[[], float]
    poses: dict[int, tuple[PoseMsg, float]] = field(default_factory=dict)  # msg, receipt time
    state_by_id: dict[int, StateMsg] = field(default_factory=dict)
    mapped_by_id: dict[int, list[MappedMsg]] = field(default_factory=dict)
    wills: set[int] = field(default_factory=set)
    will_rx: dict[int, float] = field(default_factory=dict)  # receipt time of each will
    gone: set[int] = field(default_factory=set)
    decode_errors: int = 0
    blind: bool = False  # not connected: pose ages say nothing about the others
    seen_since: float = -math.inf  # last (re)connection: ages count from here at the earliest

    def on_pose(self, m: PoseMsg) -> None:
        if m.sysid != self.me:
            self.poses[m.sysid] = (m, self.clock())

    def on_state(self, m: StateMsg) -> None:
        if m.sysid == self.me:
            return
        self.state_by_id[m.sysid] = m
        if m.status == "lost":
            self._will(m.sysid)

    def _will(self, sysid: int) -> None:
        self.wills.add(sysid)
        self.will_rx[sysid] = self.clock()

    def on_mapped(self, sysid: int, history: list[MappedMsg]) -> None:
        if sysid == self.me:
            return
        old = self.mapped_by_id.get(sysid, [])
        if len(history) >= len(old):  # a history only grows; an older retained copy is ignored
            self.mapped_by_id[sysid] = list(history)

    def on_alive(self, sysid: int, alive: bool | None) -> None:
        """``True``: (re)connected; ``False``: its last will; ``None``: it left cleanly."""
        if sysid == self.me:
            return
        if alive is True:
            self.wills.discard(sysid)
            self.gone.discard(sysid)
        elif alive is False:
            self._will(sysid)
        else:
            self.gone.add(sysid)
            self.wills.discard(sysid)

    def on_disconnect(self, grace_s: float) -> None:
        """This vehicle lost its own connection: go blind, and forget the wills received in
        the last ``grace_s``: a broker going down publishes every client's will before it drops
        this one too, which says nothing about the others. The retained ``alive`` messages
        after reconnecting, or pose age, tell again."""
        self.blind = True
        now = self.clock()
        for s in [s for s in self.wills if now - self.will_rx.get(s, -math.inf) <= grace_s]:
            self.wills.discard(s)

    def neighbours(self, max_age_s: float) -> list[PoseMsg]:
        now = self.clock()
        oldest = now - max_age_s
        lost_before = now - self.lost_after_s  # older poses are lost (see lost()) ...
        if self.blind or self.seen_since >= lost_before:  # ... unless we cannot tell
            lost_before = -math.inf
        out = []
        for s, (m, rx) in self.poses.items():
            if rx < oldest or s in self.wills or s in self.gone:
                continue
            if rx < lost_before:
                st = self.state_by_id.get(s)
                if st is None or st.status != "done":
                    continue
            out.append(m)
        out.sort(key=lambda m: m.sysid)
        return out

    def lost(self) -> set[int]:
        out = set(self.wills)
        if self.blind:
            return out
        now = self.clock()
        for s in self.poses.keys() | self.state_by_id.keys():
            st = self.state_by_id.get(s)
            if s in self.gone or (st is not None and st.status == "done"):
                continue
            if s in self.poses:
                rx = self.poses[s][1]
            elif st is not None and st.status in ("flying", "returning"):
                rx = -math.inf  # should be sending poses, and none came since we connected
            else:
                continue
            if now - max(rx, self.seen_since) > self.lost_after_s:
                out.add(s)
        return out

    def mapped(self, own: list[MappedMsg]) -> list[MappedMsg]:
        out = list(own)
        for h in self.mapped_by_id.values():
            out.extend(h)
        return sorted(out, key=lambda m: (m.sysid, m.t_unix_s))


# ---------------------------------------------------------------------------------------------
# local transport


class PeerViews:
    """What both transports share: the read side of :class:`Bus` (the peer table and this
    vehicle's own mapped list), the decode-error count and the check before publishing."""

    sysid: int
    table: PeerTable
    _own_mapped: list[MappedMsg]
    _closed: bool

    @property
    def decode_errors(self) -> int:
        return self.table.decode_errors

    def _check(self, sysid: int) -> None:
        if self._closed:
            raise BusError("bus is closed")
        if sysid != self.sysid:
            raise ValueError(f"bus of vehicle {self.sysid} cannot publish for {sysid}")

    def neighbours(self, *, max_age_s: float) -> list[PoseMsg]:
        return self.table.neighbours(max_age_s)

    def states(self) -> dict[int, StateMsg]:
        return dict(sorted(self.table.state_by_id.items()))

    def mapped(self) -> list[MappedMsg]:
        return self.table.mapped(self._own_mapped)

    def lost(self) -> set[int]:
        return self.table.lost()

    def left(self) -> set[int]:
        return set(self.table.gone)


class LocalHub:
    """The in-process broker of the ``local`` bus: delivers to every participant and keeps the
    retained states, mapped histories and liveness for late joiners. ``clock`` (monotonic
    seconds) ages poses; tests pass a fake one."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self._members: dict[tuple[str, int], LocalBus] = {}
        self._states: dict[tuple[str, int], StateMsg] = {}
        self._mapped: dict[tuple[str, int], list[MappedMsg]] = {}
        self._alive: dict[tuple[str, int], bool] = {}

    def _others(self, swarm: str, sysid: int) -> list[LocalBus]:
        return [b for (sw, s), b in self._members.items() if sw == swarm and s != sysid]

    def _join(self, bus: LocalBus) -> None:
        key = (bus.swarm, bus.sysid)
        if key in self._members:
            raise BusError(f"local bus: vehicle {bus.sysid} is already on swarm {bus.swarm!r}")
        for (sw, _), st in sorted(self._states.items()):
            if sw == bus.swarm:
                bus.table.on_state(st)
        for (sw, s), hist in sorted(self._mapped.items()):
            if sw == bus.swarm:
                bus.table.on_mapped(s, hist)
        for (sw, s), alive in sorted(self._alive.items()):
            if sw == bus.swarm:
                bus.table.on_alive(s, alive)
        self._members[key] = bus
        self._set_alive(bus.swarm, bus.sysid, True)

    def _set_alive(self, swarm: str, sysid: int, alive: bool | None) -> None:
        if alive is None:
            self._alive.pop((swarm, sysid), None)
        else:
            self._alive[(swarm, sysid)] = alive
        for b in self._others(swarm, sysid):
            b.table.on_alive(sysid, alive)

    def _leave(self, bus: LocalBus, clean: bool) -> None:
        self._members.pop((bus.swarm, bus.sysid), None)
        self._set_alive(bus.swarm, bus.sysid, None if clean else False)

    def _pose(self, swarm: str, m: PoseMsg) -> None:
        for b in self._others(swarm, m.sysid):
            b.table.on_pose(m)

    def _state(self, swarm: str, m: StateMsg) -> None:
        self._states[(swarm, m.sysid)] = m
        for b in self._others(swarm, m.sysid):
            b.table.on_state(m)

    def _mapped_history(self, swarm: str, sysid: int, hist: list[MappedMsg]) -> None:
        self._mapped[(swarm, sysid)] = list(hist)
        for b in self._others(swarm, sysid):
            b.table.on_mapped(sysid, hist)

    def clear(self, swarm: str) -> int:
        """Forget everything retained for ``swarm`` (between flights on one hub); returns how
        many entries were deleted."""
        n = 0
        for d in (self._states, self._mapped, self._alive):
            for k in [k for k in d if k[0] == swarm]:
                del d[k]
                n += 1
        return n


DEFAULT_HUB = LocalHub()


class LocalBus(PeerViews):
    """A participant of a :class:`LocalHub` (see :class:`Bus`)."""

    def __init__(self, hub: LocalHub, swarm: str, sysid: int, lost_after_s: float) -> None:
        self.hub = hub
        self.swarm = swarm
        self.sysid = sysid
        self.table = PeerTable(sysid, lost_after_s, hub.clock, seen_since=hub.clock())
        self._own_mapped: list[MappedMsg] = []
        self._closed = False

    async def publish_pose(self, m: PoseMsg) -> None:
        self._check(m.sysid)
        self.hub._pose(self.swarm, m)

    async def publish_state(self, m: StateMsg) -> None:
        self._check(m.sysid)
        self.hub._state(self.swarm, m)

    async def publish_mapped(self, m: MappedMsg) -> None:
        self._check(m.sysid)
        self._own_mapped.append(m)
        self.hub._mapped_history(self.swarm, self.sysid, self._own_mapped)



@asynccontextmanager
async def _open_local(hub: LocalHub, swarm: str, sysid: int, lost_after_s: float
                      ) -> AsyncIterator[LocalBus]:
    bus = LocalBus(hub, swarm, sysid, lost_after_s)
    hub._join(bus)
    clean = False
    try:
        yield bus
        clean = True
    finally:
        bus._closed = True
        hub._leave(bus, clean)


async def reset_swarm(url: str, swarm: str, *, hub: LocalHub | None = None) -> int:
    """Forget everything retained for ``swarm`` (states, mapped histories, wills) before a new
    flight reuses the name: a late joiner would otherwise believe the last flight's. ``local``:
    on ``hub`` (or :data:`DEFAULT_HUB`); MQTT: deletes the retained messages on the broker.
    Returns how many retained entries were deleted. Call it before any vehicle of the new
    flight joins."""
    _check_args(swarm, 1, 1.0, 1.0)
    if url == "local":
        return (hub or DEFAULT_HUB).clear(swarm)
    if url.startswith("mqtt://"):
        from mavswarm.onboard.bus_mqtt import clear_retained

        return await clear_retained(url, swarm)
    raise BusError(f"bus URL must be 'local' or 'mqtt://[user:pass@]HOST:PORT', got {url!r}")


def _check_args(swarm: str, sysid: int, keepalive_s: float, lost_after_s: float) -> None:
    if not swarm or any(c in swarm for c in "/+#\0"):
        raise BusError(f"swarm name must be non-empty without '/', '+', '#': {swarm!r}")
    if not 1 <= sysid <= 255:
        raise BusError(f"sysid must be 1..255, got {sysid}")
    if not keepalive_s > 0 or not lost_after_s > 0:
        raise BusError("keepalive_s and lost_after_s must be positive")


def open_bus(url: str, *, swarm: str, sysid: int, hub: LocalHub | None = None,
             keepalive_s: float = DEFAULT_KEEPALIVE_S,
             lost_after_s: float = DEFAULT_LOST_AFTER_S,
             clock: Callable[[], float] = time.monotonic) -> AbstractAsyncContextManager[Bus]:
    """Open vehicle ``sysid``'s bus to swarm ``swarm``: ``async with open_bus(...) as bus``.

    ``url``: ``local`` (in-process; ``hub`` or the module's :data:`DEFAULT_HUB`) or
    ``mqtt://[user:pass@]HOST:PORT``. ``keepalive_s``: the MQTT keepalive (the broker declares
    a silent client dead after 1.5 x that); ``lost_after_s``: a vehicle whose last pose is older
    is lost. ``clock``: monotonic seconds for ages (MQTT; the local hub has its own).

    Leaving the ``async with`` normally says goodbye (the others list the vehicle in
    :meth:`Bus.left`); leaving it with an exception (a crash, a cancelled task) publishes the
    last will, so the others mark it lost, as when the process or its link dies.
    """
    _check_args(swarm, sysid, keepalive_s, lost_after_s)
    if url == "local":
        return _open_local(hub or DEFAULT_HUB, swarm, sysid, lost_after_s)
    if url.startswith("mqtt://"):
        from mavswarm.onboard.bus_mqtt import open_mqtt, parse_mqtt_url

        return open_mqtt(parse_mqtt_url(url), swarm=swarm, sysid=sysid,
                         keepalive_s=keepalive_s, lost_after_s=lost_after_s, clock=clock)
    raise BusError(f"bus URL must be 'local' or 'mqtt://[user:pass@]HOST:PORT', got {url!r}")
