"""The one simulation clock of the SITL stub.

Simulated time advances in fixed physics steps; everything that reads time (``time_boot_ms``,
GUID_TIMEOUT, COM_OF_LOSS_T, the protocol core's retries, the log) reads this clock, so a run
at ``speedup`` 10 behaves exactly like a run at 1 (only the wall clock differs).
``speedup = inf`` runs the loop as fast as the CPU allows.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field


@dataclass
class SimClock:
    dt_s: float = 0.01
    speedup: float = 1.0
    steps: int = 0
    unix_start_s: float = field(default_factory=time.time)

    def __post_init__(self) -> None:
        if not self.dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {self.dt_s}")
        if not self.speedup > 0:
            raise ValueError(f"speedup must be > 0, got {self.speedup}")

    @property
    def now_s(self) -> float:
        """Seconds since simulated boot."""
        return self.steps * self.dt_s

    @property
    def time_boot_ms(self) -> int:
        return int(self.steps * self.dt_s * 1000.0) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        return int(self.steps * self.dt_s * 1e6)

    @property
    def unix_usec(self) -> int:
        """Simulated UTC (GPS time) in microseconds."""
        return int((self.unix_start_s + self.now_s) * 1e6)

    def advance(self, n: int = 1) -> None:
        self.steps += n

    def wall_for(self, steps: int) -> float:
        """Wall seconds after the start at which step ``steps`` is due (0 when unpaced)."""
        if math.isinf(self.speedup):
            return 0.0
        return steps * self.dt_s / self.speedup


@dataclass
class Pacer:
    """Keeps the simulation clock in step with the wall clock times ``speedup``."""

    clock: SimClock
    max_catch_up_steps: int = 50
    wall_start_s: float = field(default_factory=time.monotonic)
    start_steps: int = 0

    def __post_init__(self) -> None:
        self.start_steps = self.clock.steps

    def steps_due(self, wall_now_s: float | None = None) -> int:
        """How many steps to run now to catch up (at most ``max_catch_up_steps``)."""
        if math.isinf(self.clock.speedup):
            return 1
        now = time.monotonic() if wall_now_s is None else wall_now_s
        due = int((now - self.wall_start_s) * self.clock.speedup / self.clock.dt_s)
        behind = due - (self.clock.steps - self.start_steps)
        if behind > self.max_catch_up_steps * 4:
            # far behind (the machine is overloaded): drop the backlog rather than spiral
            self.start_steps += behind - self.max_catch_up_steps
            behind = self.max_catch_up_steps
        return max(0, min(behind, self.max_catch_up_steps))

    def sleep_s(self, wall_now_s: float | None = None) -> float:
        """Wall seconds until the next step is due."""
        if math.isinf(self.clock.speedup):
            return 0.0
        now = time.monotonic() if wall_now_s is None else wall_now_s
        next_wall = self.wall_start_s + self.clock.wall_for(self.clock.steps - self.start_steps + 1)
        return max(0.0, next_wall - now)
