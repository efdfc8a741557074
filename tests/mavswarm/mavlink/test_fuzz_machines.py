"""Fuzz invariant of the state machines: arbitrary decoded messages, from any source, in any
state, never make a machine raise (peer input is never an error), and whatever a machine wants
sent can always be encoded. Caller actions may raise, but only ProtocolError subclasses.

Messages are drawn two ways: any message of the dialect with arbitrary field values (the codec
tests' strategy), and the messages these machines speak with values biased towards the ones
that matter (small sequence numbers, our ids, 0/broadcast, NaN, huge floats, known names).
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavswarm.mavlink.command import (
    CommandClient,
    CommandConfig,
    CommandDispatcher,
    CommandReply,
    CommandServer,
)
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ProtocolError
from mavswarm.mavlink.intervals import MessageIntervals
from mavswarm.mavlink.mission import MissionClient, MissionItem, MissionServer
from mavswarm.mavlink.params import Param, ParamClient, ParamServer

from .conftest import messages as any_message
from .lossy import wire

RELEVANT = [
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
    "MISSION_ITEM",
    "MISSION_REQUEST_INT",
    "MISSION_REQUEST",
    "MISSION_ACK",
    "MISSION_REQUEST_LIST",
    "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT",
    "MISSION_CURRENT",
    "MISSION_ITEM_REACHED",
    "COMMAND_LONG",
    "COMMAND_INT",
    "COMMAND_ACK",
    "PARAM_VALUE",
    "PARAM_SET",
    "PARAM_REQUEST_READ",
    "PARAM_REQUEST_LIST",
    "MESSAGE_INTERVAL",
    "HEARTBEAT",
]
CLASSES = {c.msgname: c for c in mav.mavlink_map.values()}
SOURCES = [(255, 190), (1, 1), (250, 191), (0, 0), (1, 0), (2, 1), (255, 0)]
NAMES = [b"RATE", b"GAIN", b"", b"P0001", b"X" * 16, b"\xff\xfe", b"RATE\x00junk"]
INTERESTING_INTS = [0, 1, 2, 3, 5, 190, 244, 250, 255, 0xFFFF, 511, 512, 510, 400, 241]
INTERESTING_FLOATS = [
    0.0,
    1.0,
    -1.0,
    2.5,
    244.0,
    30.0,
    1e6,
    -1e30,
    1e30,
    math.nan,
    math.inf,
    -math.inf,
    65535.0,
    1e-45,
]
_RANGES = {
    "uint8_t": (0, 0xFF),
    "int8_t": (-0x80, 0x7F),
    "uint16_t": (0, 0xFFFF),
    "int16_t": (-0x8000, 0x7FFF),
    "uint32_t": (0, 0xFFFFFFFF),
    "int32_t": (-0x80000000, 0x7FFFFFFF),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}


_FIELD_BIAS: dict[str, list[int]] = {
    "target_system": [0, 1, 255, 2],
    "target_component": [0, 1, 190],
    "mission_type": [0, 1, 2, 255],
    "seq": [0, 1, 2, 3],
    "count": [0, 1, 2, 3, 4, 11],
    "param_index": [-1, 0, 1, 2],
    "param_count": [0, 1, 2, 3],
    "command": [400, 241, 511, 510, 512],
}


def _biased(fname: str, ftype: str, length: int) -> st.SearchStrategy[Any]:
    if fname in _FIELD_BIAS and not length:
        lo, hi = _RANGES[ftype]
        common = [v for v in _FIELD_BIAS[fname] if lo <= v <= hi]
        return st.one_of(st.sampled_from(common), st.sampled_from(common), st.integers(lo, hi))
    if ftype == "char":
        return st.one_of(st.sampled_from(NAMES), st.binary(max_size=max(length, 1)))
    if ftype in _RANGES:
        lo, hi = _RANGES[ftype]
        scalar: st.SearchStrategy[Any] = st.one_of(
            st.sampled_from([v for v in INTERESTING_INTS if lo <= v <= hi] + [lo, hi]),
            st.integers(lo, hi),
        )
    elif ftype == "float":
        scalar = st.one_of(st.sampled_from(INTERESTING_FLOATS), st.floats(width=32))
    else:
        scalar = st.floats()
    if length:
        return st.lists(scalar, min_size=length, max_size=length)
    return scalar


@st.composite
def relevant_message(draw: st.DrawFn) -> Any:
    cls = CLASSES[draw(st.sampled_from(RELEVANT))]
    values = [
        draw(_biased(cls.fieldnames[i], cls.fieldtypes[i], cls.array_lengths[cls.orders[i]]))
        for i in range(len(cls.fieldnames))
    ]
    return cls(*values)


@st.composite
def incoming(draw: st.DrawFn) -> Any:
    msg = draw(st.one_of(relevant_message(), relevant_message(), any_message))
    src = draw(st.sampled_from(SOURCES))
    return wire(msg, *src)


class World:
    """Every machine, both roles, with a few transactions started."""

    def __init__(self) -> None:
        self.mission_server = MissionServer(
            validator=lambda t, items: 0 if len(items) < 4 else mav.MAV_MISSION_NO_SPACE,
            max_items=10,
            initial={0: [MissionItem(), MissionItem(x=5)], 1: [MissionItem(x=3)] * 3},
        )
        self.mission_client = MissionClient()
        self.intervals = MessageIntervals({0: 1_000_000, 30: 100_000}, supported=[0, 30, 33])
        dispatcher = CommandDispatcher()
        self.intervals.install(dispatcher)
        dispatcher.register(
            mav.MAV_CMD_PREFLIGHT_CALIBRATION,
            lambda r: CommandReply(mav.MAV_RESULT_IN_PROGRESS, progress=10),
        )
        dispatcher.register(
            mav.MAV_CMD_COMPONENT_ARM_DISARM, lambda r: CommandReply(mav.MAV_RESULT_ACCEPTED)
        )
        self.command_server = CommandServer(dispatcher)
        self.command_client = CommandClient(config=CommandConfig(resend_in_progress=True))
        self.param_servers = [
            ParamServer(
                [Param("RATE", 5, mav.MAV_PARAM_TYPE_UINT8), Param("GAIN", 0.5)],
                encoding=enc,
                on_set=lambda n, v: v != 7,
            )
            for enc in ("bytewise", "cast")
        ]
        self.param_client = ParamClient()
        self.ground: list[Any] = [self.mission_client, self.command_client, self.param_client]
        self.vehicle: list[Any] = [self.mission_server, self.command_server, *self.param_servers]
        self.machines: list[Any] = self.ground + self.vehicle
        self.packer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        self.to_vehicle: list[Any] = []
        self.to_ground: list[Any] = []
        self.now_s = 0.0

    def act(self, action: int, now_s: float) -> None:
        """A caller action; only ProtocolError subclasses may come out."""
        self.now_s = now_s
        mc, cc, pc = self.mission_client, self.command_client, self.param_client
        acts = [
            lambda: mc.start_upload(
                [MissionItem(x=i) for i in range(3)], target_system=1, now_s=now_s
            ),
            lambda: mc.start_download(1, target_system=1, target_component=0, now_s=now_s),
            lambda: mc.start_download(target_system=1, now_s=now_s),
            lambda: mc.start_clear(255, target_system=1, target_component=0, now_s=now_s),
            lambda: mc.start_set_current(1, target_system=1, now_s=now_s),
            lambda: cc.send_long(
                mav.MAV_CMD_PREFLIGHT_CALIBRATION, [1], target_system=1, now_s=now_s
            ),
            lambda: cc.send_int(
                mav.MAV_CMD_COMPONENT_ARM_DISARM,
                [1],
                target_system=0,
                target_component=0,
                now_s=now_s,
            ),
            lambda: pc.start_list(target_system=1, now_s=now_s),
            lambda: pc.start_set("RATE", 9, mav.MAV_PARAM_TYPE_UINT8, target_system=1, now_s=now_s),
            lambda: pc.start_read(1, target_system=1, now_s=now_s),
            lambda: self.mission_server.set_current(1),
            lambda: self.mission_server.item_reached(0),
            self._finish_pending_commands,
        ]
        with contextlib.suppress(ProtocolError):
            acts[action % len(acts)]()

    def _finish_pending_commands(self) -> None:
        for r in self.command_server.pending():
            self.command_server.update(r, CommandReply(0), self.now_s)

    def flush(self, now_s: float) -> None:
        """Everything queued must encode; it is kept for :meth:`deliver`/:meth:`drop`."""
        from_ground = [msg for m in self.ground for msg in m.drain()]
        from_vehicle = [msg for m in self.vehicle for msg in m.drain()]
        from_vehicle += self.intervals.drain()
        self.intervals.due(now_s)
        for msg in from_ground + from_vehicle:
            msg.pack(self.packer)
        self.to_vehicle += [wire(msg, 255, 190) for msg in from_ground]
        self.to_ground += [wire(msg, 1, 1) for msg in from_vehicle]
        del self.to_vehicle[:-200], self.to_ground[:-200]

    def deliver(self, n: int, now_s: float) -> None:
        """The next ``n`` messages in each direction reach the other side."""
        to_vehicle, self.to_vehicle = self.to_vehicle[:n], self.to_vehicle[n:]
        to_ground, self.to_ground = self.to_ground[:n], self.to_ground[n:]
        for msg in to_vehicle:
            for m in self.vehicle:
                m.handle(msg, now_s)
        for msg in to_ground:
            for m in self.ground:
                m.handle(msg, now_s)

    def drop(self, n: int) -> None:
        del self.to_vehicle[:n], self.to_ground[:n]


step = st.one_of(
    st.tuples(st.just("msg"), incoming()),
    st.tuples(st.just("tick"), st.sampled_from([0.0, 0.1, 0.3, 1.0, 2.0, 20.0])),
    st.tuples(st.just("tick"), st.sampled_from([0.05, 0.3, 1.0])),
    st.tuples(st.just("act"), st.integers(0, 50)),
    st.tuples(st.just("deliver"), st.integers(1, 30)),
    st.tuples(st.just("deliver"), st.integers(1, 30)),
    st.tuples(st.just("drop"), st.integers(1, 3)),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(steps=st.lists(step, max_size=30))
def test_no_machine_raises_on_peer_input(steps: list[tuple[str, Any]]) -> None:
    w = World()
    now = 0.0
    for action in range(13):  # one of everything: several transactions in flight at once
        w.act(action, now)
    for kind, arg in steps:
        if kind == "deliver":
            w.deliver(arg, now)
        elif kind == "drop":
            w.drop(arg)
        elif kind == "msg":
            for m in w.machines:
                m.handle(arg, now)
        elif kind == "tick":
            now += arg
            for m in w.machines:
                m.tick(now)
        else:
            w.act(arg, now)
        w.flush(now)
    # stored missions stay contiguous whatever happened
    for t in (0, 1, 2):
        assert [it.seq for it in w.mission_server.items(t)] == list(
            range(len(w.mission_server.items(t)))
        )
        assert all(it.mission_type == t for it in w.mission_server.items(t))


@settings(max_examples=60, deadline=None)
@given(msgs=st.lists(incoming(), max_size=40))
def test_mid_upload_vehicle_never_holds_a_partial_mission(msgs: list[Any]) -> None:
    old = (MissionItem(), MissionItem(x=5))
    s = MissionServer(initial={0: old})
    s.handle(wire(mav.MAVLink_mission_count_message(1, 1, 3, 0), 255, 190), 0.0)
    t = 0.0
    for m in msgs:
        t += 0.05
        for e in s.handle(m, t) + s.tick(t):
            assert e is not None
        items = s.items(0)
        assert items == old or [it.seq for it in items] == list(range(len(items)))
        for out in s.drain():
            out.pack(mav.MAVLink(None, srcSystem=1, srcComponent=1))
