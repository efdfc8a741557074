"""ArduCopter's compass calibration for a vehicle nobody rotates: MAV_CMD_DO_START_MAG_CAL,
MAV_CMD_DO_ACCEPT_MAG_CAL and MAV_CMD_DO_CANCEL_MAG_CAL with MAG_CAL_PROGRESS and
MAG_CAL_REPORT, for the one simulated compass (id 0).

Reference: ArduPilot ``Compass::handle_mag_cal_command``, ``send_mag_cal_progress``,
``send_mag_cal_report``, ``cal_update`` (AP_Compass_Calibration.cpp) and
``CompassCalibrator::get_completion_percent``: START refused when armed (``Disarm to allow
compass calibration``, FAILED) or with a mask outside 0..255 or without compass 0 (FAILED);
param2 retry, param3 autosave, param4 delay (s). The calibrator waits ``delay`` s
(WAITING_TO_START), runs step one (completion 0 to 33.3 %) and step two (33.3 to 99 %), then
reports SUCCESS; with autosave the offsets are accepted at once (``autosaved`` 1), otherwise
ACCEPT stores them (FAILED before a SUCCESS) and stops the reports; CANCEL stops any run.
MAG_CAL_PROGRESS goes out at ``progress_hz`` while running, MAG_CAL_REPORT at 1 Hz after
success (ArduPilot streams both at the link's rate) until accepted, cancelled or 10 reports.
The stub's result: offsets 0, diagonals 1, off-diagonals 0, scale 1, fitness 5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.targeting import Message

COMMANDS = (
    mav.MAV_CMD_DO_START_MAG_CAL,
    mav.MAV_CMD_DO_ACCEPT_MAG_CAL,
    mav.MAV_CMD_DO_CANCEL_MAG_CAL,
)
MAX_REPORTS = 10


@dataclass(frozen=True)
class CompassCalTimes:
    step_one_s: float = 1.5
    step_two_s: float = 2.5
    progress_hz: float = 4.0


class CompassCalibration:
    """One vehicle's compass calibrator (sans-IO: ``command``/``tick``/``drain``)."""

    def __init__(self, times: CompassCalTimes | None = None) -> None:
        self.times = times or CompassCalTimes()
        self.status = mav.MAG_CAL_NOT_STARTED
        self.saved = False
        self._start_s = 0.0  # when step one begins
        self._autosave = False
        self._next_s: float | None = None
        self._reports = 0
        self._out: list[Message] = []

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_deadline(self) -> float | None:
        return self._next_s

    def command(self, command: int, p: list[float], armed: bool, now_s: float) -> int:
        """The answer to one of :data:`COMMANDS` (params ``p``: param1..7)."""
        failed, accepted = int(mav.MAV_RESULT_FAILED), int(mav.MAV_RESULT_ACCEPTED)
        if not (math.isfinite(p[0]) and 0 <= p[0] <= 255):
            return failed
        mask = int(p[0])
        ours = mask == 0 or mask & 1
        if command == mav.MAV_CMD_DO_START_MAG_CAL:
            if armed or not ours:
                return failed
            delay = p[3] if math.isfinite(p[3]) and p[3] > 0 else 0.0
            self.status = mav.MAG_CAL_WAITING_TO_START
            self.saved = False
            self._autosave = bool(p[2]) if math.isfinite(p[2]) else True
            self._start_s = now_s + min(delay, 60.0)
            self._reports = 0
            self._next_s = now_s
            return accepted
        if command == mav.MAV_CMD_DO_ACCEPT_MAG_CAL:
            if not ours:
                return accepted
            if self.status == mav.MAG_CAL_SUCCESS:
                self.saved = True
            elif self.status != mav.MAG_CAL_NOT_STARTED:
                return failed
            self._stop()
            return accepted
        if ours:  # CANCEL
            self._stop()
        return accepted

    def _stop(self) -> None:
        self.status = mav.MAG_CAL_NOT_STARTED
        self._next_s = None

    def _completion_pct(self, now_s: float) -> float:
        t = now_s - self._start_s
        one, two = self.times.step_one_s, self.times.step_two_s
        if t < 0:
            return 0.0
        if t < one:
            return 33.3 * t / one
        return 33.3 + 65.7 * min(1.0, (t - one) / two)

    def tick(self, now_s: float) -> None:
        if self._next_s is None or now_s < self._next_s:
            return
        t = now_s - self._start_s
        one, two = self.times.step_one_s, self.times.step_two_s
        if self.status == mav.MAG_CAL_SUCCESS:
            self._out.append(self._report())
            self._reports += 1
            self._next_s = now_s + 1.0 if self._reports < MAX_REPORTS else None
            return
        if t >= one + two:
            self.status = mav.MAG_CAL_SUCCESS
            self.saved = self._autosave  # cal_update accepts an autosaved result at once
            self._next_s = now_s
            self.tick(now_s)
            return
        self.status = (
            mav.MAG_CAL_WAITING_TO_START
            if t < 0
            else mav.MAG_CAL_RUNNING_STEP_ONE
            if t < one
            else mav.MAG_CAL_RUNNING_STEP_TWO
        )
        pct = self._completion_pct(now_s)
        sectors = round(80 * pct / 100)  # the sphere's 80 sectors, covered in turn
        mask = [
            (0xFF if 8 * (i + 1) <= sectors else (1 << max(0, sectors - 8 * i)) - 1) & 0xFF
            for i in range(10)
        ]
        self._out.append(
            mav.MAVLink_mag_cal_progress_message(
                0, 1, self.status, 1, min(99, int(pct)), mask, 0.0, 0.0, 0.0
            )
        )
        self._next_s = now_s + 1.0 / self.times.progress_hz

    def _report(self) -> Message:
        return mav.MAVLink_mag_cal_report_message(
            0,
            1,
            mav.MAG_CAL_SUCCESS,
            int(self.saved),
            5.0,
            0.0,
            0.0,
            0.0,
            1.0,
            1.0,
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            mav.MAV_SENSOR_ROTATION_NONE,
            mav.MAV_SENSOR_ROTATION_NONE,
            1.0,
        )
