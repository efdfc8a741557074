"""``mavswarm demo``: the README's main command. Starts the SITL stub as a separate process
(``python -m sim``: it is run, never imported) on free loopback ports with
``missions/demo-4.json`` (4 drones, ArduCopter and PX4, 25 PoI, obstacles, 1.5 m GPS noise),
flies it with ``mavswarm fly``'s code (:func:`mavswarm.onboard.fly.fly_swarm`), then reads the
stub's flight log (the ``.npz`` layout of ``docs/sim.md``, read with numpy alone) for the
collisions and the true trajectories, and writes ``summary.json`` and ``flight.png``.
``--auto`` runs the previous demo instead (``tools/demo.py``: precomputed AUTO missions), as
the comparison.

References: the onboard loop (``docs/onboard.md``); the stub's log format (``docs/sim.md``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mavswarm.errors import InputError, MavswarmError
from mavswarm.onboard.fly import ROOT, FlyReport, fly_swarm, print_summary, progress_printer
from mavswarm.onboard.loop import (
    LoopConfig,
    LoopResult,
)
from mavswarm.onboard.planner import PLANNERS
from mavswarm.ports import free_udp_port
from mavswarm.scenario import Scenario, load_scenario

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class StubLog:
    """The parts of the stub's ``.npz`` flight log the demo reads (``docs/sim.md``)."""

    t_s: FloatArray
    system_id: npt.NDArray[np.int64]
    truth_ned_m: FloatArray
    reported_ned_m: FloatArray
    summary: dict[str, Any]
    events: list[dict[str, Any]]

    @classmethod
    def read(cls, path: Path) -> StubLog:
        with np.load(path, allow_pickle=False) as z:
            return cls(
                z["t_s"].astype(float),
                z["system_id"].astype(np.int64),
                z["truth_ned_m"].astype(float),
                z["reported_ned_m"].astype(float),
                json.loads(str(z["summary_json"])),
                json.loads(str(z["events_json"])),
            )

    def min_separation_m(self) -> float:
        p = self.truth_ned_m
        if p.shape[1] < 2:
            return math.inf
        d = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=3)
        iu = np.triu_indices(p.shape[1], 1)
        return float(d[:, iu[0], iu[1]].min())


def pose_errors(log: StubLog, results: Sequence[LoopResult]) -> dict[str, float]:
    """RMS error of the raw fix and of the filtered pose against the stub's truth at the
    loop's tick times (truth interpolated in the log's 10 Hz samples): horizontal
    (``raw_rms_m``, ``filtered_rms_m``, their ``ratio``) and vertical (``*_down_rms_m``)."""
    raw_e: list[FloatArray] = []
    est_e: list[FloatArray] = []
    raw_d: list[FloatArray] = []
    est_d: list[FloatArray] = []
    for r in results:
        if not r.track_t_s:
            continue
        cols = np.nonzero(log.system_id == r.sysid)[0]
        if not len(cols):
            continue
        c = int(cols[0])
        t = np.asarray(r.track_t_s)
        ok = (t >= log.t_s[0]) & (t <= log.t_s[-1])
        truth = np.column_stack(
            [np.interp(t[ok], log.t_s, log.truth_ned_m[:, c, k]) for k in range(3)]
        )
        raw = np.asarray(r.track_raw_ned_m)[ok]
        est = np.asarray(r.track_est_ned_m)[ok]
        raw_e.append(np.linalg.norm(raw[:, :2] - truth[:, :2], axis=1))
        est_e.append(np.linalg.norm(est[:, :2] - truth[:, :2], axis=1))
        raw_d.append(raw[:, 2] - truth[:, 2])
        est_d.append(est[:, 2] - truth[:, 2])
    if not raw_e:
        return {
            k: math.nan
            for k in (
                "raw_rms_m",
                "filtered_rms_m",
                "ratio",
                "raw_down_rms_m",
                "filtered_down_rms_m",
            )
        }

    def rms(parts: list[FloatArray]) -> float:
        return float(np.sqrt(np.mean(np.concatenate(parts) ** 2)))

    raw_h, fil_h = rms(raw_e), rms(est_e)
    return {
        "raw_rms_m": raw_h,
        "filtered_rms_m": fil_h,
        "ratio": fil_h / raw_h if raw_h > 0 else math.nan,
        "raw_down_rms_m": rms(raw_d),
        "filtered_down_rms_m": rms(est_d),
    }


def stub_command(
    scenario: str | Path,
    *,
    speedup: float,
    gcs_port: int,
    log_path: Path,
    seed: int,
    extra: Sequence[str] = (),
) -> list[str]:
    """The command line of a SITL stub process (``python -m sim``) for ``scenario`` that sends
    to one ground port on loopback and nothing else (ephemeral vehicle ports, no API links)
    and writes its flight log: how the demos and benchmarks start it. It only builds the
    command; the bridge never imports ``sim``."""
    return [
        sys.executable,
        "-m",
        "sim",
        "--scenario",
        str(scenario),
        "--speedup",
        str(speedup),
        "--gcs-port",
        str(gcs_port),
        "--api-port-base",
        "0",
        "--local-port-base",
        "0",
        "--log",
        str(log_path),
        "--seed",
        str(seed),
        *extra,
    ]


def plot_flight(s: Scenario, log: StubLog, png: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mavswarm.mission_plan import draw_scenario

    fig, ax = plt.subplots(figsize=(7, 7))
    draw_scenario(ax, s)
    for i, sid in enumerate(log.system_id):
        tr = log.truth_ned_m[:, i, :]
        ax.plot(tr[:, 1], tr[:, 0], lw=1.3, color=f"C{i}", label=f"vehicle {sid} (truth)")
        rp = log.reported_ned_m[:, i, :]
        ax.plot(rp[:, 1], rp[:, 0], lw=0.5, color=f"C{i}", alpha=0.35)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def _demo_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="mavswarm demo", description="fly the demo swarm on the SITL stub"
    )
    ap.add_argument("--scenario", default=str(ROOT / "missions" / "demo-4.json"))
    ap.add_argument("--out", default="out/demo")
    ap.add_argument("--speedup", type=float, default=2.0, help="stub speed-up")
    ap.add_argument("--gps-noise-m", type=float, default=1.5)
    ap.add_argument(
        "--baro-noise-m",
        type=float,
        default=0.3,
        help="the stub's barometer error (m, drifting over 30 s; 0: exact)",
    )
    ap.add_argument("--policy", default="pointer")
    ap.add_argument("--bus", default="local")
    ap.add_argument("--seed", type=int, default=1, help="the stub's GPS seed")
    ap.add_argument("--timeout-s", type=float, default=150.0, help="wall-clock flight limit")
    ap.add_argument(
        "--planner",
        default="potential",
        choices=PLANNERS,
        help="local planner (as mavswarm fly --planner)",
    )
    ap.add_argument(
        "--pois",
        type=int,
        default=None,
        metavar="N",
        help="fly only the scenario's first N PoI (a shorter demo)",
    )
    ap.add_argument(
        "--auto",
        action="store_true",
        help="the comparison: precomputed AUTO missions (tools/demo.py)",
    )
    return ap


def demo_main(argv: Sequence[str]) -> int:
    args = _demo_parser().parse_args(list(argv))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.auto:
        tool = ROOT / "tools" / "demo.py"
        if not tool.is_file():
            print(
                "mavswarm demo --auto: tools/demo.py not found (needs a source checkout)",
                file=sys.stderr,
            )
            return 2
        return subprocess.call(
            [
                sys.executable,
                str(tool),
                "--scenario",
                args.scenario,
                "--speedup",
                str(args.speedup),
                "--out",
                str(out),
            ]
        )
    try:
        s = load_scenario(args.scenario)
        if args.pois is not None:
            if not 1 <= args.pois <= len(s.pois):
                raise InputError(
                    f"--pois must lie in 1..{len(s.pois)}, got {args.pois}",
                    source=s.source,
                    field="pois",
                )
            # the stub flies the same reduced scenario: write it beside the results
            doc = json.loads(Path(args.scenario).read_text())
            doc["pois"] = doc["pois"][: args.pois]
            reduced = out / "scenario.json"
            reduced.write_text(json.dumps(doc, indent=1) + "\n")
            s = load_scenario(reduced)
    except InputError as exc:
        print(f"mavswarm demo: {exc}", file=sys.stderr)
        return 2
    port = free_udp_port()
    log_path = out / "flight.npz"
    cmd = stub_command(
        s.source,
        speedup=args.speedup,
        gcs_port=port,
        log_path=log_path,
        seed=args.seed,
        extra=("--gps-noise-m", str(args.gps_noise_m), "--baro-noise-m", str(args.baro_noise_m)),
    )
    print(
        f"[demo] scenario {s.name}: {len(s.vehicles)} drones "
        f"({', '.join(v.autopilot for v in s.vehicles)}), {len(s.pois)} PoI, "
        f"{len(s.obstacles)} obstacles; GPS noise {args.gps_noise_m:g} m, "
        f"barometer {args.baro_noise_m:g} m",
        flush=True,
    )
    print(f"[demo] starting the SITL stub: python {' '.join(cmd[1:])}", flush=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    stub = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )
    t0 = time.monotonic()
    rep: FlyReport | None = None
    try:
        base = LoopConfig().planner
        cfg = LoopConfig(
            gamma_m=s.param("gamma_m", 1.0), planner=replace(base, planner=args.planner)
        )
        rep = asyncio.run(
            fly_swarm(
                s,
                [f"udpin:127.0.0.1:{port}"],
                bus_url=args.bus,
                policy=args.policy,
                cfg=cfg,
                on_event=progress_printer(t0),
                timeout_s=args.timeout_s,
            )
        )
    except (MavswarmError, OSError) as exc:
        print(f"mavswarm demo: {exc}", file=sys.stderr)
    finally:
        stub.send_signal(signal.SIGINT)
        try:
            tail = stub.communicate(timeout=30)[0]
        except subprocess.TimeoutExpired:
            stub.kill()
            tail = stub.communicate()[0]
    if rep is None:
        print("[demo] stub output:\n" + tail[-2000:], file=sys.stderr)
        return 1
    print_summary(rep)
    summary = rep.summary()
    try:
        log = StubLog.read(log_path)
    except (OSError, KeyError, ValueError) as exc:
        print(f"mavswarm demo: cannot read the stub's log {log_path}: {exc}", file=sys.stderr)
        return 1
    errs = pose_errors(log, rep.results)
    collisions = [e for e in log.events if e.get("kind") == "collision"]
    summary["stub"] = {
        **log.summary,
        "collision_events": collisions,
        "min_separation_truth_m": log.min_separation_m(),
    }
    summary["pose_error"] = errs
    summary["demo_wall_s"] = time.monotonic() - t0
    plot_flight(
        s,
        log,
        out / "flight.png",
        f"{s.name}: onboard loops on the SITL stub (truth; raw fix faint)",
    )
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    print(
        f"[demo] stub: collisions {log.summary.get('collisions')}, min separation (truth) "
        f"{log.min_separation_m():.2f} m, stub PoI reached {log.summary.get('poi_reached')}/"
        f"{log.summary.get('poi_total')}"
    )
    print(
        f"[demo] pose error vs truth (RMS, horizontal): raw fix {errs['raw_rms_m']:.2f} m, "
        f"filtered {errs['filtered_rms_m']:.2f} m (ratio {errs['ratio']:.2f}); vertical: raw "
        f"{errs['raw_down_rms_m']:.2f} m, filtered {errs['filtered_down_rms_m']:.2f} m"
    )
    print(
        f"[demo] {time.monotonic() - t0:.1f} s wall; results in {out}/ "
        "(summary.json, flight.png, flight.npz)"
    )
    ok = rep.ok and log.summary.get("collisions", 1) == 0
    return 0 if ok else 1
