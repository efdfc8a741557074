"""Greedy decoding of the per-drone makespan decoder with numpy, for one instance at a time.

The same idea as :mod:`mavswarm.assign.policies.fast`: with a handful of rows (one instance
in its symmetric copies) eager PyTorch spends a decoding step in per-operator overhead, about
forty small operators each. Here the encoder still runs in torch (one call), and the decoding
loop of :func:`mavswarm.assign.policies.makespan._decode_per_drone` (greedy, no teacher) runs on
the exported weights with numpy, row for row the same arithmetic in float32. ``tests`` check
that it returns the torch decoder's routes.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor, nn

F32 = npt.NDArray[np.float32]
I64 = npt.NDArray[np.int64]


class _Batch(Protocol):
    """What the loop reads of a :class:`~mavswarm.assign.policies.makespan.MultiBatch`."""

    @property
    def high(self) -> Tensor: ...

    @property
    def scale(self) -> Tensor: ...

    @property
    def m(self) -> int: ...


class _PerDroneNet(Protocol):
    """What the loop reads of a :class:`~mavswarm.assign.policies.makespan.MakespanNet`
    (this module does not import it: the decoder's module imports this one)."""

    per_drone: bool
    heads: int
    clip: float
    ctx: nn.Linear
    ctx_others: nn.Linear
    out: nn.Linear
    offset: nn.Linear
    key_feat: nn.Linear
    logit_feat: nn.Linear
    stop: nn.Linear

    def encode(self, mb: Any) -> dict[str, Tensor]: ...


def _np(t: torch.Tensor) -> F32:
    return np.ascontiguousarray(t.detach().cpu().numpy().astype(np.float32))


def greedy_per_drone(net: _PerDroneNet, mb: _Batch, far: float) -> tuple[I64, I64, F32]:
    """:func:`~mavswarm.assign.policies.makespan.decode` with ``greedy=True`` for a network
    of the per-drone rule, the loop in numpy (best for a few rows: one instance's copies):
    the (B, T) PoI chosen (-1: a stop or a wait), the (B, T) drones that chose (-1: the row
    was done) and the (B, M) clocks in steps of the instance. ``far`` is the decoder's
    ``FAR``, the feature value when no other drone flies."""
    if not net.per_drone:
        raise ValueError("the numpy decoder is for networks of the per-drone rule")
    with torch.inference_mode():
        enc = {k: _np(v) for k, v in net.encode(mb).items()}
    f32 = np.float32
    tok, q_mean, lk = enc["tokens"], enc["q_mean"], enc["lk"]
    kk, vv, off, dist = enc["k"], enc["v"], enc["off"], enc["dist"]
    kk_t = np.ascontiguousarray(kk.transpose(0, 1, 3, 2))  # (B, H, hd, N)
    w_ctx = _np(net.ctx.weight)
    w_cur = w_ctx[:, w_ctx.shape[1] // 2 :].T.copy()
    w_oth = _np(net.ctx_others.weight).T.copy()
    w_out = _np(net.out.weight).T.copy()
    w_key = np.concatenate([_np(net.offset.weight), _np(net.key_feat.weight)], 1)  # (D, 5)
    w_lf = _np(net.logit_feat.weight)[0]  # (3,)
    w_stop, b_stop = _np(net.stop.weight)[0], f32(net.stop.bias.detach()[0])
    clip = f32(net.clip)
    high = mb.high.numpy().astype(bool)
    low = ~high
    b, n = high.shape
    m = mb.m
    heads = net.heads
    d = lk.shape[2]
    hd = d // heads
    rows = np.arange(b)
    n_high = high.sum(1)
    n_left = np.full(b, n)
    node = np.tile(np.arange(m), (b, 1))
    clock = np.zeros((b, m), f32)
    active = np.ones((b, m), bool)
    on_low = np.zeros((b, m), bool)
    visited = np.zeros((b, n), bool)
    chosen, who = [], []
    inv_m1 = f32(1.0 / max(1, m - 1))
    # kept up to date as drones move instead of gathered every step: the drones' current
    # tokens' sum and their rows of the token-to-PoI steps
    tok_sum = tok[:, :m].sum(1)
    dist_all = dist[:, :m].copy()  # (B, M, N)
    scalars = np.empty((b, 5), f32)
    scalars[:, 4] = m / 8
    for _ in range(n + m - 1):
        done = n_left == 0
        if done.all():
            break
        drone = np.where(active, clock, np.inf).argmin(1)
        others = active.copy()
        others[rows, drone] = False
        may_low = (n_high == 0) | (others & ~on_low).any(1)
        d_low = on_low[rows, drone]
        mask_poi = visited | (high & d_low[:, None]) | (low & ~may_low[:, None])
        may_stop = others.any(1) & may_low & ~done
        att_mask = mask_poi & ~mask_poi.all(1)[:, None]
        # the query (MakespanNet.step_logits, the same terms in the same order)
        cur_node = node[rows, drone]
        cur = tok[rows, cur_node]
        oth = (tok_sum - cur) * inv_m1
        t_cur = clock[rows, drone]
        scalars[:, 0] = t_cur
        scalars[:, 1] = (clock.sum(1) - t_cur) * inv_m1
        scalars[:, 2] = n_left / n
        scalars[:, 3] = n_high / n
        q = q_mean + cur @ w_cur + np.concatenate([oth, scalars], -1) @ w_oth
        d_cur = dist_all[rows, drone]
        if m > 1:
            gone = np.zeros((b, m), bool)
            gone[rows, drone] = True
            gone |= ~active
            reach = np.where(gone[..., None], np.inf, dist_all)
            d_oth = reach.min(1)
            arrive = (reach + clock[..., None]).min(1)
            lead = arrive - (t_cur[:, None] + d_cur)
            d_oth = np.where(np.isinf(d_oth), f32(far), d_oth).astype(f32)
            lead = np.where(np.isinf(lead), f32(far), lead).astype(f32)
        else:
            d_oth = np.zeros_like(d_cur)
            lead = d_oth
        feat = np.stack([d_cur, d_oth, lead], -1)  # (B, N, 3)
        att = (q.reshape(b, heads, 1, hd) @ kk_t)[:, :, 0] / f32(math.sqrt(hd))
        att = np.where(att_mask[:, None, :], -np.inf, att)
        att = np.exp(att - att.max(-1, keepdims=True))
        att /= att.sum(-1, keepdims=True)
        g = (att[:, :, None, :] @ vv).reshape(b, d) @ w_out
        wg = g @ w_key  # (B, 5)
        extra = np.concatenate([off[rows, cur_node], feat], -1)  # (B, N, 5)
        u = ((lk @ g[:, :, None]) + (extra @ wg[:, :, None]))[..., 0] / f32(math.sqrt(d))
        logits = clip * np.tanh(u + feat @ w_lf)
        near = np.where(att_mask, f32(far), d_cur).min(1)
        ahead = np.where(att_mask, f32(-far), lead).max(1)
        stop_in = np.concatenate([g, scalars, near[:, None], ahead[:, None]], -1)
        stop = clip * np.tanh(stop_in @ w_stop + b_stop)
        allowed = np.concatenate([~mask_poi, (may_stop | done)[:, None]], 1)
        choice = np.where(allowed, np.concatenate([logits, stop[:, None]], 1), -np.inf).argmax(1)
        is_poi = (choice < n) & ~done
        is_stop = (choice == n) & ~done
        poi = np.minimum(choice, n - 1)
        clock[rows, drone] += np.where(is_poi, dist[rows, cur_node, poi], f32(0))
        new_node = np.where(is_poi, m + poi, cur_node)
        tok_sum += tok[rows, new_node] - cur
        dist_all[rows, drone] = dist[rows, new_node]
        node[rows, drone] = new_node
        visited[rows, poi] |= is_poi
        on_low[rows, drone] |= is_poi & low[rows, poi]
        active[rows, drone] &= ~is_stop
        n_high = n_high - (is_poi & high[rows, poi])
        n_left = n_left - is_poi
        chosen.append(np.where(is_poi, poi, -1))
        who.append(np.where(done, -1, drone))
    scale = mb.scale.numpy().astype(f32)
    return np.stack(chosen, 1), np.stack(who, 1), clock * scale[:, None]
