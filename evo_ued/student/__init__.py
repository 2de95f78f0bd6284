"""The student: the paper's network, its no-grad acting path, the rollout collector and PPO."""

from .network import LeanActor, Student
from .lstm import lstm_masked, lstm_reference
from .collect import collect_rollout
from .ppo import PPOConfig, ppo_update

__all__ = ["Student", "LeanActor", "lstm_masked", "lstm_reference", "collect_rollout", "PPOConfig", "ppo_update"]
