"""Flight logs of the simulated vehicles, as their autopilots write them: a ULog per flight on
the PX4 personality, a DataFlash ``.BIN`` per flight on the ArduCopter one, recorded cheaply
from the swarm's arrays (:mod:`.recorder`), encoded on demand (:mod:`.ulog`,
:mod:`.dataflash`) and offered per vehicle (:mod:`.store`) to the LOG_* protocol and to FTP.
"""

from sim.logs.recorder import FlightLog, FlightLogConfig, FlightRecorder
from sim.logs.store import LogFile, VehicleLogStore

__all__ = ["FlightLog", "FlightLogConfig", "FlightRecorder", "LogFile", "VehicleLogStore"]
