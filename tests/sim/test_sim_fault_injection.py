"""Fault injection (issue 13, item 1), both ways real SITL offers it and from the scenario:
PX4's SYS_FAILURE_EN + MAV_CMD_INJECT_FAILURE (MAVSDK's failure plugin and raw commands),
ArduPilot SITL's SIM_* parameters (pymavlink), link loss, and the scenario's timed fault list
at a speedup above 1. The flows that a user runs go against the stub process over loopback,
and its output must carry no traceback."""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from mavswarm.errors import InputError
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.scenario import parse_scenario
from sim.log import read_log
from sim.swarm import Swarm, SwarmConfig, specs_for
from tests.sim.stub_process import StubProcess, stub_process, wait_heartbeat
from tests.sim.test_sim_faults import command

T = 20.0  # wall-clock bound of each step
ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED


def scenario_doc(faults: list[dict[str, Any]], n: int = 2) -> dict[str, Any]:
    return {
        "dims": 3,
        "area": {"min": [-50, -50, 0], "max": [50, 50, 40]},
        "vehicles": [
            {"system_id": i + 1, "spawn": [3.0 * i, 0.0, 0.0], "autopilot": "px4"} for i in range(n)
        ],
        "pois": [],
        "faults": faults,
    }


def events_of(sw: Swarm, kind: str, system_id: int | None = None) -> list[dict[str, Any]]:
    """The log's events of ``kind`` so far (a sample collects the vehicles' latest)."""
    sw.log.sample()
    return [
        e
        for e in sw.log.events
        if e["kind"] == kind and (system_id is None or e["system_id"] == system_id)
    ]


# -- PX4: MAV_CMD_INJECT_FAILURE, driven through the swarm's node code -------------------------


def test_inject_failure_denied_without_sys_failure_en_and_unsupported_units() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(2, ["px4", "ardupilot"])))
    px4, _copter = sw.vehicles
    inject = mav.MAV_CMD_INJECT_FAILURE
    gps, off, ok = mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_OFF, mav.FAILURE_TYPE_OK
    assert px4.param("SYS_FAILURE_EN") == 0
    assert command(sw, 1, inject, gps, off, 0) == mav.MAV_RESULT_DENIED
    assert not px4.gps_failed
    assert px4.has_position
    assert command(sw, 2, inject, gps, off, 0) == mav.MAV_RESULT_UNSUPPORTED  # Copter 4.5
    px4.set_param("SYS_FAILURE_EN", 1)
    assert command(sw, 1, inject, mav.FAILURE_UNIT_SENSOR_GYRO, off, 0) == (
        mav.MAV_RESULT_UNSUPPORTED
    )
    assert command(sw, 1, inject, gps, mav.FAILURE_TYPE_STUCK, 0) == mav.MAV_RESULT_UNSUPPORTED
    assert command(sw, 1, inject, gps, off, 0) == mav.MAV_RESULT_ACCEPTED
    assert px4.gps_failed
    assert px4.gps_fix_type == mav.GPS_FIX_TYPE_NO_GPS
    assert command(sw, 1, inject, mav.FAILURE_UNIT_SENSOR_MAG, off, 0) == mav.MAV_RESULT_ACCEPTED
    sw.run_steps(120)
    msgs = sw.drain(0)
    kinds = {m.get_type() for m in msgs}
    assert "GLOBAL_POSITION_INT" not in kinds  # PX4: no global position without a GPS
    status = [m for m in msgs if m.get_type() == "SYS_STATUS"][-1]
    assert not status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_GPS
    assert not status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    assert status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    assert command(sw, 1, inject, gps, ok, 0) == mav.MAV_RESULT_ACCEPTED
    sw.run_steps(120)
    assert "GLOBAL_POSITION_INT" in {m.get_type() for m in sw.drain(0)}
    assert px4.gps_fix_type == mav.GPS_FIX_TYPE_3D_FIX


def _fly(sw: Swarm, sysid: int, alt_m: float = 10.0) -> None:
    i = sw.index_of(sysid)
    assert i is not None
    v = sw.vehicles[i]
    if v.is_ardupilot:
        assert v.try_mode(v.p.mode("GUIDED").custom_mode) == mav.MAV_RESULT_ACCEPTED
    assert v.arm() == mav.MAV_RESULT_ACCEPTED
    assert v.takeoff(alt_m) == mav.MAV_RESULT_ACCEPTED
    sw.run_steps(1500)
    assert v.alt_rel_m == pytest.approx(alt_m, abs=0.5)


def test_px4_motor_and_battery_failures_and_their_failsafes() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(2, "px4"), params={"COM_LOW_BAT_ACT": 3}))
    for sysid in (1, 2):
        sw.vehicles[sysid - 1].set_param("SYS_FAILURE_EN", 1)
        _fly(sw, sysid)
    inject = mav.MAV_CMD_INJECT_FAILURE
    off = mav.FAILURE_TYPE_OFF
    assert command(sw, 1, inject, mav.FAILURE_UNIT_SYSTEM_MOTOR, off, 7) == (
        mav.MAV_RESULT_UNSUPPORTED  # a quad has motors 1..4 (0: all)
    )
    assert command(sw, 1, inject, mav.FAILURE_UNIT_SYSTEM_MOTOR, off, 2) == mav.MAV_RESULT_ACCEPTED
    assert command(sw, 2, inject, mav.FAILURE_UNIT_SYSTEM_BATTERY, off, 0) == (
        mav.MAV_RESULT_ACCEPTED
    )
    sw.run_steps(400)
    v1, v2 = sw.vehicles
    assert v1.crashed
    assert not v1.armed
    assert v1.on_ground
    crash = events_of(sw, "crash", 1)
    assert len(crash) == 1
    assert float(crash[0]["value"].split()[0]) > 10.0
    assert v2.mode.name == "AUTO.LAND"  # emergency level: COM_LOW_BAT_ACT 3 lands
    assert sw.battery(v2)[2] == 0.0
    texts = [e["value"] for e in events_of(sw, "text", 2)]
    assert "Failsafe activated: emergency battery level, Land" in texts


# -- ArduCopter: SIM_* parameters --------------------------------------------------------------


def test_arducopter_sim_params_and_battery_failsafe() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(2, "ardupilot"), params={"BATT_FS_LOW_ACT": 2}))
    v1, v2 = sw.vehicles
    assert v1.param("SIM_GPS_DISABLE") == 0
    assert v1.param("SIM_BATT_VOLTAGE") == 12.6
    assert v1.param("FS_EKF_ACTION") == 1
    assert v1.param("BATT_LOW_TIMER") == 10
    assert sw.battery(v1)[0] == pytest.approx(12.6, abs=0.05)  # 3S at full charge, idle
    assert not v1.set_param("SIM_ENGINE_MUL", 1.5)  # outside 0..1
    _fly(sw, 1)
    _fly(sw, 2)
    assert v2.set_param("SIM_BATT_VOLTAGE", 10.0)  # below BATT_LOW_VOLT (10.5 V)
    sw.run_steps(500)  # 5 s: BATT_LOW_TIMER is 10 s
    assert v2.mode.name == "GUIDED"
    sw.run_steps(600)
    assert v2.mode.name == "RTL"  # BATT_FS_LOW_ACT 2
    assert any(
        t.startswith("Battery 1 is low") for t in (e["value"] for e in events_of(sw, "text", 2))
    )
    # a weak motor (above half thrust) keeps flying; SIM_ENGINE_MUL 0 brings it down
    assert v1.set_param("SIM_ENGINE_FAIL", 0b0100)
    assert v1.set_param("SIM_ENGINE_MUL", 0.8)
    sw.run_steps(100)
    assert v1.armed
    assert v1.alt_rel_m > 9.0
    assert v1.set_param("SIM_ENGINE_MUL", 0.0)
    sw.run_steps(300)
    assert v1.crashed
    assert not v1.armed
    assert "Crash: Disarming" in [e["value"] for e in events_of(sw, "text", 1)]


# -- link loss and the timed fault list, through the swarm ---------------------------------------


def test_link_loss_silences_the_vehicle_both_ways_for_its_duration() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(2, "px4")))
    sw.run_steps(100)
    sw.drain(0)
    sw.inject(1, "link_loss", 2.0)
    sw.run_steps(150)
    assert sw.drain(0) == []  # nothing goes out
    assert sw.drain(1) != []  # the other vehicle is not affected
    assert command_or_none(sw, 1) is None  # nothing comes in
    sw.run_steps(60)
    assert {m.get_type() for m in sw.drain(0)} >= {"HEARTBEAT"}
    assert command_or_none(sw, 1) == mav.MAV_RESULT_ACCEPTED


def command_or_none(sw: Swarm, sysid: int) -> int | None:
    try:
        return command(sw, sysid, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HEARTBEAT)
    except (AssertionError, IndexError):
        return None


def test_scenario_fault_list_applies_at_its_simulated_times() -> None:
    sc = parse_scenario(
        scenario_doc(
            [
                {"t_s": 1.5, "vehicle": 2, "fault": "gps_off", "duration_s": 2.0},
                {"t_s": 2.0, "vehicle": 1, "fault": "baro_off"},
            ]
        )
    )
    sw = Swarm(SwarmConfig(vehicles=specs_for(2, "px4"), speedup=10.0), sc)
    sw.run_steps(140)
    assert sw.vehicles[1].has_position
    sw.run_steps(20)
    assert sw.vehicles[1].gps_failed
    assert not sw.vehicles[0].sensors_failed
    sw.run_steps(300)
    assert not sw.vehicles[1].gps_failed
    assert sw.vehicles[0].sensors_failed
    faults = [(e["t_s"], e["system_id"], e["value"]) for e in events_of(sw, "fault")]
    assert faults == [(1.5, 2, "gps_off"), (2.0, 1, "baro_off"), (3.5, 2, "gps_ok")]


@pytest.mark.parametrize(
    ("entry", "field", "words"),
    [
        ({"t_s": 1, "vehicle": 1, "fault": "gps_of"}, "faults[0].fault", "unknown fault"),
        ({"t_s": -1, "vehicle": 1, "fault": "gps_off"}, "faults[0].t_s", ">= 0"),
        ({"t_s": 1, "vehicle": 9, "fault": "gps_off"}, "faults[0].vehicle", "system id"),
        ({"t_s": 1, "vehicle": 1, "fault": "link_loss"}, "faults[0].duration_s", "duration"),
        ({"t_s": 1, "vehicle": 1, "fault": "gps_off", "x": 1}, "faults[0]", "unknown field"),
        ({"vehicle": 1, "fault": "gps_off"}, "faults[0].t_s", "missing"),
    ],
)
def test_bad_fault_entries_give_one_line_errors(
    entry: dict[str, Any], field: str, words: str
) -> None:
    with pytest.raises(InputError) as err:
        parse_scenario(scenario_doc([entry]), source="missions/x.json")
    text = str(err.value)
    assert text.startswith(f"missions/x.json: {field}: "), text
    assert words in text
    assert "\n" not in text


# -- over loopback, against the stub process ------------------------------------------------------


def _finished_cleanly(stub: StubProcess) -> None:
    stub.stop()
    assert stub.returncode == 0, stub.output
    assert "Traceback" not in stub.output
    assert stub.summary["faults"] == 0, stub.stderr


mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.failure import FailureAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.failure import FailureError, FailureType, FailureUnit  # noqa: E402
from mavsdk.plugins.telemetry import FixType  # noqa: E402


async def _fix_type(tel: TelemetryAsync, want: Any) -> None:
    async def wait() -> None:
        async for info in tel.subscribe_gps_info():
            if info.fix_type == want:
                return

    await asyncio.wait_for(wait(), T)


async def _mavsdk_gps_failure(port: int) -> None:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=T)
        tel, param, failure = TelemetryAsync(system), ParamAsync(system), FailureAsync(system)
        await _fix_type(tel, FixType.FIX_3D)
        with pytest.raises(FailureError):  # SYS_FAILURE_EN is 0: disabled
            await asyncio.wait_for(failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0), T)
        await asyncio.wait_for(param.set_param_int("SYS_FAILURE_EN", 1), T)
        assert await asyncio.wait_for(param.get_param_int("SYS_FAILURE_EN"), T) == 1
        failure = FailureAsync(system)  # MAVSDK reads SYS_FAILURE_EN when the plugin starts
        await asyncio.wait_for(failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0), T)
        await _fix_type(tel, FixType.NO_GPS)

        async def health_lost() -> None:
            async for h in tel.subscribe_health():
                if not h.is_global_position_ok:
                    return

        await asyncio.wait_for(health_lost(), T)
        await asyncio.wait_for(failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0), T)
        await _fix_type(tel, FixType.FIX_3D)


def test_mavsdk_failure_plugin_gps_off_and_ok_on_px4() -> None:
    with stub_process("--autopilot", "px4", vehicles=1, speedup=5) as stub:
        asyncio.run(_mavsdk_gps_failure(stub.gcs_port))
        _finished_cleanly(stub)


def _param_set(m: Any, name: str, value: float, param_type: int) -> None:
    m.mav.param_set_send(m.target_system, 1, name.encode(), value, param_type)
    end = time.monotonic() + 5
    while time.monotonic() < end:
        pv = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if pv is not None and pv.param_id == name:
            assert pv.param_value == pytest.approx(value)
            return
    raise AssertionError(f"no PARAM_VALUE for {name}")


def _take_off(m: Any, alt_m: float) -> None:
    m.set_mode("GUIDED")
    m.arducopter_arm()
    m.motors_armed_wait()
    m.mav.command_long_send(
        m.target_system, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, alt_m
    )
    end = time.monotonic() + T
    while time.monotonic() < end:
        pos = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5)
        if pos is not None and pos.relative_alt > (alt_m - 0.5) * 1000:
            return
    raise AssertionError("takeoff did not reach its altitude")


def _wait(m: Any, kind: str, pred: Any, what: str) -> Any:
    end = time.monotonic() + T
    while time.monotonic() < end:
        msg = m.recv_match(type=kind, blocking=True, timeout=0.5)
        if msg is not None and msg.get_srcComponent() == 1 and pred(msg):
            return msg
    raise AssertionError(f"timed out waiting for {what}")


def test_pymavlink_arducopter_sim_gps_disable_and_engine_fail(tmp_path: Path) -> None:
    log = tmp_path / "run.npz"
    with stub_process("--autopilot", "ardupilot", "--log", str(log), vehicles=2) as stub:
        gps, motor = stub.client(1), stub.client(2)
        for m, sysid in ((gps, 1), (motor, 2)):
            wait_heartbeat(m)
            m.target_system, m.target_component = sysid, 1
            _take_off(m, 8.0)
        # GPS 1 off: no fix, then the EKF failsafe lands (FS_EKF_ACTION 1)
        _param_set(gps, "SIM_GPS_DISABLE", 1, mav.MAV_PARAM_TYPE_INT8)
        _wait(gps, "GPS_RAW_INT", lambda g: g.fix_type == 0, "fix type 0")
        _wait(gps, "HEARTBEAT", lambda h: h.custom_mode == 9, "LAND (9)")
        # motor 1 fails: the quad falls, crashes and disarms
        _param_set(motor, "SIM_ENGINE_MUL", 0.0, mav.MAV_PARAM_TYPE_REAL32)
        _param_set(motor, "SIM_ENGINE_FAIL", 1, mav.MAV_PARAM_TYPE_INT32)
        _wait(motor, "STATUSTEXT", lambda t: t.text == "Crash: Disarming", "the crash text")
        _wait(motor, "HEARTBEAT", lambda h: not h.base_mode & ARMED, "disarmed after the crash")
        _finished_cleanly(stub)
    assert stub.summary["crashed_vehicles"] == [2]
    crashes = read_log(log).events_of("crash")
    assert [e["system_id"] for e in crashes] == [2]


def test_scenario_faults_at_speedup_in_the_stub_process(tmp_path: Path) -> None:
    path = tmp_path / "faults.json"
    doc = scenario_doc(
        [
            {"t_s": 2.0, "vehicle": 2, "fault": "gps_off"},
            {"t_s": 3.0, "vehicle": 1, "fault": "link_loss", "duration_s": 2.0},
        ]
    )
    path.write_text(json.dumps(doc), encoding="utf-8")
    log = tmp_path / "run.npz"
    args = ("--scenario", str(path), "--duration", "6", "--log", str(log))
    with stub_process(*args, vehicles=2, speedup=8) as stub:
        stub.proc.wait(timeout=T)
        _finished_cleanly(stub)
    faults = [(e["t_s"], e["system_id"], e["value"]) for e in read_log(log).events_of("fault")]
    assert faults == [(2.0, 2, "gps_off"), (3.0, 1, "link_loss 2 s")]
    assert stub.summary["injected_faults"] == 2
    assert stub.summary["crashed_vehicles"] == []
