"""MAVLink FTP (FILE_TRANSFER_PROTOCOL), both roles, as sans-IO state machines.

Reference: the MAVLink developer guide, "File Transfer Protocol (FTP)"
(https://mavlink.io/en/services/ftp.html); PX4's ``MavlinkFTP`` and ArduPilot's ``GCS_FTP``
for the server's behaviour, MAVSDK's ``MavlinkFtpClient`` for the client's.

The package, by concern: :mod:`.protocol` (the payload, opcodes, error codes, directory
entries, the CRC-32), :mod:`.server` (:class:`FtpServer`, the vehicle role over a
:class:`FileSystem`, written to when it is a :class:`WritableFileSystem`), :mod:`.ramfs`
(:class:`RamFileSystem`, one in memory), :mod:`.client` (:class:`FtpClient`, the ground
role). Every public name is re-exported here.
"""

from mavswarm.mavlink.ftp.client import (
    Crc32Complete,
    DownloadComplete,
    FtpBusy,
    FtpClient,
    FtpClientConfig,
    FtpError,
    FtpEvent,
    FtpTransferFailed,
    ListComplete,
)
from mavswarm.mavlink.ftp.protocol import DirEntry, Payload, crc32, decode_entries, encode_entry
from mavswarm.mavlink.ftp.ramfs import RamFileSystem, WritableFileSystem
from mavswarm.mavlink.ftp.server import FileSystem, FtpServer, FtpServerConfig, ftp_message

__all__ = [
    "Crc32Complete",
    "DirEntry",
    "DownloadComplete",
    "FileSystem",
    "FtpBusy",
    "FtpClient",
    "FtpClientConfig",
    "FtpError",
    "FtpEvent",
    "FtpServer",
    "FtpServerConfig",
    "FtpTransferFailed",
    "ListComplete",
    "Payload",
    "RamFileSystem",
    "WritableFileSystem",
    "crc32",
    "decode_entries",
    "encode_entry",
    "ftp_message",
]
