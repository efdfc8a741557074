"""``mavswarm-sim`` / ``python -m sim``: run a swarm of simulated ArduCopter-like and PX4-like
vehicles on loopback UDP.

Examples::

    mavswarm-sim --vehicles 3 --autopilot px4              # 14540..14542 + 14550
    mavswarm-sim --scenario missions/sim-two-drones.json --speedup 5 --log run.npz
    mavswarm-sim --vehicles 10 --shared-port 14600 --gcs-port 14550

The endpoints are printed at start; SIGINT/SIGTERM stop the run cleanly, write the log and
print a summary (collisions, distance flown, PoI reached).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import math
import signal
import sys
from collections.abc import Sequence
from dataclasses import replace

from mavswarm.errors import MavswarmError
from mavswarm.scenario import Home, load_scenario
from sim import gps
from sim.personality import param_problem
from sim.server import PortConfig, SimServer
from sim.swarm import Swarm, SwarmConfig, config_from_scenario, specs_for


def _home(text: str) -> Home:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected three numbers, got {text!r}") from exc
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"latitude/longitude out of range: {text!r}")
    return Home(lat, lon, alt)


def _speedup(text: str) -> float:
    if text in ("max", "inf"):
        return math.inf
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"speedup must be > 0, got {text!r}")
    return value


def _sigma_m(text: str) -> float:
    """A noise standard deviation: a finite number >= 0."""
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def _port(text: str) -> int | None:
    value = int(text)
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range: {text}")
    return value or None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mavswarm-sim", description=__doc__.splitlines()[0])
    ap.add_argument(
        "--vehicles",
        type=int,
        default=None,
        help="number of vehicles (default 1, or the scenario's)",
    )
    ap.add_argument(
        "--autopilot",
        choices=["ardupilot", "px4"],
        default=None,
        help="personality of every vehicle (default: the scenario's, or ardupilot)",
    )
    ap.add_argument("--scenario", default=None, help="scenario JSON (mavswarm.scenario format)")
    ap.add_argument("--speedup", type=_speedup, default=1.0, help="K times real time ('max')")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--gps-noise-m",
        type=_sigma_m,
        default=0.0,
        help="GPS error standard deviation (horizontal, metres)",
    )
    ap.add_argument(
        "--baro-noise-m",
        type=_sigma_m,
        default=0.0,
        help="barometer error standard deviation (metres of pressure altitude, correlated "
        "over 30 s; default 0: exact)",
    )
    ap.add_argument(
        "--gps-fix-delay-s",
        type=float,
        default=None,
        help="no GPS fix (nor home) for this long after boot (default 0, or the "
        "scenario's gps_fix_delay_s)",
    )
    ap.add_argument(
        "--ekf-align-s",
        type=_sigma_m,
        default=0.0,
        help="the autopilot's EKF uses the GPS this long after the first fix; until then its "
        "EKF_STATUS_REPORT / ESTIMATOR_STATUS has no absolute horizontal position (default 0)",
    )
    ap.add_argument("--home", type=_home, default=None, help="LAT,LON,ALT (AMSL)")
    ap.add_argument(
        "--camera",
        action="store_true",
        help="each vehicle carries a MAVLink camera, component 100 (default: the scenario's "
        "camera parameter, else none)",
    )
    ap.add_argument("--log", default=None, help="write the flight log (.npz) here at exit")
    ap.add_argument(
        "--duration", type=float, default=None, help="stop after this many simulated seconds"
    )
    ap.add_argument("--bind", default="127.0.0.1", help="address the vehicles bind")
    ap.add_argument("--target-host", default="127.0.0.1", help="where the vehicles send")
    ap.add_argument(
        "--local-port-base", type=int, default=14580, help="vehicle i binds this + i (0: ephemeral)"
    )
    ap.add_argument(
        "--api-port-base", type=_port, default=14540, help="vehicle i sends to this + i (0: off)"
    )
    ap.add_argument(
        "--gcs-port", type=_port, default=14550, help="every vehicle also sends here (0: off)"
    )
    ap.add_argument(
        "--shared-port",
        type=_port,
        default=None,
        help="all vehicles on this one bound port (distinct system ids)",
    )
    ap.add_argument(
        "--max-peers",
        type=int,
        default=8,
        help="senders each vehicle port answers besides its destinations (default 8)",
    )
    ap.add_argument(
        "--peer-timeout-s",
        type=float,
        default=10.0,
        help="a sender silent this long (wall clock) is no longer answered (10)",
    )
    ap.add_argument("--first-sysid", type=int, default=1)
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set an autopilot parameter on every vehicle (repeatable)",
    )
    ap.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return ap


def make_swarm(args: argparse.Namespace) -> Swarm:
    params: dict[str, float] = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        if not sep:
            raise MavswarmError(f"--param expects NAME=VALUE, got {item!r}")
        try:
            number = float(value)
        except ValueError:
            raise MavswarmError(f"--param {item}: {value.strip()!r} is not a number") from None
        name = name.strip().upper()
        problem = param_problem(name, number)
        if problem is not None:
            raise MavswarmError(f"--param {item}: {problem}")
        params[name] = number
    gps_cfg = gps.GpsNoiseConfig(sigma_m=args.gps_noise_m)
    baro_cfg = gps.BaroNoiseConfig(sigma_m=args.baro_noise_m)
    if args.scenario:
        scenario = load_scenario(args.scenario)
        cfg = config_from_scenario(
            scenario,
            gps=gps_cfg,
            baro=baro_cfg,
            speedup=args.speedup,
            seed=args.seed,
            params=params,
        )
        vehicles = cfg.vehicles
        if args.vehicles is not None:
            if args.vehicles > len(vehicles):
                raise MavswarmError(
                    f"{args.scenario}: --vehicles {args.vehicles} but the "
                    f"scenario defines {len(vehicles)}"
                )
            vehicles = vehicles[: args.vehicles]
        if args.autopilot:
            vehicles = tuple(replace(v, autopilot=args.autopilot) for v in vehicles)
        cfg = replace(cfg, vehicles=vehicles)
        if args.gps_fix_delay_s is not None:
            cfg = replace(cfg, gps_fix_delay_s=args.gps_fix_delay_s)
        cfg = replace(cfg, ekf_align_s=args.ekf_align_s)
        if args.home is not None:
            cfg = replace(cfg, home=args.home)
        if getattr(args, "camera", False):
            cfg = replace(cfg, camera=True)
        return Swarm(cfg, scenario)
    n = 1 if args.vehicles is None else args.vehicles
    if not 1 <= n <= 254:
        raise MavswarmError(f"--vehicles must be 1..254, got {n}")
    cfg = SwarmConfig(
        vehicles=specs_for(n, args.autopilot or "ardupilot", args.first_sysid),
        gps=gps_cfg,
        baro=baro_cfg,
        speedup=args.speedup,
        seed=args.seed,
        params=params,
        gps_fix_delay_s=args.gps_fix_delay_s or 0.0,
        ekf_align_s=args.ekf_align_s,
        camera=getattr(args, "camera", False),
    )
    if args.home is not None:
        cfg = replace(cfg, home=args.home)
    return Swarm(cfg)


async def _run(args: argparse.Namespace) -> int:
    swarm = make_swarm(args)
    ports = PortConfig(
        bind_host=args.bind,
        target_host=args.target_host,
        local_base=args.local_port_base,
        api_base=args.api_port_base,
        gcs_port=args.gcs_port,
        shared_port=args.shared_port,
        max_peers=args.max_peers,
        peer_timeout_s=args.peer_timeout_s,
    )
    server = SimServer(swarm, ports)
    await server.start()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, server.stop)
    if not args.quiet:
        speed = "max" if math.isinf(args.speedup) else f"{args.speedup:g}x"
        print(
            f"mavswarm-sim: {swarm.n} vehicle(s), speedup {speed}, home "
            f"{swarm.geo.lat0_deg:.6f},{swarm.geo.lon0_deg:.6f},{swarm.geo.alt0_m:g}",
            flush=True,
        )
        for line in server.describe():
            print("  " + line, flush=True)
    for warning in server.warnings:
        print(f"mavswarm-sim: warning: {warning}", file=sys.stderr, flush=True)
    try:
        await server.run(args.duration)
    finally:
        server.close()
        if args.log:
            swarm.log.save(args.log)
        if not args.quiet:
            summary = swarm.summary()
            summary.update({k: round(v, 3) for k, v in server.stats().items()})
            print("mavswarm-sim summary: " + json.dumps(summary), flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.max_peers < 0 or not args.peer_timeout_s > 0:
        print("mavswarm-sim: --max-peers must be >= 0 and --peer-timeout-s > 0", file=sys.stderr)
        return 2
    # contained faults (sim.swarm.Swarm.fault) are reported as one line each on stderr
    logging.basicConfig(
        level=logging.WARNING, format="mavswarm-sim: %(message)s", stream=sys.stderr
    )
    try:
        return asyncio.run(_run(args))
    except MavswarmError as exc:
        print(f"mavswarm-sim: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"mavswarm-sim: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
