"""PPO with clipped value loss on whole recurrent sequences, as in the original's ``PPO.update``."""

from __future__ import annotations

import numpy as np
import torch

from evo_ued.config.ppo import PPOConfig  # re-exported: the settings live torch-free
from evo_ued.envs.rollout import Rollout
from evo_ued.student.fast.lstm import LSTMRecord
from evo_ued.student.network import Student, parameter_key


def make_optimizer(student: Student, cfg: PPOConfig) -> torch.optim.Adam:
    """Adam with the config's learning rate and epsilon."""
    return torch.optim.Adam(student.parameters(), lr=cfg.lr, eps=cfg.adam_eps)


def normalize_advantages(adv: torch.Tensor) -> torch.Tensor:
    """(A - mean) / (unbiased std + 1e-5) over the whole batch."""
    return (adv - adv.mean()) / (adv.std() + 1e-5)


def ppo_losses(logits: torch.Tensor, values: torch.Tensor, actions: torch.Tensor, old_log_probs: torch.Tensor,
               old_values: torch.Tensor, returns: torch.Tensor, advantages: torch.Tensor,
               cfg: PPOConfig) -> dict[str, torch.Tensor]:
    """The loss terms on flat (or any matching) tensors; ``advantages`` already normalised.

    ``value_loss`` is 0.5 * mean(max(unclipped, clipped squared error)), weighted by ``value_coef``
    in ``loss``."""
    logp_all = logits.log_softmax(-1)
    logp = logp_all.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    entropy = -(logp_all.exp() * logp_all).sum(-1).mean()
    log_ratio = logp - old_log_probs
    ratio = log_ratio.exp()
    surr1 = ratio * advantages
    surr2 = ratio.clamp(1.0 - cfg.clip, 1.0 + cfg.clip) * advantages
    policy_loss = -torch.min(surr1, surr2).mean()
    v_clipped = old_values + (values - old_values).clamp(-cfg.value_clip, cfg.value_clip)
    value_loss = 0.5 * torch.max((values - returns) ** 2, (v_clipped - returns) ** 2).mean()
    loss = policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * entropy
    with torch.no_grad():
        # The low-variance estimator of KL(old || new): E[(r - 1) - log r].
        approx_kl = ((ratio - 1.0) - log_ratio).mean()
        clip_frac = ((ratio - 1.0).abs() > cfg.clip).float().mean()
    return {"loss": loss, "policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy,
            "approx_kl": approx_kl, "clip_frac": clip_frac}


def ppo_update(student: Student, optimizer: torch.optim.Optimizer, rollout: Rollout, cfg: PPOConfig,
               generator: torch.Generator | None = None, record: LSTMRecord | None = None) -> dict[str, float]:
    """``cfg.epochs`` passes over the rollout, each split into ``cfg.minibatches`` groups of whole env
    sequences; exact BPTT restarting at episode starts. Returns the stats averaged over all steps:
    policy_loss, value_loss, entropy, approx_kl, clip_frac, grad_norm (before clipping). The first
    step takes its recurrent forward from ``record`` (the rollout's acting pass, see
    :func:`evo_ued.student.collect_rollout`) when that was recorded at the student's current
    parameters."""
    cfg.validate()
    if rollout.advantages is None or rollout.returns is None:
        raise ValueError("rollout has no advantages/returns: run evo_ued.envs.rollout.compute_gae first")
    N = rollout.num_envs
    if N % cfg.minibatches != 0:
        raise ValueError(f"minibatches {cfg.minibatches} must divide the number of envs {N}")
    # The rollout goes to the student's device once per update; nothing returns to the host until the
    # statistics at the end.
    dev = student.device
    images, directions, actions, old_logp, old_values, returns, advantages = (
        torch.from_numpy(a).to(dev) for a in (rollout.images, rollout.directions, rollout.actions, rollout.log_probs,
                                              rollout.values, rollout.returns, rollout.advantages))
    advantages = normalize_advantages(advantages)
    starts = rollout.starts
    # The first optimizer step is at the acting parameters: its recurrent forward is the rollout's.
    if record is not None and record.key != parameter_key(student):
        record = None

    per_mb = N // cfg.minibatches
    keys = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac", "grad_norm")
    # float64 sums in step order: the same numbers as summing Python floats, without a sync per step.
    totals = {k: torch.zeros((), dtype=torch.float64, device=dev) for k in keys}
    count = 0
    student.train()
    for _ in range(cfg.epochs):
        if cfg.minibatches == 1:
            groups = [None]
        else:
            perm = torch.randperm(N, generator=generator).numpy()
            groups = [np.sort(perm[i * per_mb:(i + 1) * per_mb]) for i in range(cfg.minibatches)]
        for envs in groups:
            sel = slice(None) if envs is None else torch.from_numpy(envs)
            mb = (lambda a: a) if envs is None else (lambda a: a[:, sel])
            mb_starts = starts if envs is None else starts[:, envs]
            rec = record if record is None or envs is None else record.select(envs)
            logits, values = student.evaluate(mb(images), mb(directions), mb_starts, rec)
            record = None
            terms = ppo_losses(logits, values, mb(actions), mb(old_logp), mb(old_values), mb(returns),
                               mb(advantages), cfg)
            optimizer.zero_grad(set_to_none=True)
            terms["loss"].backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(student.parameters(), cfg.max_grad_norm)
            optimizer.step()
            for k in keys[:-1]:
                totals[k] += terms[k].detach().double()
            totals["grad_norm"] += grad_norm.detach().double()
            count += 1
    return {k: float(v) / count for k, v in totals.items()}
