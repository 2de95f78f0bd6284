"""The student: the paper's network, its acting paths (fast and reference backends), the rollout collector and PPO."""

from evo_ued.student.collect import actor_for, collect_rollout
from evo_ued.student.fast.actor import LeanActor
from evo_ued.student.fast.lstm import LSTMRecord, lstm_masked, lstm_recorded
from evo_ued.student.network import BACKENDS, Student
from evo_ued.student.ppo import PPOConfig, ppo_update
from evo_ued.student.reference import ReferenceActor
from evo_ued.student.sequences import lstm_reference

__all__ = ["Student", "BACKENDS", "LeanActor", "ReferenceActor", "actor_for", "LSTMRecord", "lstm_masked", "lstm_recorded", "lstm_reference", "collect_rollout",
           "PPOConfig", "ppo_update"]
