"""The onboard loop's public types: its errors, its states (and the bus status of each), the
modes it may take a vehicle over from, its settings, the events it reports and its result.
The loop itself: :mod:`mavswarm.onboard.loop`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavswarm.errors import MavswarmError
from mavswarm.onboard import estimator as est
from mavswarm.onboard import planner as pl


class LoopError(MavswarmError):
    """The onboard loop could not do its job; ``sysid`` names the vehicle."""

    def __init__(self, sysid: int, problem: str) -> None:
        self.sysid = sysid
        self.problem = problem
        super().__init__(f"vehicle {sysid}: {problem}")


class PreflightRefused(LoopError):
    """The loop refused to start. ``reason`` is one of ``no-fix``, ``estimator``, ``no-home``,
    ``mode``, ``no-mission``, ``no-telemetry``; ``detail`` says what it saw."""

    def __init__(self, sysid: int, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(sysid, f"refusing to start ({reason}): {detail}")


class LoopState(enum.Enum):
    CHECKING = "checking"
    REFUSED = "refused"
    TAKING_OFF = "taking-off"
    ENGAGING = "engaging"
    FLYING = "flying"
    RETURNING = "returning"
    LANDING = "landing"
    DONE = "done"
    HANDED_BACK = "handed-back"
    LINK_LOST = "link-lost"
    FAILED = "failed"


# the bus status of each loop state (docs/bus.md)
BUS_STATUS = {
    LoopState.CHECKING: "starting",
    LoopState.TAKING_OFF: "starting",
    LoopState.ENGAGING: "starting",
    LoopState.FLYING: "flying",
    LoopState.RETURNING: "returning",
    LoopState.LANDING: "returning",
    LoopState.DONE: "done",
    LoopState.REFUSED: "failed",
    LoopState.HANDED_BACK: "failed",
    LoopState.LINK_LOST: "failed",
    LoopState.FAILED: "failed",
}


# modes the loop may take a vehicle over from (it never takes a vehicle out of a mission, a
# return or a landing somebody else started)
ARDUPILOT_TAKEOVER_MODES = frozenset(
    {"STABILIZE", "ALT_HOLD", "LOITER", "GUIDED", "POSHOLD", "BRAKE"}
)


PX4_TAKEOVER_MODES = frozenset(
    {"AUTO.LOITER", "AUTO.READY", "POSCTL", "ALTCTL", "MANUAL", "OFFBOARD"}
)


@dataclass(frozen=True)
class LoopConfig:
    """Settings of one vehicle's loop (times in vehicle seconds unless named ``_wall_s``)."""

    # a PoI is reached when the vehicle is within gamma_m of it; the loop counts it mapped
    # when its estimate is within gamma_m less a margin for the estimate's error:
    # arrival_sigma_k times its 1-sigma 3D radius, at most arrival_margin_max_frac * gamma_m
    # (mavswarm.onboard.task.arrival_radius_m)
    gamma_m: float = 1.0
    arrival_sigma_k: float = 1.0
    arrival_margin_max_frac: float = 0.5
    # an estimate with a horizontal 1-sigma radius above this * gamma_m defers the PoI once
    # (behind the next one) instead of mapping it (VehicleLoop._check_arrival)
    arrival_defer_sigma_frac: float = 1.0
    setpoint_rate_hz: float = 20.0
    offboard_warmup_s: float = 1.5  # PX4: setpoints streamed before asking for OFFBOARD
    stale_pose_s: float = 1.0  # no position for this long: command zero velocity
    link_lost_s: float = 3.0  # no message at all for this long: stop sending
    neighbour_max_age_s: float = 2.0  # bus poses older than this are ignored
    preflight_wait_s: float = 3.0  # time to collect fix/home telemetry before refusing
    # the autopilot's EKF report (EKF_STATUS_REPORT / ESTIMATOR_STATUS) before arming: the
    # first one within ekf_first_wait_s (else a warning, and the fix alone), healthy within
    # ekf_ready_wait_s (else refused); velocity and position ratios under ekf_ratio_max
    # (mavswarm.onboard.autopilot_ekf); all vehicle time
    ekf_check: bool = True
    ekf_first_wait_s: float = 4.0
    ekf_ready_wait_s: float = 30.0
    ekf_ratio_max: float = 0.8
    takeoff_timeout_s: float = 60.0
    landing_timeout_s: float = 90.0
    flight_timeout_s: float = 1800.0  # the whole task
    takeoff_alt_m: float | None = None  # default: the mission's NAV_TAKEOFF altitude, else 5
    use_filter: bool = True  # feed the filtered (else the raw) pose to the planner
    # the autopilot's velocity response (the stub: a first-order lag of 0.25 s, then its
    # acceleration limit): the planner and the safety filter act on the pose predicted this
    # far ahead (plus the tick's own delay), where the vehicle will be when the command acts
    actuation_lag_s: float = 0.3
    # a PoI something occupies is mapped from close by (VehicleLoop._check_blocked)
    blocked_reach_m: float = 1.5
    blocked_after_s: float = 3.0
    lost_drift_s: float = 3.0  # ArduCopter GUID_TIMEOUT's default (PX4 holds after 1 s)
    # the barometer (SCALED_PRESSURE, asked for every planner.dt_s) as a height: its pressure
    # altitude against the one it read on the ground before arming (the loop waits for it up
    # to baro_ground_wait_s), where the ground's height is known (``ground_down_m``);
    # VehicleLoop._absorb_baro. A sample older than
    # baro_max_age_s when a position comes is not fused
    use_baro: bool = True
    baro_max_age_s: float = 0.3
    baro_ground_wait_s: float = 2.0  # vehicle time, before arming, for the ground reference
    # a GPS + velocity filter beside the range-aided one checks it (see _check_integrity)
    integrity_check: bool = True
    integrity_reset_k: float = 3.0
    # one control tick per GLOBAL_POSITION_INT, asked for every planner.dt_s (10 Hz: the
    # autopilots' usual position rate; the setpoint sender repeats at setpoint_rate_hz)
    planner: pl.LocalPlannerConfig = field(default_factory=lambda: pl.LocalPlannerConfig(dt_s=0.1))
    estimator: est.EstimatorConfig = field(default_factory=est.EstimatorConfig)
    record_track: bool = True
    seed: int = 0
    # take control early in the climb and climb to the cruise altitude under the safety filter
    # (the autopilot holds its own noisy GPS position while it climbs by itself, and drones
    # spawned a few metres apart drift into each other; VehicleLoop._take_off): ArduCopter is
    # handed over ``takeover_after_s`` after its take-off's ack once it reports leaving the
    # ground, PX4 lifts off in OFFBOARD. On by default since the quiet-machine bench flights
    # (16 drones: 2 take-off contacts with the autopilots' climb, none taken over early; 32
    # drones: none in the take-off); under heavy other load on this 2-core machine the one
    # process flying 32 loops fell seconds behind with it (docs/onboard-estimation.md)
    takeover_early: bool = True
    takeover_after_s: float = 1.0
    # the mission's end: the loop itself descends to this height above the landing point
    # (home for RTL, the last PoI for LAND), under the planner and the safety filter, before
    # the autopilot's LAND takes over; an autopilot descending from cruise holds its own noisy
    # GPS position for the whole descent and drifts into neighbours landing next to it
    # (16-drone bench: 3.5 m drift in a 6 s AUTO.LAND; from 3 m, 1.6 m in a 2.7 s LAND onto
    # the drone landed next door in a 32-drone flight). 0: hand over at cruise altitude
    land_handover_alt_m: float = 1.0
    # ... and hands over only within this distance of the landing point (pushed aside by the
    # filter, it waits there), or after this long at the height in any case
    land_handover_radius_m: float = 1.0
    land_handover_wait_s: float = 20.0

    def __post_init__(self) -> None:
        for name in (
            "gamma_m",
            "setpoint_rate_hz",
            "stale_pose_s",
            "link_lost_s",
            "neighbour_max_age_s",
            "preflight_wait_s",
            "ekf_first_wait_s",
            "ekf_ready_wait_s",
            "ekf_ratio_max",
            "arrival_defer_sigma_frac",
            "land_handover_radius_m",
            "land_handover_wait_s",
            "baro_max_age_s",
            "baro_ground_wait_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"LoopConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.arrival_sigma_k < 0:
            raise ValueError(f"LoopConfig.arrival_sigma_k must be >= 0, got {self.arrival_sigma_k}")
        if not 0 <= self.arrival_margin_max_frac < 1:
            raise ValueError(
                "LoopConfig.arrival_margin_max_frac must lie in [0, 1), got "
                f"{self.arrival_margin_max_frac}"
            )
        if not (math.isfinite(self.land_handover_alt_m) and self.land_handover_alt_m >= 0):
            raise ValueError(
                f"LoopConfig.land_handover_alt_m must be a finite number >= 0, "
                f"got {self.land_handover_alt_m}"
            )


@dataclass(frozen=True)
class LoopEvent:
    """A progress report (the CLI prints these)."""

    sysid: int
    t_s: float  # vehicle time
    kind: str  # "state", "mapped", "deferred", "skipped", "takeover", "warning"
    text: str


@dataclass
class LoopResult:
    """What one loop did. Times are vehicle times (``time_boot_ms`` / 1000)."""

    sysid: int
    autopilot: str
    state: LoopState = LoopState.CHECKING
    reason: str = ""
    pois_assigned: int = 0
    pois_taken_over: int = 0
    mapped: list[tuple[float, tuple[float, float, float]]] = field(default_factory=list)
    skipped: int = 0  # mapped by another drone first
    t_control_s: float = math.nan  # when the loop took control
    t_last_mapped_s: float = math.nan
    t_end_s: float = math.nan
    distance_m: float = 0.0
    min_neighbour_sep_m: float = math.inf  # between estimates (truth is the simulator's)
    ticks: int = 0
    # compute per tick: CPU time of the thread (time.thread_time), the estimator work since
    # the last tick included
    tick_cpu_s: list[float] = field(default_factory=list)
    tick_lag_s: list[float] = field(default_factory=list)  # vehicle time: message -> tick
    filter_changed: int = 0  # ticks where the safety filter changed the planner's velocity
    deadlock_turns: int = 0  # ticks where the head-on deadlock rule turned the command
    detours: int = 0  # jams left by a detour round the neighbours (planner._detour)
    stale_ticks: int = 0
    integrity_resets: int = 0  # the range-aided estimate restarted from the GPS one
    scans_ignored: int = 0  # OBSTACLE_DISTANCE without a usable layout (frame, increment)
    fix_restarts: int = 0  # the estimator restarted on a fix after max_rejections drops
    baro_fused: int = 0  # barometric heights fused in the air
    ekf_checked: bool = False  # the autopilot's EKF report was seen healthy before arming
    ekf_warnings: int = 0  # in flight: warnings of an unfit EKF (each change of what is wrong)
    baro_rejected: int = 0  # ... and dropped by the gate
    mapped_blocked: int = 0  # of ``mapped``: from close by, something occupies the PoI
    setpoints_sent: int = 0
    track_t_s: list[float] = field(default_factory=list)
    track_raw_ned_m: list[tuple[float, float, float]] = field(default_factory=list)
    track_est_ned_m: list[tuple[float, float, float]] = field(default_factory=list)
    track_sigma_m: list[float] = field(default_factory=list)  # the sigma used (margins)
    track_cmd_ned_m_s: list[tuple[float, float, float]] = field(default_factory=list)
    track_range_points: list[int] = field(default_factory=list)  # returns given the planner

    @property
    def ok(self) -> bool:
        return self.state is LoopState.DONE

    def summary(self) -> dict[str, Any]:
        cpu = np.asarray(self.tick_cpu_s) if self.tick_cpu_s else np.zeros(1)
        return {
            "sysid": self.sysid,
            "autopilot": self.autopilot,
            "state": self.state.value,
            "reason": self.reason,
            "pois_assigned": self.pois_assigned,
            "pois_taken_over": self.pois_taken_over,
            "mapped": len(self.mapped),
            "skipped": self.skipped,
            "t_control_s": self.t_control_s,
            "t_last_mapped_s": self.t_last_mapped_s,
            "t_end_s": self.t_end_s,
            "distance_m": self.distance_m,
            "min_neighbour_sep_m": self.min_neighbour_sep_m,
            "ticks": self.ticks,
            "tick_cpu_mean_ms": float(cpu.mean() * 1e3),
            "tick_cpu_p95_ms": float(np.percentile(cpu, 95) * 1e3),
            "tick_lag_mean_ms": float(np.mean(self.tick_lag_s) * 1e3)
            if self.tick_lag_s
            else math.nan,
            "filter_changed": self.filter_changed,
            "deadlock_turns": self.deadlock_turns,
            "detours": self.detours,
            "stale_ticks": self.stale_ticks,
            "integrity_resets": self.integrity_resets,
            "fix_restarts": self.fix_restarts,
            "baro_fused": self.baro_fused,
            "baro_rejected": self.baro_rejected,
            "ekf_checked": self.ekf_checked,
            "ekf_warnings": self.ekf_warnings,
            "scans_ignored": self.scans_ignored,
            "mapped_blocked": self.mapped_blocked,
            "setpoints_sent": self.setpoints_sent,
        }
