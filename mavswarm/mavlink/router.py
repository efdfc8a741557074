"""Links and systems: discovery from HEARTBEAT, liveness, and routing of targeted messages.

References: the MAVLink developer guide, "Routing" (https://mavlink.io/en/guide/routing.html) and
the "Heartbeat/Connection Protocol"; mavlink-router's endpoint routing rules.

A :class:`Router` is told about every decoded message together with the link it arrived on
(a link is any hashable id the caller chooses: an int, a peer address, a name). It

- learns, from *any* message, on which link each ``(sysid, compid)`` was last heard (the routing
  table, as mavlink-router keeps it);
- discovers systems from HEARTBEAT (``SystemInfo``: ids, MAV_TYPE, MAV_AUTOPILOT, modes) and
  emits :class:`SystemDiscovered` the first time (and again when a lost system comes back);
- emits :class:`SystemLost` when a discovered system sent no HEARTBEAT for
  ``RouterConfig.lost_after_s``;
- answers :meth:`Router.route`: the links a message must go out on. Broadcast (no target, or
  ``target_system == 0``): every link except the one it came from. A known target: the link(s)
  on which it was last heard (``target_component == 0`` or an unheard component: every link of
  that system). An unknown target: every link when ``RouterConfig.flood_unknown`` (the default,
  so a command can reach a vehicle before its first heartbeat), else none.

Sans-IO: no sockets, time is passed in as ``now_s``.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass

from mavswarm.mavlink.dialect import mavlink as mav

LinkId = Hashable

_HEARTBEAT = mav.MAVLINK_MSG_ID_HEARTBEAT


@dataclass(frozen=True)
class RouterConfig:
    lost_after_s: float = 3.0  # HEARTBEAT silence after which a system is lost
    flood_unknown: bool = True  # send messages for never-heard targets on every link

    def __post_init__(self) -> None:
        if not self.lost_after_s > 0:
            raise ValueError(f"lost_after_s must be > 0, got {self.lost_after_s}")


@dataclass(frozen=True)
class SystemInfo:
    """One (system, component) that sends HEARTBEAT, as last heard."""

    sysid: int
    compid: int
    mav_type: int
    autopilot: int
    link: LinkId
    last_heard_s: float
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    mavlink_version: int = 3

    @property
    def is_vehicle(self) -> bool:
        """An autopilot (not a GCS, not a companion/peripheral without autopilot)."""
        return self.autopilot != mav.MAV_AUTOPILOT_INVALID and self.mav_type not in (
            mav.MAV_TYPE_GCS,
            mav.MAV_TYPE_ONBOARD_CONTROLLER,
        )

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass(frozen=True)
class SystemDiscovered:
    info: SystemInfo


@dataclass(frozen=True)
class SystemLost:
    sysid: int
    compid: int
    link: LinkId
    silence_s: float


@dataclass(frozen=True)
class SystemMoved:
    """A system's HEARTBEAT now arrives on another link (routes follow it)."""

    sysid: int
    compid: int
    old_link: LinkId
    new_link: LinkId


RouterEvent = SystemDiscovered | SystemLost | SystemMoved


class Router:
    """Routing table and system discovery over any number of links."""

    def __init__(self, config: RouterConfig | None = None) -> None:
        self.config = config or RouterConfig()
        self._links: dict[LinkId, None] = {}  # ordered set
        self._routes: dict[tuple[int, int], LinkId] = {}  # (sysid, compid) -> last link
        self._sys_links: dict[int, dict[LinkId, None]] = {}  # sysid -> links of its components
        self._systems: dict[tuple[int, int], SystemInfo] = {}  # heartbeat senders
        self._alive: set[tuple[int, int]] = set()

    # -- links -------------------------------------------------------------------------------

    def add_link(self, link: LinkId) -> None:
        self._links.setdefault(link, None)

    def remove_link(self, link: LinkId) -> None:
        """Forget a link and every route through it (its systems are then unknown)."""
        self._links.pop(link, None)
        gone = [k for k, v in self._routes.items() if v == link]
        for key in gone:
            del self._routes[key]
        for sysid in {k[0] for k in gone}:
            self._relink(sysid)

    @property
    def links(self) -> list[LinkId]:
        return list(self._links)

    # -- state machine interface -------------------------------------------------------------

    def handle(self, msg: mav.MAVLink_message, now_s: float, link: LinkId = 0) -> list[RouterEvent]:
        """Learn from one decoded message that arrived on ``link``."""
        hdr = msg._header
        sysid, compid = hdr.srcSystem, hdr.srcComponent
        key = (sysid, compid)
        self._links.setdefault(link, None)
        if self._routes.get(key) != link:
            self._routes[key] = link
            self._relink(sysid)
        if hdr.msgId != _HEARTBEAT:
            return []
        old = self._systems.get(key)
        info = SystemInfo(
            sysid=sysid,
            compid=compid,
            mav_type=int(msg.type),
            autopilot=int(msg.autopilot),
            link=link,
            last_heard_s=now_s,
            base_mode=int(msg.base_mode),
            custom_mode=int(msg.custom_mode),
            system_status=int(msg.system_status),
            mavlink_version=int(msg.mavlink_version),
        )
        self._systems[key] = info
        events: list[RouterEvent] = []
        if key not in self._alive:
            self._alive.add(key)
            events.append(SystemDiscovered(info))
        elif old is not None and old.link != link:
            events.append(SystemMoved(sysid, compid, old.link, link))
        return events

    def tick(self, now_s: float) -> list[RouterEvent]:
        """Declare lost every system silent for ``lost_after_s``."""
        limit = self.config.lost_after_s
        events: list[RouterEvent] = []
        for key in sorted(self._alive):
            info = self._systems[key]
            silence = now_s - info.last_heard_s
            if silence >= limit:
                self._alive.discard(key)
                events.append(SystemLost(info.sysid, info.compid, info.link, silence))
        return events

    def next_deadline(self) -> float | None:
        if not self._alive:
            return None
        return min(self._systems[k].last_heard_s for k in self._alive) + self.config.lost_after_s

    def drain(self) -> list[mav.MAVLink_message]:
        """The router sends nothing of its own (present for interface uniformity)."""
        return []

    # -- queries -----------------------------------------------------------------------------

    def systems(self, *, include_lost: bool = False) -> list[SystemInfo]:
        """Heartbeat senders, sorted by (sysid, compid); alive ones only unless asked."""
        keys = sorted(self._systems) if include_lost else sorted(self._alive)
        return [self._systems[k] for k in keys]

    def vehicles(self) -> list[SystemInfo]:
        """Alive autopilots (one entry per system: its autopilot component)."""
        return [s for s in self.systems() if s.is_vehicle]

    def system(self, sysid: int, compid: int | None = None) -> SystemInfo | None:
        """The HEARTBEAT info of a system (its lowest heartbeat-sending component when
        ``compid`` is None), alive or lost; None if never heard."""
        if compid is not None:
            return self._systems.get((sysid, compid))
        for key in sorted(self._systems):
            if key[0] == sysid:
                return self._systems[key]
        return None

    def is_alive(self, sysid: int, compid: int) -> bool:
        return (sysid, compid) in self._alive

    def knows(self, sysid: int) -> bool:
        """Whether any component of ``sysid`` has been heard (so routes to it exist)."""
        return sysid in self._sys_links

    def link_of(self, sysid: int, compid: int) -> LinkId | None:
        """The link on which ``(sysid, compid)`` was last heard (any message)."""
        return self._routes.get((sysid, compid))

    def route(self, msg: mav.MAVLink_message, *, from_link: LinkId | None = None) -> list[LinkId]:
        """Links on which to send ``msg`` (never back to ``from_link``)."""
        target_system = getattr(msg, "target_system", 0)
        target_component = getattr(msg, "target_component", 0)
        return self.route_to(int(target_system), int(target_component), from_link=from_link)

    def route_to(
        self, target_system: int, target_component: int = 0, *, from_link: LinkId | None = None
    ) -> list[LinkId]:
        if target_system == 0:
            return [link for link in self._links if link != from_link]
        if target_component != 0:
            link = self._routes.get((target_system, target_component))
            if link is not None:
                return [] if link == from_link else [link]
        links = self._sys_links.get(target_system)
        if links:
            return [link for link in links if link != from_link]
        if self.config.flood_unknown:
            return [link for link in self._links if link != from_link]
        return []

    def forget(self, sysid: int, compid: int) -> None:
        """Drop a system from the tables (e.g. after a vehicle was removed)."""
        key = (sysid, compid)
        self._systems.pop(key, None)
        self._alive.discard(key)
        self._routes.pop(key, None)
        self._relink(sysid)

    def _relink(self, sysid: int) -> None:
        links = {v: None for k, v in self._routes.items() if k[0] == sysid}
        if links:
            self._sys_links[sysid] = links
        else:
            self._sys_links.pop(sysid, None)
