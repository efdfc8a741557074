"""The reciprocal barrier safety filter: its projection is the exact QP optimum, two drones
that both apply it keep their separation under adversarial commands and bounded estimation
error, a static obstacle keeps its clearance, and a boxed-in drone gets a command that closes
in on no one."""

from __future__ import annotations

import itertools

import numpy as np

from mavswarm.onboard import safety as sf


def test_projection_matches_a_brute_force_search() -> None:
    rng = np.random.default_rng(3)
    grid = np.stack(np.meshgrid(np.linspace(-3, 3, 241), np.linspace(-3, 3, 241)), -1)
    grid = grid.reshape(-1, 2)
    for _ in range(20):
        A = rng.normal(size=(4, 2))
        b = rng.normal(size=4) * 0.5 - 0.5
        v_des = rng.normal(size=2) * 2
        v, feasible, _ = sf.project(v_des, A, b, speed_max_m_s=10.0)
        ok = np.all(grid @ A.T >= b - 1e-9, axis=1)
        if not ok.any():
            continue
        best = np.linalg.norm(grid[ok] - v_des, axis=1).min()
        assert feasible
        assert np.all(A @ v >= b - 1e-7)
        assert np.linalg.norm(v - v_des) <= best + 1e-9


def test_projection_in_3d_respects_every_constraint() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        A = rng.normal(size=(5, 3))
        b = -np.abs(rng.normal(size=5))  # v = 0 is feasible
        v, feasible, _ = sf.project(rng.normal(size=3) * 3, A, b, speed_max_m_s=10.0)
        assert feasible
        assert np.all(A @ v >= b - 1e-7)


def test_two_drones_applying_it_independently_keep_separation() -> None:
    """Adversarial desired commands (always straight at the other, full speed), estimates off
    by up to one sigma in random directions, bus reports one tick old."""
    cfg = sf.SafetyConfig(min_separation_m=1.5, speed_max_m_s=3.0, dt_s=0.05, sigma_k=1.0)
    sigma = 0.3
    worst = np.inf
    for seed, (dx, dy) in itertools.product(range(2), ((8.0, 0.0), (6.0, 3.0))):
        rng = np.random.default_rng(seed)
        p = np.array([[0.0, 0.0], [dx, dy]])
        v = np.zeros((2, 2))
        for _ in range(200):
            err = rng.normal(size=(2, 2))
            err *= sigma * rng.uniform(0, 1, (2, 1)) / np.linalg.norm(err, axis=1, keepdims=True)
            est = p + err
            new_v = np.zeros_like(v)
            for i in (0, 1):
                j = 1 - i
                toward = est[j] - est[i]
                v_des = 3.0 * toward / np.linalg.norm(toward)
                res = sf.safety_filter(
                    v_des,
                    est[i],
                    sigma,
                    est[j][None],
                    v[j][None],
                    [sigma],
                    [cfg.dt_s],
                    np.zeros((0, 2)),
                    0.0,
                    cfg,
                )
                new_v[i] = res.velocity_m_s
            v = new_v
            p = p + v * cfg.dt_s
            worst = min(worst, float(np.linalg.norm(p[0] - p[1])))
    assert worst >= cfg.min_separation_m


def test_without_the_filter_the_same_drones_collide() -> None:
    p = np.array([[0.0, 0.0], [8.0, 0.0]])
    for _ in range(200):
        d = p[1] - p[0]
        if np.linalg.norm(d) < 0.2:
            break
        u = d / np.linalg.norm(d)
        p = p + np.array([u, -u]) * 3.0 * 0.05
    assert np.linalg.norm(p[0] - p[1]) < 1.5


def test_an_obstacle_keeps_its_clearance_and_sliding_along_is_allowed() -> None:
    cfg = sf.SafetyConfig(obstacle_clearance_m=0.6, speed_max_m_s=2.0, dt_s=0.05)
    wall = np.stack([np.full(41, 5.0), np.linspace(-10, 10, 41)], axis=1)  # north = 5
    p = np.array([0.0, 0.0])
    for _ in range(300):
        res = sf.safety_filter(
            [2.0, 1.0], p, 0.2, np.zeros((0, 2)), np.zeros((0, 2)), [], [], wall, 0.2, cfg
        )
        p = p + res.velocity_m_s * cfg.dt_s
    assert 5.0 - p[0] >= cfg.obstacle_clearance_m
    assert 5.0 - p[0] < 2.0 * cfg.obstacle_clearance_m  # it went up to the wall
    assert p[1] > 5.0  # and kept moving east along it (1 m/s desired, bumps between points)


def test_boxed_in_drone_closes_in_on_no_one() -> None:
    cfg = sf.SafetyConfig(min_separation_m=2.0, dt_s=0.05)
    nb = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    res = sf.safety_filter(
        [1.0, 0.0],
        [0.0, 0.0],
        0.1,
        nb,
        np.zeros((4, 2)),
        [0.1] * 4,
        [0.0] * 4,
        np.zeros((0, 2)),
        0.0,
        cfg,
    )
    assert not res.feasible
    assert np.all(np.isfinite(res.velocity_m_s))
    assert np.linalg.norm(res.velocity_m_s) <= cfg.speed_max_m_s + 1e-9
    # every neighbour is inside the margin: the answer moves towards none of them
    assert all(float(np.dot(res.velocity_m_s, q)) <= 1e-9 for q in nb)
