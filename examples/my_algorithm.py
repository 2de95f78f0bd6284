"""A user UED algorithm in one file: sampling for learnability, in the spirit of SFL (Rutherford et al.,
2024). Every ``refresh`` updates the student plays ``rounds`` batches of fresh generator levels without
a gradient; the ``keep`` levels of highest learnability ``p (1 - p)`` (p: the level's solved rate)
become the buffer, and every cycle trains on a batch drawn uniformly from it.

    PYTHONPATH=examples evo-ued run --preset dr --algorithm my_algorithm:SamplingForLearnability --algo.keep 64

Its ``Settings`` are its own flags (``--algo.refresh``, ``--algo.rounds``, ``--algo.keep``, listed by
``--help`` beside the ``--algorithm``), an ``[algo]`` table in a TOML config and ``algo.*`` params.

It reuses the population loop's parts (generator, rollouts, PPO through the shared Learner, level
statistics) and its ``cycle``, overriding two of the cycle's steps (``decide``: every cycle replays;
``replay_step``: refresh the buffer, train on it), so the loop still owns the logbook row, the
livelock guard and the perf metrics. With ``state_dict`` / ``load_state_dict``, ``top_levels``,
``final_artifacts``, ``display_name`` and ``dry_run`` it meets the contract of
evo_ued/algorithms/contract.py; ``describe`` tells the run's tags and banner what it scores by.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evo_ued.algorithms.contract import Description, settings
from evo_ued.config import RunConfig
from evo_ued.fitness import FitnessContext, get_fitness
from evo_ued.levels.individual import make_individual, set_fitness
from evo_ued.levels.level import Level
from evo_ued.algorithms.loop import Loop, Step
from evo_ued.evolution.records import level_metrics, level_record


class SamplingForLearnability(Loop):
    @dataclass
    class Settings:
        refresh: int = 10
        """Updates between buffer refreshes."""
        rounds: int = 2
        """Batches of fresh levels scored per refresh."""
        keep: int = 32
        """Levels kept in the buffer."""

    def __init__(self, cfg: RunConfig) -> None:
        super().__init__(cfg)
        self.settings = settings(type(self), cfg.algo)
        self.buffer: list[Level] = []
        self.refreshed_at = -self.settings.refresh
        self.learnability = get_fitness("learnability")

    @classmethod
    def display_name(cls, cfg: RunConfig) -> str:
        return "SFL"

    @classmethod
    def describe(cls, cfg: RunConfig) -> Description:
        return Description(cls.display_name(cfg), fitness="learnability", generator=cfg.generator,
                           top_levels="the first {n} levels of the buffer", score="learnability")

    @classmethod
    def dry_run(cls, cfg: RunConfig) -> None:
        """The generator is the only plugin this algorithm calls: try it."""
        cls(cfg).individual()

    def decide(self) -> str:
        return "replay"  # every cycle trains on the buffer

    def replay_step(self, record: dict[str, dict]) -> Step:
        if self.updates - self.refreshed_at >= self.settings.refresh:
            record["new"] = self._refresh()
        batch = [self.buffer[i] for i in self.rng.integers(len(self.buffer), size=self.cfg.num_envs)]
        rollout, played = self.play(batch, for_training=True)
        record["student"] = self.train(rollout)
        scores = self._scores(rollout)
        record["replay"] = level_record(rollout, played, scores)
        return Step(played, scores, len(played))

    def _scores(self, rollout) -> np.ndarray:
        ctx = FitnessContext(gamma=self.cfg.ppo.gamma, lam=self.cfg.ppo.gae_lambda, max_steps=self.cfg.max_steps)
        return self.learnability(rollout, ctx)

    def _refresh(self) -> dict[str, float]:
        """Score ``rounds`` batches of fresh levels by learnability; keep the ``keep`` best (unsolved-by-chance
        levels with no complete episode score -inf and go last)."""
        scored: list[tuple[float, Level]] = []
        last = {}
        for _ in range(self.settings.rounds):
            rollout, played = self.play([self.individual() for _ in range(self.cfg.num_envs)])
            scores = self._scores(rollout)
            scored += list(zip(scores.tolist(), played))
            last = level_record(rollout, played, scores)
        scored.sort(key=lambda sl: -sl[0])
        self.buffer = []
        for score, level in scored[:self.settings.keep]:
            set_fitness(level, score if np.isfinite(score) else 0.0)
            self.buffer.append(level)
        self.refreshed_at = self.updates
        return last

    def top_levels(self, k: int) -> list[Level]:
        return self.buffer[:k]

    def final_artifacts(self) -> dict[str, str]:
        return {"sfl_buffer.txt": "\n".join(lv.to_text() for lv in self.buffer)}

    def state_dict(self) -> dict:
        return {**super().state_dict(), "sfl": {"buffer": [lv.to_text() for lv in self.buffer],
                                                "scores": [lv.fitness.values[0] for lv in self.buffer],
                                                "refreshed_at": self.refreshed_at}}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        sfl = state["sfl"]
        self.buffer = []
        for i, (text, score) in enumerate(zip(sfl["buffer"], sfl["scores"])):
            ind = make_individual(Level.from_text(text), uid=i + 1)
            set_fitness(ind, float(score))
            ind.metrics = level_metrics(ind)
            self.buffer.append(ind)
        self.refreshed_at = int(sfl["refreshed_at"])
