"""Flight logs (docs/sim.md, "Flight logs"): each vehicle logs its own flight from arming to
disarming, as a ULog on PX4 (read with pyulog, the parser of PX4 Flight Review) and as a
DataFlash .BIN on ArduCopter (read with pymavlink's DFReader); downloaded over LOG_* with
MAVSDK's log_files plugin (PX4) and with the core's LogClient over a pymavlink link
(ArduCopter). The encoder tests step an in-process swarm."""

from __future__ import annotations

import asyncio
import io
import itertools
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import DFReader, mavutil
from pyulog import ULog  # type: ignore[import-untyped]  # (no py.typed)

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.ftp import DownloadComplete, FtpClient, FtpTransferFailed, ListComplete
from mavswarm.mavlink.logs import LogClient, LogDownloadComplete, LogListComplete
from sim.logs import FlightLogConfig
from sim.swarm import Swarm, SwarmConfig, specs_for
from tests.sim.sim_helpers import RunningSim, running_sim, wait_until
from tests.sim.test_sim_faults import run_s, stamp

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.log_files import LogFilesAsync  # noqa: E402

T = 20.0  # wall-clock bound of each step


def fly(autopilot: str, **kw: Any) -> Swarm:
    """Arm, take off to 10 m, fly to 30 m north 10 m east, land, disarm (in-process)."""
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, autopilot), **kw))
    v = sw.vehicles[0]
    run_s(sw, 1.0)
    if autopilot == "ardupilot":
        assert v.try_mode(4) == 0
        assert v.arm() == 0
        assert v.takeoff(10.0) == 0
    else:
        v.params["MIS_TAKEOFF_ALT"] = 10.0
        assert v.arm() == 0
        assert v.takeoff(math.nan) == 0
    run_s(sw, 12.0)
    name, value = ("WPNAV_SPEED", 800.0) if autopilot == "ardupilot" else ("MPC_XY_CRUISE", 6.0)
    sw.handle(0, stamp(mav.MAVLink_param_set_message(1, 1, name.encode(), value, 9)))
    assert v.params[name] == value
    lat, lon, _ = sw.geo.to_geodetic(np.array([[30.0, 10.0, 0.0]]))
    assert v.reposition(lat[0], lon[0], sw.geo.alt0_m + 10.0, 0, math.nan) == 0
    run_s(sw, 12.0)
    assert v.try_mode(v.p.mode(v.p.land_mode).custom_mode) == 0
    for _ in range(60):
        run_s(sw, 1.0)
        if not v.armed:
            break
    assert not v.armed
    run_s(sw, 1.0)
    return sw


def test_px4_log_is_a_ulog_of_the_flight() -> None:
    sw = fly("px4")
    store = sw.nodes[0].log_store
    assert store is not None
    (entry,) = store.entries()
    assert entry.log_id == 0
    assert entry.path.startswith("/fs/microsd/log/")
    assert entry.path.endswith(".ulg")
    data = store.content(0)
    assert entry.size_bytes == len(data)
    u = ULog(io.BytesIO(data))
    topics = {d.name for d in u.data_list}
    assert topics >= {
        "vehicle_local_position", "vehicle_global_position", "vehicle_attitude",
        "vehicle_status", "battery_status", "vehicle_gps_position",
    }  # fmt: skip
    lp = u.get_dataset("vehicle_local_position").data
    assert -lp["z"].min() == pytest.approx(10.0, abs=0.5)  # the takeoff altitude
    assert lp["x"].max() == pytest.approx(30.0, abs=1.0)  # the track
    assert lp["y"].max() == pytest.approx(10.0, abs=1.0)
    assert -lp["z"][-1] == pytest.approx(0.0, abs=0.3)  # landed
    assert np.all(np.diff(lp["timestamp"].astype(np.int64)) > 0)
    gp = u.get_dataset("vehicle_global_position").data
    lat, lon, _ = sw.geo.to_geodetic(np.array([[30.0, 10.0, 0.0]]))
    k = int(np.argmax(lp["x"]))
    assert gp["lat"][k] == pytest.approx(lat[0], abs=1e-5)
    assert gp["lon"][k] == pytest.approx(lon[0], abs=1e-5)
    gps = u.get_dataset("vehicle_gps_position").data
    assert gps["lat"][k] == pytest.approx(lat[0] * 1e7, abs=100)
    assert set(gps["fix_type"]) == {3}
    nav = u.get_dataset("vehicle_status").data["nav_state"]
    assert [k for k, _ in itertools.groupby(nav.tolist())] == [17, 4, 18]  # takeoff, hold, land
    q = u.get_dataset("vehicle_attitude").data
    assert np.allclose(q["q[0]"] ** 2 + q["q[1]"] ** 2 + q["q[2]"] ** 2 + q["q[3]"] ** 2, 1.0)
    assert u.get_dataset("battery_status").data["remaining"][-1] < 1.0
    assert u.msg_info_dict["sys_name"] == "PX4"
    assert u.msg_info_dict["ver_hw"] == "PX4_SITL"
    assert len(u.msg_info_dict["ver_sw"]) == 40
    assert u.msg_info_dict["ver_sw_release"] == sw.vehicles[0].p.flight_sw_version
    assert u.initial_parameters["MIS_TAKEOFF_ALT"] == pytest.approx(10.0)
    assert u.initial_parameters["MAV_SYS_ID"] == 1
    assert u.initial_parameters["MPC_XY_CRUISE"] == pytest.approx(5.0)  # at arming
    (change,) = u.changed_parameters  # the PARAM_SET in flight
    assert change[1:] == ("MPC_XY_CRUISE", pytest.approx(6.0))
    assert lp["timestamp"][0] < change[0] < lp["timestamp"][-1]
    texts = [m.message for m in u.logged_messages]
    assert any("Disarmed" in t or "disarmed" in t for t in texts), texts
    assert u.start_timestamp <= lp["timestamp"][0]


def test_arducopter_log_is_a_dataflash_bin_of_the_flight(tmp_path: Path) -> None:
    sw = fly("ardupilot")
    store = sw.nodes[0].log_store
    assert store is not None
    (entry,) = store.entries()
    assert (entry.log_id, entry.path) == (1, "/APM/LOGS/00000001.BIN")
    path = tmp_path / "00000001.BIN"
    path.write_bytes(store.content(1))
    r = DFReader.DFReader_binary(str(path))
    seen: dict[str, list[Any]] = {}
    while (m := r.recv_msg()) is not None:
        seen.setdefault(m.get_type(), []).append(m)
    assert {"FMT", "FMTU", "UNIT", "MULT", "PARM", "MSG", "MODE", "EV"} <= set(seen)
    assert {"GPS", "ATT", "POS", "BAT", "CTUN"} <= set(seen)
    assert [m.Mode for m in seen["MODE"]] == [4, 9]  # GUIDED, LAND
    assert [m.Id for m in seen["EV"]] == [10, 11]  # ARMED, DISARMED
    alts = np.array([m.RelHomeAlt for m in seen["POS"]])
    assert alts.max() == pytest.approx(10.0, abs=0.5)
    lat, lon, _ = sw.geo.to_geodetic(np.array([[30.0, 10.0, 0.0]]))
    k = int(np.argmax([m.Lat for m in seen["POS"]]))
    assert seen["POS"][k].Lat == pytest.approx(lat[0], abs=1e-5)  # DFReader scales 1e-7
    assert seen["GPS"][k].Lng == pytest.approx(lon[0], abs=1e-5)
    assert seen["GPS"][k].Alt == pytest.approx(sw.geo.alt0_m + 10.0, abs=0.5)  # cm -> m
    wpnav = [m for m in seen["PARM"] if m.Name == "WPNAV_SPEED"]
    assert [(m.Value, m.Default) for m in wpnav] == [(1000.0, 1000.0), (800.0, 1000.0)]
    assert wpnav[0].TimeUS < seen["POS"][0].TimeUS < wpnav[1].TimeUS  # at arming, in flight
    assert r.params["SYSID_THISMAV"] == 1
    texts = [m.Message for m in seen["MSG"]]
    assert texts[0].startswith("ArduCopter V4.5")
    assert "Arming motors" in texts
    assert all(0 <= m.RemPct <= 100 for m in seen["BAT"])
    assert max(abs(m.Roll) for m in seen["ATT"]) < 45.0  # degrees (centidegrees scaled)


def test_a_log_per_arming_the_open_one_readable_and_bounded() -> None:
    cfg = FlightLogConfig(rate_hz=10.0, max_samples=120, block_samples=16)
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, "ardupilot"), flight_log=cfg))
    v = sw.vehicles[0]
    store = sw.nodes[0].log_store
    assert store is not None
    assert store.entries() == ()
    sizes = []
    for _ in range(3):
        assert v.arm() == 0
        run_s(sw, 2.0)
        sizes.append(store.entries()[-1].size_bytes)  # readable while it is written
        run_s(sw, 3.0)
        assert store.entries()[-1].size_bytes > sizes[-1]
        assert v.disarm() == 0
        run_s(sw, 1.0)
    logs = sw.flight_logs.logs_of(0)
    assert [lg.number for lg in logs] == [2, 3]  # the oldest was dropped: 3 x 50 > 120 samples
    assert sum(lg.samples for lg in logs) <= 120
    assert [e.path for e in store.entries()] == ["/APM/LOGS/00000002.BIN", "/APM/LOGS/00000003.BIN"]
    assert [e.log_id for e in store.entries()] == [1, 2]
    store.erase_all()
    assert store.entries() == ()


def test_recording_is_off_for_disarmed_vehicles() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(3, "px4")))
    run_s(sw, 3.0)
    assert all(not logs for logs in sw.flight_logs.logs)
    assert sw.vehicles[1].arm() == 0
    run_s(sw, 1.0)
    assert [len(sw.flight_logs.logs_of(i)) for i in range(3)] == [0, 1, 0]
    assert sw.flight_logs.logs_of(1)[0].samples == pytest.approx(10, abs=1)


# -- real downloads over UDP -------------------------------------------------------------------


async def _fly_mavsdk_and_download(sim: RunningSim, tmp_path: Path) -> Path:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{sim.gcs_port}")
        system = await asyncio.wait_for(m.first_autopilot(timeout_s=T), T)
        act, logs = ActionAsync(system), LogFilesAsync(system)
        v = sim.vehicle(1)
        await asyncio.wait_for(act.set_takeoff_altitude(8.0), T)
        await asyncio.wait_for(act.arm(), T)
        await asyncio.wait_for(act.takeoff(), T)
        await wait_until(lambda: v.alt_rel_m > 7.6, T, "takeoff to 8 m")
        lat, lon, _ = sim.swarm.geo.to_geodetic(np.array([[20.0, 0.0, 0.0]]))
        await asyncio.wait_for(
            act.goto_location(lat[0], lon[0], sim.swarm.geo.alt0_m + 8.0, 0.0), T
        )
        await wait_until(lambda: v.est_pos[0] > 19.0, T, "20 m north")
        await asyncio.wait_for(act.land(), T)
        await wait_until(lambda: not v.armed, 2 * T, "disarmed after landing")
        entries = await asyncio.wait_for(logs.get_entries(), T)
        assert [e.id for e in entries] == [0]
        path = tmp_path / "flight.ulg"
        progress = []
        async for _, data in logs.download_log_file(entries[0], str(path)):
            progress.append(data.progress)
        assert progress[-1] == pytest.approx(1.0)
        assert path.stat().st_size == entries[0].size_bytes
        return path


@pytest.mark.timeout(90)
async def test_mavsdk_downloads_the_px4_ulog(tmp_path: Path) -> None:
    async with running_sim(1, "px4", speedup=10.0) as sim:
        path = await _fly_mavsdk_and_download(sim, tmp_path)
    u = ULog(str(path))
    lp = u.get_dataset("vehicle_local_position").data
    assert -lp["z"].min() == pytest.approx(8.0, abs=0.5)
    assert lp["x"].max() == pytest.approx(20.0, abs=1.0)
    assert 18 in set(u.get_dataset("vehicle_status").data["nav_state"])  # AUTO.LAND


def _pymavlink_flight_and_download(sim: RunningSim) -> bytes:
    """Blocking (run in a thread): GUIDED, arm, take off, fly north, LAND, then LOG_* with
    the core's LogClient over the pymavlink link."""
    m = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{sim.gcs_port}", source_system=255, source_component=190,
        dialect="ardupilotmega",
    )  # fmt: skip
    assert m.wait_heartbeat(timeout=10) is not None
    v = sim.vehicle(1)

    def wait(pred: Any, what: str) -> None:
        end = time.monotonic() + T
        while not pred():
            assert time.monotonic() < end, what
            m.recv_match(blocking=True, timeout=0.05)

    m.set_mode("GUIDED")
    m.arducopter_arm()
    wait(lambda: v.armed, "armed")
    m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 6.0)
    wait(lambda: v.alt_rel_m > 5.7, "takeoff")
    m.mav.set_position_target_local_ned_send(
        0, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000,
        15.0, 0, -6.0, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip
    wait(lambda: v.est_pos[0] > 14.0, "15 m north")
    m.set_mode("LAND")
    wait(lambda: not v.armed, "disarmed at touchdown")
    client = LogClient(system_id=255, component_id=190)
    events: list[Any] = []

    def run_until(pred: Any) -> None:
        end = time.monotonic() + T
        while not pred():
            assert time.monotonic() < end, events
            for out in client.drain():
                m.mav.send(out)
            msg = m.recv_match(type=["LOG_ENTRY", "LOG_DATA"], blocking=True, timeout=0.05)
            now = time.monotonic()
            if msg is not None:
                events.extend(client.handle(msg, now))
            events.extend(client.tick(now))

    client.start_list((1, 1), time.monotonic())
    run_until(lambda: any(isinstance(e, LogListComplete) for e in events))
    (listed,) = [e for e in events if isinstance(e, LogListComplete)]
    assert [e.log_id for e in listed.entries] == [1]
    client.start_download((1, 1), 1, listed.entries[0].size_bytes, time.monotonic())
    run_until(lambda: any(isinstance(e, LogDownloadComplete) for e in events))
    m.close()
    return next(e for e in events if isinstance(e, LogDownloadComplete)).data


@pytest.mark.timeout(90)
async def test_core_downloader_gets_the_arducopter_bin_over_pymavlink(tmp_path: Path) -> None:
    async with running_sim(1, "ardupilot", speedup=10.0) as sim:
        data = await asyncio.to_thread(_pymavlink_flight_and_download, sim)
    path = tmp_path / "00000001.BIN"
    path.write_bytes(data)
    r = DFReader.DFReader_binary(str(path))
    pos, modes = [], []
    while (msg := r.recv_msg()) is not None:
        if msg.get_type() == "POS":
            pos.append((msg.RelHomeAlt, msg.Lat))
        elif msg.get_type() == "MODE":
            modes.append(msg.Mode)
    assert modes == [4, 9]  # GUIDED, LAND
    assert max(a for a, _ in pos) == pytest.approx(6.0, abs=0.5)
    assert r.params["SYSID_THISMAV"] == 1


def ftp_pump(sw: Swarm, client: Any, until: type, *, seconds: float = 30.0) -> Any:
    """Run an in-process FTP exchange between ``client`` and vehicle 1 until an event of type
    ``until`` (or a failure) arrives."""
    for _ in range(round(seconds / sw.clock.dt_s)):
        for m in client.drain():
            sw.handle(0, stamp(m, (client.system_id, client.component_id)))
        sw.step()
        now = sw.clock.now_s
        events = [e for m in sw.drain(0) for e in client.handle(stamp(m, (1, 1)), now)]
        events += client.tick(now)
        for ev in events:
            if isinstance(ev, until | FtpTransferFailed):
                return ev
    raise AssertionError(f"no {until.__name__} within {seconds} s")


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_the_logs_are_files_on_the_vehicles_ftp_server(autopilot: str) -> None:
    """The log store is served over MAVLink FTP too, at the autopilot's path, with the bytes
    the LOG_* service sends."""
    sw = fly(autopilot)
    store = sw.nodes[0].log_store
    assert store is not None
    (entry,) = store.entries()
    folder, name = entry.path.rsplit("/", 1)
    client = FtpClient(system_id=246, component_id=190)
    client.start_list(folder, target=(1, 1), now_s=sw.clock.now_s)
    listed = ftp_pump(sw, client, ListComplete)
    assert isinstance(listed, ListComplete), listed
    assert [(e.name, e.size_bytes) for e in listed.entries if not e.is_dir] == [
        (name, entry.size_bytes)
    ]
    client.start_download(entry.path, target=(1, 1), now_s=sw.clock.now_s)
    got = ftp_pump(sw, client, DownloadComplete)
    assert isinstance(got, DownloadComplete), got
    assert got.data == store.content(entry.log_id)
