"""The loop's safety behaviours against the SITL stub (a separate process) over loopback:
refusal without a 3D fix or with an EKF that never uses it (and the wait for one that
does), hand-back on a pilot's mode change, link loss."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path

import numpy as np
import pytest

from mavswarm.mavlink.client import ConnectionConfig, VehicleHandle, connect
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.onboard import planner as pl
from mavswarm.onboard.bus import LocalHub, open_bus
from mavswarm.onboard.fly import mission_for, upload_with_retries
from mavswarm.onboard.loop import (
    LocalFrame,
    LoopConfig,
    LoopEvent,
    LoopState,
    PreflightRefused,
    VehicleLoop,
)
from mavswarm.scenario import Scenario, load_scenario
from tests.mavswarm.onboard.stub_process import small_world, stub_process
from tests.sim.sim_helpers import free_udp_ports


async def _wait(pred: object, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not pred():  # type: ignore[operator]
        if time.monotonic() > end:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(0.05)


def _loop(
    h: VehicleHandle,
    bus: object,
    s: Scenario,
    cfg: LoopConfig | None = None,
    on_event: Callable[[LoopEvent], None] | None = None,
) -> VehicleLoop:
    cfg = cfg or LoopConfig()
    return VehicleLoop(
        h,
        bus,  # type: ignore[arg-type]
        cfg=cfg,
        world=pl.PlannerWorld.from_scenario(s, cfg.planner),
        frame=LocalFrame(s.home),
        on_event=on_event,
    )


async def test_refuses_without_a_3d_fix(tmp_path: Path) -> None:
    with stub_process(
        tmp_path, small_world(("ardupilot",)), speedup=2.0, extra=["--gps-fix-delay-s", "600"]
    ) as stub:
        s = load_scenario(stub.scenario_path)
        async with connect(stub.gcs_url) as conn:
            h = (await conn.wait_vehicles(1, timeout_s=10))[0]
            async with open_bus("local", swarm="t", sysid=1, hub=LocalHub()) as bus:
                loop = _loop(h, bus, s)
                with pytest.raises(PreflightRefused) as info:
                    await asyncio.wait_for(loop.run(), 30)
            assert info.value.reason == "no-fix"
            assert "3D fix" in str(info.value)
            assert loop.state is LoopState.REFUSED
            assert loop.sender.sent == 0
            assert not h.armed


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
async def test_refuses_while_the_autopilot_ekf_does_not_use_the_gps(
    tmp_path: Path, autopilot: str
) -> None:
    """A 3D fix, but the EKF's report has no absolute horizontal position (it never aligns
    here): refused after ekf_ready_wait_s, naming what the report lacks."""
    with stub_process(
        tmp_path, small_world((autopilot,)), speedup=2.0, extra=["--ekf-align-s", "600"]
    ) as stub:
        s = load_scenario(stub.scenario_path)
        async with connect(stub.gcs_url) as conn:
            h = (await conn.wait_vehicles(1, timeout_s=10))[0]
            async with open_bus("local", swarm="t", sysid=1, hub=LocalHub()) as bus:
                loop = _loop(h, bus, s, LoopConfig(ekf_ready_wait_s=2.0))
                with pytest.raises(PreflightRefused) as info:
                    await asyncio.wait_for(loop.run(), 30)
    assert info.value.reason == "estimator"
    report = "ESTIMATOR_STATUS" if autopilot == "px4" else "EKF_STATUS_REPORT"
    assert report in info.value.detail
    assert "no absolute horizontal position" in info.value.detail
    assert "constant-position mode" in info.value.detail
    assert loop.state is LoopState.REFUSED
    assert loop.sender.sent == 0
    assert not h.armed
    assert not loop.result.ekf_checked


async def _take_off(
    url: str, s: Scenario, cfg: LoopConfig
) -> tuple[VehicleLoop, list[tuple[float, str, str]]]:
    """Upload two PoI, run one loop until it leaves its pre-flight checks, then stop it: the
    loop (its state then) and its events (vehicle time, kind, text)."""
    events: list[tuple[float, str, str]] = []
    async with connect(url) as conn:
        h = (await conn.wait_vehicles(1, timeout_s=10))[0]
        await upload_with_retries(h, mission_for(s, [0, 1], h.autopilot))
        async with open_bus("local", swarm="t", sysid=1, hub=LocalHub()) as bus:
            loop = _loop(h, bus, s, cfg, lambda e: events.append((e.t_s, e.kind, e.text)))
            task = asyncio.create_task(loop.run())
            try:
                await _wait(
                    lambda: loop.state is not LoopState.CHECKING or task.done(), 30, "take-off"
                )
            finally:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
    return loop, events


_AIRBORNE = (LoopState.TAKING_OFF, LoopState.ENGAGING, LoopState.FLYING)


async def test_waits_for_the_ekf_to_use_the_gps_then_flies(tmp_path: Path) -> None:
    """The EKF aligns 8 s after the fix: the loop says it waits for it, then takes off."""
    with stub_process(
        tmp_path, small_world(("px4",)), speedup=2.0, extra=["--ekf-align-s", "8"]
    ) as stub:
        loop, events = await _take_off(
            stub.gcs_url, load_scenario(stub.scenario_path), LoopConfig()
        )
    assert loop.state in _AIRBORNE, (loop.state, events)
    assert loop.result.ekf_checked
    # it waited, and left its checks only once the EKF used the GPS (8 s)
    waited = [t for t, _, text in events if text.startswith("waiting for the")]
    took_off = [t for t, _, text in events if text.startswith("taking-off")]
    assert waited, events
    assert "no absolute horizontal position" in str(events)
    assert took_off, events
    assert took_off[0] >= 8.0 > waited[0], events


async def test_an_autopilot_without_ekf_reports_is_flown_on_its_fix_with_a_warning(
    tmp_path: Path,
) -> None:
    """A vehicle that sends neither EKF report (the relay drops them, also after the loop
    asks for them): the loop says its estimator is not checked, and flies."""
    with stub_process(tmp_path, small_world(("ardupilot",)), speedup=2.0) as stub:
        relay = await _Relay.start(stub.gcs_port)
        relay.drop = frozenset(
            {mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS}
        )
        try:
            loop, events = await _take_off(
                f"udpin:127.0.0.1:{relay.loop_port}",
                load_scenario(stub.scenario_path),
                LoopConfig(ekf_first_wait_s=2.0),
            )
        finally:
            relay.close()
    assert loop.state in _AIRBORNE, (loop.state, events)
    assert not loop.result.ekf_checked
    warning = (
        "no EKF_STATUS_REPORT in 2 s: the autopilot's estimator is not checked, only its GPS fix"
    )
    assert [text for _, kind, text in events if kind == "warning"] == [warning]


def test_the_relay_filter_drops_only_the_frames_asked_for() -> None:
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(link)
    ekf = mav.MAVLink_ekf_status_report_message(831, 0.1, 0.1, 0.1, 0.1, 0, 0).pack(link)
    drop = frozenset({mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT})
    assert _without(hb + ekf + hb, drop) == hb + hb
    assert _without(ekf, drop) == b""
    assert _without(hb + b"junk", drop) == hb + b"junk"


@contextlib.asynccontextmanager
async def _flying(
    tmp_path: Path, autopilot: str, *, relay: bool = False
) -> AsyncIterator[tuple[object, VehicleLoop, asyncio.Task[object], Scenario, _Relay | None]]:
    with stub_process(tmp_path, small_world((autopilot,)), speedup=2.0) as stub:
        s = load_scenario(stub.scenario_path)
        relay_obj: _Relay | None = None
        url = stub.gcs_url
        if relay:
            # the loop hears the stub through a relay the test can cut: stub -> relay -> loop
            relay_obj = await _Relay.start(stub.gcs_port)
            url = f"udpin:127.0.0.1:{relay_obj.loop_port}"
        async with connect(url) as conn:
            h = (await conn.wait_vehicles(1, timeout_s=10))[0]
            await upload_with_retries(h, mission_for(s, [0, 1, 2, 3], h.autopilot))
            async with open_bus("local", swarm="t", sysid=1, hub=LocalHub()) as bus:
                loop = _loop(h, bus, s)
                task: asyncio.Task[object] = asyncio.create_task(loop.run())
                await _wait(lambda: loop.result.ticks > 20 or task.done(), 40, "flying")
                assert loop.state is LoopState.FLYING, loop.result
                try:
                    yield stub, loop, task, s, relay_obj
                finally:
                    task.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await task
        if relay_obj is not None:
            relay_obj.close()


def _without(data: bytes, msgids: frozenset[int]) -> bytes:
    """The datagram's MAVLink frames less those of ``msgids`` (v1 and v2, signed or not)."""
    out, i = [], 0
    while i < len(data):
        stx = data[i]
        if stx == 0xFD and i + 10 <= len(data):
            n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
            msgid = int.from_bytes(data[i + 7 : i + 10], "little")
        elif stx == 0xFE and i + 6 <= len(data):
            n, msgid = 8 + data[i + 1], data[i + 5]
        else:  # not a frame start: keep the rest as it is
            out.append(data[i:])
            break
        if msgid not in msgids:
            out.append(data[i : i + n])
        i += n
    return b"".join(out)


class _Relay:
    """UDP relay stub <-> loop that can be cut (both directions dropped), or that drops the
    stub's messages of the ids in ``drop``."""

    def __init__(self) -> None:
        self.drop: frozenset[int] = frozenset()
        self.cut = False
        self.stub_addr: tuple[str, int] | None = None
        self.loop_port = 0
        self.a: asyncio.DatagramTransport | None = None  # faces the stub
        self.b: asyncio.DatagramTransport | None = None  # faces the loop

    @classmethod
    async def start(cls, stub_side_port: int) -> _Relay:
        r = cls()
        loop = asyncio.get_running_loop()
        (r.loop_port,) = free_udp_ports(1)

        class FromStub(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
                r.stub_addr = addr
                if r.drop:
                    data = _without(data, r.drop)
                if not r.cut and r.b is not None and data:
                    r.b.sendto(data, ("127.0.0.1", r.loop_port))

        class FromLoop(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
                if not r.cut and r.a is not None and r.stub_addr is not None:
                    r.a.sendto(data, r.stub_addr)

        r.a, _ = await loop.create_datagram_endpoint(
            FromStub, local_addr=("127.0.0.1", stub_side_port)
        )
        r.b, _ = await loop.create_datagram_endpoint(FromLoop, local_addr=("127.0.0.1", 0))
        return r

    def close(self) -> None:
        for t in (self.a, self.b):
            if t is not None:
                t.close()


async def test_a_pilot_mode_change_hands_control_back(tmp_path: Path) -> None:
    async with _flying(tmp_path, "ardupilot") as (stub, loop, task, _s, _r):
        pilot_cfg = ConnectionConfig(system_id=200)
        async with connect(stub.pilot_url(0), config=pilot_cfg) as pilot:  # type: ignore[attr-defined]
            p = (await pilot.wait_vehicles(1, timeout_s=10))[0]
            await p.set_mode("LOITER")
            res = await asyncio.wait_for(task, 20)
            sent = loop.sender.sent
            await asyncio.sleep(1.5)  # the loop must stay silent
            assert loop.sender.sent == sent
            assert p.mode == "LOITER"
    assert res.state is LoopState.HANDED_BACK  # type: ignore[attr-defined]
    assert "LOITER" in res.reason  # type: ignore[attr-defined]
    log = stub.stop()  # type: ignore[attr-defined]
    modes = log_modes(log, 1)
    assert modes[-1] == "LOITER", modes[-5:]


def log_modes(log: object, sysid: int) -> list[str]:
    from mavswarm.onboard.demo import StubLog

    assert isinstance(log, StubLog)
    return [e["value"] for e in log.events if e["kind"] == "mode" and e["system_id"] == sysid]


async def test_link_loss_stops_the_setpoints_and_the_vehicle_holds(tmp_path: Path) -> None:
    async with _flying(tmp_path, "px4", relay=True) as (stub, loop, task, _s, relay):
        assert relay is not None
        relay.cut = True
        t_cut = time.monotonic()
        res = await asyncio.wait_for(task, 30)
        assert res.state is LoopState.LINK_LOST  # type: ignore[attr-defined]
        assert loop.sender.stopped
        sent = loop.sender.sent
        await asyncio.sleep(2.0)
        assert loop.sender.sent == sent
        assert loop.sender.last_sent_wall_s < t_cut + 5.0
        await asyncio.sleep(2.0)  # COM_OF_LOSS_T (1 s vehicle time) has passed
    log = stub.stop()  # type: ignore[attr-defined]
    assert "AUTO.LOITER" in log_modes(log, 1)[-1:], log_modes(log, 1)
    # it holds: the last second of the log shows (almost) no motion
    truth = log.truth_ned_m[:, 0, :]
    last = truth[-10:]
    assert float(np.linalg.norm(last[-1] - last[0])) < 0.5
