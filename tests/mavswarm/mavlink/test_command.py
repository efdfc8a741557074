"""Tests of the command machines: unit cases and ground <-> vehicle over the lossy link."""

from __future__ import annotations

from collections import Counter

import pytest

from mavswarm.mavlink.command import (
    CommandAccepted,
    CommandBusy,
    CommandClient,
    CommandConfig,
    CommandDispatcher,
    CommandFinished,
    CommandHandled,
    CommandNotPending,
    CommandProgress,
    CommandReply,
    CommandRequest,
    CommandServer,
    InvalidCommand,
)
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import CommandFailed, ProtocolTimeout

from .lossy import LinkConfig, make_pair, pump, wire

GCS = (255, 190)
VEH = (1, 1)
ARM = mav.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = mav.MAV_CMD_NAV_TAKEOFF
CALIB = mav.MAV_CMD_PREFLIGHT_CALIBRATION


class Recorder:
    """A handler that records its calls and answers from a table (default ACCEPTED)."""

    def __init__(self, answers: dict[int, CommandReply] | None = None) -> None:
        self.calls: list[CommandRequest] = []
        self.answers = answers or {}

    def __call__(self, req: CommandRequest) -> CommandReply:
        self.calls.append(req)
        return self.answers.get(req.command, CommandReply(mav.MAV_RESULT_ACCEPTED))


def long_msg(command=ARM, p1=1.0, conf=0, target=(1, 1), src=GCS):
    m = mav.MAVLink_command_long_message(*target, command, conf, p1, 0, 0, 0, 0, 0, 0)
    return wire(m, *src)


def test_accepted_round_trip_and_ack_fields() -> None:
    h = Recorder()
    s = CommandServer(h)
    c = CommandClient()
    rid = c.send_long(ARM, [1.0], target_system=1, now_s=0.0)
    (sent,) = c.drain()
    assert (sent.get_type(), sent.confirmation, sent.param1, sent.param7) == (
        "COMMAND_LONG",
        0,
        1.0,
        0.0,
    )
    events = s.handle(wire(sent, *GCS), 0.01)
    assert len(events) == 1
    assert isinstance(events[0], CommandHandled)
    assert events[0].request.key == (255, 190, ARM)
    assert events[0].request.source == GCS  # as ParamChanged.source, MissionReplaced.source
    (ack,) = s.drain()
    assert (ack.command, ack.result, ack.target_system, ack.target_component) == (ARM, 0, *GCS)
    ground_events = c.handle(wire(ack, *VEH), 0.02)
    assert ground_events == [CommandAccepted(rid, ARM, 1, 1, mav.MAV_RESULT_ACCEPTED, 0)]
    assert isinstance(ground_events[0], CommandFinished)
    assert ground_events[0].accepted
    assert c.next_deadline() is None
    assert len(h.calls) == 1


def test_retries_increment_confirmation_then_time_out() -> None:
    c = CommandClient()
    rid = c.send_long(TAKEOFF, [0, 0, 0, 0, 0, 0, 10.0], target_system=3, now_s=0.0)
    confs = [m.confirmation for m in c.drain()]
    events = []
    while (d := c.next_deadline()) is not None:
        events += c.tick(d)
        confs += [m.confirmation for m in c.drain()]
    assert confs == [0, 1, 2, 3]
    assert len(events) == 1
    ev = events[0]
    assert isinstance(ev, CommandFinished)
    assert not isinstance(ev, CommandAccepted)
    assert (ev.request_id, ev.result) == (rid, None)
    assert isinstance(ev.error, ProtocolTimeout)
    assert ev.error.retries == 3


def test_command_int_retries_are_identical() -> None:
    c = CommandClient(config=CommandConfig(timeout_s=0.5, retries=2))
    c.send_int(
        mav.MAV_CMD_DO_REPOSITION,
        [-1, 1, 0, 0],
        x=407_000_000,
        y=-740_000_000,
        z=20.0,
        target_system=1,
        now_s=0.0,
    )
    sent = c.drain()
    while (d := c.next_deadline()) is not None:
        c.tick(d)
        sent += c.drain()
    assert len(sent) == 3
    assert {(m.x, m.y, m.z, m.frame) for m in sent} == {
        (407_000_000, -740_000_000, 20.0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    }


def test_failure_result_is_a_typed_error() -> None:
    s = CommandServer(Recorder({ARM: CommandReply(mav.MAV_RESULT_DENIED, result_param2=7)}))
    c = CommandClient()
    rid = c.send_long(ARM, [1], target_system=1, now_s=0.0)
    s.handle(wire(c.drain()[0], *GCS), 0.0)
    (ev,) = c.handle(wire(s.drain()[0], *VEH), 0.0)
    assert isinstance(ev, CommandFinished)
    assert not ev.accepted
    assert isinstance(ev.error, CommandFailed)
    assert (ev.error.result, ev.error.command, ev.error.result_param2) == (
        mav.MAV_RESULT_DENIED,
        ARM,
        7,
    )
    assert (ev.request_id, ev.result) == (rid, mav.MAV_RESULT_DENIED)


def test_server_answers_accepted_retries_without_rerunning() -> None:
    h = Recorder()
    s = CommandServer(h)
    s.handle(long_msg(conf=0), 0.0)
    s.handle(long_msg(conf=1), 0.9)  # the client's retry (our ack was lost)
    s.handle(long_msg(conf=2), 1.9)
    assert len(h.calls) == 1
    assert [a.result for a in s.drain()] == [mav.MAV_RESULT_ACCEPTED] * 3
    s.handle(long_msg(conf=0), 2.0)  # no retry marker: a new command, runs again (as autopilots)
    assert len(h.calls) == 2
    s.handle(long_msg(p1=0.0, conf=1), 3.1)  # different params: a different command
    assert len(h.calls) == 3
    s.handle(long_msg(p1=0.0, conf=2), 20.0)  # a retry long after the window: runs
    assert len(h.calls) == 4


def test_server_reruns_a_retry_of_a_refused_command() -> None:
    answers = [mav.MAV_RESULT_DENIED, mav.MAV_RESULT_ACCEPTED]

    def handler(req: CommandRequest) -> CommandReply:
        return CommandReply(answers.pop(0))

    s = CommandServer(handler)
    s.handle(long_msg(conf=0), 0.0)  # e.g. arming refused: no GPS fix yet
    s.handle(long_msg(conf=1), 0.2)  # retried once the fix is there: gets a fresh answer
    assert [a.result for a in s.drain()] == [mav.MAV_RESULT_DENIED, mav.MAV_RESULT_ACCEPTED]
    assert answers == []


def test_server_executes_repeated_command_int_and_nan_params() -> None:
    h = Recorder()
    s = CommandServer(h)
    m = mav.MAVLink_command_int_message(
        1, 1, 6, mav.MAV_CMD_DO_REPOSITION, 0, 0, float("nan"), 0, 0, float("nan"), 1, 2, 3.0
    )
    s.handle(wire(m, *GCS), 0.0)
    assert len(h.calls) == 1
    assert h.calls[0].is_int
    assert (h.calls[0].param5, h.calls[0].param6, h.calls[0].frame) == (1, 2, 6)
    s.handle(wire(m, *GCS), 1.0)  # COMMAND_INT has no retry marker: executed again
    assert len(h.calls) == 2


def test_targeting_rules() -> None:
    h = Recorder()
    s = CommandServer(h, system_id=2, component_id=1)
    s.handle(long_msg(target=(1, 1)), 0.0)
    s.handle(long_msg(target=(2, 5)), 0.0)
    assert h.calls == []
    assert s.drain() == []
    s.handle(long_msg(command=ARM, target=(2, 0)), 0.0)
    s.handle(long_msg(command=TAKEOFF, target=(0, 0)), 0.0)
    s.handle(long_msg(command=CALIB, target=(2, 1)), 0.0)
    assert [r.command for r in h.calls] == [ARM, TAKEOFF, CALIB]
    c = CommandClient()
    c.send_long(ARM, target_system=2, now_s=0.0)
    ack = mav.MAVLink_command_ack_message(ARM, 0, 0, 0, 255, 190)
    assert c.handle(wire(ack, 3, 1), 0.0) == []  # from another system
    ack_other = mav.MAVLink_command_ack_message(ARM, 0, 0, 0, 254, 190)
    assert c.handle(wire(ack_other, 2, 1), 0.0) == []  # for another GCS
    ack_zero = mav.MAVLink_command_ack_message(ARM, 0, 0, 0, 0, 0)
    assert len(c.handle(wire(ack_zero, 2, 1), 0.0)) == 1  # old autopilots: target 0


def test_long_running_command_reports_progress() -> None:
    h = Recorder({CALIB: CommandReply(mav.MAV_RESULT_IN_PROGRESS, progress=0)})
    s = CommandServer(h, progress_interval_s=1.0)
    c = CommandClient()
    rid = c.send_long(CALIB, [1], target_system=1, now_s=0.0)
    events = []
    s.handle(wire(c.drain()[0], *GCS), 0.0)
    for ack in s.drain():
        events += c.handle(wire(ack, *VEH), 0.01)
    assert events == [CommandProgress(rid, CALIB, 1, 1, 0)]
    assert c.next_deadline() == pytest.approx(3.01)
    (req,) = s.pending()
    # the server keeps the ground informed
    assert s.next_deadline() == pytest.approx(1.0)
    s.tick(1.0)
    assert [(a.result, a.progress) for a in s.drain()] == [(mav.MAV_RESULT_IN_PROGRESS, 0)]
    s.update(req, CommandReply(mav.MAV_RESULT_IN_PROGRESS, progress=40), 1.5)
    # a retry while in progress is answered with the progress, the handler is not re-run
    s.handle(long_msg(command=CALIB, conf=1), 1.6)
    # another calibration (different params) while this one runs is rejected
    s.handle(long_msg(command=CALIB, p1=2.0, conf=0), 1.7)
    acks = s.drain()
    assert [(a.result, a.progress) for a in acks] == [
        (mav.MAV_RESULT_IN_PROGRESS, 40),
        (mav.MAV_RESULT_IN_PROGRESS, 40),
        (mav.MAV_RESULT_TEMPORARILY_REJECTED, 0),
    ]
    assert len(h.calls) == 1
    events = c.handle(wire(acks[0], *VEH), 1.55)
    assert events == [CommandProgress(rid, CALIB, 1, 1, 40)]
    s.update(req, CommandReply(mav.MAV_RESULT_ACCEPTED), 2.0)
    assert s.pending() == []
    assert s.next_deadline() is None
    events = c.handle(wire(s.drain()[0], *VEH), 2.01)
    assert events == [CommandAccepted(rid, CALIB, 1, 1, 0, 0)]
    with pytest.raises(CommandNotPending):
        s.update(req, CommandReply(mav.MAV_RESULT_ACCEPTED), 3.0)


def test_in_progress_without_final_ack_times_out() -> None:
    c = CommandClient()
    c.send_long(CALIB, target_system=1, now_s=0.0)
    c.drain()
    ack = mav.MAVLink_command_ack_message(CALIB, mav.MAV_RESULT_IN_PROGRESS, 10, 0, 255, 190)
    c.handle(wire(ack, *VEH), 0.5)
    assert c.tick(3.4) == []
    assert c.drain() == []  # no retransmission after IN_PROGRESS (by default)
    (ev,) = c.tick(3.5)
    assert isinstance(ev, CommandFinished)
    assert isinstance(ev.error, ProtocolTimeout)


def test_misuse_raises_protocol_errors() -> None:
    c = CommandClient()
    c.send_long(ARM, target_system=1, now_s=0.0)
    with pytest.raises(CommandBusy):
        c.send_long(ARM, [0], target_system=1, now_s=0.0)
    c.send_long(ARM, target_system=2, now_s=0.0)  # another target is fine
    with pytest.raises(InvalidCommand):
        c.send_long(TAKEOFF, [0.0] * 8, target_system=1, now_s=0.0)
    with pytest.raises(InvalidCommand):
        c.send_int(TAKEOFF, x=2**31, target_system=1, now_s=0.0)
    with pytest.raises(InvalidCommand):
        c.send_long(70000, target_system=1, now_s=0.0)
    rid = c.send_long(TAKEOFF, target_system=1, now_s=0.0)
    assert c.cancel(rid)
    assert not c.cancel(rid)
    s = CommandServer(lambda req: CommandReply(300))
    with pytest.raises(InvalidCommand):
        s.handle(long_msg(), 0.0)


def test_dispatcher() -> None:
    d = CommandDispatcher()
    d.register(
        ARM, lambda req: CommandReply(mav.MAV_RESULT_ACCEPTED, result_param2=int(req.param1))
    )
    s = CommandServer(d)
    s.handle(long_msg(command=ARM, p1=1.0), 0.0)
    s.handle(long_msg(command=TAKEOFF), 0.0)
    assert [(a.command, a.result, a.result_param2) for a in s.drain()] == [
        (ARM, mav.MAV_RESULT_ACCEPTED, 1),
        (TAKEOFF, mav.MAV_RESULT_UNSUPPORTED, 0),
    ]


def finish_pending(server, link, clock) -> None:
    """Pump; whenever the vehicle has a long-running command, report 50 % then success."""
    g = link.a
    while True:
        pump(
            link,
            clock,
            until=lambda: (
                bool(server.pending()) or any(isinstance(e, CommandFinished) for e in g.events)
            ),
        )
        if not server.pending():
            if any(isinstance(e, CommandFinished) for e in g.events):
                pump(link, clock, until=lambda: bool(server.pending()))
                if not server.pending():
                    return
            else:
                return
        for req in server.pending():
            server.update(req, CommandReply(mav.MAV_RESULT_IN_PROGRESS, progress=50), clock[0])
            clock[0] += 0.5
            server.update(req, CommandReply(mav.MAV_RESULT_ACCEPTED), clock[0])


@pytest.mark.parametrize(
    "cfg",
    [
        pytest.param(LinkConfig(), id="clean"),
        pytest.param(LinkConfig(loss=0.10, dup=0.05, reorder=0.05, seed=11), id="loss10"),
        pytest.param(LinkConfig(loss=0.30, dup=0.10, reorder=0.10, seed=12), id="loss30"),
    ],
)
def test_pair_over_lossy_link(cfg: LinkConfig) -> None:
    """Each request ends in exactly one CommandFinished; retries never re-run an accepted or
    in-progress command (only a link-made copy of the unmarked first send may, as it would on
    ArduPilot or PX4); accepted means the handler ran."""
    h = Recorder({CALIB: CommandReply(mav.MAV_RESULT_IN_PROGRESS, progress=0)})
    server = CommandServer(h)
    client = CommandClient(config=CommandConfig(resend_in_progress=True))
    link, g, _v, clock = make_pair([client], [server], cfg)
    outcomes: dict[int, CommandFinished] = {}
    for i in range(60):
        command = CALIB if i % 5 == 0 else ARM
        g.events.clear()
        rid = client.send_long(command, [float(i)], target_system=1, now_s=clock[0])
        finish_pending(server, link, clock)
        finished = [e for e in g.events if isinstance(e, CommandFinished)]
        assert len(finished) == 1
        assert finished[0].request_id == rid
        outcomes[i] = finished[0]
        assert client.next_deadline() is None
    g.events.clear()
    finish_pending(server, link, clock)  # let stragglers arrive: they must not create events
    assert not any(isinstance(e, CommandFinished) for e in g.events)
    runs = Counter(int(r.param1) for r in h.calls)
    at_most = 2 if cfg.dup > 0 else 1
    assert max(runs.values()) <= at_most
    for i, ev in outcomes.items():
        if ev.accepted:
            assert 1 <= runs[i] <= at_most
        else:
            assert cfg.loss > 0
            assert isinstance(ev.error, ProtocolTimeout)
    if cfg.loss == 0:
        assert all(ev.accepted for ev in outcomes.values())
    else:
        assert sum(ev.accepted for ev in outcomes.values()) >= 40
