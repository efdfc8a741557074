"""Mission items, the coordinate conversion and the mission types of the MAVLink mission
protocol.

Reference: the MAVLink developer guide, "Mission Protocol"
(https://mavlink.io/en/services/mission.html): the fields of ``MISSION_ITEM_INT``,
``MAV_MISSION_TYPE`` and the frames whose ``x``/``y`` are degE7 (global) or 1e-4 m (local) in
the ``_INT`` messages.

* A legacy float ``MISSION_ITEM`` is read like the ``_INT`` form
  (:meth:`MissionItem.from_message`), its x/y converted by :func:`coordinate_to_int` and its
  frame kept.
* :func:`mission_difference` is what the ground's upload verification compares.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ProtocolError
from mavswarm.mavlink.targeting import Message, targeted

MISSION: int = mav.MAV_MISSION_TYPE_MISSION
FENCE: int = mav.MAV_MISSION_TYPE_FENCE
RALLY: int = mav.MAV_MISSION_TYPE_RALLY
ALL_TYPES: int = mav.MAV_MISSION_TYPE_ALL
MISSION_TYPES: tuple[int, ...] = (MISSION, FENCE, RALLY)

ACCEPTED: int = mav.MAV_MISSION_ACCEPTED


class InvalidMissionItem(ProtocolError, ValueError):
    """A mission item (or a seq given to a helper) is out of the range MAVLink can carry."""


@dataclass(frozen=True)
class MissionConfig:
    """Timeouts and retries of the mission protocol (the guide's defaults)."""

    timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    retries: int = 5


_U8 = (0, 0xFF)
_U16 = (0, 0xFFFF)
_I32 = (-(2**31), 2**31 - 1)


@dataclass(frozen=True)
class MissionItem:
    """One mission item, mirroring the fields of ``MISSION_ITEM_INT``.

    ``x``/``y`` are latitude/longitude in degE7 for global frames, or local positions in the
    frame's integer units; ``z`` is the altitude (or local z) as float. ``param1..4`` and ``z``
    travel as float32; use values representable in float32 if you compare round trips.
    """

    seq: int = 0
    frame: int = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    command: int = mav.MAV_CMD_NAV_WAYPOINT
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MISSION

    def check(self) -> None:
        """Raise :class:`InvalidMissionItem` if a field cannot be carried by MISSION_ITEM_INT."""
        limits = {
            "seq": _U16,
            "frame": _U8,
            "command": _U16,
            "current": _U8,
            "autocontinue": _U8,
            "x": _I32,
            "y": _I32,
            "mission_type": _U8,
        }
        for name, (lo, hi) in limits.items():
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
                raise InvalidMissionItem(
                    f"mission item {self.seq}: field {name}={value!r} is not an int in [{lo}, {hi}]"
                )
        for name in ("param1", "param2", "param3", "param4", "z"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise InvalidMissionItem(
                    f"mission item {self.seq}: field {name}={value!r} is not a number"
                )

    def to_message(
        self,
        target_system: int,
        target_component: int,
        *,
        seq: int | None = None,
        mission_type: int | None = None,
    ) -> Message:
        """The ``MISSION_ITEM_INT`` carrying this item (``seq``/``mission_type`` overridable)."""
        return targeted(
            mav.MAVLink_mission_item_int_message,
            (target_system, target_component),
            seq=self.seq if seq is None else seq,
            frame=self.frame,
            command=self.command,
            current=self.current,
            autocontinue=self.autocontinue,
            param1=float(self.param1),
            param2=float(self.param2),
            param3=float(self.param3),
            param4=float(self.param4),
            x=self.x,
            y=self.y,
            z=float(self.z),
            mission_type=self.mission_type if mission_type is None else mission_type,
        )

    @classmethod
    def from_message(cls, msg: Message) -> MissionItem:
        """The item carried by a ``MISSION_ITEM_INT`` message, or by a legacy float
        ``MISSION_ITEM`` (x/y scaled as :func:`coordinate_to_int` says; the frame is kept)."""
        values = {f.name: getattr(msg, f.name) for f in fields(cls)}
        if msg.get_type() == "MISSION_ITEM":
            values["x"] = coordinate_to_int(msg.frame, msg.x)
            values["y"] = coordinate_to_int(msg.frame, msg.y)
        return cls(**values)


# Frames whose x/y are latitude/longitude (degE7 in MISSION_ITEM_INT) and local metres (1e-4 m).
GLOBAL_FRAMES = frozenset(
    {
        mav.MAV_FRAME_GLOBAL,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mav.MAV_FRAME_GLOBAL_INT,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
LOCAL_FRAMES = frozenset(
    {mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_ENU, mav.MAV_FRAME_LOCAL_OFFSET_NED}
)


def coordinate_to_int(frame: int, value: float) -> int:
    """A float x/y (degrees, metres or a plain parameter) as MISSION_ITEM_INT carries it:
    degE7 in global frames, 1e-4 m in local frames, the integer value otherwise (saturated to
    int32, NaN as 0, so that no peer input can raise)."""
    scale = 1e7 if frame in GLOBAL_FRAMES else 1e4 if frame in LOCAL_FRAMES else 1.0
    v = value * scale
    if math.isnan(v):
        return 0
    return max(
        -(2**31), min(2**31 - 1, round(v) if math.isfinite(v) else int(math.copysign(2**31, v)))
    )


def coordinate_from_int(frame: int, value: int) -> float:
    """Inverse of :func:`coordinate_to_int` (degrees, metres or the parameter value)."""
    scale = 1e7 if frame in GLOBAL_FRAMES else 1e4 if frame in LOCAL_FRAMES else 1.0
    return value / scale


# frames that autopilots may hand back in the other (float / _INT) variant of the same meaning
_FRAME_FAMILY = {
    mav.MAV_FRAME_GLOBAL: mav.MAV_FRAME_GLOBAL_INT,
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT: mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT: mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}


def _close(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= max(0.01, 1e-6 * max(abs(a), abs(b)))


def mission_difference(
    sent: Sequence[MissionItem], held: Sequence[MissionItem], *, skip_home: bool = False
) -> str | None:
    """``None`` if a downloaded list ``held`` is the uploaded ``sent``, else the first
    difference in words. Compared: the count, each item's command, frame (a float frame and its
    ``_INT`` twin are the same), ``x``/``y`` exactly, and ``z``, ``param1..4`` to 0.01 (ArduPilot
    keeps altitudes in cm; NaN equals NaN). ``current`` and ``autocontinue`` are not compared
    (autopilots rewrite them). ``skip_home`` ignores item 0 (ArduPilot answers it with its home
    position)."""
    if len(sent) != len(held):
        return f"the vehicle holds {len(held)} items, {len(sent)} were sent"
    for i, (a, b) in enumerate(zip(sent, held, strict=True)):
        if i == 0 and skip_home:
            continue
        if a.command != b.command:
            return f"item {i}: command {b.command}, {a.command} was sent"
        if _FRAME_FAMILY.get(a.frame, a.frame) != _FRAME_FAMILY.get(b.frame, b.frame):
            return f"item {i}: frame {b.frame}, {a.frame} was sent"
        for name in ("x", "y"):
            if getattr(a, name) != getattr(b, name):
                return f"item {i}: {name}={getattr(b, name)}, {getattr(a, name)} was sent"
        for name in ("z", "param1", "param2", "param3", "param4"):
            if not _close(float(getattr(a, name)), float(getattr(b, name))):
                return f"item {i}: {name}={getattr(b, name)!r}, {getattr(a, name)!r} was sent"
    return None


def renumber(items: Sequence[MissionItem], mission_type: int) -> list[MissionItem]:
    out = []
    for i, it in enumerate(items):
        if not isinstance(it, MissionItem):
            raise InvalidMissionItem(f"mission item {i}: expected MissionItem, got {type(it)}")
        if it.seq != i or it.mission_type != mission_type:
            it = _replace(it, seq=i, mission_type=mission_type)
        out.append(it)
    return out


def _replace(item: MissionItem, **changes: int) -> MissionItem:
    values = {f.name: getattr(item, f.name) for f in fields(MissionItem)}
    values.update(changes)
    return MissionItem(**values)
