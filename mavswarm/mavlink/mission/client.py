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

The transfer states and which input each takes are data, in :mod:`.states`; this module holds
the steps. About 540 lines, one class: each step is a short method next to the ones it calls,
and splitting the class would only scatter the rows of one table.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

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
    MissionConfig,
    MissionItem,
    mission_difference,
    renumber,
)
from mavswarm.mavlink.mission.states import (
    DONE,
    FIRST_STATE,
    TIMEOUT,
    TRANSITIONS,
    Operation,
    Step,
    TransferState,
    check,
    listens_to,
    transition,
)
from mavswarm.mavlink.targeting import (
    ROUTING,
    Address,
    Message,
    for_me,
    source_of,
    targeted,
    targets_answered_by,
)


class MissionBusy(ProtocolError):
    """A mission transfer was started while another one with the same target is running."""

    def __init__(self, target: Address) -> None:
        self.target = target
        super().__init__(f"a mission transfer with {target} is already running")


@dataclass
class _Transfer:
    operation: Operation  # what the caller started (an upload with verify stays an UPLOAD)
    state: TransferState
    target: Address
    mission_type: int
    deadline_s: float
    retries_left: int
    items: list[MissionItem] = field(default_factory=list)
    count: int = -1  # upload: len(items); download: -1 until MISSION_COUNT
    last_sent: int = -1  # upload: last item sent
    max_requested: int = -1  # upload: highest seq the vehicle asked for
    suspect: str = ""  # SUSPECT: the premature ACCEPTED, in words
    verify: bool = False  # upload: download and compare after the vehicle's ACCEPTED
    skip_home: bool = False  # verify: ignore item 0 (ArduPilot's home)
    sent: list[MissionItem] | None = None  # verify: the uploaded items (download phase)


@dataclass
class _SetCurrent:
    target: Address
    seq: int
    deadline_s: float
    retries_left: int


_Step = Callable[["MissionClient", _Transfer, Message, float, list[MissionEvent]], TransferState]


class MissionClient:
    """Ground role: uploads, downloads and clears mission lists on any number of vehicles.

    Also reports MISSION_CURRENT and MISSION_ITEM_REACHED heard from any vehicle as events.
    Each transfer's state is a :class:`~mavswarm.mavlink.mission.states.TransferState`; which
    input is handled how in which state is the table
    :data:`~mavswarm.mavlink.mission.states.TRANSITIONS`, and :meth:`_run` checks every step
    against it.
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
        self._transfers: dict[Address, _Transfer] = {}
        self._set_current: dict[Address, _SetCurrent] = {}
        self._out: list[Message] = []

    # -- starting transfers ------------------------------------------------------------

    def busy(self, target_system: int, target_component: int = 1) -> bool:
        return (target_system, target_component) in self._transfers

    def state(self, target_system: int, target_component: int = 1) -> TransferState | None:
        """The state of the transfer with a target (None when there is none)."""
        tr = self._transfers.get((target_system, target_component))
        return tr.state if tr is not None else None

    def _begin(
        self, operation: Operation, target: Address, mission_type: int, now_s: float
    ) -> _Transfer:
        if target in self._transfers:
            raise MissionBusy(target)
        if mission_type not in MISSION_TYPES and not (
            operation is Operation.CLEAR and mission_type == ALL_TYPES
        ):
            raise InvalidMissionItem(f"unknown mission_type {mission_type}")
        tr = _Transfer(
            operation,
            FIRST_STATE[operation],
            target,
            mission_type,
            now_s + self.config.timeout_s,
            self.config.retries,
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
        numbered = renumber(items, mission_type) if mission_type in MISSION_TYPES else []
        for it in numbered:
            it.check()
        if len(numbered) > 0xFFFF:
            raise InvalidMissionItem(f"{len(numbered)} items do not fit MISSION_COUNT")
        tr = self._begin(Operation.UPLOAD, (target_system, target_component), mission_type, now_s)
        tr.items = numbered
        tr.count = len(numbered)
        tr.verify = verify
        tr.skip_home = skip_home and mission_type == MISSION
        self._send_count(tr)

    def _start_verify(self, tr: _Transfer, now_s: float) -> TransferState:
        """Turn an accepted upload into the download that checks it."""
        tr.sent, tr.items = tr.items, []
        tr.count = -1
        tr.retries_left = self.config.retries
        tr.deadline_s = now_s + self.config.timeout_s
        self._send_request_list(tr)
        return TransferState.REQUESTING_LIST

    def start_download(
        self,
        mission_type: int = MISSION,
        *,
        target_system: int,
        target_component: int = 1,
        now_s: float,
    ) -> None:
        target = (target_system, target_component)
        tr = self._begin(Operation.DOWNLOAD, target, mission_type, now_s)
        self._send_request_list(tr)

    def start_clear(
        self,
        mission_type: int = MISSION,
        *,
        target_system: int,
        target_component: int = 1,
        now_s: float,
    ) -> None:
        tr = self._begin(Operation.CLEAR, (target_system, target_component), mission_type, now_s)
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
        sc = _SetCurrent(target, seq, now_s + self.config.timeout_s, self.config.retries)
        self._set_current[target] = sc
        self._send_set_current(sc)

    def cancel(self, target_system: int, target_component: int = 1) -> None:
        """Abandon the transfer with a target, telling the vehicle (no event is emitted)."""
        tr = self._transfers.pop((target_system, target_component), None)
        if tr is not None and tr.operation is not Operation.CLEAR:
            self._send_ack(tr, mav.MAV_MISSION_OPERATION_CANCELLED)

    # -- sending -----------------------------------------------------------------------

    def _send(self, tr: _Transfer, factory: Callable[..., Message], **fields: Any) -> None:
        """Queue one message of the transfer's exchange (to its target, of its mission type)."""
        self._out.append(targeted(factory, tr.target, mission_type=tr.mission_type, **fields))

    def _send_count(self, tr: _Transfer) -> None:
        self._send(tr, mav.MAVLink_mission_count_message, count=tr.count)

    def _send_request_list(self, tr: _Transfer) -> None:
        self._send(tr, mav.MAVLink_mission_request_list_message)

    def _send_request(self, tr: _Transfer) -> None:
        self._send(tr, mav.MAVLink_mission_request_int_message, seq=len(tr.items))

    def _send_clear(self, tr: _Transfer) -> None:
        self._send(tr, mav.MAVLink_mission_clear_all_message)

    def _send_ack(self, tr: _Transfer, result: int) -> None:
        self._send(tr, mav.MAVLink_mission_ack_message, type=result)

    def _send_item(self, tr: _Transfer, seq: int) -> None:
        tr.last_sent = seq
        self._out.append(tr.items[seq].to_message(*tr.target))

    def _send_set_current(self, sc: _SetCurrent) -> None:
        self._out.append(targeted(mav.MAVLink_mission_set_current_message, sc.target, seq=sc.seq))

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
                self._run(tr, TIMEOUT, None, now_s, events)
        for sc in list(self._set_current.values()):
            if sc.deadline_s <= now_s:
                if sc.retries_left > 0:
                    sc.retries_left -= 1
                    sc.deadline_s = now_s + self.config.timeout_s
                    self._send_set_current(sc)
                else:
                    del self._set_current[sc.target]
                    error = ProtocolTimeout("mission set current", retries=self.config.retries)
                    events.append(SetCurrentFailed(*sc.target, sc.seq, error))
        return events

    def _transfer_for(self, msg: Message) -> _Transfer | None:
        if not for_me(msg, self, ROUTING):
            return None
        kind = msg.get_type()
        for key in targets_answered_by(source_of(msg)):
            tr = self._transfers.get(key)
            if (
                tr is not None
                and msg.mission_type == tr.mission_type
                and listens_to(tr.state, kind)
            ):
                return tr
        return None

    def handle(self, msg: Message, now_s: float) -> list[MissionEvent]:
        kind = msg.get_type()
        events: list[MissionEvent] = []
        if kind == "MISSION_CURRENT":
            src = source_of(msg)
            events.append(
                MissionCurrentReport(src[0], src[1], msg.seq, msg.total, msg.mission_state)
            )
            for target in targets_answered_by(src):
                sc = self._set_current.get(target)
                if sc is not None and msg.seq == sc.seq:
                    del self._set_current[target]
                    events.append(SetCurrentComplete(target[0], target[1], sc.seq))
            return events
        if kind == "MISSION_ITEM_REACHED":
            src = source_of(msg)
            events.append(MissionItemReachedReport(src[0], src[1], msg.seq))
            return events
        if kind not in _TRANSFER_MESSAGES:
            return events
        tr = self._transfer_for(msg)
        if tr is not None:
            self._run(tr, kind, msg, now_s, events)
        return events

    def _run(
        self,
        tr: _Transfer,
        trigger: str,
        msg: Message | None,
        now_s: float,
        events: list[MissionEvent],
    ) -> None:
        """One row of the table: run its step, check and enter the state it chose."""
        before = tr.state
        step = transition(before, trigger).step
        new = check(before, trigger, self._STEPS[step](self, tr, msg, now_s, events))
        tr.state = new
        if new is DONE:
            self._transfers.pop(tr.target, None)

    # -- steps (one per states.Step; each returns the transfer's next state) -------------

    def _ignore(
        self, tr: _Transfer, msg: Message, now_s: float, events: list[MissionEvent]
    ) -> TransferState:
        return tr.state

    def _resend(
        self, tr: _Transfer, msg: Message, now_s: float, events: list[MissionEvent]
    ) -> TransferState:
        """A deadline passed: retry the last message of the exchange, or give up."""
        state = tr.state
        if tr.retries_left <= 0:
            if state is TransferState.REQUESTING_ITEMS:
                self._send_ack(tr, mav.MAV_MISSION_OPERATION_CANCELLED)
            what = "mission upload (verify)" if tr.sent is not None else f"mission {state.phase}"
            error = ProtocolTimeout(what, retries=self.config.retries)
            events.append(self._failed(tr, error))
            return DONE
        tr.retries_left -= 1
        if state is TransferState.REQUESTING_ITEMS:
            tr.deadline_s = now_s + self.config.item_timeout_s
            self._send_request(tr)
            return state
        tr.deadline_s = now_s + self.config.timeout_s
        if state is TransferState.SENDING_COUNT:
            self._send_count(tr)
        elif state is TransferState.SENDING_ITEMS:  # provoke a re-request
            self._send_item(tr, tr.last_sent)
        elif state is TransferState.SENT_LAST:  # provoke the ACK again if it was lost
            self._send_item(tr, tr.count - 1)
        elif state is TransferState.REQUESTING_LIST:
            self._send_request_list(tr)
        else:
            self._send_clear(tr)
        return state

    def _conflict_on_timeout(
        self, tr: _Transfer, msg: Message, now_s: float, events: list[MissionEvent]
    ) -> TransferState:
        # the vehicle said ACCEPTED before it had our last item, and then nothing: it ended
        # an upload that was not ours
        return self._conflict(tr, tr.suspect, events, cancel=False)

    def _failed(self, tr: _Transfer, error: MissionFailed | ProtocolTimeout) -> MissionEvent:
        return MissionTransferFailed(
            tr.target[0], tr.target[1], tr.mission_type, tr.operation.value, error
        )

    def _conflict(
        self, tr: _Transfer, problem: str, events: list[MissionEvent], *, cancel: bool
    ) -> TransferState:
        """End an upload whose vehicle side does not match ours; ``cancel`` tells the vehicle
        to drop the upload it is running (so it keeps its previous list)."""
        if cancel:
            self._send_ack(tr, mav.MAV_MISSION_OPERATION_CANCELLED)
        events.append(self._failed(tr, MissionConflict(tr.mission_type, problem)))
        return DONE

    def _on_request(
        self, tr: _Transfer, msg: Message, now_s: float, events: list[MissionEvent]
    ) -> TransferState:
        """An item request during our upload. A request beyond our count means the vehicle
        runs an upload that is not ours (another station's, with our ids): fail, and cancel it
        so that the vehicle keeps its previous list. (A request for an earlier item than the
        latest is not a sign: links reorder, and a resent MISSION_COUNT restarts at 0.)"""
        seq = int(msg.seq)
        if seq >= tr.count:
            return self._conflict(
                tr,
                f"the vehicle asked for item {seq} of an upload of {tr.count}",
                events,
                cancel=True,
            )
        tr.max_requested = max(tr.max_requested, seq)
        tr.retries_left = self.config.retries
        tr.deadline_s = now_s + self.config.timeout_s
        self._send_item(tr, seq)
        if tr.state is TransferState.SENT_LAST or seq == tr.count - 1:
            return TransferState.SENT_LAST
        return TransferState.SENDING_ITEMS

    def _on_count(
        self, tr: _Transfer, msg: Message, now_s: float, events: list[MissionEvent]
    ) -> TransferState:
        tr.count = msg.count
        return self._download_next(tr, now_s, events)

    def _on_item(
        self, tr: _Transfer, msg: Message, now_s: float, events: list[MissionEvent]
    ) -> TransferState:
        if not msg.seq == len(tr.items) < tr.count:
            return tr.state  # out of order or a duplicate: the request timer re-asks
        tr.items.append(MissionItem.from_message(msg))
        return self._download_next(tr, now_s, events)

    def _download_next(
        self, tr: _Transfer, now_s: float, events: list[MissionEvent]
    ) -> TransferState:
        if len(tr.items) >= tr.count:
            self._send_ack(tr, ACCEPTED)
            if tr.sent is not None:  # the verify phase of an upload
                problem = mission_difference(tr.sent, tr.items, skip_home=tr.skip_home)
                if problem is None:
                    events.append(
                        UploadComplete(tr.target[0], tr.target[1], tr.mission_type, len(tr.sent))
                    )
                else:
                    error = MissionConflict(tr.mission_type, f"verify: {problem}")
                    events.append(self._failed(tr, error))
                return DONE
            events.append(
                DownloadComplete(tr.target[0], tr.target[1], tr.mission_type, tuple(tr.items))
            )
            return DONE
        tr.retries_left = self.config.retries
        tr.deadline_s = now_s + self.config.item_timeout_s
        self._send_request(tr)
        return TransferState.REQUESTING_ITEMS

    def _ack_failure(
        self, tr: _Transfer, msg: Message, events: list[MissionEvent]
    ) -> TransferState:
        error = MissionFailed(tr.mission_type, msg.type, f"mission {tr.state.phase}")
        events.append(self._failed(tr, error))
        return DONE

    def _on_upload_ack(
        self, tr: _Transfer, msg: Message, now_s: float, events: list[MissionEvent]
    ) -> TransferState:
        if msg.type != ACCEPTED:
            return self._ack_failure(tr, msg, events)
        if tr.state is TransferState.SENT_LAST or (
            tr.state is TransferState.SENDING_COUNT and tr.count == 0
        ):
            if tr.verify:
                return self._start_verify(tr, now_s)
            events.append(UploadComplete(tr.target[0], tr.target[1], tr.mission_type, tr.count))
            return DONE
        if tr.state is TransferState.SENDING_COUNT:
            return tr.state  # a stale ACCEPTED cannot end a transfer early
        # ACCEPTED before our last item was even asked for: a stale ACK (the vehicle goes on
        # asking) or the end of someone else's upload (silence follows)
        tr.suspect = (
            f"the vehicle accepted the upload after asking for items up to "
            f"{tr.max_requested} of our {tr.count}"
        )
        return TransferState.SUSPECT

    def _on_download_ack(
        self, tr: _Transfer, msg: Message, now_s: float, events: list[MissionEvent]
    ) -> TransferState:
        if msg.type == ACCEPTED:
            return tr.state  # a stale ACCEPTED cannot end a transfer early
        return self._ack_failure(tr, msg, events)

    def _on_clear_ack(
        self, tr: _Transfer, msg: Message, now_s: float, events: list[MissionEvent]
    ) -> TransferState:
        if msg.type != ACCEPTED:
            return self._ack_failure(tr, msg, events)
        events.append(ClearComplete(tr.target[0], tr.target[1], tr.mission_type))
        return DONE

    _STEPS: ClassVar[dict[Step, _Step]] = {
        Step.IGNORE: _ignore,
        Step.SEND_ITEM: _on_request,
        Step.UPLOAD_ACK: _on_upload_ack,
        Step.DOWNLOAD_COUNT: _on_count,
        Step.DOWNLOAD_ITEM: _on_item,
        Step.ACK_FAILS: _on_download_ack,
        Step.CLEAR_ACK: _on_clear_ack,
        Step.RESEND: _resend,
        Step.CONFLICT: _conflict_on_timeout,
    }


_TRANSFER_MESSAGES = frozenset(kind for _, kind in TRANSITIONS if kind != TIMEOUT)
