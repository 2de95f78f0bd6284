"""The student: the paper's network, its acting paths (fast and reference backends), the rollout collector and PPO."""

from .network import BACKENDS, Student
from .fast.actor import LeanActor
from .fast.lstm import LSTMRecord, lstm_masked, lstm_recorded
from .reference import ReferenceActor, lstm_reference
from .collect import actor_for, collect_rollout
from .ppo import PPOConfig, ppo_update

__all__ = ["Student", "BACKENDS", "LeanActor", "ReferenceActor", "actor_for", "LSTMRecord", "lstm_masked", "lstm_recorded", "lstm_reference", "collect_rollout",
           "PPOConfig", "ppo_update"]
