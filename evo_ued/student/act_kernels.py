"""Numba kernel for the acting step's action draw: one pass over a 32 x 7 batch instead of seven
small torch ops (log-softmax, two logs, a negation, a subtraction, argmax, gather)."""

from __future__ import annotations

import numpy as np
from numba import njit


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
