"""Numba kernels for the element-wise half of one LSTM step, forward and backward (float32).

The matrix products stay in torch; what is left per step (four gate nonlinearities, the cell update,
``tanh(c)``, the episode-reset mask) runs as one pass over the ``[N, 4H]`` gates instead of ten
small torch ops. ``tanh`` is a clamped odd rational minimax approximation (degree 13 over degree 6
in x, the form Eigen and XLA use on CPUs): plain multiply-adds and one division, so LLVM vectorises
the loops, where a libm ``exp`` call per element would not. Its largest absolute error is 2.6e-7 on
[-10, 10], about float32 rounding at 1; ``sigmoid(x) = (1 + tanh(x / 2)) / 2``.

The rows (envs) of a step are split over threads (``prange``; call :func:`set_threads` with the
torch thread count first). Each row's arithmetic does not depend on the split, so results are the
same at any thread count. The threads come from numba's OpenMP layer, which shares torch's OpenMP
runtime and so idles between the GEMMs of a step without fighting them; its work-queue fallback costs more per
step than it saves (a ~60 us step took 400 us interleaved with GEMMs, against 270 us for OpenMP),
so without an OpenMP runtime the kernels are compiled serial.
"""

from __future__ import annotations

import os

import numba
import numpy as np
import torch
from numba import njit, prange


def _openmp_layer() -> bool:
    """Whether the kernels run parallel: numba's OpenMP layer loads, or the user chose a layer."""
    if os.environ.get("NUMBA_THREADING_LAYER"):
        return True
    try:
        from numba.np.ufunc import omppool  # noqa: F401  (fails without libgomp)
    except ImportError:
        return False
    numba.config.THREADING_LAYER = "omp"
    return True


PARALLEL = _openmp_layer()
if PARALLEL:
    # numba's OpenMP layer resolves to the OpenMP runtime torch loaded, so one pool serves both;
    # starting numba's layer sets that runtime's thread count, which would silently change torch's
    # (a run resumed from a checkpoint then rounded differently from an uninterrupted one).
    _torch_threads = torch.get_num_threads()
    numba.get_num_threads()
    torch.set_num_threads(_torch_threads)


def set_threads(n: int) -> None:
    """Threads for the next kernel calls from this thread (clamped to numba's pool)."""
    if PARALLEL:
        numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))


# 'reassoc' and the others let LLVM vectorise; error_model='numpy' removes the per-division
# ZeroDivisionError branch that otherwise keeps the loops scalar.
FASTMATH = {"nnan", "ninf", "nsz", "arcp", "contract", "afn", "reassoc"}
_F = np.float32
_CLAMP = _F(7.90531110763549805)  # the fit's range; tanh is within 2.4e-7 of +-1 beyond it


@njit(fastmath=FASTMATH, error_model="numpy", inline="always", cache=True)
def fast_tanh(x):
    x = -_CLAMP if x < -_CLAMP else x
    x = _CLAMP if x > _CLAMP else x
    x2 = x * x
    p = _F(-2.76076847742355e-16)
    p = p * x2 + _F(2.00018790482477e-13)
    p = p * x2 + _F(-8.60467152213735e-11)
    p = p * x2 + _F(5.12229709037114e-08)
    p = p * x2 + _F(1.48572235717979e-05)
    p = p * x2 + _F(6.37261928875436e-04)
    p = p * x2 + _F(4.89352455891786e-03)
    q = _F(1.19825839466702e-06)
    q = q * x2 + _F(1.18534705686654e-04)
    q = q * x2 + _F(2.26843463243900e-03)
    q = q * x2 + _F(4.89352518554385e-03)
    return p * x / q


@njit(fastmath=FASTMATH, error_model="numpy", inline="always", cache=True)
def fast_sigmoid(x):
    return _F(0.5) + _F(0.5) * fast_tanh(_F(0.5) * x)


@njit(fastmath=FASTMATH, error_model="numpy", inline="always", cache=True)
def cell_row(a, cp, k, cn, tn, hn):
    """One env's step, gate order i, f, g, o: the pre-activations ``a`` [4H] become the activations;
    writes the cell ``cn``, ``tn = tanh(cn)`` and ``hn`` [H] from the previous cell ``cp * k``."""
    H = a.shape[0] // 4
    for j in range(2 * H):
        a[j] = fast_sigmoid(a[j])
    for j in range(2 * H, 3 * H):
        a[j] = fast_tanh(a[j])
    for j in range(3 * H, 4 * H):
        a[j] = fast_sigmoid(a[j])
    for j in range(H):
        cc = a[H + j] * (cp[j] * k) + a[j] * a[2 * H + j]
        cn[j] = cc
        th = fast_tanh(cc)
        tn[j] = th
        hn[j] = a[3 * H + j] * th


@njit(fastmath=FASTMATH, error_model="numpy", cache=True, parallel=PARALLEL)
def step_forward(gates, c_prev, keep, c, tanh_c, h, h_next, keep_next, has_next):
    """One step for all envs. ``gates`` [N, 4H] holds the pre-activations on entry and the
    activations on exit. ``c_prev`` [N, H] is the previous cell (unmasked), zeroed here where
    ``keep`` [N] is 0 (an episode starts). Writes ``c``, ``tanh_c``, ``h`` [N, H] and, if
    ``has_next``, the next step's recurrent input ``h_next = h * keep_next``."""
    N, G = gates.shape
    H = G // 4
    for n in prange(N):
        cell_row(gates[n], c_prev[n], keep[n], c[n], tanh_c[n], h[n])
        if has_next:
            kk = keep_next[n]
            hn, hx = h[n], h_next[n]
            for j in range(H):
                hx[j] = hn[j] * kk


@njit(fastmath=FASTMATH, error_model="numpy", cache=True, parallel=PARALLEL)
def step_backward(dh_out, dh_rec, dc_carry, gates, c_prev, keep, tanh_c, keep_next, d_gates):
    """Gradient of one step. ``dh_out`` [N, H]: dLoss/dh_t from above; ``dh_rec`` [N, H]: the next
    step's gate gradient times W_hh (unmasked; ignored where ``keep_next`` is 0); ``dc_carry`` [N, H]:
    on entry the next step's dLoss/dc_prev (unmasked), on exit this step's. Writes the
    pre-activation gate gradients ``d_gates`` [N, 4H]."""
    N, G = gates.shape
    H = G // 4
    for n in prange(N):
        a = gates[n]
        d = d_gates[n]
        k1 = keep_next[n]
        k = keep[n]
        cp, tn, dho, dhr, dcc = c_prev[n], tanh_c[n], dh_out[n], dh_rec[n], dc_carry[n]
        for j in range(H):
            i = a[j]
            f = a[H + j]
            g = a[2 * H + j]
            o = a[3 * H + j]
            th = tn[j]
            dh = dho[j] + k1 * dhr[j]
            dc = k1 * dcc[j] + dh * o * (_F(1.0) - th * th)
            d[j] = dc * g * i * (_F(1.0) - i)
            d[H + j] = dc * (cp[j] * k) * f * (_F(1.0) - f)
            d[2 * H + j] = dc * i * (_F(1.0) - g * g)
            d[3 * H + j] = dh * th * o * (_F(1.0) - o)
            dcc[j] = dc * f
