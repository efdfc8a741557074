"""Robustness: random (often nonsensical) commands, setpoints, mode requests, mission and
parameter messages never raise and never make the physics non-finite; and the running stub
process, fuzzed over UDP (random bytes, valid-CRC frames of random ids, truncated payloads,
extreme values, MAVLink 1), lives, answers a normal client afterwards and prints no traceback
(a bounded run; ``tools/fuzz_sim.py`` runs it for as long as wanted)."""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from sim import fuzz as fz
from sim.swarm import Swarm, SwarmConfig, specs_for
from tests.sim.stub_process import ROOT, stub_process
from tests.sim.test_sim_faults import stamp

COMMANDS = [
    mav.MAV_CMD_COMPONENT_ARM_DISARM,
    mav.MAV_CMD_DO_SET_MODE,
    mav.MAV_CMD_NAV_TAKEOFF,
    mav.MAV_CMD_NAV_LAND,
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mav.MAV_CMD_DO_CHANGE_SPEED,
    mav.MAV_CMD_MISSION_START,
    mav.MAV_CMD_DO_REPOSITION,
    mav.MAV_CMD_DO_SET_HOME,
    mav.MAV_CMD_CONDITION_YAW,
    mav.MAV_CMD_DO_PAUSE_CONTINUE,
    mav.MAV_CMD_SET_MESSAGE_INTERVAL,
    mav.MAV_CMD_REQUEST_MESSAGE,
    mav.MAV_CMD_DO_SET_MISSION_CURRENT,
    mav.MAV_CMD_NAV_LOITER_UNLIM,
    31000,
]


def weird(rng: random.Random) -> float:
    return rng.choice(
        [
            0.0,
            1.0,
            -1.0,
            21196.0,
            math.nan,
            math.inf,
            -math.inf,
            1e9,
            -1e9,
            rng.uniform(-100, 100),
            float(rng.randint(0, 20)),
            4.0,
            3.0,
            6.0,
        ]
    )


def random_message(rng: random.Random, sysid: int, geo_lat: float, geo_lon: float) -> Any:
    kind = rng.randrange(7)
    target = rng.choice([0, sysid, sysid, sysid + 1])
    if kind == 0:
        return mav.MAVLink_command_long_message(
            target,
            rng.choice([0, 1]),
            rng.choice(COMMANDS),
            rng.randint(0, 3),
            *[weird(rng) for _ in range(7)],
        )
    if kind == 1:
        return mav.MAVLink_command_int_message(
            target,
            1,
            rng.choice([0, 3, 5, 6, 11]),
            rng.choice(COMMANDS),
            0,
            0,
            *[weird(rng) for _ in range(4)],
            int(geo_lat * 1e7) + rng.randint(-5000, 5000),
            int(geo_lon * 1e7),
            weird(rng),
        )
    if kind == 2:
        return mav.MAVLink_set_position_target_local_ned_message(
            0,
            target,
            1,
            rng.choice([1, 7, 8, 9, 12, 3]),
            rng.randint(0, 4095),
            *[weird(rng) for _ in range(11)],
        )
    if kind == 3:
        return mav.MAVLink_set_position_target_global_int_message(
            0,
            target,
            1,
            rng.choice([0, 5, 6, 11, 3]),
            rng.randint(0, 4095),
            int(geo_lat * 1e7) + rng.randint(-5000, 5000),
            int(geo_lon * 1e7),
            weird(rng),
            *[weird(rng) for _ in range(8)],
        )
    if kind == 4:
        return mav.MAVLink_set_mode_message(
            target,
            rng.choice([0, 1, 129]),
            rng.choice([0, 3, 4, 5, 6, 9, 17, 99, 0x04040000, 0x03040000, 0x00060000]),
        )
    if kind == 5:
        return mav.MAVLink_param_set_message(
            target,
            1,
            rng.choice(
                [
                    b"WPNAV_SPEED",
                    b"GUID_TIMEOUT",
                    b"MPC_XY_VEL_MAX",
                    b"COM_OF_LOSS_T",
                    b"DISARM_DELAY",
                    b"NOPE",
                ]
            ),
            weird(rng),
            rng.choice([9, 6, 2, 4]),
        )
    return mav.MAVLink_request_data_stream_message(
        target, 1, rng.randint(0, 12), rng.randint(0, 50), rng.randint(0, 1)
    )


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_random_messages_never_break_the_vehicle(autopilot: str) -> None:
    rng = random.Random(7)
    sw = Swarm(SwarmConfig(vehicles=specs_for(2, autopilot)))
    lat, lon = sw.geo.lat0_deg, sw.geo.lon0_deg
    for k in range(1500):
        msg = stamp(random_message(rng, 1, lat, lon))
        sw.handle(0, msg)
        sw.step()
        if k % 10 == 0:
            sw.drain(0)
            sw.drain(1)
    st = sw.state
    assert np.isfinite(st.pos_ned_m).all()
    assert np.isfinite(st.vel_ned_m_s).all()
    assert np.isfinite(st.yaw_rad).all()
    assert (st.pos_ned_m[:, 2] <= 0.0).all()  # never below ground
    assert sw.distance_m[1] == 0.0  # the other vehicle ignored everything
    assert np.isfinite(sw.limits.speed_xy_m_s).all()
    assert (sw.limits.speed_xy_m_s > 0).all()


def test_fuzzed_stub_process_lives_answers_and_prints_no_traceback() -> None:
    scenario = ROOT / "missions" / "sim-mixed-3d.json"  # an ArduCopter and two PX4
    with stub_process("--scenario", str(scenario), vehicles=3, speedup=5) as stub:
        assert fz.probe(stub.local_base, 1).ok  # up and answering before the fuzz
        ports = [stub.local_base + i for i in range(3)]
        stats = fz.fuzz(ports, duration_s=8.0, rate_per_s=1500, seed=11, system_ids=[1, 2, 3])
        assert all(stats.datagrams[c] > 0 for c in fz.CATEGORIES)
        assert stub.alive(), stub.proc.stderr.read() if stub.proc.stderr else ""
        for sysid in (1, 2, 3):
            result = fz.probe(stub.local_base + sysid - 1, sysid)
            assert result.heartbeat, f"vehicle {sysid}: no HEARTBEAT after the fuzz"
            assert result.command_ack is not None, f"vehicle {sysid}: no COMMAND_ACK"
        stub.stop()
    assert stub.returncode == 0, stub.output
    assert "Traceback" not in stub.output
    assert stub.summary["faults"] == 0, stub.stderr
    assert stub.summary["rx_datagrams"] >= stats.total * 0.5  # most of it was read
