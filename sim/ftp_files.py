"""The files each simulated autopilot serves over MAVLink FTP (the core's
:class:`~mavswarm.mavlink.ftp.FtpServer` reads them through its ``FileSystem`` protocol).

ArduCopter (``AP_Filesystem``'s virtual back ends), paths with or without a leading ``/``:

* ``@PARAM/param.pck``: the parameters in ArduPilot's packed format
  (``AP_Filesystem_Param::pack_param``): a header ``<HHH`` (magic 0x671b, parameter count,
  total count), then per parameter a byte ``type | flags << 4`` (AP_Param types INT8 1,
  INT16 2, INT32 3, FLOAT 4; no defaults, flags 0), a byte ``common | (len - 1) << 4`` (the
  name shares ``common`` leading bytes with the previous one and ``len`` new bytes follow),
  the new name bytes and the little-endian value. Zero bytes before an entry are padding,
  placed so that no value straddles a read block (ArduPilot pads for the first read size of
  the session; the stub for 239 bytes, the FTP data size its bursts read with). A query
  (``param.pck?withdefaults=1``) is ignored: no defaults are included.
* ``@MISSION/mission.dat``, ``fence.dat``, ``rally.dat`` (``AP_Filesystem_Mission``): a header
  ``<HHHHI`` (magic 0x763d, MAV_MISSION_TYPE, options 0, start 0, item count) and the items
  as packed MISSION_ITEM_INT payloads (38 bytes each, wire order).
* ``APM/LOGS/``: the flight logs of the log store, if one is given; other files and
  directories under ``APM/`` may be uploaded (kept in memory).

PX4 (the NuttX tree as a ground station lists it): ``/fs/microsd/`` with ``params`` (the
parameter file: a BSON document, int32 parameters as BSON int32, floats as BSON double, as
``param_export`` writes it; the stub writes every parameter, PX4 the changed ones) and
``log/`` (the log store's ``/fs/microsd/log/<date>/<time>.ulg``), and an empty ``/etc``; other
files and directories under ``/fs/microsd/`` may be uploaded (kept in memory, at most
:data:`UPLOAD_CAPACITY_BYTES` per vehicle, then ``ENOSPC``).

Sizes are exact (ArduPilot announces estimates for its generated files and ends them with
``EOF``; a client that reads to ``EOF`` sees no difference). Every file is generated from the
vehicle's current state when it is opened.
"""

from __future__ import annotations

import errno
import struct
from collections.abc import Callable, Sequence
from functools import partial
from typing import Protocol

from mavswarm.mavlink import mission as mmis
from mavswarm.mavlink import params as mpar
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.ftp import DirEntry, FtpServerConfig, RamFileSystem

PARAM_MAGIC = 0x671B
MISSION_MAGIC = 0x763D
PCK_BLOCK = 239  # the read size the padding is laid out for
UPLOAD_CAPACITY_BYTES = 4 * 1024 * 1024  # RAM for uploads, per vehicle (then ENOSPC)
# MAV_PARAM_TYPE -> (AP_Param type, struct format)
_AP_TYPES: dict[int, tuple[int, str]] = {
    mav.MAV_PARAM_TYPE_INT8: (1, "<b"),
    mav.MAV_PARAM_TYPE_UINT8: (2, "<h"),
    mav.MAV_PARAM_TYPE_INT16: (2, "<h"),
    mav.MAV_PARAM_TYPE_UINT16: (3, "<i"),
    mav.MAV_PARAM_TYPE_INT32: (3, "<i"),
}
_LIMITS = {"<b": (-128, 127), "<h": (-32768, 32767), "<i": (-(2**31), 2**31 - 1)}
_MISSION_FILES = {"mission.dat": mmis.MISSION, "fence.dat": mmis.FENCE, "rally.dat": mmis.RALLY}


class LogFile(Protocol):
    """One log of the log store (its ``LogFile(log_id, path, time_utc_s, size_bytes)``)."""

    @property
    def log_id(self) -> int: ...

    @property
    def path(self) -> str: ...

    @property
    def time_utc_s(self) -> float: ...

    @property
    def size_bytes(self) -> int: ...


class LogStore(Protocol):
    """The flight-log store of one vehicle: its logs and their bytes."""

    def entries(self) -> Sequence[LogFile]: ...

    def content(self, log_id: int) -> bytes: ...


ParamsSource = Callable[[], Sequence[mpar.Param]]
ItemsSource = Callable[[int], Sequence[mmis.MissionItem]]


def pack_params(params: Sequence[mpar.Param], block: int = PCK_BLOCK) -> bytes:
    """``params`` in ArduPilot's ``param.pck`` format (see the module docstring)."""
    out = bytearray(struct.pack("<HHH", PARAM_MAGIC, len(params), len(params)))
    last = b""
    for prm in params:
        name = prm.name.encode("ascii", "replace")[:16]
        common = 0
        while common < min(len(name), len(last), 15) and name[common] == last[common]:
            common += 1
        if common == len(name):  # a name equal to the previous: send its last byte again
            common -= 1
        suffix = name[common:][:16]
        ap_type, fmt = _AP_TYPES.get(prm.type, (4, "<f"))
        if fmt == "<f":
            value = struct.pack(fmt, float(prm.value))
        else:
            lo, hi = _LIMITS[fmt]
            value = struct.pack(fmt, max(lo, min(hi, int(prm.value))))
        entry = bytes([ap_type, common | (len(suffix) - 1) << 4]) + suffix + value
        if len(value) > 1:
            end_mod = (len(out) + len(entry)) % block
            if 0 < end_mod < len(value):
                out += bytes(len(value) - end_mod)
        out += entry
        last = name
    return bytes(out)


def pack_mission(mission_type: int, items: Sequence[mmis.MissionItem]) -> bytes:
    """``items`` as ArduPilot's ``@MISSION`` file of ``mission_type``."""
    out = bytearray(struct.pack("<HHHHI", MISSION_MAGIC, mission_type, 0, 0, len(items)))
    for it in items:
        out += struct.pack(
            "<ffffiifHHBBBBBB",
            it.param1,
            it.param2,
            it.param3,
            it.param4,
            it.x,
            it.y,
            it.z,
            it.seq & 0xFFFF,
            it.command & 0xFFFF,
            0,
            0,
            it.frame & 0xFF,
            it.current & 0xFF,
            it.autocontinue & 0xFF,
            mission_type & 0xFF,
        )
    return bytes(out)


def pack_bson_params(params: Sequence[mpar.Param]) -> bytes:
    """``params`` as PX4's BSON parameter file (int32 or double elements)."""
    body = bytearray()
    for prm in params:
        name = prm.name.encode("ascii", "replace") + b"\0"
        if prm.type == mav.MAV_PARAM_TYPE_REAL32:
            body += b"\x01" + name + struct.pack("<d", float(prm.value))
        else:
            v = max(-(2**31), min(2**31 - 1, int(prm.value)))
            body += b"\x10" + name + struct.pack("<i", v)
    return struct.pack("<i", len(body) + 5) + bytes(body) + b"\0"


def _norm(path: str) -> str:
    path = path.split("?", 1)[0].strip()
    parts = [x for x in path.split("/") if x and x != "."]
    return "/".join(parts)


class _Tree:
    """A read-only tree: files generated on demand, directories implied by the paths."""

    def __init__(self, dirs: Sequence[str]) -> None:
        self.dirs = set(dirs)
        self.files: dict[str, Callable[[], bytes]] = {}
        self.sizes: dict[str, int] = {}  # known sizes (logs), so a listing does not build them

    def list_dir(self, path: str) -> Sequence[DirEntry] | None:
        d = _norm(path)
        if d and d not in self.dirs:
            return None
        prefix = d + "/" if d else ""
        subdirs = sorted(
            {x[len(prefix) :].split("/")[0] for x in self.dirs if x.startswith(prefix) and x != d}
        )
        entries = [DirEntry(s, True) for s in subdirs if s]
        for full, make in sorted(self.files.items()):
            if full.startswith(prefix) and "/" not in full[len(prefix) :]:
                size = self.sizes[full] if full in self.sizes else len(make())
                entries.append(DirEntry(full[len(prefix) :], False, size))
        return entries

    def read(self, path: str) -> bytes | None:
        make = self.files.get(_norm(path))
        return None if make is None else make()


class VehicleFiles:
    """One vehicle's file system: the generated tree, the log store's files (``logs``, a
    :class:`LogStore`, may be set at any time) and, under the ``writable`` directories, a RAM
    file system for what clients upload (lost when the stub exits). Generated files and
    directories cannot be changed (``EACCES``: the FTP server's ``FileProtected``)."""

    def __init__(
        self, base: _Tree, logs: LogStore | None = None, writable: Sequence[str] = ()
    ) -> None:
        self.base = base
        self.logs = logs
        self.writable = tuple(_norm(w) for w in writable)
        self.ram = RamFileSystem(self.writable, capacity_bytes=UPLOAD_CAPACITY_BYTES)

    def _tree(self) -> _Tree:
        if self.logs is None:
            return self.base
        tree = _Tree(sorted(self.base.dirs))
        tree.files = dict(self.base.files)
        tree.sizes = dict(self.base.sizes)
        store = self.logs
        for log in store.entries():
            path = _norm(log.path)
            parts = path.split("/")
            for i in range(1, len(parts)):
                tree.dirs.add("/".join(parts[:i]))
            tree.files[path] = partial(store.content, log.log_id)
            tree.sizes[path] = max(0, int(log.size_bytes))
        return tree

    def list_dir(self, path: str) -> Sequence[DirEntry] | None:
        generated = self._tree().list_dir(path)
        uploaded = self.ram.list_dir(path)
        if generated is None:
            return uploaded
        names = {e.name for e in generated}
        return [*generated, *(e for e in uploaded or () if e.name not in names)]

    def read(self, path: str) -> bytes | None:
        content = self._tree().read(path)
        return self.ram.read(path) if content is None else content

    def _user(self, path: str) -> str:
        p = _norm(path)
        tree = self._tree()
        inside = any(p.startswith(w + "/") for w in self.writable)
        if not inside or p in tree.files or p in tree.dirs:
            raise PermissionError(errno.EACCES, "read-only", path)
        return p

    def create(self, path: str, *, truncate: bool) -> None:
        self.ram.create(self._user(path), truncate=truncate)

    def write(self, path: str, offset: int, data: bytes) -> None:
        self.ram.write(self._user(path), offset, data)

    def remove(self, path: str) -> None:
        self.ram.remove(self._user(path))

    def mkdir(self, path: str) -> None:
        self.ram.mkdir(self._user(path))

    def rmdir(self, path: str) -> None:
        self.ram.rmdir(self._user(path))

    def rename(self, old: str, new: str) -> None:
        self.ram.rename(self._user(old), self._user(new))

    def truncate(self, path: str, size: int) -> None:
        self.ram.truncate(self._user(path), size)


def _mission_file(items: ItemsSource, mission_type: int) -> bytes:
    return pack_mission(mission_type, items(mission_type))


def ardupilot_files(
    params: ParamsSource, items: ItemsSource, logs: LogStore | None = None
) -> VehicleFiles:
    tree = _Tree(["@PARAM", "@MISSION", "APM", "APM/LOGS"])
    tree.files["@PARAM/param.pck"] = lambda: pack_params(params())
    for name, mtype in _MISSION_FILES.items():
        tree.files[f"@MISSION/{name}"] = partial(_mission_file, items, mtype)
    return VehicleFiles(tree, logs, writable=("APM",))


def px4_files(params: ParamsSource, logs: LogStore | None = None) -> VehicleFiles:
    tree = _Tree(["fs", "fs/microsd", "fs/microsd/log", "etc"])
    tree.files["fs/microsd/params"] = lambda: pack_bson_params(params())
    return VehicleFiles(tree, logs, writable=("fs/microsd",))


def files_for(
    autopilot: int, params: ParamsSource, items: ItemsSource, logs: LogStore | None = None
) -> VehicleFiles:
    """The file system of a vehicle of ``autopilot`` (a MAV_AUTOPILOT)."""
    if autopilot == mav.MAV_AUTOPILOT_PX4:
        return px4_files(params, logs)
    return ardupilot_files(params, items, logs)


def server_config(autopilot: int) -> FtpServerConfig:
    """The FTP server's session and error rules of ``autopilot`` (a MAV_AUTOPILOT)."""
    return FtpServerConfig(rules="px4" if autopilot == mav.MAV_AUTOPILOT_PX4 else "ardupilot")
