"""The take-over rule: survivors agree, every unmapped PoI of the lost is flown exactly once."""

from __future__ import annotations

import asyncio
import json
import os
import random
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavswarm.assign.classical import ClassicalSolver
from mavswarm.assign.multi import assign
from mavswarm.assign.problem import Instance
from mavswarm.geo import latlon_to_ne, ne_to_latlon
from mavswarm.onboard.bus import Geo, MappedMsg, PoseMsg, StateMsg, open_bus
from mavswarm.onboard.takeover import SOLVER, pool, reassign, split_swarm
from mavswarm.scenario import Home
from tests.mavswarm.onboard.mqtt_broker import Broker, mqtt_broker

__all__ = ["mqtt_broker"]  # the fixture, used by name below

HOME = Home(47.3977, 8.5456, 488.0)
GAMMA_M = 2.0


def geo(n: float, e: float, alt: float = 498.0) -> Geo:
    lat, lon = ne_to_latlon(n, e, HOME.lat_deg, HOME.lon_deg)
    return float(lat), float(lon), alt


def mapped_at(sysid: int, p: Geo, t: float = 0.0, off_m: float = 0.5) -> MappedMsg:
    """A mapped message as a vehicle within gamma of the PoI would send it."""
    n, e = latlon_to_ne(p[0], p[1], HOME.lat_deg, HOME.lon_deg)
    q = geo(float(n) + off_m, float(e), p[2])
    return MappedMsg(sysid, t, q[0], q[1], q[2])


grid_points = st.tuples(st.integers(-30, 30), st.integers(-30, 30)).map(
    lambda ne: geo(5.0 * ne[0], 5.0 * ne[1])
)


@st.composite
def swarms(draw: st.DrawFn) -> tuple[dict[int, StateMsg], dict[int, StateMsg], list[MappedMsg]]:
    ids = draw(st.lists(st.integers(1, 40), min_size=2, max_size=6, unique=True))
    n_lost = draw(st.integers(1, len(ids) - 1))
    points = draw(st.lists(grid_points, min_size=1, max_size=16, unique=True))
    lost: dict[int, StateMsg] = {}
    survivors: dict[int, StateMsg] = {}
    mapped: list[MappedMsg] = []
    cut = sorted(
        draw(st.lists(st.integers(0, len(points)), min_size=len(ids) - 1, max_size=len(ids) - 1))
    )
    chunks = [points[a:b] for a, b in zip([0, *cut], [*cut, len(points)], strict=True)]
    for k, (s, chunk) in enumerate(zip(ids, chunks, strict=True)):
        high = tuple(draw(st.lists(st.booleans(), min_size=len(chunk), max_size=len(chunk))))
        if k < n_lost:
            lost[s] = StateMsg(
                s, 1.0, draw(st.sampled_from(["flying", "failed", "lost"])), tuple(chunk), high
            )
        else:
            anchor = draw(st.none() | grid_points)
            survivors[s] = StateMsg(s, 1.0, "flying", tuple(chunk), high, anchor)
        for p in chunk:  # some PoI mapped by someone (the owner or another vehicle)
            if draw(st.integers(0, 3)) == 0:
                mapped.append(mapped_at(draw(st.sampled_from(ids)), p))
    return lost, survivors, mapped


def assigned(result: dict[int, tuple[Geo, ...]]) -> list[Geo]:
    return [p for share in result.values() for p in share]


def is_mapped(p: Geo, mapped: list[MappedMsg]) -> bool:
    n, e = latlon_to_ne(p[0], p[1], HOME.lat_deg, HOME.lon_deg)
    for m in mapped:
        mn, me = latlon_to_ne(m.lat_deg, m.lon_deg, HOME.lat_deg, HOME.lon_deg)
        if np.hypot(n - mn, e - me) <= GAMMA_M:
            return True
    return False


@settings(max_examples=40, deadline=None)
@given(swarms(), st.randoms(use_true_random=False))
def test_survivors_agree_and_every_unmapped_poi_is_taken_once(
    case: tuple[dict[int, StateMsg], dict[int, StateMsg], list[MappedMsg]], rnd: random.Random
) -> None:
    lost, survivors, mapped = case
    first = reassign(lost, survivors, mapped, gamma_m=GAMMA_M, home=HOME)
    # another survivor received the same shared state in another order
    shuffled_mapped = list(mapped)
    rnd.shuffle(shuffled_mapped)
    lost_items = list(lost.items())
    surv_items = list(survivors.items())
    rnd.shuffle(lost_items)
    rnd.shuffle(surv_items)
    other = reassign(
        dict(lost_items), dict(surv_items), shuffled_mapped, gamma_m=GAMMA_M, home=HOME
    )
    assert other == first
    assert set(first) == set(survivors)
    lost_pois = [p for st_ in lost.values() for p in st_.pois]
    expected = sorted(p for p in lost_pois if not is_mapped(p, mapped))
    got = assigned(first)
    assert sorted(got) == expected  # each unmapped PoI exactly once, no mapped one
    for s, share in first.items():  # high first in every share
        hs = dict(
            zip(
                lost_pois,
                (h for st_ in lost.values() for h in (st_.high or (False,) * len(st_.pois))),
                strict=True,
            )
        )
        flags = [hs[p] for p in share]
        assert flags == sorted(flags, reverse=True), s


def test_survivors_progress_does_not_change_the_split() -> None:
    lost = {4: StateMsg(4, 9.0, "failed", tuple(geo(10.0 * k, 40.0) for k in range(8)))}
    a = StateMsg(1, 1.0, "flying", (geo(0, 0), geo(5, 5), geo(0, 80)), anchor=geo(0, 80))
    b = StateMsg(2, 1.0, "flying", (geo(60, 0), geo(80, 0)), anchor=geo(80, 0))
    before = reassign(lost, {1: a, 2: b}, [], gamma_m=GAMMA_M, home=HOME)
    # a maps its first own PoI and republishes before b computes
    a2 = StateMsg(1, 5.0, "flying", a.pois[1:], anchor=a.anchor)
    mapped = [mapped_at(1, a.pois[0])]
    after = reassign(lost, {1: a2, 2: b}, mapped, gamma_m=GAMMA_M, home=HOME)
    assert after == before
    assert sorted(assigned(before)) == sorted(lost[4].pois)
    assert before[1]  # both share the work of eight PoI
    assert before[2]


def test_a_late_mapped_message_only_removes_that_poi() -> None:
    lost = {3: StateMsg(3, 9.0, "lost", tuple(geo(0.0, 10.0 * k) for k in range(1, 7)))}
    surv = {
        1: StateMsg(1, 0, "flying", anchor=geo(0, 0)),
        2: StateMsg(2, 0, "flying", anchor=geo(0, 70)),
    }
    before = reassign(lost, surv, [], gamma_m=GAMMA_M, home=HOME)
    gone = lost[3].pois[2]
    after = reassign(lost, surv, [mapped_at(2, gone)], gamma_m=GAMMA_M, home=HOME)
    assert after == {s: tuple(p for p in share if p != gone) for s, share in before.items()}


def test_what_the_lost_vehicle_mapped_itself_is_not_taken_over() -> None:
    pois = (geo(0, 10), geo(0, 20), geo(0, 30))
    lost = {3: StateMsg(3, 9.0, "failed", pois)}  # its state was sent before it mapped pois[0]
    surv = {1: StateMsg(1, 0, "flying", anchor=geo(0, 0))}
    res = reassign(lost, surv, [mapped_at(3, pois[0])], gamma_m=GAMMA_M, home=HOME)
    assert res == {1: pois[1:]}  # nearest first from the anchor
    assert pool(lost, [mapped_at(3, pois[0])], gamma_m=GAMMA_M, home=HOME) == (
        list(pois[1:]),
        [False, False],
    )


def test_second_loss_recomputes_without_duplicates() -> None:
    l1 = StateMsg(5, 1.0, "failed", (geo(50, 0), geo(50, 10), geo(50, 20), geo(50, 30)))
    a = StateMsg(1, 1.0, "flying", (geo(0, 0),), anchor=geo(0, 0))
    b = StateMsg(2, 1.0, "flying", (geo(0, 40),), anchor=geo(0, 40))
    first = reassign({5: l1}, {1: a, 2: b}, [], gamma_m=GAMMA_M, home=HOME)
    # b adopts its share, republishes, then is lost too
    b2 = StateMsg(2, 2.0, "flying", b.pois + first[2], anchor=b.anchor)
    second = reassign({5: l1, 2: b2}, {1: a}, [], gamma_m=GAMMA_M, home=HOME)
    assert sorted(second[1]) == sorted([*l1.pois, *b.pois])  # each once, b's own PoI too


def test_priorities_merge_on_duplicates_and_high_go_first() -> None:
    p, q = geo(0, 10), geo(0, 90)
    lost = {
        3: StateMsg(3, 0, "failed", (p, q), (False, False)),
        4: StateMsg(4, 0, "failed", (q,), (True,)),
    }
    assert pool(lost, [], gamma_m=GAMMA_M, home=HOME) == ([p, q], [False, True])
    res = reassign(
        lost, {1: StateMsg(1, 0, "flying", anchor=geo(0, 0))}, [], gamma_m=GAMMA_M, home=HOME
    )
    assert res == {1: (q, p)}  # the high PoI first although it is farther


def test_split_matches_the_shipped_min_makespan_assignment() -> None:
    pois = tuple(geo(20.0 * (k % 4), 20.0 * (k // 4)) for k in range(12))
    anchors = {1: geo(0, 0), 2: geo(60, 60), 3: geo(0, 60)}
    surv = {s: StateMsg(s, 0, "flying", anchor=a) for s, a in anchors.items()}
    res = reassign({9: StateMsg(9, 0, "lost", pois)}, surv, [], gamma_m=GAMMA_M, home=HOME)

    def ne(points: list[Geo]) -> np.ndarray:
        n, e = latlon_to_ne(
            [x[0] for x in points], [x[1] for x in points], HOME.lat_deg, HOME.lon_deg
        )
        return np.stack([n, e], axis=1)

    inst = Instance(ne(list(anchors.values())), ne(list(pois)), np.zeros(12, bool), grid=None)
    want = assign(inst, ClassicalSolver(SOLVER), "makespan")
    assert res == {s: tuple(pois[i] for i in o) for s, o in zip(anchors, want.orders, strict=True)}


def test_edge_cases() -> None:
    lost = {3: StateMsg(3, 0, "failed", (geo(0, 10),))}
    assert reassign(lost, {}, [], gamma_m=GAMMA_M, home=HOME) == {}
    surv = {1: StateMsg(1, 0, "flying")}  # no anchor, no PoI: planned from the pool
    assert reassign(lost, surv, [], gamma_m=GAMMA_M, home=HOME) == {1: (geo(0, 10),)}
    assert reassign({3: StateMsg(3, 0, "failed")}, surv, [], gamma_m=GAMMA_M, home=HOME) == {1: ()}
    with pytest.raises(ValueError, match="gamma_m"):
        reassign(lost, surv, [], gamma_m=-1.0, home=HOME)


def test_split_swarm() -> None:
    p = (geo(0, 1),)
    states = {
        1: StateMsg(1, 0, "flying", p),
        2: StateMsg(2, 0, "starting"),
        3: StateMsg(3, 0, "failed", p),
        4: StateMsg(4, 0, "returning", p),
        5: StateMsg(5, 0, "returning"),
        6: StateMsg(6, 0, "done"),
        7: StateMsg(7, 0, "flying", p),
        8: StateMsg(8, 0, "done", p),
        9: StateMsg(9, 0, "lost"),
    }
    dropped, survivors = split_swarm(states, lost={7})
    assert set(dropped) == {3, 4, 7, 8, 9}
    assert set(survivors) == {1, 2}


CHILD = """
import asyncio, json, sys, time
from mavswarm.onboard.bus import open_bus, PoseMsg, StateMsg, MappedMsg
url, sysid, role = sys.argv[1], int(sys.argv[2]), sys.argv[3]
task = tuple(tuple(p) for p in json.loads(sys.argv[4]))
if role == "survivor":
    from mavswarm.onboard.takeover import reassign, split_swarm
    from mavswarm.scenario import Home
    home = Home(47.3977, 8.5456, 488.0)
async def main():
    async with open_bus(url, swarm="tk", sysid=sysid, lost_after_s=30.0) as bus:
        me = StateMsg(sysid, time.time(), "flying", task, anchor=task[-1])
        await bus.publish_state(me)
        if role == "victim":  # maps its first PoI, then waits to be killed
            await bus.publish_mapped(MappedMsg(sysid, time.time(), *task[0]))
        print("ready", flush=True)
        while True:
            await bus.publish_pose(PoseMsg(sysid, time.time(), *task[-1], (0.0, 0.0, 0.0), 0.5))
            if role == "survivor" and bus.lost():
                dropped, survivors = split_swarm({**bus.states(), sysid: me},
                                                 bus.lost() | bus.left())
                res = reassign(dropped, survivors, bus.mapped(), gamma_m=2.0, home=home)
                print(json.dumps({str(k): v for k, v in res.items()}), flush=True)
                # stay on the bus until told: leaving now would make this survivor look
                # dropped to the others if they have not evaluated the rule yet
                await asyncio.to_thread(sys.stdin.readline)
                return
            await asyncio.sleep(0.05)
asyncio.run(main())
"""


async def test_survivors_in_separate_processes_agree_over_mqtt(mqtt_broker: Broker) -> None:
    """A victim and a survivor in child processes, two more survivors in this process, each
    with its own connection to a real broker; the victim is killed; every survivor evaluates
    the rule on what it received."""
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    victim_task = [geo(10.0 * k, 30.0) for k in range(7)]
    tasks = {1: [geo(0, 0), geo(0, 10)], 2: [geo(60, 60)], 3: [geo(-20, 40), geo(-30, 50)]}

    def start(sysid: int, role: str, task: list[Geo]) -> subprocess.Popen[str]:
        p = subprocess.Popen(
            [sys.executable, "-c", CHILD, mqtt_broker.url, str(sysid), role, json.dumps(task)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        assert p.stdout is not None
        assert p.stdout.readline().strip() == "ready", f"child {sysid} did not start"
        return p

    async def here(sysid: int, result: asyncio.Future[dict[int, tuple[Geo, ...]]]) -> None:
        async with open_bus(mqtt_broker.url, swarm="tk", sysid=sysid, lost_after_s=30.0) as bus:
            me = StateMsg(
                sysid, time.time(), "flying", tuple(tasks[sysid]), anchor=tasks[sysid][-1]
            )
            await bus.publish_state(me)
            heard.set()
            while not bus.lost():
                await bus.publish_pose(
                    PoseMsg(sysid, time.time(), *tasks[sysid][-1], (0.0, 0.0, 0.0), 0.5)
                )
                await asyncio.sleep(0.05)
            dropped, surv = split_swarm({**bus.states(), sysid: me}, bus.lost() | bus.left())
            result.set_result(reassign(dropped, surv, bus.mapped(), gamma_m=GAMMA_M, home=HOME))
            await release.wait()  # leaving before the others evaluated would drop this one too

    heard = asyncio.Event()
    release = asyncio.Event()
    victim = start(9, "victim", victim_task)
    child = start(1, "survivor", tasks[1])
    try:
        loop = asyncio.get_running_loop()
        results = [loop.create_future(), loop.create_future()]
        mine = [asyncio.create_task(here(2, results[0])), asyncio.create_task(here(3, results[1]))]
        await heard.wait()
        await asyncio.sleep(1.0)  # everyone has heard everyone
        victim.kill()
        res2, res3 = await asyncio.wait_for(asyncio.gather(*results), timeout=30)
        assert child.stdout is not None
        line = await asyncio.wait_for(asyncio.to_thread(child.stdout.readline), timeout=30)
        release.set()  # every survivor has evaluated the rule: all may leave the bus
        await asyncio.wait_for(asyncio.gather(*mine), timeout=30)
        rest, _ = await asyncio.to_thread(child.communicate, "done\n", timeout=60)
        assert child.returncode == 0, "the survivor child failed"
        out = line + rest
    finally:
        for p in (victim, child):
            p.kill()
            p.wait()
    res1 = {
        int(k): tuple(tuple(p) for p in v)
        for k, v in json.loads(out.strip().splitlines()[-1]).items()
    }
    assert res1 == res2 == res3
    assert set(res1) == {1, 2, 3}
    flown = sorted(p for share in res1.values() for p in share)
    assert flown == sorted(victim_task[1:])  # all but the one it mapped, each once
