"""HeartbeatEmitter: rate, phase, state fields."""

from __future__ import annotations

import math

import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.heartbeat import HeartbeatConfig, HeartbeatEmitter


def test_gcs_defaults_and_first_heartbeat_immediately() -> None:
    hb = HeartbeatEmitter()
    assert hb.next_deadline() == -math.inf
    hb.tick(10.0)
    (m,) = hb.drain()
    assert m.get_type() == "HEARTBEAT"
    assert (m.type, m.autopilot) == (mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID)
    assert hb.next_deadline() == 11.0
    assert hb.drain() == []


def test_rate_keeps_phase_over_jittery_ticks() -> None:
    hb = HeartbeatEmitter(HeartbeatConfig(interval_s=1.0))
    count = 0
    t = 0.0
    while t < 10.0:
        hb.tick(t)
        count += len(hb.drain())
        t += 0.07
    assert count == 10  # t = 0, 1, ..., 9 (each due time caught on the next tick)


def test_long_stall_does_not_burst() -> None:
    hb = HeartbeatEmitter()
    hb.tick(0.0)
    hb.tick(100.0)
    hb.tick(100.1)
    assert len(hb.drain()) == 2
    assert hb.next_deadline() == pytest.approx(101.0)


def test_vehicle_state_and_send_now() -> None:
    cfg = HeartbeatConfig(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, interval_s=0.5)
    hb = HeartbeatEmitter(cfg, custom_mode=4)
    hb.tick(0.0)
    hb.set_state(base_mode=mav.MAV_MODE_FLAG_SAFETY_ARMED, custom_mode=7)
    hb.send_now(0.2)
    first, second = hb.drain()
    assert first.custom_mode == 4
    assert second.custom_mode == 7
    assert second.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.next_deadline() == pytest.approx(0.7)


def test_bad_interval_rejected() -> None:
    with pytest.raises(ValueError, match="interval_s"):
        HeartbeatConfig(interval_s=0.0)
