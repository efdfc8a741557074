"""The frame every flow runs in: a MAVSDK 4 session with one autopilot, the step being run
(so a failure names the call that failed, as in "COMMAND_DENIED at action.arm"), simulated
sleeps, and a small record of what the flow observed (``results``) for the tests to check.

A flow is our own rendering of one MAVSDK-Python example (``examples/*.py`` of
github.com/mavlink/MAVSDK-Python, 3.15.3 / main 4fab80e): the same plugin calls in the same
order, written against MAVSDK 4's asyncio API (``mavsdk.asyncio``, plugins as ``XAsync(system)``,
``subscribe_*`` generators), connected to the stub instead of ``udpin://0.0.0.0:14540``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

T = TypeVar("T")
AUTOPILOTS = ("px4", "ardupilot")
STEP_TIMEOUT_S = 20.0  # wall-clock bound of one call or one awaited update
CLOCK_STEP_MS = 100.0  # ATTITUDE's interval (the stub's default, 10 Hz)

# PX4 SITL's home (the stub's default), which the upstream examples' coordinates assume
HOME_LAT_DEG = 47.397742
HOME_LON_DEG = 8.545594


class FlowFailed(Exception):
    """A flow's own check did not hold (the example would have shown it wrong)."""


@dataclass
class FlowContext:
    """One MAVSDK session with the vehicle under test."""

    mavsdk: Mavsdk
    system: System
    autopilot: str
    speedup: float
    step: str = "connect"
    results: dict[str, Any] = field(default_factory=dict)
    _plugins: dict[type, Any] = field(default_factory=dict)
    _tasks: list[asyncio.Task[None]] = field(default_factory=list)
    sim_ms: int | None = None  # the vehicle's time since boot, newest ATTITUDE
    _clock: asyncio.Future[None] | None = None

    def plugin(self, cls: Callable[[System], T]) -> T:
        """The session's instance of a plugin class (created on first use)."""
        key = cls if isinstance(cls, type) else type(cls)
        if key not in self._plugins:
            self._plugins[key] = cls(self.system)
        return self._plugins[key]

    @property
    def action(self) -> ActionAsync:
        return self.plugin(ActionAsync)

    @property
    def telemetry(self) -> TelemetryAsync:
        return self.plugin(TelemetryAsync)

    @property
    def param(self) -> ParamAsync:
        return self.plugin(ParamAsync)

    @property
    def mission(self) -> MissionAsync:
        return self.plugin(MissionAsync)

    @property
    def offboard(self) -> OffboardAsync:
        return self.plugin(OffboardAsync)

    async def call(self, label: str, aw: Awaitable[T], timeout_s: float = STEP_TIMEOUT_S) -> T:
        """Await one plugin call, remembering its name for the outcome."""
        self.step = label
        return await asyncio.wait_for(aw, timeout_s)

    async def first(
        self,
        label: str,
        gen: AsyncIterator[T],
        pred: Callable[[T], bool] | None = None,
        timeout_s: float = STEP_TIMEOUT_S,
    ) -> T:
        """The first update of a subscription (that satisfies ``pred``)."""
        self.step = label

        async def take() -> T:
            async for item in gen:
                if pred is None or pred(item):
                    return item
            raise FlowFailed(f"{label}: the subscription ended")

        try:
            return await asyncio.wait_for(take(), timeout_s)
        finally:
            with contextlib.suppress(Exception):
                await gen.aclose()  # type: ignore[attr-defined]

    async def sleep(self, sim_s: float) -> None:
        """The example's ``asyncio.sleep``, in simulated seconds: the wall time it takes at the
        stub's speedup, and then until the vehicle's clock (ATTITUDE ``time_boot_ms``) shows
        that much time passed, so that a stub running behind its pace on a loaded machine
        still gets the example's time (bounded: at most ten times the nominal wall time)."""
        loop = asyncio.get_running_loop()
        start_ms = self.sim_ms
        await asyncio.sleep(sim_s / self.speedup)
        cap = loop.time() + 10.0 * sim_s / self.speedup + 5.0
        while start_ms is not None and loop.time() < cap:
            now_ms = self.sim_ms
            if now_ms is not None and now_ms - start_ms >= sim_s * 1000.0 - CLOCK_STEP_MS:
                return
            await asyncio.sleep(0.02)

    async def wall_sleep(self, wall_s: float) -> None:
        """A pause the example makes in wall time (its sending rate, not the vehicle's time)."""
        await asyncio.sleep(wall_s)

    def start_clock(self) -> None:
        """Follow the vehicle's time since boot (ATTITUDE, 10 Hz simulated) for ``sleep``."""

        async def follow() -> None:
            md = self.plugin(MavlinkDirectAsync)
            async for msg in md.subscribe_message("ATTITUDE"):
                with contextlib.suppress(ValueError, KeyError, TypeError):
                    self.sim_ms = int(json.loads(msg.fields_json)["time_boot_ms"])

        self._clock = asyncio.ensure_future(follow())

    async def stop_clock(self) -> None:
        if self._clock is not None:
            self._clock.cancel()
            with contextlib.suppress(BaseException):
                await self._clock
            self._clock = None

    def check(self, ok: bool, what: str) -> None:
        if not ok:
            raise FlowFailed(f"{what} (at {self.step})")

    def background(self, coro: Awaitable[None]) -> None:
        """A task that runs alongside the flow (the examples' print tasks) until it ends."""
        self._tasks.append(asyncio.ensure_future(coro))

    async def wait_healthy(self) -> None:
        """The examples' "global position estimate OK" loop on telemetry.health()."""
        await self.first(
            "telemetry.health",
            self.telemetry.subscribe_health(),
            lambda h: bool(h.is_global_position_ok and h.is_home_position_ok),
        )

    def track_altitude(self) -> None:
        """Record the highest relative altitude and the last position seen (results)."""

        async def track() -> None:
            self.results.setdefault("max_relative_altitude_m", 0.0)
            async for p in self.telemetry.subscribe_position():
                if math.isfinite(p.relative_altitude_m):
                    self.results["max_relative_altitude_m"] = max(
                        self.results["max_relative_altitude_m"], p.relative_altitude_m
                    )
                self.results["last_position"] = (
                    p.latitude_deg,
                    p.longitude_deg,
                    p.relative_altitude_m,
                )

        self.background(track())

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(BaseException):
                await t
        self._tasks.clear()


EARTH_RADIUS_M = 6_371_000.0


def ground_distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Equirectangular distance, enough for the few hundred metres of the examples."""
    dn = math.radians(lat2 - lat1) * EARTH_RADIUS_M
    de = math.radians(lon2 - lon1) * EARTH_RADIUS_M * math.cos(math.radians(lat1))
    return math.hypot(dn, de)


async def wait_landed(ctx: FlowContext) -> None:
    """The examples' observe_is_in_air: return once in_air went true and then false."""
    was = {"in_air": False}

    def landed(in_air: bool) -> bool:
        was["in_air"] = was["in_air"] or in_air
        return was["in_air"] and not in_air

    await ctx.first("telemetry.in_air (landed)", ctx.telemetry.subscribe_in_air(), landed, 90.0)
    ctx.results["landed"] = True


def record_flight_modes(ctx: FlowContext) -> None:
    modes: list[str] = []
    ctx.results["flight_modes"] = modes

    async def watch() -> None:
        async for m in ctx.telemetry.subscribe_flight_mode():
            if not modes or modes[-1] != m.name:
                modes.append(m.name)

    ctx.background(watch())


async def not_run(ctx: FlowContext) -> None:
    raise AssertionError("n/a flows are not run")


@dataclass(frozen=True)
class Flow:
    """One upstream example as a flow: ``run`` does what the example does."""

    name: str  # the example's file name without .py
    summary: str  # what the example does, and its plugins
    run: Callable[[FlowContext], Awaitable[None]]
    timeout_s: float = 60.0  # wall clock, whole flow
    speedup: float = 5.0  # the stub's, where the example's timing allows
    not_applicable: tuple[tuple[str, str], ...] = ()  # (autopilot, why), as the real one
    stub_args: tuple[str, ...] = ()  # what the vehicle must have (``--camera``)
    # what the example assumes happened before it runs (a flight, for its logs), in the session
    setup: Callable[[FlowContext], Awaitable[None]] | None = None

    def why_not(self, autopilot: str) -> str | None:
        return dict(self.not_applicable).get(autopilot)


def outcome_of(exc: BaseException, step: str) -> tuple[str, str]:
    """("fail" | "timeout", detail) of an exception raised in a flow at ``step``."""
    if isinstance(exc, TimeoutError | asyncio.TimeoutError):
        return "timeout", f"no answer at {step}"
    if isinstance(exc, FlowFailed):
        return "fail", str(exc)
    result = getattr(exc, "result", None)
    name = getattr(result, "name", None)
    if name is not None:
        return "fail", f"{name} at {step}"
    return "fail", f"{type(exc).__name__}: {exc} at {step}"


@dataclass
class FlowResult:
    example: str
    autopilot: str
    status: str  # pass | fail | timeout | n/a
    detail: str = ""
    wall_s: float = 0.0
    results: dict[str, Any] = field(default_factory=dict)
    stub_traceback: bool = False
    stub_faults: int | None = None


@contextlib.asynccontextmanager
async def session(
    url: str, autopilot: str, speedup: float, timeout_s: float = STEP_TIMEOUT_S
) -> AsyncIterator[FlowContext]:
    """A ground-station MAVSDK on ``url`` and its first autopilot, as a FlowContext."""
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(url)
        system = await m.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise FlowFailed(f"no autopilot on {url} (at connect)")
        ctx = FlowContext(m, system, autopilot, speedup)
        ctx.start_clock()
        try:
            yield ctx
        finally:
            await ctx.close()
            await ctx.stop_clock()


async def run_flow(flow: Flow, ctx: FlowContext) -> FlowResult:
    """Run one flow in an open session; never raises (the outcome is the result)."""
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    status, detail = "pass", ""
    try:
        if flow.setup is not None:
            await asyncio.wait_for(flow.setup(ctx), flow.timeout_s)
            ctx.step = "(setup done)"
        await asyncio.wait_for(flow.run(ctx), flow.timeout_s)
    except asyncio.CancelledError:
        raise
    except Exception as exc:
        status, detail = outcome_of(exc, ctx.step)
        if status == "timeout" and loop.time() - t0 >= flow.timeout_s - 0.1:
            detail = f"flow ran past {flow.timeout_s:g} s, at {ctx.step}"
    finally:
        await ctx.close()
    return FlowResult(
        flow.name, ctx.autopilot, status, detail, round(loop.time() - t0, 2), dict(ctx.results)
    )
