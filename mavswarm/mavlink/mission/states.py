"""The ground role's transfer states and transitions, as data (no IO, no time, no messages built).

Reference: the MAVLink developer guide, "Mission Protocol"
(https://mavlink.io/en/services/mission.html), its upload, download and clear sequence
diagrams; the shape follows h11's ``_state.py``: named states, and one table saying which input
is handled how in which state and which states it may lead to.

A transfer has an :class:`Operation` (what the caller started; it names the events and never
changes) and a :class:`TransferState` (where the exchange stands). An upload with ``verify``
moves on to the download states after the vehicle's ``ACCEPTED`` and stays an ``UPLOAD``.

:data:`TRANSITIONS` maps ``(state, input)`` to a :class:`Transition`: the :class:`Step` the
client runs and the states that step may leave the transfer in (:data:`DONE`: it ended, with
an event). The inputs are the message type names the transfer listens to and :data:`TIMEOUT`
(its deadline passed). A message type without a row in the transfer's state is not for that
transfer (the client then tries its other candidate, see :func:`listens_to`); a row whose step
is ``IGNORE`` takes the message and does nothing (e.g. a repeated ``MISSION_COUNT``).

::

    upload:   SENDING_COUNT --REQUEST--> SENDING_ITEMS --REQUEST(last)--> SENT_LAST --ACK--> DONE
              SENDING_ITEMS --ACK(ACCEPTED, early)--> SUSPECT --TIMEOUT--> DONE (conflict)
              SUSPECT --REQUEST--> SENDING_ITEMS / SENT_LAST
              SENT_LAST --ACK(ACCEPTED), verify--> REQUESTING_LIST (the download that checks it)
    download: REQUESTING_LIST --COUNT--> REQUESTING_ITEMS --ITEM(last)--> DONE
    clear:    CLEARING --ACK--> DONE

Every state: a non-``ACCEPTED`` ``MISSION_ACK`` ends the transfer (``MissionFailed``), and the
last ``TIMEOUT`` with no retries left ends it (``ProtocolTimeout``).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Operation(enum.Enum):
    """What the caller started; the value is the ``operation`` of the events."""

    UPLOAD = "upload"
    DOWNLOAD = "download"
    CLEAR = "clear"


class TransferState(enum.Enum):
    """Where a ground-side transfer stands."""

    SENDING_COUNT = "sending count"  # upload: MISSION_COUNT sent, no item request yet
    SENDING_ITEMS = "sending items"  # upload: answering requests, the last item not sent yet
    SUSPECT = "suspect"  # upload: ACCEPTED before our last item was asked for; a request or
    #                      silence (a conflict: the vehicle ended someone else's upload) decides
    SENT_LAST = "sent last"  # upload: the last item went out at least once; waiting for the ACK
    REQUESTING_LIST = "requesting list"  # download: MISSION_REQUEST_LIST sent, no count yet
    REQUESTING_ITEMS = "requesting items"  # download: asking for the items one by one
    CLEARING = "clearing"  # clear: MISSION_CLEAR_ALL sent, waiting for the ACK
    DONE = "done"  # ended (an event was emitted); the client forgets the transfer

    @property
    def phase(self) -> str:
        """The exchange on the wire: ``"upload"``, ``"download"`` or ``"clear"``."""
        return _PHASE[self]


_PHASE = {
    TransferState.SENDING_COUNT: "upload",
    TransferState.SENDING_ITEMS: "upload",
    TransferState.SUSPECT: "upload",
    TransferState.SENT_LAST: "upload",
    TransferState.REQUESTING_LIST: "download",
    TransferState.REQUESTING_ITEMS: "download",
    TransferState.CLEARING: "clear",
    TransferState.DONE: "done",
}

DONE = TransferState.DONE

FIRST_STATE: dict[Operation, TransferState] = {
    Operation.UPLOAD: TransferState.SENDING_COUNT,
    Operation.DOWNLOAD: TransferState.REQUESTING_LIST,
    Operation.CLEAR: TransferState.CLEARING,
}


class Step(enum.Enum):
    """What the client does with an input (each names one handler of the client)."""

    IGNORE = "ignore"
    SEND_ITEM = "send the requested item"
    UPLOAD_ACK = "end the upload on ACK (or suspect an early ACCEPTED)"
    DOWNLOAD_COUNT = "take the count, request the first item"
    DOWNLOAD_ITEM = "store the item, request the next or finish"
    ACK_FAILS = "a non-ACCEPTED ACK fails the transfer (an ACCEPTED is stale)"
    CLEAR_ACK = "end the clear on ACK"
    RESEND = "retry the last message, or time out"
    CONFLICT = "end the upload as a conflict (the early ACCEPTED was not ours)"


TIMEOUT = "TIMEOUT"  # the pseudo-input of a passed deadline

REQUESTS = ("MISSION_REQUEST_INT", "MISSION_REQUEST")


@dataclass(frozen=True)
class Transition:
    step: Step
    next_states: frozenset[TransferState]


def _t(step: Step, *next_states: TransferState) -> Transition:
    return Transition(step, frozenset(next_states))


S = TransferState
_UPLOAD_STATES = (S.SENDING_COUNT, S.SENDING_ITEMS, S.SUSPECT, S.SENT_LAST)
# a request: the item goes out (SENT_LAST once the last one did), or the request is beyond our
# count and the upload ends as a conflict
_ON_REQUEST = {
    S.SENDING_COUNT: _t(Step.SEND_ITEM, S.SENDING_ITEMS, S.SENT_LAST, DONE),
    S.SENDING_ITEMS: _t(Step.SEND_ITEM, S.SENDING_ITEMS, S.SENT_LAST, DONE),
    S.SUSPECT: _t(Step.SEND_ITEM, S.SENDING_ITEMS, S.SENT_LAST, DONE),
    S.SENT_LAST: _t(Step.SEND_ITEM, S.SENT_LAST, DONE),
}
_ON_UPLOAD_ACK = {
    # ACCEPTED ends an upload of 0 items (or starts its verify); any other ACCEPTED is stale
    S.SENDING_COUNT: _t(Step.UPLOAD_ACK, S.SENDING_COUNT, S.REQUESTING_LIST, DONE),
    S.SENDING_ITEMS: _t(Step.UPLOAD_ACK, S.SUSPECT, DONE),
    S.SUSPECT: _t(Step.UPLOAD_ACK, S.SUSPECT, DONE),
    S.SENT_LAST: _t(Step.UPLOAD_ACK, S.REQUESTING_LIST, DONE),
}
_ON_UPLOAD_TIMEOUT = {
    S.SENDING_COUNT: _t(Step.RESEND, S.SENDING_COUNT, DONE),  # the count again
    S.SENDING_ITEMS: _t(Step.RESEND, S.SENDING_ITEMS, DONE),  # the last item sent again
    S.SUSPECT: _t(Step.CONFLICT, DONE),
    S.SENT_LAST: _t(Step.RESEND, S.SENT_LAST, DONE),  # the last item: provokes the lost ACK
}

TRANSITIONS: dict[tuple[TransferState, str], Transition] = {
    **{(s, kind): _ON_REQUEST[s] for s in _UPLOAD_STATES for kind in REQUESTS},
    **{(s, "MISSION_ACK"): _ON_UPLOAD_ACK[s] for s in _UPLOAD_STATES},
    **{(s, TIMEOUT): _ON_UPLOAD_TIMEOUT[s] for s in _UPLOAD_STATES},
    (S.REQUESTING_LIST, "MISSION_COUNT"): _t(Step.DOWNLOAD_COUNT, S.REQUESTING_ITEMS, DONE),
    (S.REQUESTING_LIST, "MISSION_ITEM_INT"): _t(Step.IGNORE, S.REQUESTING_LIST),
    (S.REQUESTING_LIST, "MISSION_ACK"): _t(Step.ACK_FAILS, S.REQUESTING_LIST, DONE),
    (S.REQUESTING_LIST, TIMEOUT): _t(Step.RESEND, S.REQUESTING_LIST, DONE),
    (S.REQUESTING_ITEMS, "MISSION_COUNT"): _t(Step.IGNORE, S.REQUESTING_ITEMS),
    (S.REQUESTING_ITEMS, "MISSION_ITEM_INT"): _t(Step.DOWNLOAD_ITEM, S.REQUESTING_ITEMS, DONE),
    (S.REQUESTING_ITEMS, "MISSION_ACK"): _t(Step.ACK_FAILS, S.REQUESTING_ITEMS, DONE),
    (S.REQUESTING_ITEMS, TIMEOUT): _t(Step.RESEND, S.REQUESTING_ITEMS, DONE),
    (S.CLEARING, "MISSION_ACK"): _t(Step.CLEAR_ACK, DONE),
    (S.CLEARING, TIMEOUT): _t(Step.RESEND, S.CLEARING, DONE),
}
del S


def listens_to(state: TransferState, kind: str) -> bool:
    """Whether a transfer in ``state`` takes a message of type ``kind``."""
    return (state, kind) in TRANSITIONS


def transition(state: TransferState, trigger: str) -> Transition:
    """The row for ``(state, trigger)``; ``KeyError`` if the state does not take it."""
    return TRANSITIONS[(state, trigger)]


class BadTransition(AssertionError):
    """A step left a transfer in a state its row does not list (a bug in the client)."""


def check(state: TransferState, trigger: str, new: TransferState) -> TransferState:
    """``new`` if the row for ``(state, trigger)`` allows it, else :class:`BadTransition`."""
    if new not in TRANSITIONS[(state, trigger)].next_states:
        raise BadTransition(f"{state.name} --{trigger}--> {new.name} is not in the table")
    return new


__all__ = [
    "DONE",
    "FIRST_STATE",
    "TIMEOUT",
    "TRANSITIONS",
    "BadTransition",
    "Operation",
    "Step",
    "TransferState",
    "Transition",
    "check",
    "listens_to",
    "transition",
]
