"""The learned generator's policy (PAIRED, Minimax): the original code's adversary network, its
rollout in :class:`evo_ued.envs.adversary.AdversaryEnv` and its PPO update.

Network (the original's ``MultigridNetwork`` for the adversary): the whole grid ``[W, H, 3]`` / 10
-> 3x3 valid conv with 128 filters + ReLU (13 x 13 x 128 = 21,632 for 15 x 15), the time step one-hot
(``max_steps + 1``) -> Linear(10), the noise ``z`` as is (50) -> LSTM(256) when ``recurrent`` (the
original's PAIRED) or nothing (its Minimax) -> 32-unit tanh actor and critic heads, ``(W-2) * (H-2)``
actions. Orthogonal initialisation, biases 0, actor output gain 0.01.

An adversary episode has a fixed length (every env builds one level in ``max_steps`` steps) and its
only reward is the last step's (the regret, or minus the protagonist's return), so the rollout is one
sequence per env with no resets: GAE without bootstrap, advantages normalised over the batch, then the
student's clipped PPO loss (:func:`evo_ued.student.ppo.ppo_losses`).

The dense layer on the conv features (PAIRED's 22.2 M-weight LSTM input projection) is computed from
what each placement changed (:mod:`.grid_delta`): the same function, about 1/14 of the multiply-adds
for a 52-step episode.
:meth:`AdversaryNetwork.evaluate_dense` applies the layers as written and is what the tests compare
against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from evo_ued.config.ppo import PPOConfig
from evo_ued.envs.adversary import AdversaryEnv
from evo_ued.student import grid_delta
from evo_ued.student.ppo import normalize_advantages, ppo_losses
from evo_ued.student.sequences import lstm_reference

CONV_FILTERS = 128
TIME_FEATURES = 10
HEAD_HIDDEN = 32

State = tuple[torch.Tensor, torch.Tensor]


class AdversaryNetwork(nn.Module):
    """The adversary's actor-critic over (grid image, time step, noise).

    The dense layer on the core input ``[conv features, time embedding, noise]`` (PAIRED: the LSTM's
    input projection, 1,024 outputs; Minimax: the actor's and critic's 32-unit hidden layers, 64) is
    held in three parameters: ``first_conv`` ``[C, P, out]``, its columns on the conv features laid
    out by conv window for :mod:`.grid_delta`; ``first_rest`` ``[out, 10 + z_dim]``; ``first_bias``.
    PAIRED's recurrence is PyTorch's LSTM cell on ``w_hh`` / ``b_hh``. Initialised as the original:
    the dense layer orthogonal as one matrix (PAIRED; the LSTM's biases 0) or as two gain-sqrt(2)
    heads (Minimax)."""

    def __init__(self, size: int = 15, max_steps: int = 52, z_dim: int = 50, hidden: int = 256,
                 recurrent: bool = True, cell_actions: int = 1) -> None:
        super().__init__()
        self.size, self.max_steps, self.z_dim, self.hidden, self.recurrent = size, max_steps, z_dim, hidden, recurrent
        self.windows = (size - 2) ** 2                      # one conv window per interior cell
        # ``cell_actions`` actions per interior cell (the learned editor's wall / floor / goal).
        self.num_actions = self.windows * int(cell_actions)
        self.conv = nn.Conv2d(3, CONV_FILTERS, 3)
        self.time_embed = nn.Linear(max_steps + 1, TIME_FEATURES)
        self.split = CONV_FILTERS * self.windows
        self.core_in = self.split + TIME_FEATURES + z_dim
        out = 4 * hidden if recurrent else 2 * HEAD_HIDDEN
        dense = torch.empty(out, self.core_in)
        if recurrent:
            nn.init.orthogonal_(dense)
            self.w_hh = nn.Parameter(nn.init.orthogonal_(torch.empty(4 * hidden, hidden)))
            self.b_hh = nn.Parameter(torch.zeros(4 * hidden))
            self.actor_hidden = nn.Linear(hidden, HEAD_HIDDEN)
            self.critic_hidden = nn.Linear(hidden, HEAD_HIDDEN)
            heads = (self.actor_hidden, self.critic_hidden)
        else:
            for half in dense.split(HEAD_HIDDEN):
                nn.init.orthogonal_(half, gain=math.sqrt(2))
            heads = ()
        self.first_conv = nn.Parameter(dense[:, :self.split].T.reshape(CONV_FILTERS, self.windows, out).contiguous())
        self.first_rest = nn.Parameter(dense[:, self.split:].contiguous())
        self.first_bias = nn.Parameter(torch.zeros(out))
        self.actor_out = nn.Linear(HEAD_HIDDEN, self.num_actions)
        self.critic_out = nn.Linear(HEAD_HIDDEN, 1)
        for m in (self.conv, *heads, self.critic_out):
            nn.init.orthogonal_(m.weight, gain=math.sqrt(2) if m is not self.critic_out else 1.0)
            nn.init.zeros_(m.bias)
        nn.init.orthogonal_(self.actor_out.weight, gain=0.01)
        nn.init.zeros_(self.actor_out.bias)

    @property
    def device(self) -> torch.device:
        """Where the adversary computes (the run's device); its env's arrays stay on the host."""
        return self.conv.weight.device

    def initial_state(self, batch: int) -> State:
        z = torch.zeros(batch, self.hidden, device=self.device)
        return z, z.clone()

    def _scalars(self, time_step: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.time_embed(F.one_hot(time_step.long(), self.max_steps + 1).float()), z.float()], -1)

    def _outputs(self, pre: torch.Tensor, state: State | None) -> tuple[torch.Tensor, torch.Tensor, State | None]:
        """From the first layer's pre-activations ``[T, N, out]``: (logits, values, last LSTM state)."""
        if not self.recurrent:
            actor, critic = torch.tanh(pre).split(HEAD_HIDDEN, -1)
            return self.actor_out(actor), self.critic_out(critic).squeeze(-1), state
        h, c = state if state is not None else self.initial_state(pre.shape[1])
        outs = []
        for gates_x in pre:                       # PyTorch's LSTM cell, gate order i, f, g, o
            i, f, g, o = (gates_x + h @ self.w_hh.T + self.b_hh).chunk(4, -1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
            outs.append(h)
        logits, value = self._heads(torch.stack(outs))
        return logits, value, (h, c)

    def _heads(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self.actor_out(torch.tanh(self.actor_hidden(h)))
        value = self.critic_out(torch.tanh(self.critic_hidden(h))).squeeze(-1)
        return logits, value

    def evaluate(self, images: torch.Tensor, time_steps: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Whole episodes, time-major ([T, N, ...]; every episode starts at t = 0 from a zero state):
        (logits [T, N, A], values [T, N])."""
        pre = grid_delta.FirstLayer.apply(images, self._scalars(time_steps, z), self.conv.weight, self.conv.bias,
                                          self.first_conv, self.first_rest, self.first_bias)
        logits, values, _ = self._outputs(pre, None)
        return logits, values

    # -- the reference: the original's layers applied as written --------------------------------
    def dense_weight(self) -> torch.Tensor:
        """The first layer's weight as the original holds it, ``[out, core_in]``."""
        return torch.cat([self.first_conv.reshape(self.split, -1).T, self.first_rest], 1)

    def features(self, image: torch.Tensor, time_step: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """[M, core_in] from uint8 images [M, W, H, 3] (indexed [x, y, c]), time steps [M], noise [M, z_dim]."""
        x = image.permute(0, 3, 1, 2).float() / grid_delta.SCALE
        conv = F.relu(self.conv(x)).flatten(1)
        return torch.cat([conv, self._scalars(time_step, z)], dim=1)

    def evaluate_dense(self, images: torch.Tensor, time_steps: torch.Tensor,
                       z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`evaluate` the plain way (the whole dense layer at every step; PAIRED's recurrence by
        the student's reference LSTM): what the fast path is tested against."""
        T, N = time_steps.shape
        x = self.features(images.reshape(T * N, *images.shape[2:]), time_steps.reshape(-1),
                          z.reshape(T * N, -1)).view(T, N, -1)
        if not self.recurrent:
            return self._outputs(x @ self.dense_weight().T + self.first_bias, None)[:2]
        h = lstm_reference(x, torch.zeros(T, N, dtype=torch.bool), self.dense_weight(), self.w_hh,
                           self.first_bias, self.b_hh)
        return self._heads(h)


class AdversaryActor:
    """Acting for one batch of episodes without gradients: the first layer is carried from step to
    step and updated by the cells the last placement changed (:mod:`.grid_delta`)."""

    def __init__(self, net: AdversaryNetwork, batch: int) -> None:
        self.net = net
        self.wt, self.w_rest, self.bias = net.first_conv.detach(), net.first_rest.detach(), net.first_bias.detach()
        self.state: State | None = net.initial_state(batch) if net.recurrent else None
        self.image = self.windows = self.conv_part = None

    @torch.no_grad()
    def step(self, image: torch.Tensor, time_step: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(logits [N, A], values [N]) for the next placement, given the grid built so far."""
        windows = grid_delta.windows(image)
        if self.image is None:
            self.conv_part = grid_delta.dense(self.net.conv, self.wt, windows)
        else:
            changed = (image != self.image).any(-1)
            self.conv_part = self.conv_part + grid_delta.delta(self.net.conv, self.wt, self.windows, windows, changed)
        self.image, self.windows = image, windows
        pre = self.conv_part + self.net._scalars(time_step, z) @ self.w_rest.T + self.bias
        logits, value, self.state = self.net._outputs(pre[None], self.state)
        return logits[0], value[0]


@dataclass
class AdversaryRollout:
    """One adversary episode per env, time-major ``[T, N]``; ``levels`` are the built levels."""

    images: np.ndarray       # uint8 [T, N, W, H, 3]
    time_steps: np.ndarray   # int64 [T, N]
    z: np.ndarray            # float32 [T, N, z_dim]
    actions: np.ndarray      # int64 [T, N]
    log_probs: np.ndarray    # float32 [T, N]
    values: np.ndarray       # float32 [T, N]
    levels: list


def collect_adversary_rollout(env: AdversaryEnv, net: AdversaryNetwork,
                              generator: torch.Generator | None = None) -> AdversaryRollout:
    """Build one level per env with actions sampled from the adversary's policy (no gradient). On a
    device the observations go there and the policy's outputs come back in one copy a step; actions
    are drawn on the host from ``generator``, so a seed builds the same levels on every device."""
    obs = env.reset()
    T, N = env.max_steps, env.num_envs
    out = {k: [] for k in ("images", "time_steps", "z", "actions", "log_probs", "values")}
    actor = AdversaryActor(net, N)
    dev = net.device
    with torch.no_grad():
        for _ in range(T):
            image, t, z = (torch.from_numpy(obs[k]).to(dev) for k in ("image", "time_step", "random_z"))
            logits, value = actor.step(image, t, z)
            if dev.type != "cpu":
                host = torch.cat([logits, value.unsqueeze(-1)], -1).cpu()
                logits, value = host[:, :-1], host[:, -1]
            action = torch.multinomial(logits.softmax(-1), 1, generator=generator).squeeze(-1)
            logp = logits.log_softmax(-1).gather(-1, action.unsqueeze(-1)).squeeze(-1)
            for k, v in (("images", obs["image"]), ("time_steps", obs["time_step"]), ("z", obs["random_z"]),
                         ("actions", action.numpy()), ("log_probs", logp.numpy()), ("values", value.numpy())):
                out[k].append(v)
            obs, _, _ = env.step(action.numpy())
    return AdversaryRollout(**{k: np.stack(v) for k, v in out.items()}, levels=env.levels())


def adversary_gae(values: np.ndarray, final_reward: np.ndarray, gamma: float,
                  lam: float) -> tuple[np.ndarray, np.ndarray]:
    """(advantages, returns) [T, N] for episodes whose only reward, ``final_reward`` [N], comes on the
    last step, which is terminal (no bootstrap)."""
    T, N = values.shape
    rewards = np.zeros((T, N), dtype=np.float64)
    rewards[-1] = final_reward
    adv = np.zeros((T, N), dtype=np.float64)
    last = np.zeros(N)
    for t in range(T - 1, -1, -1):
        next_value = values[t + 1] if t + 1 < T else 0.0
        delta = rewards[t] + gamma * next_value - values[t]
        last = delta + gamma * lam * last
        adv[t] = last
    return adv.astype(np.float32), (adv + values).astype(np.float32)


def adversary_ppo_update(net: AdversaryNetwork, optimizer: torch.optim.Optimizer, rollout: AdversaryRollout,
                         final_reward: np.ndarray, cfg: PPOConfig) -> dict[str, float]:
    """``cfg.epochs`` full-batch PPO steps on the adversary's episodes rewarded by ``final_reward`` [N]
    (the original's adversary settings: 1 minibatch); returns the mean loss terms and grad norm."""
    adv, ret = adversary_gae(rollout.values, np.asarray(final_reward, dtype=np.float64), cfg.gamma, cfg.gae_lambda)
    dev = net.device
    images, times, z = (torch.from_numpy(a).to(dev) for a in (rollout.images, rollout.time_steps, rollout.z))
    actions, old_logp, old_values = (torch.from_numpy(a).to(dev)
                                     for a in (rollout.actions, rollout.log_probs, rollout.values))
    returns, advantages = torch.from_numpy(ret).to(dev), normalize_advantages(torch.from_numpy(adv).to(dev))
    keys = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac")
    totals = dict.fromkeys((*keys, "grad_norm"), 0.0)
    net.train()
    for _ in range(cfg.epochs):
        logits, values = net.evaluate(images, times, z)
        terms = ppo_losses(logits, values, actions, old_logp, old_values, returns, advantages, cfg)
        optimizer.zero_grad(set_to_none=True)
        terms["loss"].backward()
        totals["grad_norm"] += float(torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm))
        optimizer.step()
        for k in keys:
            totals[k] += float(terms[k].detach())
    return {k: v / cfg.epochs for k, v in totals.items()}
