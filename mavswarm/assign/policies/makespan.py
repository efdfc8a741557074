"""A neural min-makespan decoder: all drones' tours from one model (issue 12).

Scheme ("next free drone", the parallel decoding of the min-max mTSP/VRP policies: Kool et
al., "Attention, learn to solve routing problems!" (2019); Cao et al., "DAN: decentralized
attention-based neural network for the MinMax multiple traveling salesman problem" (2021);
Park et al., "ScheduleNet" (2021)): every drone has a clock, the steps it has flown. At each
decoding step the drone with the smallest clock (ties: the lowest index) chooses its next PoI
among the unvisited ones, flies there and its clock grows by the leg; after ``N`` steps every
PoI is visited exactly once and the makespan is the largest clock. This is how
:func:`mavswarm.assign.multi._greedy_split` builds its start, with the nearest PoI replaced by
the policy's choice.

Priority: while a high PoI is unvisited, every low PoI is masked for every drone (the greedy
split's rule), so every drone's order has its high PoI before its low ones
(:func:`mavswarm.assign.problem.is_priority_respecting`) and the metrics are exactly those of
:func:`mavswarm.assign.multi.evaluate`.

Network (:class:`MakespanNet`): the encoder of the single-drone transformer (linear
embeddings, 2 transformer blocks; its weights are copied from ``transformer-mix.pt`` by
:func:`from_transformer`) reads one start token per drone and the PoI. The decoder's query is
the single-drone transformer's (graph mean, embedding of the drone's current node) plus a new
term of the mean current-node embedding of the other drones and a few scalars (the drone's
clock, the others' mean clock, the share of PoI and of high PoI left, the drone count). The
pointer keys get the single-drone offsets ``|dx|, |dy|`` and three new per-PoI features: the
drone's distance to the PoI, the nearest other drone's distance, and ``lead``, how much later
any other drone could reach it (its clock plus distance, minus the deciding drone's). The new
terms start at zero but for a fixed positive logit weight of ``lead`` (:func:`from_transformer`),
so the untrained decoder is the single-drone policy run for the earliest-free drone, nudged
towards the PoI the others cannot reach soon.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor, nn

from mavswarm.assign import multi
from mavswarm.assign.policies.base import symmetric_inputs
from mavswarm.assign.policies.fast_makespan import greedy_per_drone
from mavswarm.assign.problem import Instance, pairwise_steps

FloatArray = npt.NDArray[np.float64]

N_SCALARS = 5
N_POI_FEATURES = 3
N_STOP_FEATURES = 2  # the nearest allowed PoI's distance and the largest lead among them
STOP_BIAS = -0.3  # the untrained stop logit, before the clip: -2.9, below a typical PoI's
FAR = 4.0  # a feature's value when no other drone flies any more (normalised units)


@dataclass(frozen=True)
class MultiBatch:
    """Normalised input of several drones: (B, N, 2) PoI, (B, N) high flags, (B, M, 2)
    starts (all in the unit square of :func:`~.base.normalise`), (B,) steps per normalised
    unit and whether steps are Chebyshev (grids) or Euclidean."""

    pois: Tensor
    high: Tensor
    starts: Tensor
    scale: Tensor
    chebyshev: bool

    @property
    def size(self) -> int:
        return int(self.pois.shape[0])

    @property
    def n(self) -> int:
        return int(self.pois.shape[1])

    @property
    def m(self) -> int:
        return int(self.starts.shape[1])


def _extent(pois: FloatArray, starts: FloatArray) -> FloatArray:
    allp = np.concatenate([pois, starts], axis=1)
    ext = (allp.max(axis=1) - allp.min(axis=1)).max(axis=-1)
    return np.where(ext > 0, ext, 1.0)


def make_multi_batch(
    pois: FloatArray,
    high: npt.NDArray[np.bool_],
    starts: FloatArray,
    grid: int | None,
    step: float = 1.0,
    augment: int = 1,
) -> MultiBatch:
    """(B, N, 2) PoI, (B, N) flags and (B, M, 2) starts normalised; with ``augment = A`` every
    instance in its first ``A`` symmetric copies, instance-major (row ``b * A + a``)."""
    pois = np.asarray(pois, float)
    starts = np.asarray(starts, float)
    b, n, m = pois.shape[0], pois.shape[1], starts.shape[1]
    scale = _extent(pois, starts) / (1.0 if grid is not None else step)
    pts = np.concatenate([pois, starts], axis=1)
    copies = [symmetric_inputs(pts, starts[:, 0], a)[0] for a in range(augment)]
    allp = np.stack(copies, axis=1).reshape(b * augment, n + m, 2)
    return MultiBatch(
        torch.as_tensor(allp[:, :n], dtype=torch.float32),
        torch.as_tensor(np.repeat(np.asarray(high, bool), augment, axis=0)),
        torch.as_tensor(allp[:, n:], dtype=torch.float32),
        torch.as_tensor(np.repeat(scale, augment), dtype=torch.float32),
        grid is not None,
    )


class MakespanNet(nn.Module):
    """Encoder of :class:`~.networks.Transformer` over drone starts and PoI; a decoder for
    the earliest-free drone (see the module docstring)."""

    name: ClassVar[str] = "makespan-transformer"
    clip: float = 10.0

    def __init__(
        self,
        hidden: int = 128,
        blocks: int = 2,
        heads: int = 8,
        ff: int = 256,
        per_drone: bool = False,
    ) -> None:
        super().__init__()
        self.config: dict[str, Any] = {"hidden": hidden, "blocks": blocks, "heads": heads, "ff": ff}
        if per_drone:  # absent from the checkpoints of the global rule, which load as before
            self.config["per_drone"] = True
        self.per_drone = per_drone
        self.hidden, self.heads = hidden, heads
        self.embed = nn.Linear(3, hidden)
        self.embed_start = nn.Linear(2, hidden)
        layer = nn.TransformerEncoderLayer(
            hidden, heads, ff, dropout=0.0, batch_first=True, norm_first=False
        )
        self.encoder = nn.TransformerEncoder(layer, blocks, enable_nested_tensor=False)
        self.ctx = nn.Linear(2 * hidden, hidden, bias=False)
        self.kvl = nn.Linear(hidden, 3 * hidden, bias=False)
        self.out = nn.Linear(hidden, hidden, bias=False)
        self.offset = nn.Linear(2, hidden, bias=False)
        # the several-drone terms (new; see from_transformer for their start)
        self.ctx_others = nn.Linear(hidden + N_SCALARS, hidden, bias=False)
        self.key_feat = nn.Linear(N_POI_FEATURES, hidden, bias=False)
        self.logit_feat = nn.Linear(N_POI_FEATURES, 1, bias=False)
        for lin in (self.ctx_others, self.key_feat, self.logit_feat):
            nn.init.zeros_(lin.weight)
        if per_drone:  # the stop choice of the per-drone rule (see decode)
            self.stop = nn.Linear(hidden + N_SCALARS + N_STOP_FEATURES, 1)
            nn.init.zeros_(self.stop.weight)
            nn.init.constant_(self.stop.bias, STOP_BIAS)

    def n_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def encode(self, mb: MultiBatch) -> dict[str, Tensor]:
        """Token embeddings and everything the steps reuse: the glimpse keys/values, the
        pointer keys, the query's graph-mean term and, for every token (drone start or PoI),
        its offsets ``|dx|, |dy|`` and steps to every PoI (in normalised units)."""
        feats = torch.cat([mb.pois, mb.high.to(mb.pois.dtype)[..., None]], dim=-1)
        seq = torch.cat([self.embed_start(mb.starts), self.embed(feats)], dim=1)
        h = self.encoder(seq)
        m = mb.m
        nodes = h[:, m:]
        k, v, lk = self.kvl(nodes).chunk(3, dim=-1)
        b, n, d = nodes.shape
        hd = d // self.heads
        d_ctx = self.ctx.weight.shape[1] // 2
        pts = torch.cat([mb.starts, mb.pois], dim=1)  # token order
        off = (pts[:, :, None, :] - mb.pois[:, None, :, :]).abs()  # (B, M + N, N, 2)
        dist = off.max(-1).values if mb.chebyshev else torch.sqrt((off * off).sum(-1))
        return {
            "tokens": h,  # (B, M + N, D): drone starts first
            "q_mean": h.mean(1) @ self.ctx.weight[:, :d_ctx].T,
            "k": k.reshape(b, n, self.heads, hd).transpose(1, 2),
            "v": v.reshape(b, n, self.heads, hd).transpose(1, 2),
            "lk": lk,
            "off": off,
            "dist": dist,
        }

    def step_logits(
        self,
        enc: dict[str, Tensor],
        drone: Tensor,
        node: Tensor,
        clock: Tensor,
        mask: Tensor,
        left: tuple[float | Tensor, Tensor],
        active: Tensor | None = None,
    ) -> Tensor:
        """(B, N) logits of the PoI for drone ``drone`` (B,), given every drone's current
        token ``node`` (B, M) and ``clock`` (B, M) (normalised units), the mask (never all
        True in a row) and the share of PoI and of high PoI (B,) left. With the per-drone
        rule, ``active`` (B, M) says which drones still fly (the others reach nothing any
        more) and a last column, the stop logit, is appended: (B, N + 1)."""
        tokens = enc["tokens"]
        b, _, d = enc["lk"].shape
        m = node.shape[1]
        rows = enc["rows"]
        cur_node = node[rows, drone]
        cur = tokens[rows, cur_node]
        others = (tokens[rows[:, None], node].sum(1) - cur) / max(1, m - 1)
        t_cur = clock[rows, drone]
        t_oth = (clock.sum(1) - t_cur) / max(1, m - 1)
        share = left[0] if isinstance(left[0], Tensor) else torch.full_like(t_cur, left[0])
        scalars = torch.stack(
            [t_cur, t_oth, share, left[1], torch.full_like(t_cur, m / 8)],
            dim=-1,
        )
        w_cur = self.ctx.weight[:, self.ctx.weight.shape[1] // 2 :]
        q = enc["q_mean"] + cur @ w_cur.T + self.ctx_others(torch.cat([others, scalars], -1))
        # per-PoI features from the token-to-PoI tables
        dist = enc["dist"][rows[:, None], node]  # (B, M, N)
        d_cur = dist[rows, drone]
        if m > 1:
            gone = torch.nn.functional.one_hot(drone, m).bool()
            if active is not None:
                gone = gone | ~active
            d_oth = dist.masked_fill(gone[..., None], math.inf).amin(1)
            arrive = (dist + clock[..., None]).masked_fill(gone[..., None], math.inf).amin(1)
            lead = arrive - (t_cur[:, None] + d_cur)
            if active is not None:  # no other drone flies: no finite feature, a far one
                d_oth = torch.where(torch.isinf(d_oth), FAR, d_oth)
                lead = torch.where(torch.isinf(lead), FAR, lead)
        else:
            d_oth = torch.zeros_like(d_cur)
            lead = d_oth
        feat = torch.stack([d_cur, d_oth, lead], dim=-1)  # (B, N, 3)
        off = enc["off"][rows, cur_node]  # (B, N, 2)
        hd = d // self.heads
        att = (q.reshape(b, self.heads, 1, hd) @ enc["k"].transpose(-1, -2)) / math.sqrt(hd)
        att = att.masked_fill(mask[:, None, None, :], float("-inf"))
        g = self.out((torch.softmax(att, dim=-1) @ enc["v"]).reshape(b, d))
        # g . (lk + offset(off) + key_feat(feat)), the linear key terms folded into g
        wg = g @ torch.cat([self.offset.weight, self.key_feat.weight], dim=1)  # (B, 5)
        extra = torch.cat([off, feat], dim=-1)  # (B, N, 5)
        u = (torch.einsum("bd,bnd->bn", g, enc["lk"]) + (extra @ wg[:, :, None]).squeeze(-1)) / (
            math.sqrt(d)
        )
        logits = self.clip * torch.tanh(u + (feat @ self.logit_feat.weight.T).squeeze(-1))
        if not self.per_drone:
            return logits
        # the stop choice: from the glimpse, the scalars, how near the nearest allowed PoI is
        # and how far ahead of every other drone this one is on some allowed PoI
        near = d_cur.masked_fill(mask, FAR).amin(1)
        ahead = lead.masked_fill(mask, -FAR).amax(1)
        stop_in = torch.cat([g, scalars, near[:, None], ahead[:, None]], dim=-1)
        stop = self.clip * torch.tanh(self.stop(stop_in))
        return torch.cat([logits, stop], dim=-1)


def _repeat(enc: dict[str, Tensor], k: int) -> dict[str, Tensor]:
    return {key: v.repeat_interleave(k, 0) for key, v in enc.items()}


@dataclass(frozen=True)
class MultiDecoded:
    pois: Tensor  # (B', N) PoI chosen at each step
    drones: Tensor  # (B', N) the drone that chose it
    logp: Tensor  # (B',) sum of log-probabilities (0 for greedy decoding without autograd)
    clock: Tensor  # (B', M) each drone's steps flown (in steps of the instance)

    @property
    def makespan(self) -> Tensor:
        return self.clock.max(dim=1).values

    @property
    def total(self) -> Tensor:
        return self.clock.sum(dim=1)


def decode(
    net: MakespanNet,
    mb: MultiBatch,
    *,
    greedy: bool,
    samples: int = 1,
    generator: torch.Generator | None = None,
    teacher: Tensor | None = None,
) -> MultiDecoded:
    """Next-free-drone decoding; with ``samples = K`` row ``b * K + k`` is sample k of b.

    A network of the per-drone rule decodes by :func:`_decode_per_drone`, where ``teacher``
    (see :func:`teacher_tensor`) forces its choices."""
    enc = net.encode(mb)
    high, scale = mb.high, mb.scale
    if samples > 1:
        enc = _repeat(enc, samples)
        high, scale = high.repeat_interleave(samples, 0), scale.repeat_interleave(samples, 0)
    if net.per_drone:
        return _decode_per_drone(net, enc, high, scale, mb.m, greedy, generator, teacher)
    if teacher is not None:
        raise ValueError("only a network of the per-drone rule can be forced (teacher)")
    b, n = high.shape
    m = mb.m
    rows = torch.arange(b)
    enc["rows"] = rows
    grad = torch.is_grad_enabled()
    low = ~high
    n_high = high.sum(1)
    node = torch.arange(m).repeat(b, 1)  # token index of each drone's current node
    clock = torch.zeros(b, m)
    visited = torch.zeros(b, n, dtype=torch.bool)
    logp = torch.zeros(b)
    chosen, who = [], []
    for s in range(n):
        drone = clock.argmin(dim=1)  # the first minimum: ties by index
        mask = visited | (low & (n_high > 0)[:, None])
        left = ((n - s) / n, n_high.to(clock.dtype) / n)
        logits = net.step_logits(enc, drone, node, clock, mask, left)
        logits = logits.masked_fill(mask, float("-inf"))
        if greedy and not grad:  # no log-probabilities needed
            choice = logits.argmax(dim=-1)
        else:
            lp = torch.log_softmax(logits, dim=-1)
            if greedy:
                choice = lp.argmax(dim=-1)
            else:
                choice = torch.multinomial(lp.exp(), 1, generator=generator).squeeze(1)
            logp = logp + lp.gather(1, choice[:, None]).squeeze(1)
        cur_node = node[rows, drone]
        leg = enc["dist"][rows, cur_node, choice].detach()
        if grad:  # the state is no input of the gradient: updated on fresh tensors
            clock, node, visited = clock.clone(), node.clone(), visited.clone()
        clock[rows, drone] += leg
        node[rows, drone] = m + choice
        visited[rows, choice] = True
        n_high = n_high - high[rows, choice].long()
        chosen.append(choice)
        who.append(drone)
    return MultiDecoded(torch.stack(chosen, 1), torch.stack(who, 1), logp, clock * scale[:, None])


def _decode_per_drone(
    net: MakespanNet,
    enc: dict[str, Tensor],
    high: Tensor,
    scale: Tensor,
    m: int,
    greedy: bool,
    generator: torch.Generator | None,
    teacher: Tensor | None,
) -> MultiDecoded:
    """Next-free-drone decoding under the per-drone priority rule, with a stop choice.

    The rule of :func:`mavswarm.assign.problem.is_priority_respecting`, drone by drone: a
    drone that has taken a low PoI takes no high one after it, and a drone takes a low PoI
    (or stops) while high PoI are left only when another flying drone can still take high
    ones. So a drone may skip the high PoI that others reach first, as the min-max local
    search's routes do (on 8 drones and 50 PoI, 1-5 of its drones fly no high PoI at all),
    where the global rule of :func:`decode` sends every drone to a high PoI first.

    **Stop** (the last column of the logits): the deciding drone ends its tour; allowed when
    another drone still flies and, while high PoI are left, one of the others can take them.
    A drone with nothing allowed (it has taken a low PoI and only high ones are left) can
    always stop, so no row is ever stuck; the last flying drone never stops with PoI left.
    A decoding takes ``N`` PoI choices and at most ``M - 1`` stops; a row that is done waits
    (its entries are -1, its log-probability unchanged).

    ``teacher`` (B', M, L) forces every choice: the deciding drone (the earliest-free one,
    as always) takes the next PoI of its row, or stops when its row is used up (-1); the
    log-probability is then that of the teacher's routes, the imitation loss's input.
    """
    b, n = high.shape
    stop_col = n
    rows = torch.arange(b)
    enc["rows"] = rows
    grad = torch.is_grad_enabled()
    low = ~high
    n_high = high.sum(1)
    n_left = torch.full((b,), n)
    node = torch.arange(m).repeat(b, 1)
    clock = torch.zeros(b, m)
    active = torch.ones(b, m, dtype=torch.bool)
    on_low = torch.zeros(b, m, dtype=torch.bool)
    visited = torch.zeros(b, n, dtype=torch.bool)
    ptr = torch.zeros(b, m, dtype=torch.long)
    logp = torch.zeros(b)
    chosen, who = [], []
    if teacher is not None and teacher.shape[:2] != (b, m):
        raise ValueError(f"teacher is {tuple(teacher.shape)}, the decoding ({b}, {m}, L)")
    for _ in range(n + m - 1):
        done = n_left == 0
        if bool(done.all()):
            break
        drone = clock.masked_fill(~active, math.inf).argmin(dim=1)
        others = active.clone()
        others[rows, drone] = False
        may_low = (n_high == 0) | (others & ~on_low).any(1)
        d_low = on_low[rows, drone]
        mask_poi = visited | (high & d_low[:, None]) | (low & ~may_low[:, None])
        may_stop = others.any(1) & may_low & ~done
        mask = torch.cat([mask_poi, ~may_stop[:, None]], dim=1)
        nothing = mask_poi.all(1)  # the glimpse needs some key: all of them then
        att_mask = mask_poi & ~nothing[:, None]
        left = (n_left.to(clock.dtype) / n, n_high.to(clock.dtype) / n)
        logits = net.step_logits(enc, drone, node, clock, att_mask, left, active)
        # a done row gets one finite logit so that its softmax stays finite (and unused)
        mask = mask & ~(done[:, None] & (torch.arange(n + 1) == stop_col))
        logits = logits.masked_fill(mask, float("-inf"))
        lp_all: Tensor | None = None
        if teacher is not None:
            nxt = teacher[rows, drone, ptr[rows, drone].clamp(max=teacher.shape[2] - 1)]
            over = ptr[rows, drone] >= teacher.shape[2]
            choice = torch.where((nxt >= 0) & ~over, nxt, stop_col)
            bad = ~done & mask.gather(1, choice[:, None]).squeeze(1)
            if bool(bad.any()):
                r = int(bad.nonzero()[0, 0])
                raise ValueError(
                    f"teacher row {r}: drone {int(drone[r])}'s choice {int(choice[r])} "
                    "breaks the per-drone rule (or leaves a PoI out)"
                )
        elif greedy and not grad:
            choice = logits.argmax(dim=-1)
        else:
            lp_all = torch.log_softmax(logits, dim=-1)
            if greedy:
                choice = lp_all.argmax(dim=-1)
            else:
                choice = torch.multinomial(lp_all.exp(), 1, generator=generator).squeeze(1)
        if grad or not greedy or teacher is not None:
            if lp_all is None:
                lp_all = torch.log_softmax(logits, dim=-1)
            lp = lp_all.gather(1, choice[:, None]).squeeze(1)
            logp = logp + torch.where(done, torch.zeros_like(lp), lp)
        is_poi = (choice < stop_col) & ~done
        is_stop = (choice == stop_col) & ~done
        poi = choice.clamp(max=n - 1)
        cur_node = node[rows, drone]
        leg = enc["dist"][rows, cur_node, poi].detach() * is_poi
        if grad:  # the state is no input of the gradient: updated on fresh tensors
            clock, node, visited = clock.clone(), node.clone(), visited.clone()
            active, on_low = active.clone(), on_low.clone()
        clock[rows, drone] += leg
        node[rows, drone] = torch.where(is_poi, m + poi, cur_node)
        visited[rows, poi] |= is_poi
        on_low[rows, drone] |= is_poi & low[rows, poi]
        active[rows, drone] &= ~is_stop
        n_high = n_high - (is_poi & high[rows, poi]).long()
        n_left = n_left - is_poi.long()
        ptr[rows, drone] += (~done).long()
        chosen.append(torch.where(is_poi, poi, -1))
        who.append(torch.where(done, -1, drone))
    if bool((n_left > 0).any()):
        raise ValueError("a teacher left PoI out")  # the rule itself always finishes
    return MultiDecoded(torch.stack(chosen, 1), torch.stack(who, 1), logp, clock * scale[:, None])


def teacher_tensor(routes: Sequence[Sequence[Sequence[int]]], n: int) -> Tensor:
    """(B, M, N + 1) of per-row, per-drone PoI orders, padded with -1 (the stop)."""
    b, m = len(routes), len(routes[0])
    out = torch.full((b, m, n + 1), -1, dtype=torch.long)
    for i, per_drone in enumerate(routes):
        if len(per_drone) != m:
            raise ValueError(f"teacher row {i} has {len(per_drone)} drones, not {m}")
        for d, r in enumerate(per_drone):
            if any(not 0 <= j < n for j in r):
                raise ValueError(f"teacher row {i}, drone {d}: a PoI index outside 0..{n - 1}")
            if r:
                out[i, d, : len(r)] = torch.as_tensor(list(r), dtype=torch.long)
    return out


def fast_greedy(net: MakespanNet, mb: MultiBatch) -> MultiDecoded:
    """:func:`decode` with ``greedy=True`` for a network of the per-drone rule, its loop in
    numpy (:mod:`~mavswarm.assign.policies.fast_makespan`: the same routes, for a few rows
    in less than half the time); the log-probabilities are 0."""
    pois, drones, clock = greedy_per_drone(net, mb, FAR)
    return MultiDecoded(
        torch.as_tensor(pois),
        torch.as_tensor(drones),
        torch.zeros(len(pois)),
        torch.as_tensor(clock),
    )


def split_orders(dec: MultiDecoded, row: int, m: int) -> list[list[int]]:
    """Row ``row`` of a decoding as per-drone orders (stops and waits, -1, skipped)."""
    orders: list[list[int]] = [[] for _ in range(m)]
    for j, d in zip(dec.pois[row].tolist(), dec.drones[row].tolist(), strict=True):
        if j >= 0:
            orders[d].append(int(j))
    return orders


# ---------------------------------------------------------------------------------------------
# checkpoint


LEAD_PRIOR = 5.0


def from_transformer(
    path: str | Path, lead_prior: float = LEAD_PRIOR, per_drone: bool = False
) -> MakespanNet:
    """A decoder whose encoder, glimpse and pointer are those of a single-drone transformer
    checkpoint (``transformer-mix.pt``; it must have the offset term); the new terms are zero
    but the direct logit weight of the ``lead`` feature, ``lead_prior`` (prefer the PoI this
    drone reaches well before any other; 5 made the untrained decoder's greedy makespans
    10-36 % above the min-max local search on 50 PoI, 2-8 drones, against 23-64 % at 0).
    ``per_drone``: the decoder of the per-drone rule, its stop head new too."""
    data = torch.load(Path(path), map_location="cpu", weights_only=True)
    if data["name"] != "transformer" or not data["config"].get("offsets"):
        raise ValueError(f"{path} is not a transformer checkpoint with offsets")
    cfg = data["config"]
    net = MakespanNet(cfg["hidden"], cfg["blocks"], cfg["heads"], cfg["ff"], per_drone)
    missing, unexpected = net.load_state_dict(data["state_dict"], strict=False)
    new = {"ctx_others.weight", "key_feat.weight", "logit_feat.weight"}
    if per_drone:
        new |= {"stop.weight", "stop.bias"}
    if unexpected or set(missing) != new:
        raise ValueError(f"unexpected weights: missing {missing}, unexpected {unexpected}")
    with torch.no_grad():
        net.logit_feat.weight[0, 2] = lead_prior
    return net


def save_makespan(net: MakespanNet, path: str | Path) -> None:
    """The format of :func:`~.checkpoint.save_weights`: name, config, weights."""
    torch.save(
        {
            "name": net.name,
            "config": net.config,
            "state_dict": {k: v.detach().clone() for k, v in net.state_dict().items()},
        },
        Path(path),
    )


def load_makespan(path: str | Path | None = None) -> MakespanNet:
    """The decoder in a checkpoint (default: the packaged ``makespan-transformer.pt``)."""
    if path is None:
        path = Path(__file__).resolve().parents[1] / "checkpoints" / f"{MakespanNet.name}.pt"
    data = torch.load(Path(path), map_location="cpu", weights_only=True)
    if data["name"] != MakespanNet.name:
        raise ValueError(f"{path} holds a {data['name']!r} network, not {MakespanNet.name!r}")
    net = MakespanNet(**data["config"])
    net.load_state_dict(data["state_dict"])
    net.eval()
    return net


# ---------------------------------------------------------------------------------------------
# the solver side: multi.Assignment


def neural_makespan(
    inst: Instance,
    net: MakespanNet,
    *,
    samples: int = 0,
    augment: int = 1,
    polish: str = "none",
    seed: int = 0,
    max_rounds: int = 200,
) -> multi.Assignment:
    """All drones' orders from ``net``: greedy (``samples = 0``) or the best of ``samples``
    sampled decodings, each over ``augment`` symmetric copies (greedy with ``augment = 8``:
    the best of the 8 greedy decodings; a decoder of the per-drone rule decodes greedily with
    :mod:`~mavswarm.assign.policies.fast_makespan`, the same routes in less than half the
    time). ``polish``: ``"none"``; ``"2opt"`` re-orders each
    drone's PoI by class-respecting 2-opt/or-opt (the split is the network's); ``"search"``
    starts :func:`mavswarm.assign.multi._search` (relocate/swap between drones, then 2-opt/
    or-opt) from the network's split."""
    if polish not in ("none", "2opt", "search"):
        raise ValueError(f"polish must be 'none', '2opt' or 'search', got {polish!r}")
    mb = make_multi_batch(
        inst.pois_xy[None], inst.high[None], inst.starts_xy[None], inst.grid, inst.step, augment
    )
    gen = torch.Generator().manual_seed(seed)
    if samples <= 0 and net.per_drone:  # one instance's copies: the numpy loop, same routes
        dec = fast_greedy(net, mb)
    else:
        with torch.no_grad():
            dec = decode(net, mb, greedy=samples <= 0, samples=max(1, samples), generator=gen)
    score = dec.makespan + 1e-6 * dec.total
    best = int(torch.argmin(score))
    routes = split_orders(dec, best, inst.n_agents)
    if polish != "none":
        dm = pairwise_steps(np.vstack([inst.starts_xy, inst.pois_xy]), inst.grid, inst.step)
        if polish == "2opt":
            routes = [multi._opt_route(r, d, inst, dm)[0] if r else r for d, r in enumerate(routes)]
        else:
            routes = multi._search(inst, dm, routes, max_rounds)
    return multi.evaluate(inst, routes)


def instances_batch(insts: Sequence[Instance], augment: int = 1) -> MultiBatch:
    """One :class:`MultiBatch` of instances that share drone and PoI counts and metric (the
    first instance's grid and step), each in ``augment`` symmetric copies."""
    return make_multi_batch(
        np.stack([i.pois_xy for i in insts]),
        np.stack([i.high for i in insts]),
        np.stack([i.starts_xy for i in insts]),
        insts[0].grid,
        insts[0].step,
        augment,
    )


def neural_makespan_batch(
    insts: Sequence[Instance], net: MakespanNet, *, augment: int = 1
) -> list[multi.Assignment]:
    """Greedy decodings of instances that share drone and PoI counts and metric, as one batch
    (with ``augment``: the best of each instance's symmetric copies)."""
    if len({(i.n_agents, i.n_pois, i.grid, i.step) for i in insts}) != 1:
        raise ValueError("a batch needs one drone count, PoI count, grid and step")
    with torch.no_grad():
        dec = decode(net, instances_batch(insts, augment), greedy=True)
    score = (dec.makespan + 1e-6 * dec.total).reshape(len(insts), augment)
    best = score.argmin(dim=1) + torch.arange(len(insts)) * augment
    return [
        multi.evaluate(inst, split_orders(dec, int(r), inst.n_agents))
        for inst, r in zip(insts, best.tolist(), strict=True)
    ]
