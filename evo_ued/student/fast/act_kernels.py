"""Numba kernels of the acting step, around its one large product (the gates, left to torch/MKL).

A 32-env step is latency-bound: as torch ops its view conv, LSTM cell, two heads and action draw
were ~20 small calls (~0.4 ms of a 0.86 ms step at 2 threads); here they are three passes over the
batch, rows split over numba's threads as in :mod:`.lstm_kernels`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from evo_ued.student.fast.lstm_kernels import FASTMATH, PARALLEL, cell_row, fast_tanh

_F = np.float32


@njit(fastmath=FASTMATH, error_model="numpy", cache=True, parallel=PARALLEL)
def gate_input(image, conv_w, conv_b, h, xh):
    """The gate product's input rows ``xh[n] = [relu(image[n] @ conv_w + conv_b), h[n]]``: the view
    conv as one dense matrix ``conv_w`` [P, C] on the raw pixels ``image`` [N, P] (any numeric dtype),
    and the recurrent input ``h`` [N, H]; ``xh`` [N, C + H]."""
    N, P = image.shape
    C = conv_w.shape[1]
    H = h.shape[1]
    for n in prange(N):
        row = xh[n]
        for j in range(C):
            row[j] = conv_b[j]
        for p in range(P):
            v = _F(image[n, p])
            if v != 0:
                w = conv_w[p]
                for j in range(C):
                    row[j] += v * w[j]
        for j in range(C):
            row[j] = max(row[j], _F(0.0))
        for j in range(H):
            row[C + j] = h[n, j]


@njit(fastmath=FASTMATH, error_model="numpy", cache=True, parallel=PARALLEL)
def cell_and_heads(gates, c_prev, c, tanh_c, h, w1, b1, w2, b2, relu, hidden, out):
    """The LSTM cell on ``gates`` [N, 4H] (pre-activations in, activations out; no reset: the caller
    zeroes finished envs' state), writing ``c``, ``tanh_c``, ``h`` [N, H], then both heads:
    ``hidden = tanh(h @ w1.T + b1)`` [N, D] (``w1`` [D, H]; ReLU if ``relu``) and
    ``out = hidden @ w2 + b2`` [N, O] (logits, value)."""
    N = gates.shape[0]
    H = h.shape[1]
    D = w1.shape[0]
    O = w2.shape[1]
    for n in prange(N):
        cell_row(gates[n], c_prev[n], _F(1.0), c[n], tanh_c[n], h[n])
        hid = hidden[n]
        hn = h[n]
        for j in range(D):
            w = w1[j]
            acc = b1[j]
            for k in range(H):
                acc += hn[k] * w[k]
            hid[j] = max(acc, _F(0.0)) if relu else fast_tanh(acc)
        o = out[n]
        for m in range(O):
            o[m] = b2[m]
        for j in range(D):
            v = hid[j]
            w = w2[j]
            for m in range(O):
                o[m] += v * w[m]


@njit(cache=True, error_model="numpy")
def sample_actions(logits, u, actions, log_probs):
    """Gumbel-max draws: ``actions[n] = argmax_a(logits[n, a] - log(-log u[n, a]))``, an exact sample
    of ``softmax(logits[n])`` for ``u`` uniform in [0, 1) (``u = 0`` gives ``-inf``, never drawn);
    ``log_probs[n]`` is the drawn action's log-softmax. ``logits`` [N, >=A] (only the first A = u's
    width columns are read), ``u`` [N, A]; writes ``actions`` (int64) and ``log_probs`` [N]."""
    N, A = u.shape
    for n in range(N):
        m = logits[n, 0]
        for a in range(1, A):
            m = max(m, logits[n, a])
        total = 0.0
        for a in range(A):
            total += np.exp(np.float64(logits[n, a] - m))
        best = -np.inf
        arg = 0
        for a in range(A):
            score = logits[n, a] - np.log(-np.log(np.float64(u[n, a])))
            if score > best:
                best = score
                arg = a
        actions[n] = arg
        log_probs[n] = logits[n, arg] - m - np.log(total)
