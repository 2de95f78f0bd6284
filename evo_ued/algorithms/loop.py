"""The generational loop of Algorithm 1: ACCEL, Robust PLR, PLR and DR are one loop switched by config.

One *cycle*:
- replay decision (none until the population is ``min_fill`` full, then with probability min(fill, p));
- "new": generate a batch, roll it out with the gradient stopped (or train on it: PLR, DR), score, curate;
- "replay": select a batch, roll out, PPO update, re-score the replayed levels; with editing (ACCEL),
  choose parents, mutate clones, roll the children out with the gradient stopped, score, curate.

Budgets count student gradient updates. The start direction is redrawn whenever a level is loaded,
as in the original code (``start_direction`` keep plays the level's own, as JaxUED).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import time
from typing import Callable, NamedTuple

import numpy as np
import torch
from deap import base, tools

from evo_ued.algorithms.checkpoint import (
    capture_rng,
    halloffame_state,
    logbook_state,
    restore_halloffame,
    restore_logbook,
    restore_rng,
)
from evo_ued.algorithms.contract import AlgorithmError, CycleStats, Description
from evo_ued.algorithms.learner import Learner, seed_all
from evo_ued.config import OPERATORS_EDITOR, RunConfig, block_tile, drawn_operators, replay_needs
from evo_ued.envs import BatchedMaze
from evo_ued.envs.rollout import Rollout
from evo_ued.evolution.plugins import plugins_of
from evo_ued.evolution.population import Population
from evo_ued.evolution.records import (
    flat_records,
    level_metrics,
    level_record,
    metrics,
    population_record,
    population_statistics,
)
from evo_ued.fitness import FitnessContext
from evo_ued.levels.individual import clone_child, make_individual, set_fitness
from evo_ued.levels.level import Level
from evo_ued.levels.plugin_checks import PluginError, check_scores
from evo_ued.operators import EDITORS
from evo_ued.student.collect import Refill
from evo_ued.student.learned_editor import LearnedEditor

# Cycles without a student update in which the population did not grow, below min_fill, before the
# loop gives up: a sound run grows the population every few cycles until replay starts.
STALL_CYCLES = 50


class Step(NamedTuple):
    """What a cycle's step hands the template: the levels it played (scored ones join the hall of
    fame), their scores (the livelock guard's evidence) and the number of levels evaluated."""
    played: list[Level]
    scores: np.ndarray
    nevals: int


class LivelockError(AlgorithmError):
    """The loop can make no progress (no update and no population growth); one line naming the cause."""


class Loop:
    """The evolutionary UED loop; owns the student, the population and every random stream.

    The parts a researcher swaps are the toolbox's verbs (DEAP's convention), each the configured
    plugin: ``generate`` (a new level), ``edit_level`` (the editor), ``select`` (replay levels),
    ``select_parents`` and ``fitness``; register another function under a verb's name to swap it.
    :meth:`cycle` is the template of one generation: a subclass overrides its steps, ``decide``
    (replay or new), ``replay_step`` and ``new_step``, and keeps the framework's part (hall of fame,
    livelock guard, logbook row, perf metrics). The loop's own parts are methods too: ``individual``
    (a new generated level with its lineage), ``play`` (a student rollout), ``evaluate`` (fitness onto
    the individuals), ``train`` (a PPO update), ``clone``, ``mutate``, ``edit`` and ``curate``; a
    subclass overrides them.

    ``cfg`` must be valid (:func:`evo_ued.config.validate`; :func:`evo_ued.experiments.run.run` checks it once)."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        torch.set_num_threads(cfg.threads)
        self.rng, self.torch_gen = seed_all(cfg.seed)
        self.learner = Learner(cfg)
        self.student, self.optimizer = self.learner.student, self.learner.optimizer
        self.population = Population(capacity=cfg.capacity, beta=cfg.rank_temperature,
                                     staleness_coef=cfg.staleness_coef, min_fill=cfg.min_fill,
                                     replay_prob=cfg.replay_prob, schedule=cfg.replay_schedule)
        self._stall = {"cycles": 0, "size": 0, "scored": False}
        self.plugins = plugins_of(cfg)
        self.toolbox = self._toolbox()
        # After the student: its initial weights do not depend on the editor.
        self.editor = (LearnedEditor(cfg.grid_size, cfg.num_edits, block_tile(cfg), cfg.ppo, self.rng,
                                     self.student.device) if cfg.edit_levels and cfg.editor == "learned" else None)
        self.updates = 0
        self.cycles = 0
        self.env_steps = 0
        self.next_uid = 1
        self.logbook = tools.Logbook()
        self.halloffame = tools.HallOfFame(64)
        self.stats = population_statistics()
        first = [self.toolbox.generate() for _ in range(cfg.num_envs)]
        self.env = BatchedMaze(first, view_size=cfg.view_size, max_steps=cfg.max_steps, seed=cfg.seed,
                               observation=cfg.observation, reward=cfg.reward)

    # ----------------------------------------------------------------- one cycle (Algorithm 1)
    def cycle(self) -> CycleStats:
        """One generation; the template method, which a subclass does not override (it overrides the
        steps). :meth:`decide` names the kind, :meth:`replay_step` or :meth:`new_step` does the
        generation's work and fills the cycle's record; the framework then updates the hall of fame,
        counts the cycle, runs the livelock guard, records the population, writes the logbook row and
        returns ``metrics(record)`` with the perf metrics."""
        t0, steps0, updates0 = time.perf_counter(), self.env_steps, self.updates
        record: dict[str, dict] = {}
        kind = self.decide()
        steps = {"replay": self.replay_step, "new": self.new_step}
        if kind not in steps:  # a subclass's decide(): a typo would otherwise run the other step silently
            raise AlgorithmError(f"{type(self).__name__}.decide() returned {kind!r}; it returns one of "
                                 f"{', '.join(map(repr, steps))}")
        step = steps[kind](record)
        # Read off the update counter rather than asked of the step, so the guard sees every update.
        trained = self.updates > updates0
        self.halloffame.update([ind for ind in step.played if ind.fitness.valid])
        self.cycles += 1
        self._check_progress(trained, step.scores)
        dt = time.perf_counter() - t0
        record["population"] = population_record(self.stats, self.population.members,
                                                 self.population.staleness_mean())
        self.logbook.record(gen=self.cycles, nevals=step.nevals, updates=self.updates, kind=kind, **record)
        out = metrics(record)
        out.update({"perf/env_steps_per_s": (self.env_steps - steps0) / dt, "perf/cycle_seconds": dt,
                    "perf/env_steps": float(self.env_steps), "loop/replay": float(kind == "replay"),
                    "loop/cycles": float(self.cycles)})
        return CycleStats(kind, trained, out)

    def decide(self) -> str:
        """The cycle's kind, "replay" or "new": no replay until the population is ``min_fill`` full,
        then replay with probability min(fill, p)."""
        return "replay" if self.cfg.replay_prob > 0 and self.population.replay_decision(self.rng) else "new"

    def replay_step(self, record: dict[str, dict]) -> Step:
        """Train on selected levels and re-score them (chapters ``student``, ``replay``); with editing
        (ACCEL), edit them too (``edited``, and ``editor`` for the learned editor)."""
        cfg = self.cfg
        rollout, played = self.play(self.toolbox.select(self.population, cfg.num_envs), self.replay_refill(),
                                    for_training=True)
        scores, max_returns = self.evaluate(rollout, played, replayed=True)
        record["student"] = self.train(rollout)
        self.population.rescore(played, scores, max_returns)
        record["replay"] = level_record(rollout, played, scores)
        nevals = len(played)
        if cfg.edit_levels:
            children, record["edited"] = self.edit(self.toolbox.select_parents(played, scores, rollout, cfg.num_envs))
            nevals += len(children)
            if self.editor is not None:
                record["editor"] = self.editor.stats
        return Step(played, scores, nevals)

    def new_step(self, record: dict[str, dict]) -> Step:
        """Play a batch of generator levels (training on them when ``train_on_new``: PLR, DR), score
        and curate them (chapters ``new``, and ``student`` when trained)."""
        cfg = self.cfg
        rollout, played = self.play([self.individual() for _ in range(cfg.num_envs)], self.new_refill(),
                                    for_training=cfg.train_on_new)
        scores, max_returns = self.evaluate(rollout, played, replayed=False)
        if cfg.train_on_new:
            record["student"] = self.train(rollout)
        accepted = self.curate(played, scores, max_returns)
        record["new"] = level_record(rollout, played, scores, accepted)
        return Step(played, scores, len(played))

    def edit(self, parents: list[Level]) -> tuple[list[Level], dict[str, float]]:
        """ACCEL's editing step: mutate clones of ``parents``, play the children with the gradient
        stopped, score and curate them; returns the children and their ``edited`` record. The learned
        editor edits the whole batch in one episode and learns from the children's scores (its
        statistics: ``self.editor.stats``)."""
        if self.editor is None:
            rollout, children = self.play([self.mutate(self.clone(p)) for p in parents])
        else:
            batch = [self.clone(p) for p in parents]
            self.editor.edit(batch, self.torch_gen)
            rollout, children = self.play([self._checked_child(c, "learned") for c in batch])
        scores, max_returns = self.evaluate(rollout, children, replayed=False)
        if self.editor is not None:
            score_of = {id(c): s for c, s in zip(children, scores)}
            self.editor.learn(np.array([score_of.get(id(c), -np.inf) for c in batch]))
        accepted = self.curate(children, scores, max_returns)
        self.halloffame.update([c for c in children if c.fitness.valid])
        return children, level_record(rollout, children, scores, accepted)

    # ----------------------------------------------------------------- the toolbox and the steps
    def _toolbox(self) -> base.Toolbox:
        cfg = self.cfg
        tb = base.Toolbox()
        tb.register("generate", self.plugins.generator, self.rng, size=cfg.grid_size)
        if cfg.editor == OPERATORS_EDITOR:
            tb.register("edit_level", EDITORS[cfg.editor], rng=self.rng, operators=list(self.plugins.operators),
                        num_edits=cfg.num_edits)
        elif cfg.editor != "learned":  # the learned editor edits a whole batch (self.editor)
            tb.register("edit_level", EDITORS[cfg.editor], rng=self.rng, num_edits=cfg.num_edits)
        tb.register("select", self.plugins.selection, rng=self.rng)
        tb.register("select_parents", self.plugins.parents)
        tb.register("fitness", self.plugins.fitness)
        return tb

    def individual(self) -> Level:
        """A generator level as a new individual (no parent), its level statistics cached."""
        ind = make_individual(self.toolbox.generate(), self._take_uid(), born=self.updates)
        ind.metrics = level_metrics(ind)
        return ind

    def clone(self, parent: Level) -> Level:
        return clone_child(parent, self._take_uid(), born=self.updates)

    def _take_uid(self) -> int:
        self.next_uid += 1
        return self.next_uid - 1

    def mutate(self, child: Level) -> Level:
        """Edit ``child`` in place with the configured editor; the result must be a valid level."""
        self.toolbox.edit_level(child)
        return self._checked_child(child, f"{self.cfg.editor!r} (operators {self.cfg.operators!r})")

    def _checked_child(self, child: Level, editor: str) -> Level:
        """``child`` after an edit, validated (PluginError naming ``editor``), its metrics cached."""
        try:
            child.validate()
        except ValueError as exc:
            raise PluginError(f"editor {editor} made an invalid level: {exc}") from None
        child.metrics = level_metrics(child)
        return child

    def _play_copy(self, level: Level) -> Level:
        """A plain Level to load into the env, its start direction redrawn (as the original) or kept."""
        direction = level.agent_dir if self.cfg.start_direction == "keep" else int(self.rng.integers(4))
        return Level(level.walls, level.goal, level.agent, direction, level.lava)

    def play(self, individuals: list[Level], refill: Callable[[int], list[Level]] | None = None,
             for_training: bool = False) -> tuple[Rollout, list[Level]]:
        """Roll the student out on ``individuals`` (one per env). When an env's episode ends,
        ``refill(k)`` gives the k individuals for the k envs that finished (:meth:`replay_refill`,
        :meth:`new_refill`); None: each env replays its level until the rollout ends. ``for_training``:
        :meth:`train` follows on this rollout. Returns the rollout and, per rollout level, its individual."""
        pool = list(individuals)  # each level is tagged with its individual's position in the pool
        self.env.set_levels(np.arange(len(pool)), [self._play_copy(ind) for ind in pool], tags=np.arange(len(pool)))
        on_end: Callable | None = None
        if refill is not None:
            def on_end(env_idx: np.ndarray) -> Refill:
                picks = refill(len(env_idx))
                tags = list(range(len(pool), len(pool) + len(picks)))
                pool.extend(picks)
                return Refill([self._play_copy(ind) for ind in picks], tags)
        rollout = self.learner.rollout(self.env, self.torch_gen, on_end, for_training)
        self.env_steps += rollout.num_steps * rollout.num_envs
        return rollout, [pool[t] for t in rollout.level_tags]

    def replay_refill(self) -> Callable[[int], list[Level]] | None:
        """The refill of a replay rollout: fresh replay levels with ``replay_refill`` draw, else None."""
        if self.cfg.replay_refill != "draw":
            return None
        return lambda k: self.toolbox.select(self.population, k)

    def new_refill(self) -> Callable[[int], list[Level]] | None:
        """The refill of a rollout of new levels: fresh generator levels with ``new_refill`` draw, else None."""
        if self.cfg.new_refill != "draw":
            return None
        return lambda k: [self.individual() for _ in range(k)]

    def evaluate(self, rollout: Rollout, played: list[Level], replayed: bool) -> tuple[np.ndarray, np.ndarray]:
        """Fitness per played level, written onto each scored individual, and the highest return seen
        (stored levels: since they were stored; new and edited levels: in this rollout)."""
        rows = rollout.complete_episodes()
        ep_max = np.full(len(rollout.levels), -np.inf)
        np.maximum.at(ep_max, rollout.ep_level[rows], rollout.ep_return[rows])
        stored = self.population.max_returns_of(played) if replayed else np.full(len(played), -np.inf)
        max_returns = np.maximum(stored, ep_max)
        ctx = FitnessContext(gamma=self.cfg.ppo.gamma, lam=self.cfg.ppo.gae_lambda,
                             max_steps=self.cfg.max_steps, max_returns=max_returns,
                             reward=self.cfg.reward)
        scores = check_scores(self.toolbox.fitness(rollout, ctx), len(rollout.levels), self.cfg.fitness,
                              self.updates)
        for ind, s in zip(played, scores):
            if np.isfinite(s):
                set_fitness(ind, s)
                ind.scored_at = self.updates
        return scores, max_returns

    def train(self, rollout: Rollout) -> dict[str, float]:
        """One PPO update on ``rollout`` (the last one played ``for_training`` reuses its acting pass)."""
        stats = self.learner.train(rollout, self.updates + 1)
        self.updates += 1
        return stats

    def curate(self, individuals: list[Level], scores: np.ndarray, max_returns: np.ndarray) -> np.ndarray:
        """Offer the scored individuals to the population; True where one was stored."""
        ok = np.isfinite(scores)
        accepted = np.zeros(len(individuals), dtype=bool)
        if ok.any():
            idx = np.flatnonzero(ok)
            accepted[idx] = self.population.curate([individuals[i] for i in idx], scores[idx],
                                                   max_returns[idx], now=self.updates)
        return accepted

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

    def top_levels(self, k: int) -> list[Level]:
        """The k highest-fitness levels in the population (ties: lower slot first)."""
        return tools.selBest(self.population.members, k)

    # ----------------------------------------------------------------- the algorithm contract
    @classmethod
    def display_name(cls, cfg: RunConfig) -> str:
        """ACCEL (editing), DR (never replays), PLR (trains on new levels too) or PLR-robust."""
        if cfg.edit_levels:
            return "ACCEL"
        if cfg.replay_prob == 0:
            return "DR"
        return "PLR" if cfg.train_on_new else "PLR-robust"

    @classmethod
    def describe(cls, cfg: RunConfig) -> Description:
        """Its fitness, generator and editor; the warm-up of a method that trains on replayed levels only
        (silent until the population is ``min_fill`` full: hundreds of cycles at a small --num-envs with
        the paper's capacity); and what its level images show."""
        warmup, note = None, ""
        if cfg.replay_prob > 0 and not cfg.train_on_new:
            warmup = replay_needs(cfg)
            cycles = -(-warmup // cfg.num_envs)
            note = (f"no update before the population holds {warmup} levels (--min-fill {cfg.min_fill} x --capacity "
                    f"{cfg.capacity}): at least {cycles} cycle{'s' * (cycles != 1)} of {cfg.num_envs} new levels")
        shown = "the {n} fittest levels of the population"
        if cfg.replay_prob == 0:
            shown += f" ({cls.display_name(cfg)} trains on new random levels, not on these)"
        return Description(cls.display_name(cfg), fitness=cfg.fitness, generator=cfg.generator,
                           editor=cfg.editor if cfg.edit_levels else "", operators=",".join(drawn_operators(cfg)),
                           warmup_levels=warmup, warmup_note=note, top_levels=shown, score=cfg.fitness)

    @classmethod
    def dry_run(cls, cfg: RunConfig) -> None:
        """Call the configured generator, editor, every operator, the fitness, the parent choice and the
        replay selection on a 2-level batch, as the loop does (a tiny copy of the loop, no gradient
        step), so a broken plugin fails now, by name."""
        small = dataclasses.replace(cfg, num_envs=2, num_steps=min(cfg.num_steps, 32), capacity=max(2, cfg.num_envs),
                                    train_on_new=False, threads=1, act_threads=1,
                                    ppo=dataclasses.replace(cfg.ppo, minibatches=1))
        loop = cls(small)
        loop.cycle()  # the population is empty, so this is a "new" cycle: generate, roll out, score, curate
        if cfg.edit_levels:
            parents = [loop.individual() for _ in range(small.num_envs)]
            for op in loop.plugins.operators if drawn_operators(cfg) else ():  # drawn at random: each once for sure
                op(loop.clone(parents[0]), loop.rng)
            loop.edit(parents)
            # Parent choice on what the loop would give it.
            rollout, played = loop.play(parents)
            scores, _ = loop.evaluate(rollout, played, replayed=False)
            loop.toolbox.select_parents(played, scores, rollout, small.num_envs)
        if cfg.replay_prob > 0:  # every preset that replays selects, editing or not
            if not len(loop.population):  # a short rollout completes no episode, so nothing was stored yet
                fresh = [loop.individual() for _ in range(small.num_envs)]
                loop.population.curate(fresh, np.arange(len(fresh), dtype=np.float64), now=0)
            loop.toolbox.select(loop.population, small.num_envs)

    def final_artifacts(self) -> dict[str, str]:
        """The population as level files plus a lineage table, the hall of fame and the DEAP logbook."""
        pop = self.population
        buf = io.StringIO()
        writer = csv.writer(buf)
        writer.writerow(["slot", "uid", "parent", "generation", "born", "score", "staleness", "max_return",
                         "last_scored", "walls", "shortest_path", "solvable", "lava"])
        files: dict[str, str] = {}
        for slot in np.flatnonzero(pop.filled):
            ind = pop.individuals[slot]
            writer.writerow([int(slot), ind.uid, "" if ind.parent is None else ind.parent, ind.generation, ind.born,
                             f"{pop.scores[slot]:.6g}", int(pop.staleness[slot]), f"{pop.max_returns[slot]:.6g}",
                             getattr(ind, "scored_at", ""), *ind.metrics])
            files[f"population/levels/{ind.uid}.txt"] = ind.to_text()
        files["population/lineage.csv"] = buf.getvalue()
        # Blocks of level text (lineage and score as header lines) separated by blank lines.
        blocks = []
        for ind in self.halloffame:
            lv = ind.copy()
            lv.meta = {"uid": str(ind.uid), "parent": str(ind.parent), "generation": str(ind.generation),
                       "fitness": f"{ind.fitness.values[0]:.6g}", "scored_at_update": str(getattr(ind, "scored_at", "?"))}
            blocks.append(lv.to_text())
        files["halloffame.txt"] = "\n".join(blocks)
        files["logbook.json"] = json.dumps(logbook_state(self.logbook), default=float)
        flat = tools.Logbook()
        for row in flat_records(self.logbook):
            flat.record(**row)
        files["logbook.txt"] = str(flat)
        return files

    # ----------------------------------------------------------------- checkpoint state
    def state_dict(self) -> dict:
        """Everything needed to continue exactly (see :mod:`evo_ued.algorithms.checkpoint`)."""
        return {
            "student": self.student.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "population": self.population.state_dict(),
            "rng": capture_rng(self.rng, self.torch_gen),
            "counters": {"updates": self.updates, "cycles": self.cycles, "env_steps": self.env_steps,
                         "next_uid": self.next_uid},
            "logbook": logbook_state(self.logbook),
            "halloffame": halloffame_state(self.halloffame),
            **({"editor": self.editor.state_dict()} if self.editor is not None else {}),
        }

    def load_state_dict(self, state: dict) -> None:
        self.student.load_state_dict(state["student"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.population.load_state_dict(state["population"])
        for ind in self.population.members:
            ind.metrics = level_metrics(ind)
        restore_rng(state["rng"], self.rng, self.torch_gen)
        c = state["counters"]
        self.updates, self.cycles, self.env_steps, self.next_uid = (
            int(c["updates"]), int(c["cycles"]), int(c["env_steps"]), int(c["next_uid"]))
        self.logbook = restore_logbook(state["logbook"])
        restore_halloffame(self.halloffame, state["halloffame"])
        if self.editor is not None:
            self.editor.load_state_dict(state["editor"])

