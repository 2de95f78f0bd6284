"""Exact recurrent passes over rollouts whose episodes restart from a zero LSTM state.

``lstm_reference`` is the plain definition: a step loop that zeroes the state at each episode start
(the input projection hoisted into one GEMM, per-step slices taken with ``unbind``: indexing
``x[t]`` inside the loop makes autograd build a full-size gradient per step).

``lstm_bucketed`` computes the same thing faster: every episode starts from zero, so episodes are
independent sequences. They are grouped by length into buckets, each bucket is padded at the end to
its longest episode and run through one dense fused ``nn.LSTM`` call (padding at the end never
touches the real steps), and the outputs are gathered back into ``[T, N]`` order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

# Cost model of one fused LSTM call over L steps and n sequences, in units of one sequence-step:
# L * (STEP_OVERHEAD + n). Chosen by timing forward + backward of a 32 x 256 batch (hidden 256) on the
# project's 2-core CPU for mean episode lengths 250 / 60 / 20: 3 was fastest of 1-24 at 1 and 2 threads
# (2 threads: 0.40 / 0.40 / 0.38 s against 0.43 / 0.44 / 0.39 s with the earlier 12).
STEP_OVERHEAD = 3.0


@dataclass
class BucketPlan:
    """How the episodes of a ``[T, N]`` batch are grouped for :func:`lstm_bucketed`."""

    T: int
    N: int
    gathers: list[torch.Tensor]   # per bucket: int64 [L_b * n_b] flat (t*N + n) input rows, time-major
    valid: list[torch.Tensor]     # per bucket: int64 flat indices of the real steps in its output
    inverse: torch.Tensor         # int64 [T*N]: row of the concatenated real outputs for each (t, n)
    lengths: list[int]            # per bucket: padded length L_b
    sizes: list[int]              # per bucket: number of episodes n_b

    @property
    def num_buckets(self) -> int:
        return len(self.gathers)

    @property
    def padded_steps(self) -> int:
        return int(sum(L * n for L, n in zip(self.lengths, self.sizes)))


def episode_segments(starts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(env, start, length) of every segment of ``starts`` [T, N]; t = 0 always starts one."""
    starts = np.asarray(starts, dtype=bool).copy()
    if starts.ndim != 2:
        raise ValueError(f"starts must be [T, N], got shape {starts.shape}")
    T, N = starts.shape
    starts[0] = True
    env_major = starts.T.reshape(-1)                 # index n*T + t
    first = np.flatnonzero(env_major)
    ends = np.append(first[1:], N * T)
    env = first // T
    # A segment never runs past its env's last step: the next env's t=0 starts a new one.
    length = ends - first
    return env.astype(np.int64), (first % T).astype(np.int64), length.astype(np.int64)


def _choose_buckets(sorted_len: np.ndarray, max_buckets: int | None, overhead: float) -> list[int]:
    """Split points over lengths sorted in decreasing order minimising sum L_b * (overhead + n_b).

    Exact dynamic programme; with ``max_buckets`` the number of buckets is capped."""
    m = len(sorted_len)
    L = sorted_len.astype(np.float64)
    K = m if max_buckets is None else min(max_buckets, m)
    # best[k][j]: cost of covering the first j segments with k buckets; a bucket i..j-1 costs
    # L[i] * (overhead + j - i) because L is decreasing.
    INF = np.inf
    best = np.full(m + 1, INF)
    best[0] = 0.0
    choice = []
    j = np.arange(m + 1, dtype=np.float64)
    final_cost, final_k = INF, 0
    for _ in range(K):
        # new[j] = min_i best[i] + L[i] * (overhead + j - i), for i < j
        cand = best[:m, None] + L[:, None] * (overhead + j[None, :] - np.arange(m)[:, None])
        cand = np.where(np.arange(m)[:, None] < j[None, :], cand, INF)
        arg = cand.argmin(0)
        new = cand[arg, np.arange(m + 1)]
        choice.append(arg)
        best = new
        if best[m] < final_cost - 1e-9:
            final_cost, final_k = best[m], len(choice)
    # Walk back from (final_k, m).
    cuts = [m]
    jpos = m
    for k in range(final_k - 1, -1, -1):
        jpos = int(choice[k][jpos])
        cuts.append(jpos)
    cuts.reverse()
    return cuts


def plan_buckets(starts: np.ndarray | torch.Tensor, max_buckets: int | None = 16,
                 overhead: float = STEP_OVERHEAD) -> BucketPlan:
    """Group the episodes of ``starts`` [T, N] into length buckets (cheap; reuse it across epochs)."""
    if isinstance(starts, torch.Tensor):
        starts = starts.cpu().numpy()
    starts = np.asarray(starts, dtype=bool)
    T, N = starts.shape
    env, start, length = episode_segments(starts)
    order = np.argsort(-length, kind="stable")
    env, start, length = env[order], start[order], length[order]
    cuts = _choose_buckets(length, max_buckets, overhead)
    gathers, valid, lengths, sizes, real_pos = [], [], [], [], []
    for a, b in zip(cuts[:-1], cuts[1:]):
        if b <= a:
            continue
        e, s, ln = env[a:b], start[a:b], length[a:b]
        Lb, nb = int(ln[0]), b - a
        t = np.arange(Lb)[:, None]
        # Padding steps (t >= length) read the episode's own last step: any row works, they
        # come after the real steps and are never read back.
        tt = np.minimum(t, ln[None, :] - 1) + s[None, :]
        gathers.append(torch.from_numpy((tt * N + e[None, :]).reshape(-1)))
        is_real = (t < ln[None, :]).reshape(-1)
        valid.append(torch.from_numpy(np.flatnonzero(is_real)))
        real_pos.append(((t + s[None, :]) * N + e[None, :]).reshape(-1)[is_real])
        lengths.append(Lb)
        sizes.append(nb)
    pos = np.concatenate(real_pos)
    inverse = np.empty(T * N, dtype=np.int64)
    inverse[pos] = np.arange(len(pos))
    if len(pos) != T * N:
        raise AssertionError("bucket plan does not cover every step exactly once")
    return BucketPlan(T, N, gathers, valid, torch.from_numpy(inverse), lengths, sizes)


def lstm_bucketed(lstm: nn.LSTM, x: torch.Tensor, plan: BucketPlan) -> torch.Tensor:
    """Outputs [T, N, H] of ``lstm`` (single layer) on ``x`` [T, N, I] with the state zeroed at
    every episode start of ``plan``; differentiable in ``x`` and the LSTM weights."""
    T, N, I = x.shape
    if (T, N) != (plan.T, plan.N):
        raise ValueError(f"x is [{T}, {N}, ...] but the bucket plan was built for [{plan.T}, {plan.N}]")
    flat = x.reshape(T * N, I)
    outs = []
    for g, v, Lb, nb in zip(plan.gathers, plan.valid, plan.lengths, plan.sizes):
        xb = flat.index_select(0, g).view(Lb, nb, I)
        yb, _ = lstm(xb)
        outs.append(yb.reshape(Lb * nb, -1).index_select(0, v))
    real = torch.cat(outs, 0) if len(outs) > 1 else outs[0]
    return real.index_select(0, plan.inverse).view(T, N, -1)


def lstm_reference(x: torch.Tensor, starts: torch.Tensor, weight_ih: torch.Tensor, weight_hh: torch.Tensor,
                   bias_ih: torch.Tensor, bias_hh: torch.Tensor) -> torch.Tensor:
    """The definition: outputs [T, N, H] of an LSTM stepped over ``x`` [T, N, I], the state reset to
    zero before every step where ``starts`` [T, N] is true (and before t = 0). Gate order i, f, g, o."""
    T, N, _ = x.shape
    H = weight_hh.shape[1]
    proj = torch.addmm(bias_ih + bias_hh, x.reshape(T * N, -1), weight_ih.t()).view(T, N, 4 * H)
    keep = (~starts.bool()).to(x.dtype).unsqueeze(-1)
    h = x.new_zeros(N, H)
    c = x.new_zeros(N, H)
    w_hh_t = weight_hh.t()
    outs = []
    for t, (p_t, k_t) in enumerate(zip(proj.unbind(0), keep.unbind(0))):
        if t > 0:
            h = h * k_t
            c = c * k_t
        gates = torch.addmm(p_t, h, w_hh_t)
        i, f, g, o = gates.chunk(4, 1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        outs.append(h)
    return torch.stack(outs, 0)
