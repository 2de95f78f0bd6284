"""The student's reference backend (``--backend reference``), the path a CUDA student takes: acting
through :meth:`Student.step` (one ``nn.LSTM`` step per env step), PPO's recurrent pass as one
``nn.LSTM`` call over every episode of the rollout (:func:`lstm_episodes`; cuDNN on a GPU), and the
recurrence's plain definition, :func:`lstm_reference`, which the tests hold both backends to.

It computes what the fast backend (:mod:`evo_ued.student.fast`: fused acting, a masked LSTM with a
hand-written backward, numba kernels) computes, to float round-off. Observations, uniforms and
results cross between the host and the student's device here and nowhere else in the hot path.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from .network import State, Student


class ReferenceActor:
    """Acting with :meth:`Student.step`: the same interface as the fast backend's ``LeanActor``.

    Inputs are host tensors (the env's numpy arrays); they go to the student's device through pinned
    buffers, and actions, log-probs and values come back as host tensors in one copy per step. The
    recurrent state stays on the device."""

    def __init__(self, student: Student) -> None:
        self.student = student
        self.device = student.device
        self._pinned: dict[tuple, torch.Tensor] = {}

    def _to_device(self, t: torch.Tensor) -> torch.Tensor:
        if self.device.type == "cpu" or t.device == self.device:
            return t
        key = (tuple(t.shape), t.dtype)
        buf = self._pinned.get(key)
        if buf is None:
            buf = self._pinned[key] = torch.empty(t.shape, dtype=t.dtype).pin_memory()
        buf.copy_(t)
        return buf.to(self.device, non_blocking=True)

    @torch.no_grad()
    def forward(self, image: torch.Tensor, direction: torch.Tensor, state: State,
                out: tuple[torch.Tensor, ...] | None = None) -> tuple[torch.Tensor, torch.Tensor, State]:
        """(logits [N, 7], value [N], new state) on the student's device; ``out`` (an LSTM record's
        views) is not filled."""
        return self.student.step(self._to_device(image), self._to_device(direction), state)

    __call__ = forward

    @torch.no_grad()
    def act(self, image: torch.Tensor, direction: torch.Tensor, state: State,
            generator: torch.Generator | None = None, out: tuple[torch.Tensor, ...] | None = None
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, State]:
        """(actions [N], log-probs [N], values [N], new state): an exact draw from the softmax by the
        Gumbel-max trick. The uniforms come from the caller's (CPU) generator on every device, so a
        seed gives the same sequence of draws on CPU and CUDA (the fast backend draws the same ones)."""
        logits, value, state = self.forward(image, direction, state)
        u = self._to_device(torch.rand(logits.shape, generator=generator))
        actions = (logits - torch.log(-torch.log(u))).argmax(-1)
        logp = torch.log_softmax(logits, -1).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
        if self.device.type == "cpu":
            return actions, logp, value, state
        # One device-to-host copy (and so one synchronisation) per step for all three results.
        host = torch.stack([actions.to(logp.dtype), logp, value]).cpu()
        return host[0].long(), host[1], host[2], state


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
