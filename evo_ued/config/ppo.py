"""The PPO settings, torch-free so that `evo-ued --help` and config parsing never import torch."""

from __future__ import annotations

from dataclasses import dataclass

from evo_ued.config.limits import PPO_FLOAT_RANGES, float_problem


@dataclass
class PPOConfig:
    """The paper's PPO settings."""

    gamma: float = 0.995
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip: float = 0.2
    """Clip range of the surrogate objective."""
    value_clip: float = 0.2
    """Clip range of the value prediction around the rollout's value."""
    value_coef: float = 0.5
    """Weight of the clipped value loss."""
    entropy_coef: float = 0.0
    """Weight of the entropy bonus (0 in the paper)."""
    lr: float = 1e-4
    """Adam learning rate."""
    adam_eps: float = 1e-5
    """Adam epsilon."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    epochs: int = 5
    """Epochs over the rollout per update."""
    minibatches: int = 1
    """Minibatches per epoch, each of whole env sequences (must divide num_envs)."""
    lr_anneal_updates: int = 0
    """Anneal the learning rate linearly: lr x (1 - u / N) at the run's u-th update (from 0), N this setting, as JaxUED's examples do over their whole run; 0: constant (the paper's)."""
    bootstrap_cut: bool = False
    """Value an episode that the rollout's end cuts with the next state's value in GAE (as JaxUED); off: the cut is terminal (the original code)."""

    def lr_at(self, done: int) -> float:
        """The learning rate of the update that follows ``done`` earlier updates."""
        if self.lr_anneal_updates == 0:
            return self.lr
        return self.lr * max(0.0, 1.0 - done / self.lr_anneal_updates)

    def validate(self) -> None:
        """ValueError naming the first bad setting and its allowed range (every setting is checked)."""
        for name in ("epochs", "minibatches"):
            if getattr(self, name) < 1:
                raise ValueError(f"'{name}' must be >= 1, got {getattr(self, name)}")
        if self.lr_anneal_updates < 0:
            raise ValueError(f"'lr_anneal_updates' must be >= 0 (0: a constant learning rate), got {self.lr_anneal_updates}")
        for name in PPO_FLOAT_RANGES:  # every float setting has its stated range (evo_ued.config.limits)
            problem = float_problem(name, getattr(self, name), PPO_FLOAT_RANGES)
            if problem:
                raise ValueError(problem)
