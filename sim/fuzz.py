"""Hostile MAVLink for the running stub: datagram generators, a paced sender and a probe that
checks the stub still answers a normal client. Used by ``tests/sim/test_sim_fuzz.py`` (a
bounded run) and ``tools/fuzz_sim.py`` (long runs, a table and JSON).

Frame layout and checksums follow the MAVLink serialization guide
(https://mavlink.io/en/guide/serialization.html): MAVLink 2 frames ``0xFD len incompat compat
seq sysid compid msgid[3] payload crc[2]``, the X.25 CRC over everything after the magic byte
plus the message's ``CRC_EXTRA``, and payload truncation (a receiver zero-fills a payload shorter
than the message, so a "truncated" frame is valid and reads as zeros: target 0/0, value 0).

Categories (each datagram is one of them):

- ``random_bytes``: 1..300 random bytes (sometimes starting with a magic byte);
- ``random_frames``: well-formed MAVLink 2 frames (valid CRC) of a random message id of the
  dialect, random payload of random length, random sender;
- ``truncated``: real messages the stub handles (commands, calibration commands, missions,
  parameters, setpoints, MAVLink FTP requests), their payload cut short and the CRC
  recomputed;
- ``extreme_values``: SET_POSITION_TARGET_LOCAL_NED/GLOBAL_INT, PARAM_SET, COMMAND_LONG/INT,
  SET_MODE, MISSION_ITEM_INT with NaN, infinities, float32 extremes, denormals and integer
  extremes, and MANUAL_CONTROL / RC_CHANNELS_OVERRIDE at their integer extremes, addressed to
  the vehicles;
- ``mavlink1``: MAVLink 1 frames (0xFE) of random ids with valid CRC and random payloads.

One ``extreme_values`` datagram in ten is a LOG_REQUEST_LIST/DATA/END or LOG_ERASE with extreme
ids, offsets and counts (the flight logs, ``sim.logs``).
"""

from __future__ import annotations

import math
import random
import socket
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from mavswarm.mavlink.dialect import mavlink as mav

CATEGORIES = ("random_bytes", "random_frames", "truncated", "extreme_values", "mavlink1")

_FLOATS = (
    math.nan,
    math.inf,
    -math.inf,
    3.4028234663852886e38,
    -3.4028234663852886e38,
    1.4e-45,
    -1.4e-45,
    0.0,
    -0.0,
    1e6,
    -1e6,
    1e9,
    21196.0,
    1.0,
    4.0,
    6.0,
)
_INTS32 = (0, 1, -1, 2**31 - 1, -(2**31), 0x7FFF_FFFF, 900_000_000, -900_000_000)
_COMMANDS = (
    mav.MAV_CMD_COMPONENT_ARM_DISARM,
    mav.MAV_CMD_DO_SET_MODE,
    mav.MAV_CMD_NAV_TAKEOFF,
    mav.MAV_CMD_NAV_LAND,
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mav.MAV_CMD_DO_CHANGE_SPEED,
    mav.MAV_CMD_MISSION_START,
    mav.MAV_CMD_DO_REPOSITION,
    mav.MAV_CMD_DO_SET_HOME,
    mav.MAV_CMD_CONDITION_YAW,
    mav.MAV_CMD_SET_MESSAGE_INTERVAL,
    mav.MAV_CMD_REQUEST_MESSAGE,
    mav.MAV_CMD_DO_SET_MISSION_CURRENT,
    mav.MAV_CMD_DO_PAUSE_CONTINUE,
    mav.MAV_CMD_GET_HOME_POSITION,
    mav.MAV_CMD_INJECT_FAILURE,
    # the camera component's (sim.camera; addressed to component 100 below)
    mav.MAV_CMD_IMAGE_START_CAPTURE,
    mav.MAV_CMD_IMAGE_STOP_CAPTURE,
    mav.MAV_CMD_REQUEST_CAMERA_INFORMATION,
    mav.MAV_CMD_REQUEST_CAMERA_IMAGE_CAPTURE,
    mav.MAV_CMD_SET_CAMERA_MODE,
    mav.MAV_CMD_DO_ORBIT,
    0,
    65535,
)
_FTP_PATHS = (b"/", b"@PARAM/param.pck", b"@MISSION/mission.dat", b"/fs/microsd/params", b"x" * 300)
_CALIBRATION_COMMANDS = (  # sim/calibration.py, sim/compass_cal.py
    mav.MAV_CMD_PREFLIGHT_CALIBRATION,
    mav.MAV_CMD_ACCELCAL_VEHICLE_POS,
    mav.MAV_CMD_DO_START_MAG_CAL,
    mav.MAV_CMD_DO_ACCEPT_MAG_CAL,
)
_PARAMS = (
    b"WPNAV_SPEED",
    b"WPNAV_ACCEL",
    b"WPNAV_SPEED_UP",
    b"MPC_XY_VEL_MAX",
    b"MIS_TAKEOFF_ALT",
    b"GUID_TIMEOUT",
    b"COM_OF_LOSS_T",
    b"DISARM_DELAY",
    b"RTL_ALT",
    b"SYSID_THISMAV",
    b"MAV_SYS_ID",
    b"SYS_FAILURE_EN",
    b"RC_OVERRIDE_TIME",
    b"COM_RC_LOSS_T",
    b"SIM_GPS_DISABLE",
    b"SIM_ENGINE_FAIL",
    b"SIM_BATT_VOLTAGE",
    b"FOLL_ENABLE",
    b"FOLL_OFS_X",
    b"FLW_TGT_HT",
    b"FLW_TGT_DST",
    b"NOPE",
    b"",
    # from the generated tables (sim/params): a REAL32, an INT16, a default outside its range
    b"FENCE_RADIUS",
    b"MPC_TILTMAX_AIR",
    b"RC1_MIN",
    b"BAT1_N_CELLS",
)


def _crc(data: bytes, extra: int) -> int:
    crc = mav.x25crc(data)
    crc.accumulate(bytes([extra]))
    return int(crc.crc)


def frame_v2(
    msgid: int, payload: bytes, *, sysid: int = 255, compid: int = 190, seq: int = 0
) -> bytes:
    """A MAVLink 2 frame with a valid CRC (``payload`` as given: short is legal)."""
    cls = mav.mavlink_map.get(msgid)
    extra = cls.crc_extra if cls is not None else 0
    header = bytes(
        [
            len(payload),
            0,
            0,
            seq & 0xFF,
            sysid,
            compid,
            msgid & 0xFF,
            (msgid >> 8) & 0xFF,
            (msgid >> 16) & 0xFF,
        ]
    )
    body = header + payload
    return b"\xfd" + body + struct.pack("<H", _crc(body, extra))


def frame_v1(
    msgid: int, payload: bytes, *, sysid: int = 255, compid: int = 190, seq: int = 0
) -> bytes:
    """A MAVLink 1 frame (message ids 0..255) with a valid CRC."""
    cls = mav.mavlink_map.get(msgid)
    extra = cls.crc_extra if cls is not None else 0
    body = bytes([len(payload), seq & 0xFF, sysid, compid, msgid & 0xFF]) + payload
    return b"\xfe" + body + struct.pack("<H", _crc(body, extra))


def _payload(msg: Any) -> bytes:
    """The (untruncated) MAVLink 2 payload of a pymavlink message."""
    buf = bytes(msg.pack(mav.MAVLink(None, srcSystem=255, srcComponent=190)))
    n = buf[1]
    full = msg.unpacker.size if hasattr(msg, "unpacker") else n
    return buf[10 : 10 + n].ljust(full, b"\x00")


class Generator:
    """Datagrams of each category for vehicles ``system_ids`` (seeded, reproducible)."""

    def __init__(
        self,
        seed: int,
        system_ids: Sequence[int],
        lat_deg: float = 47.397742,
        lon_deg: float = 8.545594,
    ) -> None:
        self.rng = random.Random(seed)
        self.ids = list(system_ids)
        self.lat_e7 = round(lat_deg * 1e7)
        self.lon_e7 = round(lon_deg * 1e7)
        self.msgids = sorted(mav.mavlink_map)
        self.seq = 0

    def datagram(self, category: str) -> bytes:
        return getattr(self, category)()

    def _sender(self) -> tuple[int, int]:
        r = self.rng
        return r.choice([255, 255, 1, 0, r.randrange(256)]), r.choice([190, 0, 1, r.randrange(256)])

    def _next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFF
        return self.seq

    def random_bytes(self) -> bytes:
        r = self.rng
        data = r.randbytes(r.randint(1, 300))
        if r.random() < 0.3:
            data = r.choice([b"\xfd", b"\xfe"]) + data
        return data

    def random_frames(self) -> bytes:
        r = self.rng
        frames = []
        for _ in range(r.randint(1, 4)):
            msgid = r.choice(self.msgids) if r.random() < 0.95 else r.randrange(1 << 24)
            cls = mav.mavlink_map.get(msgid)
            size = cls.unpacker.size if cls is not None else r.randint(0, 255)
            payload = r.randbytes(r.randint(0, min(255, size + 4)))
            sysid, compid = self._sender()
            frames.append(
                frame_v2(msgid, payload, sysid=sysid, compid=compid, seq=self._next_seq())
            )
        return b"".join(frames)

    def mavlink1(self) -> bytes:
        r = self.rng
        msgid = r.choice([m for m in self.msgids if m < 256])
        cls = mav.mavlink_map[msgid]
        payload = r.randbytes(r.randint(0, cls.unpacker.size))
        sysid, compid = self._sender()
        return frame_v1(msgid, payload, sysid=sysid, compid=compid, seq=self._next_seq())

    def _handled_message(self) -> Any:
        """A message the stub acts on, with in-range values, addressed to a vehicle."""
        r = self.rng
        t = r.choice(self.ids)
        kind = r.randrange(8)
        if kind == 0:
            return mav.MAVLink_command_long_message(
                t, 1, r.choice(_COMMANDS), 0, *[r.uniform(-10, 10) for _ in range(7)]
            )
        if kind == 1:
            return mav.MAVLink_mission_count_message(t, 1, r.randint(0, 5), r.choice([0, 1, 2]))
        if kind == 2:
            return mav.MAVLink_mission_clear_all_message(t, 1, r.choice([0, 1, 2, 255]))
        if kind == 3:
            return mav.MAVLink_param_set_message(
                t, 1, r.choice(_PARAMS), r.uniform(0, 100), mav.MAV_PARAM_TYPE_REAL32
            )
        if kind == 4:
            return mav.MAVLink_set_mode_message(t, 1, r.choice([0x04040000, 4, 3, 6]))
        if kind == 5:
            return mav.MAVLink_mission_set_current_message(t, 1, r.randint(0, 5))
        if kind == 6:
            return mav.MAVLink_mission_request_int_message(t, 1, r.randint(0, 5), 0)
        if kind == 7 and r.random() < 0.3:  # calibration, with plausible parameters
            return mav.MAVLink_command_long_message(
                t,
                1,
                r.choice(_CALIBRATION_COMMANDS),
                0,
                *[float(r.randint(0, 4)) for _ in range(7)],
            )
        if r.random() < 0.5:  # MAVLink FTP: a request with a random opcode, session and path
            path = r.choice(_FTP_PATHS)[:239]
            head = struct.pack(
                "<HBBBBBxI",
                r.randrange(65536),
                r.choice([0, 1, 255]),
                r.choice([1, 2, 3, 4, 5, 6, 7, 14, 15, 16, 128, 255]),
                r.choice([len(path), 0, 239, 255]),
                0,
                0,
                r.choice([0, 239, 2**32 - 1]),
            )
            return mav.MAVLink_file_transfer_protocol_message(
                0, t, 1, list(head + path.ljust(239, b"\0"))
            )
        return mav.MAVLink_set_position_target_local_ned_message(
            0, t, 1, mav.MAV_FRAME_LOCAL_NED, 0, *[r.uniform(-50, 50) for _ in range(11)]
        )

    def truncated(self) -> bytes:
        msg = self._handled_message()
        payload = _payload(msg)
        cut = payload[: self.rng.randint(0, max(0, len(payload) - 1))]
        sysid, compid = self._sender()
        return frame_v2(msg.id, cut, sysid=sysid, compid=compid, seq=self._next_seq())

    def _f(self) -> float:
        r = self.rng
        return r.choice(_FLOATS) if r.random() < 0.8 else r.uniform(-1e6, 1e6)

    def _log_message(self) -> Any:
        """A LOG_* request with extreme ids, offsets and counts."""
        r = self.rng
        t = r.choice([*self.ids, 0])
        u32 = r.choice([0, 1, 89, 90, 0xFFFF, 0x7FFFFFFF, 0xFFFFFFFF])
        return r.choice(
            [
                mav.MAVLink_log_request_list_message(t, 1, r.randrange(65536), u32 & 0xFFFF),
                mav.MAVLink_log_request_data_message(t, 1, r.randrange(65536), u32, u32),
                mav.MAVLink_log_request_data_message(t, 1, r.choice([0, 1]), u32, u32),
                mav.MAVLink_log_request_end_message(t, 1),
                mav.MAVLink_log_erase_message(t, 1),
            ]
        )

    def extreme_values(self) -> bytes:
        r = self.rng
        if r.random() < 0.1:
            log_msg = self._log_message()
            sysid, compid = self._sender()
            return frame_v2(
                log_msg.id, _payload(log_msg), sysid=sysid, compid=compid, seq=self._next_seq()
            )
        t = r.choice([*self.ids, 0])
        kind = r.randrange(10)
        msg: Any
        if kind == 8:  # follow-me targets (FOLLOW_TARGET from a ground station)
            msg = mav.MAVLink_follow_target_message(
                r.randrange(2**64),
                r.choice([0, 1, 3, 15, 255]),
                r.choice((*_INTS32, self.lat_e7)),
                r.choice((*_INTS32, self.lon_e7)),
                self._f(),
                [self._f() for _ in range(3)],
                [self._f() for _ in range(3)],
                [self._f() for _ in range(4)],
                [self._f() for _ in range(3)],
                [self._f() for _ in range(3)],
                r.randrange(2**64),
            )
        elif kind == 9:  # another system's position (what ArduCopter's FOLLOW reads)
            msg = mav.MAVLink_global_position_int_message(
                r.randrange(2**32),
                r.choice((*_INTS32, self.lat_e7)),
                r.choice((*_INTS32, self.lon_e7)),
                r.choice(_INTS32),
                r.choice(_INTS32),
                *[r.randrange(-32768, 32768) for _ in range(3)],
                r.randrange(65536),
            )
        elif kind == 7:  # attitude targets: quaternion, rates and thrust at the extremes
            msg = mav.MAVLink_set_attitude_target_message(
                r.randrange(2**32),
                t,
                r.choice([0, 1]),
                r.choice([0, 0b0000_0111, 0b0100_0000, 0b1000_0000, r.randrange(256)]),
                [self._f() for _ in range(4)],
                *[self._f() for _ in range(4)],
            )
        elif kind == 0:
            msg = mav.MAVLink_set_position_target_local_ned_message(
                r.randrange(2**32),
                t,
                r.choice([0, 1]),
                r.choice([1, 7, 8, 9, 12, 255]),
                r.choice(
                    [0, 0b0000_1111_1111_1000, 0b0000_1111_1100_0111, 0xFFFF, r.randrange(65536)]
                ),
                *[self._f() for _ in range(11)],
            )
        elif kind == 1:
            msg = mav.MAVLink_set_position_target_global_int_message(
                r.randrange(2**32),
                t,
                1,
                r.choice([0, 5, 6, 11, 3, 255]),
                r.choice([0, 0b0000_1111_1111_1000, r.randrange(65536)]),
                r.choice((*_INTS32, self.lat_e7)),
                r.choice((*_INTS32, self.lon_e7)),
                *[self._f() for _ in range(9)],
            )
        elif kind == 2:
            msg = mav.MAVLink_param_set_message(
                t,
                r.choice([0, 1]),
                r.choice(_PARAMS),
                self._f(),
                r.choice(
                    [
                        mav.MAV_PARAM_TYPE_REAL32,
                        mav.MAV_PARAM_TYPE_INT32,
                        mav.MAV_PARAM_TYPE_INT8,
                        mav.MAV_PARAM_TYPE_INT16,
                        0,
                        255,
                    ]
                ),
            )
        elif kind == 3:
            msg = mav.MAVLink_command_long_message(
                t,
                r.choice([0, 1, mav.MAV_COMP_ID_CAMERA]),
                r.choice(_COMMANDS),
                r.randrange(256),
                *[self._f() for _ in range(7)],
            )
        elif kind == 4:
            msg = mav.MAVLink_command_int_message(
                t,
                1,
                r.choice([0, 3, 5, 6, 11, 255]),
                r.choice(_COMMANDS),
                0,
                r.choice([0, 1]),
                *[self._f() for _ in range(4)],
                r.choice((*_INTS32, self.lat_e7)),
                r.choice((*_INTS32, self.lon_e7)),
                self._f(),
            )
        elif kind == 5:
            msg = mav.MAVLink_set_mode_message(
                t, r.randrange(256), r.choice(_INTS32[:6]) & 0xFFFF_FFFF
            )
        elif kind == 8:  # manual control (RC): joystick axes at the int16 extremes
            axes = (-32768, -1000, 0, 500, 1000, 32767)
            msg = mav.MAVLink_manual_control_message(
                t, *[r.choice((*axes, r.randrange(-32768, 32768))) for _ in range(4)], 0
            )
        elif kind == 9:  # ... RC overrides: release, ignore, absurd PWMs
            pwm = (0, 1, 900, 1500, 2100, 65534, 65535)
            msg = mav.MAVLink_rc_channels_override_message(
                t, 1, *[r.choice((*pwm, r.randrange(65536))) for _ in range(8)]
            )
        else:
            msg = mav.MAVLink_mission_item_int_message(
                t,
                1,
                r.randint(0, 3),
                r.choice([0, 3, 6, 255]),
                r.choice([16, 20, 21, 22, 178, 65535]),
                r.choice([0, 1, 2]),
                r.choice([0, 1]),
                *[self._f() for _ in range(4)],
                r.choice(_INTS32),
                r.choice(_INTS32),
                self._f(),
                r.choice([0, 1, 2]),
            )
        sysid, compid = self._sender()
        return frame_v2(msg.id, _payload(msg), sysid=sysid, compid=compid, seq=self._next_seq())


@dataclass
class FuzzStats:
    datagrams: dict[str, int] = field(default_factory=lambda: dict.fromkeys(CATEGORIES, 0))
    bytes: dict[str, int] = field(default_factory=lambda: dict.fromkeys(CATEGORIES, 0))
    send_errors: int = 0
    wall_s: float = 0.0

    @property
    def total(self) -> int:
        return sum(self.datagrams.values())


def fuzz(
    ports: Sequence[int],
    duration_s: float,
    rate_per_s: float,
    *,
    seed: int = 0,
    system_ids: Sequence[int] = (1,),
    host: str = "127.0.0.1",
    categories: Sequence[str] = CATEGORIES,
    senders: int = 4,
    progress: Callable[[FuzzStats], None] | None = None,
    progress_every_s: float = 5.0,
) -> FuzzStats:
    """Send fuzz datagrams to ``ports`` for ``duration_s`` at about ``rate_per_s`` (blocking),
    from ``senders`` sockets plus an occasional one-shot socket; return what was sent."""
    gen = Generator(seed, system_ids)
    rng = gen.rng
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(senders)]
    stats = FuzzStats()
    start = time.monotonic()
    next_progress = start + progress_every_s
    sent = 0
    try:
        while True:
            now = time.monotonic()
            if now - start >= duration_s:
                break
            due = int((now - start) * rate_per_s) - sent
            if due <= 0:
                time.sleep(min(0.002, max(0.0, 1.0 / rate_per_s)))
                continue
            for _ in range(min(due, 1000)):
                cat = rng.choice(list(categories))
                data = gen.datagram(cat)
                port = rng.choice(list(ports))
                try:
                    if rng.random() < 0.01:
                        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as one_shot:
                            one_shot.sendto(data, (host, port))
                    else:
                        rng.choice(socks).sendto(data, (host, port))
                except OSError:
                    stats.send_errors += 1
                stats.datagrams[cat] += 1
                stats.bytes[cat] += len(data)
                sent += 1
            if progress is not None and now >= next_progress:
                stats.wall_s = now - start
                progress(stats)
                next_progress = now + progress_every_s
    finally:
        for s in socks:
            s.close()
    stats.wall_s = time.monotonic() - start
    return stats


@dataclass
class ProbeResult:
    heartbeat: bool
    command_ack: int | None  # MAV_RESULT of the answer to REQUEST_MESSAGE(AUTOPILOT_VERSION)
    heartbeat_reset: bool = False  # the fuzz had slowed HEARTBEAT down; the probe reset it

    @property
    def ok(self) -> bool:
        return self.heartbeat and self.command_ack is not None


def probe(
    port: int, system_id: int = 1, timeout_s: float = 15.0, host: str = "127.0.0.1"
) -> ProbeResult:
    """A normal pymavlink client on the vehicle's port: a COMMAND_ACK, then a HEARTBEAT.

    ArduPilot lets any client change the HEARTBEAT interval (SET_MESSAGE_INTERVAL), so a fuzz
    may have slowed it down legitimately: without a HEARTBEAT for 3 s the probe sets it back to
    the default (param2 = 0), as a ground station missing it would, and says so."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(
        f"udpout:{host}:{port}", source_system=254, source_component=191, dialect="ardupilotmega"
    )

    def ack_of(command: int, *params: float) -> int | None:
        p = [*params, *([0.0] * (7 - len(params)))]
        for _ in range(5):
            m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m.mav.command_long_send(system_id, 1, command, 0, *p)
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
                msg = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
                if (
                    msg is not None
                    and msg.command == command
                    and msg.target_system == 254
                    and msg.get_srcSystem() == system_id
                ):
                    return int(msg.result)
        return None

    def heartbeat_within(seconds: float) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.get_srcSystem() == system_id:
                return True
        return False

    try:
        ack = ack_of(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        heartbeat = heartbeat_within(3.0)
        reset = False
        if not heartbeat:
            reset = (
                ack_of(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HEARTBEAT, 0)
                is not None
            )
            heartbeat = heartbeat_within(max(1.0, timeout_s - 3.0))
        return ProbeResult(heartbeat, ack, reset)
    finally:
        m.close()
