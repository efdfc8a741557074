"""The small ground-station facade of the core: :func:`connect`, :class:`Connection`,
:class:`VehicleHandle`.

References: the MAVLink developer guide's microservices (command, mission, parameter, message
interval), MAVSDK-Python's ``System`` API for the shape of the facade (arm, set mode, take off,
missions, telemetry as async iterators), ArduCopter / PX4 documentation for flight modes and
take-off semantics.

The facade runs the ground machines on a :class:`~mavswarm.mavlink.node.Node` (the asyncio
runner, in :mod:`mavswarm.mavlink.node`), adds a GCS heartbeat, waits for vehicles, and turns the
machines' events into awaited results (:mod:`mavswarm.mavlink.results`), raising the typed
errors of :mod:`mavswarm.mavlink.errors`. Telemetry iterators and :class:`Position` live in
:mod:`mavswarm.mavlink.telemetry`. ``Node``, ``open_node``, ``Machine`` and ``Position`` stay
importable from here.

About 500 lines: :class:`Connection` and :class:`VehicleHandle` are one API (a handle is a
connection's view of one vehicle), so they stay together.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator, Sequence
from dataclasses import dataclass, field
from typing import Literal

from mavswarm.aio import wait_event
from mavswarm.mavlink import dialect
from mavswarm.mavlink.command import CommandClient, CommandConfig, CommandFinished
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import ProtocolTimeout, UnknownMode, VehicleNotFound
from mavswarm.mavlink.heartbeat import HeartbeatConfig, HeartbeatEmitter
from mavswarm.mavlink.mission import (
    MISSION,
    DownloadComplete,
    MissionClient,
    MissionConfig,
    MissionItem,
)
from mavswarm.mavlink.node import EventCallback, Machine, MessageCallback, Node, open_node
from mavswarm.mavlink.params import (
    REAL32,
    Param,
    ParamClient,
    ParamConfig,
    ParamListComplete,
    ParamReadComplete,
    Value,
)
from mavswarm.mavlink.results import PendingResults
from mavswarm.mavlink.router import Router, RouterConfig, SystemDiscovered, SystemInfo, SystemLost
from mavswarm.mavlink.signing import SigningConfig
from mavswarm.mavlink.targeting import Message
from mavswarm.mavlink.telemetry import Position, subscribe
from mavswarm.mavlink.transport import LossConfig, Peer, open_transport

_VELOCITY_ONLY = 0b0000_1101_1100_0111  # ignore position, acceleration, yaw, yaw rate
_VELOCITY_YAW_RATE = 0b0000_0101_1100_0111  # ignore position, acceleration, yaw
_ARM_FORCE_MAGIC = 21196.0


# The facade's own source ids. A vehicle tells its partners apart only by (system id,
# component id): QGroundControl, Mission Planner and MAVProxy send as 255 (QGC and Mission
# Planner with component 190), MAVSDK's ground station as 245/190, so mavswarm takes 246 with
# MAV_COMP_ID_MISSIONPLANNER (190), the component ground stations use. Give every station its
# own ids (``ConnectionConfig(system_id=...)``) when several run at once.
DEFAULT_SYSTEM_ID = 246
DEFAULT_COMPONENT_ID = 190


@dataclass(frozen=True)
class ConnectionConfig:
    """Ids, rates and protocol settings of a ground connection.

    ``verify_uploads``: after the vehicle accepted an upload, download it again and compare
    (:func:`~mavswarm.mavlink.mission.mission_difference`), so that an upload mixed with another
    station's (same ids) fails with ``MissionConflict`` instead of reporting success.
    """

    system_id: int = DEFAULT_SYSTEM_ID
    component_id: int = DEFAULT_COMPONENT_ID  # MAV_COMP_ID_MISSIONPLANNER
    heartbeat_interval_s: float = 1.0
    lost_after_s: float = 3.0
    command: CommandConfig = field(default_factory=CommandConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    params: ParamConfig = field(default_factory=ParamConfig)
    signing: SigningConfig | None = None
    loss: LossConfig | None = None  # seeded loss in both directions (tests, benchmarks)
    verify_uploads: bool = True


class Connection:
    """A ground station on one transport: discovers vehicles and talks to them.

    Create it with :func:`connect`. Every ``async`` method raises the typed errors of
    :mod:`mavswarm.mavlink.errors` (``CommandFailed``, ``MissionFailed``, ``ProtocolTimeout``,
    ``VehicleNotFound``, ``UnknownMode``).
    """

    def __init__(self, node: Node, config: ConnectionConfig) -> None:
        self.node = node
        self.config = config
        self.router = node.router
        self.heartbeat = HeartbeatEmitter(HeartbeatConfig(interval_s=config.heartbeat_interval_s))
        ids = {"system_id": config.system_id, "component_id": config.component_id}
        self.commands = CommandClient(**ids, config=config.command)
        self.missions = MissionClient(**ids, config=config.mission)
        self.params = ParamClient(
            system_id=config.system_id, component_id=config.component_id, config=config.params
        )
        for machine in (self.heartbeat, self.commands, self.missions, self.params):
            node.add_machine(machine)
        self.results = PendingResults(node, self.commands, self.missions)
        self._changed = asyncio.Event()
        self._positions: dict[int, Position] = {}
        self._handles: dict[int, VehicleHandle] = {}
        node.on_event(self._on_event)
        node.on_message(self._on_message)

    # -- plumbing ----------------------------------------------------------------------------

    def _on_event(self, ev: object) -> None:
        if isinstance(ev, SystemDiscovered | SystemLost):
            self._changed.set()

    def _on_message(self, msg: Message, peer: Peer) -> None:
        if msg._header.msgId == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            self._positions[msg.get_srcSystem()] = Position.from_message(msg)

    async def command_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        target_system: int,
        target_component: int = 1,
        timeout_s: float | None = None,
        retries: int | None = None,
    ) -> CommandFinished:
        """Send a COMMAND_LONG and wait for its final ack; raises CommandFailed /
        ProtocolTimeout (from the command machine) unless it was accepted."""
        rid = self.commands.send_long(
            command,
            params,
            target_system=target_system,
            target_component=target_component,
            now_s=self.node.now(),
            timeout_s=timeout_s,
            retries=retries,
        )
        return await self.results.command(rid)

    async def command_int(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        frame: int,
        x: int,
        y: int,
        z: float,
        target_system: int,
        target_component: int = 1,
    ) -> CommandFinished:
        """Send a COMMAND_INT and wait for its final ack (errors as :meth:`command_long`)."""
        rid = self.commands.send_int(
            command,
            params,
            frame=frame,
            x=x,
            y=y,
            z=z,
            target_system=target_system,
            target_component=target_component,
            now_s=self.node.now(),
        )
        return await self.results.command(rid)

    # -- vehicles ----------------------------------------------------------------------------

    def vehicles(self) -> list[VehicleHandle]:
        """Handles of the vehicles heard alive, by system id."""
        return [self._handle(info.sysid, info.compid) for info in self.router.vehicles()]

    def vehicle(self, sysid: int) -> VehicleHandle:
        """The handle of a vehicle that has been heard (alive or lost)."""
        for info in self.router.systems(include_lost=True):
            if info.sysid == sysid and info.is_vehicle:
                return self._handle(info.sysid, info.compid)
        raise VehicleNotFound(sysid)

    def _handle(self, sysid: int, compid: int) -> VehicleHandle:
        h = self._handles.get(sysid)
        if h is None or h.compid != compid:
            h = self._handles[sysid] = VehicleHandle(self, sysid, compid)
        return h

    async def wait_vehicles(self, n: int = 1, *, timeout_s: float = 10.0) -> list[VehicleHandle]:
        """Wait until at least ``n`` vehicles are alive; ProtocolTimeout otherwise."""
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while len(self.router.vehicles()) < n:
            left = end - loop.time()
            if left <= 0:
                have = len(self.router.vehicles())
                raise ProtocolTimeout(f"waiting for {n} vehicles ({have} heard)")
            self._changed.clear()
            await wait_event(self._changed, left)
        return self.vehicles()

    def messages(
        self,
        *types: str,
        sysid: int | None = None,
        maxsize: int = 1000,
        raise_on_loss: bool = True,
        compid: int | None = None,
    ) -> AsyncIterator[Message]:
        """Every decoded message (of the given types, from the given system) as an async
        iterator; when the consumer falls ``maxsize`` behind, the oldest are dropped.

        With ``sysid`` (and ``raise_on_loss``) the iteration ends with :class:`LinkLost` once
        that vehicle's HEARTBEAT has been silent for ``lost_after_s`` (the router's liveness;
        ``compid`` names the vehicle's component, default: any autopilot of that system), and
        at once if it is lost already. To resume, wait until it is back
        (:meth:`VehicleHandle.wait_alive`) and iterate again."""
        wanted = {dialect.message_id(t) for t in types}

        def accept(msg: Message) -> bool:
            return (not wanted or msg._header.msgId in wanted) and (
                sysid is None or msg._header.srcSystem == sysid
            )

        watch = (sysid, compid) if sysid is not None and raise_on_loss else None
        return subscribe(self.node, accept, maxsize, watch)

    def last_position(self, sysid: int) -> Position | None:
        return self._positions.get(sysid)

    async def close(self) -> None:
        self.results.cancel_all()
        await self.node.close()


class VehicleHandle:
    """One vehicle seen through a :class:`Connection` (commands go to ``sysid``/``compid``)."""

    def __init__(self, conn: Connection, sysid: int, compid: int) -> None:
        self.conn = conn
        self.sysid = sysid
        self.compid = compid

    def __repr__(self) -> str:
        return f"VehicleHandle(sysid={self.sysid}, compid={self.compid})"

    # -- state from HEARTBEAT ----------------------------------------------------------------

    @property
    def info(self) -> SystemInfo:
        info = self.conn.router.system(self.sysid, self.compid)
        if info is None:  # pragma: no cover - handles are made from heard systems only
            raise VehicleNotFound(self.sysid)
        return info

    @property
    def autopilot(self) -> int:
        return self.info.autopilot

    @property
    def alive(self) -> bool:
        return self.conn.router.is_alive(self.sysid, self.compid)

    @property
    def armed(self) -> bool:
        return self.info.armed

    @property
    def mode(self) -> str:
        """The current flight mode's name (from the last HEARTBEAT)."""
        return dialect.mode_name(self.autopilot, self.info.custom_mode)

    @property
    def position(self) -> Position | None:
        return self.conn.last_position(self.sysid)

    # -- commands ----------------------------------------------------------------------------

    async def command_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout_s: float | None = None,
        retries: int | None = None,
    ) -> CommandFinished:
        return await self.conn.command_long(
            command,
            params,
            target_system=self.sysid,
            target_component=self.compid,
            timeout_s=timeout_s,
            retries=retries,
        )

    async def arm(self, *, force: bool = False) -> None:
        await self.command_long(
            mav.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, _ARM_FORCE_MAGIC if force else 0.0)
        )

    async def disarm(self, *, force: bool = False) -> None:
        await self.command_long(
            mav.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, _ARM_FORCE_MAGIC if force else 0.0)
        )

    async def set_mode(self, name: str) -> None:
        """Switch flight mode by name (ArduCopter: ``GUIDED``, ``AUTO``, ``LAND``...; PX4:
        ``OFFBOARD``, ``AUTO.MISSION``, ``AUTO.LOITER``...; shared aliases ``MISSION``,
        ``HOLD``, ``RTL``, ``LAND``) with MAV_CMD_DO_SET_MODE."""
        autopilot = self.autopilot
        try:
            params = dialect.set_mode_params(autopilot, name)
        except KeyError as exc:
            raise UnknownMode(name, autopilot, dialect.mode_names(autopilot)) from exc
        await self.command_long(mav.MAV_CMD_DO_SET_MODE, params)

    async def takeoff(self, alt_m: float) -> None:
        """Take off to ``alt_m`` above home with MAV_CMD_NAV_TAKEOFF. ArduCopter reads param7
        as relative altitude (arm in GUIDED first); PX4 reads it as AMSL, so for PX4 the home
        altitude from GLOBAL_POSITION_INT is added (NaN, i.e. PX4's default take-off
        altitude, if no position was heard yet)."""
        nan = math.nan
        if self.autopilot == mav.MAV_AUTOPILOT_PX4:
            pos = self.position
            alt = nan if pos is None else pos.alt_amsl_m - pos.relative_alt_m + alt_m
            params = (0.0, 0.0, 0.0, nan, nan, nan, alt)
        else:
            params = (0.0, 0.0, 0.0, nan, 0.0, 0.0, float(alt_m))
        await self.command_long(mav.MAV_CMD_NAV_TAKEOFF, params)

    async def land(self) -> None:
        """Land where the vehicle is (MAV_CMD_NAV_LAND)."""
        here = math.nan if self.autopilot == mav.MAV_AUTOPILOT_PX4 else 0.0
        await self.command_long(mav.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, math.nan, here, here, 0.0))

    async def return_to_launch(self) -> None:
        await self.command_long(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    async def set_message_interval(self, message: str | int, *, interval_s: float) -> None:
        """Ask for ``message`` every ``interval_s`` (MAV_CMD_SET_MESSAGE_INTERVAL);
        ``interval_s < 0`` stops it, ``0`` restores the vehicle's default rate."""
        msgid = dialect.message_id(message)
        interval_us = -1.0 if interval_s < 0 else float(round(interval_s * 1e6))
        await self.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msgid), interval_us))

    async def request_message(self, message: str | int) -> None:
        """Ask for one ``message`` now (MAV_CMD_REQUEST_MESSAGE); it arrives as telemetry."""
        await self.command_long(mav.MAV_CMD_REQUEST_MESSAGE, (float(dialect.message_id(message)),))

    def send_velocity_ned(
        self,
        vn_m_s: float,
        ve_m_s: float,
        vd_m_s: float,
        *,
        yaw_rate_rad_s: float | None = None,
    ) -> None:
        """Send one velocity setpoint in LOCAL_NED (SET_POSITION_TARGET_LOCAL_NED, no ack;
        repeat it at a few Hz: autopilots stop when setpoints stop). ArduCopter needs GUIDED,
        PX4 OFFBOARD."""
        node = self.conn.node
        mask = _VELOCITY_ONLY if yaw_rate_rad_s is None else _VELOCITY_YAW_RATE
        boot_ms = int(node.now() * 1000) & 0xFFFFFFFF
        node.send(
            mav.MAVLink_set_position_target_local_ned_message(
                boot_ms,
                self.sysid,
                self.compid,
                mav.MAV_FRAME_LOCAL_NED,
                mask,
                0.0,
                0.0,
                0.0,
                float(vn_m_s),
                float(ve_m_s),
                float(vd_m_s),
                0.0,
                0.0,
                0.0,
                0.0,
                0.0 if yaw_rate_rad_s is None else float(yaw_rate_rad_s),
            )
        )

    # -- missions ----------------------------------------------------------------------------

    async def upload_mission(
        self,
        items: Sequence[MissionItem],
        *,
        mission_type: int = MISSION,
        verify: bool | None = None,
    ) -> None:
        """Upload a list (renumbered ``seq = index``); returns once the vehicle accepted it
        and, with ``verify`` (default: ``ConnectionConfig.verify_uploads``), once a download
        showed that it holds that list (item 0 is not compared on ArduPilot, which keeps its
        home there). MissionFailed (the vehicle's MAV_MISSION_RESULT), MissionConflict (a
        MissionFailed: the vehicle ran or holds another station's upload) or ProtocolTimeout
        otherwise."""
        conn = self.conn
        check = conn.config.verify_uploads if verify is None else verify
        skip_home = self.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        await conn.results.mission(
            (self.sysid, self.compid),
            lambda: conn.missions.start_upload(
                items,
                mission_type,
                target_system=self.sysid,
                target_component=self.compid,
                now_s=conn.node.now(),
                verify=check,
                skip_home=skip_home,
            ),
        )

    async def download_mission(self, *, mission_type: int = MISSION) -> tuple[MissionItem, ...]:
        conn = self.conn
        target = (self.sysid, self.compid)
        ev = await conn.results.mission(
            target,
            lambda: conn.missions.start_download(
                mission_type,
                target_system=self.sysid,
                target_component=self.compid,
                now_s=conn.node.now(),
            ),
        )
        assert isinstance(ev, DownloadComplete)
        return ev.items

    async def clear_mission(self, *, mission_type: int = MISSION) -> None:
        conn = self.conn
        await conn.results.mission(
            (self.sysid, self.compid),
            lambda: conn.missions.start_clear(
                mission_type,
                target_system=self.sysid,
                target_component=self.compid,
                now_s=conn.node.now(),
            ),
        )

    # -- parameters --------------------------------------------------------------------------

    @property
    def _param_encoding(self) -> Literal["bytewise", "cast"]:
        # ArduPilot carries integer parameters as floats; PX4 (and MAVLink's default) bytewise
        return "cast" if self.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA else "bytewise"

    async def get_param(self, name: str) -> Value:
        """Read one parameter by name (PARAM_REQUEST_READ); ParamError / ProtocolTimeout."""
        conn, target = self.conn, (self.sysid, self.compid)
        ev = await conn.results.param(
            (target, "read", name),
            lambda: conn.params.start_read(
                name,
                target_system=self.sysid,
                target_component=self.compid,
                now_s=conn.node.now(),
                encoding=self._param_encoding,
            ),
        )
        assert isinstance(ev, ParamReadComplete)
        return ev.param.value

    async def set_param(self, name: str, value: Value, *, param_type: int = REAL32) -> None:
        """Set a parameter (PARAM_SET), confirmed by the vehicle's PARAM_VALUE; ParamRejected
        (a ParamError) if the vehicle kept another value."""
        conn, target = self.conn, (self.sysid, self.compid)
        await conn.results.param(
            (target, "set", name),
            lambda: conn.params.start_set(
                name,
                value,
                param_type,
                target_system=self.sysid,
                target_component=self.compid,
                now_s=conn.node.now(),
                encoding=self._param_encoding,
            ),
        )

    async def list_params(self) -> tuple[Param, ...]:
        """Every parameter of the vehicle, by index (PARAM_REQUEST_LIST)."""
        conn, target = self.conn, (self.sysid, self.compid)
        ev = await conn.results.param(
            (target, "list", ""),
            lambda: conn.params.start_list(
                target_system=self.sysid,
                target_component=self.compid,
                now_s=conn.node.now(),
                encoding=self._param_encoding,
            ),
        )
        assert isinstance(ev, ParamListComplete)
        return ev.params

    # -- telemetry ---------------------------------------------------------------------------

    def telemetry(
        self, *types: str, maxsize: int = 1000, raise_on_loss: bool = True
    ) -> AsyncIterator[Message]:
        """Messages from this vehicle (all, or of the named types) as an async iterator. It
        ends with :class:`~mavswarm.mavlink.errors.LinkLost` when the vehicle's HEARTBEAT stops
        for ``ConnectionConfig.lost_after_s`` (at once if the vehicle is lost already); after
        :meth:`wait_alive`, a new iteration goes on cleanly."""
        return self.conn.messages(
            *types,
            sysid=self.sysid,
            maxsize=maxsize,
            raise_on_loss=raise_on_loss,
            compid=self.compid,
        )

    async def positions(
        self, *, maxsize: int = 100, raise_on_loss: bool = True
    ) -> AsyncIterator[Position]:
        """GLOBAL_POSITION_INT of this vehicle as :class:`Position` values (ends with
        LinkLost, as :meth:`telemetry`)."""
        async for msg in self.telemetry(
            "GLOBAL_POSITION_INT", maxsize=maxsize, raise_on_loss=raise_on_loss
        ):
            yield Position.from_message(msg)

    async def wait_alive(self, *, timeout_s: float = 10.0) -> None:
        """Return once the vehicle's HEARTBEAT is heard (at once if it is alive);
        ProtocolTimeout after ``timeout_s``."""
        conn = self.conn
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while not self.alive:
            left = end - loop.time()
            if left <= 0:
                raise ProtocolTimeout(f"waiting for vehicle {self.sysid} to come back")
            conn._changed.clear()
            await wait_event(conn._changed, left)


@contextlib.asynccontextmanager
async def connect(url: str, *, config: ConnectionConfig | None = None) -> AsyncIterator[Connection]:
    """``async with connect("udpin:0.0.0.0:14550") as conn:`` a ground station on ``url``
    (connection strings: :mod:`mavswarm.mavlink.transport`)."""
    cfg = config or ConnectionConfig()
    transport = await open_transport(url, loss=cfg.loss)
    node = Node(
        transport,
        system_id=cfg.system_id,
        component_id=cfg.component_id,
        signing=cfg.signing,
        router=Router(RouterConfig(lost_after_s=cfg.lost_after_s)),
    )
    conn = Connection(node, cfg)
    node.start()
    try:
        yield conn
    finally:
        await conn.close()


__all__ = [
    "DEFAULT_COMPONENT_ID",
    "DEFAULT_SYSTEM_ID",
    "Connection",
    "ConnectionConfig",
    "EventCallback",
    "Machine",
    "MessageCallback",
    "Node",
    "Position",
    "VehicleHandle",
    "connect",
    "open_node",
]
