"""Benchmark of the MAVLink core: codec throughput vs raw pymavlink, and mission upload times.

Usage::

    python tools/bench_mavlink.py --json out/bench_mavlink.json [--messages 250] [--repeats 400]
                                  [--retries 10] [--skip-missions]

1. Encode and decode of the same message mix (HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE,
   MISSION_ITEM_INT, COMMAND_LONG, SYS_STATUS, VFR_HUD, LOCAL_POSITION_NED, PARAM_VALUE,
   STATUSTEXT), one frame per call as over UDP, through the core's ``Codec`` and through a bare
   pymavlink ``MAVLink`` object (``msg.pack(mav)`` with its own sequence bookkeeping;
   ``parse_buffer``). Raw and core run back to back, in random order, in ``--repeats`` paired
   rounds of ``--messages`` messages, so both see the same load on a shared machine; the ratio
   is the median of the per-round core/raw ratios (quartiles shown), the rates come from the
   median round times.
   ``core_decode`` is ``Codec.decode_datagram``, what the UDP transports use.
2. Mission upload over loopback UDP, ground ``MissionClient`` -> vehicle ``MissionServer``, each
   on its own :class:`~mavswarm.mavlink.client.Node`, for 100 and 700 items at 0 % and 20 %
   loss. The loss is seeded and injected in the ground transport in both directions (so each
   direction of the link loses 20 %). Timeouts are the guide's defaults (1.5 s, 0.25 s per
   item); the retry budget is ``--retries`` (the guide's default 5 makes a 700-item upload at
   20 % loss fail most of the time: each item needs a request/reply round trip that succeeds
   with p = 0.64, and six failures in a row somewhere in 700 items are likely).
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import platform
import random
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mavswarm.mavlink.client import Node
from mavswarm.mavlink.codec import Codec
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import (
    MissionClient,
    MissionConfig,
    MissionItem,
    MissionServer,
    MissionTransferFailed,
    UploadComplete,
)
from mavswarm.mavlink.transport import LossConfig, open_transport


def message_mix(n: int) -> list[Any]:
    """``n`` messages cycling through a typical telemetry + control mix."""
    makers: list[Callable[[int], Any]] = [
        lambda i: mav.MAVLink_heartbeat_message(2, 3, 81, 4, 4, 3),
        lambda i: mav.MAVLink_global_position_int_message(
            i, 473977420 + i, 85455940 - i, 488000 + i, 10000, 120, -35, 4, 9000
        ),
        lambda i: mav.MAVLink_attitude_message(i, 0.01, -0.02, 1.57, 0.001, 0.002, 0.003),
        lambda i: mav.MAVLink_mission_item_int_message(
            1,
            1,
            i % 700,
            6,
            16,
            0,
            1,
            0.0,
            2.0,
            0.0,
            float("nan"),
            473977420 + i,
            85455940,
            10.0,
            0,
        ),
        lambda i: mav.MAVLink_command_long_message(1, 1, 400, i % 5, 1, 0, 0, 0, 0, 0, 0),
        lambda i: mav.MAVLink_sys_status_message(
            0x3F, 0x3F, 0x3F, 250, 12100, -1, 87, 0, 0, 0, 0, 0, 0
        ),
        lambda i: mav.MAVLink_vfr_hud_message(3.2, 3.1, 90, 45, 10.5, 0.2),
        lambda i: mav.MAVLink_local_position_ned_message(i, 1.0, 2.0, -10.0, 0.1, 0.2, 0.0),
        lambda i: mav.MAVLink_param_value_message(b"WPNAV_SPEED", 500.0, 9, 900, i % 900),
        lambda i: mav.MAVLink_statustext_message(6, b"Mission: 3 WP", 0, 0),
    ]
    return [makers[i % len(makers)](i) for i in range(n)]


def bench_codec(n: int, repeats: int) -> dict[str, Any]:
    msgs = message_mix(n)
    frames = [Codec(1, 1).encode(m) for m in msgs]

    def raw_encode() -> None:
        out = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        for m in msgs:
            m.pack(out)
            out.seq = (out.seq + 1) % 256

    def core_encode() -> None:
        codec = Codec(1, 1)
        for m in msgs:
            codec.encode(m)

    def raw_decode() -> None:
        parser = mav.MAVLink(None)
        got = 0
        for f in frames:
            r = parser.parse_buffer(f)
            if r:
                got += len(r)
        assert got == n

    def core_decode() -> None:
        codec = Codec(255, 190)
        got = 0
        for f in frames:
            got += len(codec.decode_datagram(f))
        assert got == n

    # Paired rounds: raw and core run back to back (in random order) on the same batch, so both
    # see the same load on a shared machine; the ratio is the median of the per-round ratios
    # and the rates come from the median round times.
    cases = {"encode": (raw_encode, core_encode), "decode": (raw_decode, core_decode)}
    rng = random.Random(0)
    times: dict[str, tuple[list[float], list[float]]] = {op: ([], []) for op in cases}
    for r in range(repeats):
        for op, (raw_fn, core_fn) in cases.items():
            pair = [(0, raw_fn), (1, core_fn)]
            rng.shuffle(pair)
            gc.collect()
            gc.disable()  # no collector pause inside a timed batch
            try:
                for which, fn in pair:
                    t0 = time.perf_counter()
                    fn()
                    times[op][which].append(time.perf_counter() - t0)
            finally:
                gc.enable()
        if (r + 1) % 50 == 0 or r + 1 == repeats:
            print(f"  codec round {r + 1}/{repeats}", file=sys.stderr)
    result: dict[str, Any] = {"messages_per_round": n, "rounds": repeats}
    for op, (raw_t, core_t) in times.items():
        ratios = [c / r for r, c in zip(raw_t, core_t, strict=True)]
        raw, core = statistics.median(raw_t), statistics.median(core_t)
        result[op] = {
            "raw_msgs_per_s": n / raw,
            "core_msgs_per_s": n / core,
            "raw_us_per_msg": raw / n * 1e6,
            "core_us_per_msg": core / n * 1e6,
            "ratio_core_over_raw": statistics.median(ratios),
            "ratio_quartiles": statistics.quantiles(ratios, n=4),
        }
    return result


def make_items(n: int) -> list[MissionItem]:
    return [
        MissionItem(seq=i, x=473977420 + 100 * i, y=85455940 + 37 * i, z=10.0 + i % 7)
        for i in range(n)
    ]


async def upload_once(n: int, loss: float, retries: int, seed: int) -> dict[str, Any]:
    config = MissionConfig(retries=retries)
    server = MissionServer(system_id=1, component_id=1, config=config)
    client = MissionClient(system_id=255, component_id=190, config=config)
    vehicle_t = await open_transport("udpin:127.0.0.1:0")
    addr = vehicle_t.local_address
    assert addr is not None
    ground_t = await open_transport(
        f"udpout:127.0.0.1:{addr[1]}", loss=LossConfig(loss, seed=seed) if loss else None
    )
    vehicle = Node(vehicle_t, system_id=1, component_id=1, machines=[server])
    ground = Node(ground_t, system_id=255, component_id=190, machines=[client])
    done: asyncio.Future[object] = asyncio.get_running_loop().create_future()

    def on_event(ev: object) -> None:
        if isinstance(ev, UploadComplete | MissionTransferFailed) and not done.done():
            done.set_result(ev)

    ground.on_event(on_event)
    vehicle.start()
    ground.start()
    items = make_items(n)
    try:
        t0 = time.perf_counter()
        client.start_upload(items, target_system=1, target_component=1, now_s=ground.now())
        ground.poke()
        ev = await asyncio.wait_for(done, timeout=600)
        dt = time.perf_counter() - t0
        ok = isinstance(ev, UploadComplete) and list(server.items()) == items
        return {
            "items": n,
            "loss": loss,
            "retries": retries,
            "seconds": dt,
            "completed": ok,
            "result": type(ev).__name__ if ok else repr(getattr(ev, "error", ev)),
            "ground_packets_out": ground_t.stats.packets_out,
            "dropped_out": ground_t.stats.dropped_out,
            "dropped_in": ground_t.stats.dropped_in,
        }
    finally:
        await ground.close()
        await vehicle.close()


async def bench_missions(retries: int, seed: int) -> list[dict[str, Any]]:
    rows = []
    for loss in (0.0, 0.2):
        for n in (100, 700):
            print(f"  mission upload {n} items at {loss:.0%} loss ...", file=sys.stderr)
            rows.append(await upload_once(n, loss, retries, seed))
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", type=Path, help="write the results here")
    p.add_argument("--messages", type=int, default=250, help="messages per round")
    p.add_argument("--repeats", type=int, default=400, help="paired rounds")
    p.add_argument("--retries", type=int, default=10, help="mission retry budget")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--skip-missions", action="store_true")
    args = p.parse_args(argv)

    codec = bench_codec(args.messages, args.repeats)
    missions = [] if args.skip_missions else asyncio.run(bench_missions(args.retries, args.seed))

    print(
        f"\ncodec, mix of 10 message types, {args.repeats} paired rounds of {args.messages}"
        " messages (medians)"
    )
    print(
        f"{'op':8s} {'raw msg/s':>12s} {'core msg/s':>12s} {'raw us':>8s} {'core us':>8s}"
        f" {'core/raw':>9s} {'quartiles':>13s}"
    )
    for op in ("encode", "decode"):
        r = codec[op]
        q1, _, q3 = r["ratio_quartiles"]
        print(
            f"{op:8s} {r['raw_msgs_per_s']:12.0f} {r['core_msgs_per_s']:12.0f}"
            f" {r['raw_us_per_msg']:8.2f} {r['core_us_per_msg']:8.2f}"
            f" {r['ratio_core_over_raw']:8.3f}x {q1:6.3f}-{q3:5.3f}"
        )
    if missions:
        print("\nmission upload over loopback UDP (MissionClient -> MissionServer)")
        print(f"{'items':>6s} {'loss':>5s} {'retries':>7s} {'seconds':>8s} {'ok':>4s}  result")
        for row in missions:
            print(
                f"{row['items']:6d} {row['loss']:5.0%} {row['retries']:7d}"
                f" {row['seconds']:8.2f} {'yes' if row['completed'] else 'NO':>4s}"
                f"  {row['result']}"
            )
    doc = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "codec": codec,
        "mission_upload": missions,
    }
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        print(f"\nwrote {args.json}")
    failed = [row for row in missions if not row["completed"]]
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
