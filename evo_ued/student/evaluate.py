"""Zero-shot evaluation on held-out mazes, with the paper's protocol.

Actions are sampled (not argmax), an episode is solved when its return is > 0, and every maze uses
its own horizon. Each of the ``episodes`` episodes runs in its own env and is counted once, so unlike
the original (first 100 episodes to finish over 2 workers) there is no bias toward short episodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from evo_ued.envs import BatchedMaze
from evo_ued.levels.heldout import FileMaze, resolve_maze  # noqa: F401 - re-exported: they live torch-free in heldout
from evo_ued.levels.level import Level, LevelError
from evo_ued.student.collect import actor_for
from evo_ued.student.network import Student


@dataclass(frozen=True)
class MazeResult:
    name: str
    solved_rate: float
    mean_return: float
    episodes: int


def play_episodes(student: Student, levels: list[Level], max_steps: int, see_through_walls: bool = True,
                  generator: torch.Generator | None = None, reward: str = "minigrid",
                  name: str = "the levels") -> np.ndarray:
    """One episode per level, all in parallel; returns each episode's return. LevelError (``name``
    names the levels) when the student cannot read their observation."""
    actor = actor_for(student)
    observation = student.observation
    env = BatchedMaze(levels, view_size=student.view_size, see_through_walls=see_through_walls, max_steps=max_steps,
                      observation=observation, reward=reward)
    obs = env.reset()
    if tuple(obs["image"].shape[1:]) != tuple(student.image_shape):
        # A whole-grid student (full or centred view) reads grids of its training size only.
        h, w = levels[0].walls.shape
        raise LevelError(f"{name}: its {w}x{h} levels give a {observation} observation of shape "
                         f"{tuple(obs['image'].shape[1:])}, and this student reads {tuple(student.image_shape)}: "
                         "evaluate it on levels of its own setting's size (e.g. --mazes all)")
    n = len(levels)
    state = student.initial_state(n)
    returns = np.zeros(n, dtype=np.float64)
    running = np.ones(n, dtype=bool)
    with torch.no_grad():
        while running.any():
            actions, _, _, state = actor.act(torch.from_numpy(obs["image"]), torch.from_numpy(obs["direction"]),
                                             state, generator=generator)
            obs, reward, terminated, truncated = env.step(actions.numpy())
            returns[running] += reward[running]
            running &= ~(terminated | truncated)
    return returns


def evaluate(student: Student, mazes: list[str], episodes: int, seed: int = 0,
             reward: str = "minigrid") -> list[MazeResult]:
    """Solved rate and mean return per held-out maze (names as :func:`evo_ued.levels.heldout.names`) or level file."""
    gen = torch.Generator().manual_seed(seed)
    results = []
    for spec in mazes:
        maze = resolve_maze(spec)
        levels = maze.levels(episodes, seed)
        rets = play_episodes(student, levels, maze.max_steps, maze.see_through_walls, gen, reward, maze.name)
        # Solved = return > 0 (the paper's protocol); under the lava reward a failure's return is <= 0 too.
        results.append(MazeResult(maze.name, float((rets > 0).mean()), float(rets.mean()), len(rets)))
    return results


def results_metrics(results: list[MazeResult], prefix: str = "eval") -> dict[str, float]:
    out: dict[str, float] = {}
    for r in results:
        out[f"{prefix}/{r.name}/solved_rate"] = r.solved_rate
        out[f"{prefix}/{r.name}/return"] = r.mean_return
    if results:
        out[f"{prefix}/mean/solved_rate"] = float(np.mean([r.solved_rate for r in results]))
        out[f"{prefix}/mean/return"] = float(np.mean([r.mean_return for r in results]))
    return out
