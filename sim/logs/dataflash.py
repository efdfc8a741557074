"""A flight as an ArduPilot DataFlash log (``.BIN``), the format AP_Logger writes and
pymavlink's ``DFReader`` / ``mavlogdump.py`` and Mission Planner read.

Format: ArduPilot ``libraries/AP_Logger/LogStructure.h``. Every record is ``A3 95``, a type
byte and the packed fields of that type; ``FMT`` (type 128, itself described first) gives
each type's length, name, format characters and column names; ``UNIT``, ``MULT`` and ``FMTU``
give the units and multipliers of every column. The message names, formats, columns and units
below are Copter 4.5's (``LogStructure.h``, ``AP_GPS_Backend``/``AP_AHRS_Logging``,
``AP_BattMonitor_Logging``, ``Copter/Log.cpp``), reduced to what the stub knows; the type
numbers are the stub's (a reader takes them from ``FMT``). Written: ``PARM`` (every parameter
at arming with its default, and each change by PARAM_SET at its time, as ``GCS_Param`` calls
``Write_Parameter``), ``MSG`` (every STATUSTEXT, and the firmware line first), ``MODE`` at the
start and at each change, ``EV`` ARMED (10) at the start and DISARMED (11) at the end, and per
sample ``GPS``, ``POS``, ``ATT``, ``BAT`` and ``CTUN``.
"""

from __future__ import annotations

import numpy as np

from sim.logs.flight import Flight, us
from sim.logs.packing import ByteRows, Column, interleave, pack_rows, saturate

HEAD = b"\xa3\x95"
FMT_TYPE = 128
EV_ARMED, EV_DISARMED = 10, 11  # AP_Logger LogEvent
MODE_REASON_GCS_COMMAND = 2  # ModeReason::GCS_COMMAND

# format characters -> numpy types (LogStructure.h's table)
_NP = {
    "b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "f": "<f4",
    "d": "<f8", "c": "<i2", "C": "<u2", "e": "<i4", "E": "<u4", "L": "<i4", "M": "u1",
    "q": "<i8", "Q": "<u8", "n": "S4", "N": "S16", "Z": "S64",
}  # fmt: skip

# UNIT and MULT ids (LogStructure.h, log_Units and log_Multipliers)
UNITS = {
    "-": "", "s": "s", "m": "m", "n": "m/s", "d": "deg", "D": "deglatitude",
    "U": "deglongitude", "v": "V", "A": "A", "a": "Ah", "X": "W.h", "O": "degC", "w": "Ohm",
    "%": "%", "S": "satellites", "#": "instance", "h": "degheading",
}  # fmt: skip
MULTS = {
    "!": 3.6,
    "/": 1.0 / 3600.0,
    "-": 0.0,
    "?": 1.0,
    "0": 1.0,
    "B": 1e-2,
    "C": 1e-3,
    "F": 1e-6,
    "G": 1e-7,
}

# name, type, format, columns, units, multipliers
_TYPES: tuple[tuple[str, int, str, str, str, str], ...] = (
    ("FMT", FMT_TYPE, "BBnNZ", "Type,Length,Name,Format,Columns", "-----", "-----"),
    ("UNIT", 177, "QbZ", "TimeUS,Id,Label", "s--", "F--"),
    ("MULT", 178, "Qbd", "TimeUS,Id,Mult", "s--", "F--"),
    ("FMTU", 179, "QBNN", "TimeUS,FmtType,UnitIds,MultIds", "s---", "F---"),
    ("PARM", 64, "QNff", "TimeUS,Name,Value,Default", "s---", "F---"),
    ("MSG", 91, "QZ", "TimeUS,Message", "s-", "F-"),
    ("MODE", 92, "QMBB", "TimeUS,Mode,ModeNum,Rsn", "s---", "F---"),
    ("EV", 93, "QB", "TimeUS,Id", "s-", "F-"),
    (
        "GPS", 94, "QBBIHBcLLeffffB",
        "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U",
        "s#-s-S-DUmnhnh-", "F--C-0BGGB000--",
    ),
    ("POS", 95, "QLLfff", "TimeUS,Lat,Lng,Alt,RelHomeAlt,RelOriginAlt", "sDUmmm", "FGG000"),
    (
        "ATT", 96, "QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF",
        "sddddhhdh-", "FBBBBBBBB-",
    ),
    (
        "BAT", 97, "QBfffffcfBBB",
        "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct,H,SH",
        "s#vvAaXOw%-%", "F-000!/?0---",
    ),
    (
        "CTUN", 98, "Qffffffefffhh",
        "TimeUS,ThI,ABst,ThO,ThH,DAlt,Alt,BAlt,DSAlt,SAlt,TAlt,DCRt,CRt",
        "s----mmmmmmnn", "F----00B000BB",
    ),
)  # fmt: skip
TYPES = {t[0]: t for t in _TYPES}


def _columns(name: str) -> tuple[Column, ...]:
    _, _, fmt, cols, _, _ = TYPES[name]
    return tuple(Column(c, _NP[ch]) for ch, c in zip(fmt, cols.split(","), strict=True))


def _size(name: str) -> int:
    return 3 + sum(np.dtype(c.dtype).itemsize for c in _columns(name))


def record(name: str, *values: object) -> bytes:
    """One record of type ``name`` (values in column order; strings as bytes or str)."""
    cols = _columns(name)
    arr = np.zeros(1, dtype=np.dtype([(c.name, c.dtype) for c in cols]))
    for c, v in zip(cols, values, strict=True):
        arr[c.name] = v.encode()[: np.dtype(c.dtype).itemsize] if isinstance(v, str) else v
    return HEAD + bytes([TYPES[name][1]]) + arr.tobytes()


def _definitions() -> list[bytes]:
    out = []
    for name, type_id, fmt, cols, _, _ in _TYPES:
        out.append(record("FMT", type_id, _size(name), name, fmt, cols))
    for uid, label in UNITS.items():
        out.append(record("UNIT", 0, ord(uid), label))
    for mid, mult in MULTS.items():
        out.append(record("MULT", 0, ord(mid), mult))
    for _name, type_id, _, _, units, mults in _TYPES:
        out.append(record("FMTU", 0, type_id, units, mults))
    return out


def _sample_rows(f: Flight) -> list[ByteRows]:
    n = len(f.t_s)
    ts = us(f.t_s)
    vn, ve, vd = f.col("vn"), f.col("ve"), f.col("vd")
    alt_rel = -f.col("d")
    alt_amsl = f.alt_amsl_m
    unix_us = (f.start_unix_s - f.start_s + f.t_s) * 1e6
    gps_us = unix_us - 315_964_800e6 + 18e6  # GPS epoch 1980-01-06, 18 leap seconds
    week = np.floor(gps_us / (604_800e6))
    gms = (gps_us - week * 604_800e6) / 1e3
    cd = np.degrees(f.rows[:, [6, 7]]) * 100.0  # roll, pitch centidegrees
    yaw_cd = np.mod(np.degrees(f.col("yaw")), 360.0) * 100.0
    climb = -vd
    values: dict[str, dict[str, object]] = {
        "GPS": {
            "I": 0, "Status": saturate(f.col("fix"), "u1"), "GMS": saturate(gms, "<u4"),
            "GWk": saturate(week, "<u2"), "NSats": saturate(f.col("sats"), "u1"), "HDop": 121,
            "Lat": saturate(f.lat_deg * 1e7, "<i4"), "Lng": saturate(f.lon_deg * 1e7, "<i4"),
            "Alt": saturate(alt_amsl * 100.0, "<i4"), "Spd": np.hypot(vn, ve),
            "GCrs": np.mod(np.degrees(np.arctan2(ve, vn)), 360.0), "VZ": vd, "Yaw": 0.0, "U": 1,
        },
        "POS": {
            "Lat": saturate(f.lat_deg * 1e7, "<i4"), "Lng": saturate(f.lon_deg * 1e7, "<i4"),
            "Alt": alt_amsl, "RelHomeAlt": alt_rel, "RelOriginAlt": alt_rel,
        },
        "ATT": {
            "DesRoll": saturate(cd[:, 0], "<i2"), "Roll": saturate(cd[:, 0], "<i2"),
            "DesPitch": saturate(cd[:, 1], "<i2"), "Pitch": saturate(cd[:, 1], "<i2"),
            "DesYaw": saturate(yaw_cd, "<u2"), "Yaw": saturate(yaw_cd, "<u2"),
            "ErrRP": 0, "ErrYaw": 0, "AEKF": 3,
        },
        "BAT": {
            "Inst": 0, "Volt": f.col("volts"), "VoltR": f.col("volts"), "Curr": f.col("amps"),
            "CurrTot": 0.0, "EnrgTot": 0.0, "Temp": 2500, "Res": 0.0,
            "RemPct": saturate(f.col("rem") * 100.0, "u1"), "H": 1, "SH": 100,
        },
        "CTUN": {
            "ThI": 0.5, "ABst": 0.0, "ThO": 0.5, "ThH": 0.5, "DAlt": alt_rel, "Alt": alt_rel,
            "BAlt": alt_rel, "DSAlt": 0, "SAlt": 0.0, "TAlt": 0.0, "DCRt": 0,
            "CRt": saturate(climb * 100.0, "<i2"),
        },
    }  # fmt: skip
    rows = []
    for name, vals in values.items():
        head = (Column("_h", "<u2"), Column("_t", "u1"))
        cols = _columns(name)
        v: dict[str, object] = {"_h": 0x95A3, "_t": TYPES[name][1], "TimeUS": ts}
        v.update(vals)
        rows.append(pack_rows(head + cols, v, n))
    return rows


def encode(f: Flight) -> bytes:
    """The DataFlash bytes of flight ``f``."""
    t0 = int(us(f.start_s))
    major, minor, patch = (f.flight_sw_version >> s & 0xFF for s in (24, 16, 8))
    out = _definitions()
    out.append(record("MSG", t0, f"ArduCopter V{major}.{minor}.{patch} (mavswarm-sim)"))
    out.append(record("MSG", t0, f"Frame: QUAD/X, log {f.number}"))
    dflt = f.param_defaults
    out += [record("PARM", t0, name, value, dflt.get(name, value)) for name, value, _ in f.params]
    events: list[tuple[float, bytes]] = []
    mode0 = f.modes[0]
    events.append((f.start_s, record("MODE", t0, mode0[1], mode0[1], MODE_REASON_GCS_COMMAND)))
    events.append((f.start_s, record("EV", t0, EV_ARMED)))
    for t, num, _ in f.modes[1:]:
        events.append((t, record("MODE", int(us(t)), num, num, MODE_REASON_GCS_COMMAND)))
    for t, _, text in f.texts:
        events.append((t, record("MSG", int(us(t)), text)))
    for t, name, value in f.param_changes:  # GCS_Param: Write_Parameter on every set
        events.append((t, record("PARM", int(us(t)), name, value, dflt.get(name, value))))
    if f.closed:
        events.append((f.end_s, record("EV", int(us(f.end_s)), EV_DISARMED)))
    return b"".join(out) + interleave(f.t_s, _sample_rows(f), events)
