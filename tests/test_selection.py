"""Selection as registries: the built-ins, user plugins checked by name, DEAP's tools on the population."""

import numpy as np
import pytest
from deap import tools

from evo_ued.config import ConfigError, apply_overrides, preset_config, validate
from evo_ued.levels.individual import make_individual
from evo_ued.levels.level import Level
from evo_ued.levels.plugin_checks import PluginError, checked_parents, checked_selection
from evo_ued.evolution.population import Population
from evo_ued.evolution.selection import PARENTS, SELECTIONS, sel_replay


def _population(scores):
    pop = Population(capacity=len(scores) + 2)
    inds = [make_individual(Level.empty(9, goal=(7, 7), agent=(1 + i % 6, 1 + i // 6)), uid=i + 1)
            for i in range(len(scores))]
    pop.curate(inds, np.asarray(scores, dtype=float))
    return pop, inds


def test_builtin_names():
    assert SELECTIONS.names() == ["rank_staleness"]
    assert PARENTS.names() == ["batch", "easy", "original", "published"]


def test_members_are_a_sequence_deap_selects_from():
    pop, inds = _population([0.3, 0.9, 0.9, 0.1])
    assert list(pop.members) == inds and [m.fitness.values[0] for m in pop.members] == [0.3, 0.9, 0.9, 0.1]
    # selBest: highest fitness first, ties in slot order (what top_levels promised before).
    assert tools.selBest(pop.members, 3) == [inds[1], inds[2], inds[0]]
    picked = sel_replay(pop, 50, np.random.default_rng(0))
    assert all(any(p is m for m in pop.members) for p in picked)


def test_a_user_selection_is_checked_by_name():
    pop, inds = _population([0.3, 0.9])
    rng = np.random.default_rng(0)
    short = checked_selection(lambda population, k, rng: list(population.members)[:1], "mine:short")
    with pytest.raises(PluginError, match=r"selection 'mine:short' returned 1 individuals; it must return a list of 3$"):
        short(pop, 3, rng)
    stranger = Level.empty(9, goal=(7, 7), agent=(3, 3))
    alien = checked_selection(lambda population, k, rng: [stranger] * k, "mine:alien")
    with pytest.raises(PluginError, match="not in the population"):
        alien(pop, 2, rng)
    broken = checked_selection(lambda population, k, rng: 1 / 0, "mine:broken")
    with pytest.raises(PluginError, match="selection 'mine:broken' raised ZeroDivisionError"):
        broken(pop, 2, rng)
    ok = checked_selection(lambda population, k, rng: [population.members[-1]] * k, "mine:ok")
    assert ok(pop, 2, rng) == [inds[1], inds[1]]


def test_a_user_parent_choice_must_return_replayed_levels():
    _, inds = _population([0.3, 0.9])
    other = Level.empty(9, goal=(7, 7), agent=(2, 2))
    bad = checked_parents(lambda played, scores, rollout, k: [other] * k, "mine:bad")
    with pytest.raises(PluginError, match="parents 'mine:bad' returned an individual that is not among the replayed"):
        bad(inds, np.zeros(2), None, 4)


@pytest.mark.parametrize("key,value,known", [("selection", "tournament", "rank_staleness"),
                                             ("parents", "hardest", "batch, easy, original, published")])
def test_unknown_names_are_one_line_errors_listing_the_known(key, value, known):
    cfg = apply_overrides(preset_config("accel"), {key: value}, "test")
    with pytest.raises((ConfigError, ValueError), match=f"unknown {key} '{value}'; known: {known}"):
        validate(cfg)
