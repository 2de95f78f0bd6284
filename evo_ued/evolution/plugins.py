"""The population loop's plugins, looked up once: the functions a configuration's names stand for.

A name is a built-in or a user's ``module:function``; a user's comes wrapped in its contract check
(:mod:`evo_ued.levels.plugin_checks`), which names the plugin when it breaks the contract. The
configuration check and the loop look names up here and nowhere else; the dry run uses its loop's.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

from evo_ued.common.plugins import split_list
from evo_ued.evolution.selection import get_parents, get_selection
from evo_ued.fitness import get_fitness
from evo_ued.levels.generators import get_generator
from evo_ued.levels.plugin_checks import (
    checked_fitness,
    checked_generator,
    checked_operator,
    checked_parents,
    checked_selection,
    is_user_plugin,
)
from evo_ued.operators import get_operator


class Plugins(NamedTuple):
    generator: Callable
    operators: tuple[Callable, ...]   # one per name of --operators, in its order
    selection: Callable
    parents: Callable
    fitness: Callable


def resolve_plugins(generator: str, operators: str, selection: str, parents: str, fitness: str) -> Plugins:
    """The functions the names stand for; a ValueError (one line, from the registry) for an unknown name
    or a plugin that cannot be imported."""
    return Plugins(_plugin(get_generator, generator, checked_generator),
                   tuple(_plugin(get_operator, o, checked_operator) for o in split_list(operators)),
                   _plugin(get_selection, selection, checked_selection),
                   _plugin(get_parents, parents, checked_parents),
                   _plugin(get_fitness, fitness, checked_fitness))


def plugins_of(cfg: Any) -> Plugins:
    """:func:`resolve_plugins` for a configuration's names (a RunConfig, whose layer is above this one)."""
    return resolve_plugins(cfg.generator, cfg.operators, cfg.selection, cfg.parents, cfg.fitness)


def _plugin(lookup: Callable, spec: str, wrap: Callable) -> Callable:
    fn = lookup(spec)
    return wrap(fn, spec) if is_user_plugin(spec) else fn
