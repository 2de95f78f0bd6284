"""The student's readable reference backend (``--backend reference``): the recurrence as its plain
definition and acting through :meth:`Student.step`, each step an ``nn.LSTM`` call.

It computes what the fast backend (:mod:`evo_ued.student.fast`: fused acting, a masked LSTM with a
hand-written backward, numba kernels) computes, to float round-off; the tests of the fast backend
check it against these. Read this one to see what the student does; run the fast one.
"""

from __future__ import annotations

import torch

from .network import State, Student


class ReferenceActor:
    """Acting with :meth:`Student.step`: the same interface as the fast backend's ``LeanActor``."""

    def __init__(self, student: Student) -> None:
        self.student = student

    @torch.no_grad()
    def forward(self, image: torch.Tensor, direction: torch.Tensor, state: State,
                out: tuple[torch.Tensor, ...] | None = None) -> tuple[torch.Tensor, torch.Tensor, State]:
        """(logits [N, 7], value [N], new state); ``out`` (an LSTM record's views) is not filled."""
        return self.student.step(image, direction, state)

    __call__ = forward

    @torch.no_grad()
    def act(self, image: torch.Tensor, direction: torch.Tensor, state: State,
            generator: torch.Generator | None = None, out: tuple[torch.Tensor, ...] | None = None
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, State]:
        """(actions [N], log-probs [N], values [N], new state): an exact draw from the softmax by the
        Gumbel-max trick on the caller's generator (the fast backend draws the same uniforms)."""
        logits, value, state = self.forward(image, direction, state)
        u = torch.rand(logits.shape, generator=generator)
        actions = (logits - torch.log(-torch.log(u))).argmax(-1)
        logp = torch.log_softmax(logits, -1).gather(-1, actions.unsqueeze(-1)).squeeze(-1)
        return actions, logp, value, state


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
