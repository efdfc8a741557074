"""The MAVLink dialect used everywhere in mavswarm: pymavlink's generated ``ardupilotmega``
(which includes ``common``), MAVLink 2 wire format, plus enum and flight-mode helpers.

Import it as ``from mavswarm.mavlink.dialect import mavlink as mav``.

Flight modes travel in HEARTBEAT ``custom_mode`` and are set with ``MAV_CMD_DO_SET_MODE``
(param1 ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``). References: ArduCopter's mode numbers (the
dialect's ``COPTER_MODE`` enum) and PX4's ``px4_custom_mode.h`` (``custom_mode`` packs
``main_mode`` in bits 16..23 and ``sub_mode`` in bits 24..31; DO_SET_MODE takes them as
param2/param3, as MAVSDK sends them).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAVLinkMessage = mavlink.MAVLink_message

# -- enums -------------------------------------------------------------------------------------


def enum_name(enum: str, value: int) -> str:
    """``enum_name("MAV_RESULT", 4) == "MAV_RESULT_FAILED"``; the number as text if unknown."""
    entry = mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else str(value)


def enum_value(enum: str, name: str) -> int:
    """``enum_value("MAV_RESULT", "FAILED") == 4`` (the enum's prefix is optional)."""
    entries = mavlink.enums.get(enum)
    if entries is None:
        raise KeyError(f"unknown enum {enum!r}")
    wanted = name.upper()
    for value, entry in entries.items():
        if entry.name in (wanted, f"{enum}_{wanted}"):
            return int(value)
    raise KeyError(f"{enum} has no entry {name!r}")


def message_id(name_or_id: str | int) -> int:
    """Message id from a name (``"GLOBAL_POSITION_INT"``) or an id; KeyError if unknown."""
    if isinstance(name_or_id, int):
        if name_or_id not in mavlink.mavlink_map:
            raise KeyError(f"unknown message id {name_or_id}")
        return name_or_id
    value = getattr(mavlink, f"MAVLINK_MSG_ID_{name_or_id.upper()}", None)
    if not isinstance(value, int) or value < 0:
        raise KeyError(f"unknown message {name_or_id!r}")
    return value


# -- flight modes --------------------------------------------------------------------------------

ARDUCOPTER_MODES: dict[str, int] = {
    e.name.removeprefix("COPTER_MODE_"): int(v)
    for v, e in mavlink.enums["COPTER_MODE"].items()
    if not e.name.endswith("_ENUM_END")
}

# PX4 main modes and AUTO sub modes (px4_custom_mode.h)
PX4_MAIN_MODES: dict[str, int] = {
    "MANUAL": 1,
    "ALTCTL": 2,
    "POSCTL": 3,
    "AUTO": 4,
    "ACRO": 5,
    "OFFBOARD": 6,
    "STABILIZED": 7,
    "RATTITUDE": 8,
}
PX4_AUTO_SUB_MODES: dict[str, int] = {
    "READY": 1,
    "TAKEOFF": 2,
    "LOITER": 3,
    "MISSION": 4,
    "RTL": 5,
    "LAND": 6,
    "FOLLOW_TARGET": 8,
    "PRECLAND": 9,
}
# POSCTL's sub modes: 0 is plain POSCTL, 1 the Orbit flight mode (PX4_CUSTOM_SUB_MODE_POSCTL_ORBIT,
# the navigation state MAV_CMD_DO_ORBIT switches to; QGroundControl and MAVSDK call it "Orbit")
PX4_POSCTL_SUB_MODES: dict[str, int] = {"ORBIT": 1}
PX4_MODES: dict[str, tuple[int, int]] = {
    **{name: (main, 0) for name, main in PX4_MAIN_MODES.items() if name != "AUTO"},
    **{f"AUTO.{name}": (4, sub) for name, sub in PX4_AUTO_SUB_MODES.items()},
    **{name: (3, sub) for name, sub in PX4_POSCTL_SUB_MODES.items()},
}
# names that mean the same on both autopilots, so a swarm of mixed vehicles can share them
_PX4_ALIASES = {
    "MISSION": "AUTO.MISSION",
    "AUTO": "AUTO.MISSION",
    "LOITER": "AUTO.LOITER",
    "HOLD": "AUTO.LOITER",
    "RTL": "AUTO.RTL",
    "LAND": "AUTO.LAND",
    "TAKEOFF": "AUTO.TAKEOFF",
    "GUIDED": "OFFBOARD",
    "POSITION": "POSCTL",
    "ALTITUDE": "ALTCTL",
    "STABILIZE": "STABILIZED",
    "FOLLOW": "AUTO.FOLLOW_TARGET",
}
_ARDU_ALIASES = {"MISSION": "AUTO", "HOLD": "LOITER", "POSITION": "POSHOLD", "ALTITUDE": "ALT_HOLD"}


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    return (main_mode << 16) | (sub_mode << 24)


def px4_split_custom_mode(custom_mode: int) -> tuple[int, int]:
    """``(main_mode, sub_mode)`` of a PX4 ``custom_mode``."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def mode_names(autopilot: int) -> list[str]:
    """The mode names :func:`custom_mode_for` understands for an autopilot (aliases included)."""
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return sorted({*PX4_MODES, *_PX4_ALIASES})
    return sorted({*ARDUCOPTER_MODES, *_ARDU_ALIASES})


def custom_mode_for(autopilot: int, name: str) -> int:
    """HEARTBEAT ``custom_mode`` of a named mode; KeyError listing the known names."""
    key = name.strip().upper()
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        key = _PX4_ALIASES.get(key, key)
        if key not in PX4_MODES:
            raise KeyError(f"unknown PX4 mode {name!r}; known: {', '.join(mode_names(autopilot))}")
        return px4_custom_mode(*PX4_MODES[key])
    key = _ARDU_ALIASES.get(key, key)
    if key not in ARDUCOPTER_MODES:
        raise KeyError(
            f"unknown ArduCopter mode {name!r}; known: {', '.join(mode_names(autopilot))}"
        )
    return ARDUCOPTER_MODES[key]


def set_mode_params(autopilot: int, name: str) -> tuple[float, float, float]:
    """param1..param3 of MAV_CMD_DO_SET_MODE for a named mode."""
    custom = custom_mode_for(autopilot, name)
    flag = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        main, sub = px4_split_custom_mode(custom)
        return flag, float(main), float(sub)
    return flag, float(custom), 0.0


def custom_mode_from_params(autopilot: int, param2: float, param3: float) -> int:
    """Vehicle side: the ``custom_mode`` a DO_SET_MODE asks for."""
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return px4_custom_mode(int(param2), int(param3))
    return int(param2)


def mode_name(autopilot: int, custom_mode: int) -> str:
    """Canonical name of a ``custom_mode`` (``"GUIDED"``, ``"AUTO.MISSION"``), or
    ``"MODE(n)"`` when unknown."""
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        main, sub = px4_split_custom_mode(custom_mode)
        for name, pair in PX4_MODES.items():
            if pair == (main, sub if main in (3, 4) else 0):  # AUTO and POSCTL have sub modes
                return name
        return f"MODE({custom_mode})"
    for name, number in ARDUCOPTER_MODES.items():
        if number == custom_mode:
            return name
    return f"MODE({custom_mode})"


__all__ = [
    "ARDUCOPTER_MODES",
    "PX4_MODES",
    "MAVLinkMessage",
    "custom_mode_for",
    "custom_mode_from_params",
    "enum_name",
    "enum_value",
    "mavlink",
    "message_id",
    "mode_name",
    "mode_names",
    "px4_custom_mode",
    "px4_split_custom_mode",
    "set_mode_params",
]
