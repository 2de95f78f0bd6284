"""Level variation operators (installed as ``evo_ued.operators``).

Operators follow DEAP's mutation contract, ``op(individual, rng, **kw) -> (individual,)``, in place,
never touching the fitness; editors apply several of them. Both are looked up by name or
``module:function`` through :data:`OPERATORS` / :data:`EDITORS`.
"""

from evo_ued.operators.editors import (
                      DEFAULT_OPERATORS,
                      EDITORS,
                      edit,
                      edit_flip,
                      edit_original,
                      edit_paper,
                      get_editor,
                      resolve_operators,
)
from evo_ued.operators.mutation import (
                      OPERATORS,
                      add,
                      add_cell,
                      add_lava,
                      get_operator,
                      move_agent,
                      move_goal,
                      remove,
                      remove_cell,
                      remove_lava,
)

__all__ = [
    "OPERATORS", "EDITORS", "DEFAULT_OPERATORS", "get_operator", "get_editor", "resolve_operators",
    "add", "remove", "add_cell", "remove_cell", "move_goal", "move_agent", "add_lava", "remove_lava",
    "edit", "edit_flip", "edit_original", "edit_paper",
]
