"""What a vehicle knows about the others, shared by both bus transports: the latest pose, state
and mapped history per vehicle, who is lost or left, and the views every transport offers
(:class:`PeerViews`). No IO; the transports (:mod:`.bus`, :mod:`.bus_mqtt`) feed it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from mavswarm.onboard.messages import (
    BusError,
    MappedMsg,
    PoseMsg,
    StateMsg,
)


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

    @property
    def revision(self) -> int:
        """A counter that grows whenever another vehicle's state, mapped history, last will or
        goodbye arrives, or this vehicle maps a PoI (poses do not count): what a reader
        derived from :meth:`states`, :meth:`mapped` and the wills holds while it stays the
        same (pose ages, and so :meth:`lost`, still move with time)."""
        ...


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
    revision: int = 0  # grows with every change of states, mapped histories, wills, goodbyes

    def on_pose(self, m: PoseMsg) -> None:
        if m.sysid != self.me:
            self.poses[m.sysid] = (m, self.clock())

    def on_state(self, m: StateMsg) -> None:
        if m.sysid == self.me:
            return
        self.state_by_id[m.sysid] = m
        self.revision += 1
        if m.status == "lost":
            self._will(m.sysid)

    def _will(self, sysid: int) -> None:
        self.wills.add(sysid)
        self.will_rx[sysid] = self.clock()
        self.revision += 1

    def on_mapped(self, sysid: int, history: list[MappedMsg]) -> None:
        if sysid == self.me:
            return
        old = self.mapped_by_id.get(sysid, [])
        if len(history) >= len(old):  # a history only grows; an older retained copy is ignored
            self.mapped_by_id[sysid] = list(history)
            self.revision += 1

    def on_alive(self, sysid: int, alive: bool | None) -> None:
        """``True``: (re)connected; ``False``: its last will; ``None``: it left cleanly."""
        if sysid == self.me:
            return
        self.revision += 1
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
        self.revision += 1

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
        fresh_after = now - self.lost_after_s
        seen = self.seen_since
        states = self.state_by_id
        for s, (_, rx) in self.poses.items():
            if rx >= fresh_after or seen >= fresh_after or s in self.gone:
                continue
            st = states.get(s)
            if st is None or st.status != "done":
                out.add(s)
        if seen < fresh_after:
            # should be sending poses (flying, returning), and none came since we connected
            poses, gone = self.poses, self.gone
            for s, st in states.items():
                if st.status in ("flying", "returning") and s not in poses and s not in gone:
                    out.add(s)
        return out

    def mapped(self, own: list[MappedMsg]) -> list[MappedMsg]:
        out = list(own)
        for h in self.mapped_by_id.values():
            out.extend(h)
        return sorted(out, key=lambda m: (m.sysid, m.t_unix_s))


class PeerViews:
    """What both transports share: the read side of :class:`Bus` (the peer table and this
    vehicle's own mapped list), the decode-error count and the check before publishing."""

    sysid: int
    table: PeerTable
    _own_mapped: list[MappedMsg]
    _closed: bool
    _mapped_cache: tuple[int, list[MappedMsg]] | None = None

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
        key = self.revision
        hit = self._mapped_cache
        if hit is None or hit[0] != key:  # sorted once per change, not once per tick
            hit = (key, self.table.mapped(self._own_mapped))
            self._mapped_cache = hit
        return list(hit[1])

    def lost(self) -> set[int]:
        return self.table.lost()

    def left(self) -> set[int]:
        return set(self.table.gone)

    @property
    def revision(self) -> int:
        return self.table.revision + len(self._own_mapped)  # both only grow
