"""The asyncio side: mode helpers, the Node runner over loopback UDP, and the ground facade."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from typing import Any

import pytest

from mavswarm.mavlink import dialect
from mavswarm.mavlink.client import Connection, ConnectionConfig, Node, Position, connect
from mavswarm.mavlink.command import (
    CommandConfig,
    CommandDispatcher,
    CommandReply,
    CommandRequest,
    CommandServer,
)
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import (
    CommandFailed,
    MissionFailed,
    ProtocolTimeout,
    UnknownMode,
    VehicleNotFound,
)
from mavswarm.mavlink.heartbeat import HeartbeatConfig, HeartbeatEmitter
from mavswarm.mavlink.mission import (
    MissionClient,
    MissionConfig,
    MissionItem,
    MissionServer,
    MissionTransferFailed,
    UploadComplete,
)
from mavswarm.mavlink.params import Param, ParamConfig, ParamRejected, ParamServer
from mavswarm.mavlink.signing import SigningConfig, key_from_passphrase
from mavswarm.mavlink.transport import LossConfig, open_transport

PX4 = mav.MAV_AUTOPILOT_PX4
ARDU = mav.MAV_AUTOPILOT_ARDUPILOTMEGA


# -- dialect helpers ---------------------------------------------------------------------------


def test_arducopter_modes() -> None:
    assert dialect.custom_mode_for(ARDU, "guided") == 4
    assert dialect.custom_mode_for(ARDU, "MISSION") == 3  # alias of AUTO
    assert dialect.set_mode_params(ARDU, "LAND") == (1.0, 9.0, 0.0)
    assert dialect.mode_name(ARDU, 6) == "RTL"
    assert dialect.mode_name(ARDU, 99) == "MODE(99)"
    with pytest.raises(KeyError, match="unknown ArduCopter mode 'fly'"):
        dialect.custom_mode_for(ARDU, "fly")


def test_px4_modes_pack_main_and_sub_mode() -> None:
    mission = dialect.custom_mode_for(PX4, "AUTO.MISSION")
    assert mission == (4 << 16) | (4 << 24)
    assert dialect.custom_mode_for(PX4, "mission") == mission
    assert dialect.set_mode_params(PX4, "offboard") == (1.0, 6.0, 0.0)
    assert dialect.set_mode_params(PX4, "hold") == (1.0, 4.0, 3.0)
    assert dialect.custom_mode_from_params(PX4, 4.0, 3.0) == dialect.custom_mode_for(PX4, "HOLD")
    assert dialect.mode_name(PX4, dialect.custom_mode_for(PX4, "RTL")) == "AUTO.RTL"
    assert dialect.mode_name(PX4, dialect.px4_custom_mode(3)) == "POSCTL"
    assert "AUTO.LAND" in dialect.mode_names(PX4)


def test_enum_and_message_helpers() -> None:
    assert dialect.enum_name("MAV_RESULT", 4) == "MAV_RESULT_FAILED"
    assert dialect.enum_name("MAV_RESULT", 250) == "250"
    assert dialect.enum_value("MAV_RESULT", "denied") == mav.MAV_RESULT_DENIED
    assert dialect.message_id("attitude") == mav.MAVLINK_MSG_ID_ATTITUDE
    assert dialect.message_id(0) == 0
    with pytest.raises(KeyError):
        dialect.message_id("NO_SUCH_MESSAGE")
    with pytest.raises(KeyError):
        dialect.enum_value("MAV_RESULT", "nope")


# -- Node ----------------------------------------------------------------------------------------


async def _pair(loss: float = 0.0) -> tuple[Node, Node, MissionServer, MissionClient]:
    server = MissionServer(system_id=1, component_id=1)
    client = MissionClient(system_id=255, component_id=190)
    vt = await open_transport("udpin:127.0.0.1:0")
    addr = vt.local_address
    assert addr is not None
    gt = await open_transport(
        f"udpout:127.0.0.1:{addr[1]}", loss=LossConfig(loss, seed=3) if loss else None
    )
    vehicle = Node(vt, system_id=1, component_id=1, machines=[server])
    ground = Node(gt, system_id=255, component_id=190, machines=[client])
    vehicle.start()
    ground.start()
    return vehicle, ground, server, client


async def test_node_runs_mission_upload_over_udp_with_loss() -> None:
    vehicle, ground, server, client = await _pair(loss=0.2)
    events: list[object] = []
    done = asyncio.Event()

    def on_event(ev: object) -> None:
        events.append(ev)
        if isinstance(ev, UploadComplete | MissionTransferFailed):
            done.set()

    ground.on_event(on_event)
    items = [MissionItem(seq=i, x=i, y=2 * i, z=5.0) for i in range(10)]
    try:
        client.start_upload(items, target_system=1, now_s=ground.now())
        ground.poke()
        await asyncio.wait_for(done.wait(), 60)
        assert isinstance(events[-1], UploadComplete)
        assert list(server.items()) == items
        assert ground.transport.stats.dropped_out + ground.transport.stats.dropped_in > 0
        # the vehicle learnt the ground station's address as a route
        assert vehicle.router.knows(255)
        assert ground.decode_stats.frames_in > 0
    finally:
        await ground.close()
        await vehicle.close()


async def test_node_survives_failing_callbacks_and_garbage() -> None:
    vehicle, ground, _server, _client = await _pair()

    def bad(msg: object, peer: object) -> None:
        raise RuntimeError("subscriber bug")

    vehicle.on_message(bad)
    seen = asyncio.Event()
    vehicle.on_message(lambda m, p: seen.set())
    try:
        ground.transport.send(b"\xfd\x01garbage-not-mavlink" * 3)
        ground.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        await asyncio.wait_for(seen.wait(), 10)
        assert vehicle.callback_errors == 1
        assert vehicle.decode_stats.bad_bytes > 0

        # a machine that raises is logged and counted; the node keeps running
        class Broken:
            def handle(self, msg: object, now_s: float) -> list[object]:
                raise ValueError("bug")

            def tick(self, now_s: float) -> list[object]:
                raise ValueError("bug")

            def drain(self) -> list[object]:
                return []

            def next_deadline(self) -> float | None:
                return 0.0

        vehicle.add_machine(Broken())
        seen.clear()
        ground.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        await asyncio.wait_for(seen.wait(), 10)
        await asyncio.sleep(0.05)
        assert vehicle.machine_errors >= 2
    finally:
        await ground.close()
        await vehicle.close()


# -- the ground facade against a tiny vehicle built from the core's vehicle roles ------------------

HOME_AMSL_M = 488.0


@dataclass
class _Telemetry:
    """A machine that emits GLOBAL_POSITION_INT at 20 Hz and any requested one-shot message."""

    vehicle: TinyVehicle
    next_s: float = 0.0
    extra: list[object] = field(default_factory=list)

    def handle(self, msg: object, now_s: float) -> list[object]:
        return []

    def tick(self, now_s: float) -> list[object]:
        if now_s >= self.next_s:
            self.next_s = now_s + 0.05
            v = self.vehicle
            self.extra.append(
                mav.MAVLink_global_position_int_message(
                    int(now_s * 1000) & 0xFFFFFFFF,
                    473977420,
                    85455940,
                    int((HOME_AMSL_M + v.alt_m) * 1000),
                    int(v.alt_m * 1000),
                    150,
                    -20,
                    0,
                    9000,
                )
            )
        return []

    def drain(self) -> list[object]:
        out, self.extra = self.extra, []
        return out

    def next_deadline(self) -> float | None:
        return self.next_s


class TinyVehicle:
    """Just enough of a vehicle: heartbeat, commands, missions, position; over udpout."""

    def __init__(self, sysid: int, autopilot: int) -> None:
        self.sysid = sysid
        self.autopilot = autopilot
        self.alt_m = 0.0
        self.commands: list[CommandRequest] = []
        self.setpoints: list[Any] = []
        self.command_frames = 0  # COMMAND_LONG frames that reached this vehicle at all
        self.intervals: dict[int, float] = {}
        self.heartbeat = HeartbeatEmitter(
            HeartbeatConfig(mav.MAV_TYPE_QUADROTOR, autopilot, interval_s=0.1),
            base_mode=mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        )
        d = CommandDispatcher()
        d.register(mav.MAV_CMD_COMPONENT_ARM_DISARM, self._arm)
        d.register(mav.MAV_CMD_DO_SET_MODE, self._set_mode)
        d.register(mav.MAV_CMD_NAV_TAKEOFF, self._takeoff)
        d.register(mav.MAV_CMD_NAV_LAND, self._ok)
        d.register(mav.MAV_CMD_SET_MESSAGE_INTERVAL, self._interval)
        d.register(mav.MAV_CMD_REQUEST_MESSAGE, self._request)
        self.command_server = CommandServer(d, system_id=sysid, component_id=1)
        self.mission_server = MissionServer(system_id=sysid, component_id=1)
        self.telemetry = _Telemetry(self)
        self.param_server = ParamServer(
            [
                Param("WPNAV_SPEED", 500.0),
                Param("FENCE_ENABLE", 1, mav.MAV_PARAM_TYPE_INT8),
                Param("SYSID_THISMAV", sysid, mav.MAV_PARAM_TYPE_INT32),
            ],
            system_id=sysid,
            component_id=1,
            encoding="bytewise" if autopilot == PX4 else "cast",
            on_set=lambda name, value: name != "SYSID_THISMAV",
        )
        self.node: Node | None = None

    @property
    def armed(self) -> bool:
        return bool(self.heartbeat.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)

    def _log(self, r: CommandRequest) -> None:
        self.commands.append(r)

    def _ok(self, r: CommandRequest) -> CommandReply:
        self._log(r)
        return CommandReply(mav.MAV_RESULT_ACCEPTED)

    def _arm(self, r: CommandRequest) -> CommandReply:
        self._log(r)
        flag = mav.MAV_MODE_FLAG_SAFETY_ARMED
        base = self.heartbeat.base_mode
        self.heartbeat.set_state(base_mode=base | flag if r.param1 == 1 else base & ~flag)
        return CommandReply(mav.MAV_RESULT_ACCEPTED)

    def _set_mode(self, r: CommandRequest) -> CommandReply:
        self._log(r)
        custom = dialect.custom_mode_from_params(self.autopilot, r.param2, r.param3)
        self.heartbeat.set_state(custom_mode=custom)
        return CommandReply(mav.MAV_RESULT_ACCEPTED)

    def _takeoff(self, r: CommandRequest) -> CommandReply:
        self._log(r)
        if not self.armed:
            return CommandReply(mav.MAV_RESULT_DENIED)
        self.alt_m = r.param7 - HOME_AMSL_M if self.autopilot == PX4 else r.param7
        return CommandReply(mav.MAV_RESULT_ACCEPTED)

    def _interval(self, r: CommandRequest) -> CommandReply:
        self._log(r)
        self.intervals[int(r.param1)] = r.param2
        return CommandReply(mav.MAV_RESULT_ACCEPTED)

    def _request(self, r: CommandRequest) -> CommandReply:
        self._log(r)
        if int(r.param1) != mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return CommandReply(mav.MAV_RESULT_UNSUPPORTED)
        self.telemetry.extra.append(
            mav.MAVLink_autopilot_version_message(
                0, 1, 2, 3, 4, b"\0" * 8, b"\0" * 8, b"\0" * 8, 0, 0, 0, b"\0" * 18
            )
        )
        return CommandReply(mav.MAV_RESULT_ACCEPTED)

    async def start(
        self, port: int, *, url: str | None = None, signing: SigningConfig | None = None
    ) -> TinyVehicle:
        """Send to a ground station listening on ``port`` (or open ``url`` instead)."""
        t = await open_transport(url or f"udpout:127.0.0.1:{port}")
        self.node = Node(
            t,
            system_id=self.sysid,
            component_id=1,
            signing=signing,
            machines=[
                self.heartbeat,
                self.command_server,
                self.mission_server,
                self.telemetry,
                self.param_server,
            ],
        )
        self.node.on_message(self._watch)
        self.node.start()
        return self

    def _watch(self, msg: object, peer: object) -> None:
        if isinstance(msg, mav.MAVLink_set_position_target_local_ned_message):
            self.setpoints.append(msg)
        if isinstance(msg, mav.MAVLink_command_long_message):
            self.command_frames += 1

    async def stop(self) -> None:
        if self.node is not None:
            await self.node.close()


FAST = ConnectionConfig(
    heartbeat_interval_s=0.2,
    lost_after_s=0.6,
    command=CommandConfig(timeout_s=0.2, retries=3),
    mission=MissionConfig(timeout_s=0.3, item_timeout_s=0.1, retries=3),
    params=ParamConfig(timeout_s=0.2, gap_timeout_s=0.1, retries=2),
)


def _port(conn: Connection) -> int:
    addr = conn.node.transport.local_address
    assert addr is not None
    return addr[1]


async def _eventually(cond: object, timeout_s: float = 5.0) -> None:
    assert callable(cond)
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not cond():
        assert loop.time() < end, "condition not reached"
        await asyncio.sleep(0.01)


async def test_facade_against_an_arducopter_like_vehicle() -> None:
    async with connect("udpin:127.0.0.1:0", config=FAST) as conn:
        v = await TinyVehicle(1, ARDU).start(_port(conn))
        try:
            (h,) = await conn.wait_vehicles(1, timeout_s=5)
            assert h.sysid == 1
            assert h.autopilot == ARDU
            with pytest.raises(CommandFailed) as failed:
                # not armed: the vehicle denies
                await h.takeoff(10.0)
            assert failed.value.result == mav.MAV_RESULT_DENIED
            assert failed.value.command == mav.MAV_CMD_NAV_TAKEOFF
            await h.set_mode("guided")
            await h.arm()
            assert v.armed
            await _eventually(lambda: h.armed and h.mode == "GUIDED")
            with pytest.raises(UnknownMode) as bad:
                await h.set_mode("warp")
            assert "GUIDED" in bad.value.known
            await h.takeoff(10.0)
            assert v.alt_m == 10.0
            await h.set_message_interval("ATTITUDE", interval_s=0.1)
            assert v.intervals == {mav.MAVLINK_MSG_ID_ATTITUDE: 100000.0}
            items = [MissionItem(seq=i, x=473977420 + i, y=85455940, z=10.0) for i in range(25)]
            await h.upload_mission(items)
            assert list(v.mission_server.items()) == items
            assert list(await h.download_mission()) == items
            await h.clear_mission()
            assert v.mission_server.items() == ()
            async for pos in h.positions():
                assert isinstance(pos, Position)
                assert pos.sysid == 1
                assert pos.relative_alt_m == pytest.approx(10.0)
                assert pos.alt_amsl_m == pytest.approx(HOME_AMSL_M + 10.0)
                assert pos.vn_m_s == pytest.approx(1.5)
                break
            got_version = asyncio.ensure_future(anext(h.telemetry("AUTOPILOT_VERSION")))
            await asyncio.sleep(0)
            await h.request_message("AUTOPILOT_VERSION")
            version = await asyncio.wait_for(got_version, 5)
            assert version.get_srcSystem() == 1
            h.send_velocity_ned(1.0, -2.0, 0.5, yaw_rate_rad_s=0.1)
            await _eventually(lambda: bool(v.setpoints))
            sp = v.setpoints[0]
            assert (sp.vx, sp.vy, sp.vz) == (1.0, -2.0, 0.5)
            assert sp.yaw_rate == pytest.approx(0.1)
            assert sp.type_mask & 0b111 == 0b111  # positions ignored
            await h.land()
            await h.disarm()
            assert not v.armed
        finally:
            await v.stop()


async def test_px4_modes_and_takeoff_altitude_amsl() -> None:
    async with connect("udpin:127.0.0.1:0", config=FAST) as conn:
        v = await TinyVehicle(3, PX4).start(_port(conn))
        try:
            (h,) = await conn.wait_vehicles(1, timeout_s=5)
            await h.set_mode("HOLD")
            await _eventually(lambda: h.mode == "AUTO.LOITER")
            await _eventually(lambda: h.position is not None)
            await h.arm()
            await h.takeoff(7.5)
            takeoff = [c for c in v.commands if c.command == mav.MAV_CMD_NAV_TAKEOFF][-1]
            assert takeoff.param7 == pytest.approx(HOME_AMSL_M + 7.5)
            assert v.alt_m == pytest.approx(7.5)
        finally:
            await v.stop()


async def test_many_vehicles_on_one_port_commands_routed_to_the_right_one() -> None:
    async with connect("udpin:127.0.0.1:0", config=FAST) as conn:
        port = _port(conn)
        vs = [await TinyVehicle(s, ARDU).start(port) for s in (1, 2, 3)]
        try:
            hs = await conn.wait_vehicles(3, timeout_s=5)
            assert [h.sysid for h in hs] == [1, 2, 3]
            await conn.vehicle(2).arm()
            assert [v.armed for v in vs] == [False, True, False]
            # routed by target: the other vehicles never even received the frame
            assert [v.command_frames > 0 for v in vs] == [False, True, False]
            assert [len(v.commands) for v in vs] == [0, 1, 0]
            gcs_id = conn.config.system_id
            await _eventually(
                lambda: all(v.node is not None and v.node.router.knows(gcs_id) for v in vs)
            )
            uploads = [h.upload_mission([MissionItem(seq=0, z=float(h.sysid))]) for h in hs]
            await asyncio.gather(*uploads)
            assert [v.mission_server.items()[0].z for v in vs] == [1.0, 2.0, 3.0]
        finally:
            for v in vs:
                await v.stop()


async def test_timeouts_lost_vehicles_and_unknown_vehicles_are_typed() -> None:
    async with connect("udpin:127.0.0.1:0", config=FAST) as conn:
        with pytest.raises(ProtocolTimeout, match="waiting for 1 vehicles"):
            await conn.wait_vehicles(1, timeout_s=0.2)
        with pytest.raises(VehicleNotFound):
            conn.vehicle(99)
        v = TinyVehicle(5, ARDU)
        v.command_server.handler = lambda r: (_ for _ in ()).throw(AssertionError("not here"))
        await v.start(_port(conn))
        assert v.node is not None
        v.node.machines.remove(v.command_server)  # a vehicle that ignores commands
        v.node.machines.remove(v.mission_server)
        try:
            (h,) = await conn.wait_vehicles(1, timeout_s=5)
            with pytest.raises(ProtocolTimeout, match="MAV_CMD_COMPONENT_ARM_DISARM") as t:
                await h.arm()
            assert t.value.retries == 3
            with pytest.raises(ProtocolTimeout):
                await asyncio.wait_for(h.download_mission(), 30)
        finally:
            await v.stop()
        await _eventually(lambda: not h.alive, timeout_s=5)
        assert conn.vehicles() == []
        assert conn.vehicle(5) is h


async def test_mission_refused_by_vehicle_is_mission_failed() -> None:
    async with connect("udpin:127.0.0.1:0", config=FAST) as conn:
        v = TinyVehicle(1, ARDU)
        v.mission_server.max_items = 3
        await v.start(_port(conn))
        try:
            (h,) = await conn.wait_vehicles(1, timeout_s=5)
            with pytest.raises(MissionFailed) as failed:
                await h.upload_mission([MissionItem(seq=i) for i in range(5)])
            assert failed.value.result == mav.MAV_MISSION_NO_SPACE
        finally:
            await v.stop()


@pytest.mark.parametrize("autopilot", [ARDU, PX4])
async def test_parameters_read_set_list(autopilot: int) -> None:
    async with connect("udpin:127.0.0.1:0", config=FAST) as conn:
        v = await TinyVehicle(4, autopilot).start(_port(conn))
        try:
            (h,) = await conn.wait_vehicles(1, timeout_s=5)
            assert await h.get_param("WPNAV_SPEED") == 500.0
            assert await h.get_param("SYSID_THISMAV") == 4
            await h.set_param("FENCE_ENABLE", 0, param_type=mav.MAV_PARAM_TYPE_INT8)
            assert v.param_server.get("FENCE_ENABLE").value == 0
            await h.set_param("WPNAV_SPEED", 750.0)
            assert v.param_server.get("WPNAV_SPEED").value == 750.0
            with pytest.raises(ParamRejected):
                await h.set_param("SYSID_THISMAV", 9, param_type=mav.MAV_PARAM_TYPE_INT32)
            params = await h.list_params()
            assert [(p.name, p.value) for p in params] == [
                ("WPNAV_SPEED", 750.0),
                ("FENCE_ENABLE", 0),
                ("SYSID_THISMAV", 4),
            ]
            with pytest.raises(ProtocolTimeout):
                await h.get_param("NO_SUCH")
        finally:
            await v.stop()


async def test_signed_link_ignores_unsigned_and_wrongly_signed_vehicles() -> None:
    key = key_from_passphrase("swarm secret")
    cfg = ConnectionConfig(
        heartbeat_interval_s=0.1,
        lost_after_s=0.6,
        command=FAST.command,
        signing=SigningConfig(key, link_id=1),
    )
    async with connect("udpin:127.0.0.1:0", config=cfg) as conn:
        port = _port(conn)
        good = await TinyVehicle(1, ARDU).start(port, signing=SigningConfig(key, link_id=2))
        unsigned = await TinyVehicle(2, ARDU).start(port)
        wrong = await TinyVehicle(3, ARDU).start(
            port, signing=SigningConfig(key_from_passphrase("guess"), link_id=3)
        )
        try:
            (h,) = await conn.wait_vehicles(1, timeout_s=5)
            await h.arm()  # the signed vehicle accepts our signed command
            assert good.armed
            await asyncio.sleep(0.3)
            assert [v.sysid for v in conn.vehicles()] == [1]
            stats = conn.node.decode_stats
            assert stats.unsigned_rejected > 0
            assert stats.bad_signature > 0
            # and the vehicles that do not share the key never accepted our frames either
            assert unsigned.node is not None
            assert unsigned.node.decode_stats.frames_in > 0  # unsigned side accepts all
            assert wrong.node is not None
            assert wrong.node.decode_stats.bad_signature > 0
            assert wrong.node.decode_stats.frames_in == 0
        finally:
            for v in (good, unsigned, wrong):
                await v.stop()
