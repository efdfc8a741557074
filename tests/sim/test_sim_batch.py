"""Position messages built for many vehicles at once (sim.batch) equal the per-vehicle
builders' field for field, saturation included, and leave unbuildable rows to them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from sim import batch
from sim import telemetry as tm
from sim.swarm import Swarm, SwarmConfig, specs_for

_SINGLE = {
    batch.GPI: tm.global_position_int,
    batch.LPN: tm.local_position_ned,
    batch.ATT: tm.attitude,
    batch.GPS: tm.gps_raw_int,
    batch.VFR: tm.vfr_hud,
}


def _swarm(n: int, seed: int) -> Swarm:
    sw = Swarm(SwarmConfig(vehicles=specs_for(n, ["ardupilot", "px4"] * (n // 2))))
    rng = np.random.default_rng(seed)
    st = sw.state
    scale = rng.choice([1.0, 1e3, 1e7], size=(n, 1))
    st.pos_ned_m[:] = rng.normal(0.0, 1.0, (n, 3)) * scale
    st.vel_ned_m_s[:] = rng.normal(0.0, 1.0, (n, 3)) * scale
    st.yaw_rad[:] = rng.uniform(-4.0, 4.0, n)
    st.yaw_rate_rad_s[:] = rng.normal(0.0, 1.0, n)
    sw.roll_rad = rng.normal(0.0, 0.3, n)
    sw.pitch_rad = rng.normal(0.0, 0.3, n)
    st.vel_ned_m_s[0] = [900.0, -900.0, 1e40]  # beyond int16 cm/s and float32
    st.vel_ned_m_s[1, 2] = math.inf
    st.yaw_rad[2] = 0.0049999  # heading just below half a centidegree: rounds to 0
    st.pos_ned_m[3] = [1e12, -1e12, 0.0]  # lat/lon beyond int32 degE7
    st.vel_ned_m_s[4, 0] = 0.125  # 12.5 cm/s: round half to even
    st.vel_ned_m_s[6, :2] = [0.1, 0.1]  # below 0.2 m/s: no course over ground
    sw.set_gps_fix(sw.vehicles[7].system_id, mav.GPS_FIX_TYPE_NO_FIX)  # the builder's form
    sw.vehicles[3].armed = True  # VFR_HUD throttle
    return sw


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batched_messages_equal_the_per_vehicle_builders(seed: int) -> None:
    sw = _swarm(8, seed)
    sw.state.vel_ned_m_s[5, 1] = math.nan  # NaN: no int16 for it, left to the builder
    view = tm.TelemetryView(
        sw.state.pos_ned_m + sw.gps_err_m, sw.state.vel_ned_m_s, sw.state.yaw_rad, sw.geo
    )
    wanted = [(i, list(batch.BATCHED)) for i in range(sw.n)]
    pre = batch.prebuild(sw, view, sw.vehicles, wanted)
    assert set(pre) == set(batch.BATCHED)
    link = mav.MAVLink(None, 1, 1)
    for msgid, single in _SINGLE.items():
        for v in sw.vehicles:
            if (msgid in (batch.GPI, batch.GPS) and v.i == 5) or (msgid == batch.GPS and v.i == 7):
                assert v.i not in pre[msgid]  # NaN in an integer field / no fix: the builder's
                if v.i == 5:
                    with pytest.raises(ValueError, match="NaN"):
                        single(v, sw)
                continue
            expected = single(v, sw)  # no view: computed from the vehicle alone
            got = pre[msgid][v.i]
            assert type(got) is type(expected)
            for name in expected.fieldnames:
                a, b = getattr(got, name), getattr(expected, name)
                assert type(a) is type(b), name
                assert a == b or (a != a and b != b), (msgid, v.i, name, a, b)
            assert got.pack(link) == expected.pack(link)


def test_failed_vehicles_get_nothing() -> None:
    sw = _swarm(10, 5)
    sw.vehicles[1].failed = True
    view = tm.TelemetryView(
        sw.state.pos_ned_m + sw.gps_err_m, sw.state.vel_ned_m_s, sw.state.yaw_rad, sw.geo
    )
    pre = batch.prebuild(sw, view, sw.vehicles, [(i, [batch.ATT]) for i in range(10)])
    assert sorted(pre[batch.ATT]) == [0, *range(2, 10)]
    few = batch.prebuild(
        sw, view, sw.vehicles, [(i, [batch.ATT]) for i in range(batch.MIN_ROWS - 1)]
    )
    assert few == {}  # a handful: built one by one
