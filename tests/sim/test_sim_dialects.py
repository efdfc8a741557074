"""Every message the stub builds (telemetry and answers) builds and packs with both dialects
pymavlink ships for the autopilots, ``common`` and ``ardupilotmega``, and reads back with both
(ArduPilot's own EKF_STATUS_REPORT, built only with ``ardupilotmega``, reads as an unknown
message in ``common``, as a common-dialect ground station sees a real ArduPilot's);
TIMESYNC is answered as ArduPilot and PX4 answer it (issue 10, item 2)."""

from __future__ import annotations

from types import ModuleType
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega, common

import sim.node
import sim.telemetry
import sim.wire
from mavswarm.mavlink.dialect import mavlink as mav
from sim.swarm import Swarm, SwarmConfig, specs_for
from tests.sim.test_sim_faults import stamp

DIALECTS = {"common": common, "ardupilotmega": ardupilotmega}
ARDUPILOT_ONLY = {"EKF_STATUS_REPORT"}  # ardupilotmega.xml's, not common.xml's

# what the stub sends on its own or in answer to the requests below
EXPECTED = {
    "HEARTBEAT",
    "SYS_STATUS",
    "BATTERY_STATUS",
    "GPS_RAW_INT",
    "GLOBAL_POSITION_INT",
    "LOCAL_POSITION_NED",
    "ATTITUDE",
    "VFR_HUD",
    "EXTENDED_SYS_STATE",
    "HOME_POSITION",
    "MISSION_CURRENT",
    "SYSTEM_TIME",
    "OBSTACLE_DISTANCE",
    "ESTIMATOR_STATUS",
    "AUTOPILOT_VERSION",
    "STATUSTEXT",
    "TIMESYNC",
    "COMMAND_ACK",
    "PARAM_VALUE",
    "MISSION_REQUEST_INT",
    "MISSION_ACK",
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
}


def exercise(sw: Swarm) -> list[Any]:
    """Drive both vehicles through every builder: streams, requests, commands, params,
    a mission upload and download, a refused arm (STATUSTEXT), SET_MODE, TIMESYNC."""
    out: list[Any] = []
    for i, v in enumerate(sw.vehicles):
        sid = v.system_id

        def send(msg: Any, i: int = i) -> None:
            sw.handle(i, stamp(msg))
            out.extend(sw.drain(i))

        for msgid in (mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mav.MAVLINK_MSG_ID_HOME_POSITION):
            send(
                mav.MAVLink_command_long_message(
                    sid, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, msgid, 0, 0, 0, 0, 0, 0
                )
            )
        send(mav.MAVLink_timesync_message(0, 123456789))
        send(mav.MAVLink_set_mode_message(sid, 1, v.p.mode(v.p.hold_mode).custom_mode))
        send(mav.MAVLink_param_request_read_message(sid, 1, v.p.params[0].name.encode(), -1))
        send(
            mav.MAVLink_param_set_message(
                sid, 1, v.p.params[0].name.encode(), 1e30, mav.MAV_PARAM_TYPE_REAL32
            )
        )
        send(mav.MAVLink_mission_count_message(sid, 1, 1, 0))
        send(
            mav.MAVLink_mission_item_int_message(
                sid,
                1,
                0,
                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                mav.MAV_CMD_NAV_WAYPOINT,
                0,
                1,
                0,
                0,
                0,
                0,
                int(sw.geo.lat0_deg * 1e7),
                int(sw.geo.lon0_deg * 1e7),
                10.0,
                0,
            )
        )
        send(mav.MAVLink_mission_request_list_message(sid, 1, 0))
        send(mav.MAVLink_mission_request_int_message(sid, 1, 0, 0))
        sw.set_gps_fix(sid, 0)
        send(
            mav.MAVLink_command_long_message(
                sid, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )
        )
        sw.set_gps_fix(sid, 3)
    for _ in range(300):  # 3 s: every stream at least once
        sw.step()
        for i in range(sw.n):
            out.extend(sw.drain(i))
    return out


@pytest.mark.parametrize("build_with", sorted(DIALECTS))
def test_every_stub_message_builds_and_packs_in_both_dialects(
    build_with: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    dialect: ModuleType = DIALECTS[build_with]
    # the stub's builders take their message classes from this dialect
    monkeypatch.setattr(sim.telemetry, "mav", dialect)
    monkeypatch.setattr(sim.node, "mav", dialect)
    sw = Swarm(SwarmConfig(vehicles=specs_for(2, ["ardupilot", "px4"])))
    msgs = exercise(sw)
    seen = {m.get_type() for m in msgs}
    expected = EXPECTED | (ARDUPILOT_ONLY if build_with == "ardupilotmega" else set())
    assert seen >= expected, f"not built: {sorted(expected - seen)}"
    packer = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    for msg in msgs:
        frame = msg.pack(packer)
        for name, reader_dialect in DIALECTS.items():
            reader = reader_dialect.MAVLink(None)
            decoded = reader.parse_char(frame)
            assert decoded is not None, f"{msg.get_type()} from {build_with} unreadable by {name}"
            if msg.get_type() in ARDUPILOT_ONLY and name == "common":
                assert decoded.get_type() == f"UNKNOWN_{msg.get_msgId()}"
                continue
            assert decoded.get_type() == msg.get_type()
            assert decoded.fieldnames == msg.fieldnames


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_timesync_request_is_answered_with_own_time_and_the_request_ts1(autopilot: str) -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, autopilot)))
    sw.run_steps(50)  # 0.5 s since boot
    sw.drain(0)
    sw.handle(0, stamp(mav.MAVLink_timesync_message(0, 987654321)))
    replies = [m for m in sw.drain(0) if m.get_type() == "TIMESYNC"]
    assert len(replies) == 1
    assert replies[0].ts1 == 987654321
    assert replies[0].tc1 == round(sw.clock.now_s * 1e9)
    # a reply (tc1 != 0) from someone else is not answered
    sw.handle(0, stamp(mav.MAVLink_timesync_message(5, 6)))
    assert not [m for m in sw.drain(0) if m.get_type() == "TIMESYNC"]


def test_saturate_clamps_every_wire_type() -> None:
    sat = sim.wire.saturate
    assert sat(70000.0, "uint16_t") == 65535
    assert sat(-1.0, "uint16_t") == 0
    assert sat(-40000, "int16_t") == -32768
    assert sat(1e300, "int32_t") == 2**31 - 1
    assert sat(-1e300, "int64_t") == -(2**63)
    assert sat(float("inf"), "uint8_t") == 255
    assert sat(12.9, "int32_t") == 12
    assert sat(1e39, "float") == pytest.approx(3.4028234663852886e38)
    assert sat(float("inf"), "float") == float("inf")
    with pytest.raises(ValueError, match="field lat"):
        sat(float("nan"), "int32_t", "lat")
