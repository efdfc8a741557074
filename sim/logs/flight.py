"""One recorded flight as the log writers read it: the samples with their geodetic position,
the parameters, the mode timeline and the texts (built by :mod:`sim.logs.store`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim.logs.recorder import COL

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Flight:
    system_id: int
    number: int  # the vehicle's log number, 1, 2, ...
    start_s: float  # seconds since boot
    end_s: float  # the disarm, or the last sample of a log still being written
    start_unix_s: float
    t_s: FloatArray  # (T,) seconds since boot
    rows: npt.NDArray[np.float32]  # (T, len(COLUMNS)) (recorder.COLUMNS), NED from home
    lat_deg: FloatArray
    lon_deg: FloatArray
    alt_amsl_m: FloatArray
    home: tuple[float, float, float]  # the vehicle's home: latitude, longitude deg, m AMSL
    params: tuple[tuple[str, float, int], ...]  # name, value at arming, MAV_PARAM_TYPE
    param_changes: tuple[tuple[float, str, float], ...]  # (t_s, name, value) from PARAM_SET
    param_defaults: dict[str, float]  # the autopilot's default of each parameter
    modes: tuple[tuple[float, int, str], ...]  # (t_s, custom mode, name): at start, each change
    texts: tuple[tuple[float, int, str], ...]  # (t_s, MAV_SEVERITY, text)
    flight_sw_version: int  # AUTOPILOT_VERSION.flight_sw_version

    def col(self, name: str) -> npt.NDArray[np.float32]:
        return self.rows[:, COL[name]]

    @property
    def closed(self) -> bool:
        return bool(self.end_s > (self.t_s[-1] if len(self.t_s) else self.start_s))

    def mode_at(self, t_s: FloatArray) -> npt.NDArray[np.int64]:
        """The index into :attr:`modes` in force at each time."""
        times = np.array([m[0] for m in self.modes])
        return np.maximum(0, np.searchsorted(times, t_s, side="right") - 1)


def us(t_s: float | FloatArray) -> npt.NDArray[np.uint64]:
    """Seconds since boot -> microseconds (uint64), as both autopilots stamp their logs."""
    return np.asarray(np.rint(np.asarray(t_s, dtype=np.float64) * 1e6), dtype=np.uint64)
