"""A flight as a PX4 ULog file (``.ulg``), the format PX4's logger writes and pyulog / PX4
Flight Review read.

Format: PX4 docs, "ULog File Format" (https://docs.px4.io/main/en/dev_log/ulog_file_format.html):
a 16-byte header (magic ``ULog`` 01 12 35, version 1, start timestamp in microseconds), then
messages of ``uint16 size, uint8 type, payload``: the definitions section (``B`` flag bits,
``F`` formats, ``I`` information, ``P`` parameters) and the data section (``A`` add-logged
subscriptions, ``D`` data, ``L`` logged strings). Every format starts with
``uint64_t timestamp`` (microseconds since boot); fields are packed without padding.

The topics and their fields are PX4 v1.14's uORB messages (``msg/*.msg``) of the same names,
reduced to what the stub knows: ``vehicle_local_position``, ``vehicle_global_position``,
``vehicle_attitude``, ``vehicle_status``, ``battery_status``, ``vehicle_gps_position`` (a
``sensor_gps``; 1.14's integer ``lat``/``lon``/``alt``, and ``time_utc_usec``, where Flight
Review takes the flight's date from), all at the recorder's rate. Info keys
as PX4's logger writes them (``logger/logger.cpp``, ``write_version``): ``sys_name``,
``ver_hw``, ``ver_sw``, ``ver_sw_release``, ``sys_os_name``, ``sys_uuid``, ``time_ref_utc``;
every parameter at arming as ``P`` in the definitions, each change by PARAM_SET as ``P`` in
the data section at its time (as PX4's logger writes changed parameters); every STATUSTEXT as
an ``L`` message with the kernel-style level ``'0' + MAV_SEVERITY`` (PX4's ``mavlink_log``
levels are the same numbers).
"""

from __future__ import annotations

import math
import struct

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from sim.logs.flight import Flight, us
from sim.logs.packing import ByteRows, Column, interleave, pack_rows, saturate

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1

# PX4 vehicle_status.nav_state of the stub's PX4 modes (vehicle_status.msg, NAVIGATION_STATE_*)
NAV_STATE = {
    "MANUAL": 0,
    "ALTCTL": 1,
    "POSCTL": 2,
    "AUTO.MISSION": 3,
    "AUTO.LOITER": 4,
    "AUTO.RTL": 5,
    "ACRO": 10,
    "OFFBOARD": 14,
    "STABILIZED": 15,
    "AUTO.TAKEOFF": 17,
    "AUTO.LAND": 18,
}
ARMING_STATE_STANDBY, ARMING_STATE_ARMED = 1, 2  # vehicle_status.msg (v1.14)
VEHICLE_TYPE_ROTARY_WING = 1

_ULOG_TYPE = {
    "<u8": "uint64_t",
    "<i4": "int32_t",
    "<u4": "uint32_t",
    "<u2": "uint16_t",
    "u1": "uint8_t",
    "?": "bool",
    "<f4": "float",
    "<f8": "double",
}


def _topic(*fields: tuple[str, str] | tuple[str, str, int]) -> tuple[Column, ...]:
    return (Column("timestamp", "<u8"), *(Column(*f) for f in fields))


TOPICS: dict[str, tuple[Column, ...]] = {
    "vehicle_local_position": _topic(
        ("timestamp_sample", "<u8"),
        ("xy_valid", "?"),
        ("z_valid", "?"),
        ("v_xy_valid", "?"),
        ("v_z_valid", "?"),
        ("x", "<f4"),
        ("y", "<f4"),
        ("z", "<f4"),
        ("vx", "<f4"),
        ("vy", "<f4"),
        ("vz", "<f4"),
        ("heading", "<f4"),
        ("xy_global", "?"),
        ("z_global", "?"),
        ("ref_timestamp", "<u8"),
        ("ref_lat", "<f8"),
        ("ref_lon", "<f8"),
        ("ref_alt", "<f4"),
    ),
    "vehicle_global_position": _topic(
        ("timestamp_sample", "<u8"),
        ("lat", "<f8"),
        ("lon", "<f8"),
        ("alt", "<f4"),
        ("alt_ellipsoid", "<f4"),
        ("eph", "<f4"),
        ("epv", "<f4"),
    ),
    "vehicle_attitude": _topic(("timestamp_sample", "<u8"), ("q", "<f4", 4)),
    "vehicle_status": _topic(
        ("armed_time", "<u8"),
        ("takeoff_time", "<u8"),
        ("nav_state", "u1"),
        ("arming_state", "u1"),
        ("vehicle_type", "u1"),
        ("failsafe", "?"),
        ("system_id", "u1"),
        ("component_id", "u1"),
    ),
    "battery_status": _topic(
        ("voltage_v", "<f4"),
        ("current_a", "<f4"),
        ("discharged_mah", "<f4"),
        ("remaining", "<f4"),
        ("cell_count", "u1"),
        ("connected", "?"),
        ("id", "u1"),
    ),
    "vehicle_gps_position": _topic(
        ("timestamp_sample", "<u8"),
        ("time_utc_usec", "<u8"),
        ("device_id", "<u4"),
        ("lat", "<i4"),
        ("lon", "<i4"),
        ("alt", "<i4"),
        ("eph", "<f4"),
        ("epv", "<f4"),
        ("vel_m_s", "<f4"),
        ("vel_n_m_s", "<f4"),
        ("vel_e_m_s", "<f4"),
        ("vel_d_m_s", "<f4"),
        ("cog_rad", "<f4"),
        ("fix_type", "u1"),
        ("satellites_used", "u1"),
    ),
}


def _msg(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _format(name: str, cols: tuple[Column, ...]) -> bytes:
    parts = []
    for c in cols:
        t = _ULOG_TYPE[c.dtype]
        parts.append(f"{t}[{c.length}] {c.name}" if c.length else f"{t} {c.name}")
    return _msg(b"F", f"{name}:{';'.join(parts)};".encode())


def _info(key: str, value: str | int) -> bytes:
    if isinstance(value, int):
        k, v = f"int32_t {key}".encode(), struct.pack("<i", value)
    else:
        raw = value.encode()
        k, v = f"char[{len(raw)}] {key}".encode(), raw
    return _msg(b"I", bytes([len(k)]) + k + v)


def _param(name: str, value: float, ptype: int) -> bytes:
    if ptype == mav.MAV_PARAM_TYPE_REAL32:
        k, v = f"float {name}".encode(), struct.pack("<f", value)
    else:
        as_int = round(value) if math.isfinite(value) else 0
        k, v = f"int32_t {name}".encode(), struct.pack("<i", max(-(2**31), min(as_int, 2**31 - 1)))
    return _msg(b"P", bytes([len(k)]) + k + v)


def _quaternion(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )


def _values(f: Flight) -> dict[str, dict[str, object]]:
    ts = us(f.t_s)
    vn, ve, vd = f.col("vn"), f.col("ve"), f.col("vd")
    fix = f.col("fix")
    nav = np.array([NAV_STATE.get(name, 4) for _, _, name in f.modes], np.uint8)[f.mode_at(f.t_s)]
    lat0, lon0, alt0 = f.home
    return {
        "vehicle_local_position": {
            "timestamp": ts, "timestamp_sample": ts,
            "xy_valid": fix >= 3, "z_valid": True, "v_xy_valid": fix >= 3, "v_z_valid": True,
            "x": f.col("n"), "y": f.col("e"), "z": f.col("d"),
            "vx": vn, "vy": ve, "vz": vd, "heading": f.col("yaw"),
            "xy_global": True, "z_global": True, "ref_timestamp": us(f.start_s),
            "ref_lat": lat0, "ref_lon": lon0, "ref_alt": alt0,
        },
        "vehicle_global_position": {
            "timestamp": ts, "timestamp_sample": ts, "lat": f.lat_deg, "lon": f.lon_deg,
            "alt": f.alt_amsl_m, "alt_ellipsoid": f.alt_amsl_m, "eph": 0.8, "epv": 1.2,
        },
        "vehicle_attitude": {
            "timestamp": ts, "timestamp_sample": ts,
            "q": _quaternion(f.col("roll"), f.col("pitch"), f.col("yaw")),
        },
        "vehicle_status": {
            "timestamp": ts, "armed_time": us(f.start_s), "takeoff_time": us(f.start_s),
            "nav_state": nav, "arming_state": ARMING_STATE_ARMED,
            "vehicle_type": VEHICLE_TYPE_ROTARY_WING, "failsafe": False,
            "system_id": f.system_id & 0xFF, "component_id": 1,
        },
        "battery_status": {
            "timestamp": ts, "voltage_v": f.col("volts"), "current_a": f.col("amps"),
            "discharged_mah": 0.0, "remaining": f.col("rem"), "cell_count": 4,
            "connected": True, "id": 1,
        },
        "vehicle_gps_position": {
            "timestamp": ts, "timestamp_sample": ts, "device_id": 0,
            "time_utc_usec": us(f.t_s + (f.start_unix_s - f.start_s)),
            "lat": saturate(f.lat_deg * 1e7, "<i4"), "lon": saturate(f.lon_deg * 1e7, "<i4"),
            "alt": saturate(f.alt_amsl_m * 1e3, "<i4"), "eph": 0.8, "epv": 1.2,
            "vel_m_s": np.hypot(vn, ve), "vel_n_m_s": vn, "vel_e_m_s": ve, "vel_d_m_s": vd,
            "cog_rad": np.arctan2(ve, vn), "fix_type": saturate(fix, "u1"),
            "satellites_used": saturate(f.col("sats"), "u1"),
        },
    }  # fmt: skip


def encode(f: Flight) -> bytes:
    """The ULog bytes of flight ``f``."""
    out = [MAGIC, bytes([VERSION]), struct.pack("<Q", int(us(f.start_s)))]
    out.append(_msg(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0)))
    for name, cols in TOPICS.items():
        out.append(_format(name, cols))
    major, minor, patch = (f.flight_sw_version >> s & 0xFF for s in (24, 16, 8))
    out += [
        _info("sys_name", "PX4"),
        _info("ver_hw", "PX4_SITL"),
        _info("ver_sw", f"{f.flight_sw_version:08x}".ljust(40, "0")),  # PX4: the git hash
        _info("ver_sw_branch", f"v{major}.{minor}.{patch}"),
        _msg(b"I", b"\x17uint32_t ver_sw_release" + struct.pack("<I", f.flight_sw_version)),
        _info("sys_os_name", "Linux"),
        _info("sys_toolchain", "mavswarm-sim"),
        _info("sys_uuid", f"{0x5157_0000_0000_0000 + f.system_id:024X}"),
        _info("time_ref_utc", 0),
    ]
    out += [_param(name, value, ptype) for name, value, ptype in f.params]
    for msg_id, name in enumerate(TOPICS):
        out.append(_msg(b"A", struct.pack("<BH", 0, msg_id) + name.encode()))
    n = len(f.t_s)
    rows: list[ByteRows] = []
    values_of = _values(f)
    for msg_id, (name, cols) in enumerate(TOPICS.items()):
        size = sum(np.dtype(c.dtype).itemsize * max(1, c.length) for c in cols)
        header = (Column("_size", "<u2"), Column("_type", "u1"), Column("_id", "<u2"))
        values = {"_size": size + 2, "_type": ord("D"), "_id": msg_id} | values_of[name]
        rows.append(pack_rows(header + cols, values, n))
    events = [
        (
            t,
            _msg(
                b"L", struct.pack("<BQ", ord("0") + min(7, max(0, sev)), int(us(t))) + text.encode()
            ),
        )
        for t, sev, text in f.texts
    ]
    types = {name: ptype for name, _, ptype in f.params}
    events += [(t, _param(name, value, types.get(name, 9))) for t, name, value in f.param_changes]
    return b"".join(out) + interleave(f.t_s, rows, events)
