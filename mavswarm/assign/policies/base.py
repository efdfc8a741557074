"""The one interface of the neural task-assignment policies, and their shared decoder.

A policy maps a batch of single-drone instances (drone start, PoI positions and priorities)
to an order of the PoI. It is built from three pieces that each network implements:

* ``encode(batch) -> enc``: a dict of tensors with the batch on axis 0;
* ``init_state(enc) -> state``: the decoder state before the first choice (a dict, batch on 0);
* ``step(enc, state, last) -> (logits, state)``: scores of every PoI given the last chosen PoI
  (``last = -1`` before the first choice).

:func:`decode` turns these into orders, greedily, by sampling ``K`` orders or by a beam of
width ``K``; visited PoI are masked, and with ``priority_mask`` every low-priority PoI is masked
while a high one is unvisited, so every decoded order is priority-respecting.

Inputs are normalised per instance (shift to the minimum corner, divide by the largest extent),
so a policy sees the same numbers for the same shape at any scale: the order objective is
invariant under that map and under the 8 symmetries of the square (:data:`SYMMETRIES`).
References: Vinyals et al., "Pointer networks" (2015); Bello et al., "Neural combinatorial
optimization with reinforcement learning" (2017); Kool et al., "Attention, learn to solve
routing problems!" (2019); Kwon et al., "POMO" (2020).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor, nn

TensorDict = dict[str, Tensor]

# (swap x/y, flip x, flip y) for the 8 symmetries of the square, identity first
SYMMETRIES: tuple[tuple[bool, bool, bool], ...] = tuple(
    (s, fx, fy) for s in (False, True) for fx in (False, True) for fy in (False, True)
)


@dataclass(frozen=True)
class Batch:
    """Normalised network input: (B, N, 2) PoI, (B, N) high flags, (B, 2) start."""

    pois: Tensor
    high: Tensor
    start: Tensor

    @property
    def size(self) -> int:
        return int(self.pois.shape[0])

    @property
    def n(self) -> int:
        return int(self.pois.shape[1])

    def features(self) -> Tensor:
        """(B, N, 3): x, y, priority."""
        return torch.cat([self.pois, self.high.to(self.pois.dtype)[..., None]], dim=-1)

    def repeat(self, k: int) -> Batch:
        return Batch(
            self.pois.repeat_interleave(k, 0),
            self.high.repeat_interleave(k, 0),
            self.start.repeat_interleave(k, 0),
        )


def normalise(
    pois: npt.NDArray[np.float64], start: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Shift (B, N, 2) PoI and (B, 2) starts to the minimum corner, scale by the largest
    extent (per instance) into [0, 1]."""
    allp = np.concatenate([pois, start[:, None, :]], axis=1)
    lo = allp.min(axis=1, keepdims=True)
    ext = (allp.max(axis=1, keepdims=True) - lo).max(axis=-1, keepdims=True)
    ext = np.where(ext > 0, ext, 1.0)
    return (pois - lo) / ext, (start - lo[:, 0]) / ext[:, 0]


def symmetric_inputs(
    pois: npt.NDArray[np.float64], start: npt.NDArray[np.float64], symmetry: int = 0
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Normalised (B, N, 2) PoI and (B, 2) starts transformed by ``SYMMETRIES[symmetry]``."""
    p, s = normalise(np.asarray(pois, float), np.asarray(start, float))
    swap, fx, fy = SYMMETRIES[symmetry]
    if swap:
        p, s = p[..., ::-1], s[..., ::-1]
    if fx:
        p, s = (
            p * np.array([-1.0, 1.0]) + np.array([1.0, 0.0]),
            s * np.array([-1.0, 1.0]) + np.array([1.0, 0.0]),
        )
    if fy:
        p, s = (
            p * np.array([1.0, -1.0]) + np.array([0.0, 1.0]),
            s * np.array([1.0, -1.0]) + np.array([0.0, 1.0]),
        )
    return np.ascontiguousarray(p), np.ascontiguousarray(s)


def make_batch(
    pois: npt.NDArray[np.float64],
    high: npt.NDArray[np.bool_],
    start: npt.NDArray[np.float64],
    symmetry: int = 0,
) -> Batch:
    """Build a normalised :class:`Batch`, optionally transformed by ``SYMMETRIES[symmetry]``."""
    p, s = symmetric_inputs(pois, start, symmetry)
    return Batch(
        torch.as_tensor(p, dtype=torch.float32),
        torch.as_tensor(np.asarray(high, bool)),
        torch.as_tensor(s, dtype=torch.float32),
    )


def augmented_batch(
    pois: npt.NDArray[np.float64],
    high: npt.NDArray[np.bool_],
    start: npt.NDArray[np.float64],
    count: int = 8,
) -> Batch:
    """All ``count`` symmetric copies, instance-major: row ``b * count + a``."""
    parts = [make_batch(pois, high, start, a) for a in range(count)]
    b = parts[0].size
    stack = [
        torch.stack([getattr(q, f) for q in parts], 1).reshape(
            b * count, *getattr(parts[0], f).shape[1:]
        )
        for f in ("pois", "high", "start")
    ]
    return Batch(stack[0], stack[1], stack[2])


class Policy(nn.Module):
    """Base class of the four networks; see the module docstring for the protocol.

    ``distance_prior`` (a config entry, kept in the checkpoint; 0 = off): decoding subtracts
    ``distance_prior * d * sqrt(N)`` from the network's logits, ``d`` the normalised distance
    from the current position to each PoI, so ``d * sqrt(N)`` is in units of a typical PoI
    spacing (:meth:`logits`). A fixed prior in favour of near PoI, as distance-aware
    attention reshaping adds one to a trained attention model (Wang et al. 2024): the
    network's attention spreads out over more PoI than it was trained on, and the prior keeps
    its choices local. It is a setting of the decoder, not a weight: set it with
    :meth:`set_distance_prior`, calibrated on validation sets."""

    name: ClassVar[str] = "policy"
    clip: float = 10.0
    forced_at_once: ClassVar[bool] = False  # has forced_step_logits

    def __init__(self, **config: Any) -> None:
        super().__init__()
        self.config: dict[str, Any] = dict(config)
        self.distance_prior = 0.0
        self.set_distance_prior(float(config.get("distance_prior", 0.0)))

    def set_distance_prior(self, beta: float) -> None:
        """Set the decoder's distance prior (see the class docstring); 0 removes it."""
        if not (math.isfinite(beta) and beta >= 0.0):
            raise ValueError(f"distance_prior must be finite and >= 0, got {beta!r}")
        self.distance_prior = float(beta)
        if beta:
            self.config["distance_prior"] = float(beta)
        else:
            self.config.pop("distance_prior", None)

    def logits(self, enc: TensorDict, state: TensorDict, last: Tensor) -> tuple[Tensor, TensorDict]:
        """:meth:`step` with the distance prior applied: what every decoder uses."""
        logits, state = self.step(enc, state, last)
        if not self.distance_prior:
            return logits, state
        return logits - self.distance_prior * spacing_distances(enc, last), state

    def encode(self, batch: Batch) -> TensorDict:
        raise NotImplementedError

    def init_state(self, enc: TensorDict) -> TensorDict:
        raise NotImplementedError

    def step(self, enc: TensorDict, state: TensorDict, last: Tensor) -> tuple[Tensor, TensorDict]:
        raise NotImplementedError

    def forced_step_logits(self, enc: TensorDict, forced: ForcedSteps) -> Tensor:
        """(B, N steps, N) what :meth:`step` returns at every step of the forced orders, all
        steps at once (teacher forcing: the inputs of every step are known), without the
        distance prior; for the networks with ``forced_at_once`` (the others step in
        :func:`forced_logp`)."""
        raise NotImplementedError

    def n_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def poi_offsets(enc: TensorDict, last: Tensor) -> Tensor:
    """(B, N, 2): |dx|, |dy| from the drone's current position (the last chosen PoI, or the
    start) to every PoI, in normalised coordinates. Every network keeps the normalised ``xy``
    (B, N, 2) and ``start_xy`` (B, 2) in its encoding."""
    pois = enc["xy"]
    cur = torch.where(
        (last >= 0)[:, None], pois[torch.arange(pois.shape[0]), last.clamp(min=0)], enc["start_xy"]
    )
    return (pois - cur[:, None]).abs()


@dataclass(frozen=True)
class ForcedSteps:
    """What every step of forced complete orders (permutations) shares, worked out once for
    the network and the decoder's prior and mask."""

    orders: Tensor  # (B, N)
    visited: Tensor  # (B, N steps, N): visited before each step (forced_visited)
    offsets: Tensor  # (B, N steps, N, 2): |dx|, |dy| from each step's position (forced_offsets)

    @staticmethod
    def of(enc: TensorDict, orders: Tensor) -> ForcedSteps:
        return ForcedSteps(orders, forced_visited(orders), forced_offsets(enc, orders))


def forced_offsets(enc: TensorDict, orders: Tensor) -> Tensor:
    """(B, N steps, N, 2): :func:`poi_offsets` at every step of the forced ``orders`` (from
    the start before the first choice, then from each chosen PoI)."""
    pois = enc["xy"]
    rows = torch.arange(pois.shape[0])[:, None]
    cur = torch.cat([enc["start_xy"][:, None], pois[rows, orders[:, :-1]]], dim=1)
    return (pois[:, None] - cur[:, :, None]).abs()


def forced_visited(orders: Tensor) -> Tensor:
    """(B, N steps, N): which PoI the permutations ``orders`` have visited before each step."""
    b, n = orders.shape
    pos = torch.empty_like(orders)
    pos.scatter_(1, orders, torch.arange(n).expand(b, n))  # the step that visits each PoI
    return pos[:, None, :] < torch.arange(n)[None, :, None]


def spacing_distances(enc: TensorDict, last: Tensor) -> Tensor:
    """(B, N): the distance from the current position to every PoI (:func:`poi_offsets`) times
    sqrt(N), i.e. in units of a typical spacing of N PoI in the unit square."""
    return poi_offsets(enc, last).norm(dim=-1) * math.sqrt(enc["xy"].shape[1])


def _select(tree: TensorDict, idx: Tensor) -> TensorDict:
    return {k: v.index_select(0, idx) for k, v in tree.items()}


def _repeat(tree: TensorDict, k: int) -> TensorDict:
    return {key: v.repeat_interleave(k, 0) for key, v in tree.items()}


def _mask(visited: Tensor, high: Tensor, priority: bool) -> Tensor:
    """True where a PoI may not be chosen."""
    if not priority:
        return visited
    high_left = (high & ~visited).any(dim=1, keepdim=True)
    return visited | (high_left & ~high)


@dataclass(frozen=True)
class Decoded:
    orders: Tensor  # (B', N) int64
    logp: Tensor  # (B',) sum of log-probabilities of the chosen PoI (a forced first one: not)
    logp_first: Tensor | None = None  # (B',) with ``first``: the forced first choice's


def rollout(
    policy: Policy,
    batch: Batch,
    *,
    greedy: bool,
    samples: int = 1,
    priority_mask: bool = True,
    enc: TensorDict | None = None,
    generator: torch.Generator | None = None,
    first: Tensor | None = None,
) -> Decoded:
    """Greedy or sampled decoding; with ``samples = K`` row ``b * K + k`` is sample k of b.

    ``first`` ((B',) PoI indices, after the repetition): the first choice of each row is
    forced (POMO's multiple starts, Kwon et al. 2020); its log-probability under the policy
    is returned apart (``Decoded.logp_first``) and left out of ``logp``. A forced choice the
    mask forbids (a low PoI while a high one is left) raises ValueError."""
    if enc is None:
        enc = policy.encode(batch)
    high = batch.high
    if samples > 1:
        enc = _repeat(enc, samples)
        high = high.repeat_interleave(samples, 0)
    b, n = high.shape
    state = policy.init_state(enc)
    visited = torch.zeros(b, n, dtype=torch.bool)
    last = torch.full((b,), -1, dtype=torch.long)
    rows = torch.arange(b)
    orders = []
    logp = torch.zeros(b)
    logp_first = None
    for step in range(n):
        logits, state = policy.logits(enc, state, last)
        logits = logits.masked_fill(_mask(visited, high, priority_mask), float("-inf"))
        lp = torch.log_softmax(logits, dim=-1)
        if step == 0 and first is not None:
            choice = first.to(torch.long)
            logp_first = lp.gather(1, choice[:, None]).squeeze(1)
            if not bool(torch.isfinite(logp_first).all()):
                raise ValueError("a forced first PoI is one the priority mask forbids")
            visited = visited.clone()
            visited[rows, choice] = True
            orders.append(choice)
            last = choice
            continue
        if greedy:
            choice = lp.argmax(dim=-1)
        else:
            choice = torch.multinomial(lp.exp(), 1, generator=generator).squeeze(1)
        logp = logp + lp.gather(1, choice[:, None]).squeeze(1)
        visited = visited.clone()
        visited[rows, choice] = True
        orders.append(choice)
        last = choice
    return Decoded(torch.stack(orders, 1), logp, logp_first)


def forced_logp(
    policy: Policy,
    batch: Batch,
    orders: Tensor,
    *,
    priority_mask: bool = True,
    enc: TensorDict | None = None,
) -> Tensor:
    """(B,) the log-probability the policy gives to each of the given complete orders ((B, N)
    PoI indices), decoding with every choice forced (teacher forcing): the imitation loss of
    a teacher's orders is minus this. An order the mask forbids at some step (a low PoI while
    a high one is left, a repeated PoI) raises ValueError."""
    if enc is None:
        enc = policy.encode(batch)
    high = batch.high
    b, n = high.shape
    if tuple(orders.shape) != (b, n):
        raise ValueError(f"orders must be ({b}, {n}), got {tuple(orders.shape)}")
    orders = orders.to(torch.long)
    if policy.forced_at_once and bool((orders.sort(dim=1).values == torch.arange(n)).all()):
        forced = ForcedSteps.of(enc, orders)
        every_step = policy.forced_step_logits(enc, forced)
        return _forced_logp_at_once(policy, every_step, forced, high, priority_mask)
    state = policy.init_state(enc)
    visited = torch.zeros(b, n, dtype=torch.bool)
    last = torch.full((b,), -1, dtype=torch.long)
    rows = torch.arange(b)
    logp = torch.zeros(b)
    for step in range(n):
        logits, state = policy.logits(enc, state, last)
        logits = logits.masked_fill(_mask(visited, high, priority_mask), float("-inf"))
        choice = orders[:, step]
        lp = torch.log_softmax(logits, dim=-1).gather(1, choice[:, None]).squeeze(1)
        if not bool(torch.isfinite(lp).all()):
            raise ValueError(f"a forced order breaks the mask at step {step}")
        logp = logp + lp
        visited = visited.clone()
        visited[rows, choice] = True
        last = choice
    return logp


def _forced_logp_at_once(
    policy: Policy,
    logits: Tensor,
    forced: ForcedSteps,
    high: Tensor,
    priority_mask: bool,
) -> Tensor:
    """:func:`forced_logp` from every step's logits (B, N, N) at once: the same prior and
    mask as the stepping decoder, applied to all steps together."""
    orders, visited = forced.orders, forced.visited
    n = orders.shape[1]
    if policy.distance_prior:
        logits = logits - policy.distance_prior * forced.offsets.norm(dim=-1) * math.sqrt(n)
    banned = visited
    if priority_mask:
        high_left = (high[:, None] & ~visited).any(dim=-1, keepdim=True)
        banned = visited | (high_left & ~high[:, None])
    logits = logits.masked_fill(banned, float("-inf"))
    lp = torch.log_softmax(logits, dim=-1).gather(2, orders[..., None]).squeeze(-1)  # (B, N)
    bad = ~torch.isfinite(lp)
    if bool(bad.any()):
        step = int(bad.any(dim=0).nonzero()[0, 0])
        raise ValueError(f"a forced order breaks the mask at step {step}")
    return lp.sum(dim=1)


def beam_search(policy: Policy, batch: Batch, width: int, *, priority_mask: bool = True) -> Tensor:
    """Beam search of width ``width``: (B, width, N) orders, best log-probability first.
    Beams that could not be filled repeat the best one."""
    enc = _repeat(policy.encode(batch), width)
    high = batch.high.repeat_interleave(width, 0)
    bw, n = high.shape
    b = bw // width
    state = policy.init_state(enc)
    visited = torch.zeros(bw, n, dtype=torch.bool)
    last = torch.full((bw,), -1, dtype=torch.long)
    score = torch.full((b, width), float("-inf"))
    score[:, 0] = 0.0
    orders = torch.zeros(bw, 0, dtype=torch.long)
    base = (torch.arange(b) * width)[:, None]
    for _ in range(n):
        logits, state = policy.logits(enc, state, last)
        logits = logits.masked_fill(_mask(visited, high, priority_mask), float("-inf"))
        lp = torch.log_softmax(logits, dim=-1).reshape(b, width, n)
        cand = (score[:, :, None] + lp).reshape(b, width * n)
        top, flat = cand.topk(width, dim=1)
        parent = (flat // n + base).reshape(-1)
        choice = (flat % n).reshape(-1)
        # unfilled beams (score -inf) copy the best beam
        bad = ~torch.isfinite(top)
        if bad.any():
            parent = torch.where(
                bad.reshape(-1),
                parent.reshape(b, width)[:, :1].expand(b, width).reshape(-1),
                parent,
            )
            choice = torch.where(
                bad.reshape(-1),
                choice.reshape(b, width)[:, :1].expand(b, width).reshape(-1),
                choice,
            )
            top = torch.where(bad, top[:, :1].expand(b, width), top)
        score = top
        state = _select(state, parent)
        visited = visited.index_select(0, parent).clone()
        visited[torch.arange(bw), choice] = True
        orders = torch.cat([orders.index_select(0, parent), choice[:, None]], dim=1)
        last = choice
    return orders.reshape(b, width, n)
