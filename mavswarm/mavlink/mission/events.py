"""The events of the MAVLink mission protocol's two roles (frozen dataclasses).

Reference: the MAVLink developer guide, "Mission Protocol"
(https://mavlink.io/en/services/mission.html). Ground-role events
(:class:`~mavswarm.mavlink.mission.client.MissionClient`) end a transfer or report what a
vehicle sent; vehicle-role events (:class:`~mavswarm.mavlink.mission.server.MissionServer`)
tell the vehicle code that its stored list or current item changed.

Field names (the same across the mission, parameter and command events, see
``docs/protocol-core.md``): a ground event names the vehicle it concerns
``target_system``/``target_component`` (also a report the vehicle sent); a vehicle event names
the station whose message caused it ``source``, an
:data:`~mavswarm.mavlink.targeting.Address`.
"""

from __future__ import annotations

from dataclasses import dataclass

from mavswarm.mavlink.errors import MissionFailed, ProtocolTimeout
from mavswarm.mavlink.mission.items import MissionItem
from mavswarm.mavlink.targeting import Address


@dataclass(frozen=True)
class UploadComplete:
    """Ground: the vehicle accepted the uploaded list."""

    target_system: int
    target_component: int
    mission_type: int
    count: int


@dataclass(frozen=True)
class DownloadComplete:
    """Ground: the whole list was downloaded (``items[i].seq == i``)."""

    target_system: int
    target_component: int
    mission_type: int
    items: tuple[MissionItem, ...]


@dataclass(frozen=True)
class ClearComplete:
    """Ground: the vehicle acknowledged MISSION_CLEAR_ALL."""

    target_system: int
    target_component: int
    mission_type: int


@dataclass(frozen=True)
class MissionTransferFailed:
    """Ground: a transfer ended without success. ``error`` is a ``MissionFailed`` (the vehicle's
    MAV_MISSION_RESULT) or a ``ProtocolTimeout`` (retries spent)."""

    target_system: int
    target_component: int
    mission_type: int
    operation: str  # "upload" | "download" | "clear"
    error: MissionFailed | ProtocolTimeout


@dataclass(frozen=True)
class SetCurrentComplete:
    """Ground: the vehicle reported the requested current item in MISSION_CURRENT."""

    target_system: int
    target_component: int
    seq: int


@dataclass(frozen=True)
class SetCurrentFailed:
    """Ground: no MISSION_CURRENT with the requested seq came before the retries ran out."""

    target_system: int
    target_component: int
    seq: int
    error: ProtocolTimeout


@dataclass(frozen=True)
class MissionCurrentReport:
    """Ground: a MISSION_CURRENT was heard from the vehicle ``target_system``."""

    target_system: int
    target_component: int
    seq: int
    total: int
    mission_state: int


@dataclass(frozen=True)
class MissionItemReachedReport:
    """Ground: a MISSION_ITEM_REACHED was heard from the vehicle ``target_system``."""

    target_system: int
    target_component: int
    seq: int


@dataclass(frozen=True)
class MissionReplaced:
    """Vehicle: an upload completed and was accepted; ``items`` is the new stored list."""

    mission_type: int
    items: tuple[MissionItem, ...]
    source: Address


@dataclass(frozen=True)
class MissionCleared:
    """Vehicle: a non-empty stored list was cleared."""

    mission_type: int
    source: Address


@dataclass(frozen=True)
class UploadRefused:
    """Vehicle: an upload ended without replacing the list (``result`` is the ACK sent)."""

    mission_type: int
    result: int
    source: Address


@dataclass(frozen=True)
class CurrentChanged:
    """Vehicle: the current mission item changed (MISSION_SET_CURRENT or ``set_current``)."""

    seq: int


MissionEvent = (
    UploadComplete
    | DownloadComplete
    | ClearComplete
    | MissionTransferFailed
    | SetCurrentComplete
    | SetCurrentFailed
    | MissionCurrentReport
    | MissionItemReachedReport
    | MissionReplaced
    | MissionCleared
    | UploadRefused
    | CurrentChanged
)
