"""The ground role of the MAVLink mission protocol as a sans-IO state machine.

Reference: the MAVLink developer guide, "Mission Protocol"
(https://mavlink.io/en/services/mission.html): upload, download, clear and set-current as the guide
describes them; the ground drives a download's item requests and retries its ``MISSION_COUNT``
or last item during an upload.

Choices this module makes where the guide is silent (binding for users):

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
* ``MissionClient.start_*`` take ``now_s`` (the contract leaves time out of them; a sans-IO
  machine needs it to set its first deadline). One transfer per target (system, component) at a
  time; starting a second one raises ``MissionBusy``.
* Replies are taken when addressed to the client's ids or broadcast (the routing rule of
  :mod:`mavswarm.mavlink.targeting`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import (
    MissionConflict,
    MissionFailed,
    ProtocolError,
    ProtocolTimeout,
)
from mavswarm.mavlink.mission.events import (
    ClearComplete,
    DownloadComplete,
    MissionCurrentReport,
    MissionEvent,
    MissionItemReachedReport,
    MissionTransferFailed,
    SetCurrentComplete,
    SetCurrentFailed,
    UploadComplete,
)
from mavswarm.mavlink.mission.items import (
    ACCEPTED,
    ALL_TYPES,
    MISSION,
    MISSION_TYPES,
    InvalidMissionItem,
    Message,
    MissionConfig,
    MissionItem,
    _renumber,
    _src,
    mission_difference,
)
from mavswarm.mavlink.targeting import ROUTING, addressed_to


class MissionBusy(ProtocolError):
    """A mission transfer was started while another one with the same target is running."""

    def __init__(self, target: tuple[int, int]) -> None:
        self.target = target
        super().__init__(f"a mission transfer with {target} is already running")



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
