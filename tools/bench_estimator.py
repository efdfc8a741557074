"""Benchmark the onboard estimator against the SITL stub's truth, and the planner tick.

1. Starts the stub as a separate process (``python -m sim``: one ArduCopter-like and one
   PX4-like vehicle, ``--gps-noise-m 1.5``, a flight log) on free loopback ports.
2. The world: 16 pillars (2 m x 2 m, 30 m tall) on a 16 m grid; each vehicle flies a random
   walk along the lanes between them (lane crossings at -16, 0, 16 m, out to +-30 m) at 10 m
   altitude with GUIDED / OFFBOARD velocity setpoints through ``mavswarm.mavlink.client``,
   steering on the reported position (as a drone without a better estimate would), driven by
   telemetry time.
3. Records LOCAL_POSITION_NED (position and velocity, time_boot_ms), GPS_RAW_INT (h_acc,
   v_acc, vel_acc), ATTITUDE (yaw), OBSTACLE_DISTANCE, EXTENDED_SYS_STATE (landed),
   HOME_POSITION and SCALED_PRESSURE of every vehicle, then feeds them through
   ``mavswarm.onboard.estimator`` offline in arrival order (the filter is causal, so this is
   what the loop computes online):
   GPS + velocity only; + "landed at home" before take-off; + the range scans against the
   known pillars; + both; + landed and the barometer (SCALED_PRESSURE, ``--baro-noise-m``);
   + all three; and through a white-noise constant-velocity Kalman filter (no bias
   state) as the baseline.
4. Reads the truth from the stub's log (``sim.log.read_log``; its ``t_s`` is the same
   simulated clock as time_boot_ms, checked: the log's reported position must match the
   telemetry's) and prints RMS / median / p95 horizontal and 3D errors, raw vs filtered, and
   their ratio, for the whole run and for the airborne part; ``--json PATH`` writes them.
5. A micro-benchmark of ``mavswarm.onboard.planner.plan_step`` (with the safety filter, 3
   neighbours, 72 range returns, the paper-2d map) and of one estimator cycle.

This is a tool, not library code: it may import ``sim``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update

from mavswarm.mavlink.client import VehicleHandle, connect
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ProtocolError
from mavswarm.onboard import estimator as est
from mavswarm.onboard import planner as pl
from mavswarm.onboard import range_fusion as rf
from mavswarm.onboard.demo import stub_command
from mavswarm.ports import free_udp_port
from mavswarm.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
FloatArray = npt.NDArray[np.float64]


# -- 1-3: fly the stub and record telemetry ----------------------------------------------------

DEBUG = False  # print the steering every 2 s
LANES_M = (-16.0, 0.0, 16.0)
PILLARS_M = (-24.0, -8.0, 8.0, 24.0)


async def _fly_one(
    h: VehicleHandle,
    rows: list[list[float]],
    scans: list[list[float]],
    gps: dict[int, tuple[float, ...]],
    rng: np.random.Generator,
    flight_s: float,
    alt_m: float,
    speed_m_s: float,
    phases: dict[int, list[float]],
    speedup: float,
    lags: dict[int, list[float]],
) -> None:
    px4 = h.autopilot == mav.MAV_AUTOPILOT_PX4
    sysid = h.sysid
    tel = h.telemetry(
        "LOCAL_POSITION_NED",
        "GPS_RAW_INT",
        "ATTITUDE",
        "OBSTACLE_DISTANCE",
        "EXTENDED_SYS_STATE",
        "HOME_POSITION",
        "SCALED_PRESSURE",
        maxsize=10000,
    )
    with contextlib.suppress(ProtocolError):  # the barometer at the position rate
        await h.set_message_interval("SCALED_PRESSURE", interval_s=0.1)
    last_t = 0.0
    yaw = float("nan")
    landed = 0.0  # MAV_LANDED_STATE_ON_GROUND seen last
    home_down = float("nan")  # HOME_POSITION.z, the ground the vehicle took off from
    baro_alt = baro_t = float("nan")  # the newest pressure altitude (m, ISA) and its time
    cmd: list[float] | None = None  # the latest velocity command; None = not streaming
    lag = lags.setdefault(sysid, [0.0])  # how far this consumer fell behind (s, vehicle time)

    async def stream() -> None:  # repeat the latest command at 20 Hz of simulated time
        while True:
            if cmd is not None:
                h.send_velocity_ned(*cmd)
            await asyncio.sleep(0.05 / speedup)

    async def record_until(pred: Any) -> None:
        nonlocal last_t, yaw, landed, home_down, baro_alt, baro_t
        async for m in tel:
            await asyncio.sleep(0)  # a queue with a backlog never yields: let the sender run
            kind = m.get_type()
            if kind == "GPS_RAW_INT":
                gps[sysid] = (m.h_acc / 1000.0, m.v_acc / 1000.0, m.vel_acc / 1000.0)
                continue
            if kind == "ATTITUDE":
                yaw = float(m.yaw)
                continue
            if kind == "EXTENDED_SYS_STATE":
                landed = float(m.landed_state == mav.MAV_LANDED_STATE_ON_GROUND)
                continue
            if kind == "HOME_POSITION":
                home_down = float(m.z)
                continue
            if kind == "SCALED_PRESSURE":
                baro_alt = est.pressure_altitude_m(float(m.press_abs))
                baro_t = m.time_boot_ms / 1000.0
                continue
            if kind == "OBSTACLE_DISTANCE":
                rng_m, bear = rf.ranges_from_obstacle_distance(
                    m.distances,
                    m.increment_f or m.increment,
                    m.angle_offset,
                    m.min_distance,
                    m.max_distance,
                    yaw,
                )
                scans.append([sysid, m.time_usec / 1e6, *rng_m.tolist(), *bear.tolist()])
                continue
            last_t = m.time_boot_ms / 1000.0
            newest = h.position  # updated on receipt, ahead of this queue when it lags
            if newest is not None:
                lag[0] = max(lag[0], newest.time_boot_s - last_t)
            acc = gps.get(sysid, (float("nan"),) * 3)
            kin = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
            rows.append([sysid, last_t, *kin, *acc, landed, home_down, baro_alt, baro_t])
            if pred(m):
                return

    sender = asyncio.create_task(stream())
    try:
        t0 = time.monotonic()
        await record_until(lambda m: sysid in gps or time.monotonic() - t0 > 20)
        t_ground = last_t
        await record_until(lambda m: last_t >= t_ground + 3.0)  # some time on the ground
        if not px4:
            await h.set_mode("GUIDED")
        await h.arm()
        await h.takeoff(alt_m)
        await record_until(lambda m: -m.z >= alt_m - 0.7)
        cmd = [0.0, 0.0, 0.0]
        if px4:  # a setpoint stream for more than a second, then OFFBOARD
            start = last_t
            await record_until(lambda m: last_t >= start + 1.5)
            await h.set_mode("OFFBOARD")
        phases[sysid] = [last_t, last_t + flight_s]
        print(
            f"[bench] vehicle {sysid}: flying the lanes for {flight_s:g} s from t = {last_t:.1f} s",
            flush=True,
        )
        end = last_t + flight_s
        # a random walk over the lane crossings (and out to the lane ends), one axis at a time
        node = [1, 1]  # the (0, 0) crossing: where the vehicles take off
        lanes = (-30.0, *LANES_M, 30.0)
        wp = np.array([0.0, 0.0])

        def steer(m: Any) -> bool:
            nonlocal wp, cmd
            d = wp - np.array([m.x, m.y])
            if np.linalg.norm(d) < 1.5:
                at_end = [a for a in (0, 1) if node[a] in (-1, 3)]
                if at_end:  # at a lane's end: back along that lane
                    axis = at_end[0]
                    step = 1 if node[axis] == -1 else -1
                else:
                    axis = int(rng.integers(2))
                    step = int(rng.choice([-1, 1]))
                node[axis] += step
                wp = np.array([lanes[node[0] + 1], lanes[node[1] + 1]])
                d = wp - np.array([m.x, m.y])
            dist = float(np.linalg.norm(d))
            v = d / max(dist, 1e-9) * min(speed_m_s, dist)
            cmd = [float(v[0]), float(v[1]), float(np.clip(-alt_m - m.z, -1, 1))]
            h.send_velocity_ned(*cmd)  # at once, and repeated by the sender
            if DEBUG and int(last_t * 10) % 20 == 0:
                print(
                    sysid,
                    round(last_t, 1),
                    wp,
                    np.round([m.x, m.y, m.vx, m.vy], 1),
                    np.round(cmd, 1),
                    flush=True,
                )
            return last_t >= end

        await record_until(steer)
        cmd = [0.0, 0.0, 0.0]
        print(f"[bench] vehicle {sysid}: done at t = {last_t:.1f} s", flush=True)
    finally:
        sender.cancel()


async def fly(
    args: argparse.Namespace, out: Path
) -> tuple[FloatArray, FloatArray, dict[int, list[float]], Path]:
    port = free_udp_port()
    log_path = out / "bench_estimator_flight.npz"
    scen = out / "bench_estimator_scenario.json"
    cmd = stub_command(
        scen,
        speedup=args.speedup,
        gcs_port=port,
        log_path=log_path,
        seed=args.seed,
        extra=(
            "--gps-noise-m",
            str(args.gps_noise_m),
            "--baro-noise-m",
            str(args.baro_noise_m),
            "--quiet",
        ),
    )
    scen.write_text(
        json.dumps(
            {
                "name": "bench-estimator",
                "dims": 3,
                "home": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0},
                "area": {"min": [-40, -40, 0], "max": [40, 40, 30]},
                "obstacles": [
                    {"type": "box", "min": [x - 1, y - 1, 0], "max": [x + 1, y + 1, 30]}
                    for x in PILLARS_M
                    for y in PILLARS_M
                ],
                "vehicles": [
                    {"system_id": 1, "spawn": [0, -1.5, 0], "autopilot": "ardupilot"},
                    {"system_id": 2, "spawn": [0, 1.5, 0], "autopilot": "px4"},
                ],
                "pois": [{"position": [10, 10, 10], "priority": "low"}],
            }
        )
    )
    stub = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    rows: list[list[float]] = []
    scans: list[list[float]] = []
    phases: dict[int, list[float]] = {}
    lags: dict[int, list[float]] = {}
    try:
        async with connect(f"udpin:127.0.0.1:{port}") as conn:
            handles = await conn.wait_vehicles(2, timeout_s=30)
            gps: dict[int, tuple[float, ...]] = {}
            await asyncio.gather(
                *(
                    _fly_one(
                        h,
                        rows,
                        scans,
                        gps,
                        np.random.default_rng([args.seed, h.sysid]),
                        args.flight_s,
                        10.0,
                        args.speed_m_s,
                        phases,
                        args.speedup,
                        lags,
                    )
                    for h in handles
                )
            )
    finally:
        stub.send_signal(signal.SIGINT)
        try:
            stub.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            stub.kill()
            stub.communicate()
    for sysid, lag in lags.items():
        phases.setdefault(sysid, [0.0, 0.0]).append(lag[0])
    return np.array(rows, dtype=float), np.array(scans, dtype=float), phases, log_path


# -- 3: the filters --------------------------------------------------------------------------


def run_filter(
    rows: FloatArray,
    cfg: est.EstimatorConfig,
    scans: FloatArray | None = None,
    boxes_ned_m: FloatArray | None = None,
    *,
    landed: bool = False,
    baro: bool = False,
) -> tuple[FloatArray, FloatArray, float, int, int]:
    """(filtered position at each fix, sigmas, mean CPU seconds per fix cycle, gate drops,
    range returns fused) for one vehicle; ``scans`` rows are (sysid, t, 72 ranges,
    72 bearings), fused in time order with the fixes when given; with ``landed``, fixes taken
    while the vehicle reported ON_GROUND before its first take-off also fuse "down = home's
    down" (``est.update_landed``); with ``baro``, the barometer as the loop fuses it
    (``VehicleLoop._absorb_baro``): its pressure altitude averaged on that ground as the
    reference, then ``reference - altitude`` as a height in the air (``est.update_height``),
    each sample once, carried to the fix's time, none older than 0.3 s."""
    on_ground = took_off = False
    out = np.zeros((len(rows), 3))
    sig = np.zeros(len(rows))
    s: est.EstimatorState | None = None
    drops = fused = 0
    b = est.BaroState()
    events = [(float(r[1]), 0, k) for k, r in enumerate(rows)]
    if scans is not None and boxes_ned_m is not None:
        events += [(float(sc[1]), 1, k) for k, sc in enumerate(scans)]
    events.sort()
    cpu = 0.0
    for t, kind, k in events:
        c0 = time.process_time()
        if kind == 1:
            if s is not None and scans is not None and boxes_ned_m is not None:
                s = est.predict(s, t, cfg)
                s, n = rf.update_ranges(s, scans[k, 2:74], scans[k, 74:146], boxes_ned_m, cfg)
                fused += n
            cpu += time.process_time() - c0
            continue
        r = rows[k]
        pos, vel, h_acc, v_acc, vel_acc = r[2:5], r[5:8], r[8], r[9], r[10]
        if s is None:
            s = est.init(t, pos, vel, cfg, h_acc_m=h_acc, v_acc_m=v_acc)
        else:
            s = est.predict(s, t, cfg)
            s, ok1 = est.update_position(s, pos, h_acc, v_acc, cfg)
            s, ok2 = est.update_velocity(s, vel, vel_acc, cfg)
            drops += (not ok1) + (not ok2)
        if r[11] > 0.5:
            on_ground = True  # reported ON_GROUND (nothing is known before the first report)
        elif on_ground:
            took_off = True
        ground = on_ground and not took_off and np.isfinite(r[12])
        if landed and ground:
            s, _ = est.update_landed(s, float(r[12]), cfg)
        if baro and np.isfinite(r[13]):
            # the newest sample as the loop absorbs it (samples between fixes: the newest)
            b = est.baro_absorb(b, float(r[13]), float(r[14]), float(r[12]) if ground else None)
            z = est.baro_height(b, t, float(s.x[5]), 0.3)
            if z is not None:
                s, _ = est.update_height(s, z, cfg)
                b = b._replace(fused_t_s=b.t_s)
        out[k] = est.position_ned_m(s)
        sig[k] = est.position_sigma_m(s)
        cpu += time.process_time() - c0
    return out, sig, cpu / max(len(rows), 1), drops, fused


def run_white_kf(rows: FloatArray, cfg: est.EstimatorConfig) -> FloatArray:
    """Baseline: constant velocity, fixes as white noise of the reported accuracy."""
    x = np.concatenate([rows[0, 2:5], rows[0, 5:8]])
    P = np.diag([2.25, 2.25, 5.0, 0.01, 0.01, 0.01])
    H = np.eye(6)
    out = np.zeros((len(rows), 3))
    q = cfg.accel_psd_scale * cfg.max_accel_m_s2**2
    t_prev = rows[0, 1]
    for k, r in enumerate(rows):
        dt = r[1] - t_prev
        t_prev = r[1]
        if dt > 0:
            F = np.eye(6)
            F[0:3, 3:6] = dt * np.eye(3)
            Q = np.zeros((6, 6))
            Q[0:3, 0:3] = q * dt**3 / 3 * np.eye(3)
            Q[0:3, 3:6] = Q[3:6, 0:3] = q * dt**2 / 2 * np.eye(3)
            Q[3:6, 3:6] = q * dt * np.eye(3)
            x, P = kf_predict(x, P, F=F, Q=Q)
        sh = max(r[8], cfg.pos_sigma_floor_m)
        sv = max(r[9], cfg.pos_sigma_floor_m)
        sw = max(r[10], cfg.vel_sigma_floor_m_s)
        R = np.diag([sh**2, sh**2, sv**2, sw**2, sw**2, sw**2])
        x, P = kf_update(x, P, r[2:8], R, H)
        out[k] = x[0:3]
    return out


# -- 4: statistics ---------------------------------------------------------------------------


def stats(err: FloatArray) -> dict[str, float]:
    h = np.linalg.norm(err[:, :2], axis=1)
    d3 = np.linalg.norm(err, axis=1)
    return {
        "h_rms_m": float(np.sqrt(np.mean(h**2))),
        "h_median_m": float(np.median(h)),
        "h_p95_m": float(np.percentile(h, 95)),
        "d3_rms_m": float(np.sqrt(np.mean(d3**2))),
        "d3_median_m": float(np.median(d3)),
        "d3_p95_m": float(np.percentile(d3, 95)),
    }


VARIANTS = (
    "raw",
    "white_kf",
    "filtered",
    "filtered_landed",
    "filtered_ranges",
    "filtered_all",
    "filtered_landed_baro",
    "filtered_all_baro",
)
FILTERS = VARIANTS[1:]
LABELS = {
    "raw": "raw",
    "white_kf": "white KF",
    "filtered": "GPS+vel",
    "filtered_landed": "+landed",
    "filtered_ranges": "+ranges",
    "filtered_all": "+both",
    "filtered_landed_baro": "+l+baro",
    "filtered_all_baro": "+all+baro",
}


def evaluate(
    rows: FloatArray,
    scans: FloatArray,
    phases: dict[int, list[float]],
    log_path: Path,
    cfg: est.EstimatorConfig,
) -> dict[str, Any]:
    from sim.log import read_log

    log = read_log(log_path)
    boxes = np.array(
        [[[x - 1, y - 1, -30.0], [x + 1, y + 1, 0.0]] for x in PILLARS_M for y in PILLARS_M]
    )
    res: dict[str, Any] = {"per_vehicle": {}, "cycle_us": [], "cycle_ranges_us": []}
    pooled: dict[str, dict[str, list[FloatArray]]] = {
        ph: {v: [] for v in VARIANTS} for ph in ("all", "airborne")
    }
    for sysid in sorted({int(s) for s in rows[:, 0]}):
        r = rows[rows[:, 0] == sysid]
        r = r[np.argsort(r[:, 1], kind="stable")]
        r = r[np.isfinite(r[:, 8])]
        if r.shape[1] < 13:  # telemetry recorded before the landed/home columns
            r = np.hstack([r, np.zeros((len(r), 1)), np.full((len(r), 1), np.nan)])
        if r.shape[1] < 15:  # ... before the barometer's (the baro rows then equal the others)
            r = np.hstack([r, np.full((len(r), 15 - r.shape[1]), np.nan)])
        sc = scans[scans[:, 0] == sysid] if len(scans) else np.zeros((0, 146))
        col = log.column(sysid)
        truth = np.stack(
            [np.interp(r[:, 1], log.t_s, log.truth_ned_m[:, col, a]) for a in range(3)], axis=1
        )
        # the log samples every 0.1 s, telemetry one physics step later: the reported position
        # at the log sample just before must agree up to the motion in that step
        near = np.clip(np.searchsorted(log.t_s, r[:, 1], side="right") - 1, 0, len(log.t_s) - 1)
        align_m = float(np.median(np.abs(log.reported_ned_m[near, col] - r[:, 2:5])))
        if align_m > 0.1:
            raise SystemExit(
                f"vehicle {sysid}: telemetry and log disagree by {align_m:.3f} m "
                "(median): time alignment broken"
            )
        filt, sig, cyc, drops, _ = run_filter(r, cfg)
        filt_l, _, _, _, _ = run_filter(r, cfg, landed=True)
        filt_r, sig_r, cyc_r, drops_r, fused = run_filter(r, cfg, sc, boxes)
        filt_a, _, _, _, _ = run_filter(r, cfg, sc, boxes, landed=True)
        filt_lb, _, _, _, _ = run_filter(r, cfg, landed=True, baro=True)
        filt_ab, _, _, _, _ = run_filter(r, cfg, sc, boxes, landed=True, baro=True)
        white = run_white_kf(r, cfg)
        res["cycle_us"].append(cyc * 1e6)
        res["cycle_ranges_us"].append(cyc_r * 1e6)
        t_air = phases.get(sysid, [r[0, 1], r[-1, 1]])[:2]
        lag_s = phases.get(sysid, [0.0, 0.0, float("nan")])[2:3] or [float("nan")]
        masks = {
            "all": np.ones(len(r), bool),
            "airborne": (r[:, 1] >= t_air[0]) & (r[:, 1] <= t_air[1]),
        }
        per: dict[str, Any] = {
            "samples": len(r),
            "scans": len(sc),
            "align_median_m": align_m,
            "gate_drops": drops,
            "gate_drops_ranges": drops_r,
            "range_returns_fused": fused,
            "duration_s": float(r[-1, 1] - r[0, 1]),
            "max_consumer_lag_s": float(lag_s[0]),
            "max_truth_offset_m": float(np.abs(truth[:, :2]).max()),
            "airborne_s": float(t_air[1] - t_air[0]),
        }
        for ph, mk in masks.items():
            e = {
                "raw": r[mk, 2:5] - truth[mk],
                "white_kf": white[mk] - truth[mk],
                "filtered": filt[mk] - truth[mk],
                "filtered_landed": filt_l[mk] - truth[mk],
                "filtered_ranges": filt_r[mk] - truth[mk],
                "filtered_all": filt_a[mk] - truth[mk],
                "filtered_landed_baro": filt_lb[mk] - truth[mk],
                "filtered_all_baro": filt_ab[mk] - truth[mk],
            }
            per[ph] = {k: stats(v) for k, v in e.items()}
            for v in FILTERS:
                for m in ("h_rms_m", "d3_rms_m"):
                    per[ph][f"ratio_{m}_{v}"] = per[ph][v][m] / per[ph]["raw"][m]
            per[ph]["mean_sigma_m"] = float(sig[mk].mean())
            per[ph]["mean_sigma_ranges_m"] = float(sig_r[mk].mean())
            for k, v in e.items():
                pooled[ph][k].append(v)
        res["per_vehicle"][str(sysid)] = per
    res["pooled"] = {}
    for ph, d in pooled.items():
        res["pooled"][ph] = {k: stats(np.vstack(v)) for k, v in d.items()}
        p = res["pooled"][ph]
        for m in METRICS:
            for v in FILTERS:
                p[f"ratio_{m}_{v}"] = p[v][m] / p["raw"][m]
    return res


METRICS = ("h_rms_m", "h_median_m", "h_p95_m", "d3_rms_m", "d3_median_m", "d3_p95_m")


# -- 5: micro-benchmarks ---------------------------------------------------------------------


def bench_planner(n_ticks: int = 400) -> dict[str, float]:
    s = load_scenario(ROOT / "missions" / "paper-2d.json")
    cfg = pl.LocalPlannerConfig()
    world = pl.PlannerWorld.from_scenario(s, cfg)
    rng = np.random.default_rng(0)
    pos = np.array([20.5, 8.5, -5.0])
    goal = np.array([2.5, 2.5, -5.0])
    ang = np.radians(np.arange(72) * 5.0)
    st = pl.PlannerState()
    nbs = tuple(
        pl.Neighbour(k + 2, np.array([10.0 + 3 * k, 10.0, -5.0]), np.zeros(3), 0.5, 0.1)
        for k in range(3)
    )
    times = []
    c0 = 0.0
    for k in range(n_ticks):
        rp = pos[None, :] + 4.0 * np.stack([np.cos(ang), np.sin(ang), np.zeros(72)], axis=1)
        inp = pl.PlannerInputs(pos, np.zeros(3), 0.5, goal, rp, nbs)
        if k == 1:
            c0 = time.process_time()
        best = np.inf
        new: tuple[Any, ...] = (st, np.zeros(3), None)
        for _rep in range(3):  # the minimum of 3 is the least disturbed by other processes
            t0 = time.perf_counter()
            out = pl.plan_step(st, inp, world, cfg, rng)
            best = min(best, time.perf_counter() - t0)
            if _rep == 0:
                new = out
        st, v = new[0], new[1]
        times.append(best)
        pos = pos + v * cfg.dt_s
    cpu_ms = (time.process_time() - c0) / (n_ticks - 1) / 3 * 1e3
    t = np.array(times[1:]) * 1e3  # the first tick builds the wavefront
    # machine load indicator: one tiny numpy call (about 1.5 us on an idle x86 core)
    a = np.ones(3)
    reps = []
    for _ in range(20):
        c1 = time.perf_counter()
        for _ in range(1000):
            np.linalg.norm(a)
        reps.append((time.perf_counter() - c1) / 1000 * 1e6)
    norm_us = float(min(reps))
    return {
        "plan_step_median_ms": float(np.median(t)),
        "plan_step_p95_ms": float(np.percentile(t, 95)),
        "plan_step_first_ms": float(times[0] * 1e3),
        "plan_step_cpu_mean_ms": cpu_ms,
        "numpy_norm3_us": norm_us,
    }


def print_table(res: dict[str, Any]) -> None:
    for ph in ("all", "airborne"):
        p = res["pooled"][ph]
        print(f"\n{ph} samples (both vehicles pooled): error (m), then ratio to raw")
        print(f"{'metric':<17}" + "".join(f"{LABELS[v]:>10}" for v in VARIANTS))
        for m in METRICS:
            print(f"{m:<17}" + "".join(f"{p[v][m]:>10.3f}" for v in VARIANTS))
        for m in METRICS:
            print(
                f"{'ratio ' + m[:-2]:<17}{'':>10}"
                + "".join(f"{p[f'ratio_{m}_{v}']:>10.3f}" for v in FILTERS)
            )
    for sysid, per in res["per_vehicle"].items():
        a = per["airborne"]
        print(
            f"vehicle {sysid}: {per['samples']} fixes, {per['scans']} scans over "
            f"{per['duration_s']:.0f} s ({per['airborne_s']:.0f} s airborne); airborne h-RMS "
            f"ratio {a['ratio_h_rms_m_filtered']:.3f} (GPS+vel), "
            f"{a['ratio_h_rms_m_filtered_ranges']:.3f} (+ranges); 3D-RMS ratio "
            f"{a['ratio_d3_rms_m_filtered']:.3f} / {a['ratio_d3_rms_m_filtered_landed']:.3f}"
            f" (+landed) / {a['ratio_d3_rms_m_filtered_all']:.3f} (+both) / "
            f"{a['ratio_d3_rms_m_filtered_all_baro']:.3f} (+both+baro); gate drops "
            f"{per['gate_drops']}, range returns fused {per['range_returns_fused']}; "
            f"farthest from the centre {per['max_truth_offset_m']:.1f} m (lanes end at 30 m), "
            f"telemetry consumer lag up to {per['max_consumer_lag_s']:.2f} s"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--gps-noise-m", type=float, default=1.5)
    ap.add_argument(
        "--baro-noise-m",
        type=float,
        default=0.3,
        help="the stub's barometer error (m, Gauss-Markov over 30 s; 0: exact)",
    )
    ap.add_argument("--flight-s", type=float, default=150.0, help="simulated seconds of flight")
    ap.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        help="stub speedup; above 1 this client falls behind the telemetry on a "
        "loaded 2-core machine (see max_consumer_lag_s)",
    )
    ap.add_argument("--speed-m-s", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=None, help="keep the stub's log and telemetry here")
    ap.add_argument(
        "--replay",
        default=None,
        metavar="DIR",
        help="evaluate a flight recorded before with --out DIR (no new flight)",
    )
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_estimator_"))
    out.mkdir(parents=True, exist_ok=True)
    cfg = est.EstimatorConfig()
    t0 = time.monotonic()
    if args.replay:
        rec = Path(args.replay)
        rows = np.load(rec / "bench_estimator_telemetry.npy")
        scans = np.load(rec / "bench_estimator_scans.npy")
        phases = {
            int(k): v
            for k, v in json.loads((rec / "bench_estimator_phases.json").read_text()).items()
        }
        log_path = rec / "bench_estimator_flight.npz"
    else:
        rows, scans, phases, log_path = asyncio.run(fly(args, out))
        np.save(out / "bench_estimator_telemetry.npy", rows)
        np.save(out / "bench_estimator_scans.npy", scans)
        (out / "bench_estimator_phases.json").write_text(json.dumps(phases))
    res = evaluate(rows, scans, phases, log_path, cfg)
    res["config"] = {
        "gps_noise_m": args.gps_noise_m,
        "baro_noise_m": args.baro_noise_m,
        "flight_s": args.flight_s,
        "speed_m_s": args.speed_m_s,
        "seed": args.seed,
        "speedup": args.speedup,
        "estimator": cfg.__dict__,
    }
    res["wall_s"] = time.monotonic() - t0
    res["micro"] = bench_planner()
    res["micro"]["estimator_cycle_us"] = float(np.mean(res["cycle_us"]))
    res["micro"]["estimator_cycle_with_ranges_us"] = float(np.mean(res["cycle_ranges_us"]))
    print_table(res)
    m = res["micro"]
    print(
        f"\nestimator CPU per fix (predict + position + velocity update): "
        f"{m['estimator_cycle_us']:.0f} us; with the range scans: "
        f"{m['estimator_cycle_with_ranges_us']:.0f} us"
    )
    print(
        f"plan_step with safety filter (best of 3 per tick): median "
        f"{m['plan_step_median_ms']:.3f} ms wall, "
        f"mean {m['plan_step_cpu_mean_ms']:.3f} ms CPU, p95 {m['plan_step_p95_ms']:.3f} ms "
        f"(first tick {m['plan_step_first_ms']:.1f} ms); load indicator: np.linalg.norm of "
        f"3 floats {m['numpy_norm3_us']:.1f} us (about 1.5 us on an idle core)"
    )
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
