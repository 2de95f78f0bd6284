"""The student's reference backend (``--backend reference``), the path a CUDA student takes: acting
through :meth:`Student.step` (one ``nn.LSTM`` step per env step); PPO's recurrent pass is
:func:`evo_ued.student.sequences.lstm_episodes`.

It computes what the fast backend (:mod:`evo_ued.student.fast`: fused acting, a masked LSTM with a
hand-written backward, numba kernels) computes, to float round-off. Observations, uniforms and
results cross between the host and the student's device here and nowhere else in the hot path.
"""

from __future__ import annotations

import torch

from evo_ued.student.network import State, Student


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
