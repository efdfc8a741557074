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

Choices this module makes where the guide is silent (documented here, binding for users):

* Items are accepted only in sequence: the vehicle stores the item it asked for and ignores any
  other (out-of-order or duplicated) item; a missing item is re-requested on timeout. So the
  stored list is always contiguous, ``seq == index``.
* The vehicle keeps its previous list until an upload completes and the optional ``validator``
  accepts the whole new list; only then is the list replaced (``MissionReplaced``). A failed,
  cancelled or refused upload leaves the previous list untouched: never a partial mission.
* A new ``MISSION_COUNT`` from the partner of an active upload restarts it (``count == 0``
  clears). A ``MISSION_COUNT`` from any other partner during an upload gets
  ``MAV_MISSION_DENIED``.
* After an upload has finished, a repeated last item from the same partner is answered with the
  same ``MISSION_ACK`` again (the ground resends it when the ACK was lost).
* No download while an upload runs: ``MISSION_REQUEST_LIST`` / ``MISSION_REQUEST(_INT)`` get
  ``MAV_MISSION_DENIED`` (ArduPilot's ``MissionItemProtocol``; also the generic default) or are
  ignored with ``autopilot=MAV_AUTOPILOT_PX4`` (``MavlinkMissionManager``: "already active").
* Ground side, two stations with the same ids (the vehicle cannot tell them apart, both receive
  its requests): a ``MISSION_REQUEST`` for a seq at or beyond our count fails the upload with
  :class:`~mavswarm.mavlink.errors.MissionConflict` and cancels the vehicle's transfer (it keeps
  its previous list); an ``ACCEPTED`` before our last item was asked for, followed by
  ``timeout_s`` without a request, fails it the same way (without a cancel: the vehicle is
  done). Equal-length uploads leave no such trace, so ``start_upload(verify=True)`` downloads
  the list after the ``ACCEPTED`` and reports ``UploadComplete`` only if
  :func:`mission_difference` finds none.
* A ``MISSION_ACK`` with ``MAV_MISSION_ACCEPTED`` is taken as the end of an upload on the ground
  only once the last item has been sent (a stale ACK cannot end a new upload early).
* Legacy ``MISSION_REQUEST`` is answered with ``MISSION_ITEM_INT`` (as the guide asks); a
  legacy float ``MISSION_ITEM`` sent in answer to a request is accepted like the ``_INT`` form
  (older ground stations such as MAVProxy and mavwp still send it; ArduPilot and PX4 take it),
  its x/y converted by :func:`coordinate_to_int` and its frame kept.
* ``MissionCleared`` is emitted when a stored, non-empty list becomes empty (by
  ``MISSION_CLEAR_ALL`` or an upload of zero items); clearing an empty list emits nothing.
* Targeting (:mod:`mavswarm.mavlink.targeting`): the vehicle acts only on mission messages
  whose ``target_system`` is its own id (never the broadcast 0, so that a truncated all-zero
  ``MISSION_COUNT``/``MISSION_CLEAR_ALL`` cannot wipe its mission) and whose
  ``target_component`` is its own or 0, and for ``autopilot=MAV_AUTOPILOT_PX4`` also
  ``MAV_COMP_ID_MISSIONPLANNER`` (190), as PX4's ``CHECK_SYSID_COMPID_MISSION``. The ground
  client takes replies addressed to its ids or broadcast (the routing rule). Pass the ids your
  codec uses.
* ``MissionClient.start_*`` take ``now_s`` (the contract leaves time out of them; a sans-IO
  machine needs it to set its first deadline). One transfer per target (system, component) at a
  time; starting a second one raises ``MissionBusy``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import (
    MissionConflict,
    MissionFailed,
    ProtocolError,
    ProtocolTimeout,
)
from mavswarm.mavlink.targeting import ROUTING, TargetRule, addressed_to, rule_for

Message = Any  # a pymavlink MAVLink_message (the generated classes are untyped)

MISSION: int = mav.MAV_MISSION_TYPE_MISSION
FENCE: int = mav.MAV_MISSION_TYPE_FENCE
RALLY: int = mav.MAV_MISSION_TYPE_RALLY
ALL_TYPES: int = mav.MAV_MISSION_TYPE_ALL
MISSION_TYPES: tuple[int, ...] = (MISSION, FENCE, RALLY)

ACCEPTED: int = mav.MAV_MISSION_ACCEPTED

Validator = Callable[[int, tuple["MissionItem", ...]], int]


class MissionBusy(ProtocolError):
    """A mission transfer was started while another one with the same target is running."""

    def __init__(self, target: tuple[int, int]) -> None:
        self.target = target
        super().__init__(f"a mission transfer with {target} is already running")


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
        return mav.MAVLink_mission_item_int_message(
            target_system=target_system,
            target_component=target_component,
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
GLOBAL_FRAMES = frozenset({
    mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
LOCAL_FRAMES = frozenset({mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_ENU,
                          mav.MAV_FRAME_LOCAL_OFFSET_NED})


def coordinate_to_int(frame: int, value: float) -> int:
    """A float x/y (degrees, metres or a plain parameter) as MISSION_ITEM_INT carries it:
    degE7 in global frames, 1e-4 m in local frames, the integer value otherwise (saturated to
    int32, NaN as 0, so that no peer input can raise)."""
    scale = 1e7 if frame in GLOBAL_FRAMES else 1e4 if frame in LOCAL_FRAMES else 1.0
    v = value * scale
    if math.isnan(v):
        return 0
    return max(-(2**31), min(2**31 - 1, round(v) if math.isfinite(v) else int(math.copysign(
        2**31, v))))


def coordinate_from_int(frame: int, value: int) -> float:
    """Inverse of :func:`coordinate_to_int` (degrees, metres or the parameter value)."""
    scale = 1e7 if frame in GLOBAL_FRAMES else 1e4 if frame in LOCAL_FRAMES else 1.0
    return value / scale


# --------------------------------------------------------------------------------------------
# Events
# --------------------------------------------------------------------------------------------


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
    """Ground: a MISSION_CURRENT was heard from a vehicle."""

    system_id: int
    component_id: int
    seq: int
    total: int
    mission_state: int


@dataclass(frozen=True)
class MissionItemReachedReport:
    """Ground: a MISSION_ITEM_REACHED was heard from a vehicle."""

    system_id: int
    component_id: int
    seq: int


@dataclass(frozen=True)
class MissionReplaced:
    """Vehicle: an upload completed and was accepted; ``items`` is the new stored list."""

    mission_type: int
    items: tuple[MissionItem, ...]
    partner: tuple[int, int]


@dataclass(frozen=True)
class MissionCleared:
    """Vehicle: a non-empty stored list was cleared."""

    mission_type: int
    partner: tuple[int, int]


@dataclass(frozen=True)
class UploadRefused:
    """Vehicle: an upload ended without replacing the list (``result`` is the ACK sent)."""

    mission_type: int
    result: int
    partner: tuple[int, int]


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


def _src(msg: Message) -> tuple[int, int]:
    return int(msg.get_srcSystem()), int(msg.get_srcComponent())


# --------------------------------------------------------------------------------------------
# Vehicle role
# --------------------------------------------------------------------------------------------


@dataclass
class _Upload:
    partner: tuple[int, int]
    mission_type: int
    count: int
    items: list[MissionItem]
    retries_left: int
    deadline_s: float


@dataclass
class _Finished:
    count: int
    result: int


@dataclass
class _Snapshot:
    items: tuple[MissionItem, ...]
    expires_s: float


class MissionServer:
    """Vehicle role: stores one list per mission type and serves uploads, downloads and clears.

    ``validator(mission_type, items) -> MAV_MISSION_RESULT`` is called once an upload (or clear)
    is complete; anything other than ``MAV_MISSION_ACCEPTED`` refuses it and is sent in the ACK.
    ``max_items`` (per type, or one number for all) refuses a too-long ``MISSION_COUNT`` at once
    with ``MAV_MISSION_NO_SPACE``.
    """

    def __init__(
        self,
        *,
        system_id: int = 1,
        component_id: int = 1,
        validator: Validator | None = None,
        max_items: int | Mapping[int, int] | None = None,
        config: MissionConfig | None = None,
        initial: Mapping[int, Sequence[MissionItem]] | None = None,
        autopilot: int | None = None,
        target_rule: TargetRule | None = None,
    ) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.autopilot = autopilot
        self.target_rule = target_rule or rule_for(autopilot, "mission")
        self.validator = validator
        self.max_items = max_items
        self.config = config or MissionConfig()
        self._lists: dict[int, tuple[MissionItem, ...]] = {t: () for t in MISSION_TYPES}
        for mtype, items in (initial or {}).items():
            if mtype not in MISSION_TYPES:
                raise InvalidMissionItem(f"unknown mission_type {mtype}")
            stored = tuple(_renumber(items, mtype))
            for it in stored:
                it.check()
            self._lists[mtype] = stored
        self._current = 0
        self._upload: _Upload | None = None
        self._finished: dict[tuple[tuple[int, int], int], _Finished] = {}
        self._snapshots: dict[tuple[tuple[int, int], int], _Snapshot] = {}
        self._out: list[Message] = []

    # -- queries and vehicle-side helpers ----------------------------------------------------

    def items(self, mission_type: int = MISSION) -> tuple[MissionItem, ...]:
        """The stored list of one mission type (empty for an unknown type)."""
        return self._lists.get(mission_type, ())

    @property
    def current_seq(self) -> int:
        return self._current

    @property
    def upload_active(self) -> bool:
        return self._upload is not None

    def current_message(
        self, mission_state: int = mav.MISSION_STATE_UNKNOWN, mission_mode: int = 0
    ) -> Message:
        """A MISSION_CURRENT describing the current item (``total`` is 0xFFFF with no mission)."""
        total = len(self._lists[MISSION])
        return mav.MAVLink_mission_current_message(
            seq=self._current,
            total=total if total else 0xFFFF,
            mission_state=mission_state,
            mission_mode=mission_mode,
        )

    def set_current(self, seq: int, mission_state: int = mav.MISSION_STATE_UNKNOWN) -> None:
        """Make ``seq`` the current item and queue a MISSION_CURRENT."""
        if not 0 <= seq < max(1, len(self._lists[MISSION])):
            raise InvalidMissionItem(f"current seq {seq} outside the stored mission")
        self._current = seq
        self._out.append(self.current_message(mission_state))

    def item_reached(self, seq: int) -> None:
        """Queue a MISSION_ITEM_REACHED for ``seq``."""
        if not 0 <= seq <= 0xFFFF:
            raise InvalidMissionItem(f"seq {seq} outside uint16")
        self._out.append(mav.MAVLink_mission_item_reached_message(seq=seq))

    # -- machine interface ---------------------------------------------------------------

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_deadline(self) -> float | None:
        times = [s.expires_s for s in self._snapshots.values()]
        if self._upload is not None:
            times.append(self._upload.deadline_s)
        return min(times) if times else None

    def tick(self, now_s: float) -> list[MissionEvent]:
        events: list[MissionEvent] = []
        for key in [k for k, s in self._snapshots.items() if s.expires_s <= now_s]:
            del self._snapshots[key]
        up = self._upload
        if up is not None and up.deadline_s <= now_s:
            if up.retries_left > 0:
                up.retries_left -= 1
                up.deadline_s = now_s + self.config.item_timeout_s
                self._request(up, len(up.items))
            else:
                self._end_upload(up, mav.MAV_MISSION_OPERATION_CANCELLED, events)
        return events

    def handle(self, msg: Message, now_s: float) -> list[MissionEvent]:
        kind = msg.get_type()
        method = self._DISPATCH.get(kind)
        if method is None:
            return []
        if not addressed_to(msg, self.system_id, self.component_id, self.target_rule):
            return []
        events: list[MissionEvent] = []
        method(self, msg, now_s, events)
        return events

    # -- handlers ----------------------------------------------------------------------

    def _ack(self, partner: tuple[int, int], mission_type: int, result: int) -> None:
        self._out.append(
            mav.MAVLink_mission_ack_message(
                target_system=partner[0],
                target_component=partner[1],
                type=result,
                mission_type=mission_type,
            )
        )

    def _request(self, up: _Upload, seq: int) -> None:
        self._out.append(
            mav.MAVLink_mission_request_int_message(
                target_system=up.partner[0],
                target_component=up.partner[1],
                seq=seq,
                mission_type=up.mission_type,
            )
        )

    def _limit(self, mission_type: int) -> int | None:
        if self.max_items is None:
            return None
        if isinstance(self.max_items, int):
            return self.max_items
        return self.max_items.get(mission_type)

    def _on_count(self, msg: Message, now_s: float, events: list[MissionEvent]) -> None:
        partner = _src(msg)
        mtype = msg.mission_type
        count = msg.count
        if mtype not in MISSION_TYPES:
            self._ack(partner, mtype, mav.MAV_MISSION_UNSUPPORTED)
            return
        up = self._upload
        if up is not None and up.partner != partner:
            self._ack(partner, mtype, mav.MAV_MISSION_DENIED)
            return
        self._upload = None  # a new count from the same partner restarts its upload
        self._finished.pop((partner, mtype), None)
        limit = self._limit(mtype)
        if limit is not None and count > limit:
            self._finish_record(partner, mtype, count, mav.MAV_MISSION_NO_SPACE)
            self._ack(partner, mtype, mav.MAV_MISSION_NO_SPACE)
            events.append(UploadRefused(mtype, mav.MAV_MISSION_NO_SPACE, partner))
            return
        new = _Upload(partner, mtype, count, [], self.config.retries, 0.0)
        if count == 0:
            self._end_upload(new, ACCEPTED, events)
            return
        new.deadline_s = now_s + self.config.item_timeout_s
        self._upload = new
        self._request(new, 0)

    def _end_upload(self, up: _Upload, result: int, events: list[MissionEvent]) -> None:
        """Finish an upload: validate and store (result ACCEPTED) or drop, then ACK."""
        self._upload = None
        items = tuple(up.items)
        if result == ACCEPTED and self.validator is not None:
            result = int(self.validator(up.mission_type, items))
        if result == ACCEPTED:
            self._store(up.mission_type, items, up.partner, events)
        else:
            events.append(UploadRefused(up.mission_type, result, up.partner))
        self._finish_record(up.partner, up.mission_type, up.count, result)
        self._ack(up.partner, up.mission_type, result)

    def _finish_record(
        self, partner: tuple[int, int], mission_type: int, count: int, result: int
    ) -> None:
        self._finished[(partner, mission_type)] = _Finished(count, result)
        if len(self._finished) > 64:  # bounded memory against many partners
            self._finished.pop(next(iter(self._finished)))

    def _store(
        self,
        mission_type: int,
        items: tuple[MissionItem, ...],
        partner: tuple[int, int],
        events: list[MissionEvent],
    ) -> None:
        was = self._lists[mission_type]
        self._lists[mission_type] = items
        if mission_type == MISSION:
            self._current = 0
        if items:
            events.append(MissionReplaced(mission_type, items, partner))
        elif was:
            events.append(MissionCleared(mission_type, partner))

    def _on_item_int(self, msg: Message, now_s: float, events: list[MissionEvent]) -> None:
        partner = _src(msg)
        up = self._upload
        if up is not None and up.partner == partner and msg.mission_type == up.mission_type:
            if msg.seq != len(up.items):
                return  # out of order or duplicate: ignored, the request timer re-asks
            up.items.append(MissionItem.from_message(msg))
            if len(up.items) == up.count:
                self._end_upload(up, ACCEPTED, events)
            else:
                up.retries_left = self.config.retries
                up.deadline_s = now_s + self.config.item_timeout_s
                self._request(up, len(up.items))
            return
        done = self._finished.get((partner, msg.mission_type))
        if done is not None and msg.seq == done.count - 1:
            self._ack(partner, msg.mission_type, done.result)  # the ground lost our ACK

    def _on_ack(self, msg: Message, now_s: float, events: list[MissionEvent]) -> None:
        partner = _src(msg)
        self._snapshots.pop((partner, msg.mission_type), None)
        up = self._upload
        if (
            up is not None
            and up.partner == partner
            and msg.mission_type == up.mission_type
            and msg.type != ACCEPTED
        ):
            # the ground cancelled its upload: keep the old list
            self._upload = None
            self._finish_record(partner, up.mission_type, up.count, msg.type)
            events.append(UploadRefused(up.mission_type, msg.type, partner))

    def _busy_uploading(self, partner: tuple[int, int], mtype: int) -> bool:
        """A download request while an upload runs: ArduPilot's MissionItemProtocol answers
        MAV_MISSION_DENIED, PX4's MavlinkMissionManager ignores it ("already active")."""
        if self._upload is None:
            return False
        if self.autopilot != mav.MAV_AUTOPILOT_PX4:
            self._ack(partner, mtype, mav.MAV_MISSION_DENIED)
        return True

    def _on_request_list(self, msg: Message, now_s: float, events: list[MissionEvent]) -> None:
        partner = _src(msg)
        mtype = msg.mission_type
        if mtype not in MISSION_TYPES:
            self._ack(partner, mtype, mav.MAV_MISSION_UNSUPPORTED)
            return
        if self._busy_uploading(partner, mtype):
            return
        items = self._lists[mtype]
        self._snapshots[(partner, mtype)] = _Snapshot(items, now_s + 4 * self.config.timeout_s)
        if len(self._snapshots) > 64:
            self._snapshots.pop(next(iter(self._snapshots)))
        self._out.append(
            mav.MAVLink_mission_count_message(
                target_system=partner[0],
                target_component=partner[1],
                count=len(items),
                mission_type=mtype,
            )
        )

    def _on_request(self, msg: Message, now_s: float, events: list[MissionEvent]) -> None:
        partner = _src(msg)
        mtype = msg.mission_type
        if mtype not in MISSION_TYPES:
            self._ack(partner, mtype, mav.MAV_MISSION_UNSUPPORTED)
            return
        if self._busy_uploading(partner, mtype):
            return
        snap = self._snapshots.get((partner, mtype))
        if snap is not None:
            snap.expires_s = now_s + 4 * self.config.timeout_s
            items = snap.items
        else:
            items = self._lists[mtype]
        if msg.seq >= len(items):
            self._ack(partner, mtype, mav.MAV_MISSION_INVALID_SEQUENCE)
            return
        self._out.append(items[msg.seq].to_message(partner[0], partner[1]))

    def _on_clear_all(self, msg: Message, now_s: float, events: list[MissionEvent]) -> None:
        partner = _src(msg)
        mtype = msg.mission_type
        if mtype not in (*MISSION_TYPES, ALL_TYPES):
            self._ack(partner, mtype, mav.MAV_MISSION_UNSUPPORTED)
            return
        up = self._upload
        if up is not None and up.partner != partner:
            self._ack(partner, mtype, mav.MAV_MISSION_DENIED)
            return
        types = MISSION_TYPES if mtype == ALL_TYPES else (mtype,)
        if self.validator is not None:
            for t in types:
                result = int(self.validator(t, ()))
                if result != ACCEPTED:
                    self._ack(partner, mtype, result)
                    return
        if up is not None and up.mission_type in types:
            self._upload = None
        for t in types:
            self._store(t, (), partner, events)
        self._ack(partner, mtype, ACCEPTED)

    def _on_set_current(self, msg: Message, now_s: float, events: list[MissionEvent]) -> None:
        if msg.seq < len(self._lists[MISSION]) and msg.seq != self._current:
            self._current = msg.seq
            events.append(CurrentChanged(msg.seq))
        self._out.append(self.current_message())

    _DISPATCH: ClassVar[
        dict[str, Callable[[MissionServer, Message, float, list[MissionEvent]], None]]
    ] = {
        "MISSION_COUNT": _on_count,
        "MISSION_ITEM_INT": _on_item_int,
        "MISSION_ITEM": _on_item_int,  # legacy float items: both autopilots still take them
        "MISSION_ACK": _on_ack,
        "MISSION_REQUEST_LIST": _on_request_list,
        "MISSION_REQUEST_INT": _on_request,
        "MISSION_REQUEST": _on_request,
        "MISSION_CLEAR_ALL": _on_clear_all,
        "MISSION_SET_CURRENT": _on_set_current,
    }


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


def _renumber(items: Sequence[MissionItem], mission_type: int) -> list[MissionItem]:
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


# --------------------------------------------------------------------------------------------
# Ground role
# --------------------------------------------------------------------------------------------


@dataclass
class _Transfer:
    operation: str  # upload | download | clear | set_current
    target: tuple[int, int]
    mission_type: int
    deadline_s: float
    retries_left: int
    items: list[MissionItem] = field(default_factory=list)
    count: int = -1  # upload: len(items); download: -1 until MISSION_COUNT
    requested: bool = False  # upload: a request arrived; download: past the count phase
    last_sent: int = -1  # upload: last item sent
    sent_last: bool = False  # upload: the final item has been sent at least once
    seq: int = 0  # set_current
    max_requested: int = -1  # upload: highest seq the vehicle asked for
    suspect: str | None = None  # upload: a premature ACCEPTED waiting to be explained
    verify: bool = False  # upload: download and compare after the vehicle's ACCEPTED
    skip_home: bool = False  # verify: ignore item 0 (ArduPilot's home)
    sent: list[MissionItem] | None = None  # verify: the uploaded items (download phase)


_EXPECTS: dict[str, tuple[str, ...]] = {
    "upload": ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"),
    "download": ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"),
    "clear": ("MISSION_ACK",),
}


class MissionClient:
    """Ground role: uploads, downloads and clears mission lists on any number of vehicles.

    Also reports MISSION_CURRENT and MISSION_ITEM_REACHED heard from any vehicle as events.
    """

    def __init__(
        self,
        *,
        system_id: int = 255,
        component_id: int = 190,
        config: MissionConfig | None = None,
    ) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.config = config or MissionConfig()
        self._transfers: dict[tuple[int, int], _Transfer] = {}
        self._set_current: dict[tuple[int, int], _Transfer] = {}
        self._out: list[Message] = []

    # -- starting transfers ------------------------------------------------------------

    def busy(self, target_system: int, target_component: int = 1) -> bool:
        return (target_system, target_component) in self._transfers

    def _begin(
        self, operation: str, target: tuple[int, int], mission_type: int, now_s: float
    ) -> _Transfer:
        if target in self._transfers:
            raise MissionBusy(target)
        if mission_type not in MISSION_TYPES and not (
            operation == "clear" and mission_type == ALL_TYPES
        ):
            raise InvalidMissionItem(f"unknown mission_type {mission_type}")
        tr = _Transfer(
            operation, target, mission_type, now_s + self.config.timeout_s, self.config.retries
        )
        self._transfers[target] = tr
        return tr

    def start_upload(
        self,
        items: Sequence[MissionItem],
        mission_type: int = MISSION,
        *,
        target_system: int,
        target_component: int = 1,
        now_s: float,
        verify: bool = False,
        skip_home: bool = False,
    ) -> None:
        """Upload ``items`` (renumbered ``seq = index``, ``mission_type`` set). With ``verify``
        the list is downloaded again after the vehicle's ACCEPTED and compared
        (:func:`mission_difference`; ``skip_home`` ignores item 0, which ArduPilot replaces by
        its home position): ``UploadComplete`` only if the vehicle holds what was sent."""
        numbered = _renumber(items, mission_type) if mission_type in MISSION_TYPES else []
        for it in numbered:
            it.check()
        if len(numbered) > 0xFFFF:
            raise InvalidMissionItem(f"{len(numbered)} items do not fit MISSION_COUNT")
        tr = self._begin("upload", (target_system, target_component), mission_type, now_s)
        tr.items = numbered
        tr.count = len(numbered)
        tr.verify = verify
        tr.skip_home = skip_home and mission_type == MISSION
        self._send_count(tr)

    def _start_verify(self, tr: _Transfer, now_s: float) -> None:
        """Turn an accepted upload into the download that checks it."""
        tr.sent, tr.items = tr.items, []
        tr.operation = "download"
        tr.count = -1
        tr.requested = False
        tr.retries_left = self.config.retries
        tr.deadline_s = now_s + self.config.timeout_s
        self._send_request_list(tr)

    def start_download(
        self,
        mission_type: int = MISSION,
        *,
        target_system: int,
        target_component: int = 1,
        now_s: float,
    ) -> None:
        tr = self._begin("download", (target_system, target_component), mission_type, now_s)
        self._send_request_list(tr)

    def start_clear(
        self,
        mission_type: int = MISSION,
        *,
        target_system: int,
        target_component: int = 1,
        now_s: float,
    ) -> None:
        tr = self._begin("clear", (target_system, target_component), mission_type, now_s)
        self._send_clear(tr)

    def start_set_current(
        self, seq: int, *, target_system: int, target_component: int = 1, now_s: float
    ) -> None:
        """Send MISSION_SET_CURRENT until a MISSION_CURRENT with ``seq`` is heard."""
        target = (target_system, target_component)
        if target in self._set_current:
            raise MissionBusy(target)
        if not 0 <= seq <= 0xFFFF:
            raise InvalidMissionItem(f"seq {seq} outside uint16")
        tr = _Transfer(
            "set_current",
            target,
            MISSION,
            now_s + self.config.timeout_s,
            self.config.retries,
            seq=seq,
        )
        self._set_current[target] = tr
        self._send_set_current(tr)

    def cancel(self, target_system: int, target_component: int = 1) -> None:
        """Abandon the transfer with a target, telling the vehicle (no event is emitted)."""
        tr = self._transfers.pop((target_system, target_component), None)
        if tr is not None and tr.operation in ("upload", "download"):
            self._send_ack(tr, mav.MAV_MISSION_OPERATION_CANCELLED)

    # -- sending -----------------------------------------------------------------------

    def _send_count(self, tr: _Transfer) -> None:
        self._out.append(
            mav.MAVLink_mission_count_message(
                target_system=tr.target[0],
                target_component=tr.target[1],
                count=tr.count,
                mission_type=tr.mission_type,
            )
        )

    def _send_request_list(self, tr: _Transfer) -> None:
        self._out.append(
            mav.MAVLink_mission_request_list_message(
                target_system=tr.target[0],
                target_component=tr.target[1],
                mission_type=tr.mission_type,
            )
        )

    def _send_request(self, tr: _Transfer) -> None:
        self._out.append(
            mav.MAVLink_mission_request_int_message(
                target_system=tr.target[0],
                target_component=tr.target[1],
                seq=len(tr.items),
                mission_type=tr.mission_type,
            )
        )

    def _send_clear(self, tr: _Transfer) -> None:
        self._out.append(
            mav.MAVLink_mission_clear_all_message(
                target_system=tr.target[0],
                target_component=tr.target[1],
                mission_type=tr.mission_type,
            )
        )

    def _send_ack(self, tr: _Transfer, result: int) -> None:
        self._out.append(
            mav.MAVLink_mission_ack_message(
                target_system=tr.target[0],
                target_component=tr.target[1],
                type=result,
                mission_type=tr.mission_type,
            )
        )

    def _send_item(self, tr: _Transfer, seq: int) -> None:
        tr.last_sent = seq
        if seq == tr.count - 1:
            tr.sent_last = True
        self._out.append(tr.items[seq].to_message(tr.target[0], tr.target[1]))

    def _send_set_current(self, tr: _Transfer) -> None:
        self._out.append(
            mav.MAVLink_mission_set_current_message(
                target_system=tr.target[0], target_component=tr.target[1], seq=tr.seq
            )
        )

    # -- machine interface ---------------------------------------------------------------

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_deadline(self) -> float | None:
        times = [t.deadline_s for t in self._transfers.values()]
        times += [t.deadline_s for t in self._set_current.values()]
        return min(times) if times else None

    def tick(self, now_s: float) -> list[MissionEvent]:
        events: list[MissionEvent] = []
        for tr in list(self._transfers.values()):
            if tr.deadline_s <= now_s:
                self._retry(tr, now_s, events)
        for tr in list(self._set_current.values()):
            if tr.deadline_s <= now_s:
                if tr.retries_left > 0:
                    tr.retries_left -= 1
                    tr.deadline_s = now_s + self.config.timeout_s
                    self._send_set_current(tr)
                else:
                    del self._set_current[tr.target]
                    error = ProtocolTimeout("mission set current", retries=self.config.retries)
                    events.append(SetCurrentFailed(*tr.target, tr.seq, error))
        return events

    def _retry(self, tr: _Transfer, now_s: float, events: list[MissionEvent]) -> None:
        if tr.operation == "upload" and tr.suspect is not None:
            # the vehicle said ACCEPTED before it had our last item, and then nothing: it ended
            # an upload that was not ours
            self._conflict(tr, tr.suspect, events, cancel=False)
            return
        if tr.retries_left <= 0:
            del self._transfers[tr.target]
            if tr.operation == "download" and tr.requested:
                self._send_ack(tr, mav.MAV_MISSION_OPERATION_CANCELLED)
            what = "mission upload (verify)" if tr.sent is not None else f"mission {tr.operation}"
            error = ProtocolTimeout(what, retries=self.config.retries)
            events.append(self._failed(tr, error))
            return
        tr.retries_left -= 1
        if tr.operation == "upload":
            tr.deadline_s = now_s + self.config.timeout_s
            if tr.last_sent < 0:
                self._send_count(tr)
            else:  # provoke a re-request, or the ACK again if it was lost
                self._send_item(tr, tr.count - 1 if tr.sent_last else tr.last_sent)
        elif tr.operation == "download":
            if tr.requested:
                tr.deadline_s = now_s + self.config.item_timeout_s
                self._send_request(tr)
            else:
                tr.deadline_s = now_s + self.config.timeout_s
                self._send_request_list(tr)
        else:
            tr.deadline_s = now_s + self.config.timeout_s
            self._send_clear(tr)

    def _failed(self, tr: _Transfer, error: MissionFailed | ProtocolTimeout) -> MissionEvent:
        operation = "upload" if tr.sent is not None else tr.operation
        return MissionTransferFailed(tr.target[0], tr.target[1], tr.mission_type, operation, error)

    def _conflict(self, tr: _Transfer, problem: str, events: list[MissionEvent], *,
                  cancel: bool) -> None:
        """End an upload whose vehicle side does not match ours; ``cancel`` tells the vehicle
        to drop the upload it is running (so it keeps its previous list)."""
        del self._transfers[tr.target]
        if cancel:
            self._send_ack(tr, mav.MAV_MISSION_OPERATION_CANCELLED)
        events.append(self._failed(tr, MissionConflict(tr.mission_type, problem)))

    def _transfer_for(self, msg: Message) -> _Transfer | None:
        if not addressed_to(msg, self.system_id, self.component_id, ROUTING):
            return None
        src = _src(msg)
        kind = msg.get_type()
        # a target given with component 0 accepts replies from any component
        for key in (src, (src[0], 0)):
            tr = self._transfers.get(key)
            if (
                tr is not None
                and msg.mission_type == tr.mission_type
                and kind in _EXPECTS[tr.operation]
            ):
                return tr
        return None

    def handle(self, msg: Message, now_s: float) -> list[MissionEvent]:
        kind = msg.get_type()
        events: list[MissionEvent] = []
        if kind == "MISSION_CURRENT":
            src = _src(msg)
            events.append(
                MissionCurrentReport(src[0], src[1], msg.seq, msg.total, msg.mission_state)
            )
            for target in (src, (src[0], 0)):
                tr = self._set_current.get(target)
                if tr is not None and msg.seq == tr.seq:
                    del self._set_current[target]
                    events.append(SetCurrentComplete(target[0], target[1], tr.seq))
            return events
        if kind == "MISSION_ITEM_REACHED":
            src = _src(msg)
            events.append(MissionItemReachedReport(src[0], src[1], msg.seq))
            return events
        if kind not in (
            "MISSION_REQUEST_INT",
            "MISSION_REQUEST",
            "MISSION_ACK",
            "MISSION_COUNT",
            "MISSION_ITEM_INT",
        ):
            return events
        tr = self._transfer_for(msg)
        if tr is None:
            return events
        if kind == "MISSION_ACK":
            self._on_ack(tr, msg, now_s, events)
        elif tr.operation == "upload" and kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._on_request(tr, int(msg.seq), now_s, events)
        elif tr.operation == "download" and kind == "MISSION_COUNT":
            if not tr.requested:
                tr.requested = True
                tr.count = msg.count
                self._download_next(tr, now_s, events)
        elif (
            tr.operation == "download"
            and kind == "MISSION_ITEM_INT"
            and tr.requested
            and msg.seq == len(tr.items) < tr.count
        ):
            tr.items.append(MissionItem.from_message(msg))
            self._download_next(tr, now_s, events)
        return events

    def _on_request(
        self, tr: _Transfer, seq: int, now_s: float, events: list[MissionEvent]
    ) -> None:
        """An item request during our upload. A request beyond our count means the vehicle
        runs an upload that is not ours (another station's, with our ids): fail, and cancel it
        so that the vehicle keeps its previous list. (A request for an earlier item than the
        latest is not a sign: links reorder, and a resent MISSION_COUNT restarts at 0.)"""
        if seq >= tr.count:
            self._conflict(tr, f"the vehicle asked for item {seq} of an upload of {tr.count}",
                           events, cancel=True)
            return
        tr.max_requested = max(tr.max_requested, seq)
        tr.suspect = None
        tr.requested = True
        tr.retries_left = self.config.retries
        tr.deadline_s = now_s + self.config.timeout_s
        self._send_item(tr, seq)

    def _download_next(self, tr: _Transfer, now_s: float, events: list[MissionEvent]) -> None:
        if len(tr.items) >= tr.count:
            del self._transfers[tr.target]
            self._send_ack(tr, ACCEPTED)
            if tr.sent is not None:  # the verify phase of an upload
                problem = mission_difference(tr.sent, tr.items, skip_home=tr.skip_home)
                if problem is None:
                    events.append(UploadComplete(tr.target[0], tr.target[1], tr.mission_type,
                                                 len(tr.sent)))
                else:
                    error = MissionConflict(tr.mission_type, f"verify: {problem}")
                    events.append(self._failed(tr, error))
                return
            events.append(
                DownloadComplete(tr.target[0], tr.target[1], tr.mission_type, tuple(tr.items))
            )
            return
        tr.retries_left = self.config.retries
        tr.deadline_s = now_s + self.config.item_timeout_s
        self._send_request(tr)

    def _on_ack(
        self, tr: _Transfer, msg: Message, now_s: float, events: list[MissionEvent]
    ) -> None:
        result = msg.type
        if result == ACCEPTED:
            if tr.operation == "upload" and (tr.count == 0 or tr.sent_last):
                if tr.verify:
                    self._start_verify(tr, now_s)
                    return
                del self._transfers[tr.target]
                events.append(UploadComplete(tr.target[0], tr.target[1], tr.mission_type, tr.count))
            elif tr.operation == "upload" and tr.requested:
                # ACCEPTED before our last item was even asked for: a stale ACK (the vehicle
                # goes on asking) or the end of someone else's upload (silence follows)
                tr.suspect = (f"the vehicle accepted the upload after asking for items up to "
                              f"{tr.max_requested} of our {tr.count}")
            elif tr.operation == "clear":
                del self._transfers[tr.target]
                events.append(ClearComplete(tr.target[0], tr.target[1], tr.mission_type))
            return  # a stale ACCEPTED cannot end a transfer early
        del self._transfers[tr.target]
        events.append(
            self._failed(tr, MissionFailed(tr.mission_type, result, f"mission {tr.operation}"))
        )
