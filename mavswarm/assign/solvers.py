"""Every single-drone order solver behind one interface, looked up by name.

``get_solver(name, ...)`` returns a :class:`Solver` whose ``solve_many(instances)`` gives one
order (PoI indices, priority-respecting) per single-drone instance. Names:

* neural policies ``pointer``, ``transformer``, ``seq2seq``, ``seq2seq-attn`` (shipped
  checkpoints from ``mavswarm/assign/checkpoints`` unless a checkpoint path is given);
  decoding ``greedy``, ``sample:K`` (best of the greedy order and K sampled ones, seeded) or
  ``beam:K`` (best, by steps, of the K beams); ``augment=True`` decodes each of the 8
  symmetric copies of the instance and keeps the best order;
* classical solvers (:mod:`mavswarm.assign.classical`) ``exact`` (two-stage Held-Karp),
  ``nearest``, ``local-search``, and ``ortools`` when the optional package is importable.
"""

from __future__ import annotations

import importlib.resources
import pickle
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch

from mavswarm.assign.classical import ClassicalSolver, Solver, ortools_available
from mavswarm.assign.policies.base import Policy, beam_search, make_batch, rollout
from mavswarm.assign.policies.checkpoint import load_checkpoint
from mavswarm.assign.policies.fast import FastLSTM, FastTransformer, fast_decoder
from mavswarm.assign.policies.networks import NETWORKS
from mavswarm.assign.problem import Instance, batch_steps
from mavswarm.errors import InputError

IntArray = npt.NDArray[np.int64]
NEURAL = ("pointer", "transformer", "seq2seq", "seq2seq-attn")
CLASSICAL = ("exact", "nearest", "local-search", "ortools")
MAX_DECODE_K = 1024  #: samples or beams per instance (K x 8 symmetries rollouts in memory)


def parse_decode(spec: str) -> tuple[str, int]:
    """``greedy`` | ``sample:K`` | ``beam:K`` -> (mode, K)."""
    if spec == "greedy":
        return "greedy", 1
    mode, _, k = spec.partition(":")
    if mode in ("sample", "beam") and k.isdigit() and 1 <= int(k) <= MAX_DECODE_K:
        return mode, int(k)
    raise ValueError(
        f"decode must be greedy, sample:K or beam:K (K = 1..{MAX_DECODE_K}), got {spec[:40]!r}"
    )


def shipped_checkpoint(name: str) -> Path:
    ref = importlib.resources.files("mavswarm.assign.checkpoints") / f"{name}.pt"
    return Path(str(ref))


def read_checkpoint(path: str | Path, option: str = "--checkpoint") -> Policy:
    """A trained policy from a checkpoint file; :class:`InputError` naming the file when it is
    missing or not a mavswarm checkpoint (``torch.load`` raises a zoo of types for a bad
    file: unpickling, zip, key and size errors)."""
    p = Path(path)
    if not p.is_file():
        raise InputError("no such checkpoint file", source=str(p), field=option)
    try:
        return load_checkpoint(p)
    except (
        OSError,
        RuntimeError,
        ValueError,
        KeyError,
        TypeError,
        AttributeError,
        EOFError,
        pickle.UnpicklingError,
    ) as exc:
        raise InputError(
            f"not a mavswarm checkpoint (torch.load: {type(exc).__name__})",
            source=str(p),
            field=option,
        ) from exc


def load_policy(name: str, checkpoint: str | Path | None = None) -> Policy:
    path = Path(checkpoint) if checkpoint is not None else shipped_checkpoint(name)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint for policy {name!r} at {path}")
    pol = read_checkpoint(path)
    if pol.name != name:
        raise ValueError(f"checkpoint {path} holds a {pol.name!r} network, not {name!r}")
    return pol


@dataclass
class NeuralSolver(Solver):
    policy: Policy
    decode: str = "greedy"
    augment: bool = False
    priority_mask: bool = True
    seed: int = 0
    chunk: int = 1000

    fast_below: int = 8  # greedy batches smaller than this use the numpy path (policies/fast)

    def __post_init__(self) -> None:
        self.name = self.policy.name
        self.mode, self.k = parse_decode(self.decode)
        self.policy.eval()
        self._fast: FastTransformer | FastLSTM | None = None
        if self.mode == "greedy":
            self._fast = fast_decoder(self.policy)

    def _candidates(
        self, pois: np.ndarray, high: np.ndarray, starts: np.ndarray
    ) -> list[torch.Tensor]:
        """Candidate orders, each (B, C, N)."""
        out = []
        gen = torch.Generator().manual_seed(self.seed)
        for sym in range(8 if self.augment else 1):
            batch = make_batch(pois, high, starts, sym)
            b, n = batch.size, batch.n
            if self.mode == "beam":
                out.append(
                    beam_search(self.policy, batch, self.k, priority_mask=self.priority_mask)
                )
                continue
            enc = self.policy.encode(batch)
            g = rollout(self.policy, batch, greedy=True, priority_mask=self.priority_mask, enc=enc)
            out.append(g.orders[:, None])
            if self.mode == "sample":
                s = rollout(
                    self.policy,
                    batch,
                    greedy=False,
                    samples=self.k,
                    priority_mask=self.priority_mask,
                    enc=enc,
                    generator=gen,
                )
                out.append(s.orders.reshape(b, self.k, n))
        return out

    def solve_arrays(
        self,
        pois: np.ndarray,
        high: np.ndarray,
        starts: np.ndarray,
        grid: int | None,
        step: float = 1.0,
    ) -> IntArray:
        """(B, N) best orders for arrays of same-sized instances."""
        if self._fast is not None and len(pois) < self.fast_below:
            fast = self._fast
            out = []
            for i in range(len(pois)):
                cands = [
                    fast.greedy(pois[i], high[i], starts[i], self.priority_mask, sym)
                    for sym in range(8 if self.augment else 1)
                ]
                cost = batch_steps(
                    np.repeat(pois[i : i + 1], len(cands), 0),
                    np.repeat(starts[i : i + 1], len(cands), 0),
                    np.stack(cands),
                    grid,
                    step,
                )
                out.append(cands[int(np.argmin(cost))])
            return np.stack(out).astype(np.int64)
        res = []
        with torch.inference_mode():
            for i in range(0, len(pois), self.chunk):
                sl = slice(i, i + self.chunk)
                cand = torch.cat(self._candidates(pois[sl], high[sl], starts[sl]), 1).numpy()
                b, c, n = cand.shape
                if c == 1:
                    res.append(cand[:, 0])
                    continue
                cost = batch_steps(
                    np.repeat(pois[sl], c, 0),
                    np.repeat(starts[sl], c, 0),
                    cand.reshape(b * c, n),
                    grid,
                    step,
                ).reshape(b, c)
                res.append(cand[np.arange(b), cost.argmin(1)])
        return np.concatenate(res).astype(np.int64)

    def solve_many(self, instances: Sequence[Instance]) -> list[IntArray]:
        out: list[IntArray | None] = [None] * len(instances)
        groups: dict[tuple[int, int | None, float], list[int]] = {}
        for idx, inst in enumerate(instances):
            groups.setdefault((inst.n_pois, inst.grid, inst.step), []).append(idx)
        for (_, grid, step), idxs in groups.items():
            pois = np.stack([instances[i].pois_xy for i in idxs])
            high = np.stack([instances[i].high for i in idxs])
            starts = np.stack([instances[i].starts_xy[0] for i in idxs])
            orders = self.solve_arrays(pois, high, starts, grid, step)
            for j, i in enumerate(idxs):
                out[i] = orders[j]
        return [o for o in out if o is not None]


def available() -> list[str]:
    names = [*list(NEURAL), "exact", "nearest", "local-search"]
    if ortools_available():
        names.append("ortools")
    return names


def get_solver(
    name: str,
    *,
    decode: str = "greedy",
    checkpoint: str | Path | None = None,
    augment: bool = False,
) -> Solver:
    if name in NEURAL:
        return NeuralSolver(load_policy(name, checkpoint), decode=decode, augment=augment)
    if name == "ortools" and not ortools_available():
        raise ValueError(
            "policy 'ortools' needs the optional ortools package (pip install 'mavswarm[ortools]')"
        )
    if name in CLASSICAL:
        return ClassicalSolver(name)
    raise ValueError(f"unknown policy {name!r}; known: {available()}")


assert set(NEURAL) == set(NETWORKS)
