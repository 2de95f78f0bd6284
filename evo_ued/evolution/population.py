"""Robust PLR's level buffer as an evolutionary population of :mod:`evo_ued.levels.individual` individuals.

K slots held in numpy arrays (score, staleness counter, highest return seen, filled mask) plus the
individuals in a list and a dict from ``Level.key()`` to slot for exact-duplicate detection.

Replay distribution (dcd ``LevelSampler.sample_weights``): ``P = (1 - rho) P_S + rho P_C`` over filled
slots, with ``P_S`` from rank prioritisation ``h_i = rank_i^(-1/beta)`` (rank 1 = highest score; ties
go to the lower slot index) and ``P_C`` proportional to the staleness counters (uniform if all are 0).

Curation (``curate``): a level with a finite score enters while the buffer is not full; once full it
replaces the slot with the lowest replay probability iff its score is >= that slot's score. An exact
duplicate of a stored level is not stored twice: the stored entry gets the new score, its highest
return is raised and its staleness reset (it has just been played). A newly admitted level starts with
staleness 0 (the original starts it at the number of levels staged since it was, 0..31 in one cycle).
Stored individuals are the objects passed in (not copies): clone before editing one.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from evo_ued.levels.individual import LINEAGE_FIELDS, make_individual, set_fitness
from evo_ued.levels.level import Level

REPLAY_SCHEDULES = ("proportionate", "constant")


class Population:
    """A fixed-capacity level buffer with rank + staleness replay and regret-based admission."""

    def __init__(self, capacity: int = 4000, beta: float = 0.3, staleness_coef: float = 0.3,
                 min_fill: float = 0.5, replay_prob: float = 0.8, schedule: str = "proportionate") -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        if not beta > 0:
            raise ValueError(f"beta (rank temperature) must be > 0, got {beta}")
        for name, v in (("staleness_coef", staleness_coef), ("min_fill", min_fill), ("replay_prob", replay_prob)):
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {v}")
        self.capacity = int(capacity)
        self.beta = float(beta)
        self.staleness_coef = float(staleness_coef)
        self.min_fill = float(min_fill)
        self.replay_prob = float(replay_prob)
        if schedule not in REPLAY_SCHEDULES:
            raise ValueError(f"unknown replay schedule {schedule!r}; allowed: {', '.join(REPLAY_SCHEDULES)}")
        self.schedule = schedule
        k = self.capacity
        self.scores = np.zeros(k, dtype=np.float64)
        self.staleness = np.zeros(k, dtype=np.int64)
        self.max_returns = np.full(k, -np.inf)
        self.filled = np.zeros(k, dtype=bool)
        self.individuals: list[Level | None] = [None] * k
        self._slot_of: dict[bytes, int] = {}
        # h(rank) for every possible rank, so a rank array turns into weights with one lookup.
        self._h = np.arange(1, k + 1, dtype=np.float64) ** (-1.0 / self.beta)

    # ------------------------------------------------------------------ accessors
    def __len__(self) -> int:
        return len(self._slot_of)

    @property
    def fill(self) -> float:
        """Fraction of slots filled."""
        return len(self._slot_of) / self.capacity

    @property
    def full(self) -> bool:
        return len(self._slot_of) == self.capacity

    @property
    def members(self) -> tuple[Level, ...]:
        """The stored individuals in slot order, each with its current score as fitness: a sequence
        DEAP's selection tools take as is (``tools.selTournament(pop.members, k, 3)``)."""
        return tuple(self.individuals[s] for s in self.filled_slots())

    def max_returns_of(self, individuals: Sequence[Level]) -> np.ndarray:
        """The highest return seen on each individual's level; -inf for one not stored."""
        out = np.full(len(individuals), -np.inf)
        for i, ind in enumerate(individuals):
            slot = self.slot_of(ind)
            if slot is not None:
                out[i] = self.max_returns[slot]
        return out

    def filled_slots(self) -> np.ndarray:
        return np.flatnonzero(self.filled)

    def slot_of(self, level: Level) -> int | None:
        """The slot holding a level with ``level``'s exact content, or None."""
        return self._slot_of.get(level.key())

    def __getitem__(self, slot: int) -> Level:
        ind = self.individuals[slot]
        if ind is None:
            raise IndexError(f"slot {slot} is empty")
        return ind

    def lineage_arrays(self) -> dict[str, np.ndarray]:
        """``uid``, ``parent`` (-1 = none), ``generation``, ``born`` per slot (-1 on empty slots)."""
        out = {f: np.full(self.capacity, -1, dtype=np.int64) for f in LINEAGE_FIELDS}
        for s in self.filled_slots():
            ind = self.individuals[s]
            for f in LINEAGE_FIELDS:
                v = getattr(ind, f, None)
                out[f][s] = -1 if v is None else int(v)
        return out

    # ------------------------------------------------------------------ replay distribution
    def _ranks(self) -> np.ndarray:
        """Rank (1 = best) of every filled slot among the filled ones; 0 on empty slots."""
        ranks = np.zeros(self.capacity, dtype=np.int64)
        slots = self.filled_slots()
        order = np.argsort(-self.scores[slots], kind="stable")
        ranks[slots[order]] = np.arange(1, slots.size + 1)
        return ranks

    def _score_weights(self, ranks: np.ndarray) -> np.ndarray:
        p = np.zeros(self.capacity)
        f = self.filled
        p[f] = self._h[ranks[f] - 1]
        return p / p.sum()

    def _staleness_weights(self) -> np.ndarray:
        p = np.where(self.filled, self.staleness, 0).astype(np.float64)
        total = p.sum()
        if total > 0:
            return p / total
        return self.filled / self.filled.sum()

    def _weights(self, score_part: np.ndarray) -> np.ndarray:
        """The one replay formula, ``P = (1 - rho) P_S + rho P_C``, given ``(1 - rho) P_S`` (constant
        while scores are: sampling computes it once per batch)."""
        return score_part + self.staleness_coef * self._staleness_weights()

    def _score_part(self, ranks: np.ndarray) -> np.ndarray:
        return (1.0 - self.staleness_coef) * self._score_weights(ranks)

    def weights(self) -> np.ndarray:
        """The replay distribution over all K slots (zero on empty slots)."""
        if not self.filled.any():
            return np.zeros(self.capacity)
        return self._weights(self._score_part(self._ranks()))

    def sample_replay(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` slots drawn one at a time from :meth:`weights`; after each draw every filled slot's
        staleness grows by 1 and the drawn slot's is reset to 0."""
        if not self.filled.any():
            raise ValueError("cannot sample replay levels from an empty population")
        # Scores do not change between draws, so the rank term is computed once.
        p_s = self._score_part(self._ranks())
        out = np.empty(n, dtype=np.int64)
        for i in range(n):
            cdf = np.cumsum(self._weights(p_s))
            slot = min(int(np.searchsorted(cdf, rng.random() * cdf[-1], side="right")), self.capacity - 1)
            while not self.filled[slot]:  # float round-off at the top of the cdf
                slot -= 1
            out[i] = slot
            self.staleness[self.filled] += 1
            self.staleness[slot] = 0
        return out

    def replay_decision(self, rng: np.random.Generator) -> bool:
        """False until ``fill >= min_fill``, then ``U < min(fill, replay_prob)`` (Robust PLR's
        "proportionate" schedule) or ``U < replay_prob`` (``constant``, JaxUED's)."""
        fill = self.fill
        if fill < self.min_fill or fill == 0.0:
            return False
        p = self.replay_prob if self.schedule == "constant" else min(fill, self.replay_prob)
        return bool(rng.random() < p)

    # ------------------------------------------------------------------ curation
    def curate(self, individuals: Sequence[Level], scores: np.ndarray, max_returns: np.ndarray | None = None,
               now: int | None = None) -> np.ndarray:
        """Offer scored levels to the population, in order; returns a bool mask: True where the level is
        now stored with this score (newly admitted, or an exact duplicate refreshed). Levels with a
        non-finite score (no complete episode) are rejected. ``now`` (student update count) sets
        ``born`` on individuals that lack it.

        Once full, each offer needs the argmin of the replay probability, which changes after every
        replacement. Rather than re-sorting per offer, the ranks are sorted once per call and then
        updated in O(K) per change (a changed slot leaves its old place and enters its new one, so only
        ranks between shift by one); the argmin itself is one O(K) pass. The result is identical to
        recomputing :meth:`weights` before each offer (tested).
        """
        n = len(individuals)
        scores = np.asarray(scores, dtype=np.float64).reshape(-1)
        if scores.shape != (n,):
            raise ValueError(f"curate got {n} individuals but {scores.size} scores")
        if np.isnan(scores).any():
            raise ValueError("curate scores contain NaN; use -inf for a level with no complete episode")
        if max_returns is None:
            max_returns = np.full(n, -np.inf)
        max_returns = np.asarray(max_returns, dtype=np.float64).reshape(-1)
        if max_returns.shape != (n,):
            raise ValueError(f"curate got {n} individuals but {max_returns.size} max_returns")
        accepted = np.zeros(n, dtype=bool)
        ranks: np.ndarray | None = None  # valid only once full; kept current by _set_score
        empty = list(np.flatnonzero(~self.filled)[::-1])
        for i, ind in enumerate(individuals):
            score = float(scores[i])
            if not np.isfinite(score):
                continue
            key = ind.key()
            slot = self._slot_of.get(key)
            if slot is not None:
                ranks = self._set_score(slot, score, ranks)
                self.max_returns[slot] = max(self.max_returns[slot], max_returns[i])
                self.staleness[slot] = 0
                self._set_fitness(self.individuals[slot], score)
                accepted[i] = True
                continue
            if empty:
                slot = int(empty.pop())
                self.filled[slot] = True
                ranks = None
            else:
                if ranks is None:
                    ranks = self._ranks()
                slot = int(np.argmin(self._weights(self._score_part(ranks))))
                if score < self.scores[slot]:
                    continue
                del self._slot_of[self.individuals[slot].key()]
            ranks = self._set_score(slot, score, ranks)
            self.staleness[slot] = 0
            self.max_returns[slot] = max_returns[i]
            self.individuals[slot] = ind
            self._slot_of[key] = slot
            if now is not None and getattr(ind, "born", None) is None:
                ind.born = int(now)
            self._set_fitness(ind, score)
            accepted[i] = True
        return accepted

    def _set_score(self, slot: int, score: float, ranks: np.ndarray | None) -> np.ndarray | None:
        """Set one slot's score, keeping ``ranks`` (if given) equal to :meth:`_ranks`."""
        if ranks is not None:
            s, idx, f = self.scores, np.arange(self.capacity), self.filled
            # "a precedes b": higher score, or equal score and lower slot (the stable-sort order).
            ranks -= f & ((self.scores[slot] > s) | ((self.scores[slot] == s) & (slot < idx)))
            self.scores[slot] = score
            ranks += f & ((score > s) | ((score == s) & (slot < idx)))
            others = f.copy()
            others[slot] = False
            ranks[slot] = 1 + np.count_nonzero(others & ((s > score) | ((s == score) & (idx < slot))))
        else:
            self.scores[slot] = score
        return ranks

    @staticmethod
    def _set_fitness(ind: Level, score: float) -> None:
        if getattr(ind, "fitness", None) is not None:  # plain Levels (tests, tools) carry no fitness
            set_fitness(ind, score)

    def update_scores(self, slots: np.ndarray, scores: np.ndarray, max_returns: np.ndarray | None = None) -> None:
        """New scores for stored slots (e.g. after a replay rollout; the last of repeated slots wins).
        Non-finite scores (no complete episode) keep the old score; max returns only ever rise."""
        slots = np.asarray(slots, dtype=np.int64).reshape(-1)
        scores = np.asarray(scores, dtype=np.float64).reshape(-1)
        if scores.shape != slots.shape:
            raise ValueError(f"update_scores got {slots.size} slots but {scores.size} scores")
        if slots.size and (slots.min() < 0 or slots.max() >= self.capacity or not self.filled[slots].all()):
            raise ValueError(f"update_scores slots must be filled slots in [0, {self.capacity})")
        if np.isnan(scores).any():
            raise ValueError("update_scores scores contain NaN; use -inf for no complete episode")
        ok = np.isfinite(scores)
        self.scores[slots[ok]] = scores[ok]
        if max_returns is not None:
            max_returns = np.asarray(max_returns, dtype=np.float64).reshape(-1)
            if max_returns.shape != slots.shape:
                raise ValueError(f"update_scores got {slots.size} slots but {max_returns.size} max_returns")
            np.maximum.at(self.max_returns, slots, max_returns)
        for s in np.unique(slots[ok]):
            self._set_fitness(self.individuals[s], float(self.scores[s]))

    def rescore(self, individuals: Sequence[Level], scores: np.ndarray, max_returns: np.ndarray) -> None:
        """:meth:`update_scores` for the stored ones among ``individuals`` (a replay rollout's levels)."""
        slots = np.array([-1 if (s := self.slot_of(ind)) is None else s for ind in individuals], dtype=np.int64)
        ok = np.isfinite(scores) & (slots >= 0)
        self.update_scores(slots[ok], scores[ok], max_returns[ok])

    def staleness_mean(self) -> float:
        """Mean staleness counter of the stored levels (NaN when empty)."""
        return float(self.staleness[self.filled].mean()) if self.filled.any() else float("nan")

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        """Plain arrays, numbers and level texts (no pickled objects): safe to save with ``np.savez``/JSON."""
        lin = self.lineage_arrays()
        return {
            "capacity": self.capacity, "beta": self.beta, "staleness_coef": self.staleness_coef,
            "min_fill": self.min_fill, "replay_prob": self.replay_prob,
            "scores": self.scores.copy(), "staleness": self.staleness.copy(),
            "max_returns": self.max_returns.copy(), "filled": self.filled.copy(),
            "levels": [ind.to_text() if ind is not None else "" for ind in self.individuals],
            **{f"lineage_{k}": v for k, v in lin.items()},
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore from :meth:`state_dict` (levels rebuilt as individuals with their lineage)."""
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"checkpoint capacity {int(state['capacity'])} differs from this population's {self.capacity}")
        self.__init__(self.capacity, float(state["beta"]), float(state["staleness_coef"]),
                      float(state["min_fill"]), float(state["replay_prob"]), self.schedule)
        self.scores[:] = state["scores"]
        self.staleness[:] = state["staleness"]
        self.max_returns[:] = state["max_returns"]
        self.filled[:] = state["filled"]
        for s in self.filled_slots():
            parent = int(state["lineage_parent"][s])
            ind = make_individual(Level.from_text(str(state["levels"][s])), uid=int(state["lineage_uid"][s]),
                                  parent=None if parent < 0 else parent,
                                  generation=int(state["lineage_generation"][s]), born=int(state["lineage_born"][s]))
            self._set_fitness(ind, float(self.scores[s]))
            self.individuals[s] = ind
            self._slot_of[ind.key()] = int(s)

