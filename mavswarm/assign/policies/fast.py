"""A numpy re-implementation of greedy decoding for one instance at a time.

Eager PyTorch spends most of a batch-1 decode in per-operator overhead (about 25 steps times
a dozen small operators). This module evaluates the same networks with numpy on the exported
weights: the encoder once, then a decoding loop whose per-step work is a gather, a few small
matrix-vector products and an argmax (the tanh clipping and the softmax are monotonic and do
not change a greedy choice). ``tests`` check that it returns
exactly the orders of :func:`mavswarm.assign.policies.base.rollout`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from mavswarm.assign.policies.base import Policy, symmetric_inputs
from mavswarm.assign.policies.networks import Transformer

F32 = npt.NDArray[np.float32]


def _ln(x: F32, w: F32, b: F32, eps: float) -> F32:
    mu = x.mean(-1, keepdims=True)
    var = ((x - mu) ** 2).mean(-1, keepdims=True)
    return np.asarray((x - mu) / np.sqrt(var + eps) * w + b, dtype=np.float32)


def _with_prior(u: F32, scale: float, clip: float, beta: float, xy: F32, cur: F32) -> F32:
    """The network's logits ``clip * tanh(scale * u)`` less the decoder's distance prior
    (:meth:`~mavswarm.assign.policies.base.Policy.logits`); without a prior the raw scores
    (the clipping is monotonic)."""
    if not beta:
        return u
    dist = np.sqrt(((xy - cur) ** 2).sum(-1)) * np.float32(math.sqrt(len(xy)))
    return np.asarray(clip * np.tanh(u * np.float32(scale)) - np.float32(beta) * dist, np.float32)


class FastTransformer:
    """Greedy, priority-masked decoding of a :class:`Transformer` with numpy (batch 1)."""

    def __init__(self, net: Transformer) -> None:
        sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in net.state_dict().items()}
        self.d, self.h = net.hidden, net.heads
        self.clip, self.prior = float(net.clip), float(net.distance_prior)
        self.sd = sd
        self.layers = []
        for i in range(len(net.encoder.layers)):
            p = f"encoder.layers.{i}."
            lay = net.encoder.layers[i]
            self.layers.append(
                {
                    "wqkv": sd[p + "self_attn.in_proj_weight"].T.copy(),
                    "bqkv": sd[p + "self_attn.in_proj_bias"],
                    "wo": sd[p + "self_attn.out_proj.weight"].T.copy(),
                    "bo": sd[p + "self_attn.out_proj.bias"],
                    "w1": sd[p + "linear1.weight"].T.copy(),
                    "b1": sd[p + "linear1.bias"],
                    "w2": sd[p + "linear2.weight"].T.copy(),
                    "b2": sd[p + "linear2.bias"],
                    "n1w": sd[p + "norm1.weight"],
                    "n1b": sd[p + "norm1.bias"],
                    "n2w": sd[p + "norm2.weight"],
                    "n2b": sd[p + "norm2.bias"],
                    "eps": float(lay.norm1.eps),
                }
            )
        self.we, self.be = sd["embed.weight"].T.copy(), sd["embed.bias"]
        self.ws, self.bs = sd["embed_start.weight"].T.copy(), sd["embed_start.bias"]
        wc = sd["ctx.weight"]  # (d, 2d): [mean, prev]
        self.wc_mean, self.wc_prev = wc[:, : self.d].T.copy(), wc[:, self.d :].T.copy()
        self.wkvl = sd["kvl.weight"].T.copy()
        self.wout = sd["out.weight"].T.copy()
        self.woff = sd["offset.weight"].T.copy() if "offset.weight" in sd else None

    def _encode(self, x: F32) -> F32:
        d, nh = self.d, self.h
        hd = d // nh
        t = x.shape[0]
        for lay in self.layers:
            qkv = x @ lay["wqkv"] + lay["bqkv"]
            q, k, v = (
                qkv[:, i * d : (i + 1) * d].reshape(t, nh, hd).transpose(1, 0, 2) for i in range(3)
            )
            a = q @ k.transpose(0, 2, 1) / math.sqrt(hd)
            a = np.exp(a - a.max(-1, keepdims=True))
            a /= a.sum(-1, keepdims=True)
            o = (a @ v).transpose(1, 0, 2).reshape(t, d) @ lay["wo"] + lay["bo"]
            x = _ln(x + o, lay["n1w"], lay["n1b"], lay["eps"])
            f = np.maximum(x @ lay["w1"] + lay["b1"], 0.0) @ lay["w2"] + lay["b2"]
            x = _ln(x + f, lay["n2w"], lay["n2b"], lay["eps"])
        return x

    def greedy(
        self,
        pois: npt.NDArray[np.float64],
        high: npt.NDArray[np.bool_],
        start: npt.NDArray[np.float64],
        priority_mask: bool = True,
        symmetry: int = 0,
    ) -> npt.NDArray[np.int64]:
        """Greedy order of one instance: (N, 2) PoI, (N,) high, (2,) start; the network sees
        the instance transformed by ``SYMMETRIES[symmetry]``."""
        p, s = symmetric_inputs(pois[None], start[None], symmetry)
        feats = np.concatenate([p[0], high[:, None].astype(np.float64)], 1).astype(np.float32)
        tokens = np.vstack([s.astype(np.float32) @ self.ws + self.bs, feats @ self.we + self.be])
        h = self._encode(tokens)
        nodes = h[1:]
        n, d = nodes.shape
        nh, hd = self.h, d // self.h
        kvl = nodes @ self.wkvl
        k = kvl[:, :d].reshape(n, nh, hd).transpose(1, 0, 2)  # (H, N, hd)
        v = kvl[:, d : 2 * d].reshape(n, nh, hd).transpose(1, 0, 2)
        lk = kvl[:, 2 * d :]
        q_const = h.mean(0) @ self.wc_mean
        q_nodes = nodes @ self.wc_prev  # (N, d)
        q_prev = h[0] @ self.wc_prev
        visited = np.zeros(n, dtype=bool)
        n_high_left = int(high.sum())
        order = np.empty(n, dtype=np.int64)
        scale = 1.0 / math.sqrt(hd)
        xy = p[0].astype(np.float32)
        cur = s[0].astype(np.float32)
        for t in range(n):
            q = (q_const + q_prev).reshape(nh, 1, hd)
            att = (q @ k.transpose(0, 2, 1))[:, 0] * scale  # (H, N)
            if visited.any() and not visited.all():
                att = np.where(visited, -np.inf, att)
            att = np.exp(att - att.max(-1, keepdims=True))
            att /= att.sum(-1, keepdims=True)
            g = np.einsum("hn,hnd->hd", att, v).reshape(d) @ self.wout
            keys = lk if self.woff is None else lk + np.abs(xy - cur) @ self.woff
            u = _with_prior(keys @ g, 1.0 / math.sqrt(d), self.clip, self.prior, xy, cur)
            blocked = visited | (~high if (priority_mask and n_high_left > 0) else False)
            u = np.where(blocked, -np.inf, u)
            j = int(np.argmax(u))
            order[t] = j
            visited[j] = True
            n_high_left -= int(high[j])
            q_prev = q_nodes[j]
            cur = xy[j]
        return order


def _sigmoid(x: F32) -> F32:
    return np.asarray(1.0 / (1.0 + np.exp(-x)), dtype=np.float32)


class _Cell:
    """One LSTM layer's weights (PyTorch gate order i, f, g, o)."""

    def __init__(self, w_ih: F32, w_hh: F32, b: F32) -> None:
        self.w_ih, self.w_hh, self.b = w_ih.T.copy(), w_hh.T.copy(), b

    def __call__(self, x: F32, h: F32, c: F32) -> tuple[F32, F32]:
        return self.pre(x @ self.w_ih + self.b, h, c)

    def pre(self, zx: F32, h: F32, c: F32) -> tuple[F32, F32]:
        """The cell given its input part ``x @ w_ih + b`` already computed."""
        z = zx + h @ self.w_hh
        k = len(h)
        i, f, g, o = (z[j * k : (j + 1) * k] for j in range(4))
        c = _sigmoid(f) * c + _sigmoid(i) * np.tanh(g)
        return _sigmoid(o) * np.tanh(c), c


class FastLSTM:
    """Greedy, priority-masked decoding of ``seq2seq``, ``seq2seq-attn`` and ``pointer`` with
    numpy (batch 1): the same computation as their ``encode``/``step`` in torch."""

    def __init__(self, net: Policy) -> None:
        sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in net.state_dict().items()}
        self.kind = net.name
        self.layers = int(net.config["layers"])
        self.clip, self.prior = float(net.clip), float(net.distance_prior)
        # the logits are clip * tanh(scale * u) of the scores u computed below
        self.scale = 1.0 if net.name == "pointer" else 1.0 / math.sqrt(int(net.config["hidden"]))
        self.enc = [
            _Cell(
                sd[f"encoder.weight_ih_l{i}"],
                sd[f"encoder.weight_hh_l{i}"],
                sd[f"encoder.bias_ih_l{i}"] + sd[f"encoder.bias_hh_l{i}"],
            )
            for i in range(self.layers)
        ]
        self.dec = [
            _Cell(
                sd[f"decoder.cells.{i}.weight_ih"],
                sd[f"decoder.cells.{i}.weight_hh"],
                sd[f"decoder.cells.{i}.bias_ih"] + sd[f"decoder.cells.{i}.bias_hh"],
            )
            for i in range(self.layers)
        ]
        self.sd = sd
        self.mlp = "embed.0.weight" in sd
        if self.mlp:
            self.we, self.be = sd["embed.0.weight"].T.copy(), sd["embed.0.bias"]
            self.we2, self.be2 = sd["embed.2.weight"].T.copy(), sd["embed.2.bias"]
        else:
            self.we, self.be = sd["embed.weight"].T.copy(), sd["embed.bias"]
        self.ws, self.bs = sd["embed_start.weight"].T.copy(), sd["embed_start.bias"]
        self.lw = sd["lw"]

    def _t(self, name: str) -> F32:
        return self.sd[name].T.copy()

    def greedy(
        self,
        pois: npt.NDArray[np.float64],
        high: npt.NDArray[np.bool_],
        start: npt.NDArray[np.float64],
        priority_mask: bool = True,
        symmetry: int = 0,
    ) -> npt.NDArray[np.int64]:
        p, s = symmetric_inputs(pois[None], start[None], symmetry)
        feats = np.concatenate([p[0], high[:, None].astype(np.float64)], 1).astype(np.float32)
        emb = feats @ self.we + self.be
        if self.mlp:
            emb = np.maximum(emb, 0.0) @ self.we2 + self.be2
        seq = np.vstack([s.astype(np.float32) @ self.ws + self.bs, emb])
        n, hid = emb.shape
        h = np.zeros((self.layers, hid), np.float32)
        c = np.zeros((self.layers, hid), np.float32)
        outs = np.empty_like(seq)
        zx0 = seq @ self.enc[0].w_ih + self.enc[0].b
        for t in range(len(seq)):
            h[0], c[0] = self.enc[0].pre(zx0[t], h[0], c[0])
            x = h[0]
            for li in range(1, self.layers):
                h[li], c[li] = self.enc[li](x, h[li], c[li])
                x = h[li]
            outs[t] = x
        states = outs[1:]
        sd = self.sd
        if self.kind == "pointer":
            gk = states @ self._t("g_ref.weight")
            pk = states @ self._t("p_ref.weight")
            gq_w, gq_b = self._t("g_q.weight"), sd["g_q.bias"]
            gv = sd["g_v.weight"][0]
            pq_w, pq_b = self._t("p_q.weight"), sd["p_q.bias"]
            pv = sd["p_v.weight"][0]
            off_w = self._t("p_off.weight")
        else:
            out_w = self._t("out.weight")
            off_w = self._t("offset.weight")
            if self.kind == "seq2seq-attn":
                keys = states @ self._t("att_enc.weight")
                ad_w, ad_b = self._t("att_dec.weight"), sd["att_dec.bias"]
                av = sd["att_v.weight"][0]
        d0 = self.dec[0]
        zx_emb = emb @ d0.w_ih[:hid] + d0.b  # decoder layer-0 input part of every PoI
        zx_in = self.lw @ d0.w_ih[:hid] + d0.b
        w_ctx = d0.w_ih[hid:]
        visited = np.zeros(n, dtype=bool)
        high_left = int(high.sum())
        order = np.empty(n, dtype=np.int64)
        xy = p[0].astype(np.float32)
        cur = s[0].astype(np.float32)
        for t in range(n):
            some = visited.any() and not visited.all()
            off = np.abs(xy - cur) @ off_w
            ctx = None
            if self.kind == "seq2seq-attn":
                a = np.tanh(keys + h[-1] @ ad_w + ad_b) @ av
                if some:
                    a = np.where(visited, -np.inf, a)
                w = np.exp(a - a.max())
                ctx = (w / w.sum()) @ states
                zx = zx_in + ctx @ w_ctx
            else:
                zx = zx_in
            h[0], c[0] = d0.pre(zx, h[0], c[0])
            x = h[0]
            for li in range(1, self.layers):
                h[li], c[li] = self.dec[li](x, h[li], c[li])
                x = h[li]
            top = x
            if self.kind == "pointer":
                a = np.tanh(gk + top @ gq_w + gq_b) @ gv
                if some:
                    a = np.where(visited, -np.inf, a)
                w = np.exp(a - a.max())
                g = (w / w.sum()) @ states
                u = np.tanh(pk + np.concatenate([g, top]) @ pq_w + pq_b + off) @ pv
            else:
                feat = np.concatenate([top, ctx]) if ctx is not None else top
                u = (emb + off) @ (feat @ out_w)
            u = _with_prior(u, self.scale, self.clip, self.prior, xy, cur)
            blocked = visited | (~high if (priority_mask and high_left > 0) else False)
            j = int(np.argmax(np.where(blocked, -np.inf, u)))
            order[t] = j
            visited[j] = True
            high_left -= int(high[j])
            zx_in = zx_emb[j]
            cur = xy[j]
        return order


def fast_decoder(net: Policy) -> FastTransformer | FastLSTM:
    """The numpy batch-1 greedy decoder of any of the four networks."""
    if isinstance(net, Transformer):
        return FastTransformer(net)
    return FastLSTM(net)
