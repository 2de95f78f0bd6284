"""Learned generators: PAIRED (Dennis et al. 2020) and Minimax, as in the original code.

One update of :class:`PairedLoop`:
1. the adversary builds one level per env (:func:`evo_ued.student.adversary.collect_adversary_rollout`);
2. the protagonist (the student) plays ``num_steps`` steps on those levels, each env restarting its
   own level when an episode ends, and takes one PPO update;
3. PAIRED only: the antagonist (a second student) does the same on the same levels;
4. the adversary's reward per level: PAIRED ``max(0, max antagonist return - mean protagonist
   return)`` over the episodes completed inside each rollout (0 for a student without one), Minimax
   ``-max protagonist return``; then one PPO update of the adversary.

Budgets count protagonist updates, as for every other preset.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from evo_ued.algorithms.checkpoint import capture_rng, restore_rng
from evo_ued.algorithms.contract import CycleStats, Description
from evo_ued.algorithms.learner import Learner, seed_all
from evo_ued.config import RunConfig, block_tile
from evo_ued.envs import BatchedMaze
from evo_ued.envs.adversary import AdversaryEnv
from evo_ued.envs.rollout import Rollout
from evo_ued.evolution.records import finite_mean, level_metrics, training_levels
from evo_ued.levels.individual import make_individual, set_fitness
from evo_ued.levels.level import Level
from evo_ued.student.adversary import AdversaryNetwork, adversary_ppo_update, collect_adversary_rollout


def episode_max_mean(rollout: Rollout) -> tuple[np.ndarray, np.ndarray]:
    """Per rollout level, (max, mean) undiscounted return of its complete episodes; 0 where it has none
    (the original's convention: a level with no finished episode scores 0)."""
    rows = rollout.complete_episodes()
    lv, ret = rollout.ep_level[rows], rollout.ep_return[rows].astype(np.float64)
    n = len(rollout.levels)
    count = np.bincount(lv, minlength=n)
    mean = np.divide(np.bincount(lv, weights=ret, minlength=n), count, out=np.zeros(n), where=count > 0)
    best = np.full(n, -np.inf)
    np.maximum.at(best, lv, ret)
    return np.where(count > 0, best, 0.0), mean


def _same_levels(a: Rollout, b: Rollout) -> None:
    if a.level_tags is None or b.level_tags is None or not np.array_equal(a.level_tags, b.level_tags):
        raise ValueError("the two students' rollouts must be of the same levels, loaded with the same tags")


def paired_regret(protagonist: Rollout, antagonist: Rollout) -> np.ndarray:
    """PAIRED's regret per level: ``max(0, max antagonist return - mean protagonist return)``."""
    _same_levels(protagonist, antagonist)
    _, p_mean = episode_max_mean(protagonist)
    a_max, _ = episode_max_mean(antagonist)
    return np.maximum(0.0, a_max - p_mean)


def minimax_return(protagonist: Rollout) -> np.ndarray:
    """Minimax's adversary reward per level: minus the protagonist's best return (the original's max)."""
    p_max, _ = episode_max_mean(protagonist)
    return 0.0 - p_max   # not -p_max: no negative zeros in the logs for levels never solved


class PairedLoop:
    """PAIRED (``objective="paired"``: protagonist, antagonist, recurrent adversary) or Minimax
    (``"minimax"``: protagonist and a feed-forward adversary), the original's settings: the students'
    PPO is ``cfg.ppo`` (the original sets the student entropy to 0 for PAIRED and 0.01 for Minimax),
    the adversary's is the same with entropy 0; ``n_blocks`` walls at most (50 on 15 x 15)."""

    def __init__(self, cfg: RunConfig, objective: str | None = None, n_blocks: int | None = None, z_dim: int = 50) -> None:
        objective = cfg.adversary if objective is None else objective
        n_blocks = cfg.adversary_blocks if n_blocks is None else n_blocks
        if objective not in ("paired", "minimax"):
            raise ValueError(f"objective {objective!r} is not one of paired, minimax")
        self.cfg, self.objective = cfg, objective
        torch.set_num_threads(cfg.threads)
        self.rng, self.torch_gen = seed_all(cfg.seed)
        self.learner = Learner(cfg)
        self.student, self.optimizer = self.learner.student, self.learner.optimizer
        self.antagonist_learner = Learner(cfg) if objective == "paired" else None
        self.antagonist = self.antagonist_learner.student if self.antagonist_learner else None
        self.antagonist_optimizer = self.antagonist_learner.optimizer if self.antagonist_learner else None
        self.adversary_ppo = dataclasses.replace(cfg.ppo, entropy_coef=0.0)
        # Made on the CPU from the torch seed, then moved: the same initial weights on every device.
        self.adversary = AdversaryNetwork(cfg.grid_size, n_blocks + 2, z_dim,
                                          recurrent=objective == "paired").to(self.student.device)
        # Fused: one pass over PAIRED's 22.5 M parameters instead of several (15 ms a step, not 114).
        self.adversary_optimizer = torch.optim.Adam(self.adversary.parameters(), lr=cfg.ppo.lr, eps=cfg.ppo.adam_eps,
                                                    fused=True)
        self.adversary_env = AdversaryEnv(cfg.num_envs, cfg.grid_size, n_blocks, z_dim, rng=self.rng,
                                          block=block_tile(cfg))
        self.env = BatchedMaze([Level.empty(cfg.grid_size)] * cfg.num_envs, view_size=cfg.view_size,
                               max_steps=cfg.max_steps, seed=cfg.seed, observation=cfg.observation, reward=cfg.reward)
        self.updates = self.cycles = self.env_steps = 0
        self.last_levels: list = []              # the latest generated batch and its adversary reward
        self.last_reward = np.zeros(0)

    population = None   # no level population and no DEAP logbook: the adversary makes every batch anew
    logbook = None

    @classmethod
    def display_name(cls, cfg: RunConfig) -> str:
        return {"paired": "PAIRED", "minimax": "Minimax"}[cfg.adversary]

    @classmethod
    def describe(cls, cfg: RunConfig) -> Description:
        """No fitness, generator or editor of the population's: the adversary builds every level."""
        return Description(cls.display_name(cfg),
                           top_levels="the {n} levels of the latest batch that the adversary scored highest",
                           score="adversary")

    @classmethod
    def dry_run(cls, cfg: RunConfig) -> None:
        """A learned generator calls no plugin: nothing to try."""

    def final_artifacts(self) -> dict[str, str]:
        """The latest generated batch, best adversary reward first, each level with its reward."""
        blocks = []
        for ind in self.top_levels(len(self.last_levels)):
            lv = ind.copy()
            lv.meta = {"uid": str(ind.uid), "score": f"{ind.fitness.values[0]:.6g}"}
            blocks.append(lv.to_text())
        return {"generated_levels.txt": "\n".join(blocks)}

    def top_levels(self, k: int) -> list:
        """The latest batch's ``k`` levels of highest adversary reward, as individuals with it as fitness."""
        order = np.argsort(-self.last_reward, kind="stable")[:k]
        out = []
        for i in order:
            ind = make_individual(self.last_levels[i], uid=int(i), born=self.updates)
            set_fitness(ind, float(self.last_reward[i]))
            out.append(ind)
        return out

    def cycle(self) -> CycleStats:
        """One update of every network on one batch of generated levels; returns the loop's CycleStats."""
        built = collect_adversary_rollout(self.adversary_env, self.adversary, self.torch_gen)
        protagonist, p_stats = self._play_and_train(self.learner, built.levels)
        out = {f"student/{k}": v for k, v in p_stats.items()}
        if self.antagonist_learner is not None:
            antagonist, a_stats = self._play_and_train(self.antagonist_learner, built.levels)
            out.update({f"antagonist/{k}": v for k, v in a_stats.items()})
            reward = paired_regret(protagonist, antagonist)
            out["antagonist/return"] = float(episode_max_mean(antagonist)[1].mean())
        else:
            reward = minimax_return(protagonist)
        self.last_levels, self.last_reward = built.levels, reward
        adv = adversary_ppo_update(self.adversary, self.adversary_optimizer, built, reward, self.adversary_ppo)
        out.update({f"adversary/{k}": v for k, v in adv.items()})
        out["adversary/reward"] = float(reward.mean())
        # The names DR's new levels go under, so the report's complexity figure reads both alike.
        out["student/new_return"] = float(episode_max_mean(protagonist)[1].mean())
        m = np.array([level_metrics(lv) for lv in built.levels], dtype=np.float64)
        out.update({"levels/new/walls": float(m[:, 0].mean()),
                    "levels/new/shortest_path": finite_mean(m[:, 1]),
                    "levels/new/solvable": float(m[:, 2].mean()),
                    "levels/new/lava": float(m[:, 3].mean()),
                    "levels/new/score": float(reward.mean())})
        out.update(training_levels(out, "new"))
        self.updates += 1
        self.cycles += 1
        out["loop/cycles"] = float(self.cycles)
        return CycleStats("generated", True, out)

    def _play_and_train(self, learner: Learner, levels: list) -> tuple[Rollout, dict[str, float]]:
        # Env i plays level i all rollout long (an ended episode restarts it), tagged i.
        self.env.set_levels(np.arange(self.cfg.num_envs), levels, tags=np.arange(self.cfg.num_envs))
        rollout = learner.rollout(self.env, self.torch_gen, for_training=True)
        self.env_steps += rollout.num_steps * rollout.num_envs
        return rollout, learner.train(rollout, self.updates + 1)

    def state_dict(self) -> dict:
        nets = {"student": self.student, "optimizer": self.optimizer, "adversary": self.adversary,
                "adversary_optimizer": self.adversary_optimizer}
        if self.antagonist is not None:
            nets.update(antagonist=self.antagonist, antagonist_optimizer=self.antagonist_optimizer)
        return {**{k: v.state_dict() for k, v in nets.items()}, "objective": self.objective,
                "rng": capture_rng(self.rng, self.torch_gen),
                "counters": {"updates": self.updates, "cycles": self.cycles, "env_steps": self.env_steps}}

    def load_state_dict(self, state: dict) -> None:
        if state["objective"] != self.objective:
            raise ValueError(f"checkpoint of a {state['objective']} loop, this is {self.objective}")
        self.student.load_state_dict(state["student"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.adversary.load_state_dict(state["adversary"])
        self.adversary_optimizer.load_state_dict(state["adversary_optimizer"])
        if self.antagonist is not None:
            self.antagonist.load_state_dict(state["antagonist"])
            self.antagonist_optimizer.load_state_dict(state["antagonist_optimizer"])
        restore_rng(state["rng"], self.rng, self.torch_gen)
        c = state["counters"]
        self.updates, self.cycles, self.env_steps = int(c["updates"]), int(c["cycles"]), int(c["env_steps"])
