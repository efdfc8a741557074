"""The autopilot's own estimator, as its EKF report says: can the vehicle be flown on it?

ArduPilot reports its EKF in EKF_STATUS_REPORT (ardupilotmega.xml, message 193; the EXTRA3
stream), PX4 in ESTIMATOR_STATUS (common.xml, 230). Both carry the same solution flags in their
low ten bits (``EKF_STATUS_FLAGS`` / ``ESTIMATOR_STATUS_FLAGS``: attitude, horizontal and
vertical velocity, relative and absolute position, constant-position mode, predictions) and a
few bits of their own above (ArduPilot: uninitialised 1024, GPS glitching 32768; PX4: GPS
glitch 1024, accelerometer error 2048), and the innovation test ratios of the velocity and the
position (a ratio of 1 is an innovation at its gate; ArduPilot calls them variances).

The loop flies velocity setpoints in the autopilot's local frame towards geodetic PoI, so it
needs the attitude, the horizontal velocity, and an absolute horizontal and vertical position,
outside constant-position mode and without a glitch or an error bit, with the velocity and
horizontal-position ratios under ``ratio_max`` (0.8 by default: ArduPilot's ``FS_EKF_THRESH``
default, past which its EKF failsafe counts a ratio as bad). A GPS fix alone is not enough: an
EKF starts using a new fix seconds after it comes ("EKF3 IMU0 is using GPS"), and flies on
dead reckoning for a while after it goes. Pure functions of a decoded message; no IO.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from mavswarm.mavlink.dialect import mavlink as mav

ARDUPILOT_REPORT = "EKF_STATUS_REPORT"
PX4_REPORT = "ESTIMATOR_STATUS"

_NEEDED = (
    (mav.ESTIMATOR_ATTITUDE, "no attitude"),
    (mav.ESTIMATOR_VELOCITY_HORIZ, "no horizontal velocity"),
    (mav.ESTIMATOR_POS_HORIZ_ABS, "no absolute horizontal position"),
    (mav.ESTIMATOR_POS_VERT_ABS, "no absolute vertical position"),
)
_BAD = {
    ARDUPILOT_REPORT: (
        (mav.ESTIMATOR_CONST_POS_MODE, "in constant-position mode"),
        (1024, "not initialised"),  # EKF_UNINITIALIZED
        (32768, "the GPS is glitching"),  # EKF_GPS_GLITCHING
    ),
    PX4_REPORT: (
        (mav.ESTIMATOR_CONST_POS_MODE, "in constant-position mode"),
        (mav.ESTIMATOR_GPS_GLITCH, "the GPS is glitching"),
        (mav.ESTIMATOR_ACCEL_ERROR, "an accelerometer error"),
    ),
}


@dataclass(frozen=True)
class EkfReport:
    """One EKF report, whichever autopilot sent it."""

    source: str  # ARDUPILOT_REPORT or PX4_REPORT
    flags: int
    vel_ratio: float
    pos_horiz_ratio: float
    pos_vert_ratio: float


# each report's fields for the velocity, horizontal and vertical position ratios
_RATIO_FIELDS = {
    ARDUPILOT_REPORT: ("velocity_variance", "pos_horiz_variance", "pos_vert_variance"),
    PX4_REPORT: ("vel_ratio", "pos_horiz_ratio", "pos_vert_ratio"),
}


def ekf_report(msg: Any) -> EkfReport | None:
    """The report in an EKF_STATUS_REPORT or ESTIMATOR_STATUS; None for any other message."""
    kind = msg.get_type()
    fields = _RATIO_FIELDS.get(kind)
    if fields is None:
        return None
    vel, pos_h, pos_v = (float(getattr(msg, f)) for f in fields)
    return EkfReport(kind, int(msg.flags), vel, pos_h, pos_v)


def ekf_problem(report: EkfReport, *, ratio_max: float = 0.8) -> str | None:
    """Why the vehicle cannot be flown on this estimate (every reason, joined), or None. A
    NaN ratio counts as not reported (PX4 sends NaN for the ratios of sources it does not
    fuse); an infinite one is over any threshold."""
    problems = [text for bit, text in _NEEDED if not report.flags & bit]
    problems += [text for bit, text in _BAD.get(report.source, ()) if report.flags & bit]
    for name, ratio in (("velocity", report.vel_ratio), ("position", report.pos_horiz_ratio)):
        if not math.isnan(ratio) and ratio >= ratio_max:
            problems.append(f"{name} test ratio {ratio:.2f} >= {ratio_max:g}")
    return f"{report.source}: " + "; ".join(problems) if problems else None
