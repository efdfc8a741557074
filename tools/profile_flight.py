"""Where the onboard process's CPU goes in flight: one closed-loop flight on the stub, sampled
by CPU time.

    python tools/profile_flight.py --drones 8 --json out/profile.json

Why not cProfile: it times every call by the wall clock, and its own cost is large (in one
8-drone flight it raised the loops' tick measure from 1.64 to 2.67 ms). On a busy 2-core
machine a syscall that wakes another process (a ``sendto`` to the stub) is often followed by
the kernel running that process, and cProfile books those milliseconds to the syscall: 183 us
per ``sendto`` and 57 us per ``time.thread_time`` in that flight, against ~2 us of CPU each.
Here ``setitimer(ITIMER_PROF)`` raises SIGPROF every ``--interval-ms`` of this process's CPU
(user + system; the kernel rounds it up to its timer tick, 4 ms on this machine), and the
handler counts the Python stack it interrupted: a function's share of the samples is its
share of the CPU, and time spent waiting or descheduled is not counted (the statistical
profilers' method, with the standard library alone).

One skid to know: CPython runs a signal handler only where it checks for pending signals, at
a Python function's start or a loop's back-edge. The time of a C call (a numpy product) is
therefore booked to the next Python function entered after it, often a dataclass's generated
``__init__`` (``<string>:__init__``). Self shares skid that way; inclusive shares of the
calling functions are right to within that one call.

The flight is ``tools/bench_swarm.py``'s: its generated world for ``--drones`` (half
ArduCopter, half PX4, GPS noise ``--gps-noise-m``), one process flying every loop on the
local bus, the stub a separate process (not sampled). Printed: the loops' own tick measure
(``LoopResult.tick_cpu_s``), then the functions by inclusive share, with the CPU per control
tick that share means, then by self share. ``--json``: all of it, and the stacks.
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import importlib
import json
import math
import re
import signal
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
_STDLIB = re.compile(r"^.*/lib/python\d+\.\d+/")


def frame_key(code_file: str, name: str) -> str:
    """``path:function``, the path relative to the checkout, site-packages or the stdlib."""
    for marker in ("site-packages/", str(ROOT) + "/"):
        if marker in code_file:
            return f"{code_file.split(marker, 1)[1]}:{name}"
    return f"{_STDLIB.sub('', code_file)}:{name}"


@dataclass
class Samples:
    """The stacks counted by :func:`sample` (innermost frame first, at most ``depth``)."""

    interval_s: float
    depth: int = 256
    stacks: collections.Counter[tuple[str, ...]] = field(default_factory=collections.Counter)

    @property
    def total(self) -> int:
        return sum(self.stacks.values())

    def record(self, frame: FrameType | None) -> None:
        keys: list[str] = []
        while frame is not None and len(keys) < self.depth:
            keys.append(frame_key(frame.f_code.co_filename, frame.f_code.co_name))
            frame = frame.f_back
        self.stacks[tuple(keys)] += 1

    def inclusive(self) -> collections.Counter[str]:
        """Samples with the function anywhere on the stack (counted once per sample)."""
        out: collections.Counter[str] = collections.Counter()
        for st, k in self.stacks.items():
            for key in set(st):
                out[key] += k
        return out

    def self_(self) -> collections.Counter[str]:
        """Samples with the function innermost."""
        out: collections.Counter[str] = collections.Counter()
        for st, k in self.stacks.items():
            if st:
                out[st[0]] += k
        return out

    def children(self, parent: str) -> collections.Counter[str]:
        """Samples under ``parent`` by the function it called (``(self)``: in it)."""
        out: collections.Counter[str] = collections.Counter()
        for st, k in self.stacks.items():
            if parent in st:
                i = st.index(parent)
                out[st[i - 1] if i > 0 else "(self)"] += k
        return out


@contextmanager
def sample(interval_s: float = 0.001, depth: int = 256) -> Iterator[Samples]:
    """Count this process's Python stacks every ``interval_s`` of its CPU time, or every timer
    tick of the kernel if that is longer (main thread; restores the previous SIGPROF handler
    and stops the timer on exit)."""
    if not interval_s > 0:
        raise ValueError(f"interval_s must be > 0, got {interval_s!r}")
    out = Samples(interval_s, depth)

    def handler(signum: int, frame: FrameType | None) -> None:
        out.record(frame)

    old = signal.signal(signal.SIGPROF, handler)
    signal.setitimer(signal.ITIMER_PROF, interval_s, interval_s)
    try:
        yield out
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0.0, 0.0)
        signal.signal(signal.SIGPROF, old)


def fly(
    drones: int, seed: int, gps_noise_m: float, timeout_s: float, s: Samples
) -> tuple[Any, float, float]:
    """One flight of bench_swarm's world, sampled from its start (the stub up, the imports
    done); the fly report, and the process CPU and wall seconds of the sampled part."""
    if str(ROOT / "tools") not in sys.path:
        sys.path.insert(0, str(ROOT / "tools"))
    bs = importlib.import_module("bench_swarm")  # the script beside this one

    from mavswarm.onboard.bus import LocalHub
    from mavswarm.onboard.fly import fly_swarm
    from mavswarm.onboard.loop import LoopConfig
    from mavswarm.planning.scenarios import swarm_world_doc

    doc = swarm_world_doc(drones, seed)
    cfg = LoopConfig(gamma_m=1.0, record_track=True)  # as bench_swarm flies
    with (
        tempfile.TemporaryDirectory() as work,
        bs.stub(doc, Path(work), 1.0, gps_noise_m, baro_noise=0.3) as (path, port, *_),
    ):
        scenario = bs.load_scenario(path)
        c0, w0 = time.process_time(), time.monotonic()
        signal.setitimer(signal.ITIMER_PROF, s.interval_s, s.interval_s)
        rep = asyncio.run(
            fly_swarm(
                scenario,
                [f"udpin:127.0.0.1:{port}"],
                policy="local-search",
                cfg=cfg,
                hub=LocalHub(),
                timeout_s=timeout_s,
            )
        )
        signal.setitimer(signal.ITIMER_PROF, 0.0, 0.0)
        return rep, time.process_time() - c0, time.monotonic() - w0


def table(
    s: Samples, cpu_s: float, ticks: int, top: int, under: Sequence[str] = ()
) -> dict[str, Any]:
    """Shares (%) and CPU per tick (ms) of the top functions, inclusive and self, and of what
    each function in ``under`` called."""
    n = max(s.total, 1)
    per_tick_ms = cpu_s * 1e3 / max(ticks, 1)

    def rows(c: collections.Counter[str]) -> list[dict[str, Any]]:
        return [
            {"function": k, "share_pct": 100.0 * v / n, "ms_per_tick": per_tick_ms * v / n}
            for k, v in c.most_common(top)
        ]

    return {
        "inclusive": rows(s.inclusive()),
        "self": rows(s.self_()),
        "under": {parent: rows(s.children(parent)) for parent in under},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gps-noise-m", type=float, default=1.5)
    ap.add_argument("--timeout-s", type=float, default=300.0)
    ap.add_argument(
        "--interval-ms",
        type=float,
        default=1.0,
        help="CPU time between samples (at least the kernel's timer tick, e.g. 4 ms at 250 Hz)",
    )
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument(
        "--under",
        action="append",
        default=["mavswarm/onboard/loop.py:_tick"],
        help="also break this function down by its callees (repeatable)",
    )
    ap.add_argument("--json", default=None, metavar="PATH")
    args = ap.parse_args(argv)
    if args.drones < 1 or not args.interval_ms > 0:
        ap.error("--drones must be >= 1 and --interval-ms > 0")

    print(f"flying {args.drones} drones, sampling every {args.interval_ms} ms of CPU ...")
    with sample(args.interval_ms / 1e3) as s:
        signal.setitimer(signal.ITIMER_PROF, 0.0, 0.0)  # not the imports: fly() starts it
        rep, cpu_s, wall_s = fly(args.drones, args.seed, args.gps_noise_m, args.timeout_s, s)
    ticks = [x for r in rep.results for x in r.tick_cpu_s]
    mapped = sum(len(r.mapped) for r in rep.results)
    loop_ms = float(np.mean(ticks) * 1e3) if ticks else math.nan
    print(
        f"{mapped} PoI mapped; {len(ticks)} ticks; process CPU {cpu_s:.1f} s in {wall_s:.1f} s "
        f"({cpu_s * 1e3 / max(len(ticks), 1):.2f} ms per tick); the loops' own tick measure "
        f"{loop_ms:.2f} ms; {s.total} samples, one per {cpu_s * 1e3 / max(s.total, 1):.1f} ms "
        "of CPU (the kernel's timer tick rounds the interval up)"
    )
    out = table(s, cpu_s, len(ticks), args.top, args.under)
    sections = [(f"{kind:>9s} %", out[kind]) for kind in ("inclusive", "self")]
    sections += [(f"under {parent}:", rows) for parent, rows in out["under"].items()]
    for title, rows in sections:
        print(f"\n{title}   ms/tick  function" if title.endswith("%") else f"\n{title}")
        for r in rows:
            print(f"{r['share_pct']:11.1f} {r['ms_per_tick']:9.3f}  {r['function']}")
    if args.json:
        doc = {
            "drones": args.drones,
            "seed": args.seed,
            "interval_ms": args.interval_ms,
            "mapped": mapped,
            "ticks": len(ticks),
            "process_cpu_s": cpu_s,
            "wall_s": wall_s,
            "loop_tick_cpu_mean_ms": loop_ms,
            "samples": s.total,
            **out,
            "stacks": [{"stack": list(k), "samples": v} for k, v in s.stacks.most_common()],
        }
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
