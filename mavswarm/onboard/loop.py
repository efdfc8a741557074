"""The per-vehicle onboard loop: pre-flight checks, take-off, hand-over, velocity control, safety.

One :class:`VehicleLoop` per vehicle, as it would run on a companion computer wired to the
autopilot. It talks to the vehicle only over MAVLink (a
:class:`~mavswarm.mavlink.client.VehicleHandle`) and to the other drones only over the swarm bus
(:mod:`mavswarm.onboard.bus`), so the same code flies the SITL stub, ArduPilot SITL, PX4 SITL or
real vehicles. The lifecycle, as a state machine (:class:`LoopState`)::

    CHECKING --refused--> REFUSED
       | 3D fix, home, a mode it may take over from, a mission with NAV_WAYPOINT items
    TAKING_OFF        ArduPilot: GUIDED, arm, MAV_CMD_NAV_TAKEOFF
       |              PX4: arm, MAV_CMD_NAV_TAKEOFF (AUTO.TAKEOFF -> AUTO.LOITER)
    ENGAGING          ArduPilot: already GUIDED. PX4: stream setpoints > 1 s, then OFFBOARD
       |
    FLYING            one control tick per GLOBAL_POSITION_INT (vehicle time): estimator,
       |              PoI bookkeeping, bus, local planner + safety filter -> velocity setpoint
    RETURNING         the mission's end: RTL is flown home under the same planner and filter
       |              (the autopilot's own RTL climbs to one altitude for all drones and flies
       |              straight: drones would meet), then MAV_CMD_NAV_LAND; LAND lands in place
    DONE              landed and disarmed
    HANDED_BACK       someone else changed the mode: the loop stops commanding at once
    LINK_LOST         no message from the vehicle for ``link_lost_s``: it stops sending and
                      the autopilot's own failsafe acts (ArduCopter ``GUID_TIMEOUT``: stop and
                      hold; PX4 ``COM_OF_LOSS_T``: Hold)
    FAILED            anything else (an autopilot refusal in flight, a timeout)

Time: every decision is taken in the vehicle's own time (``time_boot_ms``), through
:class:`~mavswarm.onboard.setpoints.VehicleClock`, so the loop is right at any simulator
speed-up. Stale pose (no position for ``stale_pose_s``) commands zero velocity until a fresh
one arrives.

Frames: the loop works in a NED frame about a fixed geodetic origin (:class:`LocalFrame`: the
scenario's home, or the vehicle's own home); the bus carries geodetic positions, and the
velocity setpoints (MAV_FRAME_LOCAL_NED) are orientation-only, so no autopilot's LOCAL_NED
origin is ever needed.

Modules: this one holds :class:`VehicleLoop`; its settings, states, events, result and errors
are in :mod:`.loop_types`, the task read from the vehicle's mission and the local frame in
:mod:`.task`, the per-connection telemetry fan-out in :mod:`.telemetry_hub` (all re-exported
here), and the bus poses and range scans placed in the frame for the planner in
:mod:`.surroundings`, the fusion of each position message in :mod:`.fusion`. ``VehicleLoop``
stays one class (about 1,250 lines): its phases share one vehicle's estimator, planner, bus and
task state, and read as one state machine top to bottom, in this order: reporting, telemetry,
lifecycle (checks, take-off, hand-over, landing), estimation, the control tick, PoI bookkeeping,
the swarm's state (mapped, lost, take-over) and the surroundings (neighbours, range returns).

References: ArduCopter GUIDED mode and MAV_CMD_NAV_TAKEOFF (ardupilot.org, "Copter commands in
Guided mode"); PX4 offboard mode ("the vehicle must be receiving a stream of setpoints before
switching to offboard", docs.px4.io, Offboard Mode); the MAVLink mission protocol (mission
download, ArduPilot's home at seq 0); MAVLink GPS_RAW_INT / GLOBAL_POSITION_INT /
OBSTACLE_DISTANCE field definitions.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from mavswarm.aio import wait_event
from mavswarm.mavlink.client import VehicleHandle
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import CommandFailed, ProtocolError, ProtocolTimeout
from mavswarm.mavlink.targeting import Message
from mavswarm.onboard import axis_filter as af
from mavswarm.onboard import estimator as est
from mavswarm.onboard import fusion, navfield
from mavswarm.onboard import planner as pl
from mavswarm.onboard import range_fusion as rf
from mavswarm.onboard import surroundings as around
from mavswarm.onboard.autopilot_ekf import (
    ARDUPILOT_REPORT,
    PX4_REPORT,
    EkfReport,
    ekf_problem,
    ekf_report,
)
from mavswarm.onboard.bus import Bus, MappedMsg, PoseMsg, StateMsg
from mavswarm.onboard.loop_types import (
    ARDUPILOT_TAKEOVER_MODES,
    BUS_STATUS,
    PX4_TAKEOVER_MODES,
    LoopConfig,
    LoopError,
    LoopEvent,
    LoopResult,
    LoopState,
    PreflightRefused,
)
from mavswarm.onboard.setpoints import SetpointSender, VehicleClock, velocity_sender
from mavswarm.onboard.takeover import split_swarm
from mavswarm.onboard.task import LocalFrame, Task, arrival_radius_m, task_from_mission
from mavswarm.onboard.telemetry_hub import TelemetryHub
from mavswarm.scenario import Home

FloatArray = npt.NDArray[np.float64]

# the loop's public face: its own class and the types of loop_types, task and telemetry_hub
__all__ = [
    "ARDUPILOT_TAKEOVER_MODES",
    "PX4_TAKEOVER_MODES",
    "LocalFrame",
    "LoopConfig",
    "LoopError",
    "LoopEvent",
    "LoopResult",
    "LoopState",
    "PreflightRefused",
    "Task",
    "TelemetryHub",
    "VehicleLoop",
    "task_from_mission",
]


# ----------------------------------------------------------------------------------------------
# The loop
# ----------------------------------------------------------------------------------------------

_ARDU = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
_PX4 = mav.MAV_AUTOPILOT_PX4
_MSG = {
    name: getattr(mav, f"MAVLINK_MSG_ID_{name}")
    for name in (
        "HEARTBEAT",
        "GLOBAL_POSITION_INT",
        "GPS_RAW_INT",
        "HOME_POSITION",
        "OBSTACLE_DISTANCE",
        "ATTITUDE",
        "SYSTEM_TIME",
        "LOCAL_POSITION_NED",
        "EXTENDED_SYS_STATE",
        "SCALED_PRESSURE",
        "EKF_STATUS_REPORT",
        "ESTIMATOR_STATUS",
    )
}


class VehicleLoop:
    """The onboard loop of one vehicle (see the module docstring). ``await loop.run()`` returns
    a :class:`LoopResult` (or raises :class:`PreflightRefused` before touching the vehicle).

    ``ground_down_m``: where the ground under the vehicle's spawn is, in ``frame`` (known from
    a scenario): while the vehicle reports itself on the ground, the estimator fuses it
    (:func:`~mavswarm.onboard.estimator.update_landed`), which pins its height down.
    ``world`` holds the known obstacles (:class:`~mavswarm.onboard.planner.PlannerWorld`);
    ``frame`` the common NED frame (default: the vehicle's home); ``on_event`` receives
    progress reports; ``stop`` (an :class:`asyncio.Event`) asks the loop to end its flight
    early by landing.
    """

    def __init__(
        self,
        vehicle: VehicleHandle,
        bus: Bus,
        *,
        cfg: LoopConfig | None = None,
        world: pl.PlannerWorld | None = None,
        frame: LocalFrame | None = None,
        on_event: Callable[[LoopEvent], None] | None = None,
        takeover: Callable[..., dict[int, tuple[tuple[float, float, float], ...]]] | None = None,
        ground_down_m: float | None = None,
    ) -> None:
        self.v = vehicle
        self.sysid = vehicle.sysid
        self.bus = bus
        self.cfg = cfg or LoopConfig()
        self.world = world if world is not None else pl.PlannerWorld.empty()
        self.frame = frame
        self._on_event = on_event
        self._takeover = takeover
        self._ground_down_m = ground_down_m
        self.clock = VehicleClock()
        node = vehicle.conn.node
        self.sender = SetpointSender(
            velocity_sender(
                node.send,
                target_system=self.sysid,
                target_component=vehicle.compid,
                boot_ms=lambda: int(self.clock.now() * 1000) if self.clock.started else 0,
            ),
            self.clock,
            rate_hz=self.cfg.setpoint_rate_hz,
        )
        self.state = LoopState.CHECKING
        ap = "px4" if vehicle.autopilot == _PX4 else "ardupilot"
        self.result = LoopResult(self.sysid, ap)
        self._rng = np.random.default_rng(self.cfg.seed + self.sysid)
        # telemetry
        self._fix_type = -1
        self._ekf: EkfReport | None = None  # the autopilot's newest EKF report
        self._ekf_problem: str | None = None  # ... what is wrong with it (ekf_problem)
        self._ekf_checked = False  # the pre-flight check passed: changes are warned of
        self._h_acc_m = math.nan
        self._v_acc_m = math.nan
        self._vel_acc_m_s = math.nan
        self._home: tuple[float, float, float] | None = None  # lat, lon, alt AMSL
        self._home_event = asyncio.Event()
        self._yaw_rad = 0.0
        self._ranges: Message | None = None
        self._ranges_layout = rf.ScanLayout(5.0, 0.0, True, 72)  # the newest scan's
        # the newest scan's returns in range, decoded once (see _scan_rays)
        self._scan_cache: tuple[Message, tuple[FloatArray, FloatArray] | None] | None = None
        self._ranges_t_s = -math.inf  # vehicle time the newest scan was taken
        self._last_pos_msg: Message | None = None
        self._last_pos_boot_s = -math.inf
        self._last_msg_wall_s = time.monotonic()
        self._pos_event = asyncio.Event()
        self._relative_alt_m = 0.0
        self._landed_state = mav.MAV_LANDED_STATE_UNDEFINED
        # barometer: its ground reference and newest height (est.baro_absorb)
        self._baro = est.BaroState()
        # estimation / planning
        self._est: est.EstimatorState | None = None
        self._gps_est: af.AxisState | None = None  # without range rows: the check
        self._integrity_sigma_m = 0.0
        self._unexplained = np.zeros((0, 3))  # this tick's range returns no box explains
        self._lost_inputs: tuple[int, set[int]] | None = None  # (bus revision, lost)
        self._last_pose: dict[int, PoseMsg] = {}  # each neighbour's last pose on the bus
        self._blocked_since: float | None = None
        self._deferred: set[tuple[float, float, float]] = set()  # PoI (geo) deferred once
        self._blocked_best_m = math.inf
        self._plan_state: pl.PlannerState | None = None
        self._pos = np.zeros(3)
        self._vel = np.zeros(3)
        self._sigma = math.inf
        self._prev_pos: FloatArray | None = None
        # task
        self._task: list[FloatArray] = []  # remaining PoI, NED, own first then taken over
        self._task_geo: list[tuple[float, float, float]] = []
        self._extra: set[int] = set()  # ids of the entries taken over from others
        self._anchor: tuple[float, float, float] | None = None
        self._goal: FloatArray | None = None
        self._mapped_seen = 0
        self._lost_seen: frozenset[int] = frozenset()
        self._finish = "rtl"
        self._home_ned = np.zeros(3)
        self._cruise_down_m = -5.0
        self._descent_goal: FloatArray | None = None  # the loop's own descent before LAND
        self._at_handover_since: float | None = None  # vehicle time it reached that height
        self._tick_gaps: deque[float] = deque(maxlen=10)  # vehicle s between recent ticks
        self._last_tick_t = math.nan
        # control
        self._control_mode: str | None = None
        self._expect_mode_change = False
        self._handed_back = asyncio.Event()
        self._tasks: list[asyncio.Task[None]] = []
        self._queue: asyncio.Queue[Message] | None = None
        self._hub: TelemetryHub | None = None
        self._raw = np.zeros(3)
        self._raw_vel = np.zeros(3)
        self._raw_sigma = math.inf
        self._est_cpu_s = 0.0
        self._crash: Exception | None = None
        self._alt_ok_since: float | None = None
        self._takeoff_sent_s = math.nan
        self._stream_since_s = math.inf  # PX4: zero-velocity setpoints streamed since

    # -- reporting ---------------------------------------------------------------------------

    def _now(self) -> float:
        return self.clock.now() if self.clock.started else math.nan

    def _emit(self, kind: str, text: str) -> None:
        if self._on_event is not None:
            self._on_event(LoopEvent(self.sysid, self._now(), kind, text))

    async def _set_state(self, state: LoopState, reason: str = "") -> None:
        self.state = state
        self.result.state = state
        if reason:
            self.result.reason = reason
        self._emit("state", state.value + (f": {reason}" if reason else ""))
        await self._publish_state()

    async def _publish_state(self) -> None:
        with contextlib.suppress(Exception):  # the bus is best effort; flying goes on
            await self.bus.publish_state(self._my_state())

    # -- telemetry ---------------------------------------------------------------------------

    def _absorb(self, msg: Message) -> None:
        """Update the telemetry state from one message (no IO)."""
        mid = msg._header.msgId
        self._last_msg_wall_s = time.monotonic()
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None:
            self.clock.observe(boot_ms / 1000.0)
        if mid == _MSG["GPS_RAW_INT"]:
            self._fix_type = msg.fix_type
            self._h_acc_m = msg.h_acc / 1000.0 if msg.h_acc else math.nan
            self._v_acc_m = msg.v_acc / 1000.0 if msg.v_acc else math.nan
            self._vel_acc_m_s = msg.vel_acc / 1000.0 if msg.vel_acc else math.nan
        elif mid == _MSG["HOME_POSITION"]:
            self._home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)
            self._home_event.set()
        elif mid == _MSG["ATTITUDE"]:
            yaw = float(msg.yaw)
            if math.isfinite(yaw):  # a NaN heading would turn every scan's bearings to NaN
                self._yaw_rad = math.remainder(yaw, math.tau)
        elif mid == _MSG["OBSTACLE_DISTANCE"]:
            layout = rf.scan_layout(
                msg.increment, msg.increment_f, msg.angle_offset, msg.frame, len(msg.distances)
            )
            if layout is None:
                self._ignore_scan(msg)
                return
            self._ranges = msg
            self._ranges_layout = layout
            self._ranges_t_s = self._scan_time_s(msg)
            c0 = time.thread_time()
            self._fuse_scan(msg, self._ranges_t_s)
            self._est_cpu_s += time.thread_time() - c0
        elif mid == _MSG["EXTENDED_SYS_STATE"]:
            self._landed_state = msg.landed_state
        elif mid == _MSG["SCALED_PRESSURE"]:
            self._absorb_baro(msg)
        elif mid == _MSG["GLOBAL_POSITION_INT"]:
            self._relative_alt_m = msg.relative_alt / 1000.0
            self._last_pos_msg = msg
            self._last_pos_boot_s = msg.time_boot_ms / 1000.0
            c0 = time.thread_time()
            self._estimate(msg)
            self._est_cpu_s += time.thread_time() - c0
            self._pos_event.set()
        elif mid == _MSG["HEARTBEAT"]:
            self._check_mode()
        elif mid == _MSG["EKF_STATUS_REPORT"] or mid == _MSG["ESTIMATOR_STATUS"]:
            self._absorb_ekf(msg)  # 1 Hz: last, after the position's own branch

    def _on_known_ground(self) -> bool:
        """Disarmed and reporting itself on the ground, whose down coordinate is known."""
        return (
            self._ground_down_m is not None
            and not self.v.armed
            and self._landed_state == mav.MAV_LANDED_STATE_ON_GROUND
        )

    def _absorb_baro(self, msg: Message) -> None:
        """A SCALED_PRESSURE: on the known ground, into the reference; in the air, the height
        it gives. The pressure altitude (ISA) differs from the true one by the weather, but
        the difference stays nearly the same over a flight of minutes, so the change since
        the ground is a height free of the GPS's vertical error."""
        if not self.cfg.use_baro:
            return
        # a NaN altitude (no pressure: 0, NaN, a value outside the atmosphere) changes nothing
        alt = est.pressure_altitude_m(float(msg.press_abs))
        ground = self._ground_down_m if self._on_known_ground() else None
        self._baro = est.baro_absorb(self._baro, alt, msg.time_boot_ms / 1000.0, ground)

    async def _reader(self) -> None:
        assert self._queue is not None
        try:
            while True:
                msg = await self._queue.get()
                self._absorb(msg)
                if msg._header.msgId != _MSG["GLOBAL_POSITION_INT"]:
                    continue
                if self.state in (LoopState.FLYING, LoopState.RETURNING):
                    # only the newest position counts: skip ticks on a backlog
                    backlog = self._queue._queue  # type: ignore[attr-defined]
                    if any(m._header.msgId == _MSG["GLOBAL_POSITION_INT"] for m in backlog):
                        continue
                    await self._tick(msg)
                elif self._est is not None and self.frame is not None:
                    self._est_cpu_s = 0.0  # counted per control tick only
                    # not in control (yet, or any more): still tell the swarm where we are
                    await self._publish_pose(
                        est.position_ned_m(self._est),
                        est.velocity_ned_m_s(self._est),
                        max(est.position_sigma_m(self._est), self._integrity_sigma_m),
                    )
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # a bug in a tick: stop commanding, end the loop as FAILED
            self.sender.stopped = True
            self._crash = exc
            self._link_lost.set()

    def _check_mode(self) -> None:
        mode = self.v.mode
        if self._control_mode is None or self._expect_mode_change or self._handed_back.is_set():
            return
        if mode != self._control_mode:
            self._handed_back.set()
            self.sender.stopped = True  # at once: not one more setpoint
            self._emit("warning", f"mode changed to {mode} by someone else: handing back")
        elif not self.v.armed:
            self._handed_back.set()
            self.sender.stopped = True
            self._emit("warning", "the vehicle disarmed (landed or forced): handing back")

    async def _supervisor(self) -> None:
        """Link-loss and stale-pose watchdog, every 50 ms of vehicle time."""
        cfg = self.cfg
        while True:
            await asyncio.sleep(self.clock.wall_delay(0.05))
            silent_s = (time.monotonic() - self._last_msg_wall_s) * self.clock.rate
            if silent_s > cfg.link_lost_s and self._control_mode is not None:
                self.sender.stopped = True
                self._link_lost.set()
                return
            if (
                self.state in (LoopState.FLYING, LoopState.RETURNING)
                and self.clock.now() - self._last_pos_boot_s > cfg.stale_pose_s
            ):
                self.result.stale_ticks += 1
                self.sender.set_velocity((0.0, 0.0, 0.0))

    _link_lost: asyncio.Event

    async def _wait_vehicle_s(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Wait until ``pred()`` (checked on every message), at most ``timeout_s`` of vehicle
        time; LoopError on timeout, on link loss or hand-back."""
        start = self.clock.now() if self.clock.started else None
        start_wall = time.monotonic()
        while not pred():
            if self._handed_back.is_set():
                raise _HandedBack
            if self._link_lost.is_set():
                raise _LinkLost
            if start is None and self.clock.started:
                start = self.clock.now()
            elapsed = (
                (self.clock.now() - start) if start is not None else time.monotonic() - start_wall
            )
            if elapsed > timeout_s:
                raise LoopError(self.sysid, f"timed out waiting for {what} ({timeout_s:g} s)")
            self._pos_event.clear()
            await wait_event(self._pos_event, self.clock.wall_delay(0.1))

    async def _retry(self, what: Callable[[], Any], attempts: int = 3) -> Any:
        """Run a command (or a transfer), again after a ProtocolTimeout (the ground side's
        retries are wall-clock; a busy link or simulator can outlast them) and, 1 s of vehicle
        time later, after MAV_RESULT_TEMPORARILY_REJECTED (MAVLink: "try again later"; PX4
        says so for a take-off or OFFBOARD it is not ready for yet); refusals are not
        retried. Returns what ``what()`` returned. (32 drones on one connection: 16 mission
        downloads timed out, 3 take-offs were temporarily rejected.)"""
        for k in range(attempts):
            try:
                return await what()
            except ProtocolTimeout:
                if k == attempts - 1:
                    raise
                self._emit("warning", "timed out: trying again")
            except CommandFailed as exc:
                if exc.result != mav.MAV_RESULT_TEMPORARILY_REJECTED or k == attempts - 1:
                    raise
                self._emit("warning", f"{exc}: trying again in 1 s")
                await asyncio.sleep(self.clock.wall_delay(1.0))
        return None

    # -- lifecycle ---------------------------------------------------------------------------

    async def run(self) -> LoopResult:
        self._link_lost = asyncio.Event()
        self._hub = TelemetryHub.of(self.v.conn)
        self._queue = self._hub.subscribe(self.sysid)
        self._tasks.append(asyncio.create_task(self._reader(), name=f"loop{self.sysid}-rx"))
        try:
            await self._set_state(LoopState.CHECKING)
            await self._preflight()
            await self._set_state(LoopState.TAKING_OFF)
            await self._take_off()
            await self._set_state(LoopState.ENGAGING)
            await self._engage()
            self._tasks.append(
                asyncio.create_task(self._supervisor(), name=f"loop{self.sysid}-watchdog")
            )
            self.result.t_control_s = self.clock.now()
            await self._set_state(LoopState.FLYING)
            await self._fly()
            await self._land()
            await self._set_state(LoopState.DONE)
        except PreflightRefused as exc:
            await self._set_state(LoopState.REFUSED, f"{exc.reason}: {exc.detail}")
            raise
        except _HandedBack:
            await self.sender.stop()
            why = (
                f"mode {self.v.mode} set by someone else"
                if self.v.armed
                else "the vehicle disarmed"
            )
            await self._set_state(LoopState.HANDED_BACK, f"{why}; the loop stopped commanding")
        except _LinkLost:
            await self.sender.stop()
            if self._crash is not None:
                await self._set_state(
                    LoopState.FAILED,
                    f"control tick failed: {type(self._crash).__name__}: {self._crash}",
                )
            else:
                await self._set_state(
                    LoopState.LINK_LOST,
                    f"no telemetry for {self.cfg.link_lost_s:g} s; setpoints stopped",
                )
        except (LoopError, ProtocolError) as exc:
            await self.sender.stop()
            await self._set_state(LoopState.FAILED, str(exc))
            if self.v.armed:
                # our own failure, not the pilot's decision: do not leave it hovering unseen
                # in the swarm's way; the autopilot lands it (best effort)
                self._expect_mode_change = True
                with contextlib.suppress(ProtocolError):
                    await self.v.land()
                    self._emit("warning", "loop failed: landing the vehicle")
        finally:
            await self.sender.stop()
            self.result.setpoints_sent = self.sender.sent
            self.result.t_end_s = self._now()
            for task in self._tasks:
                task.cancel()
            for task in self._tasks:
                with contextlib.suppress(asyncio.CancelledError):
                    await task
            self._tasks.clear()
            self._hub.unsubscribe(self.sysid)
        return self.result

    async def _preflight(self) -> None:
        cfg, sysid = self.cfg, self.sysid
        # let the telemetry arrive: a GPS_RAW_INT and a position, at most preflight_wait_s
        deadline_wall = time.monotonic() + max(10.0, cfg.preflight_wait_s)
        while self._fix_type < 0 or self._last_pos_msg is None:
            if time.monotonic() > deadline_wall:
                raise PreflightRefused(
                    sysid, "no-telemetry", "no GPS_RAW_INT / GLOBAL_POSITION_INT heard"
                )
            await asyncio.sleep(0.02)
        with contextlib.suppress(LoopError):
            await self._wait_vehicle_s(
                lambda: self._fix_type >= mav.GPS_FIX_TYPE_3D_FIX, cfg.preflight_wait_s, "a 3D fix"
            )
        if self._fix_type < mav.GPS_FIX_TYPE_3D_FIX:
            name = (
                mav.enums["GPS_FIX_TYPE"][self._fix_type].name
                if self._fix_type in mav.enums["GPS_FIX_TYPE"]
                else str(self._fix_type)
            )
            raise PreflightRefused(sysid, "no-fix", f"GPS fix type is {name}, need a 3D fix")
        if cfg.ekf_check:
            await self._check_ekf()
        if self._home is None:
            try:
                await self.v.request_message("HOME_POSITION")
            except CommandFailed as exc:
                raise PreflightRefused(sysid, "no-home", f"home is not set ({exc})") from exc
            except ProtocolError:
                pass  # not supported: the 0.5 Hz stream may still bring it
            await wait_event(self._home_event, self.clock.wall_delay(cfg.preflight_wait_s))
        if self._home is None:
            raise PreflightRefused(sysid, "no-home", "no HOME_POSITION received")
        mode = self.v.mode
        allowed = PX4_TAKEOVER_MODES if self.v.autopilot == _PX4 else ARDUPILOT_TAKEOVER_MODES
        if mode not in allowed:
            raise PreflightRefused(
                sysid,
                "mode",
                f"vehicle is in {mode}; the loop takes over only from {', '.join(sorted(allowed))}",
            )
        with contextlib.suppress(ProtocolError):  # one control tick per position message
            await self.v.set_message_interval("GLOBAL_POSITION_INT", interval_s=cfg.planner.dt_s)
        if cfg.use_baro and self._ground_down_m is not None:
            try:
                await self.v.set_message_interval("SCALED_PRESSURE", interval_s=cfg.planner.dt_s)
            except ProtocolError as exc:  # _baro_reference says what follows
                self._emit("warning", f"SCALED_PRESSURE not streamed ({exc})")
        items = await self._retry(self.v.download_mission)
        task = task_from_mission(
            items, home_alt_amsl_m=self._home[2], autopilot=self.v.autopilot, sysid=sysid
        )
        if self.frame is None:
            self.frame = LocalFrame(Home(*self._home))
        self._finish = task.finish if task.finish != "none" else "land"
        geo = np.array(task.pois)
        ned = self.frame.to_ned(geo[:, 0], geo[:, 1], geo[:, 2])
        self._task = [p for p in ned]
        self._task_geo = [(float(g[0]), float(g[1]), float(g[2])) for g in geo]
        self._anchor = self._task_geo[-1]
        self.result.pois_assigned = len(self._task)
        self._home_ned = self.frame.to_ned(*self._home)
        alt = cfg.takeoff_alt_m or task.takeoff_alt_m or 5.0
        self._takeoff_alt_m = float(alt)
        self._cruise_down_m = float(self._home_ned[2] - alt)
        self._emit(
            "state",
            f"task: {len(self._task)} PoI, then {self._finish}; take-off to "
            f"{alt:g} m ({'taken over early' if cfg.takeover_early else 'by the autopilot'});"
            f" autopilot {self.result.autopilot}, mode {mode}",
        )

    def _absorb_ekf(self, msg: Message) -> None:
        report = ekf_report(msg)
        if report is None:
            return
        problem = ekf_problem(report, ratio_max=self.cfg.ekf_ratio_max)
        if self._ekf_checked and problem != self._ekf_problem:
            # in flight the loop goes on (the autopilot's failsafes act on its EKF); it says so
            self.result.ekf_warnings += problem is not None
            self._emit(
                "warning", f"autopilot EKF: {problem}" if problem else "autopilot EKF healthy again"
            )
        self._ekf, self._ekf_problem = report, problem

    async def _check_ekf(self) -> None:
        """Before arming: the autopilot's own estimator must be fit to fly on
        (:mod:`mavswarm.onboard.autopilot_ekf`). Its report is asked for once a second; one
        that never comes (an autopilot that sends neither) is warned of and the flight goes on
        with the fix alone; one that does not become healthy within ``ekf_ready_wait_s`` of
        vehicle time refuses the flight."""
        cfg, sysid = self.cfg, self.sysid
        name = PX4_REPORT if self.v.autopilot == _PX4 else ARDUPILOT_REPORT
        with contextlib.suppress(ProtocolError):
            await self.v.set_message_interval(name, interval_s=1.0)
        with contextlib.suppress(LoopError):
            await self._wait_vehicle_s(lambda: self._ekf is not None, cfg.ekf_first_wait_s, name)
        if self._ekf is None:
            self._emit(
                "warning",
                f"no {name} in {cfg.ekf_first_wait_s:g} s: the autopilot's estimator is not"
                " checked, only its GPS fix",
            )
            return
        if self._ekf_problem is not None:
            self._emit("state", f"waiting for the autopilot's EKF ({self._ekf_problem})")
        with contextlib.suppress(LoopError):
            await self._wait_vehicle_s(
                lambda: self._ekf_problem is None, cfg.ekf_ready_wait_s, "a healthy EKF"
            )
        if self._ekf_problem is not None:
            raise PreflightRefused(
                sysid,
                "estimator",
                f"the autopilot's EKF is not fit to fly on after {cfg.ekf_ready_wait_s:g} s "
                f"({self._ekf_problem})",
            )
        self._ekf_checked = True
        self.result.ekf_checked = True

    async def _baro_reference(self) -> None:
        """Before arming, wait (``baro_ground_wait_s`` at most) for the barometer's ground
        reference: a few SCALED_PRESSURE samples on the known ground. Without them the
        flight's heights come from the GPS alone, and the loop says so."""
        cfg = self.cfg
        if not (cfg.use_baro and self._ground_down_m is not None):
            return
        with contextlib.suppress(LoopError):
            await self._wait_vehicle_s(
                lambda: self._baro.ref_n >= 3, cfg.baro_ground_wait_s, "a ground pressure"
            )
        if self._baro.ref_n == 0:
            self._emit(
                "warning",
                f"no barometer (SCALED_PRESSURE) on the ground in {cfg.baro_ground_wait_s:g} s:"
                " heights from the GPS alone",
            )

    async def _take_off(self) -> None:
        """Arm and take off to the cruise altitude. An autopilot flies its take-off holding its
        own GPS position, blind to the swarm: the drones spawn a few metres apart and each hold
        drifts with its GPS error (1.5 m sigma, correlated over seconds); a climb to 10 m by
        the autopilots brought neighbours into contact (16 and 32 drones on the stub). So with
        ``takeover_early`` the loop takes control early and climbs the rest itself, under its
        safety filter. ArduCopter: the GUIDED take-off is handed over ``takeover_after_s``
        after its ack once the vehicle reports leaving the ground (velocity setpoints replace
        the take-off); a short take-off does not work, it ends at once on a noisy altitude
        (the stub's GPS altitude, 2.25 m sigma) and the vehicle, still on the ground, is
        "landed" and disarms. PX4: armed only; it lifts off in OFFBOARD under the loop's first
        setpoints (a short AUTO.TAKEOFF ends the same way, NAV_MC_ALT_RAD)."""
        v, alt = self.v, self._takeoff_alt_m
        airborne = v.armed and self._relative_alt_m > 1.0
        if not airborne:
            await self._baro_reference()
        self._takeoff_sent_s = self.clock.now()
        low = self.cfg.takeover_early
        if v.autopilot == _PX4 and low and not airborne:
            # arm, stream zero velocity, let _engage switch to OFFBOARD and the ticks climb
            self._stream_since_s = self.clock.now()
            self.sender.set_velocity((0.0, 0.0, 0.0))
            await self._retry(v.arm)
            return
        if not airborne:
            if v.autopilot == _ARDU and v.mode != "GUIDED":
                await self._retry(lambda: v.set_mode("GUIDED"))
            await self._retry(v.arm)
            await self._retry(lambda: v.takeoff(alt))
            self._takeoff_sent_s = self.clock.now()  # the disarm watch counts from the ack
        for attempt in range(3):
            try:
                await self._wait_vehicle_s(
                    self._took_off, self.cfg.takeoff_timeout_s, f"take-off to {alt:g} m"
                )
                return
            except _Disarmed:
                # the autopilot saw a touchdown and disarmed (a noisy altitude can do that
                # right after lift-off): arm and take off again, twice at most
                if attempt == 2:
                    raise LoopError(
                        self.sysid, "the vehicle disarmed during take-off, 3 times"
                    ) from None
                self._emit("warning", "disarmed during take-off: trying again")
                self._alt_ok_since = None
                await asyncio.sleep(self.clock.wall_delay(1.0))
                # a vehicle disarmed above the ground falls first: ArduCopter refuses a
                # take-off while it is not landed ("Takeoff: already flying", FAILED)
                with contextlib.suppress(LoopError):
                    await self._wait_vehicle_s(
                        lambda: self._landed_state == mav.MAV_LANDED_STATE_ON_GROUND,
                        5.0,
                        "the vehicle on the ground",
                    )
                self._takeoff_sent_s = self.clock.now()
                if v.autopilot == _ARDU and v.mode != "GUIDED":
                    await self._retry(lambda: v.set_mode("GUIDED"))
                await self._retry(v.arm)
                await self._retry(lambda: v.takeoff(alt))
                self._takeoff_sent_s = self.clock.now()

    def _took_off(self) -> bool:
        """Take-off done: PX4 has left AUTO.TAKEOFF by itself (it does at the altitude);
        ArduCopter is in the air and has reported an altitude within 1 m of the target, or has
        climbed for as long as 1 m/s would need (the reported altitude carries the GPS error:
        metres of noise at 1.5 m GPS sigma); then 1 s of vehicle time to settle. Raises
        ``_Disarmed`` when the vehicle disarmed after the take-off command."""
        now = self.clock.now()
        # disarmed, and on the ground by EXTENDED_SYS_STATE when the vehicle reports it: the
        # armed flag comes from HEARTBEAT, and with many vehicles on a busy machine a stale one
        # read "disarmed" while the vehicle climbed (the re-take-off was then refused as
        # "already flying": every ArduCopter of a 32-drone flight)
        on_ground = self._landed_state in (
            mav.MAV_LANDED_STATE_ON_GROUND,
            mav.MAV_LANDED_STATE_UNDEFINED,
        )
        if not self.v.armed and on_ground and now - self._takeoff_sent_s > 1.5:
            raise _Disarmed
        if self._landed_state == mav.MAV_LANDED_STATE_ON_GROUND:
            return False
        low = self.cfg.takeover_early
        if self._alt_ok_since is None and low:
            # hand over early in the climb (the loop climbs the rest): leaving the ground
            leaving = self._landed_state in (
                mav.MAV_LANDED_STATE_TAKEOFF,
                mav.MAV_LANDED_STATE_IN_AIR,
            )
            return leaving and now - self._takeoff_sent_s >= self.cfg.takeover_after_s
        if self._alt_ok_since is None:
            if self.v.autopilot == _PX4:
                reached = (
                    self.v.mode != "AUTO.TAKEOFF"
                    and self._relative_alt_m > 0.5 * self._takeoff_alt_m
                )
            else:
                # or climbing for as long as 1 m/s would need, GPS noise or not
                reached = self._landed_state == mav.MAV_LANDED_STATE_IN_AIR and (
                    self._relative_alt_m >= self._takeoff_alt_m - 1.0
                    or now - self._takeoff_sent_s > self._takeoff_alt_m / 1.0 + 2.0
                )
            if reached:
                self._alt_ok_since = now
            return False
        return now - self._alt_ok_since >= 1.0

    async def _engage(self) -> None:
        v = self.v
        if v.autopilot == _PX4:
            # PX4 enters OFFBOARD only with a live setpoint stream: hold still for a while
            self.sender.set_velocity((0.0, 0.0, 0.0))
            # (streaming since the take-off with takeover_early; else from now)
            streamed = max(0.0, self.clock.now() - self._stream_since_s)
            if streamed < self.cfg.offboard_warmup_s:
                await self._stream_for(self.cfg.offboard_warmup_s - streamed)
            for attempt in range(3):
                try:
                    await self._retry(lambda: v.set_mode("OFFBOARD"))
                    break
                except CommandFailed as exc:
                    # PX4 refuses while it does not see a live stream (a busy machine can
                    # delay the sender's first setpoints); keep streaming, then ask again
                    if exc.result != mav.MAV_RESULT_TEMPORARILY_REJECTED or attempt == 2:
                        raise
                    self._emit("warning", "OFFBOARD temporarily rejected: streaming longer")
                    await self._stream_for(self.cfg.offboard_warmup_s)
            want = "OFFBOARD"
        else:
            if v.mode != "GUIDED":
                await self._retry(lambda: v.set_mode("GUIDED"))
            want = "GUIDED"
            self.sender.set_velocity((0.0, 0.0, 0.0))
        # the ack comes before the next HEARTBEAT: watch for changes only once it shows ours
        await self._wait_vehicle_s(lambda: v.mode == want, 5.0, f"the HEARTBEAT to show {want}")
        self._control_mode = want
        self._check_mode()

    async def _stream_for(self, seconds: float) -> None:
        """Let the sender stream its latest setpoint for ``seconds`` of vehicle time."""
        t0 = self.clock.now()
        await self._wait_vehicle_s(
            lambda: self.clock.now() - t0 >= seconds, seconds + 5.0, "the setpoint warm-up"
        )

    async def _fly(self) -> None:
        """Wait while the ticks fly the task; returns when every PoI is mapped and the return
        leg (RTL) is done."""
        await self._wait_vehicle_s(
            lambda: self.state is LoopState.LANDING, self.cfg.flight_timeout_s, "the task to finish"
        )

    async def _land(self) -> None:
        self._expect_mode_change = True
        self.sender.set_velocity((0.0, 0.0, 0.0))
        await self._retry(self.v.land)
        await self.sender.stop()
        await self._wait_vehicle_s(
            lambda: not self.v.armed, self.cfg.landing_timeout_s, "landing and disarm"
        )

    # -- estimation --------------------------------------------------------------------------

    def _estimate(self, msg: Message) -> None:
        """Fuse one GLOBAL_POSITION_INT into both filters (:mod:`.fusion`); runs on every
        position message from the pre-flight checks on, so the filter has converged when the
        loop takes control."""
        if self.frame is None:
            return
        cfg = self.cfg
        ecfg = cfg.estimator
        t = msg.time_boot_ms / 1000.0
        fix = fusion.Fix.of(
            t,
            self.frame.to_ned(msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0),
            np.array([msg.vx, msg.vy, msg.vz], dtype=float) / 100.0,
            self._h_acc_m,
            self._v_acc_m,
            self._vel_acc_m_s,
        )
        ground = self._ground_down_m if self._on_known_ground() else None
        baro = None
        if ground is None and self._est is not None:
            vd = float(self._est.x[5])
            baro = est.baro_height(self._baro, t, vd, cfg.baro_max_age_s)
        fused = fusion.fuse_fix(self._est, fix, ecfg, ground_down_m=ground, baro_m=baro)
        self._est = fused.state
        self.result.fix_restarts += fused.restarted
        if fused.baro_fused is not None:
            self.result.baro_fused += fused.baro_fused
            self.result.baro_rejected += not fused.baro_fused
        if cfg.integrity_check and len(self.world.boxes_ned_m):
            self._gps_est = fusion.fuse_gps(
                self._gps_est, fix, ecfg, ground_down_m=ground, baro_m=baro
            )
            check = fusion.check_integrity(self._est, self._gps_est, cfg.integrity_reset_k)
            self._est, self._integrity_sigma_m = check.state, check.sigma_m
            self.result.integrity_resets += check.reset
        if baro is not None:
            self._baro = self._baro._replace(fused_t_s=self._baro.t_s)
        self._raw, self._raw_vel = fix.pos_ned_m, fix.vel_ned_m_s
        self._raw_sigma = fix.h_acc_m

    def _ignore_scan(self, msg: Message) -> None:
        """An OBSTACLE_DISTANCE whose sectors have no bearing (:func:`rf.scan_layout`):
        counted, and named once per flight."""
        self.result.scans_ignored += 1
        if self.result.scans_ignored == 1:
            self._emit(
                "warning",
                f"OBSTACLE_DISTANCE ignored: frame {msg.frame}, increment {msg.increment}, "
                f"increment_f {msg.increment_f}, angle_offset {msg.angle_offset} (supported: "
                "MAV_FRAME_BODY_FRD, MAV_FRAME_GLOBAL or MAV_FRAME_LOCAL_NED with a finite, "
                "non-zero increment)",
            )

    def _scan_time_s(self, msg: Message) -> float:
        """When a scan was taken, in vehicle time: its ``time_usec`` when that is time since
        boot (it is close to the vehicle clock), else (UNIX time, or no clock yet) the time of
        receipt."""
        if not self.clock.started:
            return -math.inf
        now = self.clock.now()
        t = msg.time_usec / 1e6
        return t if now - 5.0 <= t <= now + 0.5 else now

    def _fuse_scan(self, scan: Message, t_s: float) -> None:
        """Fuse one OBSTACLE_DISTANCE against the known boxes at the time it was taken.
        A scan measures from where the vehicle was then: fused later (at the next position
        message, up to a tick and the queueing delay after it) it would be off by the distance
        flown since, along the direction of flight, a bias the range rows' 0.1 m noise does
        not allow for (measured: filtered errors of 0.4-1.2 m RMS in flight with a sigma of
        0.1 m, against 0.01 m when the same scans are fused at their own time)."""
        if self._est is None or not len(self.world.boxes_ned_m) or not math.isfinite(t_s):
            return
        ecfg = self.cfg.estimator
        lay = self._ranges_layout
        ranges, bearings = rf.ranges_from_obstacle_distance(
            scan.distances[: lay.sectors],
            lay.increment_deg,
            lay.offset_deg,
            scan.min_distance,
            scan.max_distance,
            self._yaw_rad if lay.from_heading else 0.0,
        )
        s = est.predict(self._est, t_s, ecfg)  # a no-op for a scan older than the state
        occ, occ_r = self._occluders(s, float(scan.max_distance) / 100.0)
        s, _ = rf.update_ranges(
            s,
            ranges,
            bearings,
            self.world.boxes_ned_m,
            ecfg,
            sector_width_rad=math.radians(abs(lay.increment_deg)),
            occluders_ne_m=occ,
            occluder_radius_m=occ_r,
            range_max_m=float(scan.max_distance) / 100.0,
        )
        self._est = s

    def _occluders(
        self, s: est.EstimatorState, range_max_m: float
    ) -> tuple[FloatArray | None, FloatArray | None]:
        """The other drones the range sensor may see, as discs for :func:`rf.occluded`
        (:func:`.surroundings.occluders` of the live bus poses)."""
        if self.frame is None:
            return None, None
        return around.occluders(
            self._bus_poses(), self.frame, s, range_max_m, self.cfg, time.time()
        )

    # -- the control tick --------------------------------------------------------------------

    async def _tick(self, msg: Message) -> None:
        if self.sender.stopped or self._est is None:
            return
        assert self.frame is not None
        cfg = self.cfg
        c0 = time.thread_time()
        t = msg.time_boot_ms / 1000.0
        raw = self._raw
        if cfg.use_filter:
            pos = est.position_ned_m(self._est)
            v_now = est.velocity_ned_m_s(self._est)
            sigma = max(est.position_sigma_m(self._est), self._integrity_sigma_m)
        else:
            pos, v_now, sigma = raw, self._raw_vel, self._raw_sigma
        self._pos, self._vel, self._sigma = pos, v_now, sigma
        if self._prev_pos is not None:
            step = pos - self._prev_pos
            self.result.distance_m += math.sqrt(float(step @ step))
        self._prev_pos = pos
        if cfg.record_track:
            self.result.track_t_s.append(t)
            self.result.track_raw_ned_m.append((float(raw[0]), float(raw[1]), float(raw[2])))
            e = est.position_ned_m(self._est)
            self.result.track_est_ned_m.append((float(e[0]), float(e[1]), float(e[2])))
            self.result.track_sigma_m.append(float(sigma))

        # the shared state: PoI others mapped, lost drones, neighbours
        changed = self._absorb_mapped()
        changed |= self._absorb_lost()
        # the command acts after this tick's delay and the autopilot's velocity response:
        # plan from where the vehicle will be by then (and the neighbours with it)
        lag = self.clock.now() - t
        lead = cfg.actuation_lag_s + min(max(lag, 0.0), cfg.stale_pose_s)
        neighbours, sep = self._neighbours(pos, v_now, sigma, lead)
        self.result.min_neighbour_sep_m = min(self.result.min_neighbour_sep_m, sep)
        ranges = self._range_points(pos, v_now, t, sigma)
        newly = self._check_arrival(pos, t)
        newly += self._check_blocked(pos, t)
        goal = self._current_goal()
        # this command stays until the next tick: as long as the recent intervals, when the
        # loop falls behind (a busy process skips to the newest position)
        if math.isfinite(self._last_tick_t) and t > self._last_tick_t:
            self._tick_gaps.append(t - self._last_tick_t)
        self._last_tick_t = t
        hold = min(max(self._tick_gaps, default=0.0), cfg.stale_pose_s)
        if goal is None:
            velocity = np.zeros(3)
        else:
            inputs = pl.PlannerInputs(
                pos_ned_m=pos + v_now * lead,
                vel_ned_m_s=v_now,
                pos_sigma_m=sigma,
                goal_ned_m=goal,
                range_points_ned_m=ranges,
                neighbours=tuple(neighbours),
                hold_s=hold,
            )
            if self._plan_state is None:
                self._plan_state = pl.PlannerState()
            self._plan_state, velocity, info = navfield.plan(
                self._plan_state, inputs, self.world, cfg.planner, self._rng
            )
            if info.filtered:
                self.result.filter_changed += 1
            if info.turned:
                self.result.deadlock_turns += 1
            if info.detour:
                self.result.detours += 1
        # stale pose: this position is old (queued), command zero rather than act on it
        self.result.tick_lag_s.append(lag)
        if lag > cfg.stale_pose_s:
            velocity = np.zeros(3)
            self.result.stale_ticks += 1
        if (
            cfg.takeover_early
            and self.v.autopilot == _PX4
            and self._landed_state
            in (
                mav.MAV_LANDED_STATE_ON_GROUND,
                mav.MAV_LANDED_STATE_TAKEOFF,
            )
        ):
            # lifting off in OFFBOARD (see _take_off): straight up until the vehicle reports
            # itself in the air, no dragging along the ground
            velocity = np.array([0.0, 0.0, min(float(velocity[2]), -0.5)])
        self.sender.set_velocity(velocity)
        if cfg.record_track:
            self.result.track_cmd_ned_m_s.append(
                (float(velocity[0]), float(velocity[1]), float(velocity[2]))
            )
            self.result.track_range_points.append(len(ranges))
        self.result.ticks += 1
        # this tick's work: planning here, and the estimator's since the last tick
        self.result.tick_cpu_s.append(time.thread_time() - c0 + self._est_cpu_s)
        self._est_cpu_s = 0.0

        # IO after the decision
        await self._publish_pose(pos, v_now, sigma)
        for p_geo in newly:
            with contextlib.suppress(Exception):
                await self.bus.publish_mapped(
                    MappedMsg(
                        sysid=self.sysid,
                        t_unix_s=time.time(),
                        lat_deg=p_geo[0],
                        lon_deg=p_geo[1],
                        alt_amsl_m=p_geo[2],
                    )
                )
        if newly or changed:
            await self._publish_state()

    async def _publish_pose(self, pos: FloatArray, vel: FloatArray, sigma: float) -> None:
        assert self.frame is not None
        lat, lon, alt = self.frame.to_geodetic(pos)
        with contextlib.suppress(Exception):  # best effort: the bus never stops the loop
            await self.bus.publish_pose(
                PoseMsg(
                    sysid=self.sysid,
                    t_unix_s=time.time(),
                    lat_deg=float(lat),
                    lon_deg=float(lon),
                    alt_amsl_m=float(alt),
                    vel_ned_m_s=(float(vel[0]), float(vel[1]), float(vel[2])),
                    sigma_m=float(sigma),
                )
            )

    # -- PoI bookkeeping ---------------------------------------------------------------------

    def _current_goal(self) -> FloatArray | None:
        if self._task:
            return self._task[0]
        if self.state is LoopState.FLYING:
            # every PoI done: the mission's end
            if self._finish == "rtl":
                self.state = self.result.state = LoopState.RETURNING
                self._emit("state", "returning home under the planner")
                asyncio.get_running_loop().create_task(self._publish_state())
            elif self._descent_goal is None and not self._start_descent(self._pos[:2]):
                return None
        if self._descent_goal is not None:
            # the loop's own descent (LoopConfig.land_handover_alt_m), then the autopilot's LAND
            if self._descent_done():
                self.state = self.result.state = LoopState.LANDING
                return None
            return self._descent_goal
        if self.state is LoopState.RETURNING:
            home = np.array([self._home_ned[0], self._home_ned[1], self._cruise_down_m])
            if float(np.linalg.norm(self._pos[:2] - home[:2])) <= self.cfg.gamma_m:
                return self._descent_goal if self._start_descent(home[:2]) else None
            return home
        return None

    def _descent_done(self) -> bool:
        """The loop's descent is over once the vehicle is at the handover height *and* over
        the landing point (within ``land_handover_radius_m``): the autopilot's LAND holds
        where it starts, so a vehicle that the filter pushed aside (a neighbour landing at the
        next home, 4 m away, with margins of 4 m) would land beside its home, where the next
        one comes down (a 32-drone flight: a PX4 landed on an ArduCopter that had landed 3 m
        off its home). After ``land_handover_wait_s`` at the height it hands over anyway."""
        goal = self._descent_goal
        assert goal is not None
        if float(self._pos[2]) < float(goal[2]) - 0.5:
            self._at_handover_since = None
            return False
        off = math.hypot(float(self._pos[0] - goal[0]), float(self._pos[1] - goal[1]))
        if off <= self.cfg.land_handover_radius_m:
            return True
        now = self.clock.now()
        if not math.isfinite(now):
            return False
        if self._at_handover_since is None:
            self._at_handover_since = now
        return now - self._at_handover_since >= self.cfg.land_handover_wait_s

    def _start_descent(self, over_ne_m: FloatArray) -> bool:
        """Begin the loop's descent over ``over_ne_m`` (True), or hand over to LAND at once when
        ``land_handover_alt_m`` is 0 (False). The height is above home's ground (a flat-ground
        assumption, as the autopilots' own relative altitudes make)."""
        h = self.cfg.land_handover_alt_m
        if not h > 0:
            self.state = self.result.state = LoopState.LANDING
            return False
        n, e = float(over_ne_m[0]), float(over_ne_m[1])
        self._descent_goal = np.array([n, e, float(self._home_ned[2]) - h])
        self._emit("state", f"descending to {h:g} m under the planner before landing")
        return True

    def _pop_entry(self, k: int) -> tuple[FloatArray, tuple[float, float, float]]:
        self._extra.discard(id(self._task[k]))
        return self._task.pop(k), self._task_geo.pop(k)

    def _check_arrival(self, pos: FloatArray, t: float) -> list[tuple[float, float, float]]:
        """Map the current PoI when the estimate ``pos`` is within the arrival radius:
        ``gamma_m`` less a margin for the estimate's own error
        (:func:`~mavswarm.onboard.task.arrival_radius_m` with this tick's sigma: the horizontal
        one the planner uses, integrity bound included, and the filter's vertical one, or the
        raw fix's accuracies without the filter), so that the vehicle itself, not only its
        estimate, comes within ``gamma_m``.

        An estimate whose horizontal 1-sigma radius exceeds ``arrival_defer_sigma_frac *
        gamma_m`` cannot tell whether the vehicle is within ``gamma_m`` at all (the GPS-only
        filter just after take-off, before any range scan sees the map). Such an arrival is
        **deferred** once per PoI when another PoI is left: the PoI moves behind the next one,
        to be mapped on the way back when the range rows have improved the estimate; otherwise
        it is mapped with the bounded margin. Only the horizontal sigma defers: nothing on the
        way improves the vertical one (GPS and the true vertical velocity only)."""
        cfg = self.cfg
        if cfg.use_filter and self._est is not None:
            sigma_v = math.sqrt(max(float(self._est.P[2, 2]), 0.0))
            if t - self._baro.fused_t_s < 1.0:
                # the filter averages the barometer as white noise; its drift does not
                # average out, so the height is no better than one reading
                sigma_v = max(sigma_v, cfg.estimator.baro_sigma_m)
        else:
            h_acc = self._raw_sigma
            sigma_v = self._v_acc_m if math.isfinite(self._v_acc_m) else 1.5 * h_acc
        radius = arrival_radius_m(
            cfg.gamma_m,
            self._sigma,
            sigma_v,
            sigma_k=cfg.arrival_sigma_k,
            max_frac=cfg.arrival_margin_max_frac,
        )
        newly: list[tuple[float, float, float]] = []
        while self._task and math.dist(self._task[0].tolist(), pos.tolist()) <= radius:
            g0 = self._task_geo[0]
            if (
                self._sigma > cfg.arrival_defer_sigma_frac * cfg.gamma_m
                and len(self._task) > 1
                and g0 not in self._deferred
            ):
                self._deferred.add(g0)
                self._task[0], self._task[1] = self._task[1], self._task[0]
                self._task_geo[0], self._task_geo[1] = self._task_geo[1], g0
                self._plan_state = None
                self._blocked_since = None
                p = self._task[1]
                self._emit(
                    "deferred",
                    f"PoI ({p[0]:.1f}, {p[1]:.1f}) deferred behind the next one: "
                    f"horizontal position sigma {self._sigma:.2f} m",
                )
                continue
            p, g = self._pop_entry(0)
            self.result.mapped.append((t, (float(p[0]), float(p[1]), float(p[2]))))
            self.result.t_last_mapped_s = t
            newly.append(g)
            self._plan_state = None  # a new leg
            self._emit("mapped", f"PoI ({p[0]:.1f}, {p[1]:.1f}) mapped; {len(self._task)} left")
        return newly

    def _check_blocked(self, pos: FloatArray, t: float) -> list[tuple[float, float, float]]:
        """The rule for a PoI that something occupies (a lost drone hovering where its
        autopilot stopped it, an obstacle the map does not have): the safety filter keeps this
        vehicle ``obstacle_clearance_m`` plus the tick's margin from it, so it may never get
        within ``gamma_m``. The PoI is then **mapped from where the vehicle is** (reported as
        such, never dropped silently) when, for ``blocked_after_s`` of vehicle time without
        getting 0.3 m closer, the vehicle has been within ``gamma_m + blocked_reach_m``
        (horizontally) of it and an occupant is evident within ``blocked_reach_m`` of it: a
        range return no known box explains, or the last pose of a lost vehicle (with the
        drift its last reported velocity allows until an autopilot's failsafe stops it,
        ``lost_drift_s``, plus 1 m)."""
        cfg = self.cfg
        if not self._task:
            self._blocked_since = None
            return []
        goal = self._task[0]
        dh = math.hypot(float(goal[0] - pos[0]), float(goal[1] - pos[1]))
        reach = cfg.blocked_reach_m
        why = None
        if dh <= cfg.gamma_m + reach:
            lost = (self._last_seen(sid) for sid in sorted(self.bus.lost()))
            why = around.occupant(
                goal, self._unexplained, [nb for nb in lost if nb is not None], reach, cfg
            )
        if why is None:
            self._blocked_since = None
            return []
        if self._blocked_since is None or dh < self._blocked_best_m - 0.3:
            self._blocked_since, self._blocked_best_m = t, dh
            return []
        if t - self._blocked_since < cfg.blocked_after_s:
            return []
        self._blocked_since = None
        p, g = self._pop_entry(0)
        self.result.mapped.append((t, (float(p[0]), float(p[1]), float(p[2]))))
        self.result.mapped_blocked += 1
        self.result.t_last_mapped_s = t
        self._plan_state = None
        self._emit(
            "mapped",
            f"PoI ({p[0]:.1f}, {p[1]:.1f}) mapped from {dh:.1f} m: {why} "
            f"occupies it (within {reach:g} m); {len(self._task)} left",
        )
        return [g]

    # -- the swarm's state -------------------------------------------------------------------

    def _absorb_mapped(self) -> bool:
        """Drop PoI that another drone mapped (within ``gamma_m`` horizontally)."""
        mapped = self.bus.mapped()
        if len(mapped) == self._mapped_seen or not self._task:
            self._mapped_seen = len(mapped)
            return False
        self._mapped_seen = len(mapped)
        others = [m for m in mapped if m.sysid != self.sysid]
        if not others:
            return False
        assert self.frame is not None
        pts = self.frame.to_ned(
            np.array([m.lat_deg for m in others]),
            np.array([m.lon_deg for m in others]),
            np.array([m.alt_amsl_m for m in others]),
        )
        task = np.array(self._task)
        d = np.linalg.norm(task[:, None, :2] - pts[None, :, :2], axis=2).min(axis=1)
        gone = [k for k in range(len(task)) if d[k] <= self.cfg.gamma_m]
        if not gone:
            return False
        if gone[0] == 0:
            self._plan_state = None
        for k in reversed(gone):
            p, _ = self._pop_entry(k)
            self.result.skipped += 1
            self._emit("skipped", f"PoI ({p[0]:.1f}, {p[1]:.1f}) mapped by another drone")
        return True

    def _my_state(self) -> StateMsg:
        return StateMsg(
            sysid=self.sysid,
            t_unix_s=time.time(),
            status=BUS_STATUS[self.state],
            pois=tuple(self._task_geo),
            anchor=self._anchor,
        )

    def _absorb_lost(self) -> bool:
        """Take over the PoI of drones that dropped out, by the shared take-over rule
        (:func:`mavswarm.onboard.takeover.reassign`: every survivor computes the same split;
        a new evaluation replaces this vehicle's previous take-over list)."""
        if self._takeover is None or self.state is not LoopState.FLYING:
            return False
        # who dropped out follows from the others' states and who is lost (this vehicle is
        # flying, so a survivor): nothing to decide while neither changed
        lost = self.bus.lost()
        seen = (self.bus.revision, lost)
        if seen == self._lost_inputs:
            return False
        self._lost_inputs = seen
        states = dict(self.bus.states())
        states[self.sysid] = self._my_state()
        dropped, survivors = split_swarm(states, lost)
        key = frozenset(s for s, m in dropped.items() if m.pois)
        if key == self._lost_seen or self.sysid not in survivors:
            return False
        self._lost_seen = key
        if not key:
            return False
        assert self.frame is not None
        plan = self._takeover(
            {s: dropped[s] for s in key},
            survivors,
            self.bus.mapped(),
            gamma_m=self.cfg.gamma_m,
            home=self.frame.home,
        )
        add = [tuple(map(float, g)) for g in plan.get(self.sysid, ())]
        # replace the previous take-over list (the rule gives the complete list)
        for k in reversed(range(len(self._task))):
            if id(self._task[k]) in self._extra:
                self._pop_entry(k)
        have = {tuple(round(c, 7) for c in g) for g in self._task_geo}
        added = [g for g in add if tuple(round(c, 7) for c in g) not in have]
        if added:
            geo = np.array(added)
            ned = self.frame.to_ned(geo[:, 0], geo[:, 1], geo[:, 2])
            for p, g in zip(ned, added, strict=True):
                self._task.append(p)
                self._task_geo.append(g)  # type: ignore[arg-type]
                self._extra.add(id(p))
            if len(self._task) == len(added):
                self._plan_state = None
        self.result.pois_taken_over = max(self.result.pois_taken_over, len(added))
        self._emit(
            "takeover", f"vehicle(s) {sorted(key)} dropped out: {len(added)} of their PoI are mine"
        )
        return True

    # -- the surroundings --------------------------------------------------------------------

    def _neighbours(
        self, pos: FloatArray, vel: FloatArray, sigma_m: float, lead_s: float
    ) -> tuple[list[pl.Neighbour], float]:
        """The neighbours that can matter this tick, and the distance to the nearest live one
        (inf: none): :func:`.surroundings.neighbours` of the bus's live poses. Every live pose
        is kept as the last seen of its vehicle."""
        poses = self._bus_poses()
        if not poses:
            return [], math.inf
        self._last_pose.update((p.sysid, p) for p in poses)  # where a lost one was last seen
        assert self.frame is not None
        return around.neighbours(
            poses, self.frame, pos, vel, sigma_m, lead_s, self.cfg, time.time()
        )

    def _bus_poses(self) -> list[PoseMsg]:
        """The other vehicles' live poses on the bus."""
        me = self.sysid
        return [
            p for p in self.bus.neighbours(max_age_s=self.cfg.neighbour_max_age_s) if p.sysid != me
        ]

    def _last_seen(self, sysid: int) -> pl.Neighbour | None:
        """The last pose of a vehicle on the bus (a lost one's: where it was last seen), in
        this loop's frame."""
        p = self._last_pose.get(sysid)
        if p is None or self.frame is None:
            return None
        return around.placed(p, self.frame, time.time())

    def _range_points(
        self, pos: FloatArray, vel: FloatArray, t_s: float, sigma_m: float = 0.0
    ) -> FloatArray:
        """The newest OBSTACLE_DISTANCE's returns as world NED points
        (:func:`.surroundings.range_points`: about where the scan was taken, those no known box
        explains pulled in and kept in ``_unexplained``); none from a scan older than
        ``stale_pose_s``."""
        m = self._ranges
        age = t_s - self._ranges_t_s
        self._unexplained = around.NO_POINTS
        if m is None or not age <= self.cfg.stale_pose_s:
            return np.zeros((0, 3))
        rays = self._scan_rays(m)
        if rays is None:
            return np.zeros((0, 3))
        heading = self._yaw_rad if self._ranges_layout.from_heading else 0.0
        pts, self._unexplained = around.range_points(
            rays, heading, pos, vel, age, self.world.boxes_ned_m, self.cfg, sigma_m
        )
        return pts

    def _scan_rays(self, m: Message) -> tuple[FloatArray, FloatArray] | None:
        """:func:`.surroundings.scan_rays` of one OBSTACLE_DISTANCE, decoded once per message
        (a scan serves every tick until the next, two at the 5 Hz scan rate)."""
        hit = self._scan_cache
        if hit is not None and hit[0] is m:
            return hit[1]
        rays = around.scan_rays(m, self._ranges_layout)
        self._scan_cache = (m, rays)
        return rays


class _HandedBack(Exception):
    pass


class _LinkLost(Exception):
    pass


class _Disarmed(Exception):
    pass
