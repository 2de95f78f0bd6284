"""The adversary's first layer computed from what changed between consecutive grids.

The adversary's core input is ``relu(conv3x3(grid))`` flattened (21,632 values on 15 x 15) followed
by a dense layer: PAIRED's LSTM input projection (1,024 x 21,692 weights) or Minimax's two heads.
That product is most of the adversary's multiply-adds (PAIRED 96 %, Minimax 70 %, the rest being
mostly the conv itself), yet an adversary step changes one cell, so at most
9 of the 169 conv windows (3 x 3 around the cell) see a different input. Writing ``W f_t`` as
``W f_0 + sum_{s <= t} W (f_s - f_{s-1})`` is the same sum; each difference touches at most
``9 x 128`` inputs, so the episode costs one dense product (its first grid) and small per-window
ones after. The result equals the dense product up to float rounding (the sum is regrouped); the
tests check forward values and gradients against the dense reference.

Training goes through :class:`FirstLayer`, an autograd function (plain autograd would build one
node per window and re-lay the 22 M-value weight out at every pass). The conv part of the weight is
stored by window, ``[C, P, out]``: window ``p``'s matrix ``[:, p, :]`` then has unit stride along
``out``, so the per-window products read it in place, and the dense first grid reads it as one
``[C * P, out]`` matrix. Acting uses :func:`dense` for the first grid and :func:`delta` after.

Shapes: ``P = (W-2) * (H-2)`` conv windows in the conv's flatten order, ``C`` filters, ``R`` the
time embedding and noise.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

SCALE = 10.0   # the original divides the grid encoding by 10


def windows(images: torch.Tensor) -> torch.Tensor:
    """uint8 grids ``[M, W, H, 3]`` -> every conv window's inputs ``[M, 27, P]`` (scaled as the conv sees them)."""
    return F.unfold(images.permute(0, 3, 1, 2).float() / SCALE, 3)


def conv_pre(kernel: torch.Tensor, bias: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """The conv's pre-activations ``[M, C, P]`` from windows ``[M, 27, P]`` (``kernel`` flattened ``[C, 27]``)."""
    return torch.einsum("ck,mkp->mcp", kernel, w) + bias[:, None]


def dense(conv: nn.Conv2d, wt: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """The conv part of the layer computed whole, from the grids' windows ``[M, 27, P]``: ``[M, out]``."""
    feats = F.relu(conv_pre(conv.weight.flatten(1), conv.bias, w)).flatten(1)
    return feats @ wt.view(feats.shape[1], -1)


class _Entries:
    """The conv windows whose inputs changed, grouped by window: ``rows``/``pos`` per entry (entry
    order sorted by window), and per window present its index and its slice of the entries."""

    def __init__(self, changed: torch.Tensor) -> None:
        touched = F.max_pool2d(changed[:, None].float(), 3, stride=1)[:, 0] > 0      # [M, W-2, H-2]
        rows, i, j = touched.nonzero(as_tuple=True)
        pos = i * touched.shape[2] + j
        order = torch.argsort(pos, stable=True)
        self.rows, self.pos = rows[order], pos[order]
        ps, counts = torch.unique_consecutive(self.pos, return_counts=True)
        ends = counts.cumsum(0).tolist()
        self.groups = list(zip(ps.tolist(), [0] + ends[:-1], ends))

    def __len__(self) -> int:
        return len(self.rows)

    def patches(self, w: torch.Tensor) -> torch.Tensor:
        return w[self.rows, :, self.pos]                                             # [E, 27]


def delta(conv: nn.Conv2d, wt: torch.Tensor, before: torch.Tensor, after: torch.Tensor,
          changed: torch.Tensor) -> torch.Tensor:
    """``W relu(conv(after)) - W relu(conv(before))`` per row ``[M, out]`` (no gradient), from the
    windows (:func:`windows`) of the grids before and after and the cells that differ, ``changed``
    ``[M, W, H]``."""
    e = _Entries(changed)
    out = wt.new_zeros(changed.shape[0], wt.shape[2])
    if len(e):
        diff = _entry_terms(e, conv.weight.flatten(1), conv.bias, before, after)[-1]
        out.index_add_(0, e.rows, _window_products(diff, wt, e))
    return out


def _entry_terms(e: _Entries, kernel: torch.Tensor, bias: torch.Tensor, before: torch.Tensor,
                 after: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Per changed window: its inputs after and before, the conv's pre-activations after and before,
    and the feature difference ``[E, C]``."""
    pa, pb = e.patches(after), e.patches(before)
    a_after, a_before = pa @ kernel.T + bias, pb @ kernel.T + bias
    return pa, pb, a_after, a_before, F.relu(a_after) - F.relu(a_before)


def _window_products(diff: torch.Tensor, wt: torch.Tensor, e: _Entries) -> torch.Tensor:
    """Entry-wise ``diff_e @ W_p(e)``: ``[E, out]``."""
    out = diff.new_empty(len(e), wt.shape[2])
    for p, a, b in e.groups:
        torch.mm(diff[a:b], wt[:, p, :], out=out[a:b])
    return out


class FirstLayer(torch.autograd.Function):
    """The layer ``wt . relu(conv(grid_t)) + w_rest . scalars_t + bias`` for whole episodes: grids
    ``images`` uint8 ``[T, N, W, H, 3]``, ``scalars`` ``[T, N, R]`` -> ``[T, N, out]``; the first
    grid densely, then the running sum of the per-window differences. ``apply(images, scalars,
    conv.weight, conv.bias, wt, w_rest, bias)``."""

    @staticmethod
    def forward(ctx, images, scalars, kernel, conv_bias, wt, w_rest, bias):
        T, N = images.shape[:2]
        C, P, out = wt.shape
        k2 = kernel.flatten(1)                                                        # [C, 27]
        w = windows(images.reshape(T * N, *images.shape[2:]))                         # [T*N, 27, P]
        # The first grids, each distinct one once (an adversary starts every level from the same room).
        first, inv = torch.unique(images[0].reshape(N, -1), dim=0, return_inverse=True)
        w0 = windows(first.view(-1, *images.shape[2:]))
        a0 = conv_pre(k2, conv_bias, w0)                                              # [U, C, P]
        f0 = F.relu(a0).flatten(1)                                                     # [U, C*P]
        steps = wt.new_zeros((T - 1) * N, out)
        e = _Entries((images[1:] != images[:-1]).any(-1).reshape((T - 1) * N, *images.shape[2:4]))
        if len(e):
            pa, pb, a_after, a_before, diff = _entry_terms(e, k2, conv_bias, w[:-N], w[N:])
            steps.index_add_(0, e.rows, _window_products(diff, wt, e))
        else:
            pa = pb = a_after = a_before = diff = wt.new_zeros(0, C)
        conv_terms = torch.cat([(f0 @ wt.view(C * P, out))[inv][None], steps.view(T - 1, N, out)]).cumsum(0)
        ctx.e, ctx.kernel_shape = e, kernel.shape
        ctx.save_for_backward(scalars, wt, w_rest, inv, w0, a0, f0, pa, pb, a_after, a_before, diff)
        return scalars @ w_rest.T + bias + conv_terms

    @staticmethod
    def backward(ctx, grad):
        scalars, wt, w_rest, inv, w0, a0, f0, pa, pb, a_after, a_before, diff = ctx.saved_tensors
        e = ctx.e
        T, N, out = grad.shape
        C, P, _ = wt.shape
        g_flat = grad.reshape(T * N, out)
        d_w_rest = g_flat.T @ scalars.reshape(T * N, -1)
        d_scalars = grad @ w_rest
        d_bias = g_flat.sum(0)
        # A step's difference feeds every later step: its gradient is the reverse running sum.
        g = grad.flip(0).cumsum(0).flip(0)
        g0 = grad.new_zeros(len(f0), out).index_add_(0, inv, g[0])
        gs = g[1:].reshape((T - 1) * N, out)
        d_wt = (f0.T @ g0).view(C, P, out)
        d_a0 = (g0 @ wt.view(C * P, out).T).view(len(f0), C, P) * (a0 > 0)
        d_kernel = torch.einsum("ncp,nkp->ck", d_a0, w0)
        d_conv_bias = d_a0.sum((0, 2))
        if len(e):
            rows_g = gs[e.rows]                                                        # [E, out]
            d_diff = torch.empty_like(diff)
            for p, a, b in e.groups:
                torch.mm(rows_g[a:b], wt[:, p, :].T, out=d_diff[a:b])
                d_wt[:, p, :].addmm_(diff[a:b].T, rows_g[a:b])
            d_after, d_before = d_diff * (a_after > 0), d_diff * (a_before > 0)
            d_kernel += d_after.T @ pa - d_before.T @ pb
            d_conv_bias += d_after.sum(0) - d_before.sum(0)
        return None, d_scalars, d_kernel.view(ctx.kernel_shape), d_conv_bias, d_wt, d_w_rest, d_bias
