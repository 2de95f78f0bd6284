"""The generational loop of Algorithm 1: ACCEL, Robust PLR, PLR and DR are one loop switched by config.

One *cycle*:
- replay decision (none until the population is ``min_fill`` full, then with probability min(fill, p));
- "new": generate a batch, roll it out with the gradient stopped (or train on it: PLR, DR), score, curate;
- "replay": select a batch, roll out, PPO update, re-score the replayed levels; with editing (ACCEL),
  choose parents, mutate clones, roll the children out with the gradient stopped, score, curate.

Budgets count student gradient updates. The start direction is redrawn whenever a level is loaded,
as in the original code.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch
from deap import base, tools

from .config import RunConfig, replay_needs, split_list
from .envs import BatchedMaze
from .fitness import FitnessContext, get_fitness
from .generators import get_generator
from .individual import clone_child, make_individual
from .level import Level
from .operators import EDITORS, get_operator
from .plugin_checks import PluginError, check_scores, checked_fitness, checked_generator, checked_operator, is_user_plugin
from .population import Population, sel_replay
from .rollout import Rollout
from .student import Student, collect_rollout, ppo_update
from .student.ppo import make_optimizer
from .threads import torch_threads


@dataclass
class CycleStats:
    kind: str                      # "new" or "replay"
    trained: bool
    metrics: dict[str, float] = field(default_factory=dict)


# Cycles without a student update in which the population did not grow, below min_fill, before the
# loop gives up: a sound run grows the population every few cycles until replay starts.
STALL_CYCLES = 50


class LivelockError(RuntimeError):
    """The loop can make no progress (no update and no population growth); one line naming the cause."""


def _finite_mean(values) -> float:
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def _finite_max(values) -> float:
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else float("nan")


def make_student(cfg: RunConfig) -> Student:
    """The student for a config: egocentric view (mazes) or the whole grid (lava setting)."""
    if cfg.observation in ("full", "centred"):
        return Student(observation=cfg.observation, grid_shape=(cfg.grid_size, cfg.grid_size))
    return Student(view_size=cfg.view_size)


def level_metrics(level: Level) -> tuple[int, float, bool, int]:
    """(interior walls, shortest path or NaN, solvable, lava tiles); cached on individuals at birth."""
    sp = level.shortest_path()
    return level.num_walls(), float("nan") if sp is None else float(sp), sp is not None, level.num_lava()


class Loop:
    """The evolutionary UED loop; owns the student, the population and every random stream.

    ``cfg`` must be valid (:func:`evo_ued.config.validate`; :func:`evo_ued.run.run` checks it once)."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        torch.set_num_threads(cfg.threads)
        self.rng = np.random.default_rng(cfg.seed)
        random.seed(cfg.seed)  # DEAP's tools use Python's global random
        torch.manual_seed(cfg.seed)
        self.torch_gen = torch.Generator().manual_seed(cfg.seed)
        self.student = make_student(cfg)
        self.optimizer = make_optimizer(self.student, cfg.ppo)
        self.population = Population(capacity=cfg.capacity, beta=cfg.rank_temperature,
                                     staleness_coef=cfg.staleness_coef, min_fill=cfg.min_fill,
                                     replay_prob=cfg.replay_prob)
        self.fitness_fn = _plugin(get_fitness, cfg.fitness, checked_fitness)
        self._stall = {"cycles": 0, "size": 0, "scored": False}
        self.toolbox = self._toolbox()
        self.updates = 0
        self.cycles = 0
        self.env_steps = 0
        self.next_uid = 1
        self.logbook = tools.Logbook()
        self.halloffame = tools.HallOfFame(64)
        self.stats = self._statistics()
        first = [self.toolbox.generate() for _ in range(cfg.num_envs)]
        self.env = BatchedMaze(first, view_size=cfg.view_size, max_steps=cfg.max_steps, seed=cfg.seed,
                               observation=cfg.observation, reward=cfg.reward)

    # ----------------------------------------------------------------- DEAP wiring
    def _toolbox(self) -> base.Toolbox:
        cfg = self.cfg
        tb = base.Toolbox()
        tb.register("generate", _plugin(get_generator, cfg.generator, checked_generator), self.rng, size=cfg.grid_size)
        editor = EDITORS[cfg.editor]
        if cfg.editor == "random_ops":
            ops = [_plugin(get_operator, o, checked_operator) for o in split_list(cfg.operators)]
            tb.register("mutate", editor, rng=self.rng, operators=ops, num_edits=cfg.num_edits)
        else:
            tb.register("mutate", editor, rng=self.rng, num_edits=cfg.num_edits)
        tb.register("select", sel_replay, rng=self.rng)
        tb.register("evaluate", self.fitness_fn)
        tb.register("map", map)
        return tb

    @staticmethod
    def _statistics() -> tools.MultiStatistics:
        """DEAP statistics of the population, compiled every cycle into the logbook and the metrics."""
        ms = tools.MultiStatistics(
            fitness=tools.Statistics(lambda ind: ind.fitness.values[0] if ind.fitness.valid else np.nan),
            walls=tools.Statistics(lambda ind: ind.metrics[0]),
            shortest_path=tools.Statistics(lambda ind: ind.metrics[1]),
            solvable=tools.Statistics(lambda ind: float(ind.metrics[2])),
            lava=tools.Statistics(lambda ind: ind.metrics[3]),
            generation=tools.Statistics(lambda ind: ind.generation),
        )
        ms.register("mean", _finite_mean)
        ms.register("max", _finite_max)
        return ms

    def _new_individual(self, level: Level, parent=None) -> Level:
        if parent is None:
            ind = make_individual(level, self.next_uid, born=self.updates)
        else:
            ind = clone_child(parent, self.next_uid, born=self.updates)
        self.next_uid += 1
        return ind

    def _play_copy(self, level: Level) -> Level:
        """A plain Level to load into the env, with the start direction redrawn (as the original)."""
        return Level(level.walls, level.goal, level.agent, int(self.rng.integers(4)), level.lava)

    # ----------------------------------------------------------------- rollouts
    def _rollout(self, individuals: list[Level], replay: bool, train: bool = False) -> tuple[Rollout, list[Level]]:
        """Roll the student out on ``individuals`` (one per env). In replay rollouts each finished
        episode draws a fresh replay level. ``train``: the rollout is trained on next, so its LSTM
        activations are kept for PPO's first step. Returns the rollout and, per rollout level, its individual."""
        played = [self._play_copy(ind) for ind in individuals]
        owner = {id(p): ind for p, ind in zip(played, individuals)}
        self.env.set_levels(np.arange(len(played)), played)
        on_end: Callable | None = None
        if replay:
            def on_end(env_idx: np.ndarray) -> list[Level]:
                out = []
                for ind in self.toolbox.select(self.population, len(env_idx)):
                    p = self._play_copy(ind)
                    owner[id(p)] = ind
                    out.append(p)
                return out
        with torch_threads(self.cfg.act_threads):
            rollout = collect_rollout(self.env, self.student, self.cfg.num_steps, on_episode_end=on_end,
                                      generator=self.torch_gen, gamma=self.cfg.ppo.gamma, lam=self.cfg.ppo.gae_lambda,
                                      record=train)
        self.env_steps += rollout.num_steps * rollout.num_envs
        return rollout, [owner[id(lv)] for lv in rollout.levels]

    def _score(self, rollout: Rollout, owners: list[Level], stored_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fitness per rollout level and the updated highest return seen."""
        rows = rollout.complete_episodes()
        ep_max = np.full(len(rollout.levels), -np.inf)
        np.maximum.at(ep_max, rollout.ep_level[rows], rollout.ep_return[rows])
        max_returns = np.maximum(stored_max, ep_max)
        ctx = FitnessContext(gamma=self.cfg.ppo.gamma, lam=self.cfg.ppo.gae_lambda,
                             max_steps=self.cfg.max_steps, max_returns=max_returns,
                             reward=self.cfg.reward)
        scores = check_scores(self.toolbox.evaluate(rollout, ctx), len(rollout.levels), self.cfg.fitness,
                              self.updates)
        for ind, s in zip(owners, scores):
            if np.isfinite(s):
                ind.fitness.values = (float(s),)
                ind.scored_at = self.updates
        return scores, max_returns

    def _train(self, rollout: Rollout) -> dict[str, float]:
        stats = ppo_update(self.student, self.optimizer, rollout, self.cfg.ppo)
        self.updates += 1
        for k, v in stats.items():
            if not np.isfinite(v):
                raise FloatingPointError(f"non-finite PPO {k} ({v}) at update {self.updates}")
        return stats

    def _curate(self, individuals: list[Level], scores: np.ndarray, max_returns: np.ndarray) -> np.ndarray:
        ok = np.isfinite(scores)
        accepted = np.zeros(len(individuals), dtype=bool)
        if ok.any():
            idx = np.flatnonzero(ok)
            accepted[idx] = self.population.curate([individuals[i] for i in idx], scores[idx],
                                                   max_returns[idx], now=self.updates)
        return accepted

    # ----------------------------------------------------------------- one cycle
    def cycle(self) -> CycleStats:
        t0 = time.perf_counter()
        cfg = self.cfg
        replay = cfg.replay_prob > 0 and self.population.replay_decision(self.rng)
        metrics: dict[str, float] = {}
        steps0 = self.env_steps
        if replay:
            batch = self.toolbox.select(self.population, cfg.num_envs)
            rollout, owners = self._rollout(batch, replay=True, train=True)
            slots = [self.population.slot_of(o) for o in owners]
            played_slots = np.array([-1 if s is None else s for s in slots], dtype=np.int64)
            stored_max = self.population.max_returns[np.maximum(played_slots, 0)]
            scores, max_returns = self._score(rollout, owners, stored_max)
            stats = self._train(rollout)
            ok = np.isfinite(scores) & (played_slots >= 0)
            self.population.update_scores(played_slots[ok], scores[ok], max_returns[ok])
            metrics.update(self._rollout_metrics("replay", rollout, owners, scores))
            metrics.update({f"student/{k}": v for k, v in stats.items()})
            if cfg.edit_levels:
                metrics.update(self.edit(self._parents(rollout, owners, scores)))
            self.halloffame.update([o for o in owners if o.fitness.valid])
            trained = True
        else:
            batch = []
            for _ in range(cfg.num_envs):
                ind = self._new_individual(self.toolbox.generate())
                ind.metrics = level_metrics(ind)
                batch.append(ind)
            rollout, owners = self._rollout(batch, replay=False, train=cfg.train_on_new)
            scores, max_returns = self._score(rollout, owners, np.full(len(owners), -np.inf))
            trained = cfg.train_on_new
            if trained:
                stats = self._train(rollout)
                metrics.update({f"student/{k}": v for k, v in stats.items()})
            accepted = self._curate(owners, scores, max_returns)
            metrics.update(self._rollout_metrics("new", rollout, owners, scores))
            metrics["levels/new/accepted"] = float(accepted.mean())
            self.halloffame.update([o for o in owners if o.fitness.valid])
        self.cycles += 1
        self._check_progress(trained, scores)
        dt = time.perf_counter() - t0
        metrics.update(self._population_metrics())
        metrics["perf/env_steps_per_s"] = (self.env_steps - steps0) / dt
        metrics["perf/cycle_seconds"] = dt
        metrics["perf/env_steps"] = float(self.env_steps)
        metrics["loop/replay"] = float(replay)
        metrics["loop/cycles"] = float(self.cycles)
        record = {k.replace("/", "_"): v for k, v in metrics.items() if k.startswith(("population/", "levels/"))}
        self.logbook.record(cycle=self.cycles, updates=self.updates, kind="replay" if replay else "new", **record)
        return CycleStats("replay" if replay else "new", trained, metrics)

    def edit(self, parents: list[Level]) -> dict[str, float]:
        """ACCEL's editing step: mutate clones of ``parents``, roll the children out with the gradient
        stopped, score and curate them; returns the ``levels/edited/*`` metrics."""
        children = []
        for parent in parents:
            child = self._new_individual(None, parent)
            self.toolbox.mutate(child)
            try:
                child.validate()
            except ValueError as exc:
                raise PluginError(f"editor {self.cfg.editor!r} (operators {self.cfg.operators!r}) made an invalid "
                                  f"level: {exc}") from None
            child.metrics = level_metrics(child)
            children.append(child)
        crollout, cowners = self._rollout(children, replay=False, train=False)
        cscores, cmax = self._score(crollout, cowners, np.full(len(cowners), -np.inf))
        accepted = self._curate(cowners, cscores, cmax)
        metrics = self._rollout_metrics("edited", crollout, cowners, cscores)
        metrics["levels/edited/accepted"] = float(accepted.mean())
        self.halloffame.update([c for c in cowners if c.fitness.valid])
        return metrics

    def _check_progress(self, trained: bool, scores: np.ndarray) -> None:
        """Raise LivelockError when replay can never start: STALL_CYCLES cycles without an update in
        which the population, below min_fill, did not grow (a generator with too few distinct levels,
        or a fitness that scores nothing)."""
        st, size = self._stall, len(self.population)
        if trained or size > st["size"]:
            st.update(cycles=0, size=size, scored=False)
            return
        st["cycles"] += 1
        st["scored"] = st["scored"] or bool(np.isfinite(scores).any())
        cfg = self.cfg
        need = replay_needs(cfg)
        if st["cycles"] < STALL_CYCLES or size >= need:
            return
        head = (f"no student update in {st['cycles']} cycles and the population is stuck at {size} levels, "
                f"below the {need} replay needs (--min-fill {cfg.min_fill} x --capacity {cfg.capacity})")
        if not st["scored"]:
            raise LivelockError(f"{head}: fitness {cfg.fitness!r} scored no level (a score needs an episode that "
                                f"completes within --num-steps {cfg.num_steps}; --max-steps is {cfg.max_steps}); "
                                "fix --fitness, raise --num-steps or lower --max-steps")
        raise LivelockError(f"{head}: generator {cfg.generator!r} makes no new levels on a {cfg.grid_size}x"
                            f"{cfg.grid_size} grid; lower --capacity or --min-fill, raise --grid-size, or use another "
                            "--generator")

    def _parents(self, rollout: Rollout, owners: list[Level], scores: np.ndarray) -> list[Level]:
        n = self.cfg.num_envs
        if self.cfg.parents == "batch":
            base_levels = owners[:n]
        else:
            ret = rollout.level_returns()
            if self.cfg.parents == "easy":
                # The paper's "easy" levels: the 4 replayed levels with the highest return minus score.
                value, sign = scores, -1.0
            else:
                # The original code's choice ([HEAD]): the 4 with the *lowest* return minus L1 value
                # loss (|advantage| clipped to [-1, 1]), i.e. the hardest.
                l1 = rollout.per_level_mean(np.abs(rollout.advantages))
                value, sign = np.clip(l1, -1.0, 1.0), 1.0
            ok = np.isfinite(value) & np.isfinite(ret)
            key = np.full(len(owners), np.inf)
            key[ok] = sign * (ret[ok] - value[ok])
            order = np.argsort(key, kind="stable")[:4]
            base_levels = [owners[i] for i in order]
        return [base_levels[i % len(base_levels)] for i in range(n)]

    @staticmethod
    def _rollout_metrics(kind: str, rollout: Rollout, owners: list[Level], scores: np.ndarray) -> dict[str, float]:
        # Episodes that completed inside the rollout, the usual RL logging window: short episodes
        # complete more often than time-outs, so these read higher than whole-episode play (the
        # eval/ metrics) while the student is poor; compare students on eval/, not on these.
        rows = rollout.complete_episodes()
        rets = rollout.ep_return[rows]
        m = np.array([o.metrics for o in owners], dtype=np.float64)
        out = {
            f"levels/{kind}/walls": float(m[:, 0].mean()),
            f"levels/{kind}/shortest_path": _finite_mean(m[:, 1]),
            f"levels/{kind}/solvable": float(m[:, 2].mean()),
            f"levels/{kind}/lava": float(m[:, 3].mean()),
            f"levels/{kind}/score": _finite_mean(scores),
            f"student/{kind}_return": float(rets.mean()) if len(rets) else float("nan"),
            f"student/{kind}_solved": float((rets > 0).mean()) if len(rets) else float("nan"),
        }
        return out

    def _population_metrics(self) -> dict[str, float]:
        pop = self.population
        filled = np.flatnonzero(pop.filled)
        out = {"population/size": float(len(filled))}
        if len(filled):
            record = self.stats.compile([pop.individuals[i] for i in filled])
            for chapter, values in record.items():
                for stat, v in values.items():
                    out[f"population/{chapter}_{stat}"] = float(v)
            out["population/staleness_mean"] = float(pop.staleness[filled].mean())
        return out

    def top_levels(self, k: int) -> list[Level]:
        """The k highest-fitness levels in the population."""
        filled = np.flatnonzero(self.population.filled)
        order = filled[np.argsort(-self.population.scores[filled], kind="stable")[:k]]
        return [self.population.individuals[i] for i in order]

    # ----------------------------------------------------------------- checkpoint state
    def state_dict(self) -> dict:
        """Everything needed to continue exactly (see :mod:`evo_ued.checkpoint`)."""
        from .checkpoint import capture_rng
        from .individual import lineage

        return {
            "student": self.student.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "population": self.population.state_dict(),
            "rng": capture_rng(self.rng, self.torch_gen),
            "counters": {"updates": self.updates, "cycles": self.cycles, "env_steps": self.env_steps,
                         "next_uid": self.next_uid},
            "logbook": [dict(r) for r in self.logbook],
            "halloffame": [{"level": ind.to_text(), "fitness": float(ind.fitness.values[0]),
                            "scored_at": int(getattr(ind, "scored_at", -1)), **lineage(ind)}
                           for ind in self.halloffame],
        }

    def load_state_dict(self, state: dict) -> None:
        from .checkpoint import restore_rng
        from .individual import make_individual

        self.student.load_state_dict(state["student"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.population.load_state_dict(state["population"])
        for ind in self.population.individuals:
            if ind is not None:
                ind.metrics = level_metrics(ind)
        restore_rng(state["rng"], self.rng, self.torch_gen)
        c = state["counters"]
        self.updates, self.cycles, self.env_steps, self.next_uid = (
            int(c["updates"]), int(c["cycles"]), int(c["env_steps"]), int(c["next_uid"]))
        self.logbook = tools.Logbook()
        for rec in state["logbook"]:
            self.logbook.record(**rec)
        self.halloffame.clear()
        hof = []
        for entry in state["halloffame"]:
            ind = make_individual(Level.from_text(entry["level"]), entry["uid"], entry["parent"],
                                  entry["generation"], entry["born"])
            ind.fitness.values = (entry["fitness"],)
            ind.scored_at = entry["scored_at"]
            hof.append(ind)
        self.halloffame.update(hof)


def _plugin(lookup: Callable, spec: str, wrap: Callable) -> Callable:
    """The registered function for ``spec``; a user ``module:function`` comes wrapped in its contract check."""
    fn = lookup(spec)
    return wrap(fn, spec) if is_user_plugin(spec) else fn
