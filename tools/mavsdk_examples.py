"""Run MAVSDK-Python's examples' flows against the SITL stub and tabulate what passes.

Each flow (``tests/sim/mavsdk_flows``: one per script of examples/ in
github.com/mavlink/MAVSDK-Python 3.15.3, rewritten for the installed MAVSDK 4's asyncio API)
runs against a FRESH stub process (``python -m sim``, one vehicle, free ports on 127.0.0.1) per
flow and per personality, under the flow's wall-clock timeout. Recorded: pass, fail (the
exception and the call, e.g. "COMMAND_DENIED at manual_control.start_position_control"),
timeout, or n/a (the example cannot apply to that autopilot; the reason is given), and whether
the stub's stderr holds a traceback. Prints a line per flow and a table (example x personality);
``--json PATH`` writes everything.

    python tools/mavsdk_examples.py --json out/mavsdk_examples.json
    python tools/mavsdk_examples.py --only takeoff_and_land,mission --autopilot px4

Exit status 1 when a stub printed a traceback, else 0 (failing examples are the table's
business, not an error of the runner).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.sim.mavsdk_flows import AUTOPILOTS, FLOWS, Flow, FlowResult, run_flow, session  # noqa: E402
from tests.sim.stub_process import stub_process  # noqa: E402

UPSTREAM = (
    "github.com/mavlink/MAVSDK-Python examples/ at tag 3.15.3 (ac45ab3; same at main 4fab80e)"
)


async def _in_session(flow: Flow, autopilot: str, url: str) -> FlowResult:
    async with session(url, autopilot, flow.speedup) as ctx:
        return await run_flow(flow, ctx)


def run_one(flow: Flow, autopilot: str) -> tuple[FlowResult, str]:
    """One flow on a fresh stub of ``autopilot``; returns the result and the stub's stderr."""
    why = flow.why_not(autopilot)
    if why is not None:
        return FlowResult(flow.name, autopilot, "n/a", why), ""
    t0 = time.monotonic()
    args = ("--autopilot", autopilot, *flow.stub_args)
    with stub_process(*args, vehicles=1, api=True, speedup=flow.speedup) as stub:
        url = f"udpin://127.0.0.1:{stub.api_base}"
        loop = asyncio.new_event_loop()
        try:
            coro = asyncio.wait_for(_in_session(flow, autopilot, url), flow.timeout_s + 30.0)
            result = loop.run_until_complete(coro)
        except Exception as exc:  # the session itself (connect) failed
            status = "timeout" if isinstance(exc, TimeoutError) else "fail"
            result = FlowResult(flow.name, autopilot, status, f"{type(exc).__name__}: {exc}")
        finally:
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()  # does not wait for MAVSDK calls still blocked in executor threads
        alive = stub.alive()
        stub.stop()
    result.wall_s = round(time.monotonic() - t0, 2)
    result.stub_traceback = "Traceback" in stub.stderr
    result.stub_faults = stub.summary.get("faults")
    if not alive:
        last = (stub.stderr.strip().splitlines() or [""])[-1][:160]
        result.status, result.detail = "fail", f"the stub exited ({stub.returncode}: {last})"
    return result, stub.stderr


def table(results: list[FlowResult], autopilots: list[str]) -> str:
    cell: dict[tuple[str, str], str] = {}
    for r in results:
        mark = r.status + (" +traceback" if r.stub_traceback else "")
        cell[(r.example, r.autopilot)] = mark
    names = sorted({r.example for r in results})
    width = max(len(n) for n in names)
    lines = [f"| {'example':{width}} | " + " | ".join(f"{a:12}" for a in autopilots) + " |"]
    lines.append(f"|{'-' * (width + 2)}|" + "|".join("-" * 14 for _ in autopilots) + "|")
    for n in names:
        lines.append(
            f"| {n:{width}} | "
            + " | ".join(f"{cell.get((n, a), ''):12}" for a in autopilots)
            + " |"
        )
    passed = {a: sum(r.status == "pass" for r in results if r.autopilot == a) for a in autopilots}
    lines.append("passed: " + ", ".join(f"{a} {passed[a]}/{len(names)}" for a in autopilots))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default="", help="comma-separated example names (default: all)")
    ap.add_argument("--autopilot", choices=["px4", "ardupilot", "both"], default="both")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--mavsdk-log", action="store_true", help="show MAVSDK's own log lines")
    args = ap.parse_args(argv)
    if not args.mavsdk_log:
        from mavsdk.logging import log_subscribe

        log_subscribe(lambda level, message, file, line: True)  # True: not printed
    names = [n for n in args.only.split(",") if n] or sorted(FLOWS)
    unknown = [n for n in names if n not in FLOWS]
    if unknown:
        ap.error(f"unknown example(s): {', '.join(unknown)}; known: {', '.join(sorted(FLOWS))}")
    autopilots = list(AUTOPILOTS) if args.autopilot == "both" else [args.autopilot]
    import mavsdk

    print(f"MAVSDK {mavsdk.__version__}; flows of {UPSTREAM}", flush=True)
    results: list[FlowResult] = []
    stderr_tails: dict[str, str] = {}
    total = len(names) * len(autopilots)
    try:
        for k, (name, autopilot) in enumerate(((n, a) for n in names for a in autopilots), 1):
            result, err = run_one(FLOWS[name], autopilot)
            results.append(result)
            if result.stub_traceback:
                stderr_tails[f"{name}/{autopilot}"] = err[-4000:]
            tb = "  STUB TRACEBACK" if result.stub_traceback else ""
            print(
                f"[{k:2}/{total}] {name:32} {autopilot:9} {result.status:7}"
                f" {result.wall_s:6.1f} s  {result.detail}{tb}",
                flush=True,
            )
    except KeyboardInterrupt:  # Ctrl-C: the stub of the flow is stopped; report what ran
        print(f"interrupted after {len(results)} of {total}", flush=True)
    print()
    if results:
        print(table(results, autopilots), flush=True)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        doc: dict[str, Any] = {
            "mavsdk": mavsdk.__version__,
            "upstream": UPSTREAM,
            "results": [asdict(r) for r in results],
            "stub_stderr_with_traceback": stderr_tails,
        }
        args.json.write_text(json.dumps(doc, indent=1, default=str) + "\n")
    return 1 if any(r.stub_traceback for r in results) else 0


if __name__ == "__main__":
    rc = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)  # MAVSDK calls still blocked in executor threads must not hold the exit
