"""Flows of the MAVSDK-Python examples that talk to components and services beyond flight:
calibration, camera and its settings, gimbal, gripper, winch, MAVLink FTP, log download, the
IMU stream, ADS-B, the shell (examples/*.py of mavlink/MAVSDK-Python 3.15.3), and the two
that need hardware or no vehicle (n/a)."""

from __future__ import annotations

import tempfile
from pathlib import Path

from mavsdk.asyncio.plugins.calibration import CalibrationAsync
from mavsdk.asyncio.plugins.camera import CameraAsync
from mavsdk.asyncio.plugins.ftp import FtpAsync
from mavsdk.asyncio.plugins.gimbal import GimbalAsync
from mavsdk.asyncio.plugins.gripper import GripperAsync
from mavsdk.asyncio.plugins.log_files import LogFilesAsync
from mavsdk.asyncio.plugins.shell import ShellAsync
from mavsdk.asyncio.plugins.transponder import TransponderAsync
from mavsdk.asyncio.plugins.winch import WinchAsync
from mavsdk.plugins.camera import Mode, Setting
from mavsdk.plugins.gimbal import ControlMode, GimbalMode, SendMode
from mavsdk.plugins.shell import Device
from mavsdk.plugins.telemetry import FlightMode

from tests.sim.mavsdk_flows.base import Flow, FlowContext, FlowFailed, not_run, wait_landed

CALIBRATION_TIMEOUT_S = 30.0


async def calibration(ctx: FlowContext) -> None:
    """examples/calibration.py: gyro, accelerometer, magnetometer and level-horizon
    calibration, each run to its end with its progress printed."""
    cal = ctx.plugin(CalibrationAsync)
    done: list[str] = []
    for name, gen in (
        ("gyro", cal.calibrate_gyro),
        ("accelerometer", cal.calibrate_accelerometer),
        ("magnetometer", cal.calibrate_magnetometer),
        ("level_horizon", cal.calibrate_level_horizon),
    ):
        ctx.step = f"calibration.calibrate_{name}"

        async def run(g: object = gen) -> None:
            async for _result, _progress in g():  # type: ignore[operator]
                pass

        await ctx.call(ctx.step, run(), CALIBRATION_TIMEOUT_S)
        done.append(name)
    ctx.results["calibrated"] = done


async def first_camera(ctx: FlowContext) -> int:
    """MAVSDK 4's camera calls name the camera: the first one of camera_list."""
    cams = await ctx.first(
        "camera.camera_list",
        ctx.plugin(CameraAsync).subscribe_camera_list(),
        lambda c: bool(c.cameras),
        10.0,
    )
    comp = int(cams.cameras[0].component_id)
    ctx.results["camera_component_id"] = comp
    return comp


async def camera(ctx: FlowContext) -> None:
    """examples/camera.py: mode and status printers, set_mode(PHOTO), 2 s, take_photo."""
    cam = ctx.plugin(CameraAsync)
    comp = await first_camera(ctx)
    await ctx.call("camera.set_mode PHOTO", cam.set_mode(comp, Mode.PHOTO))
    await ctx.sleep(2.0)
    await ctx.call("camera.take_photo", cam.take_photo(comp))
    mode = await ctx.first("camera.mode", cam.subscribe_mode())
    ctx.results["mode"] = mode.mode.name
    await ctx.first("camera.storage", cam.subscribe_storage())


async def camera_params(ctx: FlowContext) -> None:
    """examples/camera_params.py without its keyboard: print mode, current settings and
    possible options, then what the user would choose: set_mode(VIDEO) and the first option of
    the first setting that has options (set_setting)."""
    cam = ctx.plugin(CameraAsync)
    comp = await first_camera(ctx)
    await ctx.first("camera.mode", cam.subscribe_mode())
    cur = await ctx.first("camera.current_settings", cam.subscribe_current_settings())
    opts = await ctx.first(
        "camera.possible_setting_options", cam.subscribe_possible_setting_options()
    )
    ctx.results["settings"] = len(cur.current_settings)
    await ctx.call("camera.set_mode VIDEO", cam.set_mode(comp, Mode.VIDEO))
    choice = next((o for o in opts.setting_options if o.options), None)
    if choice is None:
        raise FlowFailed(
            "the camera offers no setting with options (at camera.possible_setting_options)"
        )
    setting = Setting(choice.setting_id, "", choice.options[0], False)
    await ctx.call(f"camera.set_setting {choice.setting_id}", cam.set_setting(comp, setting))


async def gimbal(ctx: FlowContext) -> None:
    """examples/gimbal.py: the gimbal list (5 s), then per gimbal take_control(PRIMARY), angles
    and rates (pitch down, yaw right, rates), a region of interest, release_control."""
    gb = ctx.plugin(GimbalAsync)
    lst = await ctx.first(
        "gimbal.gimbal_list", gb.subscribe_gimbal_list(), lambda g: bool(g.gimbals), 5.0
    )
    ctx.results["gimbals"] = len(lst.gimbals)
    follow, once, stream = GimbalMode.YAW_FOLLOW, SendMode.ONCE, SendMode.STREAM
    for g in lst.gimbals:
        gid = g.gimbal_id
        await ctx.call("gimbal.take_control", gb.take_control(gid, ControlMode.PRIMARY))
        for kind, (r, p, y), mode, wait_s in (
            ("angles", (0, 0, 0), once, 2.0),
            ("angles", (0, -90, 0), once, 4.0),
            ("angles", (0, 0, 0), once, 4.0),
            ("rates", (0, 5, 0), stream, 4.0),
            ("angles", (0, 0, 0), once, 4.0),
            ("angles", (0, 0, 90), once, 4.0),
            ("angles", (0, 0, 0), once, 4.0),
            ("rates", (0, 0, -5), stream, 4.0),
            ("angles", (0, 0, 0), once, 4.0),
        ):
            if kind == "angles":
                await ctx.call("gimbal.set_angles", gb.set_angles(gid, r, p, y, follow, mode))
            else:
                await ctx.call(
                    "gimbal.set_angular_rates", gb.set_angular_rates(gid, r, p, y, follow, mode)
                )
            await ctx.sleep(wait_s)
        await ctx.call(
            "gimbal.set_roi_location", gb.set_roi_location(gid, 47.39743832, 8.5463316, 488)
        )
        await ctx.sleep(4.0)
        await ctx.call("gimbal.set_angles", gb.set_angles(gid, 0, 0, 0, follow, once))
        await ctx.sleep(4.0)
        await ctx.call("gimbal.release_control", gb.release_control(gid))


async def gripper(ctx: FlowContext) -> None:
    """examples/gripper.py: grab(instance 1), 1 s, release(instance 1)."""
    gr = ctx.plugin(GripperAsync)
    await ctx.call("gripper.grab", gr.grab(1))
    await ctx.sleep(1.0)
    await ctx.call("gripper.release", gr.release(1))


async def winch(ctx: FlowContext) -> None:
    """examples/winch.py: load_payload(instance 1)."""
    await ctx.call("winch.load_payload", ctx.plugin(WinchAsync).load_payload(1))


# examples/ftp_download_file.py fetches /etc/extras/px4_io-v2_default.bin, the PX4IO
# co-processor's firmware on NuttX boards that have one (not on SITL); the flow fetches a file
# every PX4 has, its parameter file on the SD card, and on ArduPilot the parameters as the
# virtual file @PARAM/param.pck (AP_Filesystem_Param)
FTP_FILES = {"px4": "/fs/microsd/params", "ardupilot": "@PARAM/param.pck"}


async def ftp_download_file(ctx: FlowContext) -> None:
    """examples/ftp_download_file.py: ftp.download of one file (no burst), progress printed."""
    ftp = ctx.plugin(FtpAsync)
    path = FTP_FILES[ctx.autopilot]
    with tempfile.TemporaryDirectory() as out:
        ctx.step = "ftp.download"

        async def run() -> None:
            async for _result, progress in ftp.download(path, out, False):
                ctx.results["total_bytes"] = max(
                    ctx.results.get("total_bytes", 0), progress.total_bytes
                )

        await ctx.call("ftp.download", run(), 30.0)
        local = Path(out) / Path(path).name
        ctx.results["local_size"] = size = local.stat().st_size if local.exists() else 0
        ctx.check(size > 0, f"nothing written to {local.name}")


async def ftp_list_dir(ctx: FlowContext) -> None:
    """examples/ftp_list_dir.py: ftp.list_directory("/")."""
    listing = await ctx.call("ftp.list_directory", ctx.plugin(FtpAsync).list_directory("/"))
    entries = [(e.name, e.entry_type.name, e.size_bytes) for e in listing.entries]
    ctx.results["entries"] = entries
    ctx.check(bool(entries), "the root directory lists nothing")


async def logfile_download(ctx: FlowContext) -> None:
    """examples/logfile_download.py: log_files.get_entries, then each entry downloaded to
    log-<date>.ulog with its progress printed."""
    lf = ctx.plugin(LogFilesAsync)
    entries = await ctx.call("log_files.get_entries", lf.get_entries())
    ctx.results["entries"] = len(entries)
    sizes: list[int] = []
    with tempfile.TemporaryDirectory() as out:
        for entry in entries:
            name = Path(out) / f"log-{entry.date.replace(':', '-')}.ulog"

            async def run(e: object = entry, n: Path = name) -> None:
                async for _result, _progress in lf.download_log_file(e, str(n)):
                    pass

            await ctx.call(f"log_files.download_log_file {entry.id}", run(), 60.0)
            sizes.append(name.stat().st_size if name.exists() else -1)
    ctx.results["sizes"] = sizes


async def fly_once(ctx: FlowContext) -> None:
    """Setup of logfile_download, whose vehicle has flown before: arm, take off, land, and wait
    for the disarm that closes the log (PX4 SDLOG_MODE 0, ArduCopter LOG_DISARMED 0). In a
    session shared with an earlier flight it first waits until that one has disarmed, and
    leaves the LAND / RTL mode it ended in (neither autopilot arms there) for Hold."""
    await ctx.first(
        "setup: telemetry.armed (disarmed)", ctx.telemetry.subscribe_armed(), lambda a: not a, 60.0
    )
    mode = await ctx.first("setup: telemetry.flight_mode", ctx.telemetry.subscribe_flight_mode())
    if mode in (FlightMode.LAND, FlightMode.RETURN_TO_LAUNCH):
        await ctx.call("setup: action.hold", ctx.action.hold())
    await ctx.wait_healthy()
    await ctx.call("setup: action.arm", ctx.action.arm())
    await ctx.call("setup: action.takeoff", ctx.action.takeoff())
    await ctx.sleep(5.0)
    await ctx.call("setup: action.land", ctx.action.land())
    await wait_landed(ctx)
    await ctx.first(
        "setup: telemetry.armed (disarmed)", ctx.telemetry.subscribe_armed(), lambda a: not a, 30.0
    )
    ctx.results.clear()


async def highres_imu(ctx: FlowContext) -> None:
    """examples/highres_imu.py: set_rate_imu(200 Hz), then telemetry.imu (HIGHRES_IMU)."""
    await ctx.call("telemetry.set_rate_imu", ctx.telemetry.set_rate_imu(200.0))
    imu = await ctx.first("telemetry.imu", ctx.telemetry.subscribe_imu(), timeout_s=10.0)
    ctx.results["accel_down_m_s2"] = imu.acceleration_frd.down_m_s2


async def transponder(ctx: FlowContext) -> None:
    """examples/transponder.py: print transponder (ADSB_VEHICLE) updates; the flow waits 10 s
    for one."""
    tr = ctx.plugin(TransponderAsync)
    v = await ctx.first("transponder.transponder", tr.subscribe_transponder(), timeout_s=10.0)
    ctx.results["icao_address"] = v.icao_address


async def shell(ctx: FlowContext) -> None:
    """examples/shell.py: print shell.receive output, send what the user types: here "ver all"
    (NuttX shell, SERIAL_CONTROL), and wait 10 s for an answer."""
    sh = ctx.plugin(ShellAsync)
    got: list[str] = []

    async def observe() -> None:
        async for out in sh.subscribe_receive():
            got.append(out.data)

    ctx.background(observe())
    await ctx.call("shell.send", sh.send("ver all\n", Device.SHELL))
    loop_s = 0.0
    while not got and loop_s < 10.0:
        await ctx.wall_sleep(0.2)
        loop_s += 0.2
    ctx.step = "shell.receive"
    if not got:
        raise TimeoutError("no shell output")
    ctx.results["output"] = "".join(got)[:200]


FLOWS = (
    Flow(
        "calibration",
        "gyro, accel, mag, level (calibration)",
        calibration,
        150,
        not_applicable=(
            (
                "ardupilot",
                "MAVSDK's calibration plugin answers UNSUPPORTED itself on ArduPilot "
                "(calibration_impl.cpp: PX4's [cal] dialogue only)",
            ),
        ),
    ),
    Flow(
        "camera", "set_mode, take_photo, mode, status (camera)", camera, 40, stub_args=("--camera",)
    ),
    Flow(
        "camera_params",
        "mode, settings, set_setting (camera)",
        camera_params,
        40,
        stub_args=("--camera",),
    ),
    Flow(
        "gimbal",
        "take_control, set_angles, set_angular_rates, set_roi_location (gimbal)",
        gimbal,
        60,
    ),
    Flow("gripper", "grab, release (gripper)", gripper, 30),
    Flow("winch", "load_payload (winch)", winch, 30),
    Flow("ftp_download_file", "download (ftp)", ftp_download_file, 40),
    Flow("ftp_list_dir", "list_directory (ftp)", ftp_list_dir, 30),
    Flow(
        "logfile_download",
        "a flight first; get_entries, download_log_file (log_files)",
        logfile_download,
        120,
        setup=fly_once,
    ),
    Flow("highres_imu", "set_rate_imu, imu (telemetry)", highres_imu, 30),
    Flow("transponder", "transponder (transponder)", transponder, 30),
    Flow(
        "shell",
        "send, receive (shell)",
        shell,
        30,
        not_applicable=(
            (
                "ardupilot",
                "the MAVLink shell is PX4's NuttX shell; ArduPilot has none over SERIAL_CONTROL",
            ),
        ),
    ),
    Flow(
        "rtk_base_ublox",
        "reads a u-blox base on a serial port, forwards RTCM (rtk, telemetry.gps_info)",
        not_run,
        not_applicable=tuple(
            (ap, "needs a u-blox receiver on a serial port; its MAVSDK call is rtcm's")
            for ap in ("px4", "ardupilot")
        ),
    ),
    Flow(
        "show_debug_output",
        "connects to an invalid URL to show mavsdk's log",
        not_run,
        not_applicable=tuple(
            (ap, "talks to no vehicle (an invalid connection string)")
            for ap in ("px4", "ardupilot")
        ),
    ),
)
