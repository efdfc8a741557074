"""Calibration against the stub with real peers: MAVSDK's calibration plugin runs gyro,
accelerometer, magnetometer and level-horizon calibrations to completion on PX4 (its streams
parse the stub's ``[cal]`` texts); on ArduCopter the core's command client gets the late gyro
ACK, the barometer texts and ACK, and walks the accelerometer dialogue
(MAV_CMD_ACCELCAL_VEHICLE_POS); both refuse when armed, each in its own way."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from typing import Any

import pytest

from mavswarm.mavlink.client import Connection, connect
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import CommandFailed
from tests.sim.sim_helpers import RunningSim, running_sim, wait_until

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.calibration import CalibrationAsync  # noqa: E402
from mavsdk.plugins.calibration import CalibrationResult  # noqa: E402

T = 30.0
CAL = mav.MAV_CMD_PREFLIGHT_CALIBRATION


async def run_stream(gen: AsyncIterator[tuple[Any, Any]]) -> list[tuple[Any, Any]]:
    out = []
    async for item in gen:
        out.append(item)
    return out


async def test_mavsdk_calibrations_complete_on_px4() -> None:
    async with running_sim(1, "px4", speedup=10.0) as sim:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{sim.gcs_port}")
            system = await m.first_autopilot(timeout_s=T)
            cal = CalibrationAsync(system)
            for name, start in (
                ("gyro", cal.calibrate_gyro),
                ("accel", cal.calibrate_accelerometer),
                ("mag", cal.calibrate_magnetometer),
                ("level", cal.calibrate_level_horizon),
            ):
                steps = await asyncio.wait_for(run_stream(start()), T)
                results = [r for r, _ in steps]
                assert results[-1] == CalibrationResult.SUCCESS, name
                assert all(r == CalibrationResult.NEXT for r in results[:-1]), name
                progress = [d.progress for _, d in steps if d.has_progress]
                assert progress, name
                assert progress == sorted(progress), name
                texts = [d.status_text for _, d in steps if d.has_status_text]
                if name in ("accel", "mag"):  # the six sides, detected one after the other
                    for side in ("back", "front", "left", "right", "up", "down"):
                        assert f"{side} orientation detected" in texts, (name, side)
                    assert "pending: back front left right up down" in texts
                assert sim.swarm.nodes[0].calibration.running == ""


@contextlib.asynccontextmanager
async def ground(sim: RunningSim) -> AsyncIterator[tuple[Connection, list[str]]]:
    async with connect(f"udpin:127.0.0.1:{sim.gcs_port}") as conn:
        await conn.wait_vehicles(1, timeout_s=T)
        texts: list[str] = []

        async def collect() -> None:
            async for msg in conn.messages("STATUSTEXT", sysid=1):
                texts.append(msg.text)

        task = asyncio.create_task(collect())
        try:
            yield conn, texts
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task


async def test_ardupilot_gyro_baro_level_and_refusals() -> None:
    async with running_sim(1, "ardupilot", speedup=5.0) as sim, ground(sim) as (conn, texts):
        clock = sim.swarm.clock
        sent_s = clock.now_s
        ack = await conn.command_long(CAL, [1, 0, 0, 0, 0, 0, 0], target_system=1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        assert clock.now_s - sent_s >= 1.0  # calibrate_gyros() blocks before the ACK
        ack = await conn.command_long(CAL, [0, 0, 1, 0, 0, 0, 0], target_system=1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        ack = await conn.command_long(CAL, [0, 0, 0, 0, 2, 0, 0], target_system=1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        with pytest.raises(CommandFailed) as unsupported:  # the compass: DO_START_MAG_CAL
            await conn.command_long(CAL, [0, 1, 0, 0, 0, 0, 0], target_system=1)
        assert unsupported.value.result == mav.MAV_RESULT_UNSUPPORTED
        await wait_until(lambda: "Trim OK: roll=0.00 pitch=0.00 yaw=0.00" in texts, T, "trim")
        i = texts.index("Updating barometer calibration")
        assert texts[i + 1] == "Barometer calibration complete"
        (v,) = conn.vehicles()
        await v.arm()
        with pytest.raises(CommandFailed) as refused:
            await conn.command_long(CAL, [1, 0, 0, 0, 0, 0, 0], target_system=1)
        assert refused.value.result == mav.MAV_RESULT_FAILED
        await wait_until(lambda: "Disarm to allow calibration" in texts, T, "refusal text")


async def test_px4_refuses_when_armed_and_cancels() -> None:
    async with running_sim(1, "px4", speedup=5.0) as sim, ground(sim) as (conn, texts):
        ack = await conn.command_long(CAL, [0, 0, 0, 0, 1, 0, 0], target_system=1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        with pytest.raises(CommandFailed) as busy:
            await conn.command_long(CAL, [1, 0, 0, 0, 0, 0, 0], target_system=1)
        assert busy.value.result == mav.MAV_RESULT_TEMPORARILY_REJECTED
        ack = await conn.command_long(CAL, [0] * 7, target_system=1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        await wait_until(lambda: "[cal] calibration cancelled" in texts, T, "cancel")
        assert "[cal] calibration done: accel" not in texts
        (v,) = conn.vehicles()
        await v.arm()
        with pytest.raises(CommandFailed) as refused:
            await conn.command_long(CAL, [1, 0, 0, 0, 0, 0, 0], target_system=1)
        assert refused.value.result == mav.MAV_RESULT_TEMPORARILY_REJECTED


async def test_ardupilot_accel_calibration_dialogue() -> None:
    async with running_sim(1, "ardupilot", speedup=5.0) as sim, ground(sim) as (conn, texts):
        positions: list[int] = []

        async def station() -> None:
            """Answer each ACCELCAL_VEHICLE_POS request as QGroundControl does: the first
            with a COMMAND_ACK (older stations), the others with the command itself."""
            async for msg in conn.messages("COMMAND_LONG", sysid=1):
                if msg.command != mav.MAV_CMD_ACCELCAL_VEHICLE_POS:
                    continue
                pos = int(msg.param1)
                positions.append(pos)
                if pos == mav.ACCELCAL_VEHICLE_POS_SUCCESS:
                    return
                if pos == 1:
                    conn.node.send(mav.MAVLink_command_ack_message(0, 0))
                    continue
                if pos == 3:  # a wrong position first: FAILED, the vehicle waits on
                    with pytest.raises(CommandFailed):
                        await conn.command_long(
                            mav.MAV_CMD_ACCELCAL_VEHICLE_POS, [4], target_system=1
                        )
                ack = await conn.command_long(
                    mav.MAV_CMD_ACCELCAL_VEHICLE_POS, [pos], target_system=1
                )
                assert ack.result == mav.MAV_RESULT_ACCEPTED

        task = asyncio.create_task(station())
        ack = await conn.command_long(CAL, [0, 0, 0, 0, 1, 0, 0], target_system=1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        await asyncio.wait_for(task, T)
        assert positions == [1, 2, 3, 4, 5, 6, mav.ACCELCAL_VEHICLE_POS_SUCCESS]
        await wait_until(lambda: "Calibration successful" in texts, T, "success text")
        prompts = [t for t in texts if t.startswith("Place vehicle")]
        assert prompts == [
            "Place vehicle level and press any key.",
            "Place vehicle on its LEFT side and press any key.",
            "Place vehicle on its RIGHT side and press any key.",
            "Place vehicle nose DOWN and press any key.",
            "Place vehicle nose UP and press any key.",
            "Place vehicle on its BACK and press any key.",
        ]


async def test_ardupilot_compass_calibration_progress_report_accept() -> None:
    async with running_sim(1, "ardupilot", speedup=10.0) as sim, ground(sim) as (conn, texts):
        progress: list[tuple[int, int]] = []
        reports: list[object] = []

        async def listen() -> None:
            async for msg in conn.messages("MAG_CAL_PROGRESS", "MAG_CAL_REPORT", sysid=1):
                if msg.get_type() == "MAG_CAL_PROGRESS":
                    progress.append((msg.cal_status, msg.completion_pct))
                else:
                    reports.append(msg)

        task = asyncio.create_task(listen())
        try:
            start = mav.MAV_CMD_DO_START_MAG_CAL
            ack = await conn.command_long(start, [0, 0, 0, 0, 0, 0, 0], target_system=1)
            assert ack.result == mav.MAV_RESULT_ACCEPTED
            await wait_until(lambda: bool(reports), T, "MAG_CAL_REPORT")
            statuses = [s for s, _ in progress]
            assert statuses[0] == mav.MAG_CAL_RUNNING_STEP_ONE
            assert mav.MAG_CAL_RUNNING_STEP_TWO in statuses
            assert statuses == sorted(statuses)
            pcts = [pct for _, pct in progress]
            assert pcts == sorted(pcts)
            assert pcts[-1] < 100
            report = reports[0]
            assert report.cal_status == mav.MAG_CAL_SUCCESS  # type: ignore[attr-defined]
            assert report.autosaved == 0  # type: ignore[attr-defined]
            accept = mav.MAV_CMD_DO_ACCEPT_MAG_CAL
            ack = await conn.command_long(accept, [0, 0, 0, 0, 0, 0, 0], target_system=1)
            assert ack.result == mav.MAV_RESULT_ACCEPTED
            assert sim.swarm.nodes[0].calibration.compass.saved
            (v,) = conn.vehicles()
            await v.arm()
            with pytest.raises(CommandFailed):
                await conn.command_long(start, [0, 0, 1, 0, 0, 0, 0], target_system=1)
            await wait_until(
                lambda: "Disarm to allow compass calibration" in texts, T, "refusal text"
            )
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
