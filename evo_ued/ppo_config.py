"""The PPO settings, torch-free so that `evo-ued --help` and config parsing never import torch."""

from __future__ import annotations

from dataclasses import dataclass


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

    def validate(self) -> None:
        if self.epochs < 1:
            raise ValueError(f"epochs {self.epochs} must be >= 1")
        if self.minibatches < 1:
            raise ValueError(f"minibatches {self.minibatches} must be >= 1")
        for name in ("clip", "value_clip", "lr", "adam_eps", "max_grad_norm"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} {getattr(self, name)} must be > 0")
