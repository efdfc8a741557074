"""Injected faults and the controller's reaction to them, as PX4 and ArduPilot SITL offer them.

What can break (``docs/sim.md``, "Fault injection"): the GPS (no fix, no position estimate), the
motors (a quadcopter with a failed motor has no thrust: it falls and crashes), the battery (it
reads empty), and the magnetometer and barometer (reported unhealthy in SYS_STATUS). Faults
come from PX4's MAV_CMD_INJECT_FAILURE (:meth:`FaultsMixin.inject_failure`), from ArduPilot
SITL's ``SIM_*`` parameters (:meth:`FaultsMixin.sim_params_changed`) and from the scenario's
timed fault list (:meth:`FaultsMixin.apply_fault`, through the swarm).

The reactions are the autopilot's (:class:`~sim.flight.base.AutopilotRules`):
``position_loss`` (ArduCopter's EKF failsafe, PX4's position-loss failsafe), ``battery_failsafe``
(ArduCopter's ``BATT_FS_LOW_ACT``, PX4's ``COM_LOW_BAT_ACT``) and ``crash_text``.
"""

from __future__ import annotations

from mavswarm.mavlink.dialect import mavlink as mav
from sim.flight.base import ACCEPTED, LANDED_ON_GROUND, UNSUPPORTED, VehicleBase

POSITION_LOSS_DELAY_S = 1.0  # no position this long in a position mode: the failsafe acts
ENGINE_FAIL_MUL = 0.5  # a quad motor at less than this share of its thrust: the quad falls
CRASH_SPEED_M_S = 1.0  # ground contact faster than this without thrust is a crash
QUAD_MOTORS = 4

# SYS_STATUS sensor bits of the units a fault can switch off
SENSOR_BITS = {
    "mag": mav.MAV_SYS_STATUS_SENSOR_3D_MAG,
    "baro": mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
}


class FaultsMixin(VehicleBase):
    """Fault state changes and the periodic fault checks (:meth:`_faults_update`)."""

    # -- what breaks -------------------------------------------------------------------------

    def _note_fault(self, value: str) -> None:
        self.fault_events.append((self.now, "fault", value))

    def set_gps_failed(self, failed: bool) -> None:
        """The GPS stops (fix type NO_GPS, no satellites: the receiver is gone) or comes back
        with a 3D fix."""
        if failed == self.gps_failed:
            return
        self.gps_failed = failed
        if failed:
            self.gps_fix_type = mav.GPS_FIX_TYPE_NO_GPS
            self.satellites = 0
        else:
            self.gps_fix_type = mav.GPS_FIX_TYPE_3D_FIX
            self.satellites = 14
            self.position_lost_since_s = None
        self._note_fault("gps_off" if failed else "gps_ok")

    def set_motor_failed(self, motor: int, failed: bool) -> None:
        """Motor ``motor`` (1-based; 0: all) stops or runs again."""
        before = self.thrust_lost
        if failed:
            self.motors_failed.add(motor)
        elif motor == 0:
            self.motors_failed.clear()
        else:
            self.motors_failed.discard(motor)
        if self.thrust_lost != before:
            self._note_fault("motor_off" if failed else "motor_ok")

    def set_battery_failed(self, failed: bool) -> None:
        """The battery reads empty (PX4 SITL's forced empty battery) or normal again."""
        if failed != self.battery_failed:
            self.battery_failed = failed
            self._note_fault("battery_off" if failed else "battery_ok")

    def set_sensor_failed(self, sensor: str, failed: bool) -> None:
        """``mag`` or ``baro``: reported unhealthy in SYS_STATUS, or healthy again."""
        bit = SENSOR_BITS[sensor]
        was = bool(self.sensors_failed & bit)
        if failed:
            self.sensors_failed |= bit
        else:
            self.sensors_failed &= ~bit
        if was != failed:
            self._note_fault(f"{sensor}_{'off' if failed else 'ok'}")

    def apply_fault(self, name: str) -> None:
        """A fault of the scenario's list (``gps_off``, ``motor_ok``, ...; ``link_loss`` is the
        swarm's)."""
        unit, _, state = name.rpartition("_")
        failed = state == "off"
        if unit == "gps":
            self.set_gps_failed(failed)
        elif unit == "motor":
            self.set_motor_failed(0, failed)
        elif unit == "battery":
            self.set_battery_failed(failed)
        elif unit in SENSOR_BITS:
            self.set_sensor_failed(unit, failed)
        else:
            raise ValueError(f"unknown fault {name!r}")

    # -- PX4: MAV_CMD_INJECT_FAILURE ----------------------------------------------------------

    def inject_failure(self, unit: int, failure_type: int, instance: int) -> int:
        """FAILURE_UNIT ``unit``, FAILURE_TYPE ``failure_type`` (OK or OFF; the others are
        UNSUPPORTED, as most are in PX4 SITL), ``instance`` (0: all); MAV_RESULT. The
        SYS_FAILURE_EN check is the command handler's."""
        if failure_type not in (mav.FAILURE_TYPE_OK, mav.FAILURE_TYPE_OFF):
            return UNSUPPORTED
        failed = failure_type == mav.FAILURE_TYPE_OFF
        if unit == mav.FAILURE_UNIT_SENSOR_GPS:
            self.set_gps_failed(failed)
        elif unit == mav.FAILURE_UNIT_SYSTEM_MOTOR:
            if not 0 <= instance <= QUAD_MOTORS:
                return UNSUPPORTED
            self.set_motor_failed(instance, failed)
        elif unit == mav.FAILURE_UNIT_SYSTEM_BATTERY:
            self.set_battery_failed(failed)
        elif unit == mav.FAILURE_UNIT_SENSOR_MAG:
            self.set_sensor_failed("mag", failed)
        elif unit == mav.FAILURE_UNIT_SENSOR_BARO:
            self.set_sensor_failed("baro", failed)
        else:
            return UNSUPPORTED
        return ACCEPTED

    # -- ArduPilot SITL: SIM_* parameters -----------------------------------------------------

    def sim_params_changed(self) -> None:
        """Derive the faults from ArduPilot SITL's ``SIM_GPS_DISABLE``, ``SIM_ENGINE_FAIL`` and
        ``SIM_ENGINE_MUL`` (``SIM_BATT_VOLTAGE`` is read by the battery model itself)."""
        params = self.params
        if "SIM_GPS_DISABLE" in params:
            self.set_gps_failed(params["SIM_GPS_DISABLE"] >= 0.5)
        if "SIM_ENGINE_FAIL" in params:
            mask = int(params["SIM_ENGINE_FAIL"])
            weak = params.get("SIM_ENGINE_MUL", 1.0) < ENGINE_FAIL_MUL
            for motor in range(1, QUAD_MOTORS + 1):
                self.set_motor_failed(motor, weak and bool(mask & (1 << (motor - 1))))

    # -- the periodic checks ------------------------------------------------------------------

    def _faults_update(self) -> None:
        """Crash on ground contact without thrust; position-loss and battery failsafes. Runs
        before the landed-state bookkeeping of :meth:`sim.vehicle.Vehicle.update`."""
        if not self.armed:
            self.position_lost_since_s = None
            return
        now = self.now
        if self.thrust_lost and self.on_ground and self.landed_state != LANDED_ON_GROUND:
            speed = float(abs(self._fall_speed_m_s))
            if speed >= CRASH_SPEED_M_S or self.flight_started_s is not None:
                self.crashed = True
                self.fault_events.append((now, "crash", f"{speed:.1f} m/s"))
                self.disarm(force=True, reason=self.rules.crash_text)
                return
        self._fall_speed_m_s = float(self.vel[2])
        airborne = not self.landed
        if airborne and not self.has_position and self.mode.needs_position:
            if self.position_lost_since_s is None:
                self.position_lost_since_s = now
            elif now - self.position_lost_since_s >= POSITION_LOSS_DELAY_S:
                self.position_lost_since_s = None
                self.rules.position_loss(self)
        else:
            self.position_lost_since_s = None
        volts, remaining = self.body.battery_state()
        self.rules.battery_failsafe(self, volts, remaining)

    _fall_speed_m_s: float = 0.0
