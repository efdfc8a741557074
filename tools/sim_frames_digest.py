"""The SHA-256 digest of every MAVLink frame a seeded in-process stub scenario emits.

A reference for the stub's encoding and telemetry: N vehicles (4 by default, 10 for the
batched builders of :mod:`sim.batch`; ArduCopter and PX4 alternating, 3 m apart so that each
sees the others in its range sensor, GPS noise on) take off, fly to points 30 m away and back,
with the inertial sensor streams and AUTOPILOT_VERSION requested on the first vehicle and the
GPS fix of the second lost for two seconds; each vehicle's queued messages are drained after
every physics step and packed as MAVLink 2 frames with the vehicle's system id, component 1.
The clock's UTC start is fixed, so the frames depend on nothing but the code. Streams the
stub gained after the recorded reference (:data:`NEWER_STREAMS`: the EKF reports) are switched
off as a ground station would, so the frames still compare like with like.

``tests/sim/test_sim_encoding_equivalence.py`` compares today's stub with the digest this
script printed for the code before the fast encoder and the batched telemetry
(``--encoder pymavlink`` packs with pymavlink's generated ``pack``, the encoder the stub used
then; ``fast`` uses :mod:`mavswarm.mavlink.fastpack` through the codec).

Usage: ``PYTHONPATH=<tree> python tools/sim_frames_digest.py [--vehicles 4] [--steps 1000]
[--encoder pymavlink|fast]``.
"""

from __future__ import annotations

import argparse
import hashlib
import math
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from sim.gps import GpsNoiseConfig
from sim.swarm import Swarm, SwarmConfig, specs_for

UNIX_START_S = 1_700_000_000.0
STEPS = 1000  # 10 simulated seconds
VEHICLES = 4
_REQUESTED = (
    mav.MAVLINK_MSG_ID_HIGHRES_IMU,
    mav.MAVLINK_MSG_ID_SCALED_IMU,
    mav.MAVLINK_MSG_ID_RAW_IMU,
    mav.MAVLINK_MSG_ID_SCALED_PRESSURE,
)
NEWER_STREAMS = (mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS)


def scenario_swarm(n: int = VEHICLES) -> Swarm:
    aps = ["ardupilot" if i % 2 == 0 else "px4" for i in range(n)]
    sw = Swarm(
        SwarmConfig(
            vehicles=specs_for(n, aps, spacing_m=3.0),
            gps=GpsNoiseConfig(sigma_m=0.7),
            seed=42,
        )
    )
    sw.clock.unix_start_s = UNIX_START_S
    for v in sw.vehicles:
        if v.is_ardupilot:
            v.try_mode(v.p.mode("GUIDED").custom_mode)
        v.arm()
        v.takeoff(8.0 + v.i)
    for node in sw.nodes:
        for msgid in NEWER_STREAMS:
            node.intervals.set_interval_us(msgid, -1)  # DISABLED (not sent by one personality)
    first = sw.nodes[0]
    for msgid in _REQUESTED:
        first.intervals.set_interval_us(msgid, 200_000)
    first.intervals.request_once(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    return sw


def _fly(sw: Swarm, step: int) -> None:
    """The scenario's commands at physics step ``step``."""
    if step == 400:
        sw.set_gps_fix(sw.vehicles[1].system_id, mav.GPS_FIX_TYPE_NO_FIX)
    if step == 600:
        sw.set_gps_fix(sw.vehicles[1].system_id, mav.GPS_FIX_TYPE_3D_FIX)
    if step in (300, 700):
        north = 30.0 if step == 300 else 0.0
        for v in sw.vehicles:
            lat, lon, alt = sw.geo.to_geodetic(np.array([[north, 3.0 * v.i, -10.0]]))
            v.reposition(float(lat[0]), float(lon[0]), float(alt[0]), 0.0, math.nan)


def frames(
    steps: int = STEPS, encoder: str = "pymavlink", vehicles: int = VEHICLES
) -> Iterator[bytes]:
    """The frames of the scenario in the order the stub sends them."""
    sw = scenario_swarm(vehicles)
    encoders: list[Callable[[Any], bytes]] = []
    for v in sw.vehicles:
        if encoder == "pymavlink":
            link = mav.MAVLink(None, srcSystem=v.system_id, srcComponent=1)

            def enc(m: Any, link: Any = link) -> bytes:
                buf = bytes(m.pack(link))
                link.seq = (link.seq + 1) & 0xFF
                return buf

            encoders.append(enc)
        else:
            from mavswarm.mavlink.codec import Codec

            codec = Codec(v.system_id, 1)
            encoders.append(codec.encode_frame)
    for step in range(steps):
        _fly(sw, step)
        sw.step()
        for i in range(sw.n):
            for m in sw.drain(i):
                yield encoders[i](m)


def digest(
    steps: int = STEPS, encoder: str = "pymavlink", vehicles: int = VEHICLES
) -> tuple[str, int]:
    """(hex SHA-256 of the concatenated frames, number of frames)."""
    h = hashlib.sha256()
    n = 0
    for f in frames(steps, encoder, vehicles):
        h.update(f)
        n += 1
    return h.hexdigest(), n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=STEPS)
    ap.add_argument("--vehicles", type=int, default=VEHICLES)
    ap.add_argument("--encoder", choices=("pymavlink", "fast"), default="pymavlink")
    args = ap.parse_args(argv)
    hexdigest, n = digest(args.steps, args.encoder, args.vehicles)
    print(f"{hexdigest} {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
