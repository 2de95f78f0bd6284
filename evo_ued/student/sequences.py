"""A recurrent pass over a whole rollout with the state zeroed at every episode start: as one
``nn.LSTM`` call over the rollout's episodes (:func:`lstm_episodes`, the reference backend's; cuDNN on a
GPU), and as the recurrence's plain definition (:func:`lstm_reference`), which the tests hold every
backend to.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence


def episode_layout(starts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where each step of a [T, N] rollout sits when its episodes are laid side by side: the episode
    ``seg[t, n]`` and the offset ``off[t, n]`` in it, plus each episode's env and first step (an episode
    starts at t = 0 and wherever ``starts`` is true)."""
    T, N = starts.shape
    first = np.asarray(starts, dtype=bool).copy()
    first[0] = True
    # Episodes numbered env by env, in time order within an env.
    order = first.T.ravel()
    seg = (np.cumsum(order) - 1).reshape(N, T).T
    begin_t = np.flatnonzero(order) % T
    seg_env = np.flatnonzero(order) // T
    off = np.arange(T)[:, None] - begin_t[seg]
    return seg, off, seg_env, begin_t


def lstm_episodes(lstm: torch.nn.LSTM, x: torch.Tensor, starts: np.ndarray | torch.Tensor) -> torch.Tensor:
    """Outputs [T, N, H] of ``lstm`` over ``x`` [T, N, I] with the state zeroed at every start: every
    episode of the rollout becomes one sequence of a packed batch and the LSTM runs once over all of
    them (cuDNN on a GPU), instead of one call per time step. The same function as
    :func:`lstm_reference`."""
    T, N, _ = x.shape
    seg, off, seg_env, begin_t = episode_layout(np.asarray(torch.as_tensor(starts).cpu()))
    lengths = np.bincount(seg.ravel(), minlength=len(seg_env))
    dev = x.device
    # Padded [L, S, I]: step l of episode s is x[begin_t[s] + l, seg_env[s]] (clamped past its end).
    L = int(lengths.max())
    t_idx = np.minimum(begin_t[None, :] + np.arange(L)[:, None], T - 1)
    padded = x[torch.from_numpy(t_idx).to(dev), torch.from_numpy(seg_env).to(dev)[None, :].expand(L, -1)]
    packed = pack_padded_sequence(padded, torch.from_numpy(lengths), enforce_sorted=False)
    out, _ = lstm(packed)
    out, _ = pad_packed_sequence(out, total_length=L)
    return out[torch.from_numpy(off).to(dev), torch.from_numpy(seg).to(dev)]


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
