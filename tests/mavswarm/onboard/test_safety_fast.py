"""The safety filter's closed-form 2D solver gives the enumeration's answer: on random working
sets (feasible, infeasible, with near-copies of rows and with v = 0 feasible), and through
``project`` on random constraint sets."""

from __future__ import annotations

import numpy as np
import pytest

from mavswarm.onboard import safety as sf


def _unit_rows(rng: np.random.Generator, m: int, near_copies: bool) -> np.ndarray:
    A = rng.normal(size=(m, 2))
    if near_copies and m > 1:
        # adjacent range returns of one wall: rows that differ by a little
        k = rng.integers(1, m)
        A[k:] = A[0] + rng.normal(scale=1e-3, size=(m - k, 2))
    return np.asarray(A / np.linalg.norm(A, axis=1, keepdims=True))


@pytest.mark.parametrize("near_copies", [False, True])
def test_solve_2d_equals_the_enumeration_on_random_working_sets(near_copies: bool) -> None:
    rng = np.random.default_rng(7 + near_copies)
    seen = {"v_des": 0, "zero": 0, "single": 0, "pair": 0, "fallback": 0}
    for _ in range(1500):
        m = int(rng.integers(1, 12))
        A = _unit_rows(rng, m, near_copies)
        kind = rng.integers(0, 3)
        if kind == 0:
            b = rng.normal(size=m)  # often infeasible
        elif kind == 1:
            b = -np.abs(rng.normal(size=m))  # v = 0 is feasible (the relaxed rows)
        else:
            b = rng.normal(size=m) * 0.3 - 0.5
        v_des = rng.normal(size=2) * 2.0
        ref, ref_ok = sf._solve_enum(v_des, A, b)
        fast = sf._solve_2d(v_des, A, b)
        if fast is None:
            seen["fallback"] += 1
            assert not ref_ok  # only an infeasible set is left to the enumeration
            continue
        assert ref_ok
        np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9)
        v, ok = sf._solve(v_des, A, b)
        assert ok
        assert np.array_equal(v, fast)
        on = np.abs(A @ fast - b) <= 1e-9
        if np.array_equal(fast, v_des):
            seen["v_des"] += 1
        elif not fast.any():
            seen["zero"] += 1
        else:
            seen["single" if on.sum() == 1 else "pair"] += 1
    # every branch was exercised (zero only wins where the optimum is zero: below)
    assert all(n > 0 for k, n in seen.items() if k != "zero"), seen


def test_solve_2d_takes_zero_where_the_optimum_is_zero() -> None:
    A = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
    b = np.array([0.0, 0.0, -1.0])
    v_des = np.array([-1.0, -2.0])
    fast = sf._solve_2d(v_des, A, b)
    ref, ok = sf._solve_enum(v_des, A, b)
    assert ok
    assert fast is not None
    assert np.array_equal(fast, np.zeros(2))
    assert np.array_equal(ref, np.zeros(2))


def test_solve_keeps_the_enumeration_for_3d_and_infeasible_sets() -> None:
    rng = np.random.default_rng(11)
    for _ in range(200):
        m = int(rng.integers(1, 8))
        A = rng.normal(size=(m, 3))
        A /= np.linalg.norm(A, axis=1, keepdims=True)
        b = rng.normal(size=m)
        v_des = rng.normal(size=3)
        v, ok = sf._solve(v_des, A, b)
        ref, ref_ok = sf._solve_enum(v_des, A, b)
        assert ok == ref_ok
        assert np.array_equal(v, ref)
    # two opposite rows that both ask to move: no candidate meets both
    A = np.array([[1.0, 0.0], [-1.0, 0.0]])
    b = np.array([0.5, 0.5])
    v, ok = sf._solve(np.array([0.3, 0.2]), A, b)
    ref, ref_ok = sf._solve_enum(np.array([0.3, 0.2]), A, b)
    assert not ok
    assert not ref_ok
    assert np.array_equal(v, ref)


def test_project_equals_project_on_the_enumeration(monkeypatch: pytest.MonkeyPatch) -> None:
    """Whole constraint sets of a drone among neighbours and range points (rows of any norm,
    rows that cannot bind, more rows than ``max_active``): the same command, flag and count
    as ``project`` with the enumeration as its solver."""
    rng = np.random.default_rng(5)
    cases = []
    for _ in range(400):
        m = int(rng.integers(0, 30))
        pts = rng.uniform(-3.0, 3.0, size=(m, 2))
        A = 2.0 * (-pts)  # rows 2 (p - o) with p = 0
        b = -2.0 * ((pts * pts).sum(axis=1) - rng.uniform(0.5, 2.0, size=m) ** 2)
        if m and rng.random() < 0.3:  # near-copies, as adjacent returns of one wall give
            A[m // 2 :] = A[0] * (1.0 + rng.normal(scale=1e-3, size=(m - m // 2, 1)))
        cases.append((rng.normal(size=2) * 2.0, A, b))
    fast = [sf.project(v, A, b, 3.0, 10) for v, A, b in cases]
    monkeypatch.setattr(sf, "_solve", sf._solve_enum)
    ref = [sf.project(v, A, b, 3.0, 10) for v, A, b in cases]
    filtered = 0
    for (v_f, ok_f, m_f), (v_r, ok_r, m_r), (v_des, _, _) in zip(fast, ref, cases, strict=True):
        assert ok_f == ok_r
        assert m_f == m_r
        np.testing.assert_allclose(v_f, v_r, rtol=0, atol=1e-9)
        filtered += not np.allclose(v_r, v_des)
    assert filtered > 100  # most cases exercise the solver, not the early returns


def test_project_2d_is_the_exact_optimum_over_every_row() -> None:
    """The 2D path solves the QP on every row (not a working set): against the enumeration
    over all rows at once, on sets larger than ``max_active`` with near-copies; infeasible
    sets give the enumeration's answer on the relaxed rows and ``feasible`` False."""
    rng = np.random.default_rng(21)
    kinds = {"feasible": 0, "infeasible": 0}
    for _ in range(300):
        m = int(rng.integers(1, 40))
        A = _unit_rows(rng, m, near_copies=bool(rng.random() < 0.3)) * rng.uniform(
            0.2, 5.0, size=(m, 1)
        )
        b = rng.normal(size=m) * (0.3 if rng.random() < 0.5 else 1.5) - 0.3
        v_des = rng.normal(size=2) * 2.0
        norm = np.linalg.norm(A, axis=1)
        unit_A, unit_b = A / norm[:, None], b / norm
        slack = A @ v_des - b
        v, ok = sf._project_2d(v_des.tolist(), A.tolist(), b.tolist(), slack.tolist())
        ref, ref_ok = sf._solve_enum(v_des, unit_A, unit_b)
        assert ok == ref_ok
        if ok:
            kinds["feasible"] += 1
            np.testing.assert_allclose(v, ref, rtol=0, atol=1e-7)
            assert np.all(unit_A @ v >= unit_b - 1e-8)
        else:
            kinds["infeasible"] += 1
            relaxed = np.minimum(unit_b, 0.0)
            ref, _ = sf._solve_enum(v_des, unit_A, relaxed)
            np.testing.assert_allclose(v, ref, rtol=0, atol=1e-7)
            assert np.all(unit_A @ v >= relaxed - 1e-8)  # closes in on no one
    assert min(kinds.values()) > 30, kinds
