"""Local search on priority-respecting open paths: 2-opt, or-opt and iterated local search.

* :func:`two_opt_move`: the best 2-opt move (Croes 1958: reverse a stretch of the path)
  inside one priority class, scored for every pair at once with numpy.
* :func:`two_opt_first_improvement`: Croes' 2-opt as a first-improvement scan in (i, j)
  order, repeated until no reversal helps (the planning benchmark's order above the exact
  size, kept as it was so that its orders stay the same).
* :func:`or_opt_move`: the first improving or-opt move (Or 1976: move a segment of 1-3
  nodes, possibly reversed, elsewhere in the same class).
* :func:`improve`: 2-opt and or-opt inside each class until neither improves.
* :func:`local_search`: cheapest insertion per class and nearest neighbour as starts, each
  improved, then seeded double-bridge kicks inside a class (iterated local search; Martin,
  Otto and Felten 1991) keeping the best path.

A move never leaves its class block (positions ``1..split`` or ``split + 1..N``), so every
path stays priority-respecting. The 2-opt deltas count only the two changed legs, exact for
symmetric matrices (the callers' step counts are). Conventions as in :mod:`mavswarm.routing`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from mavswarm.routing.construct import cheapest_insertion, nearest_neighbour
from mavswarm.routing.paths import path_cost

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def two_opt_move(p: IntArray, dm: FloatArray, lo: int, hi: int) -> tuple[IntArray, bool]:
    """The best 2-opt move reversing positions i..j with lo <= i < j <= hi, if it improves
    (returns the new path and True), else ``(p, False)``."""
    m = len(p) - 1
    i, j = np.triu_indices(hi - lo + 1, k=1)
    i, j = i + lo, j + lo
    delta = dm[p[i - 1], p[j]] - dm[p[i - 1], p[i]]
    inner = j < m
    jn = np.where(inner, j + 1, j)
    delta = delta + np.where(inner, dm[p[i], p[jn]] - dm[p[j], p[jn]], 0.0)
    if len(delta) == 0:
        return p, False
    b = int(np.argmin(delta))
    if delta[b] < -1e-9:
        q = p.copy()
        q[i[b] : j[b] + 1] = p[i[b] : j[b] + 1][::-1]
        return q, True
    return p, False


def two_opt_first_improvement(path: list[int], dm: npt.ArrayLike, lo: int, hi: int) -> list[int]:
    """Reverse stretches ``path[a..b]`` (lo <= a < b <= hi) whenever that shortens the path,
    scanning (a, b) in order and going on from the changed path, until a whole scan changes
    nothing. Returns the new path (a list; ``path`` is not modified)."""
    d = np.asarray(dm, dtype=float)
    seq = list(path)
    improved = True
    while improved:
        improved = False
        for a in range(lo, hi + 1):
            for b in range(a + 1, hi + 1):
                before = d[seq[a - 1], seq[a]] + (
                    d[seq[b], seq[b + 1]] if b + 1 < len(seq) else 0.0
                )
                after = d[seq[a - 1], seq[b]] + (d[seq[a], seq[b + 1]] if b + 1 < len(seq) else 0.0)
                if after < before - 1e-9:
                    seq[a : b + 1] = seq[a : b + 1][::-1]
                    improved = True
    return seq


def or_opt_move(p: IntArray, dm: FloatArray, lo: int, hi: int) -> tuple[IntArray, bool]:
    """First improving move of a segment (1-3 nodes, possibly reversed) inside [lo, hi].

    "First" in the order segment length, then segment start ``i``, then forward before
    reversed; for that segment the cheapest insertion point (lowest position on ties). Each
    segment length is scored for every (start, insertion point) pair at once with numpy, so
    a scan costs O(n^2) array work rather than O(n^2) Python steps (1,000-PoI routes)."""
    m = len(p) - 1
    base = path_cost(p, dm)
    for seg_len in (1, 2, 3):
        i = np.arange(lo, hi - seg_len + 2)
        q = np.arange(lo - 1, hi - seg_len + 1)
        if len(i) == 0 or len(q) == 0:
            continue
        first, last = p[i], p[i + seg_len - 1]
        inner = np.zeros(len(i))
        for t in range(seg_len - 1):
            inner += dm[p[i + t], p[i + t + 1]]
        prev = p[i - 1]
        has_after = i + seg_len <= m
        after = p[np.where(has_after, i + seg_len, 0)]
        rest_cost = (
            base
            - inner
            - dm[prev, first]
            - np.where(has_after, dm[last, after] - dm[prev, after], 0.0)
        )
        # the path without the segment: rest[k] = p[k] for k < i, else p[k + seg_len]
        ii, qq = i[:, None], q[None, :]
        a = p[np.where(qq < ii, qq, qq + seg_len)]
        has_next = qq + 1 < m + 1 - seg_len
        nq = np.where(has_next, qq + 1, 0)
        b = p[np.where(nq < ii, nq, np.minimum(nq + seg_len, m))]
        bridge = np.where(has_next, -dm[a, b], 0.0)
        keep = qq != ii - 1
        best_k = np.zeros((2, len(i)), dtype=np.int64)
        better = np.zeros((2, len(i)), dtype=bool)
        for o, (s0, s1) in enumerate(((first, last), (last, first))):
            add = (
                dm[a, s0[:, None]]
                + inner[:, None]
                + bridge
                + np.where(has_next, dm[s1[:, None], b], 0.0)
            )
            add = np.where(keep, add, np.inf)
            k = np.argmin(add, axis=1)
            best_k[o] = k
            better[o] = rest_cost + add[np.arange(len(i)), k] < base - 1e-9
        hits = np.nonzero(better.any(axis=0))[0]
        if len(hits):
            r = int(hits[0])
            o = 0 if better[0, r] else 1
            start = int(i[r])
            seg = p[start : start + seg_len]
            s = seg if o == 0 else seg[::-1]
            rest = np.concatenate([p[:start], p[start + seg_len :]])
            qk = int(q[best_k[o, r]])
            return np.concatenate([rest[: qk + 1], s, rest[qk + 1 :]]), True
    return p, False


def improve(p: IntArray, dm: FloatArray, split: int) -> IntArray:
    """Best-improvement 2-opt, then one or-opt move, in each class block in turn, until a
    round over both blocks changes nothing (positions ``1..split`` hold the high nodes)."""
    m = len(p) - 1
    blocks = [(1, split), (split + 1, m)]
    improved = True
    while improved:
        improved = False
        for lo, hi in blocks:
            if hi - lo < 1:
                continue
            while True:
                p, ok = two_opt_move(p, dm, lo, hi)
                if not ok:
                    break
                improved = True
            p, ok = or_opt_move(p, dm, lo, hi)
            improved |= ok
    return p


def double_bridge_kick(p: IntArray, split: int, rng: np.random.Generator) -> IntArray:
    """Double-bridge inside one class block, chosen with probability proportional to its size
    (blocks of 2-7 nodes get a random segment reversal instead)."""
    m = len(p) - 1
    blocks = [(1, split), (split + 1, m)]
    sizes = np.array([max(0, hi - lo + 1) for lo, hi in blocks], dtype=float)
    if sizes.sum() < 2:
        return p
    lo, hi = blocks[int(rng.choice(2, p=sizes / sizes.sum()))]
    q = p.copy()
    blk = q[lo : hi + 1]
    if len(blk) >= 8:
        a, b, c = np.sort(rng.choice(np.arange(1, len(blk)), 3, replace=False))
        q[lo : hi + 1] = np.concatenate([blk[:a], blk[b:c], blk[a:b], blk[c:]])
    elif len(blk) >= 2:
        a, b = np.sort(rng.choice(len(blk), 2, replace=False))
        blk[a : b + 1] = blk[a : b + 1][::-1].copy()
        q[lo : hi + 1] = blk
    return q


def local_search(dm: FloatArray, high: BoolArray, kicks: int = 20, seed: int = 0) -> IntArray:
    """Insertion + 2-opt/or-opt inside priority classes, then ``kicks`` ILS kicks; the best
    order found (PoI indices)."""
    hi = (np.nonzero(high)[0] + 1).tolist()
    lo = (np.nonzero(~high)[0] + 1).tolist()
    split = len(hi)
    starts = [
        np.array(cheapest_insertion(lo, cheapest_insertion(hi, [0], dm), dm), dtype=np.int64),
        np.concatenate([[0], nearest_neighbour(dm, high) + 1]).astype(np.int64),
    ]
    best = min((improve(s, dm, split) for s in starts), key=lambda q: path_cost(q, dm))
    best_cost = path_cost(best, dm)
    rng = np.random.default_rng(seed)
    cur = best
    for _ in range(kicks):
        cand = improve(double_bridge_kick(cur, split, rng), dm, split)
        c = path_cost(cand, dm)
        if c <= best_cost - 1e-9:
            best, best_cost = cand, c
        if c <= path_cost(cur, dm):
            cur = cand
    return (best[1:] - 1).astype(np.int64)
