"""Tests of the message-interval service, alone and behind a CommandServer."""

from __future__ import annotations

import math

import pytest

from mavswarm.mavlink.command import (
    CommandAccepted,
    CommandClient,
    CommandDispatcher,
    CommandFinished,
    CommandReply,
    CommandServer,
)
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.intervals import (
    GET_MESSAGE_INTERVAL,
    REQUEST_MESSAGE,
    SET_MESSAGE_INTERVAL,
    InvalidInterval,
    MessageIntervals,
)

from .lossy import LinkConfig, make_pair, pump, wire

HB = mav.MAVLINK_MSG_ID_HEARTBEAT
ATT = mav.MAVLINK_MSG_ID_ATTITUDE
GPS = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
BAT = mav.MAVLINK_MSG_ID_BATTERY_STATUS
HOME = mav.MAVLINK_MSG_ID_HOME_POSITION
GCS = (255, 190)


def make() -> MessageIntervals:
    return MessageIntervals(
        {HB: 1_000_000, ATT: 100_000, GPS: -1}, supported=[HB, ATT, GPS, BAT, HOME]
    )


def run(mi: MessageIntervals, t0: float, t1: float, dt: float = 0.01) -> dict[int, list[float]]:
    sent: dict[int, list[float]] = {}
    n = round((t1 - t0) / dt)
    for k in range(n + 1):
        t = t0 + k * dt
        for m in mi.due(t):
            sent.setdefault(m, []).append(round(t, 3))
    return sent


def test_defaults_stream_at_their_rate() -> None:
    mi = make()
    assert mi.next_due_s() == -math.inf
    sent = run(mi, 0.0, 2.0)
    assert sent[HB] == [0.0, 1.0, 2.0]
    assert len(sent[ATT]) == 21
    assert GPS not in sent
    assert mi.interval_us(HB) == 1_000_000
    assert mi.interval_us(GPS) == -1
    assert mi.interval_us(BAT) == -1  # supported, off
    assert mi.interval_us(999) == 0  # not available
    assert mi.next_due_s() == pytest.approx(2.1)


def test_set_default_disable_and_unsupported() -> None:
    mi = make()
    run(mi, 0.0, 0.5)
    assert mi.set_interval_us(GPS, 200_000) == mav.MAV_RESULT_ACCEPTED
    assert mi.set_interval_us(ATT, -1) == mav.MAV_RESULT_ACCEPTED
    sent = run(mi, 0.51, 1.5)
    assert ATT not in sent
    assert len(sent[GPS]) == 5
    assert mi.set_interval_us(ATT, 0) == mav.MAV_RESULT_ACCEPTED  # back to the default
    assert mi.interval_us(ATT) == 100_000
    assert mi.set_interval_us(GPS, 0) == mav.MAV_RESULT_ACCEPTED  # default is off
    assert mi.interval_us(GPS) == -1
    assert mi.set_interval_us(999, 1000) == mav.MAV_RESULT_DENIED
    assert mi.set_interval_us(ATT, -5) == mav.MAV_RESULT_DENIED
    assert mi.streams() == {HB: 1_000_000, ATT: 100_000}


def test_no_burst_after_a_gap_and_min_interval() -> None:
    mi = MessageIntervals({ATT: 100_000}, min_interval_us=50_000)
    assert mi.due(0.0) == [ATT]
    assert mi.due(5.0) == [ATT]  # 50 intervals late: one message, not 50
    assert mi.due(5.05) == []
    assert mi.due(5.1) == [ATT]
    mi.set_interval_us(ATT, 1000)  # faster than the vehicle allows
    assert mi.interval_us(ATT) == 50_000


def test_invalid_defaults() -> None:
    with pytest.raises(InvalidInterval):
        MessageIntervals({HB: 0})
    with pytest.raises(InvalidInterval):
        MessageIntervals({70000: 1000})
    with pytest.raises(InvalidInterval):
        MessageIntervals({HB: 1.5})  # type: ignore[dict-item]


def cmd(command: int, *params: float, conf: int = 0):
    p = [*params, *[0.0] * (7 - len(params))]
    return wire(mav.MAVLink_command_long_message(1, 1, command, conf, *p), *GCS)


def test_behind_a_command_server() -> None:
    mi = make()
    calls: list[int] = []

    def other(req):
        calls.append(req.command)
        return CommandReply(mav.MAV_RESULT_ACCEPTED)

    s = CommandServer(mi.handler(other))
    s.handle(cmd(SET_MESSAGE_INTERVAL, BAT, 500_000), 0.0)
    s.handle(cmd(SET_MESSAGE_INTERVAL, BAT, math.nan), 0.0)
    s.handle(cmd(SET_MESSAGE_INTERVAL, 1e9, 1000), 0.0)
    s.handle(cmd(SET_MESSAGE_INTERVAL, 30.5, 1000), 0.0)
    s.handle(cmd(GET_MESSAGE_INTERVAL, BAT), 0.0)
    s.handle(cmd(REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_MESSAGE_INTERVAL, ATT), 0.0)
    s.handle(cmd(REQUEST_MESSAGE, HOME), 0.0)
    s.handle(cmd(REQUEST_MESSAGE, 999), 0.0)
    s.handle(cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    assert [a.result for a in s.drain()] == [
        mav.MAV_RESULT_ACCEPTED,
        mav.MAV_RESULT_DENIED,
        mav.MAV_RESULT_DENIED,
        mav.MAV_RESULT_DENIED,
        mav.MAV_RESULT_ACCEPTED,
        mav.MAV_RESULT_ACCEPTED,
        mav.MAV_RESULT_ACCEPTED,
        mav.MAV_RESULT_DENIED,
        mav.MAV_RESULT_ACCEPTED,
    ]
    assert calls == [mav.MAV_CMD_COMPONENT_ARM_DISARM]
    assert [(m.message_id, m.interval_us) for m in mi.drain()] == [(BAT, 500_000), (ATT, 100_000)]
    first = mi.due(0.0)
    assert first[0] == HOME  # the one-shot first
    assert set(first) == {HOME, HB, ATT, BAT}
    assert HOME not in mi.due(10.0)
    # without a fallback, other commands are unsupported
    s2 = CommandServer(make().handler())
    s2.handle(cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    assert s2.drain()[0].result == mav.MAV_RESULT_UNSUPPORTED


def test_install_into_a_dispatcher() -> None:
    mi = make()
    d = CommandDispatcher()
    mi.install(d)
    s = CommandServer(d)
    s.handle(cmd(SET_MESSAGE_INTERVAL, GPS, 250_000), 0.0)
    assert s.drain()[0].result == mav.MAV_RESULT_ACCEPTED
    assert mi.interval_us(GPS) == 250_000


@pytest.mark.parametrize("loss", [0.0, 0.3])
def test_set_interval_over_a_lossy_link(loss: float) -> None:
    mi = make()
    server = CommandServer(mi.handler())
    client = CommandClient()
    link, g, _v, clock = make_pair([client], [server], LinkConfig(loss=loss, dup=0.1, seed=4))
    client.send_long(SET_MESSAGE_INTERVAL, [GPS, 100_000], target_system=1, now_s=0.0)
    pump(link, clock)
    (done,) = [e for e in g.events if isinstance(e, CommandFinished)]
    if isinstance(done, CommandAccepted):
        assert mi.interval_us(GPS) == 100_000
    else:
        assert loss > 0
