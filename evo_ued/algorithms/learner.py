"""The student being trained, shared by every algorithm: its network and optimizer on the run's device,
its rollouts, its PPO updates with their non-finite checks, and the seeding of a run's random streams.

An algorithm (:mod:`evo_ued.algorithms.registry`) decides which levels a student plays and when it learns; a
:class:`Learner` is how it plays and learns, the same for the population loop and the learned
generators (which hold two: protagonist and antagonist).
"""

from __future__ import annotations

import random
from typing import Callable

import numpy as np
import torch

from evo_ued.common.device import backend_for
from evo_ued.common.device import resolve as resolve_device
from evo_ued.common.precision import for_student as precision_for
from evo_ued.common.threads import torch_threads
from evo_ued.config import RunConfig
from evo_ued.envs.rollout import Rollout
from evo_ued.student import LSTMRecord, Student, collect_rollout, ppo_update
from evo_ued.student.ppo import make_optimizer


def seed_all(seed: int) -> tuple[np.random.Generator, torch.Generator]:
    """Seed every random stream of a run: numpy's (returned), Python's (DEAP's tools use it), torch's
    global one (network initialisation) and a torch generator for the actions (returned)."""
    rng = np.random.default_rng(seed)
    random.seed(seed)
    torch.manual_seed(seed)
    return rng, torch.Generator().manual_seed(seed)


def make_student(cfg: RunConfig) -> Student:
    """The student for a config, on the config's device: egocentric view (mazes) or the whole grid
    (lava setting). Its parameters are made on the CPU from the torch seed and then moved, so the
    initial weights are the same on every device."""
    device = resolve_device(cfg.device)
    backend = backend_for(cfg.backend, device)
    net = dict(backend=backend, head_activation=cfg.head_activation, init=cfg.student_init,
               precision=precision_for(cfg.precision, backend, device))
    if cfg.observation in ("full", "centred"):
        student = Student(observation=cfg.observation, grid_shape=(cfg.grid_size, cfg.grid_size), **net)
    else:
        student = Student(view_size=cfg.view_size, **net)
    return student.to(device)


class Learner:
    """A student and its Adam optimizer, with the config's PPO settings and rollout shape.

    A rollout collected ``for_training`` keeps the acting pass's LSTM activations, and the PPO update
    on that rollout takes its first recurrent forward from them (the fast backend's saving); the
    caller sees only rollouts."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.student = make_student(cfg)
        self.optimizer = make_optimizer(self.student, cfg.ppo)
        self._acting: tuple[Rollout, LSTMRecord] | None = None

    def rollout(self, env, generator: torch.Generator, on_episode_end: Callable | None = None,
                for_training: bool = False) -> Rollout:
        """``num_steps`` steps of the student in every env of ``env``, no gradient, GAE filled in;
        ``for_training``: the next :meth:`train` is on this rollout."""
        cfg = self.cfg
        record = LSTMRecord.empty(cfg.num_steps, cfg.num_envs, self.student.hidden) if for_training else None
        with torch_threads(cfg.act_threads):
            rollout = collect_rollout(env, self.student, cfg.num_steps, on_episode_end=on_episode_end,
                                      generator=generator, bootstrap=cfg.ppo.bootstrap_cut, gamma=cfg.ppo.gamma,
                                      lam=cfg.ppo.gae_lambda, record=record)
        self._acting = (rollout, record) if record is not None else None
        return rollout

    def train(self, rollout: Rollout, update: int) -> dict[str, float]:
        """One PPO update on ``rollout``, the run's ``update``-th (from 1; it sets an annealed learning
        rate); FloatingPointError naming the statistic and ``update`` when a loss or the gradient norm
        is not finite."""
        if self.cfg.ppo.lr_anneal_updates:
            for group in self.optimizer.param_groups:
                group["lr"] = self.cfg.ppo.lr_at(update - 1)
        record = self._acting[1] if self._acting is not None and self._acting[0] is rollout else None
        self._acting = None
        stats = ppo_update(self.student, self.optimizer, rollout, self.cfg.ppo, record=record)
        for k, v in stats.items():
            if not np.isfinite(v):
                raise FloatingPointError(f"non-finite PPO {k} ({v}) at update {update}")
        return stats
