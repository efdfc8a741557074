"""The MAVLink log protocol (LOG_REQUEST_LIST, LOG_ENTRY, LOG_REQUEST_DATA, LOG_DATA,
LOG_REQUEST_END, LOG_ERASE), both roles, as sans-IO state machines.

Reference: the MAVLink developer guide, "Log (Onboard Log) Protocol"
(https://mavlink.io/en/services/log.html); the autopilots' rules are in :mod:`.server`, the
download strategy in :mod:`.client`. Every public name is re-exported here.
"""

from mavswarm.mavlink.logs.client import (
    LogClient,
    LogClientConfig,
    LogClientEvent,
    LogDownloadComplete,
    LogDownloadProgress,
    LogEntry,
    LogListComplete,
    LogOperationBusy,
    LogTransferFailed,
)
from mavswarm.mavlink.logs.server import (
    CHUNK_BYTES,
    LogErased,
    LogInfo,
    LogServer,
    LogServerConfig,
    LogServerEvent,
    LogStore,
    LogTransferRefused,
)

__all__ = [
    "CHUNK_BYTES",
    "LogClient",
    "LogClientConfig",
    "LogClientEvent",
    "LogDownloadComplete",
    "LogDownloadProgress",
    "LogEntry",
    "LogErased",
    "LogInfo",
    "LogListComplete",
    "LogOperationBusy",
    "LogServer",
    "LogServerConfig",
    "LogServerEvent",
    "LogStore",
    "LogTransferFailed",
    "LogTransferRefused",
]
