"""The ground role's transfer states (``mavswarm.mavlink.mission.states``): the table itself,
and the states a client passes through on the upload, verify, suspect and download paths."""

from __future__ import annotations

import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import MissionConflict
from mavswarm.mavlink.mission import MISSION, MissionClient, MissionTransferFailed, UploadComplete
from mavswarm.mavlink.mission.states import (
    DONE,
    FIRST_STATE,
    TIMEOUT,
    TRANSITIONS,
    BadTransition,
    Operation,
    Step,
    TransferState,
    check,
    listens_to,
)

from .lossy import wire
from .test_pair_lossy import make_items

VEH = (1, 1)
S = TransferState

# what each exchange listened to before the table existed (the client's old _EXPECTS)
EXPECTED = {
    "upload": {"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"},
    "download": {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"},
    "clear": {"MISSION_ACK"},
}


def test_every_live_state_has_a_timeout_and_listens_to_its_exchange() -> None:
    for state in TransferState:
        kinds = {kind for (s, kind) in TRANSITIONS if s is state and kind != TIMEOUT}
        if state is DONE:
            assert kinds == set()
            assert (state, TIMEOUT) not in TRANSITIONS
            continue
        assert (state, TIMEOUT) in TRANSITIONS
        assert kinds == EXPECTED[state.phase]
        for kind in kinds:
            assert listens_to(state, kind)


def test_every_row_can_end_or_stay_and_names_a_step() -> None:
    for (state, trigger), row in TRANSITIONS.items():
        assert isinstance(row.step, Step)
        assert row.next_states, (state, trigger)
        if row.step is Step.IGNORE:
            assert row.next_states == {state}
    assert set(FIRST_STATE) == set(Operation)


def test_check_refuses_a_transition_outside_the_table() -> None:
    assert check(S.SENDING_COUNT, "MISSION_REQUEST_INT", S.SENT_LAST) is S.SENT_LAST
    with pytest.raises(BadTransition):
        check(S.CLEARING, "MISSION_ACK", S.SENDING_ITEMS)


def _vehicle_says(client: MissionClient, msg: object, now: float = 0.0) -> list[object]:
    return list(client.handle(wire(msg, *VEH), now))


def _request(seq: int) -> object:
    return mav.MAVLink_mission_request_int_message(255, 190, seq, MISSION)


def _ack(result: int = mav.MAV_MISSION_ACCEPTED) -> object:
    return mav.MAVLink_mission_ack_message(255, 190, result, MISSION)


def test_upload_walks_count_items_last_done() -> None:
    client = MissionClient()
    client.start_upload(make_items(3), target_system=1, target_component=1, now_s=0.0)
    assert client.state(1, 1) is S.SENDING_COUNT
    _vehicle_says(client, _request(0))
    assert client.state(1, 1) is S.SENDING_ITEMS
    _vehicle_says(client, _request(1))
    _vehicle_says(client, _request(2))
    assert client.state(1, 1) is S.SENT_LAST
    _vehicle_says(client, _request(1))  # a late re-request: the last item has gone out once
    assert client.state(1, 1) is S.SENT_LAST
    events = _vehicle_says(client, _ack())
    assert [type(e) for e in events] == [UploadComplete]
    assert client.state(1, 1) is None


def test_verify_turns_the_upload_into_a_download_that_stays_an_upload() -> None:
    client = MissionClient()
    items = make_items(1)
    client.start_upload(items, target_system=1, target_component=1, now_s=0.0, verify=True)
    _vehicle_says(client, _request(0))
    _vehicle_says(client, _ack())
    assert client.state(1, 1) is S.REQUESTING_LIST
    _vehicle_says(client, mav.MAVLink_mission_count_message(255, 190, 2, MISSION))
    assert client.state(1, 1) is S.REQUESTING_ITEMS
    # the vehicle holds two items where one was sent: a conflict, reported for the upload
    _vehicle_says(client, items[0].to_message(255, 190))
    events = _vehicle_says(client, make_items(2)[1].to_message(255, 190))
    assert len(events) == 1
    assert isinstance(events[0], MissionTransferFailed)
    assert events[0].operation == "upload"


def test_an_early_accepted_is_suspect_until_a_request_or_silence() -> None:
    client = MissionClient()
    client.start_upload(make_items(3), target_system=1, target_component=1, now_s=0.0)
    _vehicle_says(client, _request(0))
    _vehicle_says(client, _ack())
    assert client.state(1, 1) is S.SUSPECT
    _vehicle_says(client, _request(1))  # a stale ACK after all: the vehicle goes on asking
    assert client.state(1, 1) is S.SENDING_ITEMS
    _vehicle_says(client, _ack())
    assert client.state(1, 1) is S.SUSPECT
    deadline = client.next_deadline()
    assert deadline is not None
    events = client.tick(deadline)
    assert len(events) == 1
    assert isinstance(events[0], MissionTransferFailed)
    assert isinstance(events[0].error, MissionConflict)
    assert client.state(1, 1) is None
