"""Is this message for me? The one addressing check every machine of the core uses.

A message with ``target_system``/``target_component`` fields is acted on only when its target
names this component. What "names" means differs between the autopilots and their
microservices; each rule below is the autopilot's own:

* **MAVLink routing** (the developer guide, https://mavlink.io/en/guide/routing.html, and
  ArduPilot's ``MAVLink_routing::check_and_forward``): processed locally when
  ``target_system`` is the own id or 0 (broadcast) and ``target_component`` the own id or 0.
  ArduPilot's command (``GCS_MAVLINK::handle_command_*``) and parameter (``GCS_Param.cpp``)
  handlers check nothing further, so ArduPilot acts on a broadcast COMMAND_LONG/INT,
  PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET; :data:`ROUTING` keeps that.
* **PX4 missions** (``mavlink_mission.cpp``, ``CHECK_SYSID_COMPID_MISSION``): every mission
  message needs ``target_system`` equal to the own id, and ``target_component`` the own id,
  ``MAV_COMP_ID_MISSIONPLANNER`` (190) or ``MAV_COMP_ID_ALL`` (0): :data:`PX4_MISSION`.
* **PX4 parameters** (``mavlink_parameters.cpp``): PARAM_REQUEST_LIST, PARAM_REQUEST_READ and
  PARAM_SET need ``target_system`` equal to the own id and ``target_component`` the own id or
  0: :data:`EXACT_SYSTEM`.
* **PX4 commands** (``MavlinkReceiver::evaluate_target_ok``): as PX4's parameters, except
  ``MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES`` and ``MAV_CMD_REQUEST_PROTOCOL_VERSION``, which
  are also taken with ``target_system`` 0 and any component (:data:`PX4_BROADCAST_COMMANDS`).

One deliberate deviation: **ArduPilot missions**. ``MissionItemProtocol`` has no target check
of its own, so a real ArduPilot acts on a broadcast ``MISSION_COUNT``/``MISSION_CLEAR_ALL``
(target 0/0): one truncated 12-byte frame, whose all-zero payload reads as "upload 0 items to
everyone", wipes its mission. The core requires ``target_system`` to be the own id for mission
messages on every autopilot (:data:`EXACT_SYSTEM`, as PX4 does and as ArduPilot's older
``mavlink_check_target`` did); every ground station (QGroundControl, Mission Planner,
MAVProxy, MAVSDK, this package) names the vehicle in its mission messages, so none is refused.

Messages without target fields (HEARTBEAT, telemetry) are for everyone.

The module also holds what every machine shares about addresses: the :data:`Message` alias,
:data:`Address` (a ``(system id, component id)`` pair), :func:`source_of` (who sent a message),
:func:`for_me` (the check above, for a machine with ``system_id``/``component_id``),
:func:`targets_answered_by` (which of our requests a reply may answer) and :func:`targeted`
(build a message addressed to someone).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from mavswarm.mavlink.dialect import mavlink as mav

Message = Any  # a pymavlink MAVLink_message (the generated classes are untyped)
Address = tuple[int, int]  # (system id, component id) of a MAVLink component
Service = Literal["mission", "param", "command"]


def source_of(msg: Message) -> Address:
    """The ``(system id, component id)`` that sent ``msg`` (from its header)."""
    return int(msg.get_srcSystem()), int(msg.get_srcComponent())


def targets_answered_by(source: Address) -> tuple[Address, Address]:
    """The targets whose requests a reply from ``source`` may answer: ``source`` itself, and
    its system with component 0 (a request sent to component 0 takes a reply from any
    component of that system). Ground roles look their transfers up by these, in this order."""
    return source, (source[0], 0)


@dataclass(frozen=True)
class TargetRule:
    """Which ``(target_system, target_component)`` pairs a component takes as its own.

    ``broadcast_system``: ``target_system == 0`` is accepted. ``components``: the accepted
    ``target_component`` values besides the component's own id (``any_component``: all).
    """

    broadcast_system: bool
    components: frozenset[int]
    any_component: bool = False

    def accepts(
        self, target_system: int, target_component: int | None, system_id: int, component_id: int
    ) -> bool:
        if target_system != system_id and not (self.broadcast_system and target_system == 0):
            return False
        if target_component is None or self.any_component:
            return True
        return target_component == component_id or target_component in self.components


ROUTING = TargetRule(broadcast_system=True, components=frozenset({mav.MAV_COMP_ID_ALL}))
EXACT_SYSTEM = TargetRule(broadcast_system=False, components=frozenset({mav.MAV_COMP_ID_ALL}))
PX4_MISSION = TargetRule(
    broadcast_system=False,
    components=frozenset({mav.MAV_COMP_ID_ALL, mav.MAV_COMP_ID_MISSIONPLANNER}),
)
BROADCAST_ANY_COMPONENT = TargetRule(
    broadcast_system=True, components=frozenset(), any_component=True
)
PX4_BROADCAST_COMMANDS: frozenset[int] = frozenset(
    {
        mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        mav.MAV_CMD_REQUEST_PROTOCOL_VERSION,
    }
)


def rule_for(autopilot: int | None, service: Service, command: int | None = None) -> TargetRule:
    """The vehicle-side rule of ``autopilot`` (a MAV_AUTOPILOT; None: a generic vehicle, which
    follows the routing rule except for missions) for one microservice; for ``"command"`` the
    command id matters on PX4."""
    if service == "mission":
        return PX4_MISSION if autopilot == mav.MAV_AUTOPILOT_PX4 else EXACT_SYSTEM
    if autopilot != mav.MAV_AUTOPILOT_PX4:
        return ROUTING
    if service == "command" and command in PX4_BROADCAST_COMMANDS:
        return BROADCAST_ANY_COMPONENT
    return EXACT_SYSTEM


def addressed_to(msg: Any, system_id: int, component_id: int, rule: TargetRule = ROUTING) -> bool:
    """Whether ``msg`` is for the component ``(system_id, component_id)`` under ``rule``
    (always true for a message without a ``target_system`` field)."""
    target_system = getattr(msg, "target_system", None)
    if target_system is None:
        return True
    return rule.accepts(
        int(target_system), getattr(msg, "target_component", None), system_id, component_id
    )


class Addressed(Protocol):
    """A machine with its own ids (every machine of the core)."""

    system_id: int
    component_id: int


def for_me(msg: Message, me: Addressed, rule: TargetRule = ROUTING) -> bool:
    """Whether ``msg`` is for the machine ``me`` under ``rule``: :func:`addressed_to` with the
    machine's own ids (the check every machine makes before it acts on a message)."""
    return addressed_to(msg, me.system_id, me.component_id, rule)


def targeted(factory: Callable[..., Message], target: Address, **fields: Any) -> Message:
    """The message ``factory`` (a pymavlink message class) builds with ``fields``, addressed to
    ``target`` = ``(target_system, target_component)``: the one way the machines build a
    targeted message."""
    return factory(target_system=target[0], target_component=target[1], **fields)


__all__ = [
    "BROADCAST_ANY_COMPONENT",
    "EXACT_SYSTEM",
    "PX4_BROADCAST_COMMANDS",
    "PX4_MISSION",
    "ROUTING",
    "Address",
    "Addressed",
    "Message",
    "Service",
    "TargetRule",
    "addressed_to",
    "for_me",
    "rule_for",
    "source_of",
    "targeted",
    "targets_answered_by",
]
