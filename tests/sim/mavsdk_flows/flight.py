"""Flows of the MAVSDK-Python examples that fly with action, mission, failure, follow_me and
manual_control (examples/*.py of mavlink/MAVSDK-Python 3.15.3): takeoff and land, goto,
orbit, a mission with return, GPS failure injection, Follow Me, manual position control, and
PX4's external-vision parameter automation."""

from __future__ import annotations

import math

from mavsdk.asyncio.plugins.failure import FailureAsync
from mavsdk.asyncio.plugins.follow_me import FollowMeAsync
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
from mavsdk.plugins.action import OrbitYawBehavior
from mavsdk.plugins.failure import FailureType, FailureUnit
from mavsdk.plugins.follow_me import Config, TargetLocation
from mavsdk.plugins.mission import MissionItem, MissionPlan

from tests.sim.mavsdk_flows.base import (
    Flow,
    FlowContext,
    ground_distance_m,
    not_run,
    record_flight_modes,
    wait_landed,
)


async def takeoff_and_land(ctx: FlowContext) -> None:
    """examples/takeoff_and_land.py: health, arm, takeoff, 10 s, land (status texts printed)."""
    texts: list[str] = []

    async def listen() -> None:
        async for st in ctx.telemetry.subscribe_status_text():
            texts.append(st.text)

    ctx.background(listen())
    ctx.track_altitude()
    await ctx.wait_healthy()
    await ctx.call("action.arm", ctx.action.arm())
    await ctx.call("action.takeoff", ctx.action.takeoff())
    await ctx.sleep(10.0)
    await ctx.call("action.land", ctx.action.land())
    ctx.results["status_texts"] = texts
    top = ctx.results.get("max_relative_altitude_m", 0.0)
    ctx.check(top > 1.5, f"the takeoff reached {top:.1f} m")


async def telemetry_takeoff_and_land(ctx: FlowContext) -> None:
    """examples/telemetry_takeoff_and_land.py: altitude and flight-mode printers, health, arm,
    set_takeoff_altitude(10), takeoff, 10 s, land, then wait until landed (in_air)."""
    ctx.track_altitude()
    record_flight_modes(ctx)
    await ctx.wait_healthy()
    await ctx.call("action.arm", ctx.action.arm())
    await ctx.call("action.set_takeoff_altitude", ctx.action.set_takeoff_altitude(10.0))
    await ctx.call("action.takeoff", ctx.action.takeoff())
    await ctx.sleep(10.0)
    await ctx.call("action.land", ctx.action.land())
    await wait_landed(ctx)
    top = ctx.results.get("max_relative_altitude_m", 0.0)
    ctx.check(abs(top - 10.0) < 1.0, f"the takeoff to 10 m reached {top:.1f} m")


GOTO_LAT_DEG, GOTO_LON_DEG = 47.397606, 8.543060  # the example's target, 190 m west of home


async def goto(ctx: FlowContext) -> None:
    """examples/goto.py: health, home AMSL from telemetry.home, arm, takeoff, 1 s,
    goto_location(target, home + 20 m, yaw 0). The example then waits until interrupted; the
    flow waits until the vehicle is within 3 m of the target (or 120 simulated s)."""
    await ctx.wait_healthy()
    home = await ctx.first("telemetry.home", ctx.telemetry.subscribe_home())
    await ctx.call("action.arm", ctx.action.arm())
    await ctx.call("action.takeoff", ctx.action.takeoff())
    await ctx.sleep(1.0)
    alt = home.absolute_altitude_m + 20.0
    await ctx.call(
        "action.goto_location", ctx.action.goto_location(GOTO_LAT_DEG, GOTO_LON_DEG, alt, 0.0)
    )

    def arrived(p: object) -> bool:
        d = ground_distance_m(p.latitude_deg, p.longitude_deg, GOTO_LAT_DEG, GOTO_LON_DEG)  # type: ignore[attr-defined]
        ctx.results["distance_to_target_m"] = round(d, 2)
        ctx.results["relative_altitude_m"] = round(p.relative_altitude_m, 2)  # type: ignore[attr-defined]
        return d < 3.0 and abs(p.absolute_altitude_m - alt) < 1.5  # type: ignore[attr-defined]

    await ctx.first(
        "telemetry.position (at target)",
        ctx.telemetry.subscribe_position(),
        arrived,
        120.0 / ctx.speedup + 10.0,
    )


ORBIT_LAT_DEG, ORBIT_LON_DEG = 47.398036222362471, 8.5450146439425509


async def do_orbit(ctx: FlowContext) -> None:
    """examples/do_orbit.py: health, position, arm, takeoff, 10 s, do_orbit(10 m, 2 m/s, front
    to centre, the example's centre, 10 m above the start), 60 s, return_to_launch."""
    await ctx.wait_healthy()
    pos = await ctx.first("telemetry.position", ctx.telemetry.subscribe_position())
    orbit_alt = pos.absolute_altitude_m + 10.0
    await ctx.call("action.arm", ctx.action.arm())
    await ctx.call("action.takeoff", ctx.action.takeoff())
    await ctx.sleep(10.0)
    await ctx.call(
        "action.do_orbit",
        ctx.action.do_orbit(
            10.0,
            2.0,
            OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
            ORBIT_LAT_DEG,
            ORBIT_LON_DEG,
            orbit_alt,
        ),
    )
    radii: list[float] = []

    async def measure() -> None:
        async for p in ctx.telemetry.subscribe_position():
            radii.append(
                ground_distance_m(ORBIT_LAT_DEG, ORBIT_LON_DEG, p.latitude_deg, p.longitude_deg)
            )

    await ctx.sleep(30.0)  # flying to the circle
    ctx.background(measure())
    await ctx.sleep(30.0)
    ctx.results["orbit_radius_m"] = (round(min(radii), 2), round(max(radii), 2)) if radii else None
    await ctx.call("action.return_to_launch", ctx.action.return_to_launch())
    ctx.step = "(the orbit)"
    ctx.check(
        bool(radii) and min(radii) > 8.0 and max(radii) < 12.0,
        f"radius {ctx.results['orbit_radius_m']}",
    )


# examples/mission.py's three waypoints (25 m, 10 m/s, fly-through) north-west of home
MISSION_WPS = [
    (47.398039859999997, 8.5455725400000002),
    (47.398036222362471, 8.5450146439425509),
    (47.397825620791885, 8.5450092830163271),
]


async def mission(ctx: FlowContext) -> None:
    """examples/mission.py: progress printer and in_air observer, upload three waypoints with
    set_return_to_launch_after_mission(True), health, arm, start_mission, until landed."""
    progress: list[tuple[int, int]] = []
    ctx.results["progress"] = progress

    async def watch() -> None:
        async for mp in ctx.mission.subscribe_mission_progress():
            progress.append((mp.current, mp.total))

    ctx.background(watch())
    items = [
        MissionItem(
            lat,
            lon,
            25,
            10,
            True,
            math.nan,
            math.nan,
            MissionItem.CameraAction.NONE,
            math.nan,
            math.nan,
            math.nan,
            math.nan,
            math.nan,
            MissionItem.VehicleAction.NONE,
        )
        for lat, lon in MISSION_WPS
    ]
    await ctx.call(
        "mission.set_return_to_launch_after_mission",
        ctx.mission.set_return_to_launch_after_mission(True),
    )
    await ctx.call("mission.upload_mission", ctx.mission.upload_mission(MissionPlan(items)))
    await ctx.wait_healthy()
    await ctx.call("action.arm", ctx.action.arm())
    await ctx.call("mission.start_mission", ctx.mission.start_mission())
    await wait_landed(ctx)
    ctx.check(
        bool(progress) and progress[-1][0] == progress[-1][1] == 3,
        f"mission progress {progress[-3:]}",
    )


async def failure_injection(ctx: FlowContext) -> None:
    """examples/failure_injection.py: health, SYS_FAILURE_EN 1, arm, takeoff, 5 s, goto 20 m
    above the current position, 5 s, inject GPS OFF, 20 s, SYS_FAILURE_EN 0. (The failure
    plugin is created after the parameter is set: MAVSDK 4.1 reads it at creation, see
    docs/sim.md "Fault injection".)"""
    record_flight_modes(ctx)
    await ctx.wait_healthy()
    await ctx.call(
        "param.set_param_int SYS_FAILURE_EN", ctx.param.set_param_int("SYS_FAILURE_EN", 1)
    )
    await ctx.call("action.arm", ctx.action.arm())
    await ctx.call("action.takeoff", ctx.action.takeoff())
    await ctx.sleep(5.0)
    pos = await ctx.first(
        "telemetry.position", ctx.telemetry.subscribe_position(), lambda p: bool(p.latitude_deg)
    )
    alt = pos.absolute_altitude_m + 20.0
    await ctx.call(
        "action.goto_location",
        ctx.action.goto_location(pos.latitude_deg, pos.longitude_deg, alt, 0.0),
    )
    await ctx.sleep(5.0)
    failure = ctx.plugin(FailureAsync)
    await ctx.call(
        "failure.inject GPS OFF", failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
    )
    await ctx.sleep(20.0)
    await ctx.call(
        "param.set_param_int SYS_FAILURE_EN", ctx.param.set_param_int("SYS_FAILURE_EN", 0)
    )


FOLLOW_TARGETS = MISSION_WPS  # the example's fake target locations


async def follow_me_example(ctx: FlowContext) -> None:
    """examples/follow_me_example.py: health, arm, follow_me.set_config(8 m high, 2 m behind,
    responsiveness 0.02, TARGET_GPS, 10 m/s, 0 deg), takeoff, 8 s, follow_me.start, 8 s,
    three target locations 2 s apart, follow_me.stop, 5 s, land."""
    await ctx.wait_healthy()
    await ctx.call("action.arm", ctx.action.arm())
    fm = ctx.plugin(FollowMeAsync)
    conf = Config(8.0, 2.0, 0.02, Config.FollowAltitudeMode.TARGET_GPS, 10.0, 0.0)
    await ctx.call("follow_me.set_config", fm.set_config(conf))
    await ctx.call("action.takeoff", ctx.action.takeoff())
    await ctx.sleep(8.0)
    await ctx.call("follow_me.start", fm.start())
    await ctx.sleep(8.0)
    for lat, lon in FOLLOW_TARGETS:
        target = TargetLocation(lat, lon, 480.0, 0.0, 0.0, 0.0)
        await ctx.call("follow_me.set_target_location", fm.set_target_location(target))
        await ctx.sleep(2.0)
    await ctx.call("follow_me.stop", fm.stop())
    await ctx.sleep(5.0)
    await ctx.call("action.land", ctx.action.land())


# a fixed stand-in for the example's random picks from its list of (roll, pitch, throttle, yaw)
MANUAL_INPUTS = [
    (0.0, 0.0, 0.5, 0.0),
    (0.0, 0.5, 0.5, 0.0),
    (0.5, 0.0, 0.5, 0.0),
    (0.0, 0.0, 0.5, 0.3),
]


async def manual_control(ctx: FlowContext) -> None:
    """examples/manual_control.py: health, set_manual_control_input(0, 0, 0.5, 0), arm, takeoff,
    5 s, the same input, start_position_control, then inputs at 10 Hz (the example forever,
    the flow for 40 of them)."""
    mc = ctx.plugin(ManualControlAsync)
    await ctx.wait_healthy()
    await ctx.call(
        "manual_control.set_manual_control_input", mc.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
    )
    await ctx.call("action.arm", ctx.action.arm())
    await ctx.call("action.takeoff", ctx.action.takeoff())
    await ctx.sleep(5.0)
    await ctx.call(
        "manual_control.set_manual_control_input", mc.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
    )
    await ctx.call("manual_control.start_position_control", mc.start_position_control())
    for k in range(40):
        roll, pitch, throttle, yaw = MANUAL_INPUTS[k % len(MANUAL_INPUTS)]
        await ctx.call(
            "manual_control.set_manual_control_input",
            mc.set_manual_control_input(pitch, roll, throttle, yaw),
        )
        await ctx.wall_sleep(0.1)  # the example's 0.1 s of wall time


EV_PARAM_SETS = (
    ("preflight", (("EKF2_HGT_REF", 0), ("EKF2_EV_CTRL", 15), ("EKF2_GPS_CTRL", 7)), 5.0),
    ("GPS", (("EKF2_HGT_REF", 1), ("EKF2_EV_CTRL", 0), ("EKF2_GPS_CTRL", 7)), 10.0),
    ("EV", (("EKF2_HGT_REF", 3), ("EKF2_EV_CTRL", 15), ("EKF2_GPS_CTRL", 0)), 0.0),
)


async def px4_ev_automation(ctx: FlowContext) -> None:
    """examples/px4_ev_automation.py: three sets of EKF2 height/EV/GPS parameters with waits
    between them, then the flight-mode and status printers (the flow takes one update of
    each: flight_mode, health, battery, in_air, armed)."""
    for _label, params, wait_s in EV_PARAM_SETS:
        for name, value in params:
            await ctx.call(f"param.set_param_int {name}", ctx.param.set_param_int(name, value))
        await ctx.sleep(wait_s)
    t = ctx.telemetry
    ctx.results["flight_mode"] = (
        await ctx.first("telemetry.flight_mode", t.subscribe_flight_mode())
    ).name
    await ctx.first("telemetry.health", t.subscribe_health())
    await ctx.first("telemetry.battery", t.subscribe_battery())
    await ctx.first("telemetry.in_air", t.subscribe_in_air())
    await ctx.first("telemetry.armed", t.subscribe_armed())


NO_AUTO_TAKEOFF = (
    "ardupilot",
    "ArduCopter refuses AUTO while armed on the ground unless the mission starts with a "
    "takeoff, and MAVSDK's mission plugin sends none (it also makes the first item home); a "
    "real ArduCopter refuses it the same way (docs/sim.md)",
)
PX4_EV = ("ardupilot", "EKF2_* are PX4 parameters (ArduPilot's EKF3 has others)")

FLOWS = (
    Flow(
        "takeoff_and_land",
        "arm, takeoff, land (action, telemetry.health, status_text)",
        takeoff_and_land,
        60,
    ),
    Flow(
        "telemetry_takeoff_and_land",
        "set_takeoff_altitude, takeoff, land, in_air (action, telemetry)",
        telemetry_takeoff_and_land,
        90,
    ),
    Flow("goto", "takeoff, goto_location (action, telemetry.home)", goto, 90),
    Flow(
        "do_orbit",
        "takeoff, do_orbit, return_to_launch (action)",
        do_orbit,
        90,
        not_applicable=(
            (
                "ardupilot",
                "ArduCopter has no MAV_CMD_DO_ORBIT handler (its CIRCLE mode is a mode change)",
            ),
        ),
    ),
    Flow(
        "mission",
        "upload_mission, start_mission, mission_progress (mission, action)",
        mission,
        120,
        not_applicable=(NO_AUTO_TAKEOFF,),
    ),
    Flow(
        "failure_injection",
        "SYS_FAILURE_EN, takeoff, goto, inject GPS off (param, action, failure)",
        failure_injection,
        90,
        not_applicable=(
            (
                "ardupilot",
                "SYS_FAILURE_EN and MAV_CMD_INJECT_FAILURE are PX4's; ArduCopter 4.5 has no "
                "handler (its SITL uses SIM_* parameters)",
            ),
        ),
    ),
    Flow(
        "follow_me_example",
        "set_config, start, set_target_location, stop (follow_me, action)",
        follow_me_example,
        90,
        not_applicable=(
            (
                "ardupilot",
                "MAVSDK's follow_me writes PX4's FLW_TGT_* parameters and selects PX4's Follow "
                "Me mode; ArduCopter's FOLLOW mode has FOLL_* parameters",
            ),
        ),
    ),
    Flow(
        "manual_control",
        "set_manual_control_input, start_position_control (manual_control, action)",
        manual_control,
        60,
    ),
    Flow(
        "px4_ev_automation",
        "EKF2 parameter sets, telemetry printers (param, telemetry)",
        px4_ev_automation,
        45,
        not_applicable=(PX4_EV,),
    ),
    Flow(
        "px4_ev_automation_keyboard",
        "the same parameter sets chosen from the keyboard",
        not_run,
        not_applicable=(
            ("px4", "interactive (a keyboard menu); its calls are px4_ev_automation's"),
            PX4_EV,
        ),
    ),
)
