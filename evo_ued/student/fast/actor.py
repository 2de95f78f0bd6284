"""The fast backend's acting path: :class:`LeanActor`, the same function as :meth:`Student.step`
written as a handful of fused matrix products and numba passes, rebuilt from the live parameters
with :meth:`LeanActor.refresh`."""

from __future__ import annotations

import torch

from evo_ued.student.fast import lstm_kernels as K
from evo_ued.student.fast.act_kernels import cell_and_heads, gate_input, sample_actions
from evo_ued.student.network import HEAD_HIDDEN, NUM_ACTIONS, State, Student


class LeanActor:
    """Exact no-grad acting path for a :class:`Student`.

    The conv on a small view is one matrix (rows in the env's raw ``[x, y, c]`` byte order, the /10
    folded in), the direction embedding is a per-direction gate offset, the gates are one ``addmm`` on
    ``[conv, h]`` and the two heads one fused pair of matrices; around the gate product, the conv and
    the cell + heads are numba passes (:mod:`.act_kernels`). Call :meth:`refresh` after the weights change.
    """

    def __init__(self, student: Student) -> None:
        self.student = student
        self.refresh()

    @torch.no_grad()
    def refresh(self) -> None:
        """Rebuild the folded matrices from the student's current parameters."""
        s = self.student
        w_ih, w_hh = s.lstm.weight_ih_l0, s.lstm.weight_hh_l0
        b = s.lstm.bias_ih_l0 + s.lstm.bias_hh_l0
        self.dense_conv = s.dense_conv
        if self.dense_conv:
            self.conv_w, self.conv_b = (t.contiguous() for t in s.dense_conv_matrix())
        emb = s.dir_embed.weight.t() + s.dir_embed.bias          # [4, 5]
        self.gate_offset = (emb @ w_ih[:, s.conv_out:].t() + b).contiguous()   # [4, 4H]
        self.products = s.products
        # Cast once per parameter change: every acting step reuses it.
        self.w_gates = self.products.cast(torch.cat([w_ih[:, :s.conv_out], w_hh], dim=1).t().contiguous())
        # Both heads as one pair: hidden = act(h @ w1.T + b1) [64], [logits, value] = hidden @ w2 + b2.
        w1 = torch.cat([s.actor_hidden.weight, s.critic_hidden.weight], 0).contiguous()     # [64, H]
        b1 = torch.cat([s.actor_hidden.bias, s.critic_hidden.bias]).contiguous()
        w2 = torch.zeros(2 * HEAD_HIDDEN, NUM_ACTIONS + 1)
        w2[:HEAD_HIDDEN, :NUM_ACTIONS] = s.actor_out.weight.t()
        w2[HEAD_HIDDEN:, NUM_ACTIONS] = s.critic_out.weight[0]
        b2 = torch.cat([s.actor_out.bias, s.critic_out.bias]).contiguous()
        self._heads = (w1, b1, w2, b2)    # kept alive: the kernel reads their numpy views
        self._relu = s.head_activation == "relu"
        self._heads_np = tuple(t.numpy() for t in self._heads)
        self._conv_np = (self.conv_w.numpy(), self.conv_b.numpy()) if self.dense_conv else None
        self._scratch: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}

    @torch.no_grad()
    def forward(self, image: torch.Tensor, direction: torch.Tensor, state: State,
                out: tuple[torch.Tensor, ...] | None = None) -> tuple[torch.Tensor, torch.Tensor, State]:
        """(logits [N, 7], value [N], new state), equal to :meth:`Student.step`. ``out``: views
        (gates [N, 4H], c, tanh_c, h [N, H]) the LSTM step writes into (:meth:`LSTMRecord.step`);
        the new state is then the record's (c, h) views."""
        s = self.student
        N = image.shape[0]
        H = s.hidden
        h, c = state
        if N not in self._scratch:   # private buffers: the gate product's input, the heads' hidden layer
            self._scratch[N] = (torch.empty(N, s.conv_out + H), torch.empty(N, 2 * HEAD_HIDDEN))
        xh, hidden = self._scratch[N]
        K.set_threads(torch.get_num_threads())
        if self.dense_conv:
            gate_input(image.reshape(N, -1).numpy(), *self._conv_np, h.detach().contiguous().numpy(), xh.numpy())
        else:
            torch.cat([s.conv_features(image), h], 1, out=xh)
        if out is None:
            g_out, c_new, tanh_c, h_new = None, torch.empty(N, H), torch.empty(N, H), torch.empty(N, H)
        else:
            g_out, c_new, tanh_c, h_new = out
        gates = self.products.addmm(self.gate_offset.index_select(0, direction), self.products.cast(xh),
                                    self.w_gates, out=g_out)
        res = torch.empty(N, NUM_ACTIONS + 1)
        cell_and_heads(gates.numpy(), c.detach().contiguous().numpy(), c_new.numpy(), tanh_c.numpy(), h_new.numpy(),
                       *self._heads_np, self._relu, hidden.numpy(), res.numpy())
        return res[:, :NUM_ACTIONS], res[:, NUM_ACTIONS], (h_new, c_new)

    __call__ = forward

    @torch.no_grad()
    def act(self, image: torch.Tensor, direction: torch.Tensor, state: State,
            generator: torch.Generator | None = None, out: tuple[torch.Tensor, ...] | None = None
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, State]:
        """Sample actions: (actions int64 [N], log-probs [N], values [N], new state); ``out`` as in
        :meth:`forward`.

        Gumbel-max sampling, i.e. an exact draw from the softmax, with the caller's generator."""
        logits, value, state = self.forward(image, direction, state, out)
        u = torch.rand(logits.shape, generator=generator)
        actions = torch.empty(len(u), dtype=torch.int64)
        logp = torch.empty(len(u))
        sample_actions(logits.numpy(), u.numpy(), actions.numpy(), logp.numpy())
        return actions, logp, value, state
