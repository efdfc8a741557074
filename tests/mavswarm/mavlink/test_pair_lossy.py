"""Pair tests: MissionClient <-> MissionServer (and the other machines) over a lossy in-memory
link with a fake clock, at 0 %, 10 % and 30 % loss with duplication and reordering.

Every transfer either completes with identical lists or fails with a typed error once the retry
budget is spent; the pump is bounded (never a hang); the vehicle's stored list is checked after
every single message and tick to be exactly the old or the new list (never a partial mission).
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.errors import MissionFailed, ProtocolTimeout
from mavswarm.mavlink.mission import (
    FENCE,
    MISSION,
    RALLY,
    DownloadComplete,
    MissionClient,
    MissionConfig,
    MissionItem,
    MissionReplaced,
    MissionServer,
    MissionTransferFailed,
    UploadComplete,
)

from .lossy import LinkConfig, make_pair, pump


def make_items(n: int, mission_type: int = MISSION, salt: int = 0) -> list[MissionItem]:
    """``n`` distinct items whose float fields are exact in float32."""
    return [
        MissionItem(
            seq=i,
            command=mav.MAV_CMD_NAV_WAYPOINT,
            param1=float((i + salt) % 7),
            param2=0.5 * ((i + salt) % 5),
            param4=float(i % 360),
            x=407_000_000 + 37 * i + salt,
            y=-740_000_000 - 11 * i,
            z=10.0 + 0.25 * (i % 40),
            mission_type=mission_type,
        )
        for i in range(n)
    ]


LOSSY = [
    pytest.param(LinkConfig(), id="clean"),
    pytest.param(LinkConfig(loss=0.10, dup=0.05, reorder=0.05, seed=1), id="loss10"),
    pytest.param(LinkConfig(loss=0.30, dup=0.10, reorder=0.10, seed=2), id="loss30"),
]


def budget_spent(error: object, retries: int = 5) -> bool:
    """A failure is legitimate only once a retry budget is spent: the ground's (ProtocolTimeout
    after all its retries) or the vehicle's (it cancelled after all its item requests)."""
    if isinstance(error, ProtocolTimeout):
        return error.retries == retries
    return isinstance(error, MissionFailed) and error.result == mav.MAV_MISSION_OPERATION_CANCELLED


def _setup(cfg: LinkConfig, config: MissionConfig | None = None, old: int = 3):
    client = MissionClient(config=config)
    server = MissionServer(config=config, initial={MISSION: make_items(old, salt=99)})
    link, g, v, clock = make_pair([client], [server], cfg)
    return client, server, link, g, v, clock


def _upload(client, server, link, g, clock, items, mission_type=MISSION):
    old = server.items(mission_type)
    new = tuple(items)

    def never_partial() -> None:
        assert server.items(mission_type) in (old, new)

    g.events.clear()
    client.start_upload(items, mission_type, target_system=1, target_component=1, now_s=clock[0])
    pump(link, clock, check=never_partial)
    done = [e for e in g.events if isinstance(e, UploadComplete | MissionTransferFailed)]
    assert len(done) == 1, g.events
    assert not client.busy(1, 1)
    return done[0]


def _download(client, link, g, clock, mission_type=MISSION):
    g.events.clear()
    client.start_download(mission_type, target_system=1, target_component=1, now_s=clock[0])
    pump(link, clock)
    done = [e for e in g.events if isinstance(e, DownloadComplete | MissionTransferFailed)]
    assert len(done) == 1, g.events
    return done[0]


@pytest.mark.parametrize("cfg", LOSSY)
@pytest.mark.parametrize("n", [1, 100, 700])
def test_upload_download_round_trip(cfg: LinkConfig, n: int) -> None:
    client, server, link, g, _v, clock = _setup(cfg)
    old = server.items(MISSION)
    items = make_items(n)
    up = _upload(client, server, link, g, clock, items)
    if isinstance(up, MissionTransferFailed):
        # only allowed on a lossy link, with a typed error, and the old list is intact
        assert cfg.loss > 0
        assert budget_spent(up.error)
        assert server.items(MISSION) == old
        return
    assert up.count == n
    assert server.items(MISSION) == tuple(items)
    assert [it.seq for it in server.items(MISSION)] == list(range(n))
    down = _download(client, link, g, clock)
    if isinstance(down, MissionTransferFailed):
        assert cfg.loss > 0
        assert budget_spent(down.error)
        return
    assert down.items == tuple(items)


def test_clean_and_10pct_loss_complete() -> None:
    """With the guide's defaults, 100 items survive 10 % loss (fixed seed, so deterministic)."""
    for cfg in (LinkConfig(), LinkConfig(loss=0.10, dup=0.05, reorder=0.05, seed=1)):
        client, server, link, g, _v, clock = _setup(cfg)
        items = make_items(100)
        assert isinstance(_upload(client, server, link, g, clock, items), UploadComplete)
        down = _download(client, link, g, clock)
        assert isinstance(down, DownloadComplete)
        assert down.items == tuple(items)


def test_700_items_at_30pct_loss_complete_with_a_larger_retry_budget() -> None:
    config = MissionConfig(retries=20)
    client, server, link, g, _v, clock = _setup(
        LinkConfig(loss=0.30, dup=0.10, reorder=0.10, seed=7), config
    )
    items = make_items(700)
    assert isinstance(_upload(client, server, link, g, clock, items), UploadComplete)
    assert server.items(MISSION) == tuple(items)
    down = _download(client, link, g, clock)
    assert isinstance(down, DownloadComplete)
    assert down.items == tuple(items)


def test_700_items_at_30pct_loss_with_default_budget_fail_typed_and_keep_old() -> None:
    # per item the chance that 6 request/reply rounds all fail is 0.51**6 ~ 1.8 %, so a 700-item
    # upload at 30 % loss spends its budget: it must end with a typed error, old list kept
    client, server, link, g, _v, clock = _setup(LinkConfig(loss=0.30, seed=3))
    old = server.items(MISSION)
    up = _upload(client, server, link, g, clock, make_items(700))
    assert isinstance(up, MissionTransferFailed)
    assert budget_spent(up.error)
    assert server.items(MISSION) == old


def test_total_loss_times_out_typed() -> None:
    client, server, link, g, _v, clock = _setup(LinkConfig(loss=1.0))
    up = _upload(client, server, link, g, clock, make_items(5))
    assert isinstance(up, MissionTransferFailed)
    assert isinstance(up.error, ProtocolTimeout)
    assert up.error.retries == 5
    # 1 send + 5 retries of MISSION_COUNT, 1.5 s apart
    assert clock[0] == pytest.approx(6 * 1.5)
    down = _download(client, link, g, clock)
    assert isinstance(down, MissionTransferFailed)
    assert isinstance(down.error, ProtocolTimeout)


@pytest.mark.parametrize("cfg", LOSSY[:2])
def test_types_are_stored_separately(cfg: LinkConfig) -> None:
    client, server, link, g, _v, clock = _setup(cfg)
    lists = {MISSION: make_items(4), FENCE: make_items(3, FENCE, 5), RALLY: make_items(2, RALLY)}
    for t, items in lists.items():
        assert isinstance(_upload(client, server, link, g, clock, items, t), UploadComplete)
    for t, items in lists.items():
        assert server.items(t) == tuple(items)
        down = _download(client, link, g, clock, t)
        assert isinstance(down, DownloadComplete)
        assert down.items == tuple(items)


@settings(max_examples=25, deadline=None)
@given(
    pattern=st.lists(st.booleans(), min_size=1, max_size=40),
    n=st.integers(0, 30),
    dup=st.sampled_from([0.0, 0.2]),
    seed=st.integers(0, 2**16),
)
def test_random_loss_patterns(pattern: list[bool], n: int, dup: float, seed: int) -> None:
    """Any drop pattern: identical contiguous list or typed failure, old list otherwise."""
    cfg = LinkConfig(drop_pattern=tuple(pattern), dup=dup, reorder=dup, seed=seed)
    client, server, link, g, _v, clock = _setup(cfg)
    old = server.items(MISSION)
    items = make_items(n, salt=seed)
    up = _upload(client, server, link, g, clock, items)
    stored = server.items(MISSION)
    if isinstance(up, UploadComplete):
        assert stored == tuple(items)
    else:
        assert budget_spent(up.error)
        assert stored in (old, tuple(items))  # the vehicle may have finished and lost its ACK
    assert [it.seq for it in stored] == list(range(len(stored)))
    down = _download(client, link, g, clock)
    if isinstance(down, DownloadComplete):
        assert down.items == stored
        assert [it.seq for it in down.items] == list(range(len(down.items)))
    else:
        assert budget_spent(down.error)


@pytest.mark.parametrize("cfg", LOSSY)
def test_two_ground_stations_upload_at_once(cfg: LinkConfig) -> None:
    """The vehicle serves one upload at a time and denies the other partner; its list is always
    the old one or exactly one of the two uploads, never a mix."""
    from .lossy import Endpoint, LossyLink

    a_items, b_items = tuple(make_items(50, salt=1)), tuple(make_items(50, salt=2))
    old = tuple(make_items(3, salt=99))
    server = MissionServer(initial={MISSION: old})
    client_a = MissionClient(system_id=255, component_id=190)
    client_b = MissionClient(system_id=250, component_id=191)
    ga, gb = Endpoint(255, 190, [client_a]), Endpoint(250, 191, [client_b])
    v = Endpoint(1, 1, [server])
    link = LossyLink(ga, v, cfg, more=[gb])
    clock = [0.0]

    def one_of_the_lists() -> None:
        assert server.items(MISSION) in (old, a_items, b_items)

    client_a.start_upload(a_items, target_system=1, now_s=0.0)
    client_b.start_upload(b_items, target_system=1, now_s=0.0)
    pump(link, clock, check=one_of_the_lists)
    outcomes = {}
    for name, ep in (("a", ga), ("b", gb)):
        (done,) = [e for e in ep.events if isinstance(e, UploadComplete | MissionTransferFailed)]
        outcomes[name] = done
    replaced = [e.items for e in v.events if isinstance(e, MissionReplaced)]
    assert server.items(MISSION) == (replaced[-1] if replaced else old)
    for name, items in (("a", a_items), ("b", b_items)):
        if isinstance(outcomes[name], UploadComplete):
            assert items in replaced
    denied = [
        o
        for o in outcomes.values()
        if isinstance(o, MissionTransferFailed)
        and isinstance(o.error, MissionFailed)
        and o.error.result == mav.MAV_MISSION_DENIED
    ]
    if cfg.loss == 0:
        assert isinstance(outcomes["a"], UploadComplete)
        assert denied == [outcomes["b"]]
        assert server.items(MISSION) == a_items
