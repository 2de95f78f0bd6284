"""The learned editor's environment: a batch of parent levels edited in lock step, one (cell, action)
per step, by the rules of the paper's appendix B.2 (:func:`evo_ued.operators.editors.paper_step`).

An episode is ``num_edits`` steps (5). Action ``a`` in ``[0, kinds * (W-2) * (H-2))`` is the action
``kinds[a // cells]`` on the interior cell ``a % cells`` (row-major: ``x = c % (W-2) + 1``,
``y = c // (W-2) + 1``). On the maze the kinds are wall, floor and goal (the paper: "for MiniGrid we
allow the editor to also change the goal location"); on lava they are lava and floor ("we only edit
to add or remove lava tiles"). A block or floor put on the goal or the agent replaces it, and it is
relocated in the final two steps; removing either in the final two steps is void.

The observation is :class:`evo_ued.envs.adversary.AdversaryEnv`'s (the whole grid, the step, fresh
uniform noise ``random_z`` at every step), so the adversary's policy, rollout and PPO update
(:mod:`evo_ued.student.adversary`) drive this env unchanged. Its own reward is 0: the loop rewards
the last step with the child's score.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from evo_ued.envs.adversary import grid_image
from evo_ued.levels.level import Level
from evo_ued.operators.editors import BLOCK, FLOOR, GOAL, paper_step

MAZE_KINDS = (BLOCK, FLOOR, GOAL)
LAVA_KINDS = (BLOCK, FLOOR)


class EditorEnv:
    """Edits ``len(parents)`` levels of ``size`` x ``size`` in ``num_edits`` steps; ``block`` is what
    the block action places (``wall`` on mazes, ``lava`` on lava levels, whose kinds have no goal)."""

    def __init__(self, size: int, num_edits: int = 5, block: str = "wall", z_dim: int = 50,
                 rng: np.random.Generator | None = None) -> None:
        if num_edits < 1:
            raise ValueError(f"num_edits must be >= 1 for the learned editor, got {num_edits}")
        if block not in ("wall", "lava"):
            raise ValueError(f"block {block!r} is not one of wall, lava")
        self.size, self.num_edits, self.block, self.z_dim = int(size), int(num_edits), block, int(z_dim)
        self.kinds = MAZE_KINDS if block == "wall" else LAVA_KINDS
        self.inner = self.size - 2
        self.cells = self.inner * self.inner
        self.num_actions = len(self.kinds) * self.cells
        self.max_steps = self.num_edits
        self.rng = rng if rng is not None else np.random.default_rng()
        self.parents: list[Level] = []

    def load(self, parents: Sequence[Level]) -> None:
        """The levels the next episode edits (copies are edited; the parents stay as they are)."""
        for lv in parents:
            if lv.walls.shape != (self.size, self.size):
                raise ValueError(f"the editor edits {self.size}x{self.size} levels, got {lv.walls.shape[1]}x"
                                 f"{lv.walls.shape[0]}")
        self.parents = list(parents)

    @property
    def num_envs(self) -> int:
        return len(self.parents)

    def reset(self) -> dict[str, np.ndarray]:
        """The loaded parents, nothing edited yet; returns the observation."""
        if not self.parents:
            raise ValueError("no parents loaded: call load(levels) first")
        self.walls = np.stack([lv.walls for lv in self.parents]).copy()
        self.lava = np.stack([lv.lava for lv in self.parents]).copy()
        self.goal: list[tuple[int, int] | None] = [lv.goal for lv in self.parents]
        self.agent: list[tuple[int, int] | None] = [lv.agent for lv in self.parents]
        self.agent_dir = np.array([lv.agent_dir for lv in self.parents], dtype=np.int64)
        self.t = 0
        return self._observe()

    def decode(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(kind [N], (x, y) [N, 2]) of the actions."""
        a = np.asarray(actions, dtype=np.int64).reshape(-1)
        if a.shape != (self.num_envs,):
            raise ValueError(f"got {a.size} actions for {self.num_envs} envs")
        if a.min() < 0 or a.max() >= self.num_actions:
            raise ValueError(f"actions must be in [0, {self.num_actions}), got {a.min()}..{a.max()}")
        c = a % self.cells
        return np.asarray(self.kinds)[a // self.cells], np.stack([c % self.inner + 1, c // self.inner + 1], axis=1)

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, bool]:
        """One edit per env; returns (observation, reward 0 [N], done: every edit made)."""
        if self.done:
            raise ValueError(f"the edits are complete after {self.num_edits} steps; call reset()")
        kinds, xy = self.decode(actions)
        for i in range(self.num_envs):
            self.goal[i], self.agent[i] = paper_step(self.walls[i], self.lava[i], self.goal[i], self.agent[i],
                                                     (int(xy[i, 0]), int(xy[i, 1])), int(kinds[i]), self.t,
                                                     self.num_edits, self.rng, self.block)
        self.t += 1
        return self._observe(), np.zeros(self.num_envs, dtype=np.float32), self.done

    @property
    def done(self) -> bool:
        return self.t >= self.num_edits

    def levels(self) -> list[Level]:
        """The edited levels (after the last step nothing is lost: the rules relocate or void it)."""
        if not self.done:
            raise ValueError(f"the levels are complete after {self.num_edits} steps, {self.t} taken")
        return [Level(self.walls[i].copy(), self.goal[i], self.agent[i], int(self.agent_dir[i]), self.lava[i].copy())
                for i in range(self.num_envs)]

    def _observe(self) -> dict[str, np.ndarray]:
        def cells(objs: list[tuple[int, int] | None]) -> np.ndarray:
            return np.array([(-1, -1) if o is None else o for o in objs], dtype=np.int64).reshape(-1, 2)

        return {"image": grid_image(self.walls, self.lava, cells(self.goal), cells(self.agent), self.agent_dir),
                "time_step": np.full(self.num_envs, self.t, dtype=np.int64),
                "random_z": self.rng.random((self.num_envs, self.z_dim), dtype=np.float32)}
