"""The potential-field step: directions, limits, noise, oscillation and repulsion scale."""

import numpy as np
import pytest

from mavswarm.planning.potential import PFConfig, PFInputs, init_state, step

NO_BOXES = np.zeros((0, 2, 2))


def one_step(cfg, pos, goal, boxes=NO_BOXES, seed=0, state=None):
    st = state or init_state(pos, cfg)
    inp = PFInputs(np.atleast_2d(goal).astype(float), np.ones(len(st.pos_m), bool), boxes)
    return step(st, inp, cfg, np.random.default_rng(seed))


@pytest.mark.parametrize("loss", ["l1", "mse", "logcosh", "huber"])
def test_moves_towards_goal_within_max_step(loss):
    cfg = PFConfig(loss=loss, max_step_m=1.0)
    s = one_step(cfg, [[0.0, 0.0]], [[5.0, -3.0]])
    v = s.velocity_m_s[0]
    assert v[0] > 0
    assert v[1] < 0
    assert np.abs(v).max() <= 1.0 + 1e-12
    np.testing.assert_allclose(s.pos_m, s.prev_m + v * cfg.dt_s)


def test_l2_step_norm_limits_the_euclidean_step():
    s = one_step(PFConfig(loss="l1", step_norm="l2", max_step_m=1.0), [[0.0, 0.0]], [[5, 5]])
    assert np.linalg.norm(s.velocity_m_s[0]) == pytest.approx(1.0)


def test_huber_delta_sets_the_speed_far_from_goal():
    for delta in (0.5, 1.0):
        s = one_step(PFConfig(loss="huber", delta=delta), [[0.0, 0.0]], [[10.0, 10.0]])
        np.testing.assert_allclose(s.velocity_m_s[0], [delta, delta])


def test_obstacle_in_view_repels_and_out_of_view_does_not():
    cfg = PFConfig(loss="huber", delta=1.0, fov_m=2.0, noise_m=0.0)
    box_near = np.array([[[0.5, -0.5], [1.5, 0.5]]])  # 0.5 ahead, inside the 2 x 2 FoV
    box_far = np.array([[[3.0, -0.5], [4.0, 0.5]]])
    free = one_step(cfg, [[0.0, 0.0]], [[10.0, 0.0]])
    near = one_step(cfg, [[0.0, 0.0]], [[10.0, 0.0]], box_near)
    far = one_step(cfg, [[0.0, 0.0]], [[10.0, 0.0]], box_far)
    assert near.velocity_m_s[0, 0] < free.velocity_m_s[0, 0]
    np.testing.assert_allclose(far.velocity_m_s, free.velocity_m_s)


def test_other_drones_in_view_count_as_obstacles():
    cfg = PFConfig(loss="huber", noise_m=0.0)
    both = one_step(cfg, [[0.0, 0.0], [0.8, 0.0]], [[10.0, 0.0], [10.0, 0.0]])
    alone = one_step(cfg, [[0.0, 0.0]], [[10.0, 0.0]])
    assert both.velocity_m_s[0, 0] < alone.velocity_m_s[0, 0]
    ignore = one_step(
        PFConfig(loss="huber", noise_m=0.0, drones_as_obstacles=False),
        [[0.0, 0.0], [0.8, 0.0]],
        [[10.0, 0.0], [10.0, 0.0]],
    )
    np.testing.assert_allclose(ignore.velocity_m_s[0], alone.velocity_m_s[0])


def test_vectorised_step_equals_one_drone_at_a_time():
    rng = np.random.default_rng(3)
    boxes = np.stack([rng.uniform(0, 10, (30, 3))] * 2, axis=1)
    boxes[:, 1] += 1.0
    pos = rng.uniform(0, 10, (12, 3))
    goal = rng.uniform(0, 10, (12, 3))
    cfg = PFConfig(dims=3, adaptive=(2.0, 1.0), drones_as_obstacles=False, noise_m=0.0)
    allv = one_step(cfg, pos, goal, boxes).velocity_m_s
    for i in range(len(pos)):
        np.testing.assert_allclose(
            one_step(cfg, pos[i : i + 1], goal[i : i + 1], boxes).velocity_m_s[0],
            allv[i],
            atol=1e-12,
        )


def test_adaptive_delta_uses_the_obstacle_area_in_view():
    cfg = PFConfig(adaptive=(1.0, 1.0), fov_m=2.0)
    s = one_step(cfg, [[0.0, 0.0]], [[9.0, 9.0]], np.array([[[-1.0, -1.0], [1.0, 1.0]]]))
    assert s.delta[0] == pytest.approx(4 / (4 + 4) * 1.0)
    s = one_step(cfg, [[0.0, 0.0]], [[9.0, 9.0]])
    assert s.delta[0] == pytest.approx(1.0)


def test_noise_only_when_stalled_and_with_the_documented_size():
    # at the goal, L1's gradient is 0: the step is below the threshold -> noise of std noise_m
    n = 4000
    cfg = PFConfig(
        loss="l1", noise_m=0.2, stall_threshold_m=0.05, max_step_m=10.0, drones_as_obstacles=False
    )
    s = one_step(cfg, np.zeros((n, 2)), np.zeros((n, 2)), seed=1)
    assert s.stalled.all()
    assert np.std(s.velocity_m_s) == pytest.approx(0.2, rel=0.05)
    quiet = one_step(
        PFConfig(loss="l1", noise_m=0.0, drones_as_obstacles=False),
        np.zeros((3, 2)),
        np.zeros((3, 2)),
    )
    np.testing.assert_array_equal(quiet.velocity_m_s, 0.0)
    # far from the goal: no noise, whatever the seed
    a = one_step(PFConfig(noise_m=0.5), [[0.0, 0.0]], [[5.0, 5.0]], seed=1)
    b = one_step(PFConfig(noise_m=0.5), [[0.0, 0.0]], [[5.0, 5.0]], seed=2)
    assert not a.stalled[0]
    np.testing.assert_array_equal(a.velocity_m_s, b.velocity_m_s)


def test_oscillation_scales_repulsion_and_goal_change_resets():
    cfg = PFConfig(rep_scale=0.5, rep_floor=0.2, noise_m=0.0)
    st = init_state([[0.0, 0.0]], cfg)
    goal = np.array([[5.0, 5.0]])
    st = step(st, PFInputs(goal, np.ones(1, bool), NO_BOXES), cfg, np.random.default_rng(0))
    # fabricate a 2-cycle history: x(t) == x(t-2) != x(t-1)
    from dataclasses import replace

    st = replace(
        st,
        pos_m=np.array([[0.0, 0.0]]),
        prev_m=np.array([[1.0, 0.0]]),
        prev2_m=np.array([[0.0, 0.0]]),
    )
    factors = []
    for _ in range(4):
        st = step(st, PFInputs(goal, np.ones(1, bool), NO_BOXES), cfg, np.random.default_rng(0))
        factors.append(st.rep_factor[0])
        st = replace(
            st,
            pos_m=np.array([[0.0, 0.0]]),
            prev_m=np.array([[1.0, 0.0]]),
            prev2_m=np.array([[0.0, 0.0]]),
        )
    assert st.oscillating[0]
    np.testing.assert_allclose(factors, [0.5, 0.25, 0.2, 0.2])
    st = step(
        st,
        PFInputs(np.array([[-5.0, 0.0]]), np.ones(1, bool), NO_BOXES),
        cfg,
        np.random.default_rng(0),
    )
    assert st.rep_factor[0] == 1.0


def test_inactive_drones_do_not_move_and_bad_config_is_rejected():
    cfg = PFConfig()
    st = init_state([[0.0, 0.0], [3.0, 3.0]], cfg)
    s = step(
        st,
        PFInputs(np.array([[9.0, 9.0], [9.0, 9.0]]), np.array([True, False]), NO_BOXES),
        cfg,
        np.random.default_rng(0),
    )
    np.testing.assert_array_equal(s.pos_m[1], [3.0, 3.0])
    for bad, msg in (
        ({"rep_scale": 1.0}, "rep_scale"),
        ({"rep_scale": 0.0}, "rep_scale"),
        ({"loss": "l3"}, "loss"),
        ({"dims": 4}, "dims"),
        ({"max_step_m": 0.0}, "max_step_m"),
    ):
        with pytest.raises(ValueError, match=msg):
            PFConfig(**bad)


def _random_case(rng: np.random.Generator, dims: int) -> tuple[np.ndarray, ...]:
    k = int(rng.integers(0, 25))
    lo = rng.uniform(-4, 4, (k, 3))
    boxes = np.stack([lo, lo + rng.uniform(0.2, 2.0, (k, 3))], axis=1)
    return rng.uniform(-3, 3, (1, dims)), rng.uniform(-6, 6, (1, dims)), boxes


@pytest.mark.parametrize("dims", [2, 3])
@pytest.mark.parametrize(
    ("loss", "adaptive", "point", "norm"),
    [
        ("huber", (1.0, 1.0), "surface", "l2"),
        ("huber", (2.0, 0.5), "centre", "inf"),
        ("huber", None, "surface", "inf"),
        ("l1", None, "surface", "l2"),
        ("mse", None, "centre", "l2"),
        ("logcosh", None, "surface", "inf"),
    ],
)
def test_step_one_equals_step_on_random_inputs(dims, loss, adaptive, point, norm):
    """The single-drone fast path and the vectorised reference agree over many ticks of a
    drone that follows its own command (oscillation memory, goal changes, noise draws)."""
    from mavswarm.planning.potential import step_one

    rng = np.random.default_rng([dims, len(loss)])
    cfg = PFConfig(
        loss=loss,
        adaptive=adaptive,
        dims=dims,
        obstacle_point=point,
        step_norm=norm,
        fov_m=3.0,
        max_step_m=0.4,
        drones_as_obstacles=False,
        stall_threshold_m=0.1,
        noise_m=0.2,
        dt_s=0.1,
    )
    for case in range(40):
        pos, goal, boxes = _random_case(rng, dims)
        ref = fast = init_state(pos, cfg)
        r_ref, r_fast = np.random.default_rng(case), np.random.default_rng(case)
        for tick in range(15):
            if tick == 8:
                goal = goal + 1.0  # a new goal resets the oscillation memory
            ref = step(ref, PFInputs(goal, np.ones(1, bool), boxes), cfg, r_ref)
            fast = step_one(fast, goal[0], boxes, cfg, r_fast)
            for name in (
                "pos_m",
                "prev_m",
                "prev2_m",
                "goal_m",
                "rep_factor",
                "velocity_m_s",
                "delta",
            ):
                np.testing.assert_allclose(
                    getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-9, err_msg=name
                )
            assert fast.stalled.tolist() == ref.stalled.tolist()
            assert fast.oscillating.tolist() == ref.oscillating.tolist()
