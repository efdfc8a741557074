"""Fuzz the running SITL stub for as long as wanted (issue 10's standing robustness check).

Starts ``python -m sim`` (an ArduCopter and two PX4 by default, from
``missions/sim-mixed-3d.json``) on free loopback ports, sends it hostile MAVLink
(:mod:`sim.fuzz`: random bytes, valid-CRC frames of random ids, truncated payloads, extreme
values, MAVLink 1) at ``--rate`` datagrams per second for ``--duration`` seconds, then checks
that the process is alive, that every vehicle still answers a normal pymavlink client
(HEARTBEAT and a COMMAND_ACK), that its output holds no traceback and its summary no fault, and
how its memory moved. Prints progress and a table; ``--json PATH`` writes the results.

    python tools/fuzz_sim.py --duration 300 --rate 5000 --json out/fuzz_sim.json

Exit status 0 when every check holds, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

from mavswarm.ports import free_port_block
from sim import fuzz as fz

ROOT = Path(__file__).resolve().parents[1]


def _rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of fuzzing (60)")
    ap.add_argument("--rate", type=float, default=3000.0, help="datagrams per second (3000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speedup", default="5", help="the stub's --speedup (5)")
    ap.add_argument("--scenario", default=str(ROOT / "missions" / "sim-mixed-3d.json"))
    ap.add_argument(
        "--categories",
        default=",".join(fz.CATEGORIES),
        help=f"comma-separated subset of {', '.join(fz.CATEGORIES)}",
    )
    ap.add_argument("--json", default=None, help="write the results here")
    args = ap.parse_args(argv)
    categories = [c.strip() for c in args.categories.split(",") if c.strip()]
    unknown = sorted(set(categories) - set(fz.CATEGORIES))
    if unknown or not categories:
        print(
            f"fuzz_sim: unknown categories {unknown}; expected {list(fz.CATEGORIES)}",
            file=sys.stderr,
        )
        return 2
    if not (args.duration > 0 and args.rate > 0):
        print("fuzz_sim: --duration and --rate must be > 0", file=sys.stderr)
        return 2

    scenario = json.loads(Path(args.scenario).read_text())
    ids = [int(v.get("system_id", k + 1)) for k, v in enumerate(scenario["vehicles"])]
    n = len(ids)
    base = free_port_block(n)
    gcs = free_port_block(1)
    cmd = [
        sys.executable,
        "-m",
        "sim",
        "--scenario",
        args.scenario,
        "--speedup",
        args.speedup,
        "--local-port-base",
        str(base),
        "--gcs-port",
        str(gcs),
        "--api-port-base",
        "0",
    ]
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    results: dict[str, Any] = {
        "command": cmd,
        "duration_s": args.duration,
        "rate_per_s": args.rate,
        "seed": args.seed,
    }
    try:
        before = [fz.probe(base + k, sid) for k, sid in enumerate(ids)]
        if not all(p.ok for p in before):
            print("fuzz_sim: the stub does not answer before the fuzz", file=sys.stderr)
            return 1
        rss0 = _rss_kib(proc.pid)
        print(
            f"fuzz_sim: stub pid {proc.pid}, vehicles {ids} on {base}..{base + n - 1}, "
            f"RSS {rss0} KiB; fuzzing {args.duration:g} s at {args.rate:g}/s",
            flush=True,
        )

        def progress(st: fz.FuzzStats) -> None:
            alive = "alive" if proc.poll() is None else f"EXITED {proc.returncode}"
            print(
                f"  {st.wall_s:7.1f} s  sent {st.total:9d}  ({st.total / st.wall_s:7.0f}/s)  "
                f"stub {alive}, RSS {_rss_kib(proc.pid)} KiB",
                flush=True,
            )

        stats = fz.fuzz(
            [base + k for k in range(n)],
            args.duration,
            args.rate,
            seed=args.seed,
            system_ids=ids,
            categories=categories,
            progress=progress,
        )
        alive = proc.poll() is None
        rss1 = _rss_kib(proc.pid)
        after = [fz.probe(base + k, sid) for k, sid in enumerate(ids)] if alive else []
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
    summary: dict[str, Any] = {}
    for line in out.splitlines():
        if line.startswith("mavswarm-sim summary: "):
            summary = json.loads(line.split(": ", 1)[1])
    tracebacks = (out + err).count("Traceback")
    checks = {
        "alive_after_fuzz": alive,
        "answers_after_fuzz": bool(after) and all(p.ok for p in after),
        "clean_exit": proc.returncode == 0,
        "no_traceback": tracebacks == 0,
        "no_fault": summary.get("faults", 1) == 0,
    }
    results.update(
        {
            "sent": stats.datagrams,
            "bytes": stats.bytes,
            "sent_total": stats.total,
            "send_errors": stats.send_errors,
            "wall_s": round(stats.wall_s, 2),
            "stub_rx_datagrams": summary.get("rx_datagrams"),
            "stub_summary": summary,
            "rss_kib_before": rss0,
            "rss_kib_after": rss1,
            "probes_after": [
                {
                    "system_id": sid,
                    "heartbeat": p.heartbeat,
                    "command_ack": p.command_ack,
                    "heartbeat_reset": p.heartbeat_reset,
                }
                for sid, p in zip(ids, after, strict=False)
            ],
            "tracebacks": tracebacks,
            "stderr_tail": err[-2000:],
            "checks": checks,
            "ok": all(checks.values()),
        }
    )

    print()
    print(f"{'category':<16} {'datagrams':>10} {'bytes':>12}")
    for cat in fz.CATEGORIES:
        print(f"{cat:<16} {stats.datagrams[cat]:>10} {stats.bytes[cat]:>12}")
    print(f"{'total':<16} {stats.total:>10} {sum(stats.bytes.values()):>12}")
    print(
        f"\nstub read {summary.get('rx_datagrams')} datagrams (the rest the kernel dropped), "
        f"RSS {rss0} -> {rss1} KiB, sim RTF {summary.get('real_time_factor')}"
    )
    for sid, p in zip(ids, after, strict=False):
        note = " (HEARTBEAT interval had been changed; reset)" if p.heartbeat_reset else ""
        print(
            f"vehicle {sid}: heartbeat {'yes' if p.heartbeat else 'NO'}, command ack "
            f"{p.command_ack}{note}"
        )
    print()
    print(f"{'check':<22} result")
    for name, ok in checks.items():
        print(f"{name:<22} {'ok' if ok else 'FAILED'}")
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(results, indent=2) + "\n")
        print(f"\nwrote {path}")
    return 0 if results["ok"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
