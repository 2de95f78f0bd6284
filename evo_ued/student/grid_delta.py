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

``weight`` below is the part of the dense layer's weight that reads the conv features, viewed
``[out, C, P]`` (``P = (W-2) * (H-2)`` windows in the conv's flatten order), ``per_position`` its
``[P, C, out]`` copy for the per-window products.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

SCALE = 10.0   # the original divides the grid encoding by 10


def windows(images: torch.Tensor) -> torch.Tensor:
    """uint8 grids ``[M, W, H, 3]`` -> every conv window's inputs ``[M, 27, P]`` (scaled as the conv sees them)."""
    return F.unfold(images.permute(0, 3, 1, 2).float() / SCALE, 3)


def dense(conv: nn.Conv2d, weight: torch.Tensor, images: torch.Tensor) -> torch.Tensor:
    """``weight @ relu(conv(grid))`` for grids ``[M, W, H, 3]``: ``[M, out]``, the plain computation."""
    feats = F.relu(conv(images.permute(0, 3, 1, 2).float() / SCALE)).flatten(1)
    return feats @ weight.flatten(1).T


def per_position(weight: torch.Tensor) -> torch.Tensor:
    """``[out, C, P]`` -> ``[P, C, out]`` contiguous: one ``[C, out]`` matrix per window."""
    return weight.permute(2, 1, 0).contiguous()


def delta(conv: nn.Conv2d, per_pos: torch.Tensor, before: torch.Tensor, after: torch.Tensor,
          changed: torch.Tensor) -> torch.Tensor:
    """``W relu(conv(after)) - W relu(conv(before))`` per row ``[M, out]``, from the windows
    (:func:`windows`) of the grids before and after and the cells that differ, ``changed`` ``[M, W, H]``."""
    m = changed.shape[0]
    touched = F.max_pool2d(changed[:, None].float(), 3, stride=1)[:, 0] > 0      # [M, W-2, H-2]
    rows, i, j = touched.nonzero(as_tuple=True)
    out = per_pos.new_zeros(m, per_pos.shape[2])
    if rows.numel() == 0:
        return out
    pos = i * touched.shape[2] + j
    kernel, bias = conv.weight.flatten(1), conv.bias

    def features(w: torch.Tensor) -> torch.Tensor:
        return F.relu(w[rows, :, pos] @ kernel.T + bias)                          # [E, C]

    diff = features(after) - features(before)
    order = torch.argsort(pos, stable=True)
    ps, counts = torch.unique_consecutive(pos[order], return_counts=True)
    mats = per_pos.unbind(0)   # one backward node for all windows (indexing would make one per window)
    pieces = [diff[idx] @ mats[p] for p, idx in zip(ps.tolist(), torch.split(order, counts.tolist()))]
    return out.index_add(0, rows[order], torch.cat(pieces))


def sequence(conv: nn.Conv2d, weight: torch.Tensor, images: torch.Tensor) -> torch.Tensor:
    """``weight @ relu(conv(grid_t))`` for whole episodes ``[T, N, W, H, 3]`` -> ``[T, N, out]``: the
    first grid densely, then the running sum of the per-step differences."""
    T, N = images.shape[:2]
    first = dense(conv, weight, images[0])
    if T == 1:
        return first[None]
    flat = images.reshape(T * N, *images.shape[2:])
    w = windows(flat)
    changed = (images[1:] != images[:-1]).any(-1).reshape((T - 1) * N, *images.shape[2:4])
    steps = delta(conv, per_position(weight), w[:-N], w[N:], changed).view(T - 1, N, -1)
    return torch.cumsum(torch.cat([first[None], steps]), 0)
