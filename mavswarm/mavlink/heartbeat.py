"""HEARTBEAT emission (the MAVLink "Heartbeat/Connection Protocol").

Reference: https://mavlink.io/en/services/heartbeat.html. Every MAVLink component sends HEARTBEAT
at a regular rate (1 Hz by default); peers use it to discover the component and to detect a lost
link. A ground station sends ``MAV_TYPE_GCS`` / ``MAV_AUTOPILOT_INVALID``; a vehicle sends its
frame type, autopilot, ``base_mode`` (armed flag, custom-mode flag), ``custom_mode`` and
``system_status``.

Sans-IO: :meth:`HeartbeatEmitter.tick` queues a HEARTBEAT whenever one is due;
:meth:`HeartbeatEmitter.drain` hands the queued messages out. The caller encodes them with
whatever source ids it speaks for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavswarm.mavlink.dialect import mavlink as mav


@dataclass(frozen=True)
class HeartbeatConfig:
    mav_type: int = mav.MAV_TYPE_GCS
    autopilot: int = mav.MAV_AUTOPILOT_INVALID
    interval_s: float = 1.0

    def __post_init__(self) -> None:
        if not self.interval_s > 0:
            raise ValueError(f"interval_s must be > 0, got {self.interval_s}")


GCS_HEARTBEAT = HeartbeatConfig()


class HeartbeatEmitter:
    """Emit HEARTBEAT every ``interval_s``; the first one on the first ``tick``.

    The vehicle-side state (``base_mode``, ``custom_mode``, ``system_status``) is set with
    :meth:`set_state`; ``send_now`` queues an extra HEARTBEAT at once (e.g. after a mode change,
    as autopilots do) and restarts the period.
    """

    def __init__(
        self,
        config: HeartbeatConfig = GCS_HEARTBEAT,
        *,
        base_mode: int = 0,
        custom_mode: int = 0,
        system_status: int = mav.MAV_STATE_ACTIVE,
    ) -> None:
        self.config = config
        self.base_mode = base_mode
        self.custom_mode = custom_mode
        self.system_status = system_status
        self._next_s: float | None = None
        self._out: list[mav.MAVLink_message] = []

    def set_state(
        self,
        *,
        base_mode: int | None = None,
        custom_mode: int | None = None,
        system_status: int | None = None,
    ) -> None:
        if base_mode is not None:
            self.base_mode = base_mode
        if custom_mode is not None:
            self.custom_mode = custom_mode
        if system_status is not None:
            self.system_status = system_status

    def message(self) -> mav.MAVLink_heartbeat_message:
        c = self.config
        return mav.MAVLink_heartbeat_message(
            c.mav_type, c.autopilot, self.base_mode, self.custom_mode, self.system_status, 3
        )

    def handle(self, msg: mav.MAVLink_message, now_s: float) -> list[object]:
        """Heartbeats do not react to input (interface uniformity)."""
        return []

    def tick(self, now_s: float) -> list[object]:
        if self._next_s is None or now_s >= self._next_s:
            self._out.append(self.message())
            interval = self.config.interval_s
            # keep the phase; after a long stall restart from now instead of bursting
            if self._next_s is None or now_s - self._next_s >= interval:
                self._next_s = now_s + interval
            else:
                self._next_s += interval
        return []

    def send_now(self, now_s: float) -> None:
        self._out.append(self.message())
        self._next_s = now_s + self.config.interval_s

    def next_deadline(self) -> float | None:
        """When the next HEARTBEAT is due (``-inf`` before the first: due now)."""
        return -math.inf if self._next_s is None else self._next_s

    def drain(self) -> list[mav.MAVLink_message]:
        out, self._out = self._out, []
        return out
