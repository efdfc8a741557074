"""The autopilot's EKF report read as a go / no-go: every flag the loop needs, each autopilot's
own bad bits, the test ratios, and reasons that name all of what is wrong."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.onboard.autopilot_ekf import (
    ARDUPILOT_REPORT,
    PX4_REPORT,
    EkfReport,
    ekf_problem,
    ekf_report,
)

GOOD = (
    mav.ESTIMATOR_ATTITUDE
    | mav.ESTIMATOR_VELOCITY_HORIZ
    | mav.ESTIMATOR_VELOCITY_VERT
    | mav.ESTIMATOR_POS_HORIZ_REL
    | mav.ESTIMATOR_POS_HORIZ_ABS
    | mav.ESTIMATOR_POS_VERT_ABS
    | mav.ESTIMATOR_PRED_POS_HORIZ_REL
    | mav.ESTIMATOR_PRED_POS_HORIZ_ABS
)


def _ardu(flags: int, vel: float = 0.1, pos: float = 0.1) -> EkfReport:
    r = ekf_report(mav.MAVLink_ekf_status_report_message(flags, vel, pos, 0.1, 0.05, 0, 0))
    assert r is not None
    return r


def _px4(flags: int, vel: float = 0.1, pos: float = 0.1) -> EkfReport:
    r = ekf_report(
        mav.MAVLink_estimator_status_message(1, flags, vel, pos, 0.1, 0.05, 0, 0, 1.5, 2.2)
    )
    assert r is not None
    return r


Read = Callable[..., EkfReport]


@pytest.mark.parametrize("read", [_ardu, _px4])
def test_a_healthy_report_has_no_problem(read: Read) -> None:
    r = read(GOOD)
    assert r.flags == GOOD
    assert ekf_problem(r) is None


def test_the_report_of_each_autopilot_is_read_and_other_messages_are_not() -> None:
    a, p = _ardu(GOOD, 0.2, 0.3), _px4(GOOD, 0.4, 0.5)
    assert (a.source, a.flags) == (ARDUPILOT_REPORT, GOOD)
    assert (a.vel_ratio, a.pos_horiz_ratio) == (pytest.approx(0.2), pytest.approx(0.3))
    assert p.source == PX4_REPORT
    assert (p.vel_ratio, p.pos_horiz_ratio) == (pytest.approx(0.4), pytest.approx(0.5))
    assert ekf_report(mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)) is None


@pytest.mark.parametrize("read", [_ardu, _px4])
def test_every_missing_flag_is_named(read: Read) -> None:
    # the stub's EKF before it uses the GPS: attitude and vertical only, constant position
    flags = mav.ESTIMATOR_ATTITUDE | mav.ESTIMATOR_VELOCITY_VERT | mav.ESTIMATOR_POS_VERT_ABS
    problem = ekf_problem(read(flags | mav.ESTIMATOR_CONST_POS_MODE))
    assert problem is not None
    name = ARDUPILOT_REPORT if read is _ardu else PX4_REPORT
    assert problem.startswith(f"{name}: ")
    assert "no horizontal velocity" in problem
    assert "no absolute horizontal position" in problem
    assert "in constant-position mode" in problem
    assert "no attitude" not in problem
    assert str(ekf_problem(read(0))).count("no ") == 4


def test_each_autopilot_s_own_bad_bits() -> None:
    # bit 1024 is ArduPilot's "uninitialised" and PX4's "GPS glitch"; 2048 is PX4's only
    assert "not initialised" in str(ekf_problem(_ardu(GOOD | 1024)))
    assert "glitching" in str(ekf_problem(_px4(GOOD | 1024)))
    assert "glitching" in str(ekf_problem(_ardu(GOOD | 32768)))
    assert "accelerometer" in str(ekf_problem(_px4(GOOD | 2048)))
    assert ekf_problem(_ardu(GOOD | 2048)) is None  # not one of ArduPilot's


@pytest.mark.parametrize("read", [_ardu, _px4])
def test_test_ratios_at_or_over_the_threshold_are_problems(read: Read) -> None:
    r = read(GOOD, vel=0.8, pos=0.79)
    assert ekf_problem(r) == f"{r.source}: velocity test ratio 0.80 >= 0.8"
    r = read(GOOD, vel=0.1, pos=1.5)
    assert "position test ratio 1.50 >= 0.8" in str(ekf_problem(r))
    assert ekf_problem(r, ratio_max=2.0) is None
    for odd in (math.nan, -1.0):  # NaN: not reported
        assert ekf_problem(read(GOOD, vel=odd, pos=odd)) is None
    assert "velocity test ratio inf" in str(ekf_problem(read(GOOD, vel=math.inf)))
