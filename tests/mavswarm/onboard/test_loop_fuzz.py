"""What a vehicle sends the loop, fuzzed: every field of the telemetry the loop reads takes
its type's extremes, NaN and infinities, and random values, mixed with sane messages. The
loop must go on: no exception, no numpy warning, a finite estimate and finite, bounded
velocity commands (no simulator: the messages go straight into the loop's handlers)."""

from __future__ import annotations

import asyncio
import json
import math
import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.onboard import planner as pl
from mavswarm.onboard.bus import LocalBus, LocalHub
from mavswarm.onboard.loop import LocalFrame, VehicleLoop
from mavswarm.onboard.loop_types import LoopConfig, LoopState
from mavswarm.scenario import Home, parse_scenario

HOME = Home(47.397742, 8.545594, 488.0)
DEMO = Path(__file__).resolve().parents[3] / "missions" / "demo-4.json"
I32 = (-(2**31), 2**31 - 1)
U32 = (0, 2**32 - 1)
I16 = (-(2**15), 2**15 - 1)
U16 = (0, 2**16 - 1)
U8 = (0, 255)


def _loop(use_filter: bool, autopilot: int) -> VehicleLoop:
    vehicle = SimpleNamespace(
        sysid=1,
        compid=1,
        autopilot=autopilot,
        conn=SimpleNamespace(node=SimpleNamespace(send=lambda *a, **k: None)),
        mode="GUIDED",
        armed=True,
    )
    hub = LocalHub()
    bus = LocalBus(hub, "fuzz", 1, lost_after_s=3.0)
    hub._join(bus)
    loop = VehicleLoop(
        vehicle,  # type: ignore[arg-type]
        bus,
        cfg=LoopConfig(use_filter=use_filter),
        frame=LocalFrame(HOME),
        ground_down_m=0.0,
    )
    loop.world = pl.PlannerWorld.from_scenario(parse_scenario(json.loads(DEMO.read_text())))
    loop._task = [np.array([20.0, 20.0, -10.0]), np.array([5.0, 30.0, -10.0])]
    loop._task_geo = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]
    loop.state = LoopState.FLYING
    return loop


class _Draw:
    """Field values: mostly near a sane value, else the type's extremes or anything in it."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def int(self, lims: tuple[int, int], sane: int, spread: float = 0.0) -> int:
        lo, hi = lims
        r = self.rng.random()
        if r < 0.6:
            return int(np.clip(round(sane + self.rng.normal(0.0, spread)), lo, hi))
        if r < 0.8:
            return int(self.rng.choice([lo, hi, 0]))
        return lo + int(self.rng.random() * (hi - lo))  # any width, uint64 included

    def float(self, sane: float, spread: float = 0.0) -> float:
        if self.rng.random() < 0.6:
            return float(sane + self.rng.normal(0.0, spread))
        return float(
            self.rng.choice([math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 0.0, -0.0, 1e-45])
        )


def _message(d: _Draw, k: int, t_ms: int) -> Any:
    lat0, lon0 = round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7)
    kind = int(d.rng.integers(0, 7)) if k >= 3 else 0
    if kind in (4, 5) and d.rng.random() < 0.25:  # an EKF report instead of a position
        kind = kind + 3
    if 3 <= k < 15:  # first the landed state and the barometer in turn: the ground reference
        kind = 3 if k % 2 else 6
    if kind == 0:
        return mav.MAVLink_gps_raw_int_message(
            t_ms * 1000,
            d.int(U8, 3),
            lat0,
            lon0,
            498000,
            100,
            100,
            0,
            0,
            10,
            alt_ellipsoid=0,
            h_acc=d.int(U32, 1500, 300),
            v_acc=d.int(U32, 2200, 300),
            vel_acc=d.int(U32, 200, 50),
            hdg_acc=0,
            yaw=0,
        )
    if kind == 1:
        return mav.MAVLink_attitude_message(t_ms, 0.0, 0.0, d.float(0.3, 1.0), 0.0, 0.0, 0.0)
    if kind == 2:
        sane = d.rng.random() < 0.5
        dist = d.rng.integers(20, 1601, 72) if sane else d.rng.integers(0, 65536, 72)
        return mav.MAVLink_obstacle_distance_message(
            d.int((0, 2**64 - 1), t_ms * 1000),
            0,
            [int(x) for x in dist],
            d.int(U8, 5),
            d.int(U16, 20),
            d.int(U16, 1600),
            increment_f=d.float(5.0, 3.0),
            angle_offset=d.float(0.0, 90.0),
            frame=int(d.rng.choice([12, 12, 0, 1, d.int(U8, 12)])),
        )
    if kind == 3:  # mostly in the air, on the ground while disarmed (the baro reference)
        return mav.MAVLink_extended_sys_state_message(0, d.int(U8, 1 if k < 80 else 2))
    if kind == 6:  # the barometer: on the home's ground (488 m) first, then 10 m above it
        hpa = 955.98 if k < 80 else 954.84
        return mav.MAVLink_scaled_pressure_message(
            d.int(U32, t_ms - 20, 30), d.float(hpa, 0.01), d.float(0.0), d.int(I16, 3500)
        )
    if kind == 7:  # the autopilots' EKF reports: any flags, ratios sane or not
        return mav.MAVLink_ekf_status_report_message(
            d.int(U16, 831), d.float(0.1), d.float(0.1), d.float(0.1), d.float(0.05), 0.0, 0.0
        )
    if kind == 8:
        return mav.MAVLink_estimator_status_message(
            d.int((0, 2**64 - 1), t_ms * 1000),
            d.int(U16, 831),
            d.float(0.1),
            d.float(0.1),
            d.float(0.1),
            d.float(0.05),
            d.float(0.0),
            d.float(0.0),
            d.float(1.5),
            d.float(2.2),
        )
    north_m = 10.0 + 0.02 * k  # the vehicle creeps north at 2 m/s
    return mav.MAVLink_global_position_int_message(
        t_ms,
        d.int(I32, lat0 + round(north_m / 111_320.0 * 1e7), 20),
        d.int(I32, lon0, 20),
        d.int(I32, 498_000, 500),
        d.int(I32, 10_000, 500),
        d.int(I16, 200, 30),
        d.int(I16, 0, 30),
        d.int(I16, 0, 30),
        d.int(U16, 0),
    )


@pytest.mark.parametrize("seed", range(24))
def test_any_telemetry_leaves_the_loop_flying_on_finite_numbers(seed: int) -> None:
    rng = np.random.default_rng(seed)
    use_filter = seed % 3 != 2
    autopilot = mav.MAV_AUTOPILOT_PX4 if seed % 2 else mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    loop = _loop(use_filter, autopilot)
    draw = _Draw(rng)
    limit = max(loop.cfg.planner.speed_m_s, 1.0) * 1.5
    t_ms = 10_000
    ticks = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy warning is a value nobody checked
        for k in range(300):
            step = 100 if rng.random() < 0.9 else draw.int(U32, 100)
            t_ms = int(np.clip(t_ms + step, *U32))
            loop.v.armed = k >= 80  # type: ignore[misc]  # disarmed on the ground first
            loop._ekf_checked = k >= 80  # in the air, EKF changes are warned of
            msg = _message(draw, k, t_ms)
            loop._absorb(msg)
            e = loop._est
            if e is not None:
                assert np.isfinite(e.x).all(), (k, msg)
                assert np.isfinite(e.P).all(), (k, msg)
            if msg.get_type() == "GLOBAL_POSITION_INT":
                asyncio.run(loop._tick(msg))
                v = loop.sender._velocity
                if v is not None:
                    ticks += 1
                    assert np.isfinite(v).all(), (k, msg)
                    assert float(np.linalg.norm(v)) <= limit, (k, v)
    assert ticks > 20  # the planner ran
    assert not loop.sender.stopped
    assert math.isfinite(loop._baro.ref_m)  # the barometer's path was taken
