"""Unit tests of the mission machines, message by message (no link): the protocol's corner
cases and the choices documented in ``mavswarm.mavlink.mission``."""

from __future__ import annotations

import numpy as np
import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import MissionFailed, ProtocolError, ProtocolTimeout
from mavswarm.mavlink.mission import (
    ALL_TYPES,
    FENCE,
    MISSION,
    RALLY,
    ClearComplete,
    CurrentChanged,
    DownloadComplete,
    InvalidMissionItem,
    MissionBusy,
    MissionCleared,
    MissionClient,
    MissionCurrentReport,
    MissionItem,
    MissionItemReachedReport,
    MissionReplaced,
    MissionServer,
    MissionTransferFailed,
    SetCurrentComplete,
    SetCurrentFailed,
    UploadComplete,
    UploadRefused,
)

from .lossy import wire
from .test_pair_lossy import make_items

GCS = (255, 190)
GCS2 = (250, 191)
VEH = (1, 1)


def count(n: int, mtype: int = MISSION, src: tuple[int, int] = GCS, target: int = 1):
    return wire(mav.MAVLink_mission_count_message(target, 1, n, mtype), *src)


def item(it: MissionItem, src: tuple[int, int] = GCS, seq: int | None = None):
    return wire(it.to_message(1, 1, seq=seq), *src)


def types_of(msgs) -> list[str]:
    return [m.get_type() for m in msgs]


def test_item_message_round_trip() -> None:
    it = MissionItem(
        seq=3,
        frame=3,
        command=22,
        current=1,
        autocontinue=0,
        param1=1.5,
        param2=2.0,
        param3=-3.0,
        param4=90.0,
        x=-1,
        y=2**31 - 1,
        z=5.5,
        mission_type=FENCE,
    )
    assert MissionItem.from_message(wire(it.to_message(1, 1), *GCS)) == it


@pytest.mark.parametrize(
    "bad",
    [{"seq": -1}, {"x": 2**31}, {"command": 70000}, {"frame": 1.0}, {"z": "1"}, {"current": True}],
)
def test_item_check_rejects_unencodable(bad: dict) -> None:
    with pytest.raises(InvalidMissionItem):
        MissionItem(**bad).check()
    client = MissionClient()
    with pytest.raises(ProtocolError):
        client.start_upload(
            [MissionItem(**{**bad, "seq": 0})] if "seq" not in bad else [MissionItem(x=2**40)],
            target_system=1,
            now_s=0.0,
        )


def test_upload_step_by_step_and_vehicle_keeps_old_until_complete() -> None:
    old = tuple(make_items(2, salt=5))
    s = MissionServer(initial={MISSION: old})
    new = make_items(3)
    assert s.handle(count(3), 0.0) == []
    out = s.drain()
    assert types_of(out) == ["MISSION_REQUEST_INT"]
    assert (out[0].seq, out[0].target_system, out[0].target_component) == (0, *GCS)
    for i in range(2):
        s.handle(item(new[i]), 0.01 * i)
        assert s.items() == old  # never partial
        assert s.drain()[0].seq == i + 1
    events = s.handle(item(new[2]), 0.1)
    assert s.items() == tuple(new)
    assert events == [MissionReplaced(MISSION, tuple(new), GCS)]
    replaced = events[0]
    assert isinstance(replaced, MissionReplaced)
    assert replaced.source == GCS  # the name shared with the param and command events
    ack = s.drain()
    assert types_of(ack) == ["MISSION_ACK"]
    assert ack[0].type == mav.MAV_MISSION_ACCEPTED
    # the ground lost the ACK and resends the last item: same ACK again, nothing re-run
    assert s.handle(item(new[2]), 0.5) == []
    again = s.drain()
    assert types_of(again) == ["MISSION_ACK"]
    assert again[0].type == mav.MAV_MISSION_ACCEPTED
    assert s.next_deadline() is None


def test_out_of_order_and_duplicate_items_are_ignored() -> None:
    s = MissionServer()
    new = make_items(3)
    s.handle(count(3), 0.0)
    s.drain()
    s.handle(item(new[1]), 0.01)  # out of order
    s.handle(item(new[2]), 0.02)
    assert s.drain() == []
    s.handle(item(new[0]), 0.03)
    s.handle(item(new[0]), 0.04)  # duplicate
    assert [m.seq for m in s.drain()] == [1]
    s.handle(item(new[1]), 0.05)
    s.handle(item(new[2]), 0.06)
    assert s.items() == tuple(new)
    assert [it.seq for it in s.items()] == [0, 1, 2]


def test_vehicle_rerequests_every_250ms_five_times_then_cancels() -> None:
    old = tuple(make_items(1, salt=3))
    s = MissionServer(initial={MISSION: old})
    s.handle(count(4), 0.0)
    s.handle(item(make_items(4)[0]), 0.0)
    assert [m.seq for m in s.drain()] == [0, 1]
    times = []
    while (d := s.next_deadline()) is not None:
        events = s.tick(d)
        times.append(round(d, 3))
        out = s.drain()
        if events:
            assert events == [UploadRefused(MISSION, mav.MAV_MISSION_OPERATION_CANCELLED, GCS)]
            assert types_of(out) == ["MISSION_ACK"]
            assert out[0].type == mav.MAV_MISSION_OPERATION_CANCELLED
        else:
            assert [m.seq for m in out] == [1]
    assert times == [0.25, 0.5, 0.75, 1.0, 1.25, 1.5]
    assert s.items() == old


def test_new_count_restarts_upload_and_zero_clears() -> None:
    s = MissionServer(initial={MISSION: make_items(2, salt=1)})
    first = make_items(3, salt=7)
    s.handle(count(3), 0.0)
    s.handle(item(first[0]), 0.0)
    s.handle(item(first[1]), 0.0)
    s.drain()
    second = make_items(2)
    s.handle(count(2), 0.1)  # restart
    assert [m.seq for m in s.drain()] == [0]
    s.handle(item(first[2]), 0.1)  # a late item of the old upload: not requested, ignored
    s.handle(item(second[0]), 0.2)
    s.handle(item(second[1]), 0.2)
    assert s.items() == tuple(second)
    s.drain()
    events = s.handle(count(0), 0.3)
    assert events == [MissionCleared(MISSION, GCS)]
    assert s.items() == ()
    out = s.drain()
    assert types_of(out) == ["MISSION_ACK"]
    assert out[0].type == mav.MAV_MISSION_ACCEPTED


def test_second_partner_is_denied_during_an_upload() -> None:
    s = MissionServer()
    new = make_items(2)
    s.handle(count(2), 0.0)
    s.drain()
    s.handle(count(5, src=GCS2), 0.01)
    out = s.drain()
    assert types_of(out) == ["MISSION_ACK"]
    assert out[0].type == mav.MAV_MISSION_DENIED
    assert (out[0].target_system, out[0].target_component) == GCS2
    s.handle(wire(mav.MAVLink_mission_clear_all_message(1, 1, MISSION), *GCS2), 0.02)
    assert s.drain()[0].type == mav.MAV_MISSION_DENIED
    # items from the other partner are not taken into the running upload
    s.handle(item(make_items(1, salt=9)[0], src=GCS2), 0.03)
    assert s.drain() == []
    s.handle(item(new[0]), 0.04)
    s.handle(item(new[1]), 0.05)
    assert s.items() == tuple(new)
    # once it is done, the other partner may upload
    s.drain()
    s.handle(count(1, src=GCS2), 0.1)
    assert types_of(s.drain()) == ["MISSION_REQUEST_INT"]


def test_validator_and_max_items_refuse_and_keep_old() -> None:
    old = tuple(make_items(2, salt=4))

    def validator(mtype: int, items: tuple[MissionItem, ...]) -> int:
        if any(it.frame == mav.MAV_FRAME_LOCAL_NED for it in items):
            return mav.MAV_MISSION_UNSUPPORTED_FRAME
        return mav.MAV_MISSION_ACCEPTED

    s = MissionServer(initial={MISSION: old}, validator=validator, max_items={MISSION: 5})
    bad = [MissionItem(seq=0, frame=mav.MAV_FRAME_LOCAL_NED)]
    s.handle(count(1), 0.0)
    s.drain()
    events = s.handle(item(bad[0]), 0.0)
    assert events == [UploadRefused(MISSION, mav.MAV_MISSION_UNSUPPORTED_FRAME, GCS)]
    assert s.drain()[0].type == mav.MAV_MISSION_UNSUPPORTED_FRAME
    assert s.items() == old
    s.handle(count(6), 0.1)
    assert s.drain()[0].type == mav.MAV_MISSION_NO_SPACE
    assert not s.upload_active
    # the ground side sees the result as a MissionFailed carrying it
    c = MissionClient()
    c.start_upload(bad, target_system=1, now_s=0.0)
    c.drain()
    c.handle(wire(mav.MAVLink_mission_request_int_message(*GCS, 0, MISSION), *VEH), 0.0)
    c.drain()
    events = c.handle(
        wire(
            mav.MAVLink_mission_ack_message(*GCS, mav.MAV_MISSION_UNSUPPORTED_FRAME, MISSION), *VEH
        ),
        0.1,
    )
    assert len(events) == 1
    assert isinstance(events[0], MissionTransferFailed)
    assert isinstance(events[0].error, MissionFailed)
    assert events[0].error.result == mav.MAV_MISSION_UNSUPPORTED_FRAME
    assert events[0].error.mission_type == MISSION


def test_download_serving_and_legacy_request() -> None:
    items = make_items(3)
    s = MissionServer(initial={MISSION: items, RALLY: make_items(1, RALLY)})
    s.handle(wire(mav.MAVLink_mission_request_list_message(1, 1, MISSION), *GCS), 0.0)
    out = s.drain()
    assert types_of(out) == ["MISSION_COUNT"]
    assert out[0].count == 3
    s.handle(wire(mav.MAVLink_mission_request_message(1, 1, 1, MISSION), *GCS), 0.0)
    out = s.drain()
    assert types_of(out) == ["MISSION_ITEM_INT"]  # legacy request, _INT answer
    assert MissionItem.from_message(out[0]) == items[1]
    s.handle(wire(mav.MAVLink_mission_request_int_message(1, 1, 7, MISSION), *GCS), 0.0)
    assert s.drain()[0].type == mav.MAV_MISSION_INVALID_SEQUENCE
    s.handle(wire(mav.MAVLink_mission_request_list_message(1, 1, 9), *GCS), 0.0)
    assert s.drain()[0].type == mav.MAV_MISSION_UNSUPPORTED


def test_download_is_served_from_a_snapshot() -> None:
    items = make_items(3)
    s = MissionServer(initial={MISSION: items})
    s.handle(wire(mav.MAVLink_mission_request_list_message(1, 1, MISSION), *GCS), 0.0)
    s.drain()
    # another partner replaces the mission while GCS downloads
    s.handle(count(1, src=GCS2), 0.1)
    s.handle(item(make_items(1, salt=50)[0], src=GCS2), 0.1)
    assert len(s.items()) == 1
    s.drain()
    s.handle(wire(mav.MAVLink_mission_request_int_message(1, 1, 2, MISSION), *GCS), 0.2)
    assert MissionItem.from_message(s.drain()[0]) == items[2]


def test_untargeted_messages_are_ignored() -> None:
    s = MissionServer()
    s.handle(count(3, target=2), 0.0)
    s.handle(wire(mav.MAVLink_mission_clear_all_message(1, 7, MISSION), *GCS), 0.0)
    assert s.drain() == []
    s.handle(count(1, target=0), 0.0)  # a broadcast mission message is for nobody
    assert s.drain() == []
    s.handle(wire(mav.MAVLink_mission_count_message(1, 0, 1, MISSION), *GCS), 0.0)
    assert types_of(s.drain()) == ["MISSION_REQUEST_INT"]  # component 0: any component
    c = MissionClient()
    c.start_upload(make_items(1), target_system=1, now_s=0.0)
    c.drain()
    c.handle(wire(mav.MAVLink_mission_request_int_message(200, 190, 0, MISSION), *VEH), 0.0)
    c.handle(wire(mav.MAVLink_mission_request_int_message(*GCS, 0, MISSION), 3, 1), 0.0)
    assert c.drain() == []  # not for us / not from our target


def test_clear_and_clear_all_types() -> None:
    s = MissionServer(initial={MISSION: make_items(2), FENCE: make_items(1, FENCE)})
    events = s.handle(wire(mav.MAVLink_mission_clear_all_message(1, 1, FENCE), *GCS), 0.0)
    assert events == [MissionCleared(FENCE, GCS)]
    assert s.items(FENCE) == ()
    assert len(s.items(MISSION)) == 2
    events = s.handle(wire(mav.MAVLink_mission_clear_all_message(1, 1, ALL_TYPES), *GCS), 0.0)
    assert events == [MissionCleared(MISSION, GCS)]
    acks = s.drain()
    assert [a.type for a in acks] == [mav.MAV_MISSION_ACCEPTED] * 2
    assert acks[1].mission_type == ALL_TYPES
    c = MissionClient()
    c.start_clear(ALL_TYPES, target_system=1, now_s=0.0)
    assert types_of(c.drain()) == ["MISSION_CLEAR_ALL"]
    events = c.handle(wire(acks[1], *VEH), 0.1)
    assert events == [ClearComplete(1, 1, ALL_TYPES)]


def test_current_and_item_reached() -> None:
    s = MissionServer(initial={MISSION: make_items(4)})
    s.set_current(2)
    s.item_reached(1)
    cur, reached = s.drain()
    assert (cur.get_type(), cur.seq, cur.total) == ("MISSION_CURRENT", 2, 4)
    assert (reached.get_type(), reached.seq) == ("MISSION_ITEM_REACHED", 1)
    with pytest.raises(InvalidMissionItem):
        s.set_current(4)
    events = s.handle(wire(mav.MAVLink_mission_set_current_message(1, 1, 3), *GCS), 0.0)
    assert events == [CurrentChanged(3)]
    assert s.current_seq == 3
    assert s.drain()[0].seq == 3
    s.handle(wire(mav.MAVLink_mission_set_current_message(1, 1, 9), *GCS), 0.0)
    assert s.current_seq == 3
    assert s.drain()[0].seq == 3
    assert MissionServer().current_message().total == 0xFFFF
    c = MissionClient()
    c.start_set_current(3, target_system=1, now_s=0.0)
    assert types_of(c.drain()) == ["MISSION_SET_CURRENT"]
    events = c.handle(wire(s.current_message(), *VEH), 0.1)
    assert events == [MissionCurrentReport(1, 1, 3, 4, 0), SetCurrentComplete(1, 1, 3)]
    report = events[0]
    assert isinstance(report, MissionCurrentReport)
    assert (report.target_system, report.target_component) == VEH  # as every ground event
    events = c.handle(wire(mav.MAVLink_mission_item_reached_message(2), *VEH), 0.2)
    assert events == [MissionItemReachedReport(1, 1, 2)]
    c.start_set_current(1, target_system=1, now_s=0.0)
    c.drain()
    failed = []
    while (d := c.next_deadline()) is not None:
        failed += c.tick(d)
    assert len(failed) == 1
    assert isinstance(failed[0], SetCurrentFailed)
    assert failed[0].seq == 1
    assert isinstance(failed[0].error, ProtocolTimeout)


def test_ground_upload_ignores_stale_accepted_and_retries() -> None:
    c = MissionClient()
    items = make_items(2)
    c.start_upload(items, target_system=1, now_s=0.0)
    assert types_of(c.drain()) == ["MISSION_COUNT"]
    with pytest.raises(MissionBusy):
        c.start_download(target_system=1, now_s=0.0)
    ok = wire(mav.MAVLink_mission_ack_message(*GCS, mav.MAV_MISSION_ACCEPTED, MISSION), *VEH)
    assert c.handle(ok, 0.1) == []  # stale: nothing sent yet
    assert c.tick(1.5) == []
    assert types_of(c.drain()) == ["MISSION_COUNT"]  # retry of the count
    c.handle(wire(mav.MAVLink_mission_request_int_message(*GCS, 0, MISSION), *VEH), 1.6)
    assert c.handle(ok, 1.7) == []  # still stale: the last item has not been sent
    c.handle(wire(mav.MAVLink_mission_request_int_message(*GCS, 1, MISSION), *VEH), 1.8)
    sent = c.drain()
    assert [m.seq for m in sent] == [0, 1]
    assert c.tick(3.3) == []
    assert [m.seq for m in c.drain()] == [1]  # the ACK was lost: resend the last item
    assert c.handle(ok, 3.4) == [UploadComplete(1, 1, MISSION, 2)]
    assert c.next_deadline() is None


def test_ground_download_and_cancel() -> None:
    c = MissionClient()
    items = make_items(2)
    c.start_download(target_system=1, now_s=0.0)
    assert types_of(c.drain()) == ["MISSION_REQUEST_LIST"]
    c.handle(wire(mav.MAVLink_mission_count_message(*GCS, 2, MISSION), *VEH), 0.1)
    c.handle(wire(mav.MAVLink_mission_count_message(*GCS, 5, MISSION), *VEH), 0.1)  # dup/stale
    assert [m.seq for m in c.drain()] == [0]
    c.handle(wire(items[1].to_message(*GCS), *VEH), 0.2)  # out of order: ignored
    assert c.drain() == []
    c.handle(wire(items[0].to_message(*GCS), *VEH), 0.2)
    assert [m.seq for m in c.drain()] == [1]
    events = c.handle(wire(items[1].to_message(*GCS), *VEH), 0.3)
    assert events == [DownloadComplete(1, 1, MISSION, tuple(items))]
    ack = c.drain()
    assert types_of(ack) == ["MISSION_ACK"]
    assert ack[0].type == mav.MAV_MISSION_ACCEPTED
    c.start_download(target_system=1, now_s=1.0)
    c.drain()
    c.cancel(1)
    out = c.drain()
    assert types_of(out) == ["MISSION_ACK"]
    assert out[0].type == mav.MAV_MISSION_OPERATION_CANCELLED
    assert not c.busy(1)
    assert c.next_deadline() is None


def test_ground_cancel_aborts_vehicle_upload() -> None:
    old = tuple(make_items(1, salt=2))
    s = MissionServer(initial={MISSION: old})
    s.handle(count(3), 0.0)
    s.handle(item(make_items(3)[0]), 0.0)
    events = s.handle(
        wire(
            mav.MAVLink_mission_ack_message(1, 1, mav.MAV_MISSION_OPERATION_CANCELLED, MISSION),
            *GCS,
        ),
        0.1,
    )
    assert events == [UploadRefused(MISSION, mav.MAV_MISSION_OPERATION_CANCELLED, GCS)]
    assert not s.upload_active
    assert s.items() == old


def test_bad_initial_and_bad_type() -> None:
    with pytest.raises(InvalidMissionItem):
        MissionServer(initial={7: []})
    with pytest.raises(InvalidMissionItem):
        MissionClient().start_upload([], 7, target_system=1, now_s=0.0)
    s = MissionServer(initial={FENCE: [MissionItem(seq=5)]})
    assert s.items(FENCE)[0].seq == 0
    assert s.items(FENCE)[0].mission_type == FENCE


def test_client_routes_replies_to_the_transfer_that_expects_them() -> None:
    """An upload to (1, 1) and a fence download to (1, 0) run at once: each reply from the
    vehicle (1, 1) reaches the transfer that waits for its kind and mission type."""
    c = MissionClient()
    items = make_items(1)
    fence = make_items(1, FENCE)
    c.start_upload(items, target_system=1, target_component=1, now_s=0.0)
    c.start_download(FENCE, target_system=1, target_component=0, now_s=0.0)
    c.drain()
    c.handle(wire(mav.MAVLink_mission_count_message(*GCS, 1, FENCE), *VEH), 0.1)
    (req,) = c.drain()
    assert (req.get_type(), req.mission_type) == ("MISSION_REQUEST_INT", FENCE)
    c.handle(wire(mav.MAVLink_mission_request_int_message(*GCS, 0, MISSION), *VEH), 0.1)
    (sent,) = c.drain()
    assert (sent.get_type(), sent.mission_type) == ("MISSION_ITEM_INT", MISSION)
    events = c.handle(wire(fence[0].to_message(*GCS), *VEH), 0.2)
    assert events == [DownloadComplete(1, 0, FENCE, tuple(fence))]
    ok = wire(mav.MAVLink_mission_ack_message(*GCS, mav.MAV_MISSION_ACCEPTED, MISSION), *VEH)
    assert c.handle(ok, 0.3) == [UploadComplete(1, 1, MISSION, 1)]


def test_legacy_float_items_are_accepted_and_converted() -> None:
    """MAVProxy and mavwp still upload float MISSION_ITEM: degrees become degE7 in global
    frames, metres 1e-4 m in local frames, the frame is kept."""
    s = MissionServer()
    s.handle(count(3), 0.0)
    s.drain()
    legacy = [
        mav.MAVLink_mission_item_message(
            1,
            1,
            0,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            mav.MAV_CMD_NAV_WAYPOINT,
            0,
            1,
            0,
            0,
            0,
            0,
            47.3977421,
            8.5455941,
            12.5,
        ),
        mav.MAVLink_mission_item_message(
            1,
            1,
            1,
            mav.MAV_FRAME_LOCAL_NED,
            mav.MAV_CMD_NAV_WAYPOINT,
            0,
            1,
            0,
            0,
            0,
            0,
            1.25,
            -3.5,
            -4.0,
        ),
        mav.MAVLink_mission_item_message(
            1,
            1,
            2,
            mav.MAV_FRAME_MISSION,
            mav.MAV_CMD_DO_CHANGE_SPEED,
            0,
            1,
            1,
            4.0,
            -1,
            0,
            float("nan"),
            1e12,
            0.0,
        ),
    ]
    for m in legacy:
        s.handle(wire(m, *GCS), 0.1)
    stored = s.items()
    assert [it.frame for it in stored] == [
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mav.MAV_FRAME_LOCAL_NED,
        mav.MAV_FRAME_MISSION,
    ]
    # the legacy message carries float32 degrees (about 1 m of resolution): that is what arrives
    assert (stored[0].x, stored[0].y) == (
        round(float(np.float32(47.3977421)) * 1e7),
        round(float(np.float32(8.5455941)) * 1e7),
    )
    assert (stored[1].x, stored[1].y) == (12500, -35000)
    assert (stored[2].x, stored[2].y) == (0, 2**31 - 1)  # NaN and overflow cannot raise
    assert stored[2].param2 == 4.0
    assert types_of(s.drain())[-1] == "MISSION_ACK"
