"""The names code outside the core imports from it keep working after the core was split into
packages (mission, command, params) and modules (node, telemetry, connection_string)."""

from __future__ import annotations

import importlib

import pytest

# every public name of the modules as they were before the split
BEFORE_SPLIT: dict[str, tuple[str, ...]] = {
    "mavswarm.mavlink.mission": (
        "ACCEPTED",
        "ALL_TYPES",
        "FENCE",
        "GLOBAL_FRAMES",
        "LOCAL_FRAMES",
        "MISSION",
        "MISSION_TYPES",
        "RALLY",
        "ClearComplete",
        "CurrentChanged",
        "DownloadComplete",
        "InvalidMissionItem",
        "Message",
        "MissionBusy",
        "MissionCleared",
        "MissionClient",
        "MissionConfig",
        "MissionCurrentReport",
        "MissionEvent",
        "MissionItem",
        "MissionItemReachedReport",
        "MissionReplaced",
        "MissionServer",
        "MissionTransferFailed",
        "SetCurrentComplete",
        "SetCurrentFailed",
        "UploadComplete",
        "UploadRefused",
        "Validator",
        "coordinate_from_int",
        "coordinate_to_int",
        "mission_difference",
    ),
    "mavswarm.mavlink.command": (
        "ACCEPTED",
        "IN_PROGRESS",
        "CommandAccepted",
        "CommandBusy",
        "CommandClient",
        "CommandConfig",
        "CommandDispatcher",
        "CommandEvent",
        "CommandFinished",
        "CommandHandled",
        "CommandNotPending",
        "CommandProgress",
        "CommandReply",
        "CommandRequest",
        "CommandServer",
        "Handler",
        "InvalidCommand",
    ),
    "mavswarm.mavlink.params": (
        "Encoding",
        "Value",
        "REAL32",
        "SUPPORTED_TYPES",
        "MAX_NAME_LEN",
        "InvalidParam",
        "ParamRejected",
        "encode_value",
        "decode_value",
        "encodable",
        "Param",
        "ParamChanged",
        "ParamSetRefused",
        "VetoHook",
        "ParamServer",
        "ParamConfig",
        "ParamListComplete",
        "ParamReadComplete",
        "ParamSetComplete",
        "ParamTransferFailed",
        "ParamEvent",
        "ParamClient",
    ),
    "mavswarm.mavlink.client": (
        "DEFAULT_COMPONENT_ID",
        "DEFAULT_SYSTEM_ID",
        "Connection",
        "ConnectionConfig",
        "EventCallback",
        "Machine",
        "MessageCallback",
        "Node",
        "Position",
        "VehicleHandle",
        "connect",
        "open_node",
    ),
    "mavswarm.mavlink.transport": (
        "DEFAULT_BAUD",
        "KINDS",
        "Endpoint",
        "Kind",
        "LossConfig",
        "Peer",
        "SerialTransport",
        "TcpTransport",
        "Transport",
        "TransportStats",
        "UdpTransport",
        "open_transport",
        "parse_connection_string",
    ),
}


@pytest.mark.parametrize("module", sorted(BEFORE_SPLIT))
def test_every_name_from_before_the_split_is_still_there(module: str) -> None:
    mod = importlib.import_module(module)
    missing = [name for name in BEFORE_SPLIT[module] if not hasattr(mod, name)]
    assert missing == []


def test_package_all_lists_only_what_it_has() -> None:
    for module in (
        "mavswarm.mavlink.mission",
        "mavswarm.mavlink.command",
        "mavswarm.mavlink.params",
        "mavswarm.mavlink.client",
        "mavswarm.mavlink.transport",
    ):
        mod = importlib.import_module(module)
        assert [n for n in mod.__all__ if not hasattr(mod, n)] == []
