"""Personality encodings (HEARTBEAT fields, mode numbers, DO_SET_MODE decoding, parameters,
AUTOPILOT_VERSION), cross-checked against pymavlink's and the core's mode tables, and the
scenario / log / telemetry plumbing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from mavswarm.errors import InputError
from mavswarm.mavlink import dialect
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.scenario import load_scenario
from sim import telemetry as tm
from sim.log import read_log
from sim.personality import ARDUCOPTER, PX4, Behaviour
from sim.swarm import Swarm, SwarmConfig, config_from_scenario, specs_for

ROOT = Path(__file__).resolve().parents[2]


def test_arducopter_mode_numbers_match_pymavlink_and_the_core() -> None:
    for m in ARDUCOPTER.modes:
        assert mavutil.mode_mapping_acm[m.custom_mode] == m.name
        assert dialect.custom_mode_for(mav.MAV_AUTOPILOT_ARDUPILOTMEGA, m.name) == m.custom_mode
    required = {
        "STABILIZE": 0,
        "AUTO": 3,
        "GUIDED": 4,
        "LOITER": 5,
        "RTL": 6,
        "LAND": 9,
        "BRAKE": 17,
    }
    assert {n: ARDUCOPTER.mode(n).custom_mode for n in required} == required


def test_arducopter_base_mode_bits_as_arducopter_sets_them() -> None:
    f = mav
    always = (
        f.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | f.MAV_MODE_FLAG_STABILIZE_ENABLED
        | f.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    )
    assert ARDUCOPTER.base_mode(ARDUCOPTER.mode("STABILIZE"), False) == always
    assert ARDUCOPTER.base_mode(ARDUCOPTER.mode("LAND"), False) == always
    for name in ("GUIDED", "AUTO", "LOITER", "RTL", "BRAKE"):
        bits = ARDUCOPTER.base_mode(ARDUCOPTER.mode(name), True)
        assert bits == always | f.MAV_MODE_FLAG_GUIDED_ENABLED | f.MAV_MODE_FLAG_SAFETY_ARMED
        assert not bits & f.MAV_MODE_FLAG_AUTO_ENABLED  # ArduCopter never sets it


def test_px4_custom_mode_encoding_matches_pymavlink_and_the_core() -> None:
    names = {
        "AUTO.LOITER": "LOITER",
        "AUTO.MISSION": "MISSION",
        "AUTO.RTL": "RTL",
        "AUTO.LAND": "LAND",
        "AUTO.TAKEOFF": "TAKEOFF",
        "OFFBOARD": "OFFBOARD",
        "POSCTL": "POSCTL",
        "ALTCTL": "ALTCTL",
        "MANUAL": "MANUAL",
        "STABILIZED": "STABILIZED",
        "AUTO.FOLLOW_TARGET": "FOLLOWME",
    }
    # pymavlink's px4_map has no Orbit: POSCTL (3) with sub mode ORBIT (1), and the base_mode
    # get_mavlink_navigation_mode() gives NAVIGATION_STATE_ORBIT (MANUAL_INPUT | STABILIZE |
    # GUIDED, no AUTO)
    px4_map = {**mavutil.px4_map, "ORBIT": (89, 3, 1)}
    names["ORBIT"] = "ORBIT"
    for m in PX4.modes:
        base, main, sub = px4_map[names[m.name]]
        assert m.custom_mode == (main << 16) | (sub << 24)
        assert dialect.mode_name(mav.MAV_AUTOPILOT_PX4, m.custom_mode) == m.name
        assert dialect.custom_mode_for(mav.MAV_AUTOPILOT_PX4, m.name) == m.custom_mode
        bits = PX4.base_mode(m, False)
        if m.behaviour in (Behaviour.MANUAL, Behaviour.ORBIT):
            assert bits & base == base  # PX4 adds GUIDED_ENABLED in POSCTL
        else:
            assert bits == base == 29  # CUSTOM | AUTO | GUIDED | STABILIZE
    assert PX4.base_mode(PX4.mode("ORBIT"), False) == 89
    assert PX4.mode("AUTO.MISSION").custom_mode == 0x04040000
    # DO_SET_MODE: param2 main, param3 sub; SET_MODE carries the packed value
    assert PX4.requested_mode(1, 4, 4) == 0x04040000
    assert PX4.requested_mode(1, 0x04030000, float("nan")) == 0x04030000
    assert PX4.requested_mode(0, 4, 4) is None  # custom mode flag missing
    assert ARDUCOPTER.requested_mode(1, 4, 0) == 4


def test_heartbeat_autopilot_version_and_params_per_personality() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(2, ["ardupilot", "px4"])))
    ap, px = sw.vehicles
    hb = tm.heartbeat(ap)
    assert (hb.type, hb.autopilot, hb.custom_mode) == (
        mav.MAV_TYPE_QUADROTOR,
        mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        0,
    )
    assert hb.system_status == mav.MAV_STATE_STANDBY
    hb = tm.heartbeat(px)
    assert (hb.autopilot, hb.custom_mode) == (mav.MAV_AUTOPILOT_PX4, 0x03040000)
    for v in (ap, px):
        caps = tm.autopilot_version(v).capabilities
        for bit in (
            mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
            mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
            mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
            mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        ):
            assert caps & bit
        assert not caps & mav.MAV_PROTOCOL_CAPABILITY_FTP  # not served: not claimed
    assert tm.autopilot_version(ap).capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert tm.autopilot_version(px).capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert sw.nodes[0].params.get("GUID_TIMEOUT").value == pytest.approx(3.0)
    assert sw.nodes[1].params.get("COM_OF_LOSS_T").value == pytest.approx(1.0)
    assert sw.nodes[1].params.get("MAV_SYS_ID").value == 2
    assert sw.nodes[0].params.encoding == "cast"
    assert sw.nodes[1].params.encoding == "bytewise"


def test_param_set_changes_the_vehicle_limits() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, "ardupilot")))
    i = 0
    src = mav.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 300.0, mav.MAV_PARAM_TYPE_REAL32)
    src._header = mav.MAVLink_header(src.id, 0, 0, 0, 0, 255, 190)
    sw.handle(i, src)
    values = [m for m in sw.drain(i) if m.get_type() == "PARAM_VALUE"]
    assert values[-1].param_value == pytest.approx(300.0)
    assert sw.limits.speed_xy_m_s[0] == pytest.approx(3.0)


def test_scenario_files_load_into_a_swarm(tmp_path: Path) -> None:
    for name in ("sim-two-drones.json", "sim-mixed-3d.json"):
        scenario = load_scenario(ROOT / "missions" / name)
        sw = Swarm(config_from_scenario(scenario), scenario)
        assert sw.n == len(scenario.vehicles)
        assert [v.p.name for v in sw.vehicles] == [v.autopilot for v in scenario.vehicles]
        spawn = scenario.spawn_array()
        assert sw.state.pos_ned_m[:, :2] == pytest.approx(spawn[:, :2])
        assert sw.obstacles.count == len(scenario.obstacles)
    two = load_scenario(ROOT / "missions" / "sim-two-drones.json")
    sw = Swarm(config_from_scenario(two), two)
    assert sw.vehicles[0].params["WPNAV_SPEED"] == 500.0  # upper-case params are overrides
    assert sw.limits.speed_xy_m_s[0] == pytest.approx(5.0)
    bad = tmp_path / "bad.json"
    bad.write_text(
        '{"dims": 2, "area": {"min": [0, 0], "max": [1, 1]}, "pois": [],'
        ' "vehicles": [{"spawn": [0, 0], "autopilot": "inav"}]}'
    )
    with pytest.raises(InputError, match=r"vehicles\[0\]\.autopilot"):
        load_scenario(bad)


def test_log_round_trip(tmp_path: Path) -> None:
    scenario = load_scenario(ROOT / "missions" / "sim-two-drones.json")
    sw = Swarm(config_from_scenario(scenario), scenario)
    v = sw.vehicles[0]
    assert v.try_mode(4) == 0
    assert v.arm() == 0
    assert v.takeoff(3.0) == 0
    sw.run_steps(500)
    path = tmp_path / "run.npz"
    sw.log.save(path)
    log = read_log(path)
    assert log.t_s.shape == (50,)
    assert log.truth_ned_m.shape == (50, 2, 3)
    assert list(log.system_id) == [1, 2]
    assert log.modes_of(1)[-1] == "GUIDED"
    assert log.modes_of(2)[-1] == "STABILIZE"
    assert -log.truth_ned_m[-1, 0, 2] == pytest.approx(3.0, abs=0.2)
    assert log.armed[-1].tolist() == [True, False]
    assert [e["value"] for e in log.events_of("mode", 1)] == ["GUIDED"]
    assert log.summary["vehicles"] == 2
    assert log.scenario["name"] == "sim-two-drones"
    assert np.allclose(log.reported_ned_m, log.truth_ned_m)  # no GPS noise configured
    with pytest.raises(InputError, match="cannot read"):
        read_log(tmp_path / "missing.npz")
