"""Two ground stations with the same ids uploading to one vehicle at once: the vehicle cannot
tell them apart, so the ground side must. Afterwards either the vehicle holds exactly one of the
two lists and only that station was told "ok", or both stations were told they failed.

Sans-IO with an in-memory broadcast link (every vehicle message reaches both stations, as on a
shared UDP port), the MissionClient rules one by one, and over UDP against the stub."""

from __future__ import annotations

import asyncio
import math

import pytest

from mavswarm.mavlink.client import ConnectionConfig, connect
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import MissionConflict, MissionFailed, ProtocolTimeout
from mavswarm.mavlink.mission import (
    MISSION,
    MissionClient,
    MissionConfig,
    MissionItem,
    MissionServer,
    MissionTransferFailed,
    UploadComplete,
    mission_difference,
)
from tests.sim.sim_helpers import running_sim

from .lossy import wire
from .test_pair_lossy import make_items

GCS = (250, 190)
VEH = (1, 1)
FAST = MissionConfig(timeout_s=0.3, item_timeout_s=0.1, retries=3)


def _outcome(events: list[object]) -> object:
    done = [e for e in events if isinstance(e, UploadComplete | MissionTransferFailed)]
    assert len(done) == 1, done  # exactly one end per transfer
    return done[0]


def _race(n_a: int, n_b: int, *, verify: bool, b_after: int = 0, autopilot: int | None = None):
    """A starts; B starts once the vehicle has sent ``b_after`` messages (A's upload is then
    under way). Every message is delivered at once, the vehicle's to both stations. Returns
    (outcome A, outcome B, the vehicle's list, A's items, B's items)."""
    old = make_items(3, salt=900)
    server = MissionServer(initial={MISSION: old}, config=FAST, autopilot=autopilot)
    a, b = (
        MissionClient(system_id=GCS[0], component_id=GCS[1], config=FAST),
        MissionClient(system_id=GCS[0], component_id=GCS[1], config=FAST),
    )
    items_a, items_b = make_items(n_a, salt=1), make_items(n_b, salt=500)
    ev_a: list[object] = []
    ev_b: list[object] = []
    now = 0.0
    a.start_upload(items_a, target_system=1, now_s=now, verify=verify)
    started_b = False
    from_vehicle = 0
    for _ in range(20_000):
        if not started_b and from_vehicle >= b_after:
            b.start_upload(items_b, target_system=1, now_s=now, verify=verify)
            started_b = True
        moved = False
        for client in (a, b):
            for msg in client.drain():
                moved = True
                server.handle(wire(msg, *GCS), now)
        for msg in server.drain():
            moved = True
            from_vehicle += 1
            ev_a += a.handle(wire(msg, *VEH), now)
            ev_b += b.handle(wire(msg, *VEH), now)
        if moved:
            continue
        if started_b and not a.busy(1) and not b.busy(1):
            break
        deadlines = [
            d
            for d in (a.next_deadline(), b.next_deadline(), server.next_deadline())
            if d is not None
        ]
        if not started_b:
            pytest.fail("A finished before B could start")
        now = max(now, min(deadlines))
        ev_a += a.tick(now)
        ev_b += b.tick(now)
        server.tick(now)
    else:
        pytest.fail("the race did not settle")
    return _outcome(ev_a), _outcome(ev_b), server.items(), items_a, items_b


def _same(held, sent) -> bool:
    return mission_difference(sent, held) is None


def _check_invariant(out_a, out_b, held, items_a, items_b) -> str:
    ok_a, ok_b = isinstance(out_a, UploadComplete), isinstance(out_b, UploadComplete)
    assert not (ok_a and ok_b), "both stations told ok"
    if ok_a:
        assert _same(held, items_a)
    if ok_b:
        assert _same(held, items_b)
    for out in (out_a, out_b):
        if isinstance(out, MissionTransferFailed):
            assert isinstance(out.error, MissionFailed | ProtocolTimeout)
            assert out.operation == "upload"
    return "A" if ok_a else "B" if ok_b else "none"


@pytest.mark.parametrize(("n_a", "n_b"), [(4, 6), (6, 4), (5, 5), (2, 9)])
@pytest.mark.parametrize("b_after", [0, 1, 2, 3])
@pytest.mark.parametrize("autopilot", [mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mav.MAV_AUTOPILOT_PX4])
def test_same_ids_race_with_verify_never_reports_a_mixed_mission(
    n_a: int, n_b: int, b_after: int, autopilot: int
) -> None:
    _check_invariant(*_race(n_a, n_b, verify=True, b_after=b_after, autopilot=autopilot))


def test_without_verify_unequal_lengths_are_caught_by_the_request_stream() -> None:
    # A (4) sees requests for items 4 and 5 of B's upload of 6: it fails and cancels the
    # vehicle's upload, so B cannot complete either and the vehicle keeps its old list
    out_a, out_b, held, _, _ = _race(4, 6, verify=False)
    assert isinstance(out_a, MissionTransferFailed)
    assert isinstance(out_a.error, MissionConflict)
    assert "item 4 of an upload of 4" in str(out_a.error)
    assert isinstance(out_b, MissionTransferFailed)
    assert held == tuple(make_items(3, salt=900))


def test_request_beyond_the_count_fails_at_once_and_cancels() -> None:
    c = MissionClient(system_id=GCS[0], component_id=GCS[1], config=FAST)
    c.start_upload(make_items(2), target_system=1, now_s=0.0)
    c.drain()
    events = c.handle(wire(mav.MAVLink_mission_request_int_message(*GCS, 2, MISSION), *VEH), 0.0)
    assert len(events) == 1
    assert isinstance(events[0], MissionTransferFailed)
    assert isinstance(events[0].error, MissionConflict)
    (ack,) = c.drain()
    assert (ack.get_type(), ack.type) == ("MISSION_ACK", mav.MAV_MISSION_OPERATION_CANCELLED)
    assert not c.busy(1)


def _upload_until_item(c: MissionClient, last: int) -> None:
    for seq in range(last + 1):
        c.handle(wire(mav.MAVLink_mission_request_int_message(*GCS, seq, MISSION), *VEH), 0.0)
    c.drain()


def test_premature_accepted_then_silence_is_a_conflict() -> None:
    c = MissionClient(system_id=GCS[0], component_id=GCS[1], config=FAST)
    c.start_upload(make_items(5), target_system=1, now_s=0.0)
    _upload_until_item(c, 2)
    ack = wire(mav.MAVLink_mission_ack_message(*GCS, mav.MAV_MISSION_ACCEPTED, MISSION), *VEH)
    assert c.handle(ack, 0.1) == []
    deadline = c.next_deadline()
    assert deadline is not None
    (ev,) = c.tick(deadline)
    assert isinstance(ev, MissionTransferFailed)
    assert isinstance(ev.error, MissionConflict)
    assert c.drain() == []  # the vehicle already ended its upload: nothing to cancel


def test_stale_accepted_followed_by_requests_still_completes() -> None:
    c = MissionClient(system_id=GCS[0], component_id=GCS[1], config=FAST)
    c.start_upload(make_items(3), target_system=1, now_s=0.0)
    _upload_until_item(c, 0)
    ack = wire(mav.MAVLink_mission_ack_message(*GCS, mav.MAV_MISSION_ACCEPTED, MISSION), *VEH)
    assert c.handle(ack, 0.01) == []  # a stale ACK from an earlier upload
    _upload_until_item(c, 2)  # the vehicle goes on asking: it was our upload after all
    (ev,) = c.handle(ack, 0.02)
    assert isinstance(ev, UploadComplete)


def _serve(c: MissionClient, server: MissionServer, now: float = 0.0) -> list[object]:
    events: list[object] = []
    for _ in range(1000):
        out = c.drain()
        back = []
        for msg in out:
            server.handle(wire(msg, *GCS), now)
        back = server.drain()
        for msg in back:
            events += c.handle(wire(msg, *VEH), now)
        if not out and not back:
            return events
    raise AssertionError("did not settle")


def test_verify_passes_when_the_vehicle_holds_the_list_and_fails_otherwise() -> None:
    items = make_items(4)
    server = MissionServer()
    c = MissionClient(system_id=GCS[0], component_id=GCS[1])
    c.start_upload(items, target_system=1, now_s=0.0, verify=True)
    (ev,) = _serve(c, server)
    assert isinstance(ev, UploadComplete)
    assert ev.count == 4

    # a vehicle that acknowledges the upload but then holds another list (items 0 and 2
    # differ): the verify download is answered from that list
    held = list(items)
    held[0] = MissionItem(seq=0, x=1, y=2, z=3.0)
    held[2] = MissionItem(seq=2, x=5, y=6, z=7.0)
    other = MissionServer(initial={MISSION: held})
    c.start_upload(items, target_system=1, now_s=0.0, verify=True)
    evs: list[object] = []
    vehicle = MissionServer()
    for _ in range(100):
        for msg in c.drain():
            if msg.get_type() == "MISSION_REQUEST_LIST":
                vehicle = other
            vehicle.handle(wire(msg, *GCS), 0.0)
        evs = [e for msg in vehicle.drain() for e in c.handle(wire(msg, *VEH), 0.0)]
        if evs:
            break
    (ev,) = evs
    assert isinstance(ev, MissionTransferFailed)
    assert isinstance(ev.error, MissionConflict)
    assert ev.operation == "upload"
    assert "item 0" in ev.error.problem


def test_mission_difference_rules() -> None:
    a = make_items(3)
    assert mission_difference(a, a) is None
    assert "2 items" in str(mission_difference(a, a[:2]))
    home = MissionItem(seq=0, x=123, y=456, z=789.0)
    assert mission_difference(a, [home, *a[1:]], skip_home=True) is None
    assert mission_difference(a, [home, *a[1:]]) is not None
    twin = MissionItem(
        seq=1,
        frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        command=a[1].command,
        param1=a[1].param1,
        param2=a[1].param2,
        param4=a[1].param4,
        x=a[1].x,
        y=a[1].y,
        z=a[1].z + 0.004,
    )
    assert mission_difference(a, [a[0], twin, a[2]]) is None  # float twin of _INT, cm altitude
    nan = [MissionItem(seq=0, param4=math.nan)]
    assert mission_difference(nan, nan) is None
    moved = [
        MissionItem(
            seq=0,
            x=a[0].x + 1,
            y=a[0].y,
            z=a[0].z,
            param1=a[0].param1,
            param2=a[0].param2,
            param4=a[0].param4,
        ),
        *a[1:],
    ]
    assert "x=" in str(mission_difference(a, moved))


@pytest.mark.parametrize(("autopilot", "n_a", "n_b"), [("ardupilot", 4, 6), ("px4", 5, 5)])
async def test_two_stations_with_the_same_ids_over_udp(autopilot: str, n_a: int, n_b: int) -> None:
    # timeouts a loaded test machine keeps (it delays the in-process stub by tenths of a
    # second): item re-requests slower than the guide's 0.25 s
    cfg = ConnectionConfig(
        system_id=GCS[0],
        component_id=GCS[1],
        mission=MissionConfig(timeout_s=1.0, item_timeout_s=0.5, retries=4),
    )
    base = make_items(3, salt=900)
    async with running_sim(1, autopilot, speedup=1.0) as sim:
        url = f"udpout:127.0.0.1:{sim.local_port(1)}"
        async with connect(url, config=cfg) as ca, connect(url, config=cfg) as cb:
            (va,) = await ca.wait_vehicles(1, timeout_s=10.0)
            (vb,) = await cb.wait_vehicles(1, timeout_s=10.0)
            await va.upload_mission(base)
            items_a, items_b = make_items(n_a, salt=1), make_items(n_b, salt=500)
            res_a, res_b = await asyncio.gather(
                va.upload_mission(items_a), vb.upload_mission(items_b), return_exceptions=True
            )
        held = sim.swarm.nodes[0].mission.items()
    for res in (res_a, res_b):
        assert res is None or isinstance(res, MissionFailed | ProtocolTimeout), res
    assert not (res_a is None and res_b is None), "both stations told ok"
    skip = autopilot == "ardupilot"
    if res_a is None:
        assert mission_difference(items_a, held, skip_home=skip) is None
    if res_b is None:
        assert mission_difference(items_b, held, skip_home=skip) is None
