"""Command handlers registered on the core's CommandDispatcher (sim.commands): the ones no
client test reaches, per autopilot, through the same node code the UDP server uses."""

from __future__ import annotations

import math

import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from sim.swarm import Swarm, SwarmConfig, specs_for
from tests.sim.test_sim_faults import command


def airborne(autopilot: str) -> Swarm:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, autopilot)))
    v = sw.vehicles[0]
    if autopilot == "ardupilot":
        assert v.try_mode(v.p.mode("GUIDED").custom_mode) == mav.MAV_RESULT_ACCEPTED
    assert v.arm() == mav.MAV_RESULT_ACCEPTED
    assert v.takeoff(5.0) == mav.MAV_RESULT_ACCEPTED
    sw.run_steps(1000)
    assert v.alt_rel_m > 4.0
    return sw


def test_unknown_commands_answer_unsupported() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, "ardupilot")))
    assert command(sw, 1, mav.MAV_CMD_DO_SET_SERVO, 1, 1500) == mav.MAV_RESULT_UNSUPPORTED


@pytest.mark.parametrize(
    ("autopilot", "result", "mode"),
    [
        ("ardupilot", mav.MAV_RESULT_UNSUPPORTED, "GUIDED"),
        ("px4", mav.MAV_RESULT_ACCEPTED, "AUTO.LOITER"),
    ],
)
def test_loiter_unlim_as_a_command_holds_on_px4_only(
    autopilot: str, result: int, mode: str
) -> None:
    sw = airborne(autopilot)
    assert command(sw, 1, mav.MAV_CMD_NAV_LOITER_UNLIM) == result
    assert sw.vehicles[0].mode.name == mode


def test_condition_yaw_absolute_and_relative_in_guided() -> None:
    sw = airborne("ardupilot")
    v = sw.vehicles[0]
    assert command(sw, 1, mav.MAV_CMD_CONDITION_YAW, 90.0, 30.0, 1, 0) == mav.MAV_RESULT_ACCEPTED
    sw.run_steps(400)
    assert v.yaw == pytest.approx(math.pi / 2, abs=0.02)
    assert command(sw, 1, mav.MAV_CMD_CONDITION_YAW, 45.0, 30.0, -1, 1) == mav.MAV_RESULT_ACCEPTED
    sw.run_steps(400)
    assert v.yaw == pytest.approx(math.pi / 4, abs=0.02)
    assert command(sw, 1, mav.MAV_CMD_CONDITION_YAW, math.nan, 0, 1, 0) == mav.MAV_RESULT_DENIED


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_pause_continue_outside_a_mission_is_refused_the_autopilots_way(autopilot: str) -> None:
    sw = airborne(autopilot)
    refuse = sw.vehicles[0].p.refuse_result
    assert command(sw, 1, mav.MAV_CMD_DO_PAUSE_CONTINUE, 0) == refuse


def test_change_speed_denies_nonsense_and_ignores_zero() -> None:
    sw = airborne("px4")
    v = sw.vehicles[0]
    assert command(sw, 1, mav.MAV_CMD_DO_CHANGE_SPEED, 1, math.inf) == mav.MAV_RESULT_DENIED
    assert command(sw, 1, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 101.0) == mav.MAV_RESULT_DENIED
    assert command(sw, 1, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 0.0) == mav.MAV_RESULT_ACCEPTED
    assert v.mission_speed_m_s is None
    assert command(sw, 1, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 7.0) == mav.MAV_RESULT_ACCEPTED
    assert v.mission_speed_m_s == 7.0


@pytest.mark.parametrize(
    ("autopilot", "result"), [("ardupilot", mav.MAV_RESULT_FAILED), ("px4", mav.MAV_RESULT_DENIED)]
)
def test_mission_start_without_a_mission(autopilot: str, result: int) -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, autopilot)))
    assert command(sw, 1, mav.MAV_CMD_MISSION_START, 0, 0) == result
