"""tools/profile_flight.py: the CPU-time sampler books a busy function's CPU to it, not a
sleep's wall time, and leaves the process's SIGPROF as it found it."""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from types import ModuleType

import pytest

from mavswarm.planning import potential


def _spin(seconds: float) -> float:
    t_end = time.process_time() + seconds
    x = 0.0
    while time.process_time() < t_end:
        x += sum(i * i for i in range(200))
    return x


def _busy_then_idle() -> None:
    _spin(0.3)
    time.sleep(0.3)  # wall time, no CPU: must not be sampled


def test_samples_book_cpu_to_the_busy_function_and_none_to_a_sleep(
    load_tool: Callable[[str], ModuleType],
) -> None:
    pf = load_tool("profile_flight")
    before = signal.getsignal(signal.SIGPROF)
    with pf.sample(0.002) as s:
        _busy_then_idle()
    assert signal.getsignal(signal.SIGPROF) is before
    assert signal.getitimer(signal.ITIMER_PROF) == (0.0, 0.0)
    # 0.3 s of CPU: 150 samples at one per 2 ms, fewer where the kernel's timer tick is
    # longer (4 ms at 250 Hz, 10 ms at 100 Hz)
    assert 20 <= s.total <= 200
    incl = s.inclusive()
    spin = next(k for k in incl if k.endswith(":_spin"))
    assert spin.startswith("tests/tools/test_profile_flight.py")
    assert incl[spin] >= 0.9 * s.total
    parent = next(k for k in incl if k.endswith(":_busy_then_idle"))
    kids = s.children(parent)
    assert kids[spin] >= 0.9 * s.total
    # a timer on wall time would also fire during the sleep, with the caller innermost
    assert s.self_()[parent] <= 0.05 * s.total


def test_a_library_function_is_named_by_its_package_path(
    load_tool: Callable[[str], ModuleType],
) -> None:
    pf = load_tool("profile_flight")
    code = potential.step_one.__code__
    assert pf.frame_key(code.co_filename, code.co_name) == (
        "mavswarm/planning/potential.py:step_one"
    )
    assert pf.frame_key("/usr/lib/python3.11/asyncio/events.py", "_run") == "asyncio/events.py:_run"
    assert pf.frame_key("/x/site-packages/numpy/linalg.py", "inv") == "numpy/linalg.py:inv"


def test_the_table_turns_shares_into_cpu_per_tick(load_tool: Callable[[str], ModuleType]) -> None:
    pf = load_tool("profile_flight")
    s = pf.Samples(0.001)
    s.stacks[("a.py:leaf", "a.py:tick", "a.py:main")] = 30
    s.stacks[("a.py:tick", "a.py:main")] = 10
    s.stacks[("b.py:decode", "a.py:main")] = 60
    out = pf.table(s, cpu_s=2.0, ticks=100, top=10, under=["a.py:tick"])  # 20 ms per tick
    incl = {r["function"]: r for r in out["inclusive"]}
    assert incl["a.py:main"]["share_pct"] == pytest.approx(100.0)
    assert incl["a.py:tick"]["ms_per_tick"] == pytest.approx(8.0)
    assert {r["function"]: r["share_pct"] for r in out["self"]} == pytest.approx(
        {"b.py:decode": 60.0, "a.py:leaf": 30.0, "a.py:tick": 10.0}
    )
    assert s.children("a.py:tick") == {"a.py:leaf": 30, "(self)": 10}
    under = {r["function"]: r["ms_per_tick"] for r in out["under"]["a.py:tick"]}
    assert under == pytest.approx({"a.py:leaf": 6.0, "(self)": 2.0})


def test_a_bad_interval_is_refused(load_tool: Callable[[str], ModuleType]) -> None:
    pf = load_tool("profile_flight")
    with pytest.raises(ValueError, match="interval_s"), pf.sample(0.0):
        pass
