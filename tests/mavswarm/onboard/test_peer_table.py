"""The peer table every bus transport feeds: who is lost, the revision counter, the mapped
view's cache."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from mavswarm.onboard.bus import LocalHub, MappedMsg, PoseMsg, StateMsg, open_bus
from mavswarm.onboard.peer_table import PeerTable

STATUSES = ("starting", "flying", "returning", "done", "failed", "lost")


class FakeClock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def pose(sysid: int, t: float = 0.0) -> PoseMsg:
    return PoseMsg(sysid, t, 47.39 + sysid * 1e-5, 8.54, 420.0, (1.0, -0.5, 0.0), 0.6)


def lost_reference(t: PeerTable) -> set[int]:
    """Who is lost, straight from the rule in ``Bus.lost``'s docstring, one vehicle at a
    time."""
    out = set(t.wills)
    if t.blind:
        return out
    now = t.clock()
    for s in t.poses.keys() | t.state_by_id.keys():
        st_ = t.state_by_id.get(s)
        if s in t.gone or (st_ is not None and st_.status == "done"):
            continue
        if s in t.poses:
            rx = t.poses[s][1]
        elif st_ is not None and st_.status in ("flying", "returning"):
            rx = -math.inf
        else:
            continue
        if now - max(rx, t.seen_since) > t.lost_after_s:
            out.add(s)
    return out


@settings(max_examples=300, deadline=None)
@given(
    vehicles=st.dictionaries(
        st.integers(2, 12),
        st.tuples(
            st.one_of(st.none(), st.floats(80.0, 100.0)),  # receipt time of its pose
            st.one_of(st.none(), st.sampled_from(STATUSES)),
            st.booleans(),  # a will arrived
            st.booleans(),  # it said goodbye
        ),
        max_size=10,
    ),
    seen_since=st.one_of(st.just(-math.inf), st.floats(80.0, 100.0)),
    blind=st.booleans(),
)
def test_lost_follows_the_rule_for_every_table(
    vehicles: dict[int, tuple[float | None, str | None, bool, bool]],
    seen_since: float,
    blind: bool,
) -> None:
    clock = FakeClock(100.0)
    t = PeerTable(1, lost_after_s=3.0, clock=clock, blind=blind, seen_since=seen_since)
    for s, (rx, status, will, gone) in vehicles.items():
        if rx is not None:
            clock.t = rx
            t.on_pose(pose(s))
        if status is not None:
            t.on_state(StateMsg(sysid=s, t_unix_s=0.0, status=status, pois=()))
        if will:
            t.on_alive(s, False)
        if gone:
            t.on_alive(s, None)
    clock.t = 100.0
    assert t.lost() == lost_reference(t)


def test_revision_grows_with_states_mapped_wills_and_goodbyes_not_poses() -> None:
    t = PeerTable(1, lost_after_s=3.0, clock=FakeClock())
    seen = [t.revision]

    def grew() -> bool:
        seen.append(t.revision)
        return seen[-1] > seen[-2]

    t.on_pose(pose(2))
    assert not grew()
    t.on_state(StateMsg(sysid=2, t_unix_s=0.0, status="flying", pois=()))
    assert grew()
    t.on_state(StateMsg(sysid=1, t_unix_s=0.0, status="flying", pois=()))  # our own: ignored
    assert not grew()
    m = MappedMsg(sysid=2, t_unix_s=1.0, lat_deg=47.39, lon_deg=8.54, alt_amsl_m=420.0)
    t.on_mapped(2, [m])
    assert grew()
    t.on_mapped(2, [])  # an older retained copy: ignored
    assert not grew()
    t.on_alive(2, False)
    assert grew()
    t.on_alive(2, True)
    assert grew()
    t.on_alive(3, None)
    assert grew()
    t.on_disconnect(grace_s=1.0)
    assert grew()


async def test_mapped_view_is_sorted_fresh_after_each_change_and_a_copy() -> None:
    hub = LocalHub(FakeClock())
    async with (
        open_bus("local", swarm="s", sysid=1, hub=hub) as a,
        open_bus("local", swarm="s", sysid=2, hub=hub) as b,
    ):

        def at(sysid: int, t: float) -> MappedMsg:
            return MappedMsg(sysid=sysid, t_unix_s=t, lat_deg=47.39, lon_deg=8.54, alt_amsl_m=420.0)

        assert a.mapped() == []
        await b.publish_mapped(at(2, 5.0))
        r0 = a.revision
        first = a.mapped()
        assert first == [at(2, 5.0)]
        first.append(at(9, 0.0))  # the caller's list: the view is not changed by it
        assert a.mapped() == [at(2, 5.0)]
        await a.publish_mapped(at(1, 7.0))  # our own counts too
        assert a.revision > r0
        await b.publish_mapped(at(2, 1.0))
        assert a.mapped() == [at(1, 7.0), at(2, 1.0), at(2, 5.0)]  # by (sysid, time)
