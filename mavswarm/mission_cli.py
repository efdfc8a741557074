"""``mavswarm mission upload|download|show|plan``: mission files to and from vehicles.

* ``upload FILE|DIR --connect URL [--sysid N ...|--all] [--fence] [--rally]``: reads and checks
  every file first (nothing is sent from a bad one), uploads with the MAVLink mission protocol
  (https://mavlink.io/en/services/mission.html), printing progress, downloads the list back and
  compares it (floats after float32 rounding, NaN equal to NaN; ArduPilot's item 0 is its own
  home and is compared by count only). A refused upload exits 1 naming the vehicle's
  MAV_MISSION_RESULT; the vehicle keeps its previous mission (the protocol replaces a list
  only once an upload has completed and been accepted).
* ``download --connect URL [--sysid N ...|--all] --out FILE|DIR``: the format from the
  extension; ``.plan`` also gets the geofence and rally points.
* ``show FILE``: the items as a table and the path length.
* ``plan SCENARIO --policy NAME --out DIR``: :mod:`mavswarm.mission_plan`.

A directory holds one file per vehicle named by system id: ``DIR/1.plan``, ``DIR/2.waypoints``
(``N.plan`` is used when both ``N.plan`` and ``N.waypoints`` exist). Exit status: 0 done, 1 a
vehicle refused or did not answer, or the read-back differed, 2 bad input.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from mavswarm.aio import within
from mavswarm.errors import InputError, MavswarmError
from mavswarm.mavlink.client import Connection, VehicleHandle, connect
from mavswarm.mavlink.dialect import enum_name
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import MissionFailed, ProtocolError, ProtocolTimeout
from mavswarm.mavlink.mission import FENCE, MISSION, RALLY, MissionItem, coordinate_from_int
from mavswarm.qgcplan import (
    ARDUPILOT,
    PLAN_EXTENSIONS,
    WPL_EXTENSIONS,
    MissionPlan,
    command_name,
    file_format,
    first_difference,
    frame_name,
    has_position,
    path_length_m,
    read_mission_file,
    write_mission_file,
)
from mavswarm.scenario import Home

PROG = "mavswarm mission"
TYPE_NAMES = {MISSION: "mission", FENCE: "geofence", RALLY: "rally points"}


def say(text: str) -> None:
    print(text, flush=True)


class VehicleError(MavswarmError):
    """A vehicle refused, timed out, or read back something else (exit status 1)."""


# --------------------------------------------------------------------------------------------
# files of a swarm
# --------------------------------------------------------------------------------------------


def directory_files(directory: Path) -> dict[int, Path]:
    """System id -> mission file in ``directory`` (``N.plan`` preferred over ``N.waypoints``)."""
    found: dict[int, Path] = {}
    for p in sorted(directory.iterdir()):
        if not p.is_file() or not p.stem.isdigit():
            continue
        suffix = p.suffix.lower()
        if suffix not in PLAN_EXTENSIONS + WPL_EXTENSIONS:
            continue
        sysid = int(p.stem)
        if not 1 <= sysid <= 255:
            raise InputError(f"system id {sysid} outside 1..255", source=str(p))
        if sysid in found and found[sysid].suffix.lower() in PLAN_EXTENSIONS:
            continue
        found[sysid] = p
    if not found:
        raise InputError(
            "no mission files named by system id (N.plan, N.waypoints) here", source=str(directory)
        )
    return found


# --------------------------------------------------------------------------------------------
# connection and vehicles
# --------------------------------------------------------------------------------------------


async def find_vehicles(
    conn: Connection,
    sysids: Sequence[int] | None,
    every: bool,
    timeout_s: float,
    settle_s: float = 1.5,
) -> list[VehicleHandle]:
    """The vehicles to talk to: the given system ids (all must be heard), or every vehicle
    heard (``every``), or the only one."""
    if sysids:
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while True:
            heard = {h.sysid: h for h in conn.vehicles()}
            if all(s in heard for s in sysids):
                return [heard[s] for s in sysids]
            if loop.time() > end:
                missing = [s for s in sysids if s not in heard]
                raise VehicleError(
                    f"no HEARTBEAT from system id(s) {missing} in {timeout_s:g} s"
                    f" (heard: {sorted(heard) or 'none'})"
                )
            await asyncio.sleep(0.05)
    try:
        await conn.wait_vehicles(1, timeout_s=timeout_s)
    except ProtocolTimeout as exc:
        raise VehicleError(f"no vehicle heard in {timeout_s:g} s") from exc
    await asyncio.sleep(settle_s)  # heartbeats come at 1 Hz: let the rest of a swarm speak
    handles = sorted(conn.vehicles(), key=lambda h: h.sysid)
    if not every and len(handles) > 1:
        raise InputError(
            f"several vehicles heard ({', '.join(str(h.sysid) for h in handles)}):"
            " give --sysid N or --all",
            source=PROG,
        )
    return handles


async def _progress(conn: Connection, sysid: int, what: str, count: int) -> None:
    """Print the item requests a vehicle makes while it pulls an upload."""
    step = max(1, count // 10)
    last = -1
    async for msg in conn.messages("MISSION_REQUEST_INT", "MISSION_REQUEST", sysid=sysid):
        seq = int(msg.seq)
        if seq != last and (seq % step == 0 or seq == count - 1):
            say(f"vehicle {sysid}: {what} item {seq + 1}/{count}")
        last = seq


async def upload_list(
    h: VehicleHandle, items: Sequence[MissionItem], mission_type: int, *, attempts: int = 2
) -> tuple[MissionItem, ...]:
    """Upload one list with progress, then read it back, compare and return what was read
    back. An upload the vehicle
    cancels (MAV_MISSION_OPERATION_CANCELLED: its own item timeouts ran out, e.g. on a slow
    link) is tried again, up to ``attempts`` times; a refusal is final."""
    what = TYPE_NAMES[mission_type]
    for attempt in range(1, attempts + 1):
        say(f"vehicle {h.sysid}: uploading {what}, {len(items)} items")
        task = asyncio.create_task(_progress(h.conn, h.sysid, what, len(items)))
        try:
            await h.upload_mission(items, mission_type=mission_type)
            break
        except MissionFailed as exc:
            if exc.result == mav.MAV_MISSION_OPERATION_CANCELLED and attempt < attempts:
                say(
                    f"vehicle {h.sysid}: the vehicle cancelled the {what} upload (its item "
                    "timeouts ran out); trying again"
                )
                continue
            raise VehicleError(
                f"vehicle {h.sysid}: {what} upload refused: "
                f"{enum_name('MAV_MISSION_RESULT', exc.result)} (the vehicle "
                f"keeps its previous {what})"
            ) from exc
        except ProtocolTimeout as exc:
            raise VehicleError(
                f"vehicle {h.sysid}: {what} upload: no answer ({exc}); the "
                f"vehicle keeps its previous {what}"
            ) from exc
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
    back = await _download(h, mission_type)
    skip = mission_type == MISSION and h.autopilot == ARDUPILOT
    diff = first_difference(items, back, skip_first=skip)
    if diff is not None:
        raise VehicleError(f"vehicle {h.sysid}: {what} read back differs: {diff}")
    say(f"vehicle {h.sysid}: {what} accepted and read back identical ({len(back)} items)")
    return back


async def _download(h: VehicleHandle, mission_type: int) -> tuple[MissionItem, ...]:
    what = TYPE_NAMES[mission_type]
    try:
        return await h.download_mission(mission_type=mission_type)
    except MissionFailed as exc:
        raise VehicleError(
            f"vehicle {h.sysid}: {what} download refused: "
            f"{enum_name('MAV_MISSION_RESULT', exc.result)}"
        ) from exc
    except ProtocolTimeout as exc:
        raise VehicleError(f"vehicle {h.sysid}: {what} download: no answer ({exc})") from exc


async def upload_plan(h: VehicleHandle, plan: MissionPlan, *, fence: bool, rally: bool) -> None:
    await upload_list(h, plan.vehicle_items(h.autopilot), MISSION)
    if fence:
        await upload_list(h, plan.fence, FENCE)
    elif plan.fence:
        say(
            f"vehicle {h.sysid}: the file's geofence ({len(plan.fence)} items) not uploaded:"
            " add --fence"
        )
    if rally:
        await upload_list(h, plan.rally, RALLY)
    elif plan.rally:
        say(
            f"vehicle {h.sysid}: the file's rally points ({len(plan.rally)} items) not "
            "uploaded: add --rally"
        )


async def vehicle_home(h: VehicleHandle, timeout_s: float = 3.0) -> Home | None:
    """HOME_POSITION, asked for with MAV_CMD_REQUEST_MESSAGE; None if it does not come."""

    async def wait() -> Home:
        async for msg in h.telemetry("HOME_POSITION"):
            return Home(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)
        raise ProtocolTimeout("HOME_POSITION")

    task = asyncio.create_task(wait())
    try:
        with contextlib.suppress(ProtocolError):
            await h.request_message("HOME_POSITION")
        return await within(task, timeout_s)
    except (TimeoutError, ProtocolError):
        return None
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError, ProtocolError):
            await task


async def download_plan(h: VehicleHandle, *, with_fence_rally: bool) -> MissionPlan:
    say(f"vehicle {h.sysid}: downloading mission")
    items = await _download(h, MISSION)
    fence: tuple[MissionItem, ...] = ()
    rally: tuple[MissionItem, ...] = ()
    if with_fence_rally:
        for mtype in (FENCE, RALLY):
            try:
                got = await _download(h, mtype)
            except VehicleError as exc:
                say(f"{exc}: written without it")
                continue
            if mtype == FENCE:
                fence = got
            else:
                rally = got
    home = None if h.autopilot == ARDUPILOT else await vehicle_home(h)
    plan = MissionPlan.from_vehicle(
        items, h.autopilot, home=home, fence=fence, rally=rally, source=f"vehicle {h.sysid}"
    )
    say(
        f"vehicle {h.sysid}: {len(items)} mission items, {len(fence)} geofence items, "
        f"{len(rally)} rally points"
    )
    return plan


# --------------------------------------------------------------------------------------------
# sub-commands
# --------------------------------------------------------------------------------------------


@dataclass
class _Target:
    sysid: int | None  # None: whichever vehicle(s) the connection finds
    plan: MissionPlan
    path: Path


def _load_targets(args: argparse.Namespace) -> tuple[list[_Target], bool]:
    """Every file read and checked before anything is sent; (targets, one file for all)."""
    src = Path(args.file)
    if src.is_dir():
        files = directory_files(src)
        if args.sysid:
            missing = [s for s in args.sysid if s not in files]
            if missing:
                raise InputError(f"no file for system id(s) {missing}", source=str(src))
            files = {s: files[s] for s in args.sysid}
        return [_Target(s, read_mission_file(p), p) for s, p in sorted(files.items())], False
    return [_Target(None, read_mission_file(src), src)], True


async def _run_upload(args: argparse.Namespace) -> int:
    targets, shared = _load_targets(args)
    for t in targets:
        say(
            f"{t.path}: {len(t.plan.items)} mission items, {len(t.plan.fence)} geofence items,"
            f" {len(t.plan.rally)} rally points"
        )
    async with connect(args.connect) as conn:
        if shared:
            handles = await find_vehicles(conn, args.sysid, args.all, args.timeout_s)
            jobs = [(h, targets[0].plan) for h in handles]
        else:
            handles = await find_vehicles(
                conn, [t.sysid for t in targets if t.sysid], False, args.timeout_s
            )
            jobs = list(zip(handles, [t.plan for t in targets], strict=True))
        results = await asyncio.gather(
            *(upload_plan(h, p, fence=args.fence, rally=args.rally) for h, p in jobs),
            return_exceptions=True,
        )
    failed = 0
    for r in results:
        if isinstance(r, VehicleError):
            print(f"{PROG} upload: {r}", file=sys.stderr)
            failed += 1
        elif isinstance(r, BaseException):
            raise r
    ok = len(jobs) - failed
    say(f"uploaded to {ok} of {len(jobs)} vehicle(s)")
    return 1 if failed else 0


async def _run_download(args: argparse.Namespace) -> int:
    out = Path(args.out)
    single = out.suffix != "" and not out.is_dir()
    if single:
        kind = file_format(out)  # checks the extension before connecting
    else:
        kind = args.format
        out.mkdir(parents=True, exist_ok=True)
    async with connect(args.connect) as conn:
        handles = await find_vehicles(conn, args.sysid, args.all or not single, args.timeout_s)
        if single and len(handles) > 1:
            raise InputError("several vehicles: --out must be a directory", source=str(out))
        failed = 0
        for h in handles:
            try:
                plan = await download_plan(h, with_fence_rally=kind == "plan")
            except VehicleError as exc:
                print(f"{PROG} download: {exc}", file=sys.stderr)
                failed += 1
                continue
            path = out if single else out / f"{h.sysid}.{'plan' if kind == 'plan' else 'waypoints'}"
            lost = write_mission_file(path, plan)
            say(
                f"vehicle {h.sysid}: wrote {path}"
                + (f" (not in this format: {', '.join(lost)})" if lost else "")
            )
    return 1 if failed else 0


def _fmt(v: float, digits: int) -> str:
    return "-" if math.isnan(v) else f"{v:.{digits}f}"


def show(plan: MissionPlan, path: str) -> str:
    """The table ``mission show`` prints."""
    lines = [
        f"{path}: {len(plan.items)} mission items"
        + (
            f", home {plan.home.lat_deg:.7f} {plan.home.lon_deg:.7f} {plan.home.alt_m:g} m AMSL"
            if plan.home
            else ""
        )
    ]
    head = (
        f"{'seq':>4}  {'command':<22} {'frame':<20} {'lat':>12} {'lon':>12} {'alt m':>8} "
        f"{'speed m/s':>9}"
    )
    lines.append(head)
    start = 1  # seq as the vehicle (ArduPilot) and both files number them: home is 0
    for k, it in enumerate(plan.items, start=start):
        lat = lon = alt = math.nan
        if has_position(it) or it.command == mav.MAV_CMD_NAV_TAKEOFF:
            lat = coordinate_from_int(it.frame, it.x)
            lon = coordinate_from_int(it.frame, it.y)
        if it.command < mav.MAV_CMD_NAV_LAST:
            alt = float(it.z)
        speed = it.param2 if it.command == mav.MAV_CMD_DO_CHANGE_SPEED else math.nan
        lines.append(
            f"{k:>4}  {command_name(it.command):<22} {frame_name(it.frame):<20} "
            f"{_fmt(lat, 7):>12} {_fmt(lon, 7):>12} {_fmt(alt, 1):>8} "
            f"{_fmt(speed, 1):>9}"
        )
    for name, lst in (("geofence", plan.fence), ("rally points", plan.rally)):
        if lst:
            cmds = sorted({command_name(it.command) for it in lst})
            lines.append(f"{name}: {len(lst)} items ({', '.join(cmds)})")
    lines.append(
        f"path length: {path_length_m(plan):.1f} m (home, takeoff and every positioned"
        " navigation item)"
    )
    return "\n".join(lines)


def _run_plan(args: argparse.Namespace) -> int:
    from mavswarm.mission_plan import PlanSettings, plan_swarm, write_plan_outputs
    from mavswarm.scenario import load_scenario

    s = load_scenario(args.scenario)
    settings = PlanSettings(
        policy=args.policy,
        clearance_m=args.clearance_m,
        speed_m_s=args.speed_m_s,
        acceptance_radius_m=args.acceptance_m,
        finish=args.finish,
        alt_m=args.alt_m,
        assign_budget_s=args.assign_budget_s,
    )
    autopilots = {v.system_id: args.autopilot for v in s.vehicles} if args.autopilot else None
    planned = plan_swarm(s, settings, autopilots=autopilots)
    a, dt = planned.assignments[args.policy]
    say(
        f"[assign] {planned.labels[args.policy]}: makespan {a.makespan:.1f}, "
        f"total {a.steps:.1f} steps "
        f"(x {planned.unit_m:g} m), priority-respecting {a.priority_respecting}, "
        f"{dt * 1000:.0f} ms"
    )
    sim = planned.sim
    say(
        f"[plan] complete={sim.complete}, obstacle collisions {sim.obstacle_collisions}, min "
        f"separation {sim.min_separation_m:.2f} m, segments within "
        f"{settings.check_margin_m} m of an obstacle: {planned.segments_near_obstacles}"
    )
    written = write_plan_outputs(planned, args.out)
    for sysid, plan in sorted(planned.plans.items()):
        say(f"vehicle {sysid}: {len(plan.items)} items, {path_length_m(plan):.1f} m")
    say(f"wrote {', '.join(p.name for p in written)} in {args.out}")
    return 0 if planned.ok else 1


# --------------------------------------------------------------------------------------------
# argument parsing
# --------------------------------------------------------------------------------------------


def _sysid(text: str) -> int:
    v = int(text)
    if not 1 <= v <= 255:
        raise argparse.ArgumentTypeError(f"system id {v} outside 1..255")
    return v


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)

    def vehicles(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--connect",
            required=True,
            help="connection string, e.g. udpin:0.0.0.0:14550 (see the README)",
        )
        p.add_argument("--sysid", type=_sysid, nargs="+", help="target system id(s)")
        p.add_argument("--all", action="store_true", help="every vehicle heard")
        p.add_argument(
            "--timeout-s",
            type=float,
            default=10.0,
            help="how long to wait for the vehicles' HEARTBEAT",
        )

    up = sub.add_parser("upload", help="upload a mission file (or a directory of them)")
    up.add_argument("file", help="FILE.plan, FILE.waypoints, or DIR with N.plan/N.waypoints")
    vehicles(up)
    up.add_argument(
        "--fence",
        action="store_true",
        help="also upload the .plan's geofence (replaces the vehicle's; an empty one clears it)",
    )
    up.add_argument("--rally", action="store_true", help="also upload the .plan's rally points")

    down = sub.add_parser("download", help="download missions into a file or directory")
    vehicles(down)
    down.add_argument("--out", required=True, help="FILE.plan, FILE.waypoints or DIR")
    down.add_argument(
        "--format",
        choices=("plan", "wpl"),
        default="plan",
        help="file format in a directory (default plan)",
    )

    sh = sub.add_parser("show", help="print a mission file as a table")
    sh.add_argument("file")

    pl = sub.add_parser("plan", help="plan per-drone missions for a scenario")
    pl.add_argument("scenario")
    pl.add_argument(
        "--policy",
        default="auto",
        help="assignment policy: auto (default: the best of the pointer policy, the min-max "
        "local search, with several drones the neural makespan decoder, and OR-Tools within "
        "--assign-budget-s; the winner is printed) or one of mavswarm assign's",
    )
    pl.add_argument(
        "--assign-budget-s",
        type=float,
        default=1.0,
        help="with --policy auto: the seconds the methods share (OR-Tools gets the rest)",
    )
    pl.add_argument("--out", required=True, help="directory for N.plan, N.waypoints, plan.png")
    pl.add_argument("--clearance-m", type=float, default=0.3)
    pl.add_argument("--speed-m-s", type=float, default=1.5)
    pl.add_argument("--acceptance-m", type=float, default=0.2, help="waypoint radius (param2)")
    pl.add_argument(
        "--alt-m",
        type=float,
        default=None,
        help="2D cruise altitude (default the scenario's cruise_alt_m)",
    )
    pl.add_argument("--finish", choices=("land", "rtl", "none"), default="land")
    pl.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default=None,
        help="mission layout for every vehicle (default each vehicle's own)",
    )
    return ap


def mission_main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    try:
        if args.cmd == "show":
            say(show(read_mission_file(args.file), args.file))
            return 0
        if args.cmd == "plan":
            return _run_plan(args)
        if args.cmd == "upload":
            return asyncio.run(_run_upload(args))
        return asyncio.run(_run_download(args))
    except VehicleError as exc:
        print(f"{PROG} {args.cmd}: {exc}", file=sys.stderr)
        return 1
    except (MavswarmError, ValueError, OSError) as exc:
        print(f"{PROG} {args.cmd}: {exc}", file=sys.stderr)
        return 2
