"""Decentralised safety filter on a velocity command: a reciprocal control-barrier projection.

References: Wang, Ames & Egerstedt, "Safety Barrier Certificates for Collisions-Free
Multirobot Systems", IEEE T-RO 33(3), 2017 (the reciprocal split of a pairwise barrier
constraint, each robot taking half); Ames et al., "Control Barrier Functions: Theory and
Applications", ECC 2019 (the QP ``min |v - v_des|^2 s.t. dh/dt >= -gamma h``). The proof
sketch (why two drones that apply this independently keep their separation, with the margins
for estimation error, bus latency and the control tick) is in ``docs/onboard-estimation.md``.

For a single-integrator drone at estimated position ``p`` with velocity command ``v``:

- neighbour j reported at ``q`` with velocity ``u``, ``age_s`` old: extrapolated over
  ``tau = age + latency`` to ``q + u tau``; barrier ``h = |p - q'|^2 - D^2`` with the required
  distance ``D = min_separation + k (sigma_self + sigma_j) + sigma_u tau + a_max tau^2 / 2 +
  speed_max dt`` (estimation error, extrapolation error, one held tick); the joint
  condition ``2 r.(v - v_j) >= -gamma h`` (``r = p - q'``) is split so that each drone
  enforces ``r.v >= -gamma h / 4``, which needs nothing about ``v_j``; a drone already
  inside ``D`` (``h < 0``) must move apart at rate ``gamma |h| / 4``;
- obstacle point ``o`` (static, full responsibility): ``h = |p - o|^2 - C^2`` with
  ``C = clearance + k sigma_o + speed_max dt``, enforcing ``2 (p - o).v >= -gamma h``;
  ``sigma_o`` is the drone's position sigma for points from the map and 0 for range returns
  (a range is measured from the true vehicle, so the point's offset from the estimate is
  truth-relative).

In 2 unknowns (the planners' horizontal filter) the QP is solved exactly over every row at
once on plain floats by the incremental method of Seidel's small-dimensional LP algorithm
(Seidel, Discrete Comput. Geom. 6, 1991; de Berg et al., "Computational Geometry", 3rd ed.,
section 4.4), which carries over to a strictly convex objective (:func:`_project_2d`; the
same answer as the enumeration over all rows, tested). It costs about a microsecond per row
where the numpy working-set solve made ~100 calls.

In 3 unknowns the QP is solved exactly by enumerating active sets (each subset of at most
``dims`` constraints, their KKT point, the nearest feasible one), vectorised; constraints that
cannot bind at any speed up to ``speed_max`` are dropped first, and at most ``max_active`` of
the most binding ones are kept. The answer is then checked against *every* row: a row left
out can be violated by the projection onto the others (with many neighbours and range returns
the kept ten are often near-copies of each other); the violated ones join the working set and
the QP is solved again (a few rounds, ``max_rounds``).

In both, when the constraints contradict each other (boxed in: rows of drones already inside
their margins asking to move apart in opposing directions), each row that asks to move apart
is relaxed to "do not get closer" and the QP is solved on those; zero velocity meets them
all, so there is always an answer (braking when nothing better is found), and it closes in
on no one. ``feasible`` is then False. The result is scaled into ``speed_max``.

Pure functions; no state.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SafetyConfig:
    min_separation_m: float = 1.5  # drone-drone, centre to centre
    obstacle_clearance_m: float = 0.6  # drone centre to obstacle surface
    gamma_per_s: float = 2.0  # barrier decay rate (gamma * dt must stay <= 1)
    sigma_k: float = 1.0  # clearances grow by k * position sigma
    latency_s: float = 0.2  # bus latency (added to each neighbour's age)
    max_accel_m_s2: float = 3.0  # bounds a neighbour's extrapolation error
    nb_vel_sigma_m_s: float = 0.2  # a neighbour's reported velocity error
    speed_max_m_s: float = 3.0
    dt_s: float = 0.05  # control tick (the command is held this long)
    max_active: int = 10  # most binding constraints kept for the exact solve


@dataclass(frozen=True)
class SafetyResult:
    velocity_m_s: FloatArray  # the filtered command
    changed: bool  # the filter modified the desired command
    feasible: bool  # every constraint could be met
    n_constraints: int  # constraints that could bind


def constraints(
    pos_m: FloatArray,
    pos_sigma_m: float,
    nb_pos_m: FloatArray,
    nb_vel_m_s: FloatArray,
    nb_sigma_m: FloatArray,
    nb_age_s: FloatArray,
    obstacle_pts_m: FloatArray,
    obstacle_sigma_m: FloatArray,
    cfg: SafetyConfig,
) -> tuple[FloatArray, FloatArray]:
    """Half-spaces ``A v >= b`` ((M, dims), (M,)) from neighbours and obstacle points.

    (Row sums by ``einsum`` and one block returned as it is: ``np.sum`` and ``np.vstack``'s
    Python wrappers were most of this function's cost with a few rows.)"""
    dims = len(pos_m)
    margin_tick = cfg.speed_max_m_s * cfg.dt_s
    A_nb = b_nb = A_ob = b_ob = None
    if len(nb_pos_m):
        tau = np.asarray(nb_age_s, dtype=float) + cfg.latency_s
        q = (
            np.asarray(nb_pos_m, dtype=float)[:, :dims]
            + np.asarray(nb_vel_m_s, dtype=float)[:, :dims] * tau[:, None]
        )
        r = pos_m[None, :] - q
        # the required distance: min_separation + k (sigma_self + sigma_j) + sigma_u tau
        # + a_max tau^2 / 2 + speed_max dt
        d = (cfg.sigma_k * np.asarray(nb_sigma_m, dtype=float)) + (
            cfg.min_separation_m + cfg.sigma_k * pos_sigma_m + margin_tick
        )
        d += (cfg.nb_vel_sigma_m_s + 0.5 * cfg.max_accel_m_s2 * tau) * tau
        h = np.einsum("ij,ij->i", r, r) - d * d
        A_nb, b_nb = r, h * (-0.25 * cfg.gamma_per_s)
    if len(obstacle_pts_m):
        r = pos_m[None, :] - np.asarray(obstacle_pts_m, dtype=float)[:, :dims]
        c = cfg.sigma_k * np.asarray(obstacle_sigma_m, dtype=float) + (
            cfg.obstacle_clearance_m + margin_tick
        )
        h = np.einsum("ij,ij->i", r, r) - c * c
        A_ob, b_ob = 2.0 * r, h * -cfg.gamma_per_s
    if A_nb is None or b_nb is None:
        if A_ob is None or b_ob is None:
            return np.zeros((0, dims)), np.zeros(0)
        return A_ob, b_ob
    if A_ob is None or b_ob is None:
        return A_nb, b_nb
    return np.concatenate((A_nb, A_ob)), np.concatenate((b_nb, b_ob))


_SUBSETS: dict[tuple[int, int], list[npt.NDArray[np.intp]]] = {}


def _subsets(m: int, dims: int) -> list[npt.NDArray[np.intp]]:
    key = (m, dims)
    if key not in _SUBSETS:
        _SUBSETS[key] = [
            np.array(list(itertools.combinations(range(m), s)), dtype=np.intp)
            for s in range(1, min(dims, m) + 1)
        ]
    return _SUBSETS[key]


def project(
    v_des: FloatArray,
    A: FloatArray,
    b: FloatArray,
    speed_max_m_s: float,
    max_active: int = 10,
    max_rounds: int = 3,
) -> tuple[FloatArray, bool, int]:
    """argmin |v - v_des| s.t. A v >= b (exact for dims <= 3), then scaled into the speed
    limit; returns (v, feasible, constraints that could bind)."""
    v_des = np.asarray(v_des, dtype=float)
    if len(b):
        # np.linalg.norm(A, axis=1), without its wrapper (the same sum of squares)
        norm = np.sqrt((A * A).sum(axis=1))
        keep = b > -norm * speed_max_m_s - 1e-12  # otherwise slack at every |v| <= speed_max
        if not keep.all():
            A, b, norm = A[keep], b[keep], norm[keep]
    m = len(b)
    if m == 0:
        return _clip_speed(v_des, speed_max_m_s), True, 0
    slack = A @ v_des - b
    if slack.min() >= 0:
        return _clip_speed(v_des, speed_max_m_s), True, m
    if len(v_des) == 2:
        v, feasible = _project_2d(v_des.tolist(), A.tolist(), b.tolist(), slack.tolist())
        return _clip_speed(v, speed_max_m_s), feasible, m
    safe_norm = np.maximum(norm, 1e-12)
    unit_A = A / safe_norm[:, None]
    unit_b = b / safe_norm
    # the most binding (least normalised slack) rows first; more join when violated
    work = np.argsort(slack / safe_norm)[:max_active].tolist()
    v, feasible = v_des, False
    for _ in range(max(1, max_rounds)):
        v, feasible = _solve(v_des, unit_A[work], unit_b[work])
        bad = _violated(unit_b - unit_A @ v, work)
        if not bad:
            break
        work.extend(bad[: max(1, max_active // 2)])
    else:
        feasible = feasible and bool(np.all(unit_A @ v >= unit_b - 1e-9))
    if not feasible:
        # boxed in: the rows that ask to move apart (b > 0: already inside a margin) contradict
        # each other. Relax each to "do not get closer" (b = 0): zero velocity meets every
        # relaxed row, so this always has an answer, and it closes in on no one; moving apart
        # from one drone by flying at another (the least-violation answer) did (32-drone
        # bench: contacts with accurate estimates on both drones)
        relaxed = np.minimum(unit_b, 0.0)
        work = np.argsort(unit_A @ v_des - relaxed)[:max_active].tolist()
        for _ in range(max(1, max_rounds)):
            v, _ok = _solve(v_des, unit_A[work], relaxed[work])
            bad = _violated(relaxed - unit_A @ v, work)
            if not bad:
                break
            work.extend(bad[: max(1, max_active // 2)])
        if np.any(relaxed - unit_A @ v > 1e-9):
            v = np.zeros(len(v_des))  # brake: meets every relaxed row
    return _clip_speed(v, speed_max_m_s), feasible, m


def _project_2d(
    v_des: list[float], A: list[list[float]], b: list[float], slack: list[float]
) -> tuple[FloatArray, bool]:
    """The exact 2D QP ``argmin |v - v_des| s.t. A v >= b`` on plain floats; (v, feasible).

    Every row, not a working set: the rows are normalised and taken most binding first
    (``slack``: ``A v_des - b``), and each row the current point violates moves the point to
    the nearest point of that row's line that meets the rows before it (an interval of the
    line; Seidel's incremental algorithm, which is exact for a strictly convex objective: when
    the optimum of the first rows violates the next, the optimum with it lies on its line).
    An empty interval means the rows contradict each other: then, as :func:`project` does,
    each row that asks to move apart (``b > 0``) is relaxed to "do not get closer" (``b =
    0``), which zero velocity meets, and the QP is solved on those; zero if even that fails
    numerically."""
    keyed: list[tuple[float, tuple[float, float, float]]] = []
    for (ax, ay), bk, sk in zip(A, b, slack, strict=True):
        n = max(math.hypot(ax, ay), 1e-12)
        keyed.append((sk / n, (ax / n, ay / n, bk / n)))
    keyed.sort(key=lambda kr: kr[0])  # stable: ties keep the rows' order
    rows = [r for _, r in keyed]
    vx, vy = v_des
    out = _seidel_2d(vx, vy, rows)
    if out is not None:
        return np.array(out), True
    relaxed = [(ax, ay, min(bb, 0.0)) for ax, ay, bb in rows]
    relaxed.sort(key=lambda r: r[0] * vx + r[1] * vy - r[2])
    out = _seidel_2d(vx, vy, relaxed)
    return (np.zeros(2) if out is None else np.array(out)), False


def _seidel_2d(
    vx: float, vy: float, rows: list[tuple[float, float, float]]
) -> tuple[float, float] | None:
    """The point nearest ``(vx, vy)`` meeting every unit row ``ax x + ay y >= b`` (to 1e-9),
    or None when they contradict each other."""
    x, y = vx, vy
    for i, (ax, ay, bi) in enumerate(rows):
        if ax * x + ay * y >= bi - 1e-9:
            continue
        # on the line: (px, py) + t (dx, dy), with t the signed distance along it
        px, py, dx, dy = bi * ax, bi * ay, -ay, ax
        lo, hi = -math.inf, math.inf
        for j in range(i):
            cx, cy, bj = rows[j]
            den = cx * dx + cy * dy
            num = bj - (cx * px + cy * py)
            if abs(den) < 1e-12:  # parallel: the whole line meets row j, or none of it
                if num > 1e-9:
                    return None
                continue
            t = num / den
            if den > 0.0:
                lo = t if t > lo else lo
            else:
                hi = t if t < hi else hi
        if lo > hi:
            if lo - hi > 1e-9:
                return None
            lo = hi = 0.5 * (lo + hi)
        t = (vx - px) * dx + (vy - py) * dy
        t = lo if t < lo else hi if t > hi else t
        x, y = px + t * dx, py + t * dy
    return x, y


def _violated(viol: FloatArray, work: list[int]) -> list[int]:
    """Rows violated by more than 1e-9 that are not in ``work``, most violated first (the
    order of ``np.argsort(-viol)``)."""
    over = viol > 1e-9
    if not over.any():
        return []
    order = np.argsort(-viol)
    return [k for k in order[over[order]].tolist() if k not in work]


def _solve(v_des: FloatArray, A: FloatArray, b: FloatArray) -> tuple[FloatArray, bool]:
    """The exact QP on a small working set (rows of unit norm); (v, feasible).

    :func:`_solve_enum`'s answer: in 2D the same candidates in closed form
    (:func:`_solve_2d`); elsewhere, and when no candidate meets every row, the enumeration."""
    if len(v_des) == 2 and len(b):
        v = _solve_2d(v_des, A, b)
        if v is not None:
            return v, True
    return _solve_enum(v_des, A, b)


_PAIRS: dict[int, tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]] = {}


def _pairs(m: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """The index pairs ``itertools.combinations(range(m), 2)`` as two arrays (cached)."""
    hit = _PAIRS.get(m)
    if hit is None:
        idx = _subsets(m, 2)[1] if m >= 2 else np.zeros((0, 2), dtype=np.intp)
        hit = (np.ascontiguousarray(idx[:, 0]), np.ascontiguousarray(idx[:, 1]))
        _PAIRS[m] = hit
    return hit


def _solve_2d(v_des: FloatArray, A: FloatArray, b: FloatArray) -> FloatArray | None:
    """:func:`_solve_enum` for 2 unknowns when some candidate meets every row (None when none
    does: an infeasible working set, left to the enumeration). The same candidates and the
    same choice (the nearest one that meets every row to 1e-9; ties to the earlier one in
    the order ``v_des``, zero, single rows, pairs), each in closed form instead of batched
    ``det``/``solve`` calls: a single row's point is ``v_des + r_i a_i / |a_i|^2`` with the
    violation ``r = b - A v_des``, a pair's solves the 2x2 Gram system by its adjugate.
    Pairs are only built when needed: when the nearest single row's point that meets every
    row has a positive multiplier, it is the QP's optimum, and no pair's point (on that row's
    line, so no nearer) can be nearer."""
    r = b - A @ v_des
    if not r.max() > 1e-9:
        return v_des.copy()  # v_des meets every row: distance 0
    d = (A * A).sum(axis=1)
    ok1 = np.abs(d) > 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = r / d
    V1 = v_des + lam[:, None] * A
    viol1 = (b[None, :] - V1 @ A.T).max(axis=1)
    feas1 = ok1 & (viol1 <= 1e-9)
    dv = V1 - v_des
    dist1 = np.sqrt((dv * dv).sum(axis=1))
    zero_ok = not b.max() > 1e-9
    zero_dist = float(np.sqrt(v_des @ v_des))
    best: FloatArray | None = None
    best_dist = math.inf
    if feas1.any():
        k = int(np.argmin(np.where(feas1, dist1, np.inf)))
        best, best_dist = V1[k], float(dist1[k])
        if lam[k] > 0:  # the optimum: no pair can be nearer
            return np.zeros(2) if zero_ok and zero_dist <= best_dist else best.copy()
    m = len(b)
    if m >= 2:
        iu, ju = _pairs(m)
        gii, gjj = d[iu], d[ju]
        gij = (A[iu] * A[ju]).sum(axis=1)
        det = gii * gjj - gij * gij
        ri, rj = r[iu], r[ju]
        with np.errstate(divide="ignore", invalid="ignore"):  # det 0: not a candidate
            li = (gjj * ri - gij * rj) / det
            lj = (gii * rj - gij * ri) / det
            V2 = v_des + li[:, None] * A[iu] + lj[:, None] * A[ju]
            viol2 = (b[None, :] - V2 @ A.T).max(axis=1)
            feas2 = (np.abs(det) > 1e-12) & (viol2 <= 1e-9)
        if feas2.any():
            dv = V2 - v_des
            dist2 = np.sqrt((dv * dv).sum(axis=1))
            k = int(np.argmin(np.where(feas2, dist2, np.inf)))
            if float(dist2[k]) < best_dist:
                best, best_dist = V2[k], float(dist2[k])
    if zero_ok and zero_dist <= best_dist:
        return np.zeros(2)
    return None if best is None else best.copy()


def _solve_enum(v_des: FloatArray, A: FloatArray, b: FloatArray) -> tuple[FloatArray, bool]:
    """The exact QP on a small working set (rows of unit norm) by enumeration; (v, feasible):
    every subset of at most ``dims`` rows, its KKT point, the nearest one meeting every row
    (else the least violating)."""
    dims = len(v_des)
    m = len(b)
    cands = [v_des[None, :], np.zeros((1, dims))]
    for idx in _subsets(m, dims):
        As = A[idx]  # (C, s, dims)
        G = As @ As.transpose(0, 2, 1)  # (C, s, s)
        rhs = b[idx] - As @ v_des  # (C, s)
        det_ok = np.abs(np.linalg.det(G)) > 1e-12
        if not det_ok.any():
            continue
        lam = np.linalg.solve(G[det_ok], rhs[det_ok][..., None])[..., 0]
        cands.append(v_des[None, :] + np.einsum("csd,cs->cd", As[det_ok], lam))
    c = np.vstack(cands)
    viol = np.maximum(b[None, :] - c @ A.T, 0.0).max(axis=1)
    dist = np.linalg.norm(c - v_des[None, :], axis=1)
    feas = viol <= 1e-9
    if feas.any():
        return c[int(np.argmin(np.where(feas, dist, np.inf)))], True
    return c[int(np.argmin(viol + 1e-6 * dist))], False


def _clip_speed(v: FloatArray, speed_max_m_s: float) -> FloatArray:
    s = math.sqrt(float(v @ v))
    return np.asarray(v * (speed_max_m_s / s) if s > speed_max_m_s else v.copy())


def _rows(a: npt.ArrayLike, dims: int) -> FloatArray:
    x = np.asarray(a, dtype=float)
    if not x.size:
        return np.zeros((0, dims))
    return np.asarray(x.reshape(-1, x.shape[-1])[:, :dims])


def safety_filter(
    v_des_m_s: npt.ArrayLike,
    pos_m: npt.ArrayLike,
    pos_sigma_m: float,
    nb_pos_m: npt.ArrayLike,
    nb_vel_m_s: npt.ArrayLike,
    nb_sigma_m: npt.ArrayLike,
    nb_age_s: npt.ArrayLike,
    obstacle_pts_m: npt.ArrayLike,
    obstacle_sigma_m: npt.ArrayLike | float,
    cfg: SafetyConfig,
) -> SafetyResult:
    """The filtered velocity (same dims as ``v_des``, 2 or 3) for one drone.

    ``nb_*``: neighbours' reported positions and velocities (K, >=dims), sigmas (K,) and
    ages (K,); ``obstacle_pts_m``: (M, >=dims) obstacle surface points (from the map) and
    range returns, with ``obstacle_sigma_m`` (scalar or (M,)) the position uncertainty of
    each point relative to the drone (see the module docstring).
    """
    v = np.asarray(v_des_m_s, dtype=float).reshape(-1)
    dims = len(v)
    p = np.asarray(pos_m, dtype=float).reshape(-1)[:dims]
    nb = _rows(nb_pos_m, dims)
    nb_v = _rows(nb_vel_m_s, dims) if len(nb) else np.zeros((0, dims))
    nb_s = np.asarray(nb_sigma_m, dtype=float).reshape(-1)
    nb_a = np.asarray(nb_age_s, dtype=float).reshape(-1)
    if not (len(nb_v) == len(nb_s) == len(nb_a) == len(nb)):
        raise ValueError("neighbour positions, velocities, sigmas and ages differ in length")
    obs = _rows(obstacle_pts_m, dims)
    obs_s = np.broadcast_to(np.asarray(obstacle_sigma_m, dtype=float), (len(obs),))
    A, b = constraints(p, pos_sigma_m, nb, nb_v, nb_s, nb_a, obs, obs_s, cfg)
    out, feasible, m = project(v, A, b, cfg.speed_max_m_s, cfg.max_active)
    return SafetyResult(out, bool(np.linalg.norm(out - v) > 1e-9), feasible, m)
