"""A selection of MAVSDK-Python's examples (their flows: ``tests/sim/mavsdk_flows``, one per
script of examples/ in github.com/mavlink/MAVSDK-Python 3.15.3) flown with the installed MAVSDK
4 against the stub process, both personalities where the example applies: each flow's own
results are checked (altitude reached, parameters read back, mission items downloaded, ...)
and the stub's stderr must hold no traceback. ``tools/mavsdk_examples.py`` runs every example
(a fresh stub each) and prints the table; add a flow to SELECTION once the stub does what it
needs.

One stub and one MAVSDK session per personality run the selection in order (the ground flows
first, the flying ones last), at 10x where the example's timing allows."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

pytest.importorskip("mavsdk.asyncio")

from tests.sim.mavsdk_flows import AUTOPILOTS, FLOWS, FlowResult, run_flow, session
from tests.sim.mavsdk_flows.base import HOME_LAT_DEG, HOME_LON_DEG
from tests.sim.stub_process import stub_process

SPEEDUP = 10.0
BOTH = AUTOPILOTS
PX4 = ("px4",)

# (example, autopilots), run in this order on one stub per personality
SELECTION: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("telemetry", BOTH),
    ("telemetry_flight_mode", BOTH),
    ("telemetry_is_armed_is_in_air", BOTH),
    ("firmware_version", BOTH),
    ("all_params", BOTH),
    ("upload_params", BOTH),
    ("highres_imu", BOTH),  # at rest: before the takeoff
    ("mavlink_direct_receive", BOTH),
    ("mavlink_direct_send", PX4),
    ("geofence", BOTH),
    ("mission_raw", BOTH),
    ("mission_import", BOTH),
    ("ftp_list_dir", BOTH),
    ("ftp_download_file", BOTH),
    ("calibration", PX4),  # (MAVSDK's calibration plugin is PX4's only)
    ("camera", BOTH),
    ("takeoff_and_land", BOTH),
    ("logfile_download", BOTH),  # last: it waits for the flights before it to end
)

DEFAULT_PARAM = {"px4": ("MPC_XY_CRUISE", 5.0), "ardupilot": ("WPNAV_SPEED", 1000.0)}


def check_telemetry(r: FlowResult) -> None:
    assert r.results["latitude_deg"] == pytest.approx(HOME_LAT_DEG, abs=1e-5)
    assert r.results["longitude_deg"] == pytest.approx(HOME_LON_DEG, abs=1e-5)
    assert r.results["fix_type"] == "FIX_3D"
    assert r.results["satellites"] > 5
    assert 0.5 < r.results["battery_remaining"] <= 100.0
    assert r.results["in_air"] is False


def check_flight_mode(r: FlowResult) -> None:
    assert r.results["flight_mode"] == ("HOLD" if r.autopilot == "px4" else "STABILIZED")


def check_armed_in_air(r: FlowResult) -> None:
    assert r.results == {"armed": False, "in_air": False}


def check_version(r: FlowResult) -> None:
    major = int(r.results["flight_sw"].split(".")[0])
    assert major >= 1


def check_all_params(r: FlowResult) -> None:
    name, value = DEFAULT_PARAM[r.autopilot]
    assert r.results["float_params"][name] == pytest.approx(value)
    assert len(r.results["int_params"]) + len(r.results["float_params"]) > 20


def check_upload_params(r: FlowResult) -> None:
    assert r.results["read_back"] == pytest.approx(r.results["written"])
    name, value = DEFAULT_PARAM[r.autopilot]
    assert r.results["written"][name] != value  # the file changed it


def check_imu(r: FlowResult) -> None:
    # at rest the accelerometer reads the reaction to gravity: -g along FRD down
    assert r.results["accel_down_m_s2"] == pytest.approx(-9.81, abs=0.2)


def check_mavlink_receive(r: FlowResult) -> None:
    assert r.results["message"] == "ATTITUDE"
    assert r.results["system_id"] == 1
    assert math.isfinite(r.results["roll"])


def check_mavlink_send(r: FlowResult) -> None:
    assert r.results["sent"] == 20


def check_geofence(r: FlowResult) -> None:
    lat, lon = r.results["home"]
    assert (lat, lon) == (
        pytest.approx(HOME_LAT_DEG, abs=1e-5),
        pytest.approx(HOME_LON_DEG, abs=1e-5),
    )


def check_mission_raw(r: FlowResult) -> None:
    got = r.results["downloaded"]
    assert [(c, x, y) for c, x, y, _ in got] == [
        (16, int(47.40271757 * 1e7), int(8.54285027 * 1e7)),
        (16, int(47.40271757 * 1e7), int(8.54361892 * 1e7)),
    ]
    assert [z for *_, z in got] == pytest.approx([30.0, 30.0])


def check_mission_import(r: FlowResult) -> None:
    # MAVSDK's QGC import puts the planned home in front for ArduPilot (its item 0)
    assert r.results["mission_items"] == (3 if r.autopilot == "px4" else 4)
    assert r.results["rally_items"] == 1


def check_takeoff(r: FlowResult) -> None:
    # MAVSDK's takeoff without set_takeoff_altitude: PX4's MIS_TAKEOFF_ALT (2.5 m); on
    # ArduPilot the altitude MAVSDK puts in NAV_TAKEOFF (2 m here)
    want = 2.5 if r.autopilot == "px4" else 2.0
    assert r.results["max_relative_altitude_m"] == pytest.approx(want, abs=0.3)


def check_ftp_list(r: FlowResult) -> None:
    names = sorted(name for name, *_ in r.results["entries"])
    assert names == (["etc", "fs"] if r.autopilot == "px4" else ["@MISSION", "@PARAM", "APM"])


def check_ftp_download(r: FlowResult) -> None:
    assert r.results["local_size"] == r.results["total_bytes"] > 1000  # the parameter file


def check_calibration(r: FlowResult) -> None:
    assert r.results["calibrated"] == ["gyro", "accelerometer", "magnetometer", "level_horizon"]


def check_camera(r: FlowResult) -> None:
    assert r.results == {"camera_component_id": 100, "mode": "PHOTO"}


def check_logs(r: FlowResult) -> None:
    assert r.results["entries"] >= 1
    assert min(r.results["sizes"]) > 1000  # a flight, not an empty log


CHECKS: dict[str, Callable[[FlowResult], None]] = {
    "telemetry": check_telemetry,
    "telemetry_flight_mode": check_flight_mode,
    "telemetry_is_armed_is_in_air": check_armed_in_air,
    "firmware_version": check_version,
    "all_params": check_all_params,
    "upload_params": check_upload_params,
    "highres_imu": check_imu,
    "mavlink_direct_receive": check_mavlink_receive,
    "mavlink_direct_send": check_mavlink_send,
    "geofence": check_geofence,
    "mission_raw": check_mission_raw,
    "mission_import": check_mission_import,
    "takeoff_and_land": check_takeoff,
    "ftp_list_dir": check_ftp_list,
    "ftp_download_file": check_ftp_download,
    "calibration": check_calibration,
    "camera": check_camera,
    "logfile_download": check_logs,
}


@pytest.mark.timeout(90)
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
async def test_mavsdk_examples_fly_the_stub(autopilot: str) -> None:
    names = [n for n, aps in SELECTION if autopilot in aps]
    results: list[FlowResult] = []
    extra = sorted({a for n in names for a in FLOWS[n].stub_args})  # e.g. --camera
    args = ("--autopilot", autopilot, *extra)
    with stub_process(*args, vehicles=1, api=True, speedup=SPEEDUP) as stub:
        async with session(f"udpin://127.0.0.1:{stub.api_base}", autopilot, SPEEDUP) as ctx:
            for name in names:
                flow = FLOWS[name]
                assert flow.why_not(autopilot) is None, name
                r = await run_flow(flow, ctx)
                results.append(r)
                assert r.status == "pass", f"{name}: {r.status} {r.detail}"
                CHECKS.get(name, lambda r: None)(r)
                ctx.results = {}
        assert stub.alive()
        stub.stop()
    assert [r.example for r in results] == names
    assert stub.returncode == 0, stub.output
    assert "Traceback" not in stub.stderr, stub.stderr
    assert stub.summary["faults"] == 0
