"""A writable file system in memory for :class:`~mavswarm.mavlink.ftp.FtpServer`: the
:class:`WritableFileSystem` protocol the server's write operations use, and
:class:`RamFileSystem`, which implements it with POSIX's answers (the errors are the
``OSError`` subclasses ``open``/``mkdir``/``rename`` raise; the server turns them into NAKs as
PX4's ``MavlinkFTP`` turns errno into ``FailErrno``, with ``FileExists`` and ``FileNotFound``
for EEXIST and ENOENT).

Paths are ``/``-separated; leading, trailing and repeated separators are ignored, so
``/fs/microsd/x`` and ``fs/microsd/x/`` name the same file; ``.`` and ``..`` components are
refused (``EINVAL``).
"""

from __future__ import annotations

import errno
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

from mavswarm.mavlink.ftp.protocol import DirEntry

MAX_FILE_BYTES = 64 * 1024 * 1024  # a write beyond this offset is refused (EFBIG)
ENTRY_BYTES = 64  # what a file or directory entry counts against the capacity besides its data


@runtime_checkable
class WritableFileSystem(Protocol):
    """A file system the FTP server may also write (every method raises ``OSError``)."""

    def list_dir(self, path: str) -> Sequence[DirEntry] | None: ...

    def read(self, path: str) -> bytes | None: ...

    def create(self, path: str, *, truncate: bool) -> None: ...

    def write(self, path: str, offset: int, data: bytes) -> None: ...

    def remove(self, path: str) -> None: ...

    def mkdir(self, path: str) -> None: ...

    def rmdir(self, path: str) -> None: ...

    def rename(self, old: str, new: str) -> None: ...

    def truncate(self, path: str, size: int) -> None: ...


def norm(path: str) -> str:
    """``path`` without empty components: ``"/a//b/"`` -> ``"a/b"`` (the root is ``""``)."""
    parts = [x for x in path.split("/") if x]
    if any(x in (".", "..") for x in parts):
        raise OSError(errno.EINVAL, "relative components are not allowed", path)
    return "/".join(parts)


def _parent(path: str) -> str:
    return path.rpartition("/")[0]


class RamFileSystem:
    """Directories and files in memory; ``dirs`` are created (with their parents) at start.
    ``capacity_bytes`` bounds the data plus :data:`ENTRY_BYTES` per entry: beyond it a write,
    truncate, create or mkdir fails with ``ENOSPC``, so no client can exhaust the memory."""

    def __init__(self, dirs: Sequence[str] = (), *, capacity_bytes: int = 16 * 1024 * 1024) -> None:
        self.capacity_bytes = capacity_bytes
        self.dirs: set[str] = {""}
        self.files: dict[str, bytearray] = {}
        for d in dirs:
            parts = norm(d).split("/")
            for i in range(1, len(parts) + 1):
                self.dirs.add("/".join(parts[:i]))

    @property
    def used_bytes(self) -> int:
        data = sum(len(c) for c in self.files.values())
        return data + ENTRY_BYTES * (len(self.files) + len(self.dirs))

    def _room(self, extra: int, path: str) -> None:
        if extra > 0 and self.used_bytes + extra > self.capacity_bytes:
            raise OSError(errno.ENOSPC, "no space left", path)

    def _file(self, path: str) -> str:
        p = norm(path)
        if p in self.dirs:
            raise IsADirectoryError(errno.EISDIR, "is a directory", path)
        if p not in self.files:
            raise FileNotFoundError(errno.ENOENT, "no such file", path)
        return p

    def _new(self, path: str) -> str:
        p = norm(path)
        if not p or p in self.dirs:
            raise IsADirectoryError(errno.EISDIR, "is a directory", path)
        if _parent(p) not in self.dirs:
            raise FileNotFoundError(errno.ENOENT, "no such directory", path)
        return p

    def list_dir(self, path: str) -> Sequence[DirEntry] | None:
        try:
            d = norm(path)
        except OSError:
            return None
        if d not in self.dirs:
            return None
        sub = sorted(x.rpartition("/")[2] for x in self.dirs if x and _parent(x) == d)
        files = sorted(
            (x.rpartition("/")[2], len(c)) for x, c in self.files.items() if _parent(x) == d
        )
        return [DirEntry(n, True) for n in sub] + [DirEntry(n, False, s) for n, s in files]

    def read(self, path: str) -> bytes | None:
        try:
            return bytes(self.files[norm(path)])
        except (KeyError, OSError):
            return None

    def create(self, path: str, *, truncate: bool) -> None:
        p = self._new(path)
        if p not in self.files:
            self._room(ENTRY_BYTES, path)
            self.files[p] = bytearray()
        elif truncate:
            self.files[p] = bytearray()

    def write(self, path: str, offset: int, data: bytes) -> None:
        p = self._file(path)
        if offset + len(data) > MAX_FILE_BYTES:
            raise OSError(errno.EFBIG, "file too large", path)
        content = self.files[p]
        self._room(offset + len(data) - len(content), path)
        if offset > len(content):
            content.extend(bytes(offset - len(content)))
        content[offset : offset + len(data)] = data

    def remove(self, path: str) -> None:
        del self.files[self._file(path)]

    def mkdir(self, path: str) -> None:
        p = norm(path)
        if p in self.dirs or p in self.files:
            raise FileExistsError(errno.EEXIST, "exists", path)
        if _parent(p) not in self.dirs:
            raise FileNotFoundError(errno.ENOENT, "no such directory", path)
        self._room(ENTRY_BYTES, path)
        self.dirs.add(p)

    def rmdir(self, path: str) -> None:
        p = norm(path)
        if p not in self.dirs or not p:
            raise FileNotFoundError(errno.ENOENT, "no such directory", path)
        if any(_parent(x) == p for x in (*self.dirs, *self.files) if x):
            raise OSError(errno.ENOTEMPTY, "directory not empty", path)
        self.dirs.discard(p)

    def rename(self, old: str, new: str) -> None:
        src, dst = norm(old), norm(new)
        if src in self.files:
            self.files[self._new(new)] = self.files.pop(src)
            return
        if src not in self.dirs or not src:
            raise FileNotFoundError(errno.ENOENT, "no such file or directory", old)
        if dst in self.dirs or dst in self.files:
            raise FileExistsError(errno.EEXIST, "exists", new)
        if _parent(dst) not in self.dirs or (dst + "/").startswith(src + "/"):
            raise OSError(errno.EINVAL, "invalid target", new)
        prefix = src + "/"
        self.dirs = {
            dst + x[len(src) :] if x == src or x.startswith(prefix) else x for x in self.dirs
        }
        self.files = {
            (dst + k[len(src) :] if k.startswith(prefix) else k): v for k, v in self.files.items()
        }

    def truncate(self, path: str, size: int) -> None:
        p = self._file(path)
        if size > MAX_FILE_BYTES:
            raise OSError(errno.EFBIG, "file too large", path)
        content = self.files[p]
        if size < len(content):
            del content[size:]
        else:
            self._room(size - len(content), path)
            content.extend(bytes(size - len(content)))
