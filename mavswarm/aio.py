"""Waits with a time limit that never swallow the caller's cancellation.

``asyncio.wait_for`` in Python 3.11 returns normally when the awaited future completes in the
same event-loop step as the caller is cancelled: it catches the ``CancelledError``, sees the
future done, and returns its result (CPython issue gh-86296, bpo-42130; fixed in 3.12, whose
``wait_for`` is built on ``asyncio.timeout``). A loop that waits on an event set ten times a
second, as the onboard loop waits for its position messages, then ignores a cancellation now
and then and flies on. ``asyncio.timeout`` (3.11) tells its own expiry from a cancellation
from outside (``Task.cancelling``), so the waits here are built on it.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable
from typing import TypeVar

T = TypeVar("T")


async def wait_event(event: asyncio.Event, timeout_s: float) -> bool:
    """Wait until ``event`` is set, at most ``timeout_s`` seconds; whether it was set. A
    cancellation of the caller always propagates."""
    if event.is_set():
        return True
    try:
        async with asyncio.timeout(timeout_s):
            await event.wait()
    except TimeoutError:
        return False
    return True


async def within(aw: Awaitable[T], timeout_s: float) -> T:
    """``await aw`` with a time limit: ``TimeoutError`` (and ``aw`` cancelled when it is a task
    or future) once ``timeout_s`` seconds have passed; a cancellation of the caller always
    propagates."""
    async with asyncio.timeout(timeout_s):
        return await aw
