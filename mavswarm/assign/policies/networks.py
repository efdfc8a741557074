"""The four policy networks of the paper's Table I, behind :class:`~.base.Policy`.

Every network reads the drone start (x, y) and the PoI (x, y, priority) and scores the PoI at
each decoding step; masking and the decoding strategy live in :mod:`.base`.

* ``seq2seq`` (Sutskever et al. 2014): a 2-layer LSTM encoder reads the start and the PoI
  embeddings; a 2-layer LSTM decoder, started from the encoder's final state with a learnable
  input vector ``<LW>``, is fed the embedding of the PoI it chose last. Without attention the
  decoder output is compared with each PoI's input embedding (an inner product with a small
  MLP embedding of the PoI plus a learned linear term in the offsets ``|dx|, |dy|`` from the
  drone's current position to the PoI), so the network is not tied to one PoI count and can
  prefer near PoI.
* ``seq2seq-attn`` (Bahdanau et al. 2015): the same with additive attention over the encoder
  states; the context vector is an extra decoder input and enters the score.
* ``pointer`` (Vinyals et al. 2015, with Bello et al.'s glimpse): LSTM encoder and decoder; the
  decoder state attends to the encoder states of the unvisited PoI (glimpse), then points at
  one of them with an additive score of the encoder state, the glimpse, the decoder output and
  the offsets ``|dx|, |dy|`` from the current position to the PoI.
* ``transformer`` (Vaswani et al. 2017 / Kool et al. 2019): linear embeddings and 2 transformer
  encoder blocks over the start token and the PoI; a pointer decoder whose query is built from
  the mean embedding and the embedding of the last position (multi-head glimpse, then a
  single-head pointer with tanh clipping); optionally (``offsets``, on in the shipped
  checkpoint) the pointer keys get the same learned offset term as the LSTM networks.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from mavswarm.assign.policies.base import (
    Batch,
    ForcedSteps,
    Policy,
    TensorDict,
    poi_offsets,
)


def _visit(mask: Tensor, last: Tensor) -> Tensor:
    """The visited mask after choosing ``last`` (-1: nothing chosen yet)."""
    ok = last >= 0
    if not bool(ok.any()):
        return mask
    mask = mask.clone()
    mask[torch.arange(mask.shape[0])[ok], last[ok]] = True
    return mask


def _masked_softmax(scores: Tensor, mask: Tensor) -> Tensor:
    """Softmax over the last axis ignoring masked entries (all entries when all are masked)."""
    full = mask.all(dim=-1, keepdim=True)
    return torch.softmax(scores.masked_fill(mask & ~full, float("-inf")), dim=-1)


def _gather_rows(x: Tensor, idx: Tensor) -> Tensor:
    """x: (B, N, D), idx: (B,) -> (B, D)."""
    return x[torch.arange(x.shape[0]), idx]


def _lstm_init_state(enc: TensorDict) -> TensorDict:
    """Decoder state of the LSTM policies: the encoder's final (h, c), nothing visited."""
    return {
        "h": enc["h0"],
        "c": enc["c0"],
        "mask": torch.zeros(enc["emb"].shape[:2], dtype=torch.bool),
    }


def _decoder_input(
    emb: Tensor, state: TensorDict, last: Tensor, start: Tensor
) -> tuple[Tensor, Tensor]:
    """The LSTM decoder's input (the last PoI's embedding, or the learnable start vector before
    the first step) and the visited mask including ``last``."""
    x = torch.where(
        (last >= 0)[:, None], _gather_rows(emb, last.clamp(min=0)), start.expand(emb.shape[0], -1)
    )
    return x, _visit(state["mask"], last)


class _LSTMStack(nn.Module):
    """Stacked LSTM cells stepped one input at a time; state (B, L, H)."""

    def __init__(self, d_in: int, hidden: int, layers: int) -> None:
        super().__init__()
        self.cells = nn.ModuleList(
            [nn.LSTMCell(d_in if i == 0 else hidden, hidden) for i in range(layers)]
        )

    def forward(self, x: Tensor, h: Tensor, c: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        hs, cs = [], []
        inp = x
        for i, cell in enumerate(self.cells):
            hi, ci = cell(inp, (h[:, i], c[:, i]))
            hs.append(hi)
            cs.append(ci)
            inp = hi
        return inp, torch.stack(hs, 1), torch.stack(cs, 1)


class _Seq2SeqBase(Policy):
    attention: ClassVar[bool] = False

    def __init__(self, hidden: int = 128, layers: int = 2, **extra: Any) -> None:
        super().__init__(hidden=hidden, layers=layers, **extra)
        self.hidden = hidden
        # a small MLP: the PoI score is an inner product with this embedding, and a linear
        # embedding would make every score linear in the PoI position
        self.embed = nn.Sequential(nn.Linear(3, hidden), nn.ReLU(), nn.Linear(hidden, hidden))
        self.embed_start = nn.Linear(2, hidden)
        self.encoder = nn.LSTM(hidden, hidden, num_layers=layers, batch_first=True)
        d_in = hidden * (2 if self.attention else 1)
        self.decoder = _LSTMStack(d_in, hidden, layers)
        self.lw = nn.Parameter(torch.randn(hidden) * 0.1)  # the learnable start input <LW>
        self.out = nn.Linear(d_in, hidden, bias=False)
        self.offset = nn.Linear(2, hidden, bias=False)  # |dx|, |dy| to each PoI
        if self.attention:
            self.att_enc = nn.Linear(hidden, hidden, bias=False)
            self.att_dec = nn.Linear(hidden, hidden)
            self.att_v = nn.Linear(hidden, 1, bias=False)

    def encode(self, batch: Batch) -> TensorDict:
        emb = self.embed(batch.features())
        seq = torch.cat([self.embed_start(batch.start)[:, None], emb], dim=1)
        out, (h, c) = self.encoder(seq)
        enc = {
            "emb": emb,
            "h0": h.transpose(0, 1).contiguous(),
            "c0": c.transpose(0, 1).contiguous(),
            "xy": batch.pois,
            "start_xy": batch.start,
        }
        if self.attention:
            enc["states"] = out[:, 1:]
            enc["keys"] = self.att_enc(out[:, 1:])
        return enc

    def init_state(self, enc: TensorDict) -> TensorDict:
        return _lstm_init_state(enc)

    def step(self, enc: TensorDict, state: TensorDict, last: Tensor) -> tuple[Tensor, TensorDict]:
        emb = enc["emb"]
        x, mask = _decoder_input(emb, state, last, self.lw)
        if self.attention:
            # additive attention over the encoder states of the PoI not yet visited
            q = self.att_dec(state["h"][:, -1])
            a = self.att_v(torch.tanh(enc["keys"] + q[:, None])).squeeze(-1)
            ctx = (_masked_softmax(a, mask)[..., None] * enc["states"]).sum(1)
            x = torch.cat([x, ctx], dim=-1)
        top, h, c = self.decoder(x, state["h"], state["c"])
        feat = torch.cat([top, ctx], dim=-1) if self.attention else top
        q = self.out(feat)
        cand = emb + self.offset(poi_offsets(enc, last))
        logits = torch.einsum("bd,bnd->bn", q, cand) / math.sqrt(self.hidden)
        return self.clip * torch.tanh(logits), {"h": h, "c": c, "mask": mask}


class Seq2Seq(_Seq2SeqBase):
    name: ClassVar[str] = "seq2seq"


class Seq2SeqAttn(_Seq2SeqBase):
    name: ClassVar[str] = "seq2seq-attn"
    attention: ClassVar[bool] = True


class PointerNet(Policy):
    name: ClassVar[str] = "pointer"
    forced_at_once: ClassVar[bool] = True

    def __init__(self, hidden: int = 128, layers: int = 1, **extra: Any) -> None:
        super().__init__(hidden=hidden, layers=layers, **extra)
        self.embed = nn.Linear(3, hidden)
        self.embed_start = nn.Linear(2, hidden)
        self.encoder = nn.LSTM(hidden, hidden, num_layers=layers, batch_first=True)
        self.decoder = _LSTMStack(hidden, hidden, layers)
        self.lw = nn.Parameter(torch.randn(hidden) * 0.1)
        self.g_ref = nn.Linear(hidden, hidden, bias=False)
        self.g_q = nn.Linear(hidden, hidden)
        self.g_v = nn.Linear(hidden, 1, bias=False)
        self.p_ref = nn.Linear(hidden, hidden, bias=False)
        self.p_q = nn.Linear(2 * hidden, hidden)  # query: [glimpse, decoder output]
        self.p_v = nn.Linear(hidden, 1, bias=False)
        self.p_off = nn.Linear(2, hidden, bias=False)  # |dx|, |dy| to each PoI

    def encode(self, batch: Batch) -> TensorDict:
        emb = self.embed(batch.features())
        seq = torch.cat([self.embed_start(batch.start)[:, None], emb], dim=1)
        out, (h, c) = self.encoder(seq)
        states = out[:, 1:]
        return {
            "emb": emb,
            "states": states,
            "gk": self.g_ref(states),
            "pk": self.p_ref(states),
            "h0": h.transpose(0, 1).contiguous(),
            "c0": c.transpose(0, 1).contiguous(),
            "xy": batch.pois,
            "start_xy": batch.start,
        }

    def init_state(self, enc: TensorDict) -> TensorDict:
        return _lstm_init_state(enc)

    def step(self, enc: TensorDict, state: TensorDict, last: Tensor) -> tuple[Tensor, TensorDict]:
        emb = enc["emb"]
        x, mask = _decoder_input(emb, state, last, self.lw)
        top, h, c = self.decoder(x, state["h"], state["c"])
        # the glimpse looks at the PoI not yet visited; the decoder masks the pointer logits
        a = self.g_v(torch.tanh(enc["gk"] + self.g_q(top)[:, None])).squeeze(-1)
        g = (_masked_softmax(a, mask)[..., None] * enc["states"]).sum(1)
        u = self.p_v(
            torch.tanh(
                enc["pk"]
                + self.p_q(torch.cat([g, top], -1))[:, None]
                + self.p_off(poi_offsets(enc, last))
            )
        ).squeeze(-1)
        return self.clip * torch.tanh(u), {"h": h, "c": c, "mask": mask}

    def forced_step_logits(self, enc: TensorDict, forced: ForcedSteps) -> Tensor:
        """:meth:`step` at every step of the forced orders: the decoder LSTM still steps
        (its inputs are the known previous choices), the glimpse and the pointer run over
        all steps at once."""
        emb = enc["emb"]
        b, n, hid = emb.shape
        rows = torch.arange(b)[:, None]
        x = torch.cat([self.lw.expand(b, 1, hid), emb[rows, forced.orders[:, :-1]]], dim=1)
        h, c = enc["h0"], enc["c0"]
        tops = []
        for t in range(n):
            top, h, c = self.decoder(x[:, t], h, c)
            tops.append(top)
        top = torch.stack(tops, dim=1)  # (B, steps, H)
        a = self.g_v(torch.tanh(enc["gk"][:, None] + self.g_q(top)[:, :, None])).squeeze(-1)
        g = _masked_softmax(a, forced.visited) @ enc["states"]  # (B, steps, H)
        u = self.p_v(
            torch.tanh(
                enc["pk"][:, None]
                + self.p_q(torch.cat([g, top], -1))[:, :, None]
                + self.p_off(forced.offsets)
            )
        ).squeeze(-1)
        return self.clip * torch.tanh(u)


class Transformer(Policy):
    name: ClassVar[str] = "transformer"
    forced_at_once: ClassVar[bool] = True

    def __init__(
        self,
        hidden: int = 128,
        blocks: int = 2,
        heads: int = 8,
        ff: int = 256,
        offsets: bool = False,
        **extra: Any,
    ) -> None:
        super().__init__(hidden=hidden, blocks=blocks, heads=heads, ff=ff, offsets=offsets, **extra)
        self.offsets = offsets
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
        if offsets:
            self.offset = nn.Linear(2, hidden, bias=False)  # |dx|, |dy| to each PoI

    def encode(self, batch: Batch) -> TensorDict:
        seq = torch.cat(
            [self.embed_start(batch.start)[:, None], self.embed(batch.features())], dim=1
        )
        h = self.encoder(seq)
        nodes = h[:, 1:]
        k, v, lk = self.kvl(nodes).chunk(3, dim=-1)
        b, n, d = nodes.shape
        hd = d // self.heads
        return {
            "nodes": nodes,
            "start": h[:, 0],
            "mean": h.mean(1),
            "k": k.reshape(b, n, self.heads, hd).transpose(1, 2),
            "v": v.reshape(b, n, self.heads, hd).transpose(1, 2),
            "lk": lk,
            "xy": batch.pois,
            "start_xy": batch.start,
        }

    def init_state(self, enc: TensorDict) -> TensorDict:
        return {"mask": torch.zeros(enc["lk"].shape[:2], dtype=torch.bool)}

    def step(self, enc: TensorDict, state: TensorDict, last: Tensor) -> tuple[Tensor, TensorDict]:
        nodes = enc["nodes"]
        b, _n, d = nodes.shape
        prev = torch.where(
            (last >= 0)[:, None], _gather_rows(nodes, last.clamp(min=0)), enc["start"]
        )
        mask = state["mask"]
        if bool((last >= 0).any()):
            mask = mask.clone()
            ok = last >= 0
            mask[torch.arange(b)[ok], last[ok]] = True
        q = self.ctx(torch.cat([enc["mean"], prev], dim=-1))
        hd = d // self.heads
        qh = q.reshape(b, self.heads, 1, hd)
        att = (qh @ enc["k"].transpose(-1, -2)) / math.sqrt(hd)  # (B, H, 1, N)
        full = mask.all(dim=1, keepdim=True)
        att = att.masked_fill((mask & ~full)[:, None, None, :], float("-inf"))
        g = (torch.softmax(att, dim=-1) @ enc["v"]).reshape(b, d)
        g = self.out(g)
        keys = enc["lk"] + self.offset(poi_offsets(enc, last)) if self.offsets else enc["lk"]
        u = torch.einsum("bd,bnd->bn", g, keys) / math.sqrt(d)
        return self.clip * torch.tanh(u), {"mask": mask}

    def forced_step_logits(self, enc: TensorDict, forced: ForcedSteps) -> Tensor:
        """:meth:`step` at every step of the forced orders at once (the decoder keeps no
        state but the visited set, so every step's query is known up front)."""
        nodes = enc["nodes"]
        b, n, d = nodes.shape
        rows = torch.arange(b)[:, None]
        prev = torch.cat([enc["start"][:, None], nodes[rows, forced.orders[:, :-1]]], dim=1)
        q = self.ctx(torch.cat([enc["mean"][:, None].expand(b, n, d), prev], dim=-1))
        hd = d // self.heads
        qh = q.reshape(b, n, self.heads, hd).transpose(1, 2)  # (B, H, steps, hd)
        att = (qh @ enc["k"].transpose(-1, -2)) / math.sqrt(hd)  # (B, H, steps, N)
        # before any step of a permutation some PoI is left, so no row is all masked
        att = att.masked_fill(forced.visited[:, None], float("-inf"))
        g = (torch.softmax(att, dim=-1) @ enc["v"]).transpose(1, 2).reshape(b, n, d)
        g = self.out(g)
        u = torch.einsum("btd,bnd->btn", g, enc["lk"])
        if self.offsets:  # (lk + W off) . g = lk . g + off . (W^T g)
            u = u + torch.einsum("btnk,btk->btn", forced.offsets, g @ self.offset.weight)
        return self.clip * torch.tanh(u / math.sqrt(d))


NETWORKS: dict[str, type[Policy]] = {
    c.name: c for c in (Seq2Seq, Seq2SeqAttn, Transformer, PointerNet)
}


def build(name: str, **config: Any) -> Policy:
    if name not in NETWORKS:
        raise KeyError(f"unknown policy network {name!r}; known: {sorted(NETWORKS)}")
    return NETWORKS[name](**config)
