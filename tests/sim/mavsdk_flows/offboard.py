"""Flows of the MAVSDK-Python offboard examples (examples/offboard_*.py and
examples/offboard_from_csv/ of mavlink/MAVSDK-Python 3.15.3): arm, a first setpoint,
offboard.start, a timed sequence of setpoints, offboard.stop (and land where the example
lands). Each phase's end position (NED, from telemetry.position_velocity_ned) is recorded."""

from __future__ import annotations

import math

from mavsdk.plugins.offboard import Attitude, PositionNedYaw, VelocityBodyYawspeed, VelocityNedYaw
from mavsdk.plugins.telemetry import LandedState

from tests.sim.mavsdk_flows.base import Flow, FlowContext

OFFBOARD_SPEEDUP = 3.0  # MAVSDK resends setpoints at 20 Hz of wall time: about 7 Hz simulated


async def mark(ctx: FlowContext, phase: str) -> None:
    """Record where the vehicle is at the end of a phase (north, east, down in metres)."""
    pv = await ctx.first(
        "telemetry.position_velocity_ned", ctx.telemetry.subscribe_position_velocity_ned()
    )
    p = pv.position
    ctx.results.setdefault("phases", {})[phase] = (
        round(p.north_m, 2),
        round(p.east_m, 2),
        round(p.down_m, 2),
    )


def near(ctx: FlowContext, phase: str, want: tuple[float, float, float], tol_m: float) -> None:
    """The phase ended within ``tol_m`` of where the example sends the vehicle."""
    got = ctx.results["phases"][phase]
    err = math.dist(got, want)
    ctx.check(err <= tol_m, f"{phase}: at {got}, {err:.1f} m from {want}")


def moved(ctx: FlowContext, a: str, b: str) -> tuple[float, float, float]:
    pa, pb = ctx.results["phases"][a], ctx.results["phases"][b]
    return (pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2])


async def start_offboard(ctx: FlowContext, first: object) -> None:
    """The examples' preamble: health, arm, one setpoint, offboard.start (on refusal they
    disarm and return; the flow then fails with the refusal)."""
    await ctx.wait_healthy()
    await ctx.call("action.arm", ctx.action.arm())
    if isinstance(first, Attitude):
        await ctx.call("offboard.set_attitude", ctx.offboard.set_attitude(first))
    elif isinstance(first, VelocityBodyYawspeed):
        await ctx.call("offboard.set_velocity_body", ctx.offboard.set_velocity_body(first))
    elif isinstance(first, VelocityNedYaw):
        await ctx.call("offboard.set_velocity_ned", ctx.offboard.set_velocity_ned(first))
    else:
        assert isinstance(first, PositionNedYaw)
        await ctx.call("offboard.set_position_ned", ctx.offboard.set_position_ned(first))
    try:
        await ctx.call("offboard.start", ctx.offboard.start())
    except Exception:
        await ctx.call("action.disarm", ctx.action.disarm())
        ctx.step = "offboard.start"
        raise
    await mark(ctx, "start")


async def stop_offboard(ctx: FlowContext) -> None:
    await ctx.call("offboard.stop", ctx.offboard.stop())


async def offboard_attitude(ctx: FlowContext) -> None:
    """examples/offboard_attitude.py: level at thrust 0.7 (climb), roll 30, roll -30, level, each
    2 s at thrust 0.6; stop; land."""
    ctx.track_altitude()
    await start_offboard(ctx, Attitude(0.0, 0.0, 0.0, 0.0))
    for phase, att in (
        ("up", Attitude(0.0, 0.0, 0.0, 0.7)),
        ("roll right", Attitude(30.0, 0.0, 0.0, 0.6)),
        ("roll left", Attitude(-30.0, 0.0, 0.0, 0.6)),
        ("level", Attitude(0.0, 0.0, 0.0, 0.6)),
    ):
        await ctx.call("offboard.set_attitude", ctx.offboard.set_attitude(att))
        await ctx.sleep(2.0)
        await mark(ctx, phase)
    await stop_offboard(ctx)
    await ctx.call("action.land", ctx.action.land())
    ctx.step = "(the flight)"
    ctx.check(moved(ctx, "start", "up")[2] < -1.0, "thrust 0.7 did not climb")
    ctx.check(moved(ctx, "up", "roll right")[1] > 1.0, "roll 30 deg did not move east")


async def offboard_position_ned(ctx: FlowContext) -> None:
    """examples/offboard_position_ned.py: 5 m up; 5 m north facing east; 10 m east; back down
    to 0 m facing south (10, 10, 15, 10 s); stop."""
    await start_offboard(ctx, PositionNedYaw(0.0, 0.0, 0.0, 0.0))
    for phase, sp, wait_s in (
        ("up", PositionNedYaw(0.0, 0.0, -5.0, 0.0), 10.0),
        ("north", PositionNedYaw(5.0, 0.0, -5.0, 90.0), 10.0),
        ("east", PositionNedYaw(5.0, 10.0, -5.0, 90.0), 15.0),
        ("down", PositionNedYaw(0.0, 10.0, 0.0, 180.0), 10.0),
    ):
        await ctx.call("offboard.set_position_ned", ctx.offboard.set_position_ned(sp))
        await ctx.sleep(wait_s)
        await mark(ctx, phase)
    await stop_offboard(ctx)
    ctx.step = "(the flight)"
    near(ctx, "up", (0.0, 0.0, -5.0), 1.0)
    near(ctx, "north", (5.0, 0.0, -5.0), 1.0)
    near(ctx, "east", (5.0, 10.0, -5.0), 1.0)
    near(ctx, "down", (0.0, 10.0, 0.0), 1.0)


async def offboard_position_velocity_ned(ctx: FlowContext) -> None:
    """examples/offboard_position_velocity_ned.py: a z-velocity printer; position 10 m up with
    1 m/s feed-forward up (10 s), then 50 m north with 1 m/s north (20 s); land; stop."""
    await start_offboard(ctx, PositionNedYaw(0.0, 0.0, 0.0, 0.0))
    for phase, pos, vel, wait_s in (
        ("up", PositionNedYaw(0.0, 0.0, -10.0, 0.0), VelocityNedYaw(0.0, 0.0, -1.0, 0.0), 10.0),
        ("north", PositionNedYaw(50.0, 0.0, -10.0, 0.0), VelocityNedYaw(1.0, 0.0, 0.0, 0.0), 20.0),
    ):
        await ctx.call(
            "offboard.set_position_velocity_ned", ctx.offboard.set_position_velocity_ned(pos, vel)
        )
        await ctx.sleep(wait_s)
        await mark(ctx, phase)
    await ctx.call("action.land", ctx.action.land())
    await stop_offboard(ctx)
    ctx.step = "(the flight)"
    near(ctx, "up", (0.0, 0.0, -10.0), 1.5)
    near(ctx, "north", (50.0, 0.0, -10.0), 3.0)


async def offboard_velocity_body(ctx: FlowContext) -> None:
    """examples/offboard_velocity_body.py: climb turning at 60 deg/s, turn back, stop, forward
    5 m/s turning 30 deg/s (15 s), stop, left 5 m/s turning 30 deg/s (15 s), stop; stop."""
    await start_offboard(ctx, VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    for phase, sp, wait_s in (
        ("climb turning", VelocityBodyYawspeed(0.0, 0.0, -1.0, 60.0), 5.0),
        ("turn back", VelocityBodyYawspeed(0.0, 0.0, 0.0, -60.0), 5.0),
        ("hold", VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0), 2.0),
        ("forward circle", VelocityBodyYawspeed(5.0, 0.0, 0.0, 30.0), 15.0),
        ("hold 2", VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0), 5.0),
        ("left circle", VelocityBodyYawspeed(0.0, -5.0, 0.0, 30.0), 15.0),
        ("hold 3", VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0), 8.0),
    ):
        await ctx.call("offboard.set_velocity_body", ctx.offboard.set_velocity_body(sp))
        await ctx.sleep(wait_s)
        await mark(ctx, phase)
    await stop_offboard(ctx)
    ctx.step = "(the flight)"
    ctx.check(moved(ctx, "start", "climb turning")[2] < -3.0, "1 m/s up for 5 s did not climb")
    fwd = moved(ctx, "hold", "forward circle")
    ctx.check(math.hypot(fwd[0], fwd[1]) > 5.0, f"5 m/s forward moved only {fwd}")


async def offboard_velocity_ned(ctx: FlowContext) -> None:
    """examples/offboard_velocity_ned.py: 2 m/s up (4 s), north facing east, south facing west,
    west, east (4 s each, 2 m/s), stop facing south (2 s), 1 m/s down (4 s); stop."""
    await start_offboard(ctx, VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    for phase, sp, wait_s in (
        ("up", VelocityNedYaw(0.0, 0.0, -2.0, 0.0), 4.0),
        ("north", VelocityNedYaw(2.0, 0.0, 0.0, 90.0), 4.0),
        ("south", VelocityNedYaw(-2.0, 0.0, 0.0, 270.0), 4.0),
        ("west", VelocityNedYaw(0.0, -2.0, 0.0, 90.0), 4.0),
        ("east", VelocityNedYaw(0.0, 2.0, 0.0, 90.0), 4.0),
        ("stop", VelocityNedYaw(0.0, 0.0, 0.0, 180.0), 2.0),
        ("down", VelocityNedYaw(0.0, 0.0, 1.0, 0.0), 4.0),
    ):
        await ctx.call("offboard.set_velocity_ned", ctx.offboard.set_velocity_ned(sp))
        await ctx.sleep(wait_s)
        await mark(ctx, phase)
    await stop_offboard(ctx)
    ctx.step = "(the flight)"
    ctx.check(moved(ctx, "start", "up")[2] < -5.0, "2 m/s up for 4 s did not climb")
    ctx.check(moved(ctx, "up", "north")[0] > 5.0, "2 m/s north for 4 s did not go north")
    ctx.check(moved(ctx, "south", "west")[1] < -5.0, "2 m/s west for 4 s did not go west")


def trajectory(step_s: float = 0.1) -> list[tuple[float, PositionNedYaw, VelocityNedYaw]]:
    """A trajectory like the example's active.csv (our own): climb to 5 m at 1 m/s, one circle
    of 5 m radius in 20 s, back to the centre, each row (t, position, velocity)."""
    rows: list[tuple[float, PositionNedYaw, VelocityNedYaw]] = []
    t = 0.0
    while t < 5.0:
        rows.append((t, PositionNedYaw(0.0, 0.0, -t, 0.0), VelocityNedYaw(0.0, 0.0, -1.0, 0.0)))
        t += step_s
    r, period = 5.0, 20.0
    w = 2 * math.pi / period
    for k in range(int(period / step_s) + 1):
        a = w * k * step_s
        pos = PositionNedYaw(r * math.sin(a), r - r * math.cos(a), -5.0, 0.0)
        vel = VelocityNedYaw(r * w * math.cos(a), r * w * math.sin(a), 0.0, 0.0)
        rows.append((t + k * step_s, pos, vel))
    end = rows[-1][0]
    rows.append(
        (end + 5.0, PositionNedYaw(0.0, 0.0, -5.0, 0.0), VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    )
    return rows


async def offboard_from_csv(ctx: FlowContext) -> None:
    """examples/offboard_from_csv/offboard_from_csv.py: health, arm, position (0, 0, 0),
    offboard.start, then the trajectory's position and velocity every 0.1 s
    (set_position_velocity_ned), land, wait for LandedState ON_GROUND, offboard.stop, disarm."""
    rows = trajectory()
    await start_offboard(ctx, PositionNedYaw(0.0, 0.0, 0.0, 0.0))
    t = 0.0
    step_s = 0.1
    total = rows[-1][0]
    while t <= total:
        row = next((r for r in rows if t <= r[0]), None)
        if row is None:
            break
        await ctx.call(
            "offboard.set_position_velocity_ned",
            ctx.offboard.set_position_velocity_ned(row[1], row[2]),
        )
        await ctx.sleep(step_s)
        t += step_s
    await mark(ctx, "shape done")
    near(ctx, "shape done", (0.0, 0.0, -5.0), 1.5)
    await ctx.call("action.land", ctx.action.land())
    await ctx.first(
        "telemetry.landed_state (on ground)",
        ctx.telemetry.subscribe_landed_state(),
        lambda s: s == LandedState.ON_GROUND,
        60.0,
    )
    await stop_offboard(ctx)
    await ctx.call("action.disarm", ctx.action.disarm())
    ctx.results["landed"] = True


S = OFFBOARD_SPEEDUP
GROUND_GUIDED = (
    (
        "ardupilot",
        "ArduCopter's GUIDED flies setpoints only once airborne (a takeoff first); the example "
        "arms on the ground and streams setpoints, so a real ArduCopter stays on the ground "
        "too and disarms after DISARM_DELAY",
    ),
)
FLOWS = (
    Flow(
        "offboard_attitude",
        "set_attitude, start, stop (offboard, action)",
        offboard_attitude,
        60,
        S,
        not_applicable=GROUND_GUIDED,
    ),
    Flow(
        "offboard_position_ned",
        "set_position_ned, start, stop (offboard)",
        offboard_position_ned,
        60,
        S,
        not_applicable=GROUND_GUIDED,
    ),
    Flow(
        "offboard_position_velocity_ned",
        "set_position_velocity_ned (offboard)",
        offboard_position_velocity_ned,
        60,
        S,
        not_applicable=GROUND_GUIDED,
    ),
    Flow(
        "offboard_velocity_body",
        "set_velocity_body (offboard)",
        offboard_velocity_body,
        60,
        S,
        not_applicable=GROUND_GUIDED,
    ),
    Flow(
        "offboard_velocity_ned",
        "set_velocity_ned (offboard)",
        offboard_velocity_ned,
        60,
        S,
        not_applicable=GROUND_GUIDED,
    ),
    Flow(
        "offboard_from_csv",
        "a trajectory of set_position_velocity_ned, land (offboard, action)",
        offboard_from_csv,
        90,
        S,
        not_applicable=GROUND_GUIDED,
    ),
)
