"""The mission-plan model: :class:`MissionPlan` (home, mission, geofence, rally points of one
vehicle) and how it maps to and from a vehicle's lists, as QGroundControl's ``PlanManager``
does (ArduPilot gets the planned home as item 0 and PX4 does not; ``DO_JUMP`` targets move).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import (
    FENCE,
    MISSION,
    RALLY,
    MissionItem,
    coordinate_from_int,
    coordinate_to_int,
)
from mavswarm.scenario import Home

ARDUPILOT: int = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
PX4: int = mav.MAV_AUTOPILOT_PX4

PLAN_EXTENSIONS = (".plan",)
WPL_EXTENSIONS = (".waypoints", ".txt", ".mission")

# QGroundControl's AltMode enum (QGroundControlQmlGlobal.h) per item frame
ALT_MODE = {
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT: 1,
    mav.MAV_FRAME_GLOBAL: 2,
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT: 4,
}
# QGroundControl keeps the float-message frame numbers in .plan files (MISSION_ITEM_INT carries
# the same meaning with either); its MissionManager maps the _INT ones on download
PLAN_FRAME = {
    mav.MAV_FRAME_GLOBAL_INT: mav.MAV_FRAME_GLOBAL,
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}
RALLY_FRAMES = (
    mav.MAV_FRAME_GLOBAL,
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
)

POLY_IN: int = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_OUT: int = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_IN: int = mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_OUT: int = mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RETURN_POINT: int = mav.MAV_CMD_NAV_FENCE_RETURN_POINT
RALLY_POINT: int = mav.MAV_CMD_NAV_RALLY_POINT
DO_JUMP: int = mav.MAV_CMD_DO_JUMP


@dataclass(frozen=True)
class MissionPlan:
    """One vehicle's plan. ``items`` are the mission after home (seq 0..n-1, DO_JUMP targets
    counted with home as 0); ``fence``/``rally`` the other two mission types' lists."""

    items: tuple[MissionItem, ...] = ()
    home: Home | None = None
    fence: tuple[MissionItem, ...] = ()
    rally: tuple[MissionItem, ...] = ()
    firmware_type: int = ARDUPILOT
    vehicle_type: int = mav.MAV_TYPE_QUADROTOR
    cruise_speed_m_s: float = 15.0
    hover_speed_m_s: float = 5.0
    source: str = field(default="<memory>", compare=False)

    def vehicle_items(self, autopilot: int) -> list[MissionItem]:
        """The MISSION list to upload to a vehicle with this MAV_AUTOPILOT: ArduPilot gets the
        planned home as item 0 (it overwrites it with its own home), others do not."""
        if autopilot == ARDUPILOT:
            return renumber([home_item(self.home), *self.items], MISSION)
        return renumber([shift_jump(it, -1) for it in self.items], MISSION)

    @classmethod
    def from_vehicle(
        cls,
        items: Sequence[MissionItem],
        autopilot: int,
        *,
        home: Home | None = None,
        fence: Sequence[MissionItem] = (),
        rally: Sequence[MissionItem] = (),
        source: str = "<vehicle>",
    ) -> MissionPlan:
        """The plan of lists downloaded from a vehicle. ArduPilot's item 0 is its home; for
        other autopilots ``home`` (from HOME_POSITION) is kept if given."""
        body = list(items)
        if autopilot == ARDUPILOT and body:
            first, body = body[0], body[1:]
            home = Home(
                coordinate_from_int(first.frame, first.x),
                coordinate_from_int(first.frame, first.y),
                float(first.z),
            )
        elif autopilot != ARDUPILOT:
            body = [shift_jump(it, +1) for it in body]
        return cls(
            items=tuple(renumber(body, MISSION)),
            home=home,
            fence=tuple(renumber(fence, FENCE)),
            rally=tuple(renumber(rally, RALLY)),
            firmware_type=autopilot if autopilot in (ARDUPILOT, PX4) else ARDUPILOT,
            source=source,
        )


def home_item(home: Home | None) -> MissionItem:
    """ArduPilot's mission item 0 as QGroundControl sends it (NAV_WAYPOINT, MAV_FRAME_GLOBAL,
    AMSL altitude); zeros when the home is unknown, as MAVProxy sends it."""
    if home is None:
        return MissionItem(frame=mav.MAV_FRAME_GLOBAL, command=mav.MAV_CMD_NAV_WAYPOINT)
    return MissionItem(
        frame=mav.MAV_FRAME_GLOBAL,
        command=mav.MAV_CMD_NAV_WAYPOINT,
        x=coordinate_to_int(mav.MAV_FRAME_GLOBAL, home.lat_deg),
        y=coordinate_to_int(mav.MAV_FRAME_GLOBAL, home.lon_deg),
        z=float(home.alt_m),
    )


def plan_frames(items: Iterable[MissionItem]) -> list[MissionItem]:
    """``items`` with the ``_INT`` global frames replaced by the frame numbers a ``.plan``
    keeps (``GLOBAL_RELATIVE_ALT_INT`` -> ``GLOBAL_RELATIVE_ALT``...): same meaning in
    MISSION_ITEM_INT, and then a plan round trip changes nothing."""
    return [replace(it, frame=PLAN_FRAME.get(it.frame, it.frame)) for it in items]


def renumber(items: Iterable[MissionItem], mission_type: int) -> list[MissionItem]:
    return [replace(it, seq=i, mission_type=mission_type) for i, it in enumerate(items)]


def shift_jump(item: MissionItem, by: int) -> MissionItem:
    if item.command == DO_JUMP and math.isfinite(item.param1):
        return replace(item, param1=float(item.param1 + by))
    return item
