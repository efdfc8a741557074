"""A vehicle's logs as its autopilot's file system holds them, for the LOG_* protocol
(:class:`mavswarm.mavlink.logs.LogServer` serves a :class:`VehicleLogStore`) and for a MAVLink
FTP server (``entries()`` with the autopilot's paths, ``content(log_id)``).

Naming and numbering per autopilot:

* PX4 (``logger``, ``SDLOG_DIRS_MAX``; ``MavlinkLogHandler``): a ULog per flight under
  ``/fs/microsd/log/<YYYY-MM-DD>/<HH_MM_SS>.ulg`` (UTC of the log's start), log ids 0, 1, ...
  oldest first.
* ArduPilot (``AP_Logger_File``): ``/APM/LOGS/00000001.BIN``, ... (the vehicle's log number),
  log ids 1, 2, ... oldest first (``AP_Logger_MAVLinkLogTransfer``: id 1 is the oldest log).

A log is encoded when it is listed or read (:mod:`sim.logs.ulog`, :mod:`sim.logs.dataflash`);
the size of every log and the bytes of the last one encoded are kept until that log changes,
so the size a listing reports is the size a download of the same state gets (a closed log never
changes); the log being written is readable as it is so far.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sim.logs.dataflash import encode as encode_dataflash
from sim.logs.flight import Flight
from sim.logs.recorder import COL, FlightLog, FlightRecorder
from sim.logs.ulog import encode as encode_ulog

if TYPE_CHECKING:
    from sim.gps import GeoFrame
    from sim.vehicle import Vehicle


@dataclass(frozen=True)
class LogFile:
    """One log: its LOG_* id, the autopilot's path of the file, UTC start, size."""

    log_id: int
    path: str
    time_utc_s: int
    size_bytes: int


class VehicleLogStore:
    """The logs of one vehicle (index ``index`` of the recorder)."""

    def __init__(
        self, recorder: FlightRecorder, index: int, vehicle: Vehicle, geo: GeoFrame
    ) -> None:
        self.recorder = recorder
        self.index = index
        self.vehicle = vehicle
        self.geo = geo
        self.px4 = vehicle.p.name == "px4"
        self.first_id = 0 if self.px4 else 1
        # sizes of every log as last encoded, the bytes of the last one only (memory)
        self._sizes: dict[int, tuple[tuple[int, int, bool], int]] = {}
        self._last: tuple[int, tuple[int, int, bool], bytes] | None = None

    def _path(self, log: FlightLog) -> str:
        if self.px4:
            t = time.gmtime(log.start_unix_s)
            return time.strftime("/fs/microsd/log/%Y-%m-%d/%H_%M_%S.ulg", t)
        return f"/APM/LOGS/{log.number:08d}.BIN"

    def _encoded(self, log: FlightLog) -> bytes:
        last = self._last
        if last is not None and last[0] == log.number and last[1] == log.version:
            return last[2]
        flight = self.flight(log)
        data = encode_ulog(flight) if self.px4 else encode_dataflash(flight)
        self._last = (log.number, log.version, data)
        self._sizes[log.number] = (log.version, len(data))
        return data

    def _size(self, log: FlightLog) -> int:
        hit = self._sizes.get(log.number)
        if hit is not None and hit[0] == log.version:
            return hit[1]
        return len(self._encoded(log))

    def _logs(self) -> tuple[FlightLog, ...]:
        logs = self.recorder.logs_of(self.index)
        numbers = {lg.number for lg in logs}
        for k in [k for k in self._sizes if k not in numbers]:
            del self._sizes[k]
        return logs

    # -- the store interface -----------------------------------------------------------------

    def entries(self) -> tuple[LogFile, ...]:
        return tuple(
            LogFile(
                self.first_id + k,
                self._path(log),
                int(log.start_unix_s),
                self._size(log),
            )
            for k, log in enumerate(self._logs())
        )

    def content(self, log_id: int) -> bytes:
        logs = self._logs()
        k = log_id - self.first_id
        if not 0 <= k < len(logs):
            raise KeyError(log_id)
        return self._encoded(logs[k])

    def erase_all(self) -> None:
        self.recorder.erase(self.index)
        self._logs()

    # -- building the writers' view ------------------------------------------------------------

    def flight(self, log: FlightLog) -> Flight:
        """The writers' view of ``log``: positions from the vehicle's home, geodetic too."""
        v = self.vehicle
        t, rows = log.arrays()
        rows = rows.copy()
        home = np.asarray(v.home_ned, dtype=np.float64)
        ned = rows[:, [COL["n"], COL["e"], COL["d"]]].astype(np.float64)
        lat, lon, alt = self.geo.to_geodetic(ned)
        rows[:, [COL["n"], COL["e"], COL["d"]]] = ned - home
        hlat, hlon, halt = self.geo.to_geodetic(home[None, :])
        # the mode at arming (a change up to the first sample counts as that), then each change
        changes = v.mode_changes
        first_s = float(t[0]) if len(t) else log.start_s
        end = log.end_s if log.end_s is not None else (float(t[-1]) if len(t) else log.start_s)
        before = [c for c in changes if c[0] <= first_s]
        first = before[-1][1] if before else v.p.initial_mode
        modes = [(log.start_s, first)] + [c for c in changes if first_s < c[0] <= end]
        specs = {p.name: p.type for p in v.p.params}
        return Flight(
            system_id=v.system_id,
            number=log.number,
            start_s=log.start_s,
            end_s=end,
            start_unix_s=log.start_unix_s,
            t_s=t,
            rows=rows,
            lat_deg=lat,
            lon_deg=lon,
            alt_amsl_m=alt,
            home=(float(hlat[0]), float(hlon[0]), float(halt[0])),
            params=tuple((k, float(val), specs.get(k, 9)) for k, val in sorted(log.params.items())),
            param_changes=tuple(log.param_changes),
            param_defaults={p.name: p.value for p in v.p.params},
            modes=tuple((ts, v.p.mode(name).custom_mode, name) for ts, name in modes),
            texts=tuple(log.texts),
            flight_sw_version=v.p.flight_sw_version,
        )
