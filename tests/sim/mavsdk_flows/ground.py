"""Flows of the MAVSDK-Python examples that stay on the ground: telemetry subscriptions,
version and parameters, parameter upload, MAVLink passthrough, status text, tune, RTCM, fence,
raw mission upload and the QGC plan import (examples/*.py of mavlink/MAVSDK-Python 3.15.3)."""

from __future__ import annotations

import base64
import json
import math

from mavsdk.asyncio.plugins.geofence import GeofenceAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.rtk import RtkAsync
from mavsdk.asyncio.plugins.server_utility import ServerUtilityAsync
from mavsdk.asyncio.plugins.tune import TuneAsync
from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon
from mavsdk.plugins.mavlink_direct import MavlinkMessage
from mavsdk.plugins.mission_raw import MissionItem as RawItem
from mavsdk.plugins.rtk import RtcmData
from mavsdk.plugins.server_utility import StatusTextType
from mavsdk.plugins.tune import SongElement, TuneDescription

from tests.sim.mavsdk_flows.base import HOME_LAT_DEG, HOME_LON_DEG, Flow, FlowContext


async def telemetry(ctx: FlowContext) -> None:
    """examples/telemetry.py: battery, gps_info, in_air and position, each printed."""
    bat = await ctx.first("telemetry.battery", ctx.telemetry.subscribe_battery())
    gps = await ctx.first("telemetry.gps_info", ctx.telemetry.subscribe_gps_info())
    in_air = await ctx.first("telemetry.in_air", ctx.telemetry.subscribe_in_air())
    pos = await ctx.first("telemetry.position", ctx.telemetry.subscribe_position())
    ctx.results.update(
        battery_remaining=bat.remaining_percent,
        satellites=gps.num_satellites,
        fix_type=gps.fix_type.name,
        in_air=in_air,
        latitude_deg=pos.latitude_deg,
        longitude_deg=pos.longitude_deg,
    )


async def telemetry_flight_mode(ctx: FlowContext) -> None:
    """examples/telemetry_flight_mode.py: print telemetry.flight_mode updates."""
    mode = await ctx.first("telemetry.flight_mode", ctx.telemetry.subscribe_flight_mode())
    ctx.results["flight_mode"] = mode.name


async def telemetry_is_armed_is_in_air(ctx: FlowContext) -> None:
    """examples/telemetry_is_armed_is_in_air.py: print telemetry.armed and telemetry.in_air."""
    ctx.results["armed"] = await ctx.first("telemetry.armed", ctx.telemetry.subscribe_armed())
    ctx.results["in_air"] = await ctx.first("telemetry.in_air", ctx.telemetry.subscribe_in_air())


async def telemetry_status_text(ctx: FlowContext) -> None:
    """examples/telemetry_status_text.py: print telemetry.status_text as it comes. The example
    listens until interrupted; the flow listens for 5 s while the vehicle arms (and disarms)
    so that the autopilot has something to say."""
    texts: list[str] = []

    async def listen() -> None:
        async for st in ctx.telemetry.subscribe_status_text():
            texts.append(f"{st.type.name}: {st.text}")

    ctx.background(listen())
    await ctx.sleep(0.5)
    await ctx.call("action.arm", ctx.action.arm())
    await ctx.sleep(2.0)
    await ctx.call("action.disarm", ctx.action.disarm())
    await ctx.sleep(2.5)
    ctx.results["status_texts"] = texts


async def firmware_version(ctx: FlowContext) -> None:
    """examples/firmware_version.py: info.get_version."""
    v = await ctx.call("info.get_version", ctx.plugin(InfoAsync).get_version())
    ctx.results["flight_sw"] = f"{v.flight_sw_major}.{v.flight_sw_minor}.{v.flight_sw_patch}"
    ctx.results["flight_sw_git_hash"] = v.flight_sw_git_hash


async def all_params(ctx: FlowContext) -> None:
    """examples/all_params.py: param.get_all_params, every int and float parameter printed."""
    p = await ctx.call("param.get_all_params", ctx.param.get_all_params(), 40.0)
    ctx.results["int_params"] = {q.name: q.value for q in p.int_params}
    ctx.results["float_params"] = {q.name: q.value for q in p.float_params}
    ctx.check(len(p.int_params) + len(p.float_params) > 0, "no parameters")


# upload_params reads a QGC parameter file (vehicle, component, name, value, type per line);
# the flow's files set values inside the stub's ranges and different from its defaults
PARAM_FILES = {
    "px4": "# Onboard parameters\n1\t1\tMPC_XY_CRUISE\t4.5\t9\n1\t1\tCOM_DISARM_LAND\t3.0\t9\n"
    "1\t1\tNAV_DLL_ACT\t2\t6\n",
    "ardupilot": "# Onboard parameters\n1\t1\tWPNAV_SPEED\t800\t9\n1\t1\tRTL_ALT\t2000\t9\n"
    "1\t1\tFS_GCS_ENABLE\t1\t2\n",
}


async def upload_params(ctx: FlowContext) -> None:
    """examples/upload_params.py: get_all_params, wait until not in air, then each line of the
    file written with set_param_int / set_param_float / set_param_custom by its known type."""
    p = await ctx.call("param.get_all_params", ctx.param.get_all_params(), 40.0)
    ints = {q.name for q in p.int_params}
    floats = {q.name for q in p.float_params}
    customs = {q.name for q in p.custom_params}
    await ctx.first("telemetry.in_air", ctx.telemetry.subscribe_in_air(), lambda a: not a)
    written: dict[str, float] = {}
    for line in PARAM_FILES[ctx.autopilot].splitlines():
        if line.startswith("#"):
            continue
        _, _, name, value, _ = line.strip().split("\t")
        if name in ints:
            await ctx.call(f"param.set_param_int {name}", ctx.param.set_param_int(name, int(value)))
        elif name in floats:
            await ctx.call(
                f"param.set_param_float {name}", ctx.param.set_param_float(name, float(value))
            )
        elif name in customs:
            await ctx.call(
                f"param.set_param_custom {name}", ctx.param.set_param_custom(name, value)
            )
        else:
            continue
        written[name] = float(value)
    # read back (the example does not; the flow checks what it wrote)
    back: dict[str, float] = {}
    for name in written:
        if name in ints:
            back[name] = float(
                await ctx.call(f"param.get_param_int {name}", ctx.param.get_param_int(name))
            )
        else:
            back[name] = await ctx.call(
                f"param.get_param_float {name}", ctx.param.get_param_float(name)
            )
    ctx.results["written"], ctx.results["read_back"] = written, back
    ctx.check(len(written) == 3, f"parameters not on the vehicle: {sorted(written)}")


async def mavlink_direct_receive(ctx: FlowContext) -> None:
    """examples/mavlink_direct_receive.py: mavlink_direct.message("ATTITUDE"), printed as JSON."""
    md = ctx.plugin(MavlinkDirectAsync)
    msg = await ctx.first("mavlink_direct.message ATTITUDE", md.subscribe_message("ATTITUDE"))
    fields = json.loads(msg.fields_json)
    ctx.results.update(message=msg.message_name, system_id=msg.system_id, roll=fields["roll"])


AIRSPEED_XML = """<mavlink><messages>
<message id="295" name="AIRSPEED"><description>Airspeed.</description>
<field type="uint8_t" name="id" instance="true">Sensor ID.</field>
<field type="float" name="airspeed" units="m/s">Airspeed.</field>
<field type="int16_t" name="temperature" units="cdegC">Temperature.</field>
<field type="float" name="raw_press" units="hPa">Pressure.</field>
<field type="uint8_t" name="flags">Flags.</field>
</message></messages></mavlink>"""


async def mavlink_direct_send(ctx: FlowContext) -> None:
    """examples/mavlink_direct_send.py: load_custom_xml with AIRSPEED (id 295), then 20
    AIRSPEED messages from 245/25 at 10 Hz (a message the stub's dialect may not know)."""
    md = ctx.plugin(MavlinkDirectAsync)
    await ctx.call("mavlink_direct.load_custom_xml", md.load_custom_xml(AIRSPEED_XML))
    for i in range(20):
        fields = {"id": 0, "airspeed": i * 0.5, "temperature": 2000, "raw_press": 1010, "flags": 0}
        msg = MavlinkMessage("AIRSPEED", 245, 25, 0, 0, json.dumps(fields))
        await ctx.call("mavlink_direct.send_message", md.send_message(msg))
        await ctx.wall_sleep(0.1)  # the example's 0.1 s of wall time between sends
    ctx.results["sent"] = 20
    # the vehicle must still be there after the unknown messages
    await ctx.first("telemetry.position", ctx.telemetry.subscribe_position())


async def send_status_message(ctx: FlowContext) -> None:
    """examples/send_status_message.py: server_utility.send_status_text(INFO, "Hello world!")
    once connected."""
    su = ctx.plugin(ServerUtilityAsync)
    await ctx.call(
        "server_utility.send_status_text", su.send_status_text(StatusTextType.INFO, "Hello world!")
    )
    await ctx.first("telemetry.position", ctx.telemetry.subscribe_position())


TUNE = [
    SongElement.DURATION_4,
    SongElement.NOTE_G,
    SongElement.NOTE_A,
    SongElement.NOTE_B,
    SongElement.FLAT,
    SongElement.OCTAVE_UP,
    SongElement.DURATION_1,
    SongElement.NOTE_E,
    SongElement.FLAT,
    SongElement.OCTAVE_DOWN,
    SongElement.DURATION_4,
    SongElement.NOTE_PAUSE,
    SongElement.NOTE_F,
    SongElement.NOTE_G,
    SongElement.NOTE_A,
    SongElement.OCTAVE_UP,
]


async def tune(ctx: FlowContext) -> None:
    """examples/tune.py: tune.play_tune of a short song at tempo 200 (PLAY_TUNE). MAVSDK 4.1.0's
    binding cannot send it: its TuneDescription C struct holds ``song_elements`` as one int,
    so a list raises TypeError in the client before anything is sent."""
    await ctx.call("tune.play_tune", ctx.plugin(TuneAsync).play_tune(TuneDescription(TUNE, 200)))
    await ctx.first("telemetry.position", ctx.telemetry.subscribe_position())


async def rtcm(ctx: FlowContext) -> None:
    """examples/rtcm.py: rtk.send_rtcm_data of one base64 RTCM frame (GPS_RTCM_DATA)."""
    frame = bytes([0xD3, 0x00, 0x13]) + bytes(range(19)) + bytes(3)  # RTCM3 framing, dummy body
    data = RtcmData(base64.b64encode(frame).decode())
    await ctx.call("rtk.send_rtcm_data", ctx.plugin(RtkAsync).send_rtcm_data(data))
    await ctx.first("telemetry.position", ctx.telemetry.subscribe_position())


GEOFENCE_EMPTY_CIRCLE = False


async def geofence(ctx: FlowContext) -> None:
    """examples/geofence.py: read home from telemetry.home, then upload an inclusion square of
    +-0.0001 deg around it with geofence.upload_geofence. The example adds an empty circle
    (centre 0, 0, radius 0) because MAVSDK 3's gRPC API needed one; MAVSDK 4.1 takes an empty
    list and refuses that circle itself (INVALID_ARGUMENT before any MISSION_COUNT is sent:
    ``GEOFENCE_EMPTY_CIRCLE`` True shows it), so the flow sends no circle."""
    home = await ctx.first("telemetry.home", ctx.telemetry.subscribe_home())
    lat, lon = home.latitude_deg, home.longitude_deg
    await ctx.sleep(1.0)
    square = [
        Point(lat - 0.0001, lon - 0.0001),
        Point(lat + 0.0001, lon - 0.0001),
        Point(lat + 0.0001, lon + 0.0001),
        Point(lat - 0.0001, lon + 0.0001),
    ]
    circles = [Circle(Point(0, 0), 0, FenceType.INCLUSION)] if GEOFENCE_EMPTY_CIRCLE else []
    data = GeofenceData([Polygon(square, FenceType.INCLUSION)], circles)
    gf = ctx.plugin(GeofenceAsync)
    await ctx.call("geofence.upload_geofence", gf.upload_geofence(data))
    ctx.results["home"] = (lat, lon)


def _raw(seq: int, lat: float, lon: float, alt: float, current: int = 0) -> RawItem:
    return RawItem(
        seq, 3, 16, current, 1, 0.0, 10.0, 0.0, math.nan, int(lat * 1e7), int(lon * 1e7), alt, 0
    )


async def mission_raw(ctx: FlowContext) -> None:
    """examples/mission_raw.py: mission_raw.upload_mission of two NAV_WAYPOINTs (frame 3,
    acceptance 10 m, 30 m) north of PX4 SITL's home."""
    items = [
        _raw(0, 47.40271757, 8.54285027, 30.0, current=1),
        _raw(1, 47.40271757, 8.54361892, 30.0),
    ]
    raw = ctx.plugin(MissionRawAsync)
    await ctx.call("mission_raw.upload_mission", raw.upload_mission(items))
    down = await ctx.call("mission_raw.download_mission", raw.download_mission())
    ctx.results["downloaded"] = [(d.command, d.x, d.y, d.z) for d in down]


# examples/example-mission.plan is a QGC plan; the flow's own one (same structure: mission
# items, a geofence, rally points) around the stub's home
QGC_PLAN = {
    "fileType": "Plan",
    "groundStation": "QGroundControl",
    "version": 1,
    "geoFence": {"circles": [], "polygons": [], "version": 2},
    "rallyPoints": {
        "points": [[HOME_LAT_DEG + 0.0004, HOME_LON_DEG, 20.0]],
        "version": 2,
    },
    "mission": {
        "cruiseSpeed": 15,
        "firmwareType": 12,
        "hoverSpeed": 5,
        "plannedHomePosition": [HOME_LAT_DEG, HOME_LON_DEG, 488.0],
        "vehicleType": 2,
        "version": 2,
        "items": [
            {
                "type": "SimpleItem",
                "autoContinue": True,
                "command": 22,
                "doJumpId": 1,
                "frame": 3,
                "params": [0, 0, 0, None, HOME_LAT_DEG, HOME_LON_DEG, 15],
            },
            {
                "type": "SimpleItem",
                "autoContinue": True,
                "command": 16,
                "doJumpId": 2,
                "frame": 3,
                "params": [0, 0, 0, None, HOME_LAT_DEG + 0.0003, HOME_LON_DEG + 0.0003, 15],
            },
            {
                "type": "SimpleItem",
                "autoContinue": True,
                "command": 20,
                "doJumpId": 3,
                "frame": 2,
                "params": [0, 0, 0, 0, 0, 0, 0],
            },
        ],
    },
}


async def mission_import(ctx: FlowContext) -> None:
    """examples/mission_import.py: mission_raw.import_qgroundcontrol_mission of a plan, then
    upload_mission of its mission items and upload_rally_points of its rally points."""
    raw = ctx.plugin(MissionRawAsync)
    out = await ctx.call(
        "mission_raw.import_qgroundcontrol_mission",
        raw.import_qgroundcontrol_mission_from_string(json.dumps(QGC_PLAN)),
    )
    ctx.results["mission_items"] = len(out.mission_items)
    ctx.results["rally_items"] = len(out.rally_items)
    await ctx.call("mission_raw.upload_mission", raw.upload_mission(out.mission_items))
    await ctx.call("mission_raw.upload_rally_points", raw.upload_rally_points(out.rally_items))


FLOWS = (
    Flow("telemetry", "battery, gps_info, in_air, position (telemetry)", telemetry, 30),
    Flow("telemetry_flight_mode", "flight_mode (telemetry)", telemetry_flight_mode, 20),
    Flow(
        "telemetry_is_armed_is_in_air",
        "armed, in_air (telemetry)",
        telemetry_is_armed_is_in_air,
        20,
    ),
    Flow("telemetry_status_text", "status_text (telemetry)", telemetry_status_text, 30, 2.0),
    Flow("firmware_version", "get_version (info)", firmware_version, 20),
    Flow("all_params", "get_all_params (param)", all_params, 45),
    Flow(
        "upload_params",
        "get_all_params, set_param_* from a file (param, telemetry.in_air)",
        upload_params,
        60,
    ),
    Flow("mavlink_direct_receive", "message ATTITUDE (mavlink_direct)", mavlink_direct_receive, 20),
    Flow(
        "mavlink_direct_send",
        "load_custom_xml, send_message AIRSPEED (mavlink_direct)",
        mavlink_direct_send,
        30,
    ),
    Flow("send_status_message", "send_status_text (server_utility)", send_status_message, 20),
    Flow("tune", "play_tune (tune)", tune, 20),
    Flow("rtcm", "send_rtcm_data (rtk)", rtcm, 20),
    Flow("geofence", "telemetry.home, upload_geofence (geofence)", geofence, 30),
    Flow("mission_raw", "upload_mission (mission_raw)", mission_raw, 30),
    Flow(
        "mission_import",
        "import_qgroundcontrol_mission, upload_mission, upload_rally_points (mission_raw)",
        mission_import,
        30,
    ),
)
