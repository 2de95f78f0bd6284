"""ACCEL's learned editor (``--editor learned``; the paper's section 3 and appendix B.2, Table 6's
"edit method: positive value loss").

A policy with its own network edits a batch of parents in ``num_edits`` steps
(:class:`evo_ued.operators.editor_env.EditorEnv`). Each step picks an interior cell and what to put
there: wall, floor or the goal on the maze; lava or floor on lava. The network is the Minimax
adversary's (:class:`evo_ued.student.adversary.AdversaryNetwork`, not recurrent), with one
output per (action, cell). It sees the whole level being edited, the step, and fresh noise. The
observation shows everything the rules depend on: a lost goal or agent is absent from the grid.
Its reward is the child's score under the loop's fitness (PVL by default) on the last step.
Training is PPO with the student's settings and Table 6's generator entropy coefficient, 0
(:func:`evo_ued.student.adversary.adversary_ppo_update`).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
import torch

from evo_ued.config.ppo import PPOConfig
from evo_ued.operators.editor_env import EditorEnv
from evo_ued.levels.level import Level
from evo_ued.student.adversary import AdversaryNetwork, AdversaryRollout, adversary_ppo_update, collect_adversary_rollout

Z_DIM = 50


class LearnedEditor:
    """The editor's policy, its Adam optimizer and the episode awaiting its reward."""

    def __init__(self, size: int, num_edits: int, block: str, ppo: PPOConfig, rng: np.random.Generator,
                 device: torch.device | str = "cpu") -> None:
        self.env = EditorEnv(size, num_edits, block, Z_DIM, rng)
        # Made on the CPU from the torch seed, then moved: the same initial weights on every device.
        self.net = AdversaryNetwork(size, num_edits, Z_DIM, recurrent=False,
                                    cell_actions=len(self.env.kinds)).to(device)
        self.ppo = dataclasses.replace(ppo, entropy_coef=0.0)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=ppo.lr, eps=ppo.adam_eps)
        self._episode: AdversaryRollout | None = None
        self.stats: dict[str, float] = {}

    def edit(self, children: Sequence[Level], generator: torch.Generator | None = None) -> None:
        """Edit ``children`` in place, one episode of the policy for all of them; :meth:`learn` gives
        the episode its reward."""
        self.env.load(children)
        self._episode = collect_adversary_rollout(self.env, self.net, generator)
        for child, edited in zip(children, self._episode.levels):
            child.walls, child.lava, child.goal, child.agent = edited.walls, edited.lava, edited.goal, edited.agent

    def learn(self, rewards: np.ndarray) -> dict[str, float]:
        """One PPO update on the last :meth:`edit` episode, each child's score its reward (a child with
        no finite score is rewarded 0). Returns the update's loss terms, the mean reward and the share
        of unscored children."""
        if self._episode is None:
            raise RuntimeError("learn() needs an edit() episode to reward")
        rewards = np.asarray(rewards, dtype=np.float64).reshape(-1)
        if rewards.shape != (self._episode.actions.shape[1],):
            raise ValueError(f"got {rewards.size} rewards for {self._episode.actions.shape[1]} edited children")
        finite = np.isfinite(rewards)
        rewards = np.where(finite, rewards, 0.0)
        stats = adversary_ppo_update(self.net, self.optimizer, self._episode, rewards, self.ppo)
        self._episode = None
        self.stats = {**stats, "reward": float(rewards.mean()), "unscored": float(1.0 - finite.mean())}
        return self.stats

    def state_dict(self) -> dict:
        return {"net": self.net.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
