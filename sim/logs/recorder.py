"""Each simulated vehicle's own flight log, recorded the way its autopilot decides: a new log
at arming, closed at disarming (PX4 ``SDLOG_MODE`` 0, "from arming to disarming", its
default; ArduPilot ``LOG_DISARMED`` 0, its default: a new numbered log at arming).

Recording is cheap and vectorised over the vehicles: every ``FlightLogConfig.rate_hz`` the
swarm's arrays (position estimate, velocity, attitude) are copied into one float32 block of
``(block_samples, vehicles, columns)``; per vehicle in Python are only its battery and GPS
state (armed vehicles only, at ``slow_rate_hz`` and at arming, held in between), the
arm/disarm transitions and, when the block is full, the move of each armed vehicle's rows into
its open log. Buffers are bounded: a vehicle's logs hold at
most ``max_samples`` samples together (the oldest closed log is dropped first, as both
autopilots delete the oldest logs when the card is full; a single log that reaches the bound
stops growing) and ``max_texts`` texts each. Encoding happens only when a log is listed or
downloaded (:mod:`sim.logs.store`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from sim.clock import SimClock
    from sim.physics import State
    from sim.vehicle import Vehicle

FloatArray = npt.NDArray[np.float64]
# the columns of a sample (float32): NED position estimate (m), NED velocity (m/s), roll,
# pitch, yaw (rad), battery volts, amps, remaining (0..1), GPS fix type, satellites
COLUMNS: tuple[str, ...] = ("n", "e", "d", "vn", "ve", "vd", "roll", "pitch", "yaw")
COLUMNS += ("volts", "amps", "rem", "fix", "sats")
COL = {name: k for k, name in enumerate(COLUMNS)}
SLOW = COL["volts"]  # the columns from here on are sampled at FlightLogConfig.slow_rate_hz


@dataclass(frozen=True)
class FlightLogConfig:
    rate_hz: float = 10.0  # samples per second (rounded to whole physics steps)
    max_samples: int = 18_000  # per vehicle, all its logs together (30 min at 10 Hz)
    max_texts: int = 500  # per log (and as many parameter changes)
    block_samples: int = 128  # samples buffered for all vehicles before they move per log
    slow_rate_hz: float = 1.0  # battery and GPS state (per vehicle in Python), held between

    def __post_init__(self) -> None:
        if not 0.1 <= self.rate_hz <= 100.0:
            raise ValueError(f"rate_hz must be within 0.1..100, got {self.rate_hz}")
        if not 0 < self.slow_rate_hz <= self.rate_hz:
            raise ValueError(f"slow_rate_hz must be within 0..rate_hz, got {self.slow_rate_hz}")
        if self.max_samples < 1 or self.max_texts < 0 or self.block_samples < 1:
            raise ValueError("max_samples and block_samples must be >= 1, max_texts >= 0")


@dataclass
class FlightLog:
    """One log of one vehicle: samples from arming to disarming (``end_s`` None while open)."""

    number: int  # 1, 2, ... per vehicle (ArduPilot's file number)
    start_s: float  # simulated seconds since boot
    start_unix_s: float
    params: dict[str, float]  # the parameters at arming
    end_s: float | None = None
    t_chunks: list[FloatArray] = field(default_factory=list)
    row_chunks: list[npt.NDArray[np.float32]] = field(default_factory=list)
    samples: int = 0
    texts: list[tuple[float, int, str]] = field(default_factory=list)
    param_changes: list[tuple[float, str, float]] = field(default_factory=list)
    truncated: bool = False

    def arrays(self) -> tuple[FloatArray, npt.NDArray[np.float32]]:
        """Sample times (s since boot) and rows ``(samples, len(COLUMNS))``."""
        if not self.t_chunks:
            return np.zeros(0), np.zeros((0, len(COLUMNS)), np.float32)
        return np.concatenate(self.t_chunks), np.concatenate(self.row_chunks)

    @property
    def version(self) -> tuple[int, int, bool]:
        """Changes whenever what an encoder would write changes."""
        return self.samples, len(self.texts) + len(self.param_changes), self.end_s is not None


class RecorderSource(Protocol):
    """What the recorder samples (:class:`sim.swarm.Swarm` is one)."""

    @property
    def n(self) -> int: ...

    @property
    def clock(self) -> SimClock: ...

    @property
    def state(self) -> State: ...

    @property
    def gps_err_m(self) -> FloatArray: ...

    @property
    def roll_rad(self) -> FloatArray: ...

    @property
    def pitch_rad(self) -> FloatArray: ...

    @property
    def vehicles(self) -> Sequence[Vehicle]: ...

    def battery(self, v: Vehicle) -> tuple[float, float, float]: ...


class FlightRecorder:
    """Records every vehicle's flights; ``sample()`` every ``every_steps`` physics steps."""

    def __init__(self, source: RecorderSource, cfg: FlightLogConfig, dt_s: float) -> None:
        self.src = source
        self.cfg = cfg
        n = source.n
        self.n = n
        self.every_steps = max(1, round(1.0 / (cfg.rate_hz * dt_s)))
        self._slow_every = max(1, round(cfg.rate_hz / cfg.slow_rate_hz))
        self._slow = np.zeros((n, len(COLUMNS) - SLOW), np.float32)  # the held slow columns
        self._samples = 0
        b = cfg.block_samples
        self._block = np.zeros((b, n, len(COLUMNS)), np.float32)
        self._t = np.zeros(b)
        self._armed = np.zeros((b, n), bool)
        self._k = 0
        self._was_armed = np.zeros(n, bool)
        self._was_armed_list = [False] * n
        self._last_t_s = 0.0
        self.logs: list[list[FlightLog]] = [[] for _ in range(n)]
        self._open: list[FlightLog | None] = [None] * n
        self._next_number = [1] * n
        self._recent: list[deque[tuple[float, int, str]]] = [deque(maxlen=16) for _ in range(n)]

    # -- recording ---------------------------------------------------------------------------

    def sample(self) -> None:
        src = self.src
        now = src.clock.now_s
        vehicles = src.vehicles
        flags = [v.armed and not v.failed for v in vehicles]  # Python: cheap for a few vehicles
        any_changed = flags != self._was_armed_list
        armed = np.array(flags, bool)
        changed = armed != self._was_armed
        if any_changed:
            self.flush()
            for i in np.nonzero(changed)[0]:
                if armed[i]:
                    self._start(int(i), now)
                else:
                    self._close(int(i), now)
            self._was_armed = armed
            self._was_armed_list = flags
        if not any(flags):
            self._last_t_s = now
            return
        k = self._k
        row = self._block[k]
        st = src.state
        np.add(st.pos_ned_m, src.gps_err_m, out=row[:, 0:3], casting="same_kind")
        row[:, 3:6] = st.vel_ned_m_s
        row[:, 6] = src.roll_rad
        row[:, 7] = src.pitch_rad
        row[:, 8] = st.yaw_rad
        slow = self._samples % self._slow_every == 0
        self._samples += 1
        for i in np.nonzero(armed if slow else armed & changed)[0]:
            v = vehicles[int(i)]
            volts, amps, rem = src.battery(v)
            self._slow[i] = (volts, amps, rem, v.gps_fix_type, v.satellites)
        row[:, SLOW:] = self._slow
        self._t[k] = now
        self._armed[k] = armed
        self._k = k + 1
        self._last_t_s = now
        if self._k == self.cfg.block_samples:
            self.flush()

    def flush(self) -> None:
        """Move the buffered samples into the vehicles' open logs."""
        k = self._k
        if k == 0:
            return
        self._k = 0
        armed = self._armed[:k]
        for i in np.nonzero(armed.any(axis=0))[0]:
            log = self._open[i]
            if log is None or log.truncated:
                continue
            rows = armed[:, i]
            self._append(int(i), log, self._t[:k][rows].copy(), self._block[:k, i][rows].copy())

    def _append(self, i: int, log: FlightLog, t: FloatArray, rows: npt.NDArray[np.float32]) -> None:
        logs = self.logs[i]
        held = sum(lg.samples for lg in logs)
        while held + len(t) > self.cfg.max_samples and len(logs) > 1 and logs[0] is not log:
            held -= logs.pop(0).samples
        room = self.cfg.max_samples - held
        if room < len(t):
            t, rows = t[: max(0, room)], rows[: max(0, room)]
            log.truncated = True
        if len(t):
            log.t_chunks.append(t)
            log.row_chunks.append(rows)
            log.samples += len(t)

    def _start(self, i: int, now_s: float) -> None:
        v = self.src.vehicles[i]
        start = self._last_t_s  # the texts of the arming itself come before the first sample
        log = FlightLog(
            number=self._next_number[i],
            start_s=start,
            start_unix_s=self.src.clock.unix_start_s + start,
            params=dict(v.params),
        )
        log.texts.extend(e for e in self._recent[i] if e[0] >= start)
        self._next_number[i] += 1
        self.logs[i].append(log)
        self._open[i] = log

    def _close(self, i: int, now_s: float) -> None:
        log = self._open[i]
        if log is not None:
            log.end_s = now_s
            self._open[i] = None

    def text(self, i: int, now_s: float, severity: int, text: str) -> None:
        """A STATUSTEXT vehicle ``i`` sent (logged as the autopilots log their messages)."""
        entry = (now_s, int(severity), text)
        log = self._open[i]
        if log is None:
            self._recent[i].append(entry)
        elif len(log.texts) < self.cfg.max_texts:
            log.texts.append(entry)

    def param_changed(self, i: int, now_s: float, name: str, value: float) -> None:
        """A parameter vehicle ``i`` took from a PARAM_SET (both autopilots log the change)."""
        log = self._open[i]
        if log is not None and len(log.param_changes) < self.cfg.max_texts:
            log.param_changes.append((now_s, name, float(value)))

    # -- reading -----------------------------------------------------------------------------

    def logs_of(self, i: int) -> tuple[FlightLog, ...]:
        """Vehicle ``i``'s logs, oldest first, the open one as far as recorded."""
        if self._open[i] is not None:
            self.flush()
        return tuple(self.logs[i])

    def erase(self, i: int) -> None:
        """Delete vehicle ``i``'s closed logs (the one being written goes on)."""
        self.logs[i] = [lg for lg in self.logs[i] if lg is self._open[i]]
