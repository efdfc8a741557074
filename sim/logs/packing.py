"""Vectorised packing of binary log records: one numpy structured array per record type, one
row per sample, the rows of all types interleaved by time, and single records between them.

Both log formats the stub writes (:mod:`sim.logs.ulog`, :mod:`sim.logs.dataflash`) are streams
of little-endian packed records with a short header; a flight's periodic records share the
sample times, so a flight is a ``(samples, bytes)`` matrix whose rows are written in order,
with the event records (texts, mode changes) inserted at their times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

ByteRows = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class Column:
    """One packed field: ``name``, numpy type (``"<f4"``), array length (0: a scalar)."""

    name: str
    dtype: str
    length: int = 0


def pack_rows(columns: Sequence[Column], values: dict[str, object], n: int) -> ByteRows:
    """``n`` packed records of ``columns`` as an ``(n, record size)`` byte matrix; ``values``
    maps each column name to a scalar or an array of ``n`` (``(n, length)`` for arrays).
    Values are cast (and saturated by the caller) to the column's type."""
    dtype = np.dtype(
        [(c.name, c.dtype, (c.length,)) if c.length else (c.name, c.dtype) for c in columns]
    )
    arr = np.zeros(n, dtype=dtype)
    for c in columns:
        arr[c.name] = values[c.name]
    return arr.view(np.uint8).reshape(n, dtype.itemsize)


def interleave(
    t_s: npt.NDArray[np.float64],
    rows: Sequence[ByteRows],
    events: Sequence[tuple[float, bytes]],
) -> bytes:
    """The rows of every matrix (all ``len(t_s)`` long) sample by sample, with each event's
    bytes before the first sample later than its time (events in time order)."""
    matrix = np.hstack(rows) if rows else np.zeros((len(t_s), 0), np.uint8)
    if not events:
        return matrix.tobytes()
    times = np.array([e[0] for e in events])
    order = np.argsort(times, kind="stable")
    cut = np.searchsorted(t_s, times[order], side="right")
    out: list[bytes] = []
    start = 0
    for k, i in zip(cut, order, strict=True):
        if k > start:
            out.append(matrix[start:k].tobytes())
            start = int(k)
        out.append(events[i][1])
    out.append(matrix[start:].tobytes())
    return b"".join(out)


def saturate(values: npt.ArrayLike, dtype: str) -> npt.NDArray[np.generic]:
    """``values`` clipped to an integer type's range (NaN as 0), for integer columns."""
    info = np.iinfo(np.dtype(dtype))
    a = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0)
    return np.clip(np.rint(a), info.min, info.max).astype(dtype)
