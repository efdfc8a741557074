"""Who takes over the PoI of a vehicle that dropped out: one rule every survivor computes alike.

When a vehicle drops out (its loop dies, its link goes, it lands early; see
:func:`split_swarm`), its unmapped PoI must be flown by the survivors, each PoI by exactly one,
with no central coordinator: every survivor evaluates :func:`reassign`, a pure deterministic
function of the shared (retained) bus state, and flies its own share.

Inputs are chosen so that survivors computing at slightly different moments still agree:

* the lost vehicles' last states (fixed once they are lost) and their own mapped histories
  (final too): the **pool** is the union of their remaining PoI, in sysid then visiting order,
  without duplicates and without PoI they mapped themselves;
* the survivors' sysids and **anchors** (``StateMsg.anchor``: where each one's own task ends,
  constant during a flight; a survivor without one is placed at the last PoI of its state);
  progress along their own tasks does not enter, so a survivor mapping one of its own PoI while
  another computes does not change the split;
* the pool is split with the shipped min-makespan assignment
  (:func:`mavswarm.assign.multi.min_makespan`: greedy split, relocate/swap search with
  cheapest-insertion estimates, class-respecting 2-opt/or-opt of every route; the ``nearest``
  baseline's order is kept only where it is not worse): deterministic, no network weights, no
  random numbers. Each survivor flies its share after its own task, from its anchor, high PoI
  first;
* only then are PoI that anyone has mapped (within ``gamma_m``, horizontally) removed from the
  shares, so a late ``mapped`` message changes no one's share of the unmapped PoI.

The result for a survivor is its complete take-over list for the current set of lost vehicles:
when a second vehicle is lost, the rule is evaluated again on both and the new list replaces the
old one (PoI a vehicle adopted and republished in its state are deduplicated against the pool).

Cost: a fraction of a second to about a second of pure Python for 25-50 PoI (measured in
``docs/bus.md``): evaluate it when the set of lost vehicles changes, off the control loop's
event loop (``asyncio.to_thread``), not every tick.

Reference: the task-assignment objective of Ganesan et al. (NYU), as defined in
``docs/assign.md``; the determinism argument: ``docs/bus.md``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np

from mavswarm.assign.classical import ClassicalSolver
from mavswarm.assign.multi import assign
from mavswarm.assign.problem import Instance
from mavswarm.geo import latlon_to_ne
from mavswarm.onboard.bus import Geo, MappedMsg, StateMsg

SOLVER = "nearest"
ACTIVE = frozenset({"starting", "flying"})
DUPLICATE_M = 0.01  # PoI closer than this (horizontally, same altitude) are the same PoI


class LatLon(Protocol):
    """Anything with a latitude and longitude (``mavswarm.scenario.Home`` for one)."""

    @property
    def lat_deg(self) -> float: ...
    @property
    def lon_deg(self) -> float: ...


def split_swarm(
    states: Mapping[int, StateMsg], lost: set[int]
) -> tuple[dict[int, StateMsg], dict[int, StateMsg]]:
    """(dropped out, survivors) among ``states`` (every vehicle's latest state, this one's
    included). Dropped out: lost on the bus (``lost``: last will or pose age), or ``failed`` /
    ``lost``, or ``returning`` / ``done`` with PoI left (it landed or turned home early).
    Survivors: ``starting`` or ``flying`` and not lost. Vehicles that finished their task are
    neither."""
    dropped: dict[int, StateMsg] = {}
    survivors: dict[int, StateMsg] = {}
    for s, st in sorted(states.items()):
        if (
            s in lost
            or st.status in ("failed", "lost")
            or (st.status in ("returning", "done") and st.pois)
        ):
            dropped[s] = st
        elif st.status in ACTIVE:
            survivors[s] = st
    return dropped, survivors


def _ne(points: Sequence[Geo], home: LatLon) -> np.ndarray:
    if not points:
        return np.zeros((0, 2))
    a = np.asarray(points, dtype=float)
    n, e = latlon_to_ne(a[:, 0], a[:, 1], home.lat_deg, home.lon_deg)
    return np.stack([n, e], axis=1)


def _mapped_mask(
    ne: np.ndarray, mapped: Sequence[MappedMsg], home: LatLon, gamma_m: float
) -> np.ndarray:
    if not len(ne) or not mapped:
        return np.zeros(len(ne), dtype=bool)
    m = _ne([(x.lat_deg, x.lon_deg, x.alt_amsl_m) for x in mapped], home)
    d = np.hypot(ne[:, None, 0] - m[None, :, 0], ne[:, None, 1] - m[None, :, 1])
    return np.asarray((d <= gamma_m).any(axis=1))


def pool(
    lost: Mapping[int, StateMsg], mapped: Sequence[MappedMsg], *, gamma_m: float, home: LatLon
) -> tuple[list[Geo], list[bool]]:
    """The lost vehicles' remaining PoI (sysid, then visiting order), deduplicated, without
    those the lost vehicles mapped themselves; with their priorities."""
    pts: list[Geo] = []
    high: list[bool] = []
    for s in sorted(lost):
        st = lost[s]
        hs = st.high or (False,) * len(st.pois)
        own = [m for m in mapped if m.sysid == s]
        keep = ~_mapped_mask(_ne(st.pois, home), own, home, gamma_m)
        for p, h, k in zip(st.pois, hs, keep, strict=True):
            if k:
                pts.append(p)
                high.append(bool(h))
    if not pts:
        return [], []
    ne = _ne(pts, home)
    alt = np.asarray([p[2] for p in pts])
    out: list[Geo] = []
    out_high: list[bool] = []
    kept: list[int] = []
    for i in range(len(pts)):
        dup = [
            j
            for j in kept
            if np.hypot(*(ne[i] - ne[j])) < DUPLICATE_M and abs(alt[i] - alt[j]) < DUPLICATE_M
        ]
        if dup:
            j = dup[0]
            out_high[kept.index(j)] |= high[i]
            continue
        kept.append(i)
        out.append(pts[i])
        out_high.append(high[i])
    return out, out_high


def reassign(
    lost: Mapping[int, StateMsg],
    survivors: Mapping[int, StateMsg],
    mapped: Sequence[MappedMsg],
    *,
    gamma_m: float,
    home: LatLon,
) -> dict[int, tuple[Geo, ...]]:
    """Each survivor's complete take-over list (geodetic PoI in visiting order, flown after its
    own task) for the vehicles in ``lost``. Every survivor gets an entry (maybe empty); every
    PoI of the pool that nobody has mapped is in exactly one list; none is mapped.

    ``lost``/``survivors``: sysid -> latest state (see :func:`split_swarm`); ``mapped``: every
    mapped PoI known (``Bus.mapped()``); ``gamma_m``: a PoI within this horizontal distance of
    a mapped one is mapped; ``home``: the frame the distances are measured in (any common
    origin, e.g. the scenario's home: the result does not depend on it beyond rounding).
    """
    if gamma_m < 0:
        raise ValueError(f"gamma_m must be >= 0, got {gamma_m}")
    ids = sorted(s for s in survivors if s not in lost)
    if not ids:
        return {}
    pts, high = pool(lost, mapped, gamma_m=gamma_m, home=home)
    if not pts:
        return {s: () for s in ids}
    pois_ne = _ne(pts, home)
    anchors: list[Geo | None] = []
    for s in ids:
        st = survivors[s]
        anchors.append(st.anchor if st.anchor is not None else (st.pois[-1] if st.pois else None))
    fallback = pts[0]
    starts_ne = _ne([a if a is not None else fallback for a in anchors], home)
    inst = Instance(starts_ne, pois_ne, np.asarray(high, dtype=bool), grid=None, step=1.0)
    orders = assign(inst, ClassicalSolver(SOLVER), "makespan").orders
    done = _mapped_mask(pois_ne, mapped, home, gamma_m)
    return {
        s: tuple(pts[i] for i in order if not done[i]) for s, order in zip(ids, orders, strict=True)
    }
