"""Fuzz invariant of the LOG_* machines: arbitrary LOG_* messages (and any message of the
dialect) from any source, in any state, never make LogServer or LogClient raise, and what
they send always encodes; every LOG_DATA carries at most 90 bytes of its log, from its offset."""

from __future__ import annotations

from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.logs import CHUNK_BYTES, LogClient, LogClientConfig, LogServer

from .conftest import messages as any_message
from .lossy import wire
from .test_logs import FakeStore

U32 = st.sampled_from([0, 1, 89, 90, 91, 0xFFFF, 0x7FFFFFFF, 0xFFFFFFFF]) | st.integers(
    0, 0xFFFFFFFF
)
U16 = st.sampled_from([0, 1, 2, 3, 0xFFFF]) | st.integers(0, 0xFFFF)
TARGET = st.sampled_from([0, 1, 2, 255])
SOURCE = st.sampled_from([(255, 190), (1, 1), (0, 0), (2, 1)])
LOGS = [bytes(range(200)) * 3, b"x" * 90, b""]


def _log_message(draw: st.DrawFn) -> Any:
    kind = draw(st.integers(0, 5))
    t, c = draw(TARGET), draw(TARGET)
    if kind == 0:
        return mav.MAVLink_log_request_list_message(t, c, draw(U16), draw(U16))
    if kind == 1:
        return mav.MAVLink_log_request_data_message(t, c, draw(U16), draw(U32), draw(U32))
    if kind == 2:
        return mav.MAVLink_log_request_end_message(t, c)
    if kind == 3:
        return mav.MAVLink_log_erase_message(t, c)
    if kind == 4:
        return mav.MAVLink_log_entry_message(draw(U16), draw(U16), draw(U16), draw(U32), draw(U32))
    data = draw(st.lists(st.integers(0, 255), min_size=90, max_size=90))
    count = draw(st.integers(0, 255))
    return mav.MAVLink_log_data_message(draw(U16), draw(U32), count, data)


@st.composite
def log_messages(draw: st.DrawFn) -> Any:
    msg = _log_message(draw) if draw(st.booleans()) else draw(any_message)
    src = draw(SOURCE)
    return wire(msg, *src)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    autopilot=st.sampled_from([mav.MAV_AUTOPILOT_PX4, mav.MAV_AUTOPILOT_ARDUPILOTMEGA]),
    armed=st.booleans(),
    msgs=st.lists(log_messages(), max_size=15),
)
def test_log_machines_never_raise_and_stay_inside_the_log(
    autopilot: int, armed: bool, msgs: list[Any]
) -> None:
    store = FakeStore(1 if autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA else 0, LOGS)
    server = LogServer(store, autopilot=autopilot, armed=lambda: armed)
    client = LogClient(config=LogClientConfig(timeout_s=0.1, retries=1))
    client.start_download((1, 1), 0, 600, 0.0)
    packer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    now = 0.0
    for msg in msgs:
        now += 0.05
        server.handle(msg, now)
        client.handle(msg, now)
        server.tick(now)
        client.tick(now)
        for out in server.drain() + client.drain():
            out.pack(packer)  # encodable
            if out.get_type() == "LOG_DATA":
                assert out.count <= CHUNK_BYTES
                log = store.logs[out.id - store.first_id]
                # a request at or past the end gets one LOG_DATA with count 0 (both autopilots)
                assert out.count == 0 or out.ofs + out.count <= len(log)
                assert bytes(out.data[: out.count]) == log[out.ofs : out.ofs + out.count]
