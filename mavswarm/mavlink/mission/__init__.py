"""The MAVLink mission protocol, both roles, as sans-IO state machines.

Reference: the MAVLink developer guide, "Mission Protocol"
(https://mavlink.io/en/services/mission.html), and ArduPilot's ``MissionItemProtocol`` for the
behaviour the guide leaves open (one upload at a time, ``MAV_MISSION_DENIED`` to a second
partner, ``MAV_MISSION_OPERATION_CANCELLED`` when the vehicle gives up).

* Upload (ground -> vehicle): ``MISSION_COUNT`` -> ``MISSION_REQUEST_INT(seq)`` ->
  ``MISSION_ITEM_INT`` ... -> ``MISSION_ACK``. The vehicle drives the item requests (it retries a
  request after ``item_timeout_s``, ``retries`` times, then cancels); the ground retries its
  ``MISSION_COUNT`` (before the first request) or its last item (afterwards, to provoke a lost
  ``MISSION_ACK``) after ``timeout_s`` of silence.
* Download (vehicle -> ground): ``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT`` ->
  ``MISSION_REQUEST_INT(seq)`` -> ``MISSION_ITEM_INT`` ... -> ``MISSION_ACK`` (sent by the ground).
  The ground drives the item requests.
* Clear: ``MISSION_CLEAR_ALL`` -> ``MISSION_ACK``.

Defaults: ``timeout_s = 1.5`` for the transaction steps, ``item_timeout_s = 0.25`` per item,
``retries = 5`` (the guide's recommended values).

The package, by concern (each module's docstring lists the choices it makes where the guide is
silent; they are binding for users):

* :mod:`.items`: :class:`MissionItem`, the coordinate conversion, the mission types and the
  shared :class:`MissionConfig`; :func:`mission_difference`;
* :mod:`.events`: the events both roles return;
* :mod:`.server`: :class:`MissionServer`, the vehicle role;
* :mod:`.client`: :class:`MissionClient`, the ground role;
* :mod:`.states`: the ground role's transfer states (an Enum) and its transition table, as
  data (no IO).

Every public name is re-exported here: ``from mavswarm.mavlink.mission import X`` works for all
of them.
"""

from mavswarm.mavlink.mission.client import MissionBusy, MissionClient
from mavswarm.mavlink.mission.events import (
    ClearComplete,
    CurrentChanged,
    DownloadComplete,
    MissionCleared,
    MissionCurrentReport,
    MissionEvent,
    MissionItemReachedReport,
    MissionReplaced,
    MissionTransferFailed,
    SetCurrentComplete,
    SetCurrentFailed,
    UploadComplete,
    UploadRefused,
)
from mavswarm.mavlink.mission.items import (
    ACCEPTED,
    ALL_TYPES,
    FENCE,
    GLOBAL_FRAMES,
    LOCAL_FRAMES,
    MISSION,
    MISSION_TYPES,
    RALLY,
    InvalidMissionItem,
    MissionConfig,
    MissionItem,
    coordinate_from_int,
    coordinate_to_int,
    mission_difference,
)
from mavswarm.mavlink.mission.server import MissionServer, Validator
from mavswarm.mavlink.targeting import Message

__all__ = [
    "ACCEPTED",
    "ALL_TYPES",
    "FENCE",
    "GLOBAL_FRAMES",
    "LOCAL_FRAMES",
    "MISSION",
    "MISSION_TYPES",
    "RALLY",
    "ClearComplete",
    "CurrentChanged",
    "DownloadComplete",
    "InvalidMissionItem",
    "Message",
    "MissionBusy",
    "MissionCleared",
    "MissionClient",
    "MissionConfig",
    "MissionCurrentReport",
    "MissionEvent",
    "MissionItem",
    "MissionItemReachedReport",
    "MissionReplaced",
    "MissionServer",
    "MissionTransferFailed",
    "SetCurrentComplete",
    "SetCurrentFailed",
    "UploadComplete",
    "UploadRefused",
    "Validator",
    "coordinate_from_int",
    "coordinate_to_int",
    "mission_difference",
]
