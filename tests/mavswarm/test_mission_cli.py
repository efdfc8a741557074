"""``mavswarm mission``: upload/download against the SITL stub over loopback, checked with
MAVSDK-Python (``mission_raw`` download and ``import_qgroundcontrol_mission``) and on the stub
side; a refused upload and a bad file leave the previous mission; ``show``; ``plan``."""

from __future__ import annotations

import asyncio
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import FENCE, RALLY, MissionItem
from mavswarm.mission_cli import mission_main
from mavswarm.qgcplan import (
    ARDUPILOT,
    PX4,
    MissionPlan,
    first_difference,
    format_plan,
    parse_plan,
    read_mission_file,
    write_mission_file,
)
from mavswarm.scenario import Home
from sim.swarm import SwarmConfig, specs_for
from tests.sim.sim_helpers import RunningSim, running_sim, wait_until

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402

T = 20.0
REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT


def sample_plan(home: Home, n_wp: int = 3, alt_m: float = 6.0) -> MissionPlan:
    """Takeoff, speed, n waypoints (NaN yaw), land; a fence polygon and circle; a rally point."""
    lat0, lon0 = home.lat_deg, home.lon_deg
    items = [
        MissionItem(
            frame=REL,
            command=mav.MAV_CMD_NAV_TAKEOFF,
            param4=math.nan,
            x=round(lat0 * 1e7),
            y=round(lon0 * 1e7),
            z=alt_m,
        ),
        MissionItem(
            frame=mav.MAV_FRAME_MISSION,
            command=mav.MAV_CMD_DO_CHANGE_SPEED,
            param1=1.0,
            param2=2.5,
            param3=-1.0,
        ),
    ]
    for k in range(n_wp):
        items.append(
            MissionItem(
                frame=REL,
                command=mav.MAV_CMD_NAV_WAYPOINT,
                param2=0.5,
                param4=math.nan,
                x=round((lat0 + 2e-5 * (k + 1)) * 1e7),
                y=round((lon0 + 1e-5 * k) * 1e7),
                z=alt_m + k,
            )
        )
    items.append(MissionItem(frame=REL, command=mav.MAV_CMD_NAV_LAND, x=items[-1].x, y=items[-1].y))
    g = mav.MAV_FRAME_GLOBAL
    corners = [(-1e-3, -1e-3), (1e-3, -1e-3), (1e-3, 1e-3), (-1e-3, 1e-3)]
    fence = [
        MissionItem(
            frame=g,
            command=mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            autocontinue=0,
            param1=4.0,
            x=round((lat0 + a) * 1e7),
            y=round((lon0 + b) * 1e7),
        )
        for a, b in corners
    ]
    fence.append(
        MissionItem(
            frame=g,
            command=mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
            autocontinue=0,
            param1=5.0,
            x=round((lat0 + 5e-4) * 1e7),
            y=round((lon0 + 5e-4) * 1e7),
        )
    )
    rally = [
        MissionItem(
            frame=REL,
            command=mav.MAV_CMD_NAV_RALLY_POINT,
            autocontinue=0,
            x=round((lat0 - 2e-4) * 1e7),
            y=round(lon0 * 1e7),
            z=15.0,
        )
    ]
    plan = MissionPlan(
        items=tuple(items), home=home, fence=tuple(fence), rally=tuple(rally), firmware_type=PX4
    )
    return parse_plan(format_plan(plan))  # numbered as read from a file


def home_of(sim: RunningSim) -> Home:
    geo = sim.swarm.geo
    return Home(geo.lat0_deg, geo.lon0_deg, geo.alt0_m)


async def cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = await asyncio.to_thread(mission_main, list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def from_raw(r: Any) -> MissionItem:
    return MissionItem(
        seq=r.seq,
        frame=r.frame,
        command=r.command,
        current=r.current,
        autocontinue=r.autocontinue,
        param1=r.param1,
        param2=r.param2,
        param3=r.param3,
        param4=r.param4,
        x=r.x,
        y=r.y,
        z=r.z,
        mission_type=r.mission_type,
    )


async def mavsdk_system(url: str) -> tuple[Mavsdk, Any]:
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await m.__aenter__()
    await m.add_any_connection(url)
    system = await m.first_autopilot(timeout_s=T)
    return m, system


@pytest.mark.timeout(90)
async def test_upload_read_by_mavsdk_and_downloaded_back(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    async with running_sim(1, "px4", speedup=1.0, api=True) as sim:
        plan = sample_plan(home_of(sim))
        path = tmp_path / "one.plan"
        write_mission_file(path, plan)
        url = f"udpin:127.0.0.1:{sim.gcs_port}"
        rc, out, err = await cli(
            capsys, "upload", str(path), "--connect", url, "--fence", "--rally"
        )
        assert rc == 0, out + err
        assert "vehicle 1: mission item 1/" in out  # progress while the vehicle pulls items
        for what in ("mission", "geofence", "rally points"):
            assert f"vehicle 1: {what} accepted and read back identical" in out
        node = sim.swarm.nodes[0]
        sent = plan.vehicle_items(PX4)
        assert first_difference(sent, node.mission.items()) is None

        m, system = await mavsdk_system(f"udpin://127.0.0.1:{sim.api_base}")
        try:
            raw = MissionRawAsync(system)
            got = [from_raw(r) for r in await asyncio.wait_for(raw.download_mission(), T)]
            assert first_difference(sent, got) is None
            fence = [from_raw(r) for r in await asyncio.wait_for(raw.download_geofence(), T)]
            assert first_difference(plan.fence, fence) is None
            rally = [from_raw(r) for r in await asyncio.wait_for(raw.download_rallypoints(), T)]
            assert first_difference(plan.rally, rally) is None
            # MAVSDK's own .plan reader gives the items ours does (PX4: no home item)
            data = await asyncio.wait_for(raw.import_qgroundcontrol_mission(str(path)), T)
            assert first_difference(sent, [from_raw(r) for r in data.mission_items]) is None
            assert first_difference(plan.fence, [from_raw(r) for r in data.geofence_items]) is None
            assert first_difference(plan.rally, [from_raw(r) for r in data.rally_items]) is None
            assert all(r.mission_type == FENCE for r in data.geofence_items)
            assert all(r.mission_type == RALLY for r in data.rally_items)
        finally:
            await m.__aexit__(None, None, None)

        out_plan = tmp_path / "back.plan"
        rc, out, err = await cli(capsys, "download", "--connect", url, "--out", str(out_plan))
        assert rc == 0, out + err
        back = read_mission_file(out_plan)
        assert first_difference(plan.items, back.items) is None
        assert first_difference(plan.fence, back.fence) is None
        assert first_difference(plan.rally, back.rally) is None
        assert back.home is not None  # PX4: from HOME_POSITION
        assert back.home.lat_deg == pytest.approx(plan.home.lat_deg, abs=1e-5)  # type: ignore[union-attr]


@pytest.mark.timeout(120)
async def test_swarm_directory_refusal_and_bad_file_keep_the_mission(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = SwarmConfig(vehicles=specs_for(2, ["ardupilot", "px4"]), speedup=1.0)
    async with running_sim(2, cfg=cfg) as sim:
        home = home_of(sim)
        url = f"udpin:127.0.0.1:{sim.gcs_port}"
        plans = {1: sample_plan(home, 2), 2: sample_plan(home, 4, alt_m=8.0)}
        swarm_dir = tmp_path / "swarm"
        swarm_dir.mkdir()
        write_mission_file(swarm_dir / "1.plan", plans[1])
        write_mission_file(swarm_dir / "2.waypoints", plans[2])
        (swarm_dir / "notes.txt").write_text("not a mission: its name is no system id\n")
        rc, out, err = await cli(capsys, "upload", str(swarm_dir), "--connect", url)
        assert rc == 0, out + err
        assert "uploaded to 2 of 2 vehicle(s)" in out
        assert "vehicle 1: the file's geofence (5 items) not uploaded: add --fence" in out
        ap, px4 = (n.mission.items() for n in sim.swarm.nodes)
        assert len(ap) == len(plans[1].items) + 1  # ArduPilot: home is item 0
        assert first_difference(plans[1].vehicle_items(ARDUPILOT), ap, skip_first=True) is None
        assert (ap[0].x, ap[0].y) == (round(home.lat_deg * 1e7), round(home.lon_deg * 1e7))
        assert first_difference(plans[2].vehicle_items(PX4), px4) is None
        assert sim.swarm.nodes[0].mission.items(FENCE) == ()

        down = tmp_path / "down"
        rc, out, err = await cli(
            capsys, "download", "--connect", url, "--all", "--out", str(down), "--format", "wpl"
        )
        assert rc == 0, out + err
        for sysid in (1, 2):
            back = read_mission_file(down / f"{sysid}.waypoints")
            assert first_difference(plans[sysid].items, back.items) is None

        # refused by the vehicle: NAV_WAYPOINT in a body frame (the stub's validator answers
        # MAV_MISSION_UNSUPPORTED_FRAME, as ArduPilot does for frames it cannot fly)
        doc = format_plan(plans[1]).replace('"frame": 3', '"frame": 8', 1)
        refused = tmp_path / "refused.plan"
        refused.write_text(doc)
        rc, out, err = await cli(capsys, "upload", str(refused), "--connect", url, "--sysid", "1")
        assert rc == 1
        assert "MAV_MISSION_UNSUPPORTED_FRAME" in err
        assert "keeps its previous mission" in err
        assert sim.swarm.nodes[0].mission.items() == ap

        # a bad file: exit 2 with one line naming file and field, nothing sent
        bad = tmp_path / "bad.plan"
        bad.write_text(format_plan(plans[1]).replace('"command": 16', '"command": 9999', 1))
        rc, out, err = await cli(capsys, "upload", str(bad), "--connect", url, "--sysid", "1")
        assert rc == 2
        assert err.strip().count("\n") == 0
        assert f"{bad}: mission.items[2].command: unknown command id 9999" in err
        assert "Traceback" not in err
        assert "uploading" not in out
        rc, out, err = await cli(
            capsys,
            "download",
            "--connect",
            url,
            "--sysid",
            "1",
            "--out",
            str(tmp_path / "after.plan"),
        )
        assert rc == 0, out + err
        after = read_mission_file(tmp_path / "after.plan")
        assert first_difference(plans[1].items, after.items) is None  # the previous mission

        # one file to several vehicles: each gets it in its autopilot's layout
        rc, out, err = await cli(
            capsys, "upload", str(swarm_dir / "2.waypoints"), "--connect", url, "--sysid", "1", "2"
        )
        assert rc == 0, out + err
        ap, px4 = (n.mission.items() for n in sim.swarm.nodes)
        assert first_difference(plans[2].vehicle_items(ARDUPILOT), ap, skip_first=True) is None
        assert first_difference(plans[2].vehicle_items(PX4), px4) is None


BAD_FILES = {
    "empty.plan": ("", "empty file"),
    "text.plan": ("QGC WPL 110\n", "not JSON"),
    "mission.plan": ('{"fileType": "Mission", "version": 1}', 'fileType: expected "Plan"'),
    "lat.waypoints": (
        "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.3\t8.5\t488\t1\n"
        "1\t0\t3\t16\t0\t0\t0\t0\t123.4\t8.5\t5\t1\n",
        "line 3",
    ),
    "cmd.waypoints": (
        "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.3\t8.5\t488\t1\n"
        "1\t0\t3\t4242\t0\t0\t0\t0\t47.3\t8.5\t5\t1\n",
        "unknown command id 4242",
    ),
}


def test_show_and_bad_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "good.plan"
    write_mission_file(good, sample_plan(Home(47.397742, 8.545594, 488.0), 2))
    assert mission_main(["show", str(good)]) == 0
    out = capsys.readouterr().out
    assert "NAV_TAKEOFF" in out
    assert "DO_CHANGE_SPEED" in out
    assert "2.5" in out  # the speed column
    assert "geofence: 5 items" in out
    assert "path length:" in out
    (tmp_path / "dir.plan").mkdir()
    cases = {**BAD_FILES, "dir.plan": (None, "cannot read")}
    for name, (text, problem) in cases.items():
        if text is not None:
            (tmp_path / name).write_text(text)
        assert mission_main(["show", str(tmp_path / name)]) == 2, name
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err
        assert name in err
        assert problem in err
        assert "Traceback" not in err


TINY = {
    "name": "tiny",
    "dims": 2,
    "home": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0},
    "area": {"min": [0.0, 0.0], "max": [12.0, 12.0]},
    "obstacles": [{"type": "box", "min": [4.0, 4.0], "max": [7.0, 7.0]}],
    "vehicles": [
        {"system_id": 1, "spawn": [1.0, 1.0], "autopilot": "ardupilot"},
        {"system_id": 2, "spawn": [1.0, 10.0], "autopilot": "px4"},
    ],
    "pois": [
        {"position": [10.0, 2.0], "priority": "high"},
        {"position": [10.0, 10.0]},
        {"position": [2.0, 6.0]},
    ],
    "params": {"cruise_alt_m": 5.0},
}


def test_plan_writes_one_mission_per_vehicle(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = tmp_path / "tiny.json"
    scenario.write_text(json.dumps(TINY))
    out_dir = tmp_path / "out"
    rc = mission_main(["plan", str(scenario), "--policy", "nearest", "--out", str(out_dir)])
    out = capsys.readouterr().out
    assert rc == 0, out
    for sysid, firmware in ((1, ARDUPILOT), (2, PX4)):
        plan = read_mission_file(out_dir / f"{sysid}.plan")
        wpl = read_mission_file(out_dir / f"{sysid}.waypoints")
        assert first_difference(plan.items, wpl.items) is None
        assert plan.firmware_type == firmware
        assert plan.items[0].command == mav.MAV_CMD_NAV_TAKEOFF
        assert plan.items[-1].command == mav.MAV_CMD_NAV_LAND
        wps = [it for it in plan.items if it.command == mav.MAV_CMD_NAV_WAYPOINT]
        assert len(wps) >= 1
        assert all(math.isnan(w.param4) == (firmware == PX4) for w in wps)  # PX4: keep yaw
        assert all(w.z == 5.0 for w in wps)
    assert (out_dir / "plan.png").stat().st_size > 0


def test_plan_by_default_flies_the_best_assignment_and_says_which(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The default --policy auto runs the policy, the local search, with several drones the
    neural makespan decoder, and OR-Tools within the budget and prints the winner and every
    candidate (mavswarm.assign.best)."""
    scenario = tmp_path / "tiny.json"
    scenario.write_text(json.dumps(TINY))
    rc = mission_main(
        ["plan", str(scenario), "--assign-budget-s", "3", "--out", str(tmp_path / "out")]
    )
    out = capsys.readouterr().out
    assert rc == 0, out
    line = next(ln for ln in out.splitlines() if ln.startswith("[assign]"))
    assert "(of: pointer greedy+aug8 +2-opt/or-opt" in line
    assert "min-max local-search" in line
    assert "OR-Tools" in line
    winner = line.removeprefix("[assign] ").split(" (of:")[0]
    assert winner in line.split("(of:")[1]


MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")


@pytest.mark.timeout(90)
async def test_mavproxy_wp_save_returns_what_we_uploaded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    async with running_sim(1, "ardupilot", speedup=1.0) as sim:
        plan = sample_plan(home_of(sim), 3)
        path = tmp_path / "m.waypoints"
        write_mission_file(path, plan)
        rc, out, err = await cli(
            capsys, "upload", str(path), "--connect", f"udpin:127.0.0.1:{sim.gcs_port}"
        )
        assert rc == 0, out + err
        saved = tmp_path / "saved.txt"
        cmd = [
            sys.executable,
            MAVPROXY,
            f"--master=udpout:127.0.0.1:{sim.local_port(1)}",
            "--daemon",
            "--non-interactive",
            "--default-modules=wp",
            f"--state-basedir={tmp_path}",
            f"--logfile={tmp_path / 'mav.tlog'}",
            f"--cmd=set target_system 1; set target_component 1; wp save {saved}",
        ]
        proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            await wait_until(
                lambda: (
                    saved.exists() and len(saved.read_text().splitlines()) == len(plan.items) + 2
                ),
                40,
                "MAVProxy's wp save",
            )
        finally:
            proc.terminate()
            try:
                await asyncio.to_thread(proc.communicate, None, 10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
    theirs = read_mission_file(saved)  # MAVProxy writes 6 decimals (%f)
    assert len(theirs.items) == len(plan.items)
    for a, b in zip(theirs.items, plan.items, strict=True):
        assert (a.command, a.frame, a.autocontinue) == (b.command, b.frame, b.autocontinue)
        assert abs(a.x - b.x) <= 5
        assert abs(a.y - b.y) <= 5
        assert a.z == pytest.approx(b.z)
        assert a.param2 == pytest.approx(b.param2)
        assert math.isnan(a.param4) == math.isnan(b.param4)
    assert theirs.home is not None
    assert theirs.home.lat_deg == pytest.approx(home_of(sim).lat_deg, abs=1e-5)
