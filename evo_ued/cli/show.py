"""The body of ``evo-ued show LEVEL|NAME``: draw one level to PNG and describe it."""

from __future__ import annotations

import os
import re

from evo_ued.envs.rewards import optimal_return
from evo_ued.levels.heldout import goal_candidates, load_level
from evo_ued.levels.level import DIR_NAMES, Level, LevelError
from evo_ued.levels.render import render_level, save_png

__all__ = ["show", "describe"]

def _horizon(level: Level) -> tuple[int, bool]:
    raw = level.meta.get("max_steps")
    if raw is None:
        # The held-out convention, which `evo-ued eval` also applies to a level file without a header.
        return 2 * level.width * level.height, False
    try:
        value = int(raw)
    except ValueError:
        value = 0
    if value < 1:
        raise LevelError(f"header max_steps: {raw!r} is not a positive int")
    return value, True


def describe(level: Level) -> str:
    """Multi-line metrics of a level: size, walls, lava, shortest path, optimal steps and return, poses."""
    max_steps, from_header = _horizon(level)
    path = level.shortest_path()
    steps = level.optimal_steps()
    lines = []
    if "name" in level.meta:
        paper = level.meta.get("paper_name")
        alias = f" (paper: {paper})" if paper and paper != level.meta["name"] else ""
        lines.append(f"name: {level.meta['name']}{alias}")
    lines += [
        f"size: {level.width}x{level.height} (outer wall included)",
        f"interior walls: {level.num_walls()}",
        f"lava: {level.num_lava()}",
        f"shortest path: {'unsolvable' if path is None else f'{path} moves'}",
        f"optimal steps: {'unsolvable' if steps is None else f'{steps} actions (turns included)'}",
        f"max_steps: {max_steps}{'' if from_header else ' (default 2*W*H: no max_steps header)'}",
    ]
    ret = optimal_return(level, max_steps)
    late = steps is not None and steps > max_steps
    lines.append(f"optimal return: {ret:.4f}{' (optimal steps exceed max_steps)' if late else ''}")
    ax, ay = level.agent
    lines.append(f"start: (x={ax}, y={ay}) facing {DIR_NAMES[level.agent_dir]}")
    gx, gy = level.goal
    lines.append(f"goal: (x={gx}, y={gy})")
    if "goal_candidates" in level.meta:
        cands = goal_candidates(level)
        lines.append(f"goal candidates: {len(cands)}: " + " ".join(f"{x},{y}" for x, y in cands))
    return "\n".join(lines)


def _default_png(target: str, level: Level) -> str:
    stem = level.meta.get("name") or os.path.splitext(os.path.basename(target))[0] or "level"
    return re.sub(r"[^A-Za-z0-9_.-]", "_", stem) + ".png"


def show(target: str, out: str | None = None, tile_size: int = 16) -> str:
    """Load a level file or held-out name (procedural ones: seed 0), write its PNG, return its metrics.

    ``out`` defaults to ``<name>.png`` in the current directory. Errors are one-line
    :class:`LevelError` / ``ValueError``.
    """
    level = load_level(target)
    text = describe(level)  # before writing: a bad header fails without leaving a picture
    path = out if out is not None else _default_png(target, level)
    image = render_level(level, tile_size)
    save_png(image, path)
    return f"{text}\nimage: {path} ({image.shape[1]}x{image.shape[0]} px)"
