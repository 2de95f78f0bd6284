"""The student: the paper's network, its no-grad acting path, the rollout collector and PPO."""

from .network import LeanActor, Student
from .lstm import BucketPlan, lstm_bucketed, lstm_reference, plan_buckets
from .collect import collect_rollout
from .ppo import PPOConfig, ppo_update

__all__ = ["Student", "LeanActor", "BucketPlan", "plan_buckets", "lstm_bucketed", "lstm_reference",
           "collect_rollout", "PPOConfig", "ppo_update"]
