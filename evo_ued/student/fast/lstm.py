"""Fast exact recurrent passes over rollouts whose episodes restart from a zero LSTM state.

The plain definition is :func:`evo_ued.student.reference.lstm_reference`. ``lstm_masked`` computes
the same thing fast, with a hand-written backward: the input projection
and every weight gradient are single large GEMMs over all ``T * N`` steps; per step there is one
``[N, H] x [H, 4H]`` product (forward) or ``[N, 4H] x [4H, H]`` (backward) and one numba pass for the
element-wise rest (:mod:`.lstm_kernels`), the reset applied as a 0/1 mask on the carried state.
There is no padding and there are exactly ``T`` sequential steps whatever the episode lengths.
It replaced grouping the episodes into length buckets for fused ``nn.LSTM`` calls (until commit
6d27c87): one epoch forward + backward of 32 x 256 (hidden 256) took 0.63 vs 0.71 s at 1 thread and
0.36 vs 0.40 s at 2 threads, for mean episode lengths 16 to 250, both measured in the same script;
``bench/student_timing.py`` prints it against the fused ``nn.LSTM`` that ignores resets (the bound).

``lstm_recorded`` is the same pass when its forward is already known: the acting pass of a rollout
computes exactly these activations with the same parameters, so :class:`LSTMRecord` keeps them and
PPO's first optimizer step runs only the backward (one input projection and T recurrent products
fewer per update: 1.94 -> 1.85 s at 2 threads in `bench/student_timing.py`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from evo_ued.student.fast import lstm_kernels as K
from evo_ued.student.products import FP32, Products, linear


class _MaskedRecurrence(torch.autograd.Function):
    """h [T, N, H] from the gate pre-activations' input part ``proj`` [T, N, 4H] (input projection
    plus both biases), ``w_hh`` [4H, H] and ``keep`` [T, N] (0 where an episode starts, and at t=0);
    the recurrent products, forward and backward, in ``products``' precision."""

    @staticmethod
    def forward(ctx, proj: torch.Tensor, w_hh: torch.Tensor, keep: torch.Tensor,
                products: Products) -> torch.Tensor:
        T, N, G = proj.shape
        H = G // 4
        # proj is private to lstm_masked and addmm's backward never reads its output, so the gate
        # activations are written over it (saves a [T, N, 4H] copy).
        gates = proj.detach()
        c = torch.empty(T, N, H)
        tanh_c = torch.empty(T, N, H)
        h = torch.empty(T, N, H)
        h_in = torch.empty(T, N, H)   # the recurrent input of each step: h[t-1] * keep[t]
        h_in[0].zero_()
        zeros = np.zeros((N, H), dtype=np.float32)
        # A contiguous [H, 4H] copy: MKL's 32-row product is ~7 % faster than on the transposed view.
        w_t = products.cast(w_hh.detach().t().contiguous())
        rec = torch.empty(N, G) if products.bf16 else None   # a bf16 step's rounded product
        K.set_threads(torch.get_num_threads())
        g_np, c_np, tc_np, h_np, hin_np, k_np = (a.numpy() for a in (gates, c, tanh_c, h, h_in, keep))
        g_steps, hin_steps = gates.unbind(0), h_in.unbind(0)
        for t in range(T):
            if t > 0:
                if rec is None:
                    g_steps[t].addmm_(hin_steps[t], w_t)
                else:
                    g_steps[t].add_(products.mm(products.cast(hin_steps[t]), w_t, out=rec))
            nxt = t + 1 < T
            K.step_forward(g_np[t], c_np[t - 1] if t else zeros, k_np[t], c_np[t], tc_np[t], h_np[t],
                           hin_np[t + 1] if nxt else zeros, k_np[t + 1] if nxt else k_np[t], nxt)
        ctx.save_for_backward(gates, c, tanh_c, h_in, keep, w_hh)
        ctx.products = products
        return h

    @staticmethod
    def backward(ctx, dh: torch.Tensor):
        gates, c, tanh_c, h_in, keep, w_hh = ctx.saved_tensors
        T, N, G = gates.shape
        p: Products = ctx.products
        d_gates = _gate_gradients(dh, gates, c, tanh_c, keep, w_hh, p)
        return d_gates, p.transposed(p.cast(h_in.view(T * N, -1)), p.cast(d_gates.view(T * N, G))), None, None


def _gate_gradients(dh: torch.Tensor, gates: torch.Tensor, c: torch.Tensor, tanh_c: torch.Tensor,
                    keep: torch.Tensor, w_hh: torch.Tensor, products: Products = FP32) -> torch.Tensor:
    """dLoss/d(gate pre-activations) [T, N, 4H] from dLoss/dh [T, N, H] and the saved forward; the
    recurrent products in ``products``' precision."""
    T, N, G = gates.shape
    H = G // 4
    dh = dh.contiguous()
    d_gates = torch.empty(T, N, G)
    dh_rec = torch.zeros(N, H)
    dc_carry = torch.zeros(N, H)
    w = products.cast(w_hh.detach())
    zeros = np.zeros((N, H), dtype=np.float32)
    no_next = np.zeros(N, dtype=np.float32)
    K.set_threads(torch.get_num_threads())
    g_np, c_np, tc_np, k_np, dg_np, dh_np, rec_np, dc_np = (
        a.numpy() for a in (gates, c, tanh_c, keep, d_gates, dh, dh_rec, dc_carry))
    dg_steps = d_gates.unbind(0)
    for t in range(T - 1, -1, -1):
        nxt = t + 1 < T
        if nxt:
            products.mm(products.cast(dg_steps[t + 1]), w, out=dh_rec)
        K.step_backward(dh_np[t], rec_np, dc_np, g_np[t], c_np[t - 1] if t else zeros, k_np[t], tc_np[t],
                        k_np[t + 1] if nxt else no_next, dg_np[t])
    return d_gates


@dataclass
class LSTMRecord:
    """The LSTM activations of a rollout's acting pass, in the layout the masked pass saves for its
    backward: gate activations [T, N, 4H] (order i, f, g, o), cells ``c``, ``tanh_c`` and outputs
    ``h`` [T, N, H]. ``key`` names the parameters they were computed with
    (:func:`evo_ued.student.network.parameter_key`): PPO's first step, still at those parameters,
    takes its forward from here instead of recomputing it."""

    gates: torch.Tensor
    c: torch.Tensor
    tanh_c: torch.Tensor
    h: torch.Tensor
    key: tuple = ()

    @classmethod
    def empty(cls, steps: int, envs: int, hidden: int) -> "LSTMRecord":
        return cls(torch.empty(steps, envs, 4 * hidden), *(torch.empty(steps, envs, hidden) for _ in range(3)))

    def step(self, t: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Step ``t``'s (gates, c, tanh_c, h) [N, ...] views, to be written by the acting pass."""
        return self.gates[t], self.c[t], self.tanh_c[t], self.h[t]

    def select(self, envs: np.ndarray) -> "LSTMRecord":
        """The record of a subset of envs (a PPO minibatch)."""
        idx = torch.as_tensor(envs)
        return LSTMRecord(*(a.index_select(1, idx) for a in (self.gates, self.c, self.tanh_c, self.h)), key=self.key)


class _RecordedRecurrence(torch.autograd.Function):
    """The masked pass whose forward was already computed: returns the record's h; the backward is
    the masked pass's plus the input projection's (``x`` [T*N, I], ``w_ih``, the summed bias), its
    products in ``products``' precision."""

    @staticmethod
    def forward(ctx, x2d: torch.Tensor, w_ih: torch.Tensor, bias: torch.Tensor, w_hh: torch.Tensor,
                keep: torch.Tensor, record: LSTMRecord, products: Products) -> torch.Tensor:
        ctx.save_for_backward(x2d, w_ih, w_hh, keep)
        ctx.record = record
        ctx.products = products
        return record.h.view_as(record.h)

    @staticmethod
    def backward(ctx, dh: torch.Tensor):
        x2d, w_ih, w_hh, keep = ctx.saved_tensors
        r = ctx.record
        p: Products = ctx.products
        T, N, G = r.gates.shape
        d_gates = _gate_gradients(dh, r.gates, r.c, r.tanh_c, keep, w_hh, p).view(T * N, G)
        need = ctx.needs_input_grad
        dg = p.cast(d_gates)
        dx = p.mm(dg, p.cast(w_ih)) if need[0] else None
        d_w_ih = p.transposed(p.cast(x2d), dg) if need[1] else None
        d_bias = d_gates.sum(0) if need[2] else None
        d_w_hh = None
        if need[3]:
            h_in = torch.zeros_like(r.h)          # the recurrent input of each step: h[t-1] * keep[t]
            torch.mul(r.h[:-1], keep[1:].unsqueeze(-1), out=h_in[1:])
            d_w_hh = p.transposed(p.cast(h_in.view(T * N, -1)), dg)
        return dx, d_w_ih, d_bias, d_w_hh, None, None, None


def _keep_mask(starts: np.ndarray | torch.Tensor, T: int, N: int) -> torch.Tensor:
    """float32 [T, N]: 0 where the state is zeroed (an episode starts, and t = 0), else 1."""
    if isinstance(starts, torch.Tensor):
        starts = starts.cpu().numpy()
    starts = np.asarray(starts, dtype=bool)
    if starts.shape != (T, N):
        raise ValueError(f"starts is {list(starts.shape)} but x is [{T}, {N}, ...]: they must match")
    keep = torch.from_numpy((~starts).astype(np.float32))
    keep[0] = 0.0
    return keep


def lstm_masked(lstm: nn.LSTM, x: torch.Tensor, starts: np.ndarray | torch.Tensor,
                products: Products = FP32) -> torch.Tensor:
    """Outputs [T, N, H] of ``lstm`` (single layer, CPU float32) on ``x`` [T, N, I] with the state
    zeroed before every step where ``starts`` [T, N] is true (and before t = 0); differentiable in
    ``x`` and the LSTM weights. Equal to :func:`lstm_reference` up to float32 rounding (in fp32;
    ``products`` sets the precision of the matrix products)."""
    T, N, I = x.shape
    keep = _keep_mask(starts, T, N)
    if x.device.type != "cpu" or x.dtype != torch.float32:
        raise ValueError(f"lstm_masked runs on CPU float32 tensors, got {x.dtype} on {x.device}")
    proj = linear(x.reshape(T * N, I), lstm.weight_ih_l0, lstm.bias_ih_l0 + lstm.bias_hh_l0, products)
    return _MaskedRecurrence.apply(proj.view(T, N, -1), lstm.weight_hh_l0, keep, products)


def lstm_recorded(lstm: nn.LSTM, x: torch.Tensor, starts: np.ndarray | torch.Tensor,
                  record: LSTMRecord, products: Products = FP32) -> torch.Tensor:
    """:func:`lstm_masked` with the forward taken from ``record`` (made by the acting pass with the
    same parameters on the same ``x`` and ``starts``): the outputs are ``record.h``; the gradients
    are the masked pass's. Saves the input projection and the T recurrent products of one forward."""
    T, N, I = x.shape
    keep = _keep_mask(starts, T, N)
    H = lstm.hidden_size
    if tuple(record.gates.shape) != (T, N, 4 * H) or tuple(record.h.shape) != (T, N, H):
        raise ValueError(f"record is for [{', '.join(map(str, record.h.shape))}] steps x envs x hidden, "
                         f"x is [{T}, {N}, ...] with hidden {H}: they must match")
    return _RecordedRecurrence.apply(x.reshape(T * N, I), lstm.weight_ih_l0, lstm.bias_ih_l0 + lstm.bias_hh_l0,
                                     lstm.weight_hh_l0, keep, record, products)
