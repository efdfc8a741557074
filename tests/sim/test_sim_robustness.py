"""Valid-looking values must not take the stub down (issue 10, items 1 and 6): parameters keep
to the autopilots' published ranges and are refused the way each autopilot refuses a write;
telemetry saturates; one vehicle's exception stays with that vehicle; the peer table of a UDP
port is bounded and forgets silent senders."""

from __future__ import annotations

import asyncio
import functools
import json
import logging
import math
import socket
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from mavswarm.errors import InputError
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.scenario import load_scenario
from sim import telemetry as tm
from sim.cli import main as sim_main
from sim.swarm import Swarm, SwarmConfig, config_from_scenario, specs_for
from tests.sim.sim_helpers import running_sim, wait_until
from tests.sim.stub_process import stub_process, wait_heartbeat
from tests.sim.test_sim_faults import stamp

ROOT = Path(__file__).resolve().parents[2]
R32 = mav.MAV_PARAM_TYPE_REAL32


def param_set(
    sw: Swarm, i: int, name: str, value: float, ptype: int = R32
) -> tuple[list[Any], list[str]]:
    """PARAM_SET to vehicle ``i``: (PARAM_VALUE answers, STATUSTEXTs) of the next step."""
    sid = sw.vehicles[i].system_id
    sw.drain(i)
    sw.handle(i, stamp(mav.MAVLink_param_set_message(sid, 1, name.encode(), value, ptype)))
    sw.run_steps(5)
    out = sw.drain(i)
    values = [m for m in out if m.get_type() == "PARAM_VALUE"]
    texts = [m.text for m in out if m.get_type() == "STATUSTEXT"]
    return values, texts


@pytest.mark.parametrize(
    ("autopilot", "name", "value", "kept"),
    [
        ("ardupilot", "WPNAV_SPEED", 1e6, 1000.0),
        ("ardupilot", "WPNAV_ACCEL", 1e6, 250.0),
        ("ardupilot", "WPNAV_SPEED_UP", -250.0, 250.0),
        ("px4", "MPC_XY_VEL_MAX", 3e38, 12.0),
        ("px4", "MIS_TAKEOFF_ALT", 3e38, 2.5),
        ("px4", "MPC_Z_VEL_MAX_DN", -1.0, 1.5),
    ],
)
def test_param_set_outside_the_published_range_is_refused(
    autopilot: str, name: str, value: float, kept: float
) -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, autopilot)))
    lim = sw.limits
    limits_before = [
        float(lim.speed_xy_m_s[0]),
        float(lim.accel_xy_m_s2[0]),
        float(lim.speed_up_m_s[0]),
    ]
    values, texts = param_set(sw, 0, name, value)
    # both autopilots answer a write they do not take with PARAM_VALUE holding the old value
    assert [(m.param_id, m.param_value) for m in values] == [(name, pytest.approx(kept))]
    assert sw.vehicles[0].params[name] == pytest.approx(kept)
    assert sw.nodes[0].params.get(name).value == pytest.approx(kept)
    assert [lim.speed_xy_m_s[0], lim.accel_xy_m_s2[0], lim.speed_up_m_s[0]] == pytest.approx(
        limits_before
    )
    if autopilot == "ardupilot":
        assert f"Param write denied ({name})" in texts
    else:
        assert texts == []


def test_param_set_inside_the_range_is_taken() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(2, ["ardupilot", "px4"])))
    values, _ = param_set(sw, 0, "WPNAV_SPEED", 2000.0)
    assert values[-1].param_value == 2000.0
    assert sw.limits.speed_xy_m_s[0] == pytest.approx(20.0)
    values, _ = param_set(sw, 1, "MPC_XY_VEL_MAX", 20.0)
    assert values[-1].param_value == 20.0
    assert sw.limits.speed_xy_m_s[1] == pytest.approx(20.0)


def test_arducopter_ignores_a_non_finite_param_set() -> None:
    # GCS_MAVLINK::handle_param_set returns on NaN/inf without an answer; PX4 answers (refused)
    sw = Swarm(SwarmConfig(vehicles=specs_for(2, ["ardupilot", "px4"])))
    values, _ = param_set(sw, 0, "WPNAV_SPEED", math.nan)
    assert values == []
    values, _ = param_set(sw, 1, "MPC_XY_VEL_MAX", math.inf)
    assert [m.param_value for m in values] == [pytest.approx(12.0)]


def test_overrides_outside_the_range_are_refused_before_anything_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ValueError, match=r"WPNAV_SPEED must be within 20\.\.2000"):
        Swarm(SwarmConfig(vehicles=specs_for(1), params={"WPNAV_SPEED": 1e6}))
    assert sim_main(["--param", "MPC_XY_VEL_MAX=3e38", "--duration", "0.1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--param MPC_XY_VEL_MAX=3e38: MPC_XY_VEL_MAX must be within 0..20" in err
    assert sim_main(["--param", "WPNAV_SPEED=fast", "--duration", "0.1", "--quiet"]) == 2
    assert "'fast' is not a number" in capsys.readouterr().err
    scenario = json.loads((ROOT / "missions" / "sim-two-drones.json").read_text())
    scenario.setdefault("params", {})["WPNAV_SPEED_UP"] = -250
    bad = tmp_path / "bad-speed.json"
    bad.write_text(json.dumps(scenario))
    with pytest.raises(InputError, match=r"bad-speed\.json: params\.WPNAV_SPEED_UP: "):
        config_from_scenario(load_scenario(bad))


@pytest.mark.parametrize("range_max_m", [656.0, 700.0, 1e6])
def test_scenario_range_beyond_obstacle_distance_is_a_clear_error(
    range_max_m: float, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = json.loads((ROOT / "missions" / "sim-two-drones.json").read_text())
    scenario.setdefault("params", {})["range_max_m"] = range_max_m
    path = tmp_path / "far.json"
    path.write_text(json.dumps(scenario))
    code = sim_main(
        [
            "--scenario",
            str(path),
            "--duration",
            "0.1",
            "--quiet",
            "--local-port-base",
            "0",
            "--api-port-base",
            "0",
            "--gcs-port",
            "0",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert f"{path}: params.range_max_m: range_max_m must be within 0.2..655 m" in err
    assert "Traceback" not in err


def test_longest_accepted_range_packs() -> None:
    scenario = load_scenario(ROOT / "missions" / "sim-two-drones.json")
    scenario = type(scenario)(**{**scenario.__dict__, "params": {"range_max_m": 655.0}})
    sw = Swarm(config_from_scenario(scenario), scenario)
    cm = sw.obstacle_distances_cm(np.array([0]))
    msg = tm.obstacle_distance(sw.vehicles[0], sw, cm[0])
    msg.pack(mav.MAVLink(None, 1, 1))
    assert msg.max_distance == 65500
    assert max(msg.distances) <= 65501


def test_saturated_telemetry_of_a_vehicle_faster_than_its_fields() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1)))
    sw.state.vel_ned_m_s[0] = [900.0, -900.0, 400.0]  # beyond int16 cm/s, uint16 cm/s
    gps = tm.gps_raw_int(sw.vehicles[0], sw)
    gpi = tm.global_position_int(sw.vehicles[0], sw)
    gps.pack(mav.MAVLink(None, 1, 1))
    gpi.pack(mav.MAVLink(None, 1, 1))
    assert gps.vel == 65535
    assert (gpi.vx, gpi.vy, gpi.vz) == (32767, -32768, 32767)


# -- containment --------------------------------------------------------------------------------


def test_an_exception_in_one_vehicle_stays_with_that_vehicle(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(3)))
    bad = sw.vehicles[1]

    def broken_update() -> None:
        raise ZeroDivisionError("controller bug")

    def broken_build(*args: Any) -> Any:
        if args and args[0] is sw.vehicles[2]:
            raise OverflowError("builder bug")
        return real_build(*args)

    real_build = tm.gps_raw_int
    monkeypatch.setattr(bad, "update", broken_update)
    monkeypatch.setattr(tm, "gps_raw_int", broken_build)
    with caplog.at_level(logging.WARNING, logger="sim"):
        sw.run_steps(200)
    for i in range(3):
        sw.drain(i)
    sw.run_steps(100)
    kinds = [{m.get_type() for m in sw.drain(i)} for i in range(3)]
    assert "GPS_RAW_INT" in kinds[0]
    assert "HEARTBEAT" in kinds[0]
    assert "GPS_RAW_INT" not in kinds[2]
    assert "HEARTBEAT" in kinds[2]
    assert kinds[1] == set()
    assert bad.failed
    assert not sw.targets.motors_on[1]
    assert sw.summary()["failed_vehicles"] == [2]
    assert sw.summary()["faults"] >= 2
    lines = [r.getMessage() for r in caplog.records]
    assert any(
        line.startswith("vehicle 2 failed while running its controller: ZeroDivisionError")
        for line in lines
    )
    assert sum("vehicle 3: building message 24 failed (OverflowError" in ln for ln in lines) == 1


def test_an_exception_while_handling_a_message_drops_only_that_message(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(1)))

    def broken(msg: Any) -> None:
        raise KeyError("handler bug")

    monkeypatch.setattr(sw.vehicles[0], "setpoint_local", broken)
    sw.handle(
        0,
        stamp(
            mav.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0, 0
            )
        ),
    )
    sw.handle(
        0,
        stamp(
            mav.MAVLink_command_long_message(
                1,
                1,
                mav.MAV_CMD_REQUEST_MESSAGE,
                0,
                mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                0,
                0,
                0,
                0,
                0,
                0,
            )
        ),
    )
    assert "COMMAND_ACK" in {m.get_type() for m in sw.drain(0)}
    assert not sw.vehicles[0].failed
    assert sw.summary()["faults"] == 1


def test_stub_process_survives_huge_speed_params_and_a_far_target() -> None:
    """The issue's reproduction: PARAM_SET WPNAV_SPEED=1e6 and WPNAV_ACCEL=1e6, then a far
    position target. Before: the vehicle passed 655 m/s, GPS_RAW_INT raised struct.error and
    the process exited 1. Now the writes are refused, the vehicle flies at WPNAV_SPEED and
    telemetry of both vehicles goes on."""
    with stub_process("--gps-noise-m", "0", vehicles=2, speedup=10) as stub:
        m = stub.client(1)
        wait_heartbeat(m)
        for name in ("WPNAV_SPEED", "WPNAV_ACCEL"):
            m.mav.param_set_send(1, 1, name.encode(), 1e6, R32)
        refused: dict[str, float] = {}
        end = time.monotonic() + 10
        while len(refused) < 2 and time.monotonic() < end:
            pv = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if pv is not None:
                refused[pv.param_id] = pv.param_value
        assert refused == {"WPNAV_SPEED": 1000.0, "WPNAV_ACCEL": 250.0}
        m.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
        m.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        m.mav.command_long_send(1, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 1.5)
        end = time.monotonic() + 15
        while time.monotonic() < end:  # up at the takeoff altitude
            msg = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5)
            if msg is not None and msg.relative_alt > 1100 and abs(msg.vz) < 5:
                break  # the takeoff is over (setpoints during it are not acted on)
        for _ in range(10):
            m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m.mav.set_position_target_local_ned_send(
                0,
                1,
                1,
                mav.MAV_FRAME_LOCAL_NED,
                0b0000_1111_1111_1000,
                9e5,
                9e5,
                -1.5,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )
            time.sleep(0.1)
        fastest = 0.0
        seen = set()
        end = time.monotonic() + 3
        while time.monotonic() < end:
            m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            msg = m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5)
            if msg is not None:
                seen.add(msg.get_srcSystem())
                fastest = max(fastest, math.hypot(msg.vx, msg.vy) / 100)
        assert stub.alive()
        assert seen == {1}  # this link is vehicle 1's own port
        assert 1.0 < fastest <= 10.5  # flies towards the target, at most WPNAV_SPEED
        m.close()
        g = mavutil.mavlink_connection(f"udpin:127.0.0.1:{stub.gcs_port}")
        both: set[int] = set()
        end = time.monotonic() + 5
        while both != {1, 2} and time.monotonic() < end:
            msg = g.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None:
                both.add(msg.get_srcSystem())
        g.close()
        assert both == {1, 2}
        stub.stop()
    assert stub.returncode == 0, stub.output
    assert "Traceback" not in stub.output
    assert stub.summary["faults"] == 0
    assert stub.summary["failed_vehicles"] == []


# -- peers --------------------------------------------------------------------------------------


def _heartbeat_frame(sysid: int) -> bytes:
    link = mav.MAVLink(None, srcSystem=sysid, srcComponent=190)
    return bytes(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, 8, 0, 0, 0, 3).pack(link))


async def test_peer_table_forgets_silent_senders_and_stays_bounded() -> None:
    async with running_sim(
        1, speedup=2.0, port_options={"max_peers": 4, "peer_timeout_s": 1.0}
    ) as sim:
        ep = sim.server.sockets[0]
        port = sim.local_port(1)
        frame = _heartbeat_frame(250)
        live = _udp()
        quiet = _udp()
        oneshots: list[socket.socket] = []  # kept open: no port is reused by the next one

        async def keep_live() -> None:  # a client that sends HEARTBEAT at 5 Hz
            while True:
                live.sendto(frame, ("127.0.0.1", port))
                await asyncio.sleep(0.2)

        keeper = asyncio.create_task(keep_live())
        try:
            quiet.sendto(frame, ("127.0.0.1", port))  # one datagram, then silence
            await wait_until(lambda: quiet.getsockname() in ep.heard_s, 10, "quiet answered")
            await wait_until(lambda: _drain(quiet) > 0, 10, "telemetry to the quiet sender")
            # expiry: the silent sender is dropped, the live one stays
            await wait_until(lambda: quiet.getsockname() not in ep.heard_s, 10, "expiry")
            assert ep.peers_expired >= 1
            assert ep.peers_evicted == 0
            _drain(quiet)
            _drain(live)
            await asyncio.sleep(1.0)
            assert _drain(quiet) == 0  # expired: nothing is sent to it any more
            assert live.getsockname() in ep.heard_s
            assert _drain(live) > 0  # the live client keeps receiving
            # bound: 200 one-shot senders never grow the table past max_peers
            rx0 = ep.rx_datagrams
            sizes = []
            for k in range(200):
                s = _udp()
                s.sendto(frame, ("127.0.0.1", port))
                oneshots.append(s)
                if k % 10 == 0:
                    await wait_until(functools.partial(_at_least, ep, rx0 + k + 1), 10, "rx")
                    sizes.append(len(ep.heard_s))
            junk = _udp()
            junk.sendto(b"\x00" * 64, ("127.0.0.1", port))  # no valid frame: never a peer
            oneshots.append(junk)
            await wait_until(lambda: ep.rx_datagrams >= rx0 + 201, 10, "every datagram")
            assert max(sizes) <= 4
            assert len(ep.heard_s) <= 4
            assert junk.getsockname() not in ep.heard_s
            assert ep.peers_evicted + ep.peers_expired >= 200 - 4
            assert ep.decoders.keys() == ep.heard_s.keys()
            # the live client is back within one heartbeat and keeps receiving
            await wait_until(lambda: live.getsockname() in ep.heard_s, 10, "live re-admitted")
            _drain(live)
            await wait_until(lambda: _drain(live) > 0, 10, "telemetry to the live client")
        finally:
            keeper.cancel()
            for s in [live, quiet, *oneshots]:
                s.close()


def _at_least(ep: Any, n: int) -> bool:
    return bool(ep.rx_datagrams >= n)


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _drain(s: socket.socket) -> int:
    n = 0
    while True:
        try:
            s.recv(65536)
        except BlockingIOError:
            return n
        n += 1


@pytest.mark.parametrize(
    ("autopilot", "result"),
    [("px4", mav.MAV_RESULT_FAILED), ("ardupilot", mav.MAV_RESULT_ACCEPTED)],
)
def test_heartbeat_interval_is_fixed_on_px4_only(autopilot: str, result: int) -> None:
    from tests.sim.test_sim_faults import command

    sw = Swarm(SwarmConfig(vehicles=specs_for(1, autopilot)))
    assert (
        command(sw, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HEARTBEAT, 1e9)
        == result
    )
    sw.drain(0)
    sw.run_steps(300)
    beats = [m for m in sw.drain(0) if m.get_type() == "HEARTBEAT"]
    assert (len(beats) >= 2) == (autopilot == "px4")
