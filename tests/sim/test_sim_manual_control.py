"""Manual control (RC): MANUAL_CONTROL and RC_CHANNELS_OVERRIDE as the pilot's sticks, when
each autopilot counts RC as present, the RC-loss failsafes, what the sticks fly per mode,
RC_CHANNELS, saturation of extreme input; in-process stepping, plus one real MAVSDK
manual_control flow on the PX4 personality."""

from __future__ import annotations

import asyncio
import math
from typing import Any

import numpy as np
import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from sim.flight import manual
from sim.flight.rc import Sticks
from sim.swarm import Swarm, SwarmConfig, specs_for
from tests.sim.sim_helpers import running_sim, wait_until
from tests.sim.test_sim_behaviour import guided_in_air
from tests.sim.test_sim_faults import command, px4_in_air, run_s, stamp

U16 = 65535
POSCTL = (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3, 0)  # DO_SET_MODE: PX4 main mode 3
LOITER = (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5, 0)  # ArduCopter mode 5


def joystick(sw: Swarm, x: float = 0, y: float = 0, z: float = 500, r: float = 0) -> None:
    sw.handle(0, stamp(mav.MAVLink_manual_control_message(0, x, y, z, r, 0)))


def override(sw: Swarm, *pwm: int, src: tuple[int, int] = (255, 190)) -> None:
    ch = [*pwm, *([U16] * (8 - len(pwm)))]
    sw.handle(0, stamp(mav.MAVLink_rc_channels_override_message(1, 1, *ch), src))


def texts(sw: Swarm) -> list[str]:
    """The vehicle's STATUSTEXTs so far (its event log keeps them; also those sent)."""
    return [text for _, text in sw.vehicles[0].events]


def test_px4_manual_modes_refused_without_sticks_accepted_with_a_joystick() -> None:
    sw = px4_in_air(5.0)
    v = sw.vehicles[0]
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *POSCTL) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert any("no RC" in t for t in texts(sw))
    v.set_param("COM_RC_IN_MODE", 0)  # RC transmitter only: a MAVLink joystick does not count
    joystick(sw)
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *POSCTL) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    v.set_param("COM_RC_IN_MODE", 1)
    joystick(sw)
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *POSCTL) == mav.MAV_RESULT_ACCEPTED
    assert v.mode.name == "POSCTL"


def test_px4_posctl_sticks_fly_velocity_climb_and_yaw_rate() -> None:
    sw = px4_in_air(5.0)
    v = sw.vehicles[0]
    v.set_param("MPC_VEL_MANUAL", 4.0)
    joystick(sw)
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *POSCTL) == mav.MAV_RESULT_ACCEPTED
    start = v.est_pos.copy()
    run_s(sw, 4.0, 0.1, lambda: joystick(sw, x=1000))  # full forward, heading north
    assert v.vel[0] == pytest.approx(4.0, abs=0.05)  # MPC_VEL_MANUAL
    assert abs(v.vel[1]) < 0.05
    run_s(sw, 4.0, 0.1, lambda: joystick(sw))  # released: it stops and holds
    stopped = v.est_pos.copy()
    run_s(sw, 2.0, 0.1, lambda: joystick(sw))
    assert float(np.linalg.norm(v.vel)) < 0.05
    assert float(np.linalg.norm(v.est_pos - stopped)) < 0.1
    assert stopped[0] - start[0] > 10.0
    alt = v.alt_rel_m
    run_s(sw, 2.0, 0.1, lambda: joystick(sw, z=1000))  # full throttle: MPC_Z_VEL_MAX_UP
    assert -v.vel[2] == pytest.approx(3.0, abs=0.1)
    assert v.alt_rel_m > alt + 4.0
    yaw = v.yaw
    run_s(sw, 1.0, 0.1, lambda: joystick(sw, r=300))  # (0.3 - dz 0.1) / 0.9 * 150 deg/s
    turned = math.degrees((v.yaw - yaw) % (2 * math.pi))
    assert 25.0 < turned < 33.4


def test_px4_rc_loss_failsafe_follows_nav_rcl_act_and_com_rcl_except() -> None:
    sw = px4_in_air(5.0)
    v = sw.vehicles[0]
    joystick(sw)
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *POSCTL) == mav.MAV_RESULT_ACCEPTED
    run_s(sw, 1.0, 0.1, lambda: joystick(sw))
    assert v.mode.name == "POSCTL"
    run_s(sw, 1.0)  # no stick input for COM_RC_LOSS_T (0.5 s): NAV_RCL_ACT 2, Return
    assert v.mode.name == "AUTO.RTL"
    got = texts(sw)
    assert "Manual control lost" in got
    assert any("manual control lost, Return" in t for t in got)
    # in Hold with COM_RCL_EXCEPT bit 1 the loss is ignored; without it NAV_RCL_ACT 3 lands
    for except_bits, expected in ((2, "AUTO.LOITER"), (0, "AUTO.LAND")):
        v.set_mode("AUTO.LOITER")
        v.set_param("COM_RCL_EXCEPT", except_bits)
        v.set_param("NAV_RCL_ACT", 3)
        n = len(texts(sw))
        run_s(sw, 1.0, 0.1, lambda: joystick(sw))
        assert any(t.startswith("Manual control regained") for t in texts(sw)[n:])
        run_s(sw, 1.0)
        assert v.mode.name == expected


def test_px4_armed_without_sticks_has_no_rc_loss_failsafe() -> None:
    sw = px4_in_air(5.0)  # no joystick when armed (PX4: _manual_control_lost_at_arming)
    run_s(sw, 3.0)
    assert sw.vehicles[0].mode.name == "AUTO.LOITER"


def test_arducopter_loiter_flies_rc_overrides_and_manual_control_from_its_gcs() -> None:
    sw = guided_in_air("ardupilot", 5.0)
    v = sw.vehicles[0]
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *LOITER) == mav.MAV_RESULT_ACCEPTED
    v.set_param("LOIT_SPEED", 500.0)  # cm/s
    start = v.est_pos.copy()
    run_s(sw, 4.0, 0.1, lambda: override(sw, 1500, 1100, 1500, 1500))  # ch2 low: forward
    assert v.vel[0] == pytest.approx(5.0, abs=0.05)
    # MANUAL_CONTROL is an override too (y: roll right), but only from SYSID_MYGCS (255)
    sw.handle(0, stamp(mav.MAVLink_manual_control_message(1, 0, 1000, 500, 0, 0), (245, 190)))
    run_s(sw, 0.5, 0.1, lambda: override(sw, 1500, 1500, 1500, 1500))
    run_s(sw, 3.0)
    assert abs(v.vel[1]) < 0.05
    roll = mav.MAVLink_manual_control_message(1, 0, 1000, 500, 0, 0)
    run_s(sw, 4.0, 0.1, lambda: sw.handle(0, stamp(roll)))
    assert v.vel[1] == pytest.approx(5.0, abs=0.05)
    # overrides end after RC_OVERRIDE_TIME (3 s): SITL's centred receiver, the vehicle holds
    run_s(sw, 8.0)
    held = v.est_pos.copy()
    run_s(sw, 2.0)
    assert float(np.linalg.norm(v.est_pos - held)) < 0.1
    assert v.est_pos[0] - start[0] > 15.0
    assert v.est_pos[1] - start[1] > 15.0
    assert v.mode.name == "LOITER"


def test_arducopter_radio_failsafe_on_lost_frames_and_low_throttle() -> None:
    sw = guided_in_air("ardupilot", 5.0, {"RC_FS_TIMEOUT": 0.5})
    v = sw.vehicles[0]
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *LOITER) == mav.MAV_RESULT_ACCEPTED
    v.set_param("SIM_RC_FAIL", 1)  # SITL's receiver stops: only the overrides are frames
    run_s(sw, 2.0, 0.1, lambda: override(sw, 1500, 1500, 1500, 1500))
    assert v.mode.name == "LOITER"
    run_s(sw, 0.6)  # RC_FS_TIMEOUT without a frame, FS_THR_ENABLE 1: RTL
    assert v.mode.name == "RTL"
    assert "Radio Failsafe" in texts(sw)
    # frames with a good throttle clear it; then a throttle below FS_THR_VALUE (975) with
    # FS_THR_ENABLE 3 lands
    run_s(sw, 0.5, 0.1, lambda: override(sw, 1500, 1500, 1500, 1500))
    assert "Radio Failsafe Cleared" in texts(sw)
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *LOITER) == mav.MAV_RESULT_ACCEPTED
    v.set_param("FS_THR_ENABLE", 3)
    run_s(sw, 0.5, 0.05, lambda: override(sw, 1500, 1500, 950, 1500))
    assert v.mode.name == "LAND"


def test_arducopter_radio_failsafe_on_the_ground_disarms() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, "ardupilot")))
    v = sw.vehicles[0]
    assert command(sw, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    v.set_param("SIM_RC_FAIL", 2)  # neutral sticks, throttle 950 us: below FS_THR_VALUE
    run_s(sw, 0.5)
    assert not v.armed
    assert "Radio Failsafe - Disarming" in texts(sw)


def test_rc_channels_reports_the_sticks_and_follows_each_autopilots_stream_rules() -> None:
    sw = guided_in_air("ardupilot", 5.0)
    rc_id = mav.MAVLINK_MSG_ID_RC_CHANNELS
    sw.drain(0)
    run_s(sw, 2.0)
    assert not [m for m in sw.drain(0) if m.get_type() == "RC_CHANNELS"]  # SR0_RC_CHAN 0
    req = mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_RC_CHANNELS, 4, 1)
    sw.handle(0, stamp(req))
    run_s(sw, 2.0, 0.1, lambda: override(sw, 1600, 1400, 1700, 1300, 1234))
    got = [m for m in sw.drain(0) if m.get_type() == "RC_CHANNELS"]
    assert len(got) == pytest.approx(8, abs=1)  # 4 Hz
    last = got[-1]
    assert (last.chan1_raw, last.chan2_raw, last.chan3_raw, last.chan4_raw) == (
        1600,
        1400,
        1700,
        1300,
    )
    assert last.chan5_raw == 1234
    assert last.chan6_raw == 1500
    assert last.chancount == 16
    assert last.rssi == 255
    # PX4: a 5 Hz stream of input_rc, which joystick input is not: nothing without a receiver
    px4 = px4_in_air(5.0)
    assert command(px4, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, rc_id, 100_000) == 0
    px4.drain(0)
    run_s(px4, 1.0, 0.1, lambda: joystick(px4, x=500))
    assert not [m for m in px4.drain(0) if m.get_type() == "RC_CHANNELS"]


def test_extreme_and_nan_stick_values_are_saturated() -> None:
    sw = px4_in_air(5.0)
    v = sw.vehicles[0]
    joystick(sw)
    assert command(sw, 1, mav.MAV_CMD_DO_SET_MODE, *POSCTL) == mav.MAV_RESULT_ACCEPTED
    run_s(sw, 2.0, 0.1, lambda: joystick(sw, x=32767, y=-32768, z=32767, r=-32768))
    assert v.rc.joystick == Sticks(pitch=1.0, roll=-1.0, throttle=1.0, yaw=-1.0)
    assert float(np.hypot(v.vel[0], v.vel[1])) <= v.param("MPC_VEL_MANUAL") + 0.05
    run_s(sw, 1.0, 0.1, lambda: joystick(sw, x=math.nan, z=math.inf))  # ignored: signal lost
    assert v.mode.name == "AUTO.RTL"
    assert not v.failed
    # ArduCopter: PWM extremes and releases; RC_CHANNELS still packs
    cop = guided_in_air("ardupilot", 5.0)
    c = cop.vehicles[0]
    assert command(cop, 1, mav.MAV_CMD_DO_SET_MODE, *LOITER) == mav.MAV_RESULT_ACCEPTED
    cop.handle(0, stamp(mav.MAVLink_manual_control_message(1, -32768, 32767, 32767, 32767, 0)))
    run_s(cop, 1.0, 0.1, lambda: override(cop, 1, 65534, 0, 3000))
    assert command(cop, 1, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_RC_CHANNELS) == 0
    run_s(cop, 0.05)
    rc = [m for m in cop.drain(0) if m.get_type() == "RC_CHANNELS"]
    assert rc
    assert rc[0].chan1_raw == 1
    assert rc[0].chan4_raw == 3000
    assert float(np.hypot(c.vel[0], c.vel[1])) <= c.param("LOIT_SPEED") / 100 + 0.05
    assert not c.failed
    assert not cop.failed_vehicles


def test_stick_rules_use_the_autopilots_parameters() -> None:
    params = {"THR_DZ": 100.0, "PILOT_SPEED_UP": 250.0, "PILOT_SPEED_DN": 0.0}
    assert manual.copter_climb_rate_m_s(1.0, params.__getitem__) == pytest.approx(2.5)
    assert manual.copter_climb_rate_m_s(0.0, params.__getitem__) == pytest.approx(-2.5)
    assert manual.copter_climb_rate_m_s(0.55, params.__getitem__) == 0.0  # inside THR_DZ
    p = {"ANGLE_MAX": 3000.0, "PILOT_Y_RATE": 202.5, **params}
    cmd = manual.copter_command(manual.STABILIZED, Sticks(pitch=1.0, throttle=0.7), p.__getitem__)
    assert cmd.pitch_fwd_rad == pytest.approx(math.radians(30.0))
    assert cmd.thrust == 0.7


@pytest.mark.timeout(60)
async def test_mavsdk_manual_control_position_flow_on_px4() -> None:
    pytest.importorskip("mavsdk.asyncio")
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.manual_control import ManualControlAsync

    # COM_RC_LOSS_T raised so that a loaded machine's pauses in the 10 Hz sender stay inside
    async with running_sim(1, "px4", 4.0, params={"COM_RC_LOSS_T": 3.0}) as sim:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{sim.gcs_port}")
            system: Any = await m.first_autopilot(timeout_s=20)
            v = sim.vehicle(1)
            act, man = ActionAsync(system), ManualControlAsync(system)
            await asyncio.wait_for(act.arm(), 20)
            await asyncio.wait_for(act.takeoff(), 20)
            await wait_until(lambda: v.mode.name == "AUTO.LOITER" and v.alt_rel_m > 2.0, 20, "up")
            stick = [0.0, 0.0, 0.5, 0.0]

            async def sender() -> None:
                while True:
                    await man.set_manual_control_input(*stick)
                    await asyncio.sleep(0.1)

            task = asyncio.create_task(sender())
            try:
                await asyncio.sleep(0.3)
                await asyncio.wait_for(man.start_position_control(), 20)
                assert v.mode.name == "POSCTL"
                start = v.est_pos.copy()
                stick[0] = 1.0  # pitch forward: north at MPC_VEL_MANUAL
                await wait_until(lambda: v.vel[0] > 5.0, 20, "flying forward")
                stick[0] = 0.0
                await wait_until(lambda: float(np.linalg.norm(v.vel)) < 0.05, 20, "stopped")
                assert v.est_pos[0] - start[0] > 5.0
                assert v.mode.name == "POSCTL"
            finally:
                task.cancel()
