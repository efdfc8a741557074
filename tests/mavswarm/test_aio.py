"""mavswarm.aio: a cancellation that arrives in the step the awaited event is set propagates
(Python 3.11's wait_for swallows it there, which the first test shows on this Python)."""

from __future__ import annotations

import asyncio
import contextlib
import sys
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import Any

import pytest

from mavswarm.aio import wait_event, within


async def _poll_with_wait_for(ev: asyncio.Event) -> None:
    while True:
        ev.clear()
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(ev.wait(), 0.05)


async def _poll_with_wait_event(ev: asyncio.Event) -> None:
    while True:
        ev.clear()
        await wait_event(ev, 0.05)


async def _cancelled_as_the_event_fires(
    poll: Callable[[asyncio.Event], Coroutine[Any, Any, None]], steps: int
) -> bool:
    """Whether a polling task cancelled in the step its event is set ends cancelled."""
    ev = asyncio.Event()
    task = asyncio.create_task(poll(ev))
    for _ in range(steps):
        await asyncio.sleep(0)
    ev.set()
    task.cancel()
    done, _ = await asyncio.wait({task}, timeout=0.5)
    if not done:  # it polls on: the cancellation was swallowed
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        return False
    return task.cancelled()


@pytest.mark.skipif(sys.version_info >= (3, 12), reason="the 3.11 wait_for race (gh-86296)")
async def test_wait_for_swallows_such_a_cancellation_on_this_python() -> None:
    results = [await _cancelled_as_the_event_fires(_poll_with_wait_for, k) for k in range(1, 5)]
    assert not all(results)


async def test_wait_event_never_swallows_it() -> None:
    results = [await _cancelled_as_the_event_fires(_poll_with_wait_event, k) for k in range(6)]
    assert all(results)


async def test_wait_event_says_whether_the_event_came() -> None:
    ev = asyncio.Event()
    assert not await wait_event(ev, 0.01)
    asyncio.get_running_loop().call_later(0.01, ev.set)
    assert await wait_event(ev, 1.0)
    assert await wait_event(ev, 0.0)  # already set: no wait at all


async def test_within_returns_the_result_or_times_out_and_cancels_the_task() -> None:
    assert await within(asyncio.sleep(0.0, result=7), 1.0) == 7
    task = asyncio.create_task(asyncio.sleep(10.0))
    with pytest.raises(TimeoutError):
        await within(task, 0.01)
    assert task.cancelled()


def test_the_packages_do_not_use_wait_for() -> None:
    """The race above is in every asyncio.wait_for of 3.11; the packages use mavswarm.aio."""
    root = Path(__file__).resolve().parents[2]
    uses = [
        f"{path.relative_to(root)}:{n}"
        for pkg in ("mavswarm", "sim")
        for path in sorted((root / pkg).rglob("*.py"))
        if path.name != "aio.py"
        for n, line in enumerate(path.read_text().splitlines(), 1)
        if "wait_for(" in line
    ]
    assert uses == []
