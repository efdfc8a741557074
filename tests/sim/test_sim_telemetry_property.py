"""Property (issue 10, standing suite): every message the stub builds packs, whatever state the
physics can reach: positions far from home, speeds and altitudes beyond what the message fields
carry (free fall, a runaway), any yaw, long runs (large clocks, drained batteries), every GPS
fix type, every mode, and any parameter value inside the accepted ranges."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavswarm.mavlink.dialect import mavlink as mav
from sim import telemetry as tm
from sim import world
from sim.personality import PERSONALITIES, ParamSpec
from sim.swarm import Swarm, SwarmConfig, specs_for

SWARMS = {name: Swarm(SwarmConfig(vehicles=specs_for(1, name))) for name in PERSONALITIES}
PACKER = mav.MAVLink(None, srcSystem=1, srcComponent=1)
_TYPE_RANGE = {
    mav.MAV_PARAM_TYPE_INT8: (-128, 127),
    mav.MAV_PARAM_TYPE_INT16: (-32768, 32767),
    mav.MAV_PARAM_TYPE_INT32: (-(2**31), 2**31 - 1),
    mav.MAV_PARAM_TYPE_REAL32: (-3.4e38, 3.4e38),
}


def finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def param_value(spec: ParamSpec) -> st.SearchStrategy[float]:
    lo_t, hi_t = _TYPE_RANGE[spec.type]
    lo = lo_t if spec.min is None else spec.min
    hi = hi_t if spec.max is None else spec.max
    ends = st.sampled_from([float(lo), float(hi)])
    if spec.type == mav.MAV_PARAM_TYPE_REAL32:
        return st.one_of(ends, finite(lo, hi))
    return st.one_of(ends, st.integers(math.ceil(lo), math.floor(hi)).map(float))


@st.composite
def states(draw: st.DrawFn) -> tuple[str, dict[str, Any]]:
    name = draw(st.sampled_from(sorted(PERSONALITIES)))
    pers = PERSONALITIES[name]
    big = finite(-4e7, 4e7)  # up to the Earth's circumference from home
    fast = finite(-3e3, 3e3)  # m/s: beyond int16 cm/s, uint16 cm/s
    return name, {
        "pos": [draw(big), draw(big), draw(finite(-1e6, 10.0))],
        "vel": [draw(fast), draw(fast), draw(fast)],
        "gps_err": [draw(finite(-1e3, 1e3)) for _ in range(3)],
        "yaw": draw(finite(-1e4, 1e4)),
        "yaw_rate": draw(finite(-1e3, 1e3)),
        "roll": draw(finite(-4, 4)),
        "pitch": draw(finite(-4, 4)),
        "steps": draw(st.integers(0, 10**12)),  # up to ~300 years at 100 Hz
        "used_mah": draw(finite(0, 1e12)),
        "fix": draw(st.integers(0, 6)),
        "sats": draw(st.integers(0, 255)),
        "home": [draw(big), draw(big), draw(finite(-1e6, 1e6))],
        "mode": draw(st.sampled_from([m.name for m in pers.modes])),
        "armed": draw(st.booleans()),
        "landed": draw(st.sampled_from([0, 1, 2, 3, 4])),
        "params": {p.name: draw(param_value(p)) for p in pers.params},
        "ranges": draw(
            st.lists(
                st.one_of(finite(0, 1e4), st.just(math.inf)),
                min_size=world.SECTORS,
                max_size=world.SECTORS,
            )
        ),
        "text": draw(st.text(max_size=80)),
    }


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(states())
def test_every_message_packs_for_any_reachable_state(case: tuple[str, dict[str, Any]]) -> None:
    name, s = case
    sw = SWARMS[name]
    v = sw.vehicles[0]
    node = sw.nodes[0]
    sw.state.pos_ned_m[0] = s["pos"]
    sw.state.vel_ned_m_s[0] = s["vel"]
    sw.state.yaw_rad[0] = s["yaw"]
    sw.state.yaw_rate_rad_s[0] = s["yaw_rate"]
    sw.gps_err_m[0] = s["gps_err"]
    sw.roll_rad[0], sw.pitch_rad[0] = s["roll"], s["pitch"]
    sw.clock.steps = s["steps"]
    sw.battery_used_mah[0] = s["used_mah"]
    v.gps_fix_type, v.satellites = s["fix"], s["sats"]
    v.home_ned = np.array(s["home"], dtype=float)
    v.home_set = True
    v.mode = v.p.mode(s["mode"])
    v.armed = s["armed"]
    v.landed_state = s["landed"]
    v.params.update(s["params"])
    v.apply_limits()
    msgs = [build() for build in node._builders().values()]
    msgs += [
        tm.obstacle_distance(v, sw, world.ranges_to_cm(np.array([s["ranges"]]), sw.world_cfg)[0]),
        tm.statustext(mav.MAV_SEVERITY_INFO, s["text"]),
        tm.timesync_reply(sw.clock.now_s, mav.MAVLink_timesync_message(0, 2**63 - 1)),
        tm.command_ack(mav.MAV_CMD_DO_SET_MODE, mav.MAV_RESULT_ACCEPTED, 255, 190),
    ]
    for msg in msgs:
        if msg is None:
            continue
        frame = msg.pack(PACKER)
        decoded = mav.MAVLink(None).parse_char(frame)
        assert decoded is not None
        assert decoded.get_type() == msg.get_type()
    gpi = next(m for m in msgs if m is not None and m.get_type() == "GLOBAL_POSITION_INT")
    expect_vx = max(-32768, min(32767, round(s["vel"][0] * 100)))
    assert gpi.vx == expect_vx  # saturated, not wrapped
