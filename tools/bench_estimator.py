"""Benchmark the onboard estimator against the SITL stub's truth, and the planner tick.

1. Starts the stub as a separate process (``python -m sim``: one ArduCopter-like and one
   PX4-like vehicle, ``--gps-noise-m 1.5``, a flight log) on free loopback ports.
2. Flies each vehicle through random waypoints in a 60 m square at 10 m altitude with GUIDED /
   OFFBOARD velocity setpoints through ``mavswarm.mavlink.client``, steering on the reported
   position (as an autopilot without a better estimate would), driven by telemetry time.
3. Records LOCAL_POSITION_NED (position and velocity, time_boot_ms) and GPS_RAW_INT (h_acc,
   v_acc, vel_acc) of every vehicle, then feeds them through
   ``mavswarm.onboard.estimator`` offline in arrival order (the filter is causal, so this is
   what the loop computes online), and through a white-noise constant-velocity Kalman filter
   (no bias state) as the baseline.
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
import json
import signal
import socket
import subprocess
import sys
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
from mavswarm.onboard import estimator as est
from mavswarm.onboard import planner as pl
from mavswarm.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
FloatArray = npt.NDArray[np.float64]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


# -- 1-3: fly the stub and record telemetry ----------------------------------------------------

async def _fly_one(h: VehicleHandle, rows: list[list[float]], gps: dict[int, tuple[float, ...]],
                   rng: np.random.Generator, flight_s: float, alt_m: float,
                   speed_m_s: float, phases: dict[int, list[float]]) -> None:
    px4 = h.autopilot == mav.MAV_AUTOPILOT_PX4
    sysid = h.sysid
    tel = h.telemetry("LOCAL_POSITION_NED", "GPS_RAW_INT", maxsize=10000)
    last_t = 0.0

    async def record_until(pred: Any) -> None:
        nonlocal last_t
        async for m in tel:
            if m.get_type() == "GPS_RAW_INT":
                gps[sysid] = (m.h_acc / 1000.0, m.v_acc / 1000.0, m.vel_acc / 1000.0)
                continue
            last_t = m.time_boot_ms / 1000.0
            acc = gps.get(sysid, (float("nan"),) * 3)
            rows.append([sysid, last_t, m.x, m.y, m.z, m.vx, m.vy, m.vz, *acc])
            if pred(m):
                return

    t0 = time.monotonic()
    await record_until(lambda m: sysid in gps or time.monotonic() - t0 > 20)
    await record_until(lambda m: last_t >= rows[0][1] + 3.0)  # some time on the ground
    if px4:
        await h.arm()
    else:
        await h.set_mode("GUIDED")
        await h.arm()
    await h.takeoff(alt_m)
    await record_until(lambda m: -m.z >= alt_m - 0.7)
    if px4:  # a setpoint stream for more than a second, then OFFBOARD
        start = last_t

        def hold(m: Any) -> bool:
            h.send_velocity_ned(0.0, 0.0, 0.0)
            return last_t >= start + 1.2

        await record_until(hold)
        await h.set_mode("OFFBOARD")
    phases[sysid] = [last_t, last_t + flight_s]
    wp = rng.uniform(-30.0, 30.0, 2)
    end = last_t + flight_s

    def steer(m: Any) -> bool:
        nonlocal wp
        d = wp - np.array([m.x, m.y])
        if np.linalg.norm(d) < 2.0:
            wp = rng.uniform(-30.0, 30.0, 2)
            d = wp - np.array([m.x, m.y])
        v = d / max(float(np.linalg.norm(d)), 1e-9) * min(speed_m_s, float(np.linalg.norm(d)))
        h.send_velocity_ned(float(v[0]), float(v[1]), float(np.clip(-alt_m - m.z, -1, 1)))
        return last_t >= end

    await record_until(steer)
    h.send_velocity_ned(0.0, 0.0, 0.0)


async def fly(args: argparse.Namespace, out: Path) -> tuple[FloatArray, dict[int, list[float]],
                                                            Path]:
    port = free_port()
    log_path = out / "bench_estimator_flight.npz"
    scen = out / "bench_estimator_scenario.json"
    cmd = [sys.executable, "-m", "sim", "--scenario", str(scen),
           "--speedup", str(args.speedup), "--gps-noise-m", str(args.gps_noise_m),
           "--gcs-port", str(port), "--api-port-base", "0", "--local-port-base", "0",
           "--log", str(log_path), "--seed", str(args.seed), "--quiet"]
    scen.write_text(json.dumps({
        "name": "bench-estimator", "dims": 3,
        "home": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0},
        "area": {"min": [-40, -40, 0], "max": [40, 40, 30]}, "obstacles": [],
        "vehicles": [{"system_id": 1, "spawn": [0, 0, 0], "autopilot": "ardupilot"},
                     {"system_id": 2, "spawn": [0, 6, 0], "autopilot": "px4"}],
        "pois": [{"position": [10, 10, 10], "priority": "low"}]}))
    stub = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    rows: list[list[float]] = []
    phases: dict[int, list[float]] = {}
    try:
        async with connect(f"udpin:127.0.0.1:{port}") as conn:
            handles = await conn.wait_vehicles(2, timeout_s=30)
            gps: dict[int, tuple[float, ...]] = {}
            await asyncio.gather(*(_fly_one(h, rows, gps, np.random.default_rng(
                [args.seed, h.sysid]), args.flight_s, 10.0, args.speed_m_s, phases)
                for h in handles))
    finally:
        stub.send_signal(signal.SIGINT)
        try:
            stub.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            stub.kill()
            stub.communicate()
    return np.array(rows, dtype=float), phases, log_path


# -- 3: the filters --------------------------------------------------------------------------

def run_filter(rows: FloatArray, cfg: est.EstimatorConfig) -> tuple[FloatArray, FloatArray,
                                                                     float, int]:
    """(filtered positions, sigmas, mean seconds per cycle, gate drops) for one vehicle."""
    out = np.zeros((len(rows), 3))
    sig = np.zeros(len(rows))
    s: est.EstimatorState | None = None
    drops = 0
    t0 = time.perf_counter()
    for k, r in enumerate(rows):
        t, pos, vel, h_acc, v_acc, vel_acc = r[1], r[2:5], r[5:8], r[8], r[9], r[10]
        if s is None:
            s = est.init(t, pos, vel, cfg, h_acc_m=h_acc, v_acc_m=v_acc)
        else:
            s = est.predict(s, t, cfg)
            s, ok1 = est.update_position(s, pos, h_acc, v_acc, cfg)
            s, ok2 = est.update_velocity(s, vel, vel_acc, cfg)
            drops += (not ok1) + (not ok2)
        out[k] = est.position_ned_m(s)
        sig[k] = est.position_sigma_m(s)
    return out, sig, (time.perf_counter() - t0) / max(len(rows), 1), drops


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
    return {"h_rms_m": float(np.sqrt(np.mean(h**2))), "h_median_m": float(np.median(h)),
            "h_p95_m": float(np.percentile(h, 95)), "d3_rms_m": float(np.sqrt(np.mean(d3**2))),
            "d3_median_m": float(np.median(d3)), "d3_p95_m": float(np.percentile(d3, 95))}


def evaluate(rows: FloatArray, phases: dict[int, list[float]], log_path: Path,
             cfg: est.EstimatorConfig) -> dict[str, Any]:
    from sim.log import read_log

    log = read_log(log_path)
    res: dict[str, Any] = {"per_vehicle": {}, "cycle_us": []}
    pooled: dict[str, dict[str, list[FloatArray]]] = {
        ph: {"raw": [], "filtered": [], "white_kf": []} for ph in ("all", "airborne")}
    for sysid in sorted({int(s) for s in rows[:, 0]}):
        r = rows[rows[:, 0] == sysid]
        r = r[np.argsort(r[:, 1], kind="stable")]
        r = r[np.isfinite(r[:, 8])]
        col = log.column(sysid)
        truth = np.stack([np.interp(r[:, 1], log.t_s, log.truth_ned_m[:, col, a])
                          for a in range(3)], axis=1)
        # the log samples every 0.1 s, telemetry one physics step later: the reported position
        # at the log sample just before must agree up to the motion in that step
        near = np.clip(np.searchsorted(log.t_s, r[:, 1], side="right") - 1, 0,
                       len(log.t_s) - 1)
        align_m = float(np.median(np.abs(log.reported_ned_m[near, col] - r[:, 2:5])))
        if align_m > 0.1:
            raise SystemExit(f"vehicle {sysid}: telemetry and log disagree by {align_m:.3f} m "
                             "(median): time alignment broken")
        filt, sig, cyc, drops = run_filter(r, cfg)
        white = run_white_kf(r, cfg)
        res["cycle_us"].append(cyc * 1e6)
        t_air = phases.get(sysid, [r[0, 1], r[-1, 1]])
        masks = {"all": np.ones(len(r), bool),
                 "airborne": (r[:, 1] >= t_air[0]) & (r[:, 1] <= t_air[1])}
        per: dict[str, Any] = {"samples": len(r), "align_median_m": align_m, "gate_drops": drops,
                               "duration_s": float(r[-1, 1] - r[0, 1]),
                               "airborne_s": float(t_air[1] - t_air[0])}
        for ph, mk in masks.items():
            e = {"raw": r[mk, 2:5] - truth[mk], "filtered": filt[mk] - truth[mk],
                 "white_kf": white[mk] - truth[mk]}
            per[ph] = {k: stats(v) for k, v in e.items()}
            per[ph]["ratio_h_rms"] = per[ph]["filtered"]["h_rms_m"] / per[ph]["raw"]["h_rms_m"]
            per[ph]["mean_sigma_m"] = float(sig[mk].mean())
            for k, v in e.items():
                pooled[ph][k].append(v)
        res["per_vehicle"][str(sysid)] = per
    res["pooled"] = {}
    for ph, d in pooled.items():
        res["pooled"][ph] = {k: stats(np.vstack(v)) for k, v in d.items()}
        p = res["pooled"][ph]
        for m in ("h_rms_m", "h_median_m", "h_p95_m", "d3_rms_m", "d3_median_m", "d3_p95_m"):
            p[f"ratio_{m}"] = p["filtered"][m] / p["raw"][m]
    return res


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
    nbs = tuple(pl.Neighbour(k + 2, np.array([10.0 + 3 * k, 10.0, -5.0]), np.zeros(3), 0.5,
                             0.1) for k in range(3))
    times = []
    for _ in range(n_ticks):
        rp = pos[None, :] + 4.0 * np.stack([np.cos(ang), np.sin(ang), np.zeros(72)], axis=1)
        inp = pl.PlannerInputs(pos, np.zeros(3), 0.5, goal, rp, nbs)
        t0 = time.perf_counter()
        st, v, _ = pl.plan_step(st, inp, world, cfg, rng)
        times.append(time.perf_counter() - t0)
        pos = pos + v * cfg.dt_s
    t = np.array(times[1:]) * 1e3  # the first tick builds the wavefront
    return {"plan_step_median_ms": float(np.median(t)), "plan_step_p95_ms":
            float(np.percentile(t, 95)), "plan_step_first_ms": float(times[0] * 1e3)}


def print_table(res: dict[str, Any]) -> None:
    for ph in ("all", "airborne"):
        p = res["pooled"][ph]
        print(f"\n{ph} samples (both vehicles pooled)")
        print(f"{'metric':<14}{'raw':>9}{'white KF':>10}{'filtered':>10}{'ratio':>8}")
        for m in ("h_rms_m", "h_median_m", "h_p95_m", "d3_rms_m", "d3_median_m", "d3_p95_m"):
            print(f"{m:<14}{p['raw'][m]:>9.3f}{p['white_kf'][m]:>10.3f}"
                  f"{p['filtered'][m]:>10.3f}{p[f'ratio_{m}']:>8.3f}")
    for sysid, per in res["per_vehicle"].items():
        print(f"vehicle {sysid}: {per['samples']} fixes over {per['duration_s']:.0f} s "
              f"({per['airborne_s']:.0f} s airborne), airborne h-RMS ratio "
              f"{per['airborne']['ratio_h_rms']:.3f}, gate drops {per['gate_drops']}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--gps-noise-m", type=float, default=1.5)
    ap.add_argument("--flight-s", type=float, default=150.0, help="simulated seconds of flight")
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--speed-m-s", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=None, help="keep the stub's log and telemetry here")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_estimator_"))
    out.mkdir(parents=True, exist_ok=True)
    cfg = est.EstimatorConfig()
    t0 = time.monotonic()
    rows, phases, log_path = asyncio.run(fly(args, out))
    np.save(out / "bench_estimator_telemetry.npy", rows)
    res = evaluate(rows, phases, log_path, cfg)
    res["config"] = {"gps_noise_m": args.gps_noise_m, "flight_s": args.flight_s,
                     "speed_m_s": args.speed_m_s, "seed": args.seed, "speedup": args.speedup,
                     "estimator": cfg.__dict__}
    res["wall_s"] = time.monotonic() - t0
    res["micro"] = bench_planner()
    res["micro"]["estimator_cycle_us"] = float(np.mean(res["cycle_us"]))
    print_table(res)
    m = res["micro"]
    print(f"\nestimator cycle (predict + position + velocity update): "
          f"{m['estimator_cycle_us']:.0f} us")
    print(f"plan_step with safety filter: median {m['plan_step_median_ms']:.3f} ms, "
          f"p95 {m['plan_step_p95_ms']:.3f} ms (first tick {m['plan_step_first_ms']:.1f} ms)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
