"""The vehicle role of the MAVLink mission protocol as a sans-IO state machine.

Reference: the MAVLink developer guide, "Mission Protocol"
(https://mavlink.io/en/services/mission.html), and ArduPilot's ``MissionItemProtocol`` for the
behaviour the guide leaves open (one upload at a time, ``MAV_MISSION_DENIED`` to a second
partner, ``MAV_MISSION_OPERATION_CANCELLED`` when the vehicle gives up).

Choices this module makes where the guide is silent (binding for users):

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
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import ClassVar

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission.events import (
    CurrentChanged,
    MissionCleared,
    MissionEvent,
    MissionReplaced,
    UploadRefused,
)
from mavswarm.mavlink.mission.items import (
    ACCEPTED,
    ALL_TYPES,
    MISSION,
    MISSION_TYPES,
    InvalidMissionItem,
    MissionConfig,
    MissionItem,
    renumber,
)
from mavswarm.mavlink.targeting import (
    Address,
    Message,
    TargetRule,
    for_me,
    rule_for,
    source_of,
    targeted,
)

Validator = Callable[[int, tuple["MissionItem", ...]], int]


@dataclass
class _Upload:
    partner: Address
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
            stored = tuple(renumber(items, mtype))
            for it in stored:
                it.check()
            self._lists[mtype] = stored
        self._current = 0
        self._upload: _Upload | None = None
        self._finished: dict[tuple[Address, int], _Finished] = {}
        self._snapshots: dict[tuple[Address, int], _Snapshot] = {}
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
        if not for_me(msg, self, self.target_rule):
            return []
        events: list[MissionEvent] = []
        method(self, msg, now_s, events)
        return events

    # -- handlers ----------------------------------------------------------------------

    def _ack(self, partner: Address, mission_type: int, result: int) -> None:
        self._out.append(
            targeted(
                mav.MAVLink_mission_ack_message, partner, type=result, mission_type=mission_type
            )
        )

    def _request(self, up: _Upload, seq: int) -> None:
        self._out.append(
            targeted(
                mav.MAVLink_mission_request_int_message,
                up.partner,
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
        partner = source_of(msg)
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

    def _finish_record(self, partner: Address, mission_type: int, count: int, result: int) -> None:
        self._finished[(partner, mission_type)] = _Finished(count, result)
        if len(self._finished) > 64:  # bounded memory against many partners
            self._finished.pop(next(iter(self._finished)))

    def _store(
        self,
        mission_type: int,
        items: tuple[MissionItem, ...],
        partner: Address,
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
        partner = source_of(msg)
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
        partner = source_of(msg)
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

    def _busy_uploading(self, partner: Address, mtype: int) -> bool:
        """A download request while an upload runs: ArduPilot's MissionItemProtocol answers
        MAV_MISSION_DENIED, PX4's MavlinkMissionManager ignores it ("already active")."""
        if self._upload is None:
            return False
        if self.autopilot != mav.MAV_AUTOPILOT_PX4:
            self._ack(partner, mtype, mav.MAV_MISSION_DENIED)
        return True

    def _on_request_list(self, msg: Message, now_s: float, events: list[MissionEvent]) -> None:
        partner = source_of(msg)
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
            targeted(
                mav.MAVLink_mission_count_message, partner, count=len(items), mission_type=mtype
            )
        )

    def _on_request(self, msg: Message, now_s: float, events: list[MissionEvent]) -> None:
        partner = source_of(msg)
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
        self._out.append(items[msg.seq].to_message(*partner))

    def _on_clear_all(self, msg: Message, now_s: float, events: list[MissionEvent]) -> None:
        partner = source_of(msg)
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
