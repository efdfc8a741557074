"""One simulated vehicle's flight controller: modes, arming, takeoff, landing, RTL, AUTO missions
and external setpoints, as ArduCopter and PX4 behave from the outside.

The vehicle sees the simulation only through :class:`sim.services.VehicleServices`: it owns
one row of the swarm's physics arrays (:mod:`sim.physics`) and writes its
:class:`~sim.physics.Targets` row at the controller rate; the protocol state machines of the
MAVLink core (:mod:`mavswarm.mavlink`) serve missions, commands, parameters and message
intervals, and the controller supplies their vehicle-side decisions. This module combines the
concerns of :mod:`sim.flight` (modes, manoeuvres, mission, guided, actuation) and picks the
autopilot's rules (:mod:`sim.flight.rules`) once; it keeps the periodic :meth:`Vehicle.update`.

Behaviour references (from the outside, as documented by the projects):
- ArduCopter: GUIDED (``ModeGuided``: SET_POSITION_TARGET_* accepted only in GUIDED, velocity
  and acceleration targets expire after ``GUID_TIMEOUT``, no motion while landed until
  MAV_CMD_NAV_TAKEOFF), AUTO (``ModeAuto``: item 0 is home, execution starts at item 1, refusing
  AUTO when armed on the ground unless the mission starts with a takeoff, MISSION_ITEM_REACHED
  on arrival before any hold time, loiter at the last item when the mission ends), LAND
  (``LAND_SPEED_HIGH`` above ``LAND_ALT_LOW``, then ``LAND_SPEED``; disarm on touchdown), RTL
  (climb to ``RTL_ALT``, return, loiter ``RTL_LOIT_TIME``, land), ``DISARM_DELAY``.
- PX4: Commander/Navigator (AUTO.TAKEOFF to ``MIS_TAKEOFF_ALT`` then AUTO.LOITER, OFFBOARD
  only while setpoints stream faster than 2 Hz, ``COM_OF_LOSS_T`` failsafe to AUTO.LOITER,
  mission acceptance ``NAV_ACC_RAD``/item param2 and ``NAV_MC_ALT_RAD``, AUTO.LOITER after the
  last item, RTL to ``RTL_RETURN_ALT``, ``COM_DISARM_LAND`` and ``COM_DISARM_PRFLT``).

Simplifications (documented in docs/sim.md): manual modes fly the pilot's sticks
(:mod:`sim.flight.pilot`) and hold position without them, acceleration-only setpoints are
ignored, waypoints are flown as straight lines with a stop-free square-root approach, DO_*
mission items execute instantly in sequence.
"""

from __future__ import annotations

from mavswarm.mavlink.dialect import mavlink as mav
from sim.flight.actuation import ActuationMixin
from sim.flight.base import (
    ACCEPTED,
    DENIED,
    FAILED,
    FORCE_MAGIC,
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    TEMP_REJECTED,
    UNSUPPORTED,
    FloatArray,
    Goal,
)
from sim.flight.faults import FaultsMixin
from sim.flight.follow import FollowMixin
from sim.flight.guided import GuidedMixin
from sim.flight.manoeuvres import ManoeuvresMixin
from sim.flight.mission import MissionMixin
from sim.flight.modes import ModesMixin
from sim.flight.pilot import PilotMixin
from sim.flight.rules import rules_for
from sim.personality import Behaviour, Personality
from sim.services import VehicleServices

__all__ = [
    "ACCEPTED",
    "DENIED",
    "FAILED",
    "FORCE_MAGIC",
    "LANDED_IN_AIR",
    "LANDED_LANDING",
    "LANDED_ON_GROUND",
    "LANDED_TAKEOFF",
    "TEMP_REJECTED",
    "UNSUPPORTED",
    "Goal",
    "Vehicle",
]


class Vehicle(
    ModesMixin,
    ManoeuvresMixin,
    MissionMixin,
    GuidedMixin,
    ActuationMixin,
    FaultsMixin,
    PilotMixin,
    FollowMixin,
):
    """The controller of one vehicle (system id ``system_id``); ``services`` is all it sees of
    the simulation around it (:mod:`sim.services`). Built as
    ``Vehicle(services, system_id, personality, params, home_ned=...)``; the concerns live in
    :mod:`sim.flight` (see :mod:`sim.flight.base`)."""

    def __init__(
        self,
        services: VehicleServices,
        system_id: int,
        personality: Personality,
        params: dict[str, float],
        home_ned: FloatArray,
    ) -> None:
        super().__init__(services, system_id, personality, params, home_ned, rules_for(personality))
        self.sim_params_changed()  # ArduPilot SITL's SIM_* faults set at start (--param)
        self.fault_events.clear()  # (a fault set at start is not an event of the flight)

    # -- the periodic update -----------------------------------------------------------------

    def update(self) -> None:
        """Run the mode logic once (controller rate) and write the targets row."""
        self._faults_update()
        now = self.now
        b = self.mode.behaviour
        ground = self.on_ground
        # landed-state bookkeeping from the ground contact
        if ground and self.armed and self.landed_state in (LANDED_IN_AIR, LANDED_LANDING):
            if self.touchdown_since_s is None:
                self.touchdown_since_s = now
            if now - self.touchdown_since_s >= 0.5:
                self.landed_state = LANDED_ON_GROUND
                self.touchdown_since_s = None
                self.text(mav.MAV_SEVERITY_INFO, self.rules.text.landed)
                self.armed_since_s = now
        else:
            self.touchdown_since_s = None
        if not ground and self.landed_state == LANDED_TAKEOFF and self.alt_rel_m > 0.5:
            self.landed_state = LANDED_IN_AIR
        if not self.armed and not ground:
            self.landed_state = LANDED_IN_AIR
        elif not self.armed and ground:
            self.landed_state = LANDED_ON_GROUND

        self._pilot_update()  # manual control (RC): presence, failsafes, the pilot modes
        b = self.mode.behaviour  # (an RC failsafe may have changed the mode)
        if self.armed:
            if b is Behaviour.GUIDED:
                self._guided_update()
            elif b is Behaviour.MISSION:
                self._mission_update()
            elif b is Behaviour.RTL:
                if self._rtl_update() and self.landed:
                    self._disarm_landed()
            elif b is Behaviour.LAND and self._land_update():
                self._disarm_landed()
            elif b is Behaviour.TAKEOFF:
                self._takeoff_mode_update()
            elif b is Behaviour.CIRCLE:
                self._circle_update()
            elif b is Behaviour.ORBIT:
                self._orbit_update()
            elif b is Behaviour.FOLLOW:
                self._follow_update()
            elif b is Behaviour.BRAKE and self.goal.pos is None:
                self.goal.pos = self.est_pos.copy()
            self._auto_disarm_check()
        self._write_targets()
