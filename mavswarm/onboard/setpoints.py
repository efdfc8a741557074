"""The vehicle clock and the fixed-rate velocity setpoint sender of the onboard loop.

References: ArduCopter's GUIDED mode (velocity targets expire after ``GUID_TIMEOUT``, 3 s by
default: the vehicle stops), PX4's offboard mode (a setpoint stream faster than 2 Hz is required
to enter OFFBOARD and ``COM_OF_LOSS_T``, 1 s by default, without one triggers the offboard-loss
failsafe), MAVLink ``SET_POSITION_TARGET_LOCAL_NED`` in ``MAV_FRAME_LOCAL_NED`` with the
velocity-only type mask (``POSITION_TARGET_TYPEMASK``: ignore x/y/z, acceleration, yaw and yaw
rate).

Two pieces:

* :class:`VehicleClock` maps the wall clock onto the vehicle's own clock (``time_boot_ms``): every
  telemetry message with a boot time is a sample; the rate (vehicle seconds per wall second, the
  stub's ``--speedup``, 1 on a real vehicle) is the slope over the last few seconds of samples.
  The loop measures every timeout in vehicle seconds through it, so it behaves the same at any
  simulator speed.
* :class:`SetpointSender` re-sends the latest velocity command at a fixed rate of *vehicle* time
  (20 Hz default), so a slow planner tick never starves the autopilot and neither failsafe is
  ever raised while the loop is healthy. It never invents a command: it repeats what the loop
  set last; :meth:`SetpointSender.stop` ends the stream at once (hand-back, link loss).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections import deque
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from mavswarm.aio import wait_event
from mavswarm.mavlink.dialect import mavlink as mav

FloatArray = npt.NDArray[np.float64]

# POSITION_TARGET_TYPEMASK: ignore position (1|2|4), acceleration (64|128|256), yaw (1024) and
# yaw rate (2048): only vx, vy, vz are used
VELOCITY_ONLY_MASK = 0b0000_1101_1100_0111


class VehicleClock:
    """Vehicle time (``time_boot_ms`` / 1000) estimated from the wall clock.

    ``observe(boot_s)`` records a telemetry sample; ``now()`` extrapolates from the newest one
    with the measured rate; ``rate`` is vehicle seconds per wall second over ``window_s`` of
    wall time (1.0 until two samples are far enough apart). A boot time that jumps backwards
    (the vehicle rebooted) resets the estimate.
    """

    def __init__(
        self,
        *,
        window_s: float = 3.0,
        wall: Callable[[], float] = time.monotonic,
        min_rate: float = 0.05,
        max_rate: float = 200.0,
    ) -> None:
        if window_s <= 0:
            raise ValueError(f"window_s must be > 0, got {window_s}")
        self._wall = wall
        self._window_s = window_s
        self._min_rate, self._max_rate = min_rate, max_rate
        self._samples: deque[tuple[float, float]] = deque()  # (wall_s, boot_s)
        self.rate = 1.0

    @property
    def started(self) -> bool:
        return bool(self._samples)

    def observe(self, boot_s: float, wall_s: float | None = None) -> None:
        w = self._wall() if wall_s is None else wall_s
        if self._samples and boot_s < self._samples[-1][1] - 1.0:
            self._samples.clear()  # reboot
            self.rate = 1.0
        if self._samples and boot_s <= self._samples[-1][1]:
            return  # out-of-order or repeated sample
        self._samples.append((w, boot_s))
        while len(self._samples) > 2 and w - self._samples[0][0] > self._window_s:
            self._samples.popleft()
        (w0, b0), (w1, b1) = self._samples[0], self._samples[-1]
        if w1 - w0 > 0.05 and b1 > b0:
            self.rate = min(max((b1 - b0) / (w1 - w0), self._min_rate), self._max_rate)

    def now(self, wall_s: float | None = None) -> float:
        """The vehicle's boot time now (NaN before the first sample)."""
        if not self._samples:
            return math.nan
        w = self._wall() if wall_s is None else wall_s
        w1, b1 = self._samples[-1]
        return b1 + max(0.0, w - w1) * self.rate

    def since_last_sample(self, wall_s: float | None = None) -> float:
        """Vehicle seconds since the newest sample (inf before the first one)."""
        if not self._samples:
            return math.inf
        w = self._wall() if wall_s is None else wall_s
        return max(0.0, w - self._samples[-1][0]) * self.rate

    def wall_delay(self, vehicle_s: float) -> float:
        """The wall-clock duration of ``vehicle_s`` seconds of vehicle time."""
        return vehicle_s / self.rate


SendFn = Callable[[float, float, float], None]


class SetpointSender:
    """Repeat the latest velocity command (NED, m/s) at ``rate_hz`` of vehicle time.

    ``send(vn, ve, vd)`` puts one SET_POSITION_TARGET_LOCAL_NED on the link
    (:func:`velocity_sender` builds it for a :class:`~mavswarm.mavlink.client.VehicleHandle`).
    Nothing is sent before the first :meth:`set_velocity`; after :meth:`stop` nothing is sent
    again. ``sent`` counts the messages, ``last_sent_wall_s`` is when the last one left.
    """

    def __init__(self, send: SendFn, clock: VehicleClock, *, rate_hz: float = 20.0) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self._send = send
        self._clock = clock
        self.rate_hz = rate_hz
        self._velocity: FloatArray | None = None
        self._task: asyncio.Task[None] | None = None
        self._wake = asyncio.Event()
        self.stopped = False
        self.sent = 0
        self.errors = 0
        self.last_sent_wall_s = -math.inf

    @property
    def velocity_ned_m_s(self) -> FloatArray | None:
        return None if self._velocity is None else self._velocity.copy()

    def set_velocity(self, v_ned_m_s: npt.ArrayLike) -> None:
        """Make ``v_ned_m_s`` the command; the first one is sent at once and starts the stream."""
        if self.stopped:
            return
        v = np.asarray(v_ned_m_s, dtype=float).reshape(3)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"velocity setpoint must be finite, got {v.tolist()}")
        first = self._velocity is None
        self._velocity = v
        if first:
            self._emit()
            self._wake.set()
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(
                self._run(), name="mavswarm-setpoints"
            )

    def _emit(self) -> None:
        v = self._velocity
        if v is None or self.stopped:
            return
        try:
            self._send(float(v[0]), float(v[1]), float(v[2]))
        except Exception:  # a transport hiccup must not end the stream
            self.errors += 1
            return
        self.sent += 1
        self.last_sent_wall_s = time.monotonic()

    async def _run(self) -> None:
        period_s = 1.0 / self.rate_hz
        while not self.stopped:
            await wait_event(self._wake, self._clock.wall_delay(period_s))
            self._wake.clear()
            if self.stopped:
                return
            if time.monotonic() - self.last_sent_wall_s >= 0.9 * self._clock.wall_delay(period_s):
                self._emit()

    async def stop(self) -> None:
        """Stop sending, now and for good."""
        self.stopped = True
        self._wake.set()
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task


def velocity_sender(
    node_send: Callable[[object], None],
    *,
    target_system: int,
    target_component: int,
    boot_ms: Callable[[], int],
) -> SendFn:
    """A :data:`SendFn` that sends SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED,
    velocity only) through ``node_send`` (e.g. ``Node.send``)."""

    def send(vn: float, ve: float, vd: float) -> None:
        node_send(
            mav.MAVLink_set_position_target_local_ned_message(
                boot_ms() & 0xFFFFFFFF,
                target_system,
                target_component,
                mav.MAV_FRAME_LOCAL_NED,
                VELOCITY_ONLY_MASK,
                0.0,
                0.0,
                0.0,
                vn,
                ve,
                vd,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            )
        )

    return send
