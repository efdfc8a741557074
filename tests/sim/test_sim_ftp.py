"""MAVLink FTP against the stub with real peers: MAVSDK's ftp plugin lists and downloads on the
PX4 personality; the core's FtpClient reads ArduCopter's ``@PARAM/param.pck`` (decoded values
equal the PARAM_VALUE list) and ``@MISSION/mission.dat`` (equals the uploaded mission); the
flight-log store's files appear in both trees (a fake store)."""

from __future__ import annotations

import asyncio
import struct
from dataclasses import dataclass
from pathlib import Path

import pytest

from mavswarm.mavlink.client import connect
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.ftp import DownloadComplete, FtpClient, FtpEvent, ListComplete
from mavswarm.mavlink.mission import MissionItem
from sim import ftp_files
from tests.sim.sim_helpers import running_sim

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.ftp import FtpAsync, FtpError  # noqa: E402

T = 20.0


@dataclass(frozen=True)
class FakeLog:
    log_id: int
    path: str
    time_utc_s: float
    size_bytes: int


class FakeLogs:
    def __init__(self, logs: dict[str, bytes]) -> None:
        self.logs = [
            (FakeLog(i + 1, path, 1.8e9 + i, len(data)), data)
            for i, (path, data) in enumerate(logs.items())
        ]

    def entries(self) -> tuple[FakeLog, ...]:
        return tuple(log for log, _ in self.logs)

    def content(self, log_id: int) -> bytes:
        return self.logs[log_id - 1][1]


ULG = bytes(range(256)) * 20 + b"ULog end"  # 5128 bytes: a burst of 22 packets


def decode_param_pck(data: bytes) -> dict[str, float]:
    """An independent reader of ArduPilot's param.pck (AP_Filesystem_Param's format)."""
    magic, num, total = struct.unpack_from("<HHH", data)
    assert magic == 0x671B
    assert num == total
    out: dict[str, float] = {}
    i, last = 6, b""
    formats = {1: "<b", 2: "<h", 3: "<i", 4: "<f"}
    while i < len(data):
        if data[i] == 0:  # padding
            i += 1
            continue
        ptype, flags = data[i] & 0x0F, data[i] >> 4
        common, length = data[i + 1] & 0x0F, (data[i + 1] >> 4) + 1
        assert flags == 0
        name = last[:common] + data[i + 2 : i + 2 + length]
        i += 2 + length
        fmt = formats[ptype]
        size = struct.calcsize(fmt)
        assert (i % 239) + size <= 239 or i % 239 == 0  # no value straddles a 239-byte block
        (value,) = struct.unpack_from(fmt, data, i)
        i += size
        out[name.decode()] = float(value)
        last = name
    assert len(out) == num
    return out


async def ftp(conn: object, client: FtpClient, start: str, path: str) -> FtpEvent:
    node = conn.node  # type: ignore[attr-defined]
    done: asyncio.Future[FtpEvent] = asyncio.get_running_loop().create_future()

    def on_event(ev: object) -> None:
        if isinstance(ev, ListComplete | DownloadComplete) and not done.done():
            done.set_result(ev)

    unsubscribe = node.on_event(on_event)
    try:
        getattr(client, start)(path, target=(1, 1), now_s=node.now())
        node.poke()
        return await asyncio.wait_for(done, T)
    finally:
        unsubscribe()


async def test_mavsdk_lists_and_downloads_on_px4(tmp_path: Path) -> None:
    async with running_sim(1, "px4", speedup=2.0) as sim:
        sim.swarm.nodes[0].files.logs = FakeLogs({"/fs/microsd/log/2026-12-16/10_20_30.ulg": ULG})
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{sim.gcs_port}")
            system = await m.first_autopilot(timeout_s=T)
            f = FtpAsync(system)
            root = await asyncio.wait_for(f.list_directory("/fs/microsd"), T)
            names = {(e.name, e.size_bytes) for e in root.entries}
            params_size = len(sim.swarm.nodes[0].files.read("/fs/microsd/params") or b"")
            assert ("log", 0) in names
            assert ("params", params_size) in names
            day = await asyncio.wait_for(f.list_directory("/fs/microsd/log/2026-12-16"), T)
            assert [(e.name, e.size_bytes) for e in day.entries] == [("10_20_30.ulg", len(ULG))]
            for use_burst in (True, False):
                local = tmp_path / ("burst" if use_burst else "read")
                local.mkdir()
                async for _ in f.download(
                    "/fs/microsd/log/2026-12-16/10_20_30.ulg", str(local), use_burst
                ):
                    pass
                assert (local / "10_20_30.ulg").read_bytes() == ULG
            async for _ in f.download("/fs/microsd/params", str(tmp_path), True):
                pass
            bson = (tmp_path / "params").read_bytes()
            assert struct.unpack_from("<i", bson)[0] == len(bson)
            assert b"\x01MPC_XY_CRUISE\0" + struct.pack("<d", 5.0) in bson

            # uploads go to the RAM area under /fs/microsd; generated files are protected
            up = tmp_path / "mission.plan"
            up.write_bytes(ULG[:1000])
            async for _ in f.upload(str(up), "/fs/microsd"):
                pass
            files = sim.swarm.nodes[0].files
            assert files.read("/fs/microsd/mission.plan") == ULG[:1000]
            assert await f.are_files_identical(str(up), "/fs/microsd/mission.plan")
            await f.create_directory("/fs/microsd/plans")
            await f.rename("/fs/microsd/mission.plan", "/fs/microsd/plans/a.plan")
            listed = await f.list_directory("/fs/microsd/plans")
            assert [(e.name, e.size_bytes) for e in listed.entries] == [("a.plan", 1000)]
            await f.remove_file("/fs/microsd/plans/a.plan")
            assert files.read("/fs/microsd/plans/a.plan") is None
            (tmp_path / "up").mkdir()
            (tmp_path / "up" / "params").write_bytes(b"overwrite")
            with pytest.raises(FtpError):
                async for _ in f.upload(str(tmp_path / "up" / "params"), "/fs/microsd"):
                    pass
            assert files.read("/fs/microsd/params") == bson


async def test_mavsdk_on_ardupilot_with_its_session_rules(tmp_path: Path) -> None:
    """MAVSDK against the ArduCopter personality (GCS_FTP's codes, the trailing NAK EOF of a
    burst): listing, a burst download, an upload into APM/ and a CRC comparison."""
    async with running_sim(1, "ardupilot", speedup=2.0) as sim:
        files = sim.swarm.nodes[0].files
        files.logs = FakeLogs({"/APM/LOGS/00000001.BIN": ULG})
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{sim.gcs_port}")
            system = await m.first_autopilot(timeout_s=T)
            f = FtpAsync(system)
            root = await asyncio.wait_for(f.list_directory("/"), T)
            assert sorted(e.name for e in root.entries) == ["@MISSION", "@PARAM", "APM"]
            async for _ in f.download("/APM/LOGS/00000001.BIN", str(tmp_path), True):
                pass
            assert (tmp_path / "00000001.BIN").read_bytes() == ULG
            script = tmp_path / "hello.lua"
            script.write_bytes(b"return 1")
            async for _ in f.upload(str(script), "/APM"):
                pass
            assert files.read("APM/hello.lua") == b"return 1"
            assert await f.are_files_identical(str(script), "/APM/hello.lua")


async def test_core_client_reads_ardupilot_params_and_mission() -> None:
    async with running_sim(1, "ardupilot", speedup=2.0) as sim:
        sim.swarm.nodes[0].files.logs = FakeLogs({"/APM/LOGS/00000001.BIN": ULG})
        async with connect(f"udpin:127.0.0.1:{sim.gcs_port}") as conn:
            (v,) = await conn.wait_vehicles(1, timeout_s=T)
            await v.set_param("WPNAV_SPEED", 777.0)
            await v.set_param("FS_EKF_ACTION", 2, param_type=mav.MAV_PARAM_TYPE_INT8)
            listed = {p.name: float(p.value) for p in await v.list_params()}
            geo = sim.swarm.geo
            items = [
                MissionItem(seq=0, x=round(geo.lat0_deg * 1e7), y=round(geo.lon0_deg * 1e7)),
                MissionItem(seq=1, command=mav.MAV_CMD_NAV_TAKEOFF, z=10.0),
                MissionItem(seq=2, x=473_977_000, y=85_456_000, z=15.5, param1=2.0),
                MissionItem(seq=3, command=mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=2),
            ]
            await v.upload_mission(items, verify=False)
            client = FtpClient(system_id=conn.node.system_id, component_id=190)
            conn.node.add_machine(client)

            ev = await ftp(conn, client, "start_download", "@PARAM/param.pck")
            assert isinstance(ev, DownloadComplete)
            decoded = decode_param_pck(ev.data)
            assert decoded == pytest.approx(listed)
            param_ftp = pytest.importorskip("MAVProxy.modules.lib.param_ftp")
            theirs = param_ftp.ftp_param_decode(ev.data)  # MAVProxy's reader of param.pck
            assert {n.decode(): v for n, v, _ in theirs.params} == pytest.approx(listed)
            assert decoded["WPNAV_SPEED"] == 777.0
            assert decoded["FS_EKF_ACTION"] == 2.0

            ev = await ftp(conn, client, "start_download", "@MISSION/mission.dat")
            assert isinstance(ev, DownloadComplete)
            magic, mtype, _, start, count = struct.unpack_from("<HHHHI", ev.data)
            assert (magic, mtype, start, count) == (0x763D, mav.MAV_MISSION_TYPE_MISSION, 0, 4)
            held = sim.swarm.nodes[0].mission.items()
            assert ev.data == ftp_files.pack_mission(mav.MAV_MISSION_TYPE_MISSION, held)
            for k, it in enumerate(items):
                fields = struct.unpack_from("<ffffiifHHBBBBBB", ev.data, 12 + 38 * k)
                assert fields[4:9] == (it.x, it.y, it.z, it.seq, it.command)
                assert fields[0] == it.param1
                assert fields[11] == it.frame

            ev = await ftp(conn, client, "start_list", "/")
            assert isinstance(ev, ListComplete)
            assert {e.name for e in ev.entries} == {"@PARAM", "@MISSION", "APM"}
            ev = await ftp(conn, client, "start_list", "APM/LOGS")
            assert isinstance(ev, ListComplete)
            assert [(e.name, e.size_bytes) for e in ev.entries] == [("00000001.BIN", len(ULG))]
            ev = await ftp(conn, client, "start_download", "/APM/LOGS/00000001.BIN")
            assert isinstance(ev, DownloadComplete)
            assert ev.data == ULG


def test_param_pck_shares_name_prefixes_types_and_pads_block_boundaries() -> None:
    from mavswarm.mavlink.params import Param

    params = [
        Param("WPNAV_SPEED", 500.0),
        Param("WPNAV_SPEED_UP", 250.0),
        Param("WPNAV_SPEED_UP", 1.0),  # an equal name still carries one byte
        Param("FS_EKF_ACTION", 300, mav.MAV_PARAM_TYPE_INT8),  # saturated to int8
        Param("BATT_CAPACITY", 5200, mav.MAV_PARAM_TYPE_INT32),
    ]
    data = ftp_files.pack_params(params)
    assert data[6:8] == bytes([4, (11 - 1) << 4])  # FLOAT, no shared prefix, 11 name bytes
    second = 6 + 2 + 11 + 4
    assert data[second : second + 2] == bytes([4, 11 | (3 - 1) << 4])
    assert data[second + 2 : second + 5] == b"_UP"
    third = second + 2 + 3 + 4
    assert data[third : third + 3] == bytes([4, 13 | 0 << 4]) + b"P"
    fourth = third + 2 + 1 + 4
    assert data[fourth : fourth + 2] == bytes([1, 0 | (13 - 1) << 4])
    assert struct.unpack_from("<b", data, fourth + 2 + 13) == (127,)
    # many parameters: values never straddle a 239-byte block, the reader still decodes all
    many = [Param(f"P{i:03d}_X", float(i)) for i in range(200)]
    data = ftp_files.pack_params(many)
    assert b"\0" in data[6:]  # some padding was needed
    assert decode_param_pck(data) == {f"P{i:03d}_X": float(i) for i in range(200)}


def test_px4_tree_and_unknown_paths() -> None:
    from mavswarm.mavlink.params import Param

    files = ftp_files.px4_files(lambda: [Param("MAV_SYS_ID", 1, mav.MAV_PARAM_TYPE_INT32)])
    root = files.list_dir("/")
    assert root is not None
    assert {e.name for e in root} == {"fs", "etc"}
    assert files.list_dir("/fs/microsd/log") == []
    assert files.list_dir("/nope") is None
    assert files.read("/fs/microsd/nope") is None
    bson = files.read("/fs/microsd/params")
    assert bson == struct.pack("<i", 21) + b"\x10MAV_SYS_ID\0" + struct.pack("<i", 1) + b"\0"


def test_pymavlink_mavftp_reads_ardupilot_params_and_lists() -> None:
    """pymavlink's MAVFTP (ArduPilot's own tools' client: 80-byte bursts) against the stub
    process."""
    mavftp = pytest.importorskip("pymavlink.mavftp")
    from tests.sim.stub_process import stub_process, wait_heartbeat

    with stub_process("--autopilot", "ardupilot", "--param", "WPNAV_SPEED=640") as stub:
        m = stub.client(1)
        wait_heartbeat(m)
        ftp = mavftp.MAVFTP(m, 1, 1)
        got: list[bytes] = []
        ftp.cmd_get(["@PARAM/param.pck"], callback=lambda fh: got.append(fh.read()))
        assert ftp.process_ftp_reply("OpenFileRO", timeout=10).return_code == 0
        (data,) = got
        decoded = mavftp.MAVFTP.ftp_param_decode(data)
        values = {n.decode(): v for n, v, _ in decoded.params}
        assert values["WPNAV_SPEED"] == 640.0
        assert values == pytest.approx(decode_param_pck(data))
        assert ftp.cmd_list(["@MISSION"]).return_code == 0  # it waits for the listing
        assert {e.name for e in ftp.list_result} >= {"mission.dat", "fence.dat", "rally.dat"}
        m.close()
