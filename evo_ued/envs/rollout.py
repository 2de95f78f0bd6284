"""The data of one student rollout, shared by the PPO update, the fitness functions and the loop.

Everything is numpy, time-major ``[T, N]``; torch views are taken with ``torch.from_numpy`` (no copy).

Episode handling follows the original code: every rollout starts fresh episodes from a zero LSTM
state; an episode still running at the rollout's end is *cut*: it is not scored, and the cut is
terminal for GAE (no bootstrap) unless ``bootstrap`` values are given to :func:`compute_gae`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from evo_ued.levels.level import Level


@dataclass
class Rollout:
    """T steps of N envs.

    ``level_idx[t, n]`` indexes ``levels``: the level env ``n`` was playing at step ``t``; one entry per
    distinct env tag (``BatchedMaze.tags``), whose tag is ``level_tags[i]``.
    ``starts[t, n]``: step ``t`` is the first of an episode (the recurrent state is zero before it).
    ``dones[t, n]``: the episode ended at step ``t`` (goal, lava, time limit, or the rollout cut).
    Episodes (one row each, in order of their end): ``ep_env``, ``ep_start`` (first step index),
    ``ep_len``, ``ep_level`` (index into ``levels``), ``ep_return`` (undiscounted), ``ep_complete``
    (False for the episode cut by the rollout's end).
    """

    images: np.ndarray        # uint8 [T, N, V, V, 3] (or [T, N, H, W, 3] when fully observed)
    directions: np.ndarray    # int64 [T, N]
    actions: np.ndarray       # int64 [T, N]
    log_probs: np.ndarray     # float32 [T, N]
    values: np.ndarray        # float32 [T, N]
    rewards: np.ndarray       # float32 [T, N]
    dones: np.ndarray         # bool [T, N]
    starts: np.ndarray        # bool [T, N]
    level_idx: np.ndarray     # int64 [T, N]
    levels: list[Level]
    ep_env: np.ndarray
    ep_start: np.ndarray
    ep_len: np.ndarray
    ep_level: np.ndarray
    ep_return: np.ndarray
    ep_complete: np.ndarray
    advantages: np.ndarray | None = None   # float32 [T, N], set by compute_gae
    returns: np.ndarray | None = None      # float32 [T, N] = advantages + values
    extras: dict = field(default_factory=dict)
    level_tags: np.ndarray | None = None   # int64 [len(levels)]: the env tag each level was loaded with

    @property
    def num_steps(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def num_envs(self) -> int:
        return int(self.rewards.shape[1])

    def complete_episodes(self) -> np.ndarray:
        """Row indices of the episodes that finished inside the rollout."""
        return np.flatnonzero(self.ep_complete)

    def episode_steps(self, i: int) -> tuple[np.ndarray, int]:
        """(time indices, env) of episode row ``i``."""
        s = int(self.ep_start[i])
        return np.arange(s, s + int(self.ep_len[i])), int(self.ep_env[i])

    def per_level_mean(self, per_step: np.ndarray) -> np.ndarray:
        """For each level, the mean over its complete episodes of the per-episode mean of ``per_step``
        ([T, N]); ``-inf`` for levels with no complete episode. Used by step-based fitness functions."""
        ep_scores = self.episode_means(per_step)
        return self.aggregate_episodes(ep_scores)

    def episode_means(self, per_step: np.ndarray) -> np.ndarray:
        """Mean of ``per_step`` over each complete episode's steps, one value per complete episode."""
        rows = self.complete_episodes()
        out = np.empty(len(rows), dtype=np.float64)
        # A cumulative sum per env turns each episode mean into two lookups.
        csum = np.concatenate([np.zeros((1, per_step.shape[1])), np.cumsum(per_step, axis=0, dtype=np.float64)])
        env, start, length = self.ep_env[rows], self.ep_start[rows], self.ep_len[rows]
        out[:] = (csum[start + length, env] - csum[start, env]) / length
        return out

    def aggregate_episodes(self, ep_values: np.ndarray) -> np.ndarray:
        """Mean of per-complete-episode values by level; ``-inf`` where a level has none."""
        rows = self.complete_episodes()
        lv = self.ep_level[rows]
        n = len(self.levels)
        total = np.bincount(lv, weights=ep_values, minlength=n)
        count = np.bincount(lv, minlength=n)
        out = np.full(n, -np.inf)
        has = count > 0
        out[has] = total[has] / count[has]
        return out

    def level_returns(self) -> np.ndarray:
        """Mean undiscounted return of the complete episodes per level (``-inf`` where none)."""
        return self.aggregate_episodes(self.ep_return[self.complete_episodes()].astype(np.float64))

    def level_success(self) -> np.ndarray:
        """Fraction of complete episodes with return > 0, per level (NaN where none)."""
        rows = self.complete_episodes()
        lv = self.ep_level[rows]
        n = len(self.levels)
        count = np.bincount(lv, minlength=n)
        solved = np.bincount(lv, weights=(self.ep_return[rows] > 0).astype(np.float64), minlength=n)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, solved / np.maximum(count, 1), np.nan)


def compute_gae(rollout: Rollout, gamma: float = 0.995, lam: float = 0.95,
                bootstrap: np.ndarray | None = None) -> Rollout:
    """Fill ``rollout.advantages`` and ``rollout.returns`` with GAE(gamma, lambda).

    Every ``done`` is terminal (zero future value), the rollout cut included, as in the original.
    With ``bootstrap`` ([N] values of the state after the last step), episodes cut by the rollout's
    end bootstrap from it instead; time-limit truncations stay terminal either way.
    """
    rewards, values, dones = rollout.rewards, rollout.values, rollout.dones
    T, N = rewards.shape
    adv = np.zeros((T, N), dtype=np.float32)
    last = np.zeros(N, dtype=np.float32)
    next_value = np.zeros(N, dtype=np.float32)
    next_nonterminal = np.zeros(N, dtype=np.float32)
    if bootstrap is not None:
        cut = rollout.extras.get("cut_at_end")
        if cut is None:
            cut = np.zeros(N, dtype=bool)
        next_value = np.asarray(bootstrap, dtype=np.float32)
        next_nonterminal = cut.astype(np.float32)
    for t in range(T - 1, -1, -1):
        if t < T - 1:
            next_value = values[t + 1]
            next_nonterminal = 1.0 - dones[t].astype(np.float32)
        delta = rewards[t] + gamma * next_value * next_nonterminal - values[t]
        last = delta + gamma * lam * next_nonterminal * last
        adv[t] = last
    rollout.advantages = adv
    rollout.returns = adv + values
    return rollout

