"""An in-memory MAVLink link for pair tests of the sans-IO state machines.

Two endpoints (a ground and a vehicle), each a list of machines sharing one MAVLink system and
component id. Every message a machine drains is packed with pymavlink (MAVLink 2, the endpoint's
source ids), then lost, duplicated, delayed or reordered as the :class:`LinkConfig` says, and
parsed again on the other side, so machines see exactly what a real link would hand them
(float32 rounding, source ids in the header). Time is a fake clock that :func:`pump` advances to
the next delivery or machine deadline; :func:`pump` is bounded in steps and in fake time, so a
livelock fails the test instead of hanging it.
"""

from __future__ import annotations

import heapq
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from mavswarm.mavlink.dialect import mavlink as mav


class Machine(Protocol):
    def handle(self, msg: Any, now_s: float) -> Sequence[Any]: ...

    def tick(self, now_s: float) -> Sequence[Any]: ...

    def drain(self) -> list[Any]: ...

    def next_deadline(self) -> float | None: ...


class PumpBoundExceeded(AssertionError):
    """The pump ran past its step or fake-time bound: the machines did not settle."""


@dataclass(frozen=True)
class LinkConfig:
    loss: float = 0.0  # probability that a sent message is dropped
    dup: float = 0.0  # probability that a delivered message arrives twice
    reorder: float = 0.0  # probability that a copy gets an extra random delay
    delay_s: float = 0.005  # one-way latency
    reorder_delay_s: float = 0.06  # the extra delay's upper bound
    seed: int = 0
    # when given, drop decisions come from this pattern (cycled) instead of ``loss``
    drop_pattern: tuple[bool, ...] | None = None


@dataclass
class Endpoint:
    system_id: int
    component_id: int
    machines: list[Machine]
    events: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.packer = mav.MAVLink(None, srcSystem=self.system_id, srcComponent=self.component_id)
        self.parser = mav.MAVLink(None)
        self.parser.robust_parsing = True

    def events_of(self, kind: type) -> list[Any]:
        return [e for e in self.events if isinstance(e, kind)]


@dataclass
class LinkStats:
    sent: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    delivered: int = 0


class LossyLink:
    def __init__(
        self,
        a: Endpoint,
        b: Endpoint,
        cfg: LinkConfig | None = None,
        *,
        more: Sequence[Endpoint] = (),
    ) -> None:
        self.a = a
        self.b = b
        # every endpoint hears every other one (a shared medium), each copy lost independently
        self.endpoints: tuple[Endpoint, ...] = (a, b, *more)
        self.cfg = cfg or LinkConfig()
        self.rng = random.Random(self.cfg.seed)
        self.stats = LinkStats()
        self._heap: list[tuple[float, int, int, bytes]] = []  # (time, order, dst index, frame)
        self._order = 0
        self._pattern_i = 0

    def _drop(self) -> bool:
        pattern = self.cfg.drop_pattern
        if pattern is not None:
            if not pattern:
                return False
            d = pattern[self._pattern_i % len(pattern)]
            self._pattern_i += 1
            return d
        return self.rng.random() < self.cfg.loss

    def send(self, src: Endpoint, msg: Any, now_s: float) -> None:
        frame = bytes(msg.pack(src.packer))
        for dst_i, dst in enumerate(self.endpoints):
            if dst is not src:
                self._send_copy(dst_i, frame, now_s)

    def _send_copy(self, dst_i: int, frame: bytes, now_s: float) -> None:
        self.stats.sent += 1
        if self._drop():
            self.stats.dropped += 1
            return
        copies = 1
        if self.cfg.dup and self.rng.random() < self.cfg.dup:
            copies = 2
            self.stats.duplicated += 1
        for _ in range(copies):
            t = now_s + self.cfg.delay_s
            if self.cfg.reorder and self.rng.random() < self.cfg.reorder:
                t += self.rng.uniform(0.0, self.cfg.reorder_delay_s)
                self.stats.reordered += 1
            self._order += 1
            heapq.heappush(self._heap, (t, self._order, dst_i, frame))

    def next_delivery(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def in_flight(self) -> int:
        return len(self._heap)

    def due(self, now_s: float) -> list[tuple[Endpoint, Any]]:
        out: list[tuple[Endpoint, Any]] = []
        while self._heap and self._heap[0][0] <= now_s:
            _, _, dst_i, frame = heapq.heappop(self._heap)
            dst = self.endpoints[dst_i]
            for msg in dst.parser.parse_buffer(frame) or []:
                out.append((dst, msg))
        self.stats.delivered += len(out)
        return out


@dataclass
class PumpResult:
    steps: int
    elapsed_s: float
    stopped_by_until: bool


def pump(
    link: LossyLink,
    clock: list[float],
    *,
    until: Callable[[], bool] | None = None,
    check: Callable[[], None] | None = None,
    max_steps: int = 500_000,
    max_time_s: float = 3600.0,
) -> PumpResult:
    """Run both endpoints until ``until()`` holds or nothing is left to do (no message in flight,
    no machine deadline). ``clock`` is a one-element list holding the fake time (seconds);
    ``check()`` runs after every message and every tick (for invariants "at every step").
    Raises :class:`PumpBoundExceeded` past ``max_steps`` iterations or ``max_time_s``."""
    t0 = clock[0]
    steps = 0
    endpoints = link.endpoints
    while True:
        steps += 1
        if steps > max_steps or clock[0] - t0 > max_time_s:
            raise PumpBoundExceeded(f"no quiescence after {steps} steps, {clock[0] - t0:.1f} s")
        now = clock[0]
        progress = False
        for ep in endpoints:
            for m in ep.machines:
                for msg in m.drain():
                    link.send(ep, msg, now)
        for dst, msg in link.due(now):
            progress = True
            for m in dst.machines:
                dst.events.extend(m.handle(msg, now))
                if check is not None:
                    check()
        for ep in endpoints:
            for m in ep.machines:
                d = m.next_deadline()
                if d is not None and d <= now:
                    progress = True
                    ep.events.extend(m.tick(now))
                    if check is not None:
                        check()
        if until is not None and until():
            return PumpResult(steps, clock[0] - t0, True)
        if progress:
            continue  # the handlers/ticks may have queued messages: drain before moving time
        times = [t for t in (link.next_delivery(),) if t is not None]
        for ep in endpoints:
            for m in ep.machines:
                d = m.next_deadline()
                if d is not None:
                    times.append(d)
        if not times:
            return PumpResult(steps, clock[0] - t0, False)
        clock[0] = max(now, min(times))


def make_pair(
    ground: Sequence[Machine],
    vehicle: Sequence[Machine],
    cfg: LinkConfig | None = None,
    *,
    ground_ids: tuple[int, int] = (255, 190),
    vehicle_ids: tuple[int, int] = (1, 1),
) -> tuple[LossyLink, Endpoint, Endpoint, list[float]]:
    """A ground and a vehicle endpoint joined by a :class:`LossyLink`, and a fake clock at 0."""
    g = Endpoint(ground_ids[0], ground_ids[1], list(ground))
    v = Endpoint(vehicle_ids[0], vehicle_ids[1], list(vehicle))
    return LossyLink(g, v, cfg), g, v, [0.0]


def wire(msg: Any, src_system: int, src_component: int) -> Any:
    """``msg`` as a peer would receive it from (src_system, src_component): packed and parsed."""
    packer = mav.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    parser = mav.MAVLink(None)
    out = parser.parse_buffer(bytes(msg.pack(packer)))
    assert out is not None
    assert len(out) == 1
    return out[0]
