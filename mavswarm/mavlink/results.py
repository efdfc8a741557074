"""The ground facade's pending results: futures that the ground machines' final events
resolve, so that ``await conn.command_long(...)``, ``upload_mission(...)`` or ``get_param(...)``
return the outcome or raise its typed error.

References: the MAVLink command, mission and parameter protocols
(https://mavlink.io/en/services/command.html, https://mavlink.io/en/services/mission.html,
https://mavlink.io/en/services/parameter.html): each transfer ends in exactly one event of its
machine (``CommandFinished``, ``UploadComplete`` / ``DownloadComplete`` / ``ClearComplete`` /
``MissionTransferFailed``, ``Param*Complete`` / ``ParamTransferFailed``); this module waits for
it. Cancelling the awaiting task cancels the transfer (the mission machine tells the vehicle).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

from mavswarm.mavlink.command import CommandClient, CommandFinished
from mavswarm.mavlink.mission import (
    ClearComplete,
    DownloadComplete,
    MissionBusy,
    MissionClient,
    MissionTransferFailed,
    UploadComplete,
)
from mavswarm.mavlink.node import Node
from mavswarm.mavlink.params import (
    ParamListComplete,
    ParamReadComplete,
    ParamSetComplete,
    ParamTransferFailed,
)
from mavswarm.mavlink.targeting import Address

ParamKey = tuple[Address, str, str]  # (target, "list" | "read" | "set", name or "#index")


class PendingResults:
    """The futures of one connection's running commands, mission transfers and parameter
    operations, resolved from ``node``'s events."""

    def __init__(self, node: Node, commands: CommandClient, missions: MissionClient) -> None:
        self.node = node
        self.commands = commands
        self.missions = missions
        self._command_waiters: dict[int, asyncio.Future[CommandFinished]] = {}
        self._mission_waiters: dict[Address, asyncio.Future[object]] = {}
        self._param_waiters: dict[ParamKey, asyncio.Future[object]] = {}
        node.on_event(self._on_event)

    def _on_event(self, ev: object) -> None:
        if isinstance(ev, CommandFinished):
            fut = self._command_waiters.pop(ev.request_id, None)
            if fut is not None and not fut.done():
                fut.set_result(ev)
        elif isinstance(
            ev, UploadComplete | DownloadComplete | ClearComplete | MissionTransferFailed
        ):
            fut2 = self._mission_waiters.pop((ev.target_system, ev.target_component), None)
            if fut2 is not None and not fut2.done():
                fut2.set_result(ev)
        elif isinstance(
            ev, ParamListComplete | ParamReadComplete | ParamSetComplete | ParamTransferFailed
        ):
            target = (ev.target_system, ev.target_component)
            if isinstance(ev, ParamListComplete):
                keys = [(target, "list", "")]
            elif isinstance(ev, ParamReadComplete):
                keys = [(target, "read", ev.param.name), (target, "read", f"#{ev.index}")]
            elif isinstance(ev, ParamSetComplete):
                keys = [(target, "set", ev.param.name)]
            else:
                keys = [(target, ev.operation, ev.name)]
            for key in keys:
                fut3 = self._param_waiters.pop(key, None)
                if fut3 is not None and not fut3.done():
                    fut3.set_result(ev)

    async def command(self, rid: int) -> CommandFinished:
        fut: asyncio.Future[CommandFinished] = asyncio.get_running_loop().create_future()
        self._command_waiters[rid] = fut
        self.node.poke()
        try:
            ev = await fut
        except asyncio.CancelledError:
            self.commands.cancel(rid)
            self._command_waiters.pop(rid, None)
            raise
        if ev.error is not None:
            raise ev.error
        return ev

    async def mission(self, target: Address, start: Callable[[], None]) -> object:
        if target in self._mission_waiters:
            raise MissionBusy(target)
        start()
        fut: asyncio.Future[object] = asyncio.get_running_loop().create_future()
        self._mission_waiters[target] = fut
        self.node.poke()
        try:
            ev = await fut
        except asyncio.CancelledError:
            self.missions.cancel(*target)
            self._mission_waiters.pop(target, None)
            self.node.poke()
            raise
        if isinstance(ev, MissionTransferFailed):
            raise ev.error
        return ev

    async def param(self, key: ParamKey, start: Callable[[], None]) -> object:
        start()  # raises ParamError at once if the same operation is running
        fut: asyncio.Future[object] = asyncio.get_running_loop().create_future()
        self._param_waiters[key] = fut
        self.node.poke()
        try:
            ev = await fut
        except asyncio.CancelledError:
            self._param_waiters.pop(key, None)
            raise
        if isinstance(ev, ParamTransferFailed):
            raise ev.error
        return ev

    def cancel_all(self) -> None:
        """Cancel every waiting future (the connection is closing)."""
        futures: list[asyncio.Future[Any]] = [
            *self._command_waiters.values(),
            *self._mission_waiters.values(),
            *self._param_waiters.values(),
        ]
        for fut in futures:
            if not fut.done():
                fut.cancel()
