"""The env's rewards: their definitions and the best return a level allows under each.

``minigrid``: ``1 - 0.9 t / max_steps`` on reaching the goal after t actions, else 0 (MiniGrid's own).
``lava_paper`` (the paper's lava setting): +1 on the goal step, ``LAVA_PAPER_STEP`` on every other step,
lava and time-out steps included.
"""

from __future__ import annotations

from evo_ued.levels.level import Level

REWARDS = ("minigrid", "lava_paper")
LAVA_PAPER_STEP = -0.01


def optimal_return(level: Level, max_steps: int, reward: str = "minigrid") -> float:
    """The best achievable undiscounted return within ``max_steps`` on ``level`` under ``reward``.

    ``minigrid``: ``1 - 0.9 * t / max_steps`` for the fewest goal actions t, 0 if the goal cannot be
    reached in time. ``lava_paper``: the best of reaching the goal (``1 - 0.01 (t - 1)``), dying in the
    nearest lava after t' actions (``-0.01 t'``) and timing out (``-0.01 max_steps``): with a long
    horizon or no way to the goal an early death is the optimum."""
    t = level.optimal_steps()
    reachable = t is not None and t <= max_steps
    if reward == "minigrid":
        return 1.0 - 0.9 * t / max_steps if reachable else 0.0
    if reward != "lava_paper":
        raise ValueError(f"unknown reward '{reward}'; allowed: {', '.join(REWARDS)}")
    step = -LAVA_PAPER_STEP
    options = [-step * max_steps]
    if reachable:
        options.append(1.0 - step * (t - 1))
    t_lava = level.fewest_actions_onto(level.lava) if level.lava.any() else None
    if t_lava is not None and t_lava <= max_steps:
        options.append(-step * t_lava)
    return max(options)
