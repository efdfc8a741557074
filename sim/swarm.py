"""The whole simulated swarm without IO: the clock, the vectorised physics and world, the
vehicles' controllers and MAVLink nodes, GPS error, batteries and the log recorder.

:meth:`Swarm.step` advances the simulation by one physics step (100 Hz by default); controllers,
collision checks and GPS error run every ``control_every`` steps (20 Hz); telemetry is checked
every step against each node's next deadline (one vectorised comparison), so message rates are
exact multiples of the physics step. The server (:mod:`sim.server`) feeds decoded messages to
:meth:`Swarm.handle` and sends what :meth:`Swarm.drain` returns.

Faults are contained per vehicle: an exception while handling a message or building one drops
that message; an exception in a vehicle's controller marks that vehicle failed (it stops
answering and its motors stop, as an autopilot that crashed would); the other vehicles and the
process go on. Each fault is logged once per vehicle, place and exception type (logger ``sim``,
one line naming the system id), counted in :attr:`Swarm.fault_counts` and reported in
:meth:`Swarm.summary`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from mavswarm.errors import InputError
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MISSION, MissionItem
from mavswarm.mavlink.targeting import Message
from mavswarm.scenario import DEFAULT_HOME, Home, Scenario
from sim import batch, camera, gps, physics, physics_one, world
from sim import telemetry as tm
from sim.clock import SimClock
from sim.gps import BaroNoiseConfig
from sim.log import LogRecorder
from sim.logs import FlightLogConfig, FlightRecorder, VehicleLogStore
from sim.node import VehicleNode
from sim.personality import PERSONALITIES, param_problem
from sim.services import VehicleServices
from sim.vehicle import Vehicle

FloatArray = npt.NDArray[np.float64]
log = logging.getLogger("sim")


@dataclass(frozen=True)
class VehicleSpec:
    system_id: int
    autopilot: str  # "ardupilot" | "px4"
    spawn_ned_m: tuple[float, float, float]  # NED metres from home (down normally 0)
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class SwarmConfig:
    vehicles: tuple[VehicleSpec, ...]
    home: Home = DEFAULT_HOME
    physics: physics.PhysicsConfig = field(default_factory=physics.PhysicsConfig)
    world: world.WorldConfig = field(default_factory=world.WorldConfig)
    gps: gps.GpsNoiseConfig = field(default_factory=gps.GpsNoiseConfig)
    baro: BaroNoiseConfig = field(default_factory=BaroNoiseConfig)
    speedup: float = 1.0
    seed: int = 0
    control_every: int = 5  # controller / collision / GPS-error period in physics steps
    log_every: int = 10  # log sample period in physics steps (10 Hz at 100 Hz physics)
    flight_log: FlightLogConfig = field(default_factory=FlightLogConfig)  # sim.logs
    params: dict[str, float] = field(default_factory=dict)  # overrides for all vehicles
    battery_hover_a: float = 18.0
    poi_radius_m: float = 1.0
    telemetry: bool = True
    gps_fix_delay_s: float = 0.0  # no fix (and no home) until then, as a GPS cold start
    # the EKF starts using the GPS this long after the first fix (its alignment; ArduPilot's
    # "EKF3 IMU0 is using GPS"): until then its report has no absolute horizontal position
    ekf_align_s: float = 0.0
    camera: bool = False  # each vehicle carries a MAVLink camera, component 100 (sim.camera)


def grid_spawns(n: int, spacing_m: float = 3.0) -> list[tuple[float, float, float]]:
    """Vehicles on a square grid east/north of home (PX4 multi-vehicle SITL style)."""
    cols = max(1, math.ceil(math.sqrt(n)))
    return [(float(i // cols) * spacing_m, float(i % cols) * spacing_m, 0.0) for i in range(n)]


def config_from_scenario(scenario: Scenario, **kw: Any) -> SwarmConfig:
    """A swarm config from a scenario; ``params`` of the scenario that name an autopilot
    parameter (upper case) override it, ``collision_radius_m``/``range_max_m`` set the world.

    Raises :class:`~mavswarm.errors.InputError` naming the scenario file and the field
    (``params.WPNAV_SPEED``, ``params.range_max_m``) when a value is outside what the stub (or
    the autopilot, for its parameters) accepts; nothing is half-applied."""
    specs = tuple(
        VehicleSpec(v.system_id, v.autopilot, (v.spawn_m[0], v.spawn_m[1], -v.spawn_m[2]))
        for v in scenario.vehicles
    )
    try:
        wcfg = world.WorldConfig(
            collision_radius_m=scenario.param("collision_radius_m", 0.5),
            range_max_m=scenario.param("range_max_m", 20.0),
        )
    except ValueError as exc:
        field_name = "collision_radius_m" if "collision_radius_m" in str(exc) else "range_max_m"
        raise InputError(str(exc), source=scenario.source, field=f"params.{field_name}") from None
    params = {k: float(v) for k, v in scenario.params.items() if k.isupper()}
    for name, value in params.items():
        problem = param_problem(name, value)
        if problem is not None:
            raise InputError(problem, source=scenario.source, field=f"params.{name}")
    params.update(kw.pop("params", {}))
    return SwarmConfig(
        vehicles=specs,
        home=scenario.home,
        world=wcfg,
        params=params,
        poi_radius_m=scenario.param("poi_radius_m", 1.0),
        **(
            {
                "gps_fix_delay_s": scenario.param("gps_fix_delay_s", 0.0),
                "camera": scenario.param("camera", 0.0) != 0.0,
            }
            | kw
        ),
    )


class Swarm:
    def __init__(self, cfg: SwarmConfig, scenario: Scenario | None = None) -> None:
        if not cfg.vehicles:
            raise ValueError("a swarm needs at least one vehicle")
        ids = [s.system_id for s in cfg.vehicles]
        if len(set(ids)) != len(ids):
            raise ValueError(f"duplicate system ids: {ids}")
        for name, value in cfg.params.items():
            problem = param_problem(name, float(value))
            if problem is not None:
                raise ValueError(f"parameter {problem}")
        self.cfg = cfg
        self.scenario = scenario
        n = len(cfg.vehicles)
        self.n = n
        self.clock = SimClock(dt_s=cfg.physics.dt_s, speedup=cfg.speedup)
        self.rng = np.random.default_rng(cfg.seed)
        self.geo = gps.GeoFrame(cfg.home.lat_deg, cfg.home.lon_deg, cfg.home.alt_m)
        self.gps_cfg = cfg.gps
        self.world_cfg = cfg.world
        self.obstacles = (
            world.Obstacles.from_scenario(scenario)
            if scenario is not None
            else world.Obstacles.empty()
        )
        spawn = np.array([s.spawn_ned_m for s in cfg.vehicles], dtype=float)
        yaw = np.radians([s.yaw_deg for s in cfg.vehicles])
        self.state = physics.initial_state(spawn, yaw)
        # one vehicle: the same law in Python floats (numpy's call overhead dominates there)
        self._physics_step = physics_one.step_one if n == 1 else physics.step
        self.limits = physics.Limits.uniform(n)
        self.targets = physics.Targets.idle(self.state, self.limits)
        self.gps_err_m = gps.initial_noise(n, cfg.gps, self.rng)
        # the barometer's own generator: its draws leave every other random stream as it was
        self._baro_rng = np.random.default_rng([cfg.seed, 0xBA20])
        self.baro_err_m = gps.initial_baro_noise(n, cfg.baro, self._baro_rng)
        self.on_ground = self.state.on_ground(cfg.physics)
        self.roll_rad = np.zeros(n)
        self.pitch_rad = np.zeros(n)
        self.battery_used_mah = np.zeros(n)
        self.battery_capacity_mah = np.zeros(n)
        self.distance_m = np.zeros(n)
        self.collisions = world.CollisionTracker()
        self.poi_reached: npt.NDArray[np.bool_] = np.zeros(
            len(scenario.pois) if scenario is not None else 0, dtype=bool
        )
        self.vehicles: list[Vehicle] = []
        self.nodes: list[VehicleNode] = []
        self.flight_logs = FlightRecorder(self, cfg.flight_log, cfg.physics.dt_s)
        for i, spec in enumerate(cfg.vehicles):
            if spec.autopilot not in PERSONALITIES:
                raise ValueError(
                    f"vehicle {spec.system_id}: unknown autopilot "
                    f"{spec.autopilot!r}; expected one of {sorted(PERSONALITIES)}"
                )
            pers = PERSONALITIES[spec.autopilot]
            params = {p.name: p.value for p in pers.params}
            params[pers.sysid_param] = float(spec.system_id)
            for k, val in cfg.params.items():
                if k in params:
                    params[k] = float(val)
            services = VehicleServices(
                clock=self.clock,
                geo=self.geo,
                body=_Body(self, i),
                mission=_Mission(self, i),
                report=_Reporter(self, i),
            )
            v = Vehicle(
                services, spec.system_id, pers, params, home_ned=self.state.pos_ned_m[i].copy()
            )
            v.apply_limits()
            self.battery_capacity_mah[i] = params.get(
                "BATT_CAPACITY", params.get("BAT1_CAPACITY", 5000.0)
            )
            self.vehicles.append(v)
            store = VehicleLogStore(self.flight_logs, i, v, self.geo)
            self.nodes.append(
                VehicleNode(self, v, min_interval_s=cfg.physics.dt_s, log_store=store)
            )
        self._waiting_for_fix = cfg.gps_fix_delay_s > 0
        for v in self.vehicles:
            v.ekf_ready_s = cfg.gps_fix_delay_s + cfg.ekf_align_s
        if self._waiting_for_fix:
            for v in self.vehicles:
                v.gps_fix_type = mav.GPS_FIX_TYPE_NO_FIX
                v.satellites = 0
                v.home_set = False
        self.next_telemetry_s = np.array([nd.next_telemetry_s() for nd in self.nodes])
        self.log = LogRecorder(self)
        # component 100 of each vehicle, when it carries one
        self.cameras = camera.attach_cameras(self) if cfg.camera else []
        # the targets as physics sees them: the same arrays, positions shifted by the GPS error
        t = self.targets
        self._truth_targets = physics.Targets(
            pos_ned_m=t.pos_ned_m.copy(),
            pos_mask=t.pos_mask,
            vel_ned_m_s=t.vel_ned_m_s,
            yaw_rad=t.yaw_rad,
            yaw_rate_rad_s=t.yaw_rate_rad_s,
            yaw_rate_mode=t.yaw_rate_mode,
            motors_on=t.motors_on,
            speed_xy_m_s=t.speed_xy_m_s,
            speed_up_m_s=t.speed_up_m_s,
            speed_dn_m_s=t.speed_dn_m_s,
        )
        self._prev_pos = self.state.pos_ned_m.copy()
        # the kinematics of all vehicles while _telemetry builds (sim.telemetry.TelemetryView)
        self.telemetry_view: tm.TelemetryView | None = None
        self._batch_failed = False
        self.fault_counts: dict[tuple[int, str, str], int] = {}
        self._listeners: list[int] = []  # vehicles that hear the others' positions (follow)
        # injected faults: the timed list (scenario or schedule_fault) and link losses
        self.link_down_until_s = np.full(n, -math.inf)
        self._fault_plan: list[tuple[float, int, str, float | None]] = []  # t, id, fault, s
        if scenario is not None:
            for f in scenario.faults:
                if self.index_of(f.vehicle) is None:
                    log.warning(
                        "%s: fault %s for vehicle %d ignored: that vehicle is not simulated",
                        scenario.source,
                        f.fault,
                        f.vehicle,
                    )
                    continue
                self.schedule_fault(f.t_s, f.vehicle, f.fault, f.duration_s)

    # -- faults ------------------------------------------------------------------------------

    def fault(self, v: Vehicle, where: str, exc: BaseException, *, fatal: bool = False) -> None:
        """Record an exception raised for vehicle ``v`` (``where``: what it was doing); with
        ``fatal`` the vehicle is marked failed: it stops answering, its motors stop."""
        key = (v.system_id, where, type(exc).__name__)
        n = self.fault_counts.get(key, 0) + 1
        self.fault_counts[key] = n
        if fatal and not v.failed:
            v.failed = True
            self.targets.motors_on[v.i] = False
            self.next_telemetry_s[v.i] = math.inf
            self.nodes[v.i].out.clear()
            log.error(
                "vehicle %d failed while %s: %s: %s; it stops (the others go on)",
                v.system_id,
                where,
                type(exc).__name__,
                exc,
            )
        elif n == 1:
            log.warning(
                "vehicle %d: %s failed (%s: %s); dropped, the vehicle goes on",
                v.system_id,
                where,
                type(exc).__name__,
                exc,
            )
        log.debug("vehicle %d: %s", v.system_id, where, exc_info=exc)

    @property
    def failed_vehicles(self) -> list[int]:
        return [v.system_id for v in self.vehicles if v.failed]

    # -- stepping ---------------------------------------------------------------------------

    def step(self) -> None:
        cfg = self.cfg
        tgt = self.targets
        # controllers fly on their estimate: shift position targets into the truth frame
        truth_tgt = self._truth_targets
        np.subtract(tgt.pos_ned_m, self.gps_err_m, out=truth_tgt.pos_ned_m)
        self.state = self._physics_step(self.state, truth_tgt, self.limits, cfg.physics)
        self.clock.advance()
        self.on_ground = self.state.on_ground(cfg.physics)
        steps = self.clock.steps
        if steps % cfg.control_every == 0:
            self._control()
        if cfg.telemetry:
            self._telemetry()
        if steps % cfg.log_every == 0:
            self.log.sample()
        if steps % self.flight_logs.every_steps == 0:
            self.flight_logs.sample()

    def _control(self) -> None:
        cfg = self.cfg
        dt = cfg.physics.dt_s * cfg.control_every
        now = self.clock.now_s
        while self._fault_plan and self._fault_plan[0][0] <= now + 1e-9:
            _, sysid, name, duration_s = self._fault_plan.pop(0)
            self.inject(sysid, name, duration_s)
        pos = self.state.pos_ned_m
        if self._waiting_for_fix and now >= cfg.gps_fix_delay_s:
            self._waiting_for_fix = False
            for v in self.vehicles:  # first fix: 3D, and home where the vehicle stands
                if v.gps_failed:
                    continue
                v.gps_fix_type = mav.GPS_FIX_TYPE_3D_FIX
                v.satellites = 14
                v.home_ned = v.est_pos.copy()
                v.home_ned[2] = float(self.state.pos_ned_m[v.i, 2])
                v.home_set = True
                v.text(mav.MAV_SEVERITY_INFO, "GPS 1: detected as u-blox, 3D fix; home set")
        step_m = pos - self._prev_pos  # numpy.linalg.norm(axis=1) without its wrapper:
        self.distance_m += np.sqrt(np.add.reduce(step_m * step_m, axis=1))
        self._prev_pos = pos.copy()
        self.gps_err_m = gps.noise_step(self.gps_err_m, cfg.gps, dt, self.rng)
        self.baro_err_m = gps.baro_noise_step(self.baro_err_m, cfg.baro, dt, self._baro_rng)
        self.roll_rad, self.pitch_rad = physics.attitude_rad(self.state)
        # batteries
        airborne = ~self.on_ground
        armed = self.targets.motors_on
        amps = np.where(armed & airborne, cfg.battery_hover_a, np.where(armed, 3.0, 0.5))
        self.battery_used_mah += amps * dt / 3.6
        # world
        neu = self._neu(pos)
        if self.n > 1 or self.obstacles.count:  # a lone vehicle in an empty world hits nothing
            for ev in self.collisions.update(now, neu, airborne, self.obstacles, self.world_cfg):
                v = self.vehicles[ev.vehicle]
                v.text(
                    mav.MAV_SEVERITY_CRITICAL, f"Collision with {self._collision_label(ev.other)}"
                )
                self.log.collision(ev)
        if len(self.poi_reached) and self.scenario is not None:
            pois = self.scenario.poi_array()
            d = np.linalg.norm(neu[:, None, :] - pois[None, :, :], axis=2)
            self.poi_reached |= (d <= cfg.poi_radius_m).any(axis=0)
        for v, node in zip(self.vehicles, self.nodes, strict=True):
            if v.failed:
                continue
            try:
                v.update()
                node.tick()
                if v.statustexts:
                    node.flush_texts()
            except Exception as exc:  # one vehicle's bug must not stop the swarm
                self.fault(v, "running its controller", exc, fatal=True)
        for cam in self.cameras:  # (none unless the vehicles carry one)
            v = self.vehicles[cam.index]
            if now >= cam.next_tick_s and not (cam.failed or v.failed):
                self._camera_call(v, cam, "running its camera", cam.tick)
        self._listeners = [i for i, v in enumerate(self.vehicles) if v.listens_to_peers]

    def _collision_label(self, other: str) -> str:
        if other.startswith("vehicle "):
            return f"vehicle {self.vehicles[int(other.split()[1])].system_id}"
        return other

    def _telemetry(self) -> None:
        now = self.clock.now_s
        deadlines = self.next_telemetry_s
        if self.n <= 8 and min(deadlines.tolist()) > now + 1e-9:
            return  # nothing due (most steps); for a few vehicles cheaper than numpy's test
        due = (deadlines <= now + 1e-9).nonzero()[0]
        if len(due) == 0:
            return
        obstacle_id = mav.MAVLINK_MSG_ID_OBSTACLE_DISTANCE
        wanted = [(i, self.nodes[i].due()) for i in due.tolist()]
        rows = [i for i, ids in wanted if obstacle_id in ids]
        scans: dict[int, npt.NDArray[np.uint16]] = {}
        if rows:
            cm = self.obstacle_distances_cm(np.array(rows))
            scans = {i: cm[k] for k, i in enumerate(rows)}
        st = self.state
        view = self.telemetry_view = tm.TelemetryView(
            st.pos_ned_m + self.gps_err_m, st.vel_ned_m_s, st.yaw_rad, self.geo
        )
        try:
            view.prebuilt = batch.prebuild(self, view, self.vehicles, wanted)
        except Exception as exc:  # a bug here must not stop telemetry: build one by one
            if not self._batch_failed:
                log.warning(
                    "batched telemetry failed (%s: %s); built per vehicle", type(exc).__name__, exc
                )
            self._batch_failed = True
        try:
            for i, ids in wanted:
                node = self.nodes[i]
                if self.vehicles[i].failed:
                    continue
                first = len(node.out)
                node.telemetry(ids, scans.get(i))
                self.next_telemetry_s[i] = node.next_telemetry_s()
                if self._listeners and mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT in ids:
                    self._relay_position(i, node.out[first:])
        finally:
            self.telemetry_view = None

    def _relay_position(self, i: int, sent: list[Message]) -> None:
        """Vehicle ``i``'s GLOBAL_POSITION_INT also reaches the vehicles that follow another
        one (ArduCopter FOLLOW: ``AP_Follow::handle_msg``), as a MAVLink router between SITL
        instances would deliver it; a lost link neither sends nor hears, a failure in one
        listener drops that message for it only."""
        if self.link_down(i):
            return
        sender = self.vehicles[i].system_id
        for msg in sent:
            if msg.get_msgId() != mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
                continue
            for j in self._listeners:
                v = self.vehicles[j]
                if j == i or v.failed or self.link_down(j):
                    continue
                try:
                    self.nodes[j].overhear(sender, msg)
                except Exception as exc:
                    self.fault(v, "hearing GLOBAL_POSITION_INT", exc)

    def obstacle_distances_cm(self, rows: npt.NDArray[np.int64]) -> npt.NDArray[np.uint16]:
        est = self.state.pos_ned_m  # the sensor measures the truth
        ranges = world.range_scan(
            self._neu(est), self.state.yaw_rad, self.obstacles, self.world_cfg, rows
        )
        return world.ranges_to_cm(ranges, self.world_cfg)

    @staticmethod
    def _neu(ned: FloatArray) -> FloatArray:
        out = ned.copy()
        out[:, 2] = -ned[:, 2]
        return out

    def run_steps(self, n: int) -> None:
        for _ in range(n):
            self.step()

    # -- IO facing ---------------------------------------------------------------------------

    def index_of(self, system_id: int) -> int | None:
        for i, v in enumerate(self.vehicles):
            if v.system_id == system_id:
                return i
        return None

    def handle(self, index: int, msg: Message) -> None:
        v = self.vehicles[index]
        if v.failed or self.link_down(index):
            return
        try:
            self.nodes[index].handle(msg)
        except Exception as exc:  # drop the message, keep the vehicle
            self.fault(v, f"handling {msg.get_type()}", exc)
        # a command may have changed what is due (REQUEST_MESSAGE, SET_MESSAGE_INTERVAL)
        self.next_telemetry_s[index] = self.nodes[index].next_telemetry_s()
        if self.cameras and not self.cameras[index].failed:
            cam = self.cameras[index]
            self._camera_call(v, cam, f"camera handling {msg.get_type()}", cam.handle, msg)

    def _camera_call(self, v: Vehicle, cam: camera.Camera, where: str, fn: Any, *args: Any) -> None:
        """Run ``fn`` of vehicle ``v``'s camera; an exception silences the camera only."""
        try:
            fn(*args)
        except Exception as exc:
            cam.failed = True
            self.fault(v, where, exc)

    def drain_camera(self, index: int) -> list[Message]:
        """What vehicle ``index``'s camera (component 100) sends."""
        if not self.cameras:
            return []
        out = self.cameras[index].drain()
        return [] if self.link_down(index) or self.vehicles[index].failed else out

    def has_queued(self, index: int) -> bool:
        """Whether vehicle ``index`` has messages waiting for :meth:`drain` (the server
        flushes only the sockets of those; a component with a queue of its own must answer
        here too)."""
        return bool(self.nodes[index].out) or (
            bool(self.cameras) and self.cameras[index].has_queued()
        )

    def drain(self, index: int) -> list[Message]:
        out = self.nodes[index].drain()
        return [] if self.link_down(index) else out  # a lost link loses what was sent

    def link_down(self, index: int) -> bool:
        """Whether vehicle ``index``'s link is lost now (an injected ``link_loss``)."""
        return self.clock.now_s < self.link_down_until_s.item(index)

    # -- batteries ---------------------------------------------------------------------------

    def battery_remaining(self, v: Vehicle) -> float:
        if v.battery_failed:  # an injected battery failure: it reads empty
            return 0.0
        cap = self.battery_capacity_mah.item(v.i)  # Python floats: the same IEEE operations
        return max(0.0, 1.0 - self.battery_used_mah.item(v.i) / max(cap, 1.0))

    def battery(self, v: Vehicle) -> tuple[float, float, float]:
        """(volts, amps, remaining 0..1) of a LiPo: 4S for PX4, for ArduCopter the pack that
        ArduPilot SITL's ``SIM_BATT_VOLTAGE`` sets (12.6 V: 3S), cells from 4.2 V full to
        3.5 V empty."""
        rem = self.battery_remaining(v)
        airborne = not self.on_ground.item(v.i)
        amps = self.cfg.battery_hover_a if (v.armed and airborne) else (3.0 if v.armed else 0.5)
        full_v = v.params.get("SIM_BATT_VOLTAGE", 4 * 4.2)
        volts = full_v * (3.5 + 0.7 * rem) / 4.2 - 0.01 * amps
        return volts, amps, rem

    # -- faults (for tests and scenarios) ---------------------------------------------------

    def inject(self, system_id: int, fault: str, duration_s: float | None = None) -> None:
        """Apply ``fault`` (a name of :data:`mavswarm.scenario.FAULTS`) to a vehicle now; with
        ``duration_s`` it is undone that much later (``link_loss`` needs it)."""
        i = self.index_of(system_id)
        if i is None:
            raise KeyError(system_id)
        v = self.vehicles[i]
        now = self.clock.now_s
        if fault == "link_loss":
            if duration_s is None:
                raise ValueError("link_loss needs a duration")
            self.link_down_until_s[i] = max(self.link_down_until_s[i], now + duration_s)
            self.nodes[i].out.clear()
            v.fault_events.append((now, "fault", f"link_loss {duration_s:g} s"))
            return
        v.apply_fault(fault)
        if duration_s is not None:
            self.schedule_fault(now + duration_s, system_id, fault.rsplit("_", 1)[0] + "_ok")

    def schedule_fault(
        self, t_s: float, system_id: int, fault: str, duration_s: float | None = None
    ) -> None:
        """Apply ``fault`` at simulated time ``t_s`` (see :meth:`inject`); faults due at the
        same time apply in the order they were scheduled."""
        if self.index_of(system_id) is None:
            raise KeyError(system_id)
        if fault == "link_loss" and duration_s is None:
            raise ValueError("link_loss needs a duration")
        self._fault_plan.append((t_s, system_id, fault, duration_s))
        self._fault_plan.sort(key=lambda e: e[0])

    def set_gps_fix(self, system_id: int, fix_type: int) -> None:
        i = self.index_of(system_id)
        if i is None:
            raise KeyError(system_id)
        self.vehicles[i].gps_fix_type = fix_type
        self.vehicles[i].satellites = 14 if fix_type >= 3 else (4 if fix_type else 0)

    def summary(self) -> dict[str, Any]:
        out = {
            "sim_time_s": round(self.clock.now_s, 3),
            "vehicles": self.n,
            "collisions": len(self.collisions.events),
            "distance_flown_m": {
                v.system_id: round(float(self.distance_m[v.i]), 2) for v in self.vehicles
            },
            "poi_reached": int(self.poi_reached.sum()),
            "poi_total": len(self.poi_reached),
            "faults": sum(self.fault_counts.values()),
            "failed_vehicles": self.failed_vehicles,
            "injected_faults": sum(
                1 for v in self.vehicles for _, kind, _ in v.fault_events if kind == "fault"
            ),
            "crashed_vehicles": [v.system_id for v in self.vehicles if v.crashed],
        }
        if self.cameras:  # images and the PoI they show, per vehicle (sim.camera)
            cams = list(zip(self.vehicles, self.cameras, strict=True))
            out["images"] = {v.system_id: len(c.captures) for v, c in cams}
            out["poi_photographed"] = {v.system_id: sorted(c.photographed) for v, c in cams}
            out["poi_photographed_total"] = len(set().union(*(c.photographed for _, c in cams)))
        return out


def specs_for(
    n: int, autopilot: str | Sequence[str] = "ardupilot", first_id: int = 1, spacing_m: float = 3.0
) -> tuple[VehicleSpec, ...]:
    """N vehicles on a grid with system ids ``first_id..``."""
    aps = [autopilot] * n if isinstance(autopilot, str) else list(autopilot)
    return tuple(
        VehicleSpec(first_id + i, aps[i], sp) for i, sp in enumerate(grid_spawns(n, spacing_m))
    )


# -- the swarm's side of sim.services: one adapter of each kind per vehicle --------------------


class _Body:
    """Row ``index`` of the swarm's physics arrays (:class:`sim.services.Body`)."""

    __slots__ = ("_sw", "index", "limits", "targets")

    def __init__(self, swarm: Swarm, index: int) -> None:
        self._sw = swarm
        self.index = index
        self.limits = swarm.limits
        self.targets = swarm.targets

    def est_pos(self) -> FloatArray:
        sw = self._sw
        return np.asarray(sw.state.pos_ned_m[self.index] + sw.gps_err_m[self.index])

    def vel(self) -> FloatArray:
        return np.asarray(self._sw.state.vel_ned_m_s[self.index])

    def yaw(self) -> float:
        return float(self._sw.state.yaw_rad[self.index])

    def on_ground(self) -> bool:
        return bool(self._sw.on_ground[self.index])

    def battery_remaining(self) -> float:
        return self._sw.battery_remaining(self._sw.vehicles[self.index])

    def battery_state(self) -> tuple[float, float]:
        volts, _, remaining = self._sw.battery(self._sw.vehicles[self.index])
        return volts, remaining


class _Mission:
    """The mission of vehicle ``index`` in its node's MissionServer, logged as it progresses
    (:class:`sim.services.MissionStore`)."""

    __slots__ = ("_i", "_sw")

    def __init__(self, swarm: Swarm, index: int) -> None:
        self._sw = swarm
        self._i = index

    def items(self) -> tuple[MissionItem, ...]:
        return self._sw.nodes[self._i].mission.items(MISSION)

    def current_seq(self) -> int:
        return int(self._sw.nodes[self._i].mission.current_seq)

    def set_current(self, seq: int, state: int) -> None:
        node = self._sw.nodes[self._i]
        if 0 <= seq < max(1, len(node.mission.items(MISSION))):
            node.mission.set_current(seq, state)
            node.out.extend(node.mission.drain())
            self._sw.log.mission_current(self._sw.vehicles[self._i], seq)

    def item_reached(self, seq: int) -> None:
        node = self._sw.nodes[self._i]
        node.mission.item_reached(seq)
        node.out.extend(node.mission.drain())
        self._sw.log.mission_reached(self._sw.vehicles[self._i], seq)


class _Reporter:
    """Messages vehicle ``index`` asks for outside its telemetry schedule
    (:class:`sim.services.Reporter`)."""

    __slots__ = ("_i", "_sw")

    def __init__(self, swarm: Swarm, index: int) -> None:
        self._sw = swarm
        self._i = index

    def home_changed(self) -> None:
        sw = self._sw
        sw.nodes[self._i].out.append(tm.home_position(sw.vehicles[self._i], sw))
