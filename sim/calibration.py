"""Sensor calibration as each autopilot runs it, for a vehicle nobody can rotate:
MAV_CMD_PREFLIGHT_CALIBRATION (gyro, magnetometer, ground pressure, accelerometer, level
horizon, simple accelerometer) and ArduPilot's accelerometer dialogue.

The machine takes the decoded commands (and COMMAND_ACKs) and the simulation time, answers
with COMMAND_ACK / COMMAND_LONG itself (ArduPilot answers some of them late, which the core's
CommandServer cannot), and speaks through the vehicle's STATUSTEXT queue.

PX4 (Commander ``handle_command`` VEHICLE_CMD_PREFLIGHT_CALIBRATION, ``calibration_routines``
``calibrate_from_orientation``, ``calibration_messages.h``): TEMPORARILY_REJECTED when armed or
while a calibration runs (but an all-zero command cancels it: ACCEPTED and ``[cal] calibration
cancelled``, ``calibrate_cancel_check``); otherwise ACCEPTED at once and the routine runs,
reporting ``[cal] calibration started: 2 <sensor>``, ``[cal] progress <N>``, and for the
accelerometer and the magnetometer each of the six sides in turn (``[cal] pending: ...``,
``[cal] hold vehicle still on a pending side``, ``[cal] <side> orientation detected`` (twice,
as PX4 sends it), the measurement or rotation texts, ``[cal] <side> side done, rotate to a
different side`` (twice)), then ``[cal] calibration done: <sensor>``: the texts MAVSDK's
``CalibrationStatustextParser`` and QGroundControl parse. The stub "detects" each side after a
short simulated hold, in PX4's side order. Gyro param1=1, mag param2=1, baro param3=1, accel
param5=1, level param5=2, quick accel param5=4 (its texts are the stub's: started/done
``accel``); radio, airspeed and ESC calibrations are UNSUPPORTED (nothing to calibrate).

ArduCopter (``GCS_MAVLINK::handle_command_preflight_calibration``,
``_handle_command_preflight_calibration``, ``AP_AccelCal``): armed: ``Disarm to allow
calibration`` (NOTICE) and FAILED. Gyro (param1=1): ``calibrate_gyros()`` blocks the
autopilot, so the ACCEPTED comes ``gyro_s`` later. Ground pressure (param3=1): ``Updating
barometer calibration``, ``Barometer calibration complete``, ACCEPTED. Level (param5=2):
``Trim OK: roll=0.00 pitch=0.00 yaw=0.00``, ACCEPTED. Simple accel (param5=4): ACCEPTED.
Accel (param5=1): gyros first (late ACCEPTED), then for each of the six positions
``Place vehicle <level|on its LEFT side|...> and press any key.`` (CRITICAL) and a COMMAND_LONG
MAV_CMD_ACCELCAL_VEHICLE_POS (param1 = position) to the station; the station confirms with any
COMMAND_ACK or with MAV_CMD_ACCELCAL_VEHICLE_POS of that position (ACCEPTED; another position
FAILED), the sample takes ``sample_s``; at the end ``Calibration successful`` and
ACCELCAL_VEHICLE_POS_SUCCESS. Other PREFLIGHT_CALIBRATION values are UNSUPPORTED (ArduPilot
calibrates the compass with MAV_CMD_DO_START_MAG_CAL: :mod:`sim.compass_cal`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.targeting import Address, Message, for_me, rule_for, source_of, targeted
from sim import compass_cal

INFO = mav.MAV_SEVERITY_INFO
PX4_SIDES = ("back", "front", "left", "right", "up", "down")  # detect_orientation_str order
G = 9.807
PX4_SIDE_ACCEL = {  # what the accelerometer reads in each side (specific force, body axes)
    "back": (G, 0.0, 0.0),
    "front": (-G, 0.0, 0.0),
    "left": (0.0, G, 0.0),
    "right": (0.0, -G, 0.0),
    "up": (0.0, 0.0, G),
    "down": (0.0, 0.0, -G),
}
AP_POSITIONS = (
    "level",
    "on its LEFT side",
    "on its RIGHT side",
    "nose DOWN",
    "nose UP",
    "on its BACK",
)


class CalibratedVehicle(Protocol):
    """What calibration needs of the vehicle: whether it is armed, and its STATUSTEXT queue."""

    @property
    def armed(self) -> bool: ...

    def text(self, severity: int, text: str) -> None: ...


@dataclass(frozen=True)
class CalibrationTimes:
    """Simulated durations: a gyro or level run, one side held still, one accel sample."""

    gyro_s: float = 1.0
    level_s: float = 1.0
    side_s: float = 0.6
    sample_s: float = 0.5


Step = tuple[float, Callable[[], None]]


def _is(value: float, wanted: int) -> bool:
    return math.isfinite(value) and int(value) == wanted


class Calibration:
    """One vehicle's calibration routines (sans-IO: ``handle``/``tick``/``drain``)."""

    def __init__(
        self,
        vehicle: CalibratedVehicle,
        *,
        system_id: int,
        component_id: int,
        autopilot: int,
        times: CalibrationTimes | None = None,
    ) -> None:
        self.v = vehicle
        self.system_id = system_id
        self.component_id = component_id
        self.autopilot = autopilot
        self.px4 = autopilot == mav.MAV_AUTOPILOT_PX4
        self.times = times or CalibrationTimes()
        self._steps: deque[Step] = deque()  # the running routine, in time order
        self._out: list[Message] = []
        self._now = 0.0
        self.running = ""  # the sensor being calibrated ("" when idle)
        self._accel_step = 0  # ArduPilot: position awaited (1..6), 0 when not waiting
        self._station: Address = (0, 0)
        self._blocked = False  # ArduPilot: inside calibrate_gyros(), no command is answered
        self.compass = compass_cal.CompassCalibration()  # ArduPilot's DO_START_MAG_CAL

    # -- machine interface -------------------------------------------------------------

    def drain(self) -> list[Message]:
        compass = self.compass.drain()
        if not self._out and not compass:  # (every controller step of every vehicle)
            return []
        out, self._out = self._out + compass, []
        return out

    def next_deadline(self) -> float | None:
        t = self.compass.next_deadline()
        if self._steps:
            step_s = self._steps[0][0]
            return step_s if t is None else min(t, step_s)
        return t

    def tick(self, now_s: float) -> list[object]:
        self._now = now_s
        while self._steps and self._steps[0][0] <= now_s:
            _, action = self._steps.popleft()
            action()
        self.compass.tick(now_s)
        return []

    def takes(self, msg: Message) -> bool:
        """Whether ``msg`` is a command this machine answers (instead of the CommandServer)."""
        if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT"):
            return False
        ours = (mav.MAV_CMD_PREFLIGHT_CALIBRATION,) + (
            () if self.px4 else (mav.MAV_CMD_ACCELCAL_VEHICLE_POS, *compass_cal.COMMANDS)
        )
        return int(msg.command) in ours and for_me(
            msg, self, rule_for(self.autopilot, "command", int(msg.command))
        )

    def handle(self, msg: Message, now_s: float) -> list[object]:
        self._now = now_s
        kind = msg.get_type()
        if kind == "COMMAND_ACK":
            if self._accel_step and not self.px4 and msg.get_srcSystem() != self.system_id:
                self._accel_confirmed()  # AP_AccelCal snoops any COMMAND_ACK
            return []
        if not self.takes(msg):
            return []
        p = [float(getattr(msg, f"param{i}", 0.0)) for i in range(1, 5)]
        if kind == "COMMAND_INT":
            p += [float(msg.x), float(msg.y), float(msg.z)]
        else:
            p += [float(msg.param5), float(msg.param6), float(msg.param7)]
        source = source_of(msg)
        if int(msg.command) == mav.MAV_CMD_ACCELCAL_VEHICLE_POS:
            self._ack(msg, self._accel_position(p[0]), source)
            return []
        if int(msg.command) in compass_cal.COMMANDS:
            if self.v.armed and int(msg.command) == mav.MAV_CMD_DO_START_MAG_CAL:
                self.v.text(mav.MAV_SEVERITY_NOTICE, "Disarm to allow compass calibration")
            self._ack(msg, self.compass.command(int(msg.command), p, self.v.armed, now_s), source)
            return []
        result = self._px4_command(p) if self.px4 else self._ap_command(p, source, msg)
        if result is not None:
            self._ack(msg, result, source)
        return []

    # -- helpers -----------------------------------------------------------------------

    def _ack(self, msg: Message, result: int, source: Address) -> None:
        self._out.append(
            targeted(
                mav.MAVLink_command_ack_message, source, command=int(msg.command), result=result
            )
        )

    def _at(self, delay_s: float, action: Callable[[], None]) -> None:
        t = (self._steps[-1][0] if self._steps else self._now) + delay_s
        self._steps.append((t, action))

    def _say(self, delay_s: float, text: str, severity: int = INFO) -> None:
        self._at(delay_s, lambda: self.v.text(severity, text))

    def _finish(self) -> None:
        self.running = ""

    # -- PX4 -----------------------------------------------------------------------------

    def _px4_command(self, p: list[float]) -> int:
        if all(_is(x, 0) for x in p[:6]) and self.running:
            self._steps.clear()
            self.running = ""
            self.v.text(mav.MAV_SEVERITY_CRITICAL, "[cal] calibration cancelled")
            return int(mav.MAV_RESULT_ACCEPTED)
        if self.v.armed or self.running:
            return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        if _is(p[0], 1):
            self._px4_progress("gyro", self.times.gyro_s, 5)
        elif _is(p[1], 1):
            self._px4_sides("mag")
        elif _is(p[2], 1):
            self._px4_progress("baro", 0.2, 100)
        elif _is(p[4], 1):
            self._px4_sides("accel")
        elif _is(p[4], 2):
            self._px4_progress("level", self.times.level_s, 10)
        elif _is(p[4], 4):
            self._px4_progress("accel", 0.2, 100)
        elif _is(p[3], 0) and all(_is(x, 0) for x in p[:6]):
            return int(mav.MAV_RESULT_ACCEPTED)  # "RC calibration ended": nothing was running
        else:
            return int(mav.MAV_RESULT_UNSUPPORTED)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _px4_start(self, sensor: str) -> None:
        self.running = sensor
        self._steps.clear()
        self._say(0.0, f"[cal] calibration started: 2 {sensor}")

    def _px4_done(self, sensor: str, delay_s: float) -> None:
        self._say(delay_s, f"[cal] calibration done: {sensor}")
        self._at(0.0, self._finish)

    def _px4_progress(self, sensor: str, duration_s: float, step: int) -> None:
        self._px4_start(sensor)
        n = max(1, 100 // step)
        for k in range(1, n + 1):
            self._say(duration_s / n, f"[cal] progress <{k * step}>")
        self._px4_done(sensor, 0.05)

    def _px4_sides(self, sensor: str) -> None:
        self._px4_start(sensor)
        hold = self.times.side_s
        for i, side in enumerate(PX4_SIDES):
            pending = " ".join(PX4_SIDES[i:])
            self._say(0.05, f"[cal] pending: {pending}")
            self._say(0.02, "[cal] hold vehicle still on a pending side")
            self._say(hold / 2, "[cal] detected rest position, hold still...")
            self._say(hold / 2, f"[cal] {side} orientation detected")
            self._say(0.02, f"[cal] {side} orientation detected")
            if sensor == "accel":
                self._say(0.02, f"[cal] Hold still, measuring {side} side")
                x, y, z = PX4_SIDE_ACCEL[side]
                self._say(hold, f"[cal] {side} side result: [{x:8.4f} {y:8.4f} {z:8.4f}]")
            else:
                self._say(0.02, "[cal] Rotate vehicle around the detected orientation")
                self._say(0.02, f"[cal] Continue rotation for {side} {round(hold)} s")
                for q in range(1, 5):
                    progress = round(100 * (i + q / 4) / len(PX4_SIDES))
                    self._say(hold / 4, f"[cal] {side} side calibration: progress <{progress}>")
            self._say(0.02, f"[cal] {side} side done, rotate to a different side")
            self._say(0.02, f"[cal] {side} side done, rotate to a different side")
        self._px4_done(sensor, 0.1)

    # -- ArduCopter ----------------------------------------------------------------------

    def _ap_command(self, p: list[float], source: Address, msg: Message) -> int | None:
        if self.v.armed:
            self.v.text(mav.MAV_SEVERITY_NOTICE, "Disarm to allow calibration")
            return int(mav.MAV_RESULT_FAILED)
        if self._blocked:
            return None  # the autopilot is inside calibrate_gyros(): it answers after it
        if _is(p[4], 1) and self.running == "accel":
            return int(mav.MAV_RESULT_ACCEPTED)  # AP_AccelCal::start() while started: no-op
        if _is(p[0], 1):
            self._ap_gyros(msg, source, then_accel=False)
            return None
        if _is(p[2], 1):
            self.v.text(INFO, "Updating barometer calibration")
            self.v.text(INFO, "Barometer calibration complete")
            return int(mav.MAV_RESULT_ACCEPTED)
        if _is(p[4], 1):
            self._ap_gyros(msg, source, then_accel=True)
            return None
        if _is(p[4], 2):
            self.v.text(INFO, "Trim OK: roll=0.00 pitch=0.00 yaw=0.00")
            return int(mav.MAV_RESULT_ACCEPTED)
        if _is(p[4], 4):
            return int(mav.MAV_RESULT_ACCEPTED)
        return int(mav.MAV_RESULT_UNSUPPORTED)

    def _ap_gyros(self, msg: Message, source: Address, *, then_accel: bool) -> None:
        self.running = "accel" if then_accel else "gyro"
        self._blocked = True
        self._accel_step = 0
        self._steps.clear()
        self._station = source

        def answer() -> None:
            self._blocked = False
            self._ack(msg, int(mav.MAV_RESULT_ACCEPTED), source)
            if then_accel:
                self._accel_prompt(1)
            else:
                self.running = ""

        self._at(self.times.gyro_s, answer)

    def _accel_prompt(self, step: int) -> None:
        self._accel_step = step
        self.v.text(
            mav.MAV_SEVERITY_CRITICAL, f"Place vehicle {AP_POSITIONS[step - 1]} and press any key."
        )
        self._send_position(step)

    def _send_position(self, position: int) -> None:
        self._out.append(
            targeted(
                mav.MAVLink_command_long_message,
                self._station,
                command=mav.MAV_CMD_ACCELCAL_VEHICLE_POS,
                confirmation=0,
                param1=float(position),
                param2=0.0,
                param3=0.0,
                param4=0.0,
                param5=0.0,
                param6=0.0,
                param7=0.0,
            )
        )

    def _accel_position(self, position: float) -> int:
        """MAV_CMD_ACCELCAL_VEHICLE_POS from the station (``AP_AccelCal::gcs_vehicle_position``)."""
        if self._accel_step and math.isfinite(position) and position == self._accel_step:
            self._accel_confirmed()
            return int(mav.MAV_RESULT_ACCEPTED)
        return int(mav.MAV_RESULT_FAILED)

    def _accel_confirmed(self) -> None:
        step, self._accel_step = self._accel_step, 0

        def sampled() -> None:
            if step < len(AP_POSITIONS):
                self._accel_prompt(step + 1)
                return
            self.v.text(mav.MAV_SEVERITY_CRITICAL, "Calibration successful")
            self._send_position(mav.ACCELCAL_VEHICLE_POS_SUCCESS)
            self.running = ""

        self._at(self.times.sample_s, sampled)
