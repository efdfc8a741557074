"""What a vehicle's controller needs from the simulation around it, and nothing more.

A :class:`~sim.vehicle.Vehicle` is given one :class:`VehicleServices` when it is built (by
:class:`sim.swarm.Swarm`, or by a test with fakes): the clock, the geodetic frame, its row of the
physics arrays (:class:`Body`), its mission store (:class:`MissionStore`) and a reporting hook
(:class:`Reporter`). It never sees the swarm, the other vehicles or the MAVLink node, so this
module imports no other part of the stub except the leaf modules it names types from.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from mavswarm.mavlink.mission import MissionItem
from sim.clock import SimClock
from sim.gps import GeoFrame
from sim.physics import Limits, Targets

FloatArray = npt.NDArray[np.float64]


class Body(Protocol):
    """The vehicle's row ``index`` of the swarm's physics arrays (physics glue).

    The vehicle reads its state through the methods (the swarm replaces its state arrays every
    step) and writes its limits and targets into the rows ``index`` of :attr:`limits` and
    :attr:`targets` (arrays the swarm keeps for the whole run)."""

    @property
    def index(self) -> int: ...

    @property
    def limits(self) -> Limits: ...

    @property
    def targets(self) -> Targets: ...

    def est_pos(self) -> FloatArray:
        """The vehicle's own position estimate (truth + GPS error), NED metres."""
        ...

    def vel(self) -> FloatArray:
        """Velocity, NED m/s."""
        ...

    def yaw(self) -> float:
        """Heading, radians."""
        ...

    def on_ground(self) -> bool:
        """Ground contact."""
        ...

    def battery_remaining(self) -> float:
        """State of charge, 0..1."""
        ...

    def battery_state(self) -> tuple[float, float]:
        """What the battery monitor reads: volts and the remaining share (0..1)."""
        ...


class MissionStore(Protocol):
    """The vehicle's mission (MISSION_TYPE_MISSION) as the protocol core keeps it."""

    def items(self) -> tuple[MissionItem, ...]: ...

    def current_seq(self) -> int: ...

    def set_current(self, seq: int, state: int) -> None:
        """Make ``seq`` current (MISSION_CURRENT with ``mission_state`` ``state``); ignored
        outside the mission."""
        ...

    def item_reached(self, seq: int) -> None:
        """Announce MISSION_ITEM_REACHED ``seq``."""
        ...


class Reporter(Protocol):
    """What the vehicle tells the world besides its STATUSTEXT queue and event list."""

    def home_changed(self) -> None:
        """Home moved (DO_SET_HOME): HOME_POSITION goes out at once."""
        ...


@dataclass(frozen=True)
class VehicleServices:
    """Everything a vehicle's controller uses from outside itself."""

    clock: SimClock
    geo: GeoFrame
    body: Body
    mission: MissionStore
    report: Reporter
