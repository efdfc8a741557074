"""The stub reports its EKF as each autopilot does, read by pymavlink over loopback UDP:
ArduCopter's EKF_STATUS_REPORT and PX4's ESTIMATOR_STATUS, without an absolute horizontal
position (constant-position mode) until ``ekf_align_s`` after the fix, with it after, and the
GPS's accuracy in PX4's report."""

from __future__ import annotations

import asyncio
import time
from typing import Any

from pymavlink import mavutil

from mavswarm.mavlink.dialect import mavlink as mav
from sim.gps import GpsNoiseConfig
from sim.swarm import SwarmConfig, specs_for
from tests.sim.sim_helpers import running_sim

ALIGN_S = 3.0
SPEEDUP = 5.0


def _reports(gcs_port: int, wall_s: float) -> list[tuple[int, str, float, int, float, float]]:
    """Blocking (run in a thread): every EKF report heard for ``wall_s``, as (system id, type,
    the vehicle's boot time at the last position message, flags, horizontal ratio,
    horizontal accuracy or NaN)."""
    m = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{gcs_port}", source_system=255, dialect="ardupilotmega"
    )
    out: list[tuple[int, str, float, int, float, float]] = []
    boot_s: dict[int, float] = {}
    try:
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            msg: Any = m.recv_match(
                type=["EKF_STATUS_REPORT", "ESTIMATOR_STATUS", "GLOBAL_POSITION_INT"],
                blocking=True,
                timeout=0.2,
            )
            if msg is None:
                continue
            sid = msg.get_srcSystem()
            if msg.get_type() == "GLOBAL_POSITION_INT":
                boot_s[sid] = msg.time_boot_ms / 1000.0
            elif msg.get_type() == "EKF_STATUS_REPORT":
                out.append(
                    (
                        sid,
                        "ardu",
                        boot_s.get(sid, 0.0),
                        msg.flags,
                        msg.pos_horiz_variance,
                        float("nan"),
                    )
                )
            else:
                out.append(
                    (
                        sid,
                        "px4",
                        boot_s.get(sid, 0.0),
                        msg.flags,
                        msg.pos_horiz_ratio,
                        msg.pos_horiz_accuracy,
                    )
                )
    finally:
        m.close()
    return out


async def test_each_autopilot_reports_its_ekf_and_the_gps_comes_in_after_alignment() -> None:
    cfg = SwarmConfig(
        vehicles=specs_for(2, ["ardupilot", "px4"]),
        speedup=SPEEDUP,
        ekf_align_s=ALIGN_S,
        gps=GpsNoiseConfig(sigma_m=1.5),
    )
    async with running_sim(cfg=cfg) as sim:
        got = await asyncio.to_thread(_reports, sim.gcs_port, 9.0 / SPEEDUP * 2)
    kinds = {sid: kind for sid, kind, *_ in got}
    assert kinds == {1: "ardu", 2: "px4"}  # each personality its own message, only that one
    has_abs = mav.ESTIMATOR_POS_HORIZ_ABS | mav.ESTIMATOR_VELOCITY_HORIZ
    for sid in (1, 2):
        mine = [r for r in got if r[0] == sid]
        before = [r for r in mine if r[2] < ALIGN_S - 0.5]
        after = [r for r in mine if r[2] > ALIGN_S + 0.5]
        assert before, f"vehicle {sid}: no report before the alignment"
        assert after, f"vehicle {sid}: no report after the alignment"
        for _, _, _, flags, ratio, _ in before:
            assert flags & mav.ESTIMATOR_ATTITUDE
            assert not flags & has_abs
            assert flags & mav.ESTIMATOR_CONST_POS_MODE
            assert ratio == 0.0
        for _, kind, _, flags, ratio, acc in after:
            assert flags & has_abs == has_abs
            assert not flags & mav.ESTIMATOR_CONST_POS_MODE
            assert 0.0 < ratio < 0.8
            if kind == "px4":
                assert abs(acc - 1.5) < 1e-6  # the GPS's sigma
