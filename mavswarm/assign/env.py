"""Seeded instance generators and the paper's step environment.

Reference: Ganesan et al. (NYU), section "Task Assignment": a drone on a grid picks one of 8
moves per time step (N, NE, E, SE, S, SW, W, NW) and receives ``R = R1 - R2 - 1`` where
``R1 = alpha`` for mapping a low-priority PoI, ``2 alpha`` for a high one (``alpha = 5``), and
``R2`` is the Euclidean distance from the drone to the nearest unmapped high-priority PoI
(0 once all high PoI are mapped).

Conventions chosen here (documented in ``docs/assign.md``): ``x`` grows to the east, ``y`` to
the north; a move that would leave the grid keeps the drone on the border (clipped per axis);
a PoI is mapped when the drone stands on its cell after a move; PoI under the start cell are
mapped at reset without reward; ``R1`` sums over every PoI mapped in that step; ``R2`` is
measured after the move and the mapping. The environment is vectorised over a batch of
same-sized instances, as a pure ``step(state, actions, world, cfg) -> (state, reward)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mavswarm.assign.problem import Instance

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# action index -> (dx, dy): N, NE, E, SE, S, SW, W, NW
ACTIONS = np.array(
    [(0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1)], dtype=np.int64
)


@dataclass(frozen=True)
class GridSetting:
    """A family of random grid instances (the paper's: 5 x 5, a PoI per cell, 5 high)."""

    grid: int = 5
    n_pois: int = 25
    n_high: int = 5
    n_agents: int = 1


PAPER_SETTING = GridSetting()
LARGE_SETTING = GridSetting(grid=10, n_pois=50, n_high=10)


def random_instances(
    count: int, setting: GridSetting = PAPER_SETTING, seed: int | np.random.Generator = 0
) -> list[Instance]:
    """``count`` random grid instances: PoI on distinct random cells (all cells when
    ``n_pois = grid**2``), listed in random order, ``n_high`` of them high, starts on random
    cells (independent, may coincide with PoI)."""
    rng = np.random.default_rng(seed)
    n = setting.grid
    if not 0 < setting.n_pois <= n * n or not 0 <= setting.n_high <= setting.n_pois:
        raise ValueError(f"bad setting {setting}")
    out: list[Instance] = []
    for _ in range(count):
        cells = rng.permutation(n * n)[: setting.n_pois]
        pois = np.stack([cells % n, cells // n], axis=1).astype(np.float64)
        high = np.zeros(setting.n_pois, dtype=bool)
        high[rng.choice(setting.n_pois, setting.n_high, replace=False)] = True
        starts = rng.integers(0, n, size=(setting.n_agents, 2)).astype(np.float64)
        out.append(Instance(starts, pois, high, n))
    return out


def random_arrays(
    count: int, setting: GridSetting, rng: np.random.Generator
) -> tuple[FloatArray, BoolArray, FloatArray]:
    """Vectorised generator for training: (B, N, 2) PoI, (B, N) high, (B, 2) start."""
    n = setting.grid
    keys = rng.random((count, n * n))
    cells = np.argsort(keys, axis=1)[:, : setting.n_pois]
    pois = np.stack([cells % n, cells // n], axis=-1).astype(np.float64)
    hk = rng.random((count, setting.n_pois))
    rank = np.argsort(np.argsort(hk, axis=1), axis=1)
    high = rank < setting.n_high
    starts = rng.integers(0, n, size=(count, 2)).astype(np.float64)
    return pois, high, starts


# ---------------------------------------------------------------------------------------------
# the step environment


@dataclass(frozen=True)
class EnvConfig:
    alpha: float = 5.0
    step_penalty: float = 1.0


@dataclass(frozen=True)
class World:
    """Static part of a batch of grid instances: (B, N, 2) PoI cells, (B, N) high, grid n."""

    pois: IntArray
    high: BoolArray
    grid: int


@dataclass(frozen=True)
class EnvState:
    pos: IntArray  # (B, 2)
    mapped: BoolArray  # (B, N)
    t: int = 0

    @property
    def done(self) -> BoolArray:
        return np.asarray(self.mapped.all(axis=1))


def reset(world: World, starts: IntArray) -> EnvState:
    pos = np.asarray(starts, dtype=np.int64).reshape(-1, 2)
    mapped = (world.pois == pos[:, None, :]).all(axis=-1)
    return EnvState(pos, mapped, 0)


def step(
    state: EnvState, actions: IntArray, world: World, cfg: EnvConfig = EnvConfig()
) -> tuple[EnvState, FloatArray]:
    """Apply one action per drone; returns the new state and the reward per drone.

    Drones whose instance is already fully mapped stay put and get reward 0.
    """
    done = state.done
    move = ACTIONS[np.asarray(actions, dtype=np.int64)] * (~done)[:, None]
    pos = np.clip(state.pos + move, 0, world.grid - 1)
    here = (world.pois == pos[:, None, :]).all(axis=-1)
    new = here & ~state.mapped
    mapped = state.mapped | here
    r1 = cfg.alpha * (new * np.where(world.high, 2.0, 1.0)).sum(axis=1)
    unmapped_high = world.high & ~mapped
    d = np.sqrt(((world.pois - pos[:, None, :]) ** 2).sum(axis=-1).astype(np.float64))
    r2 = np.where(unmapped_high, d, np.inf).min(axis=1)
    r2 = np.where(unmapped_high.any(axis=1), r2, 0.0)
    reward = np.where(done, 0.0, r1 - r2 - cfg.step_penalty)
    return EnvState(pos, mapped, state.t + 1), reward


def toward(pos: IntArray, target: IntArray) -> IntArray:
    """The king move from ``pos`` toward ``target`` (both (B, 2)); 0 (N) when already there."""
    d = np.sign(target - pos)
    table = {(int(dx), int(dy)): a for a, (dx, dy) in enumerate(ACTIONS)}
    lut = np.zeros((3, 3), dtype=np.int64)
    for (dx, dy), a in table.items():
        lut[dx + 1, dy + 1] = a
    return lut[d[:, 0] + 1, d[:, 1] + 1]


def follow_orders(
    world: World,
    starts: IntArray,
    orders: IntArray,
    cfg: EnvConfig = EnvConfig(),
    max_steps: int | None = None,
) -> tuple[FloatArray, IntArray]:
    """Fly each drone through its order in the step environment (king moves toward the next
    PoI of the order that is still unmapped). Returns (return, steps) per drone."""
    state = reset(world, starts)
    b, n = world.high.shape
    limit = max_steps if max_steps is not None else 4 * world.grid * n + 4
    ret = np.zeros(b)
    steps = np.zeros(b, dtype=np.int64)
    rows = np.arange(b)
    for _ in range(limit):
        if state.done.all():
            break
        unm = ~state.mapped[rows[:, None], orders]  # (B, N) in order position
        nxt = np.argmax(unm, axis=1)
        target = world.pois[rows, orders[rows, nxt]]
        active = ~state.done
        state, r = step(state, toward(state.pos, target), world, cfg)
        ret += r
        steps += active
    return ret, steps
