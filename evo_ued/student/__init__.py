"""The student: the paper's network, its no-grad acting path, the rollout collector and PPO."""

from .network import LeanActor, Student
from .lstm import LSTMRecord, lstm_masked, lstm_recorded, lstm_reference
from .collect import collect_rollout
from .ppo import PPOConfig, ppo_update

__all__ = ["Student", "LeanActor", "LSTMRecord", "lstm_masked", "lstm_recorded", "lstm_reference", "collect_rollout",
           "PPOConfig", "ppo_update"]
