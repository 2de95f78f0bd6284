"""The level-building environment of a learned generator (PAIRED, Minimax), batched.

An adversary builds one level per env, one interior cell per step, as in Dennis et al. (2020) and the
original code's ``Adversarial`` maze env (goal first):

- action ``a`` in ``[0, (W-2) * (H-2))`` names the interior cell ``x = a % (W-2) + 1``,
  ``y = a // (W-2) + 1`` (row-major, no masking);
- step 0 places the goal; step 1 places the agent, and an agent put on the goal goes to a uniformly
  random free cell instead; steps 2 .. n_blocks + 1 each put a wall (``block="lava"``: a lava tile,
  the lava setting's adversary), and one on an occupied cell (goal, agent, wall, lava) is a wasted
  step, so a level has at most ``n_blocks`` of them;
- the agent's start direction is drawn uniformly at reset, before any placement (the adversary does
  not choose it; it sees it on the agent's cell);
- an episode is ``n_blocks + 2`` steps; the env's own reward is always 0 (the trainer writes the
  adversary's return, e.g. the students' regret, onto the last step).

Observation per env: ``image`` uint8 ``[W, H, 3]``, the whole grid in MiniGrid's encoding indexed
``[x, y, channel]`` (empty (1, 0, 0), wall (2, 5, 0), goal (8, 1, 0), agent (10, 0, dir)); ``time_step``
int64, the steps taken so far; ``random_z`` float32 ``[z_dim]``, uniform in [0, 1), drawn afresh at
every step (as the original).
"""

from __future__ import annotations

import numpy as np

from evo_ued.envs import kernels as K
from evo_ued.levels.level import Level


class AdversaryEnv:
    """``num_envs`` levels of ``size`` x ``size`` (outer wall included), built in lock step."""

    def __init__(self, num_envs: int, size: int = 15, n_blocks: int = 50, z_dim: int = 50,
                 rng: np.random.Generator | None = None, block: str = "wall") -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if size < 4:
            raise ValueError(f"size must be >= 4 (a 2x2 interior holds a goal and an agent), got {size}")
        if n_blocks < 0:
            raise ValueError(f"n_blocks must be >= 0, got {n_blocks}")
        if block not in ("wall", "lava"):
            raise ValueError(f"block {block!r} is not one of wall, lava")
        self.block = block
        self.num_envs, self.size, self.n_blocks, self.z_dim = int(num_envs), int(size), int(n_blocks), int(z_dim)
        self.inner = self.size - 2
        self.num_actions = self.inner * self.inner
        self.max_steps = self.n_blocks + 2
        self.rng = rng if rng is not None else np.random.default_rng()
        self.reset()

    def reset(self) -> dict[str, np.ndarray]:
        """Empty rooms, nothing placed, a fresh start direction per env; returns the observation."""
        n, s = self.num_envs, self.size
        self.walls = np.zeros((n, s, s), dtype=bool)
        self.walls[:, 0, :] = self.walls[:, -1, :] = self.walls[:, :, 0] = self.walls[:, :, -1] = True
        self.lava = np.zeros((n, s, s), dtype=bool)
        self.goal = np.full((n, 2), -1, dtype=np.int64)     # (x, y); -1 until placed
        self.agent = np.full((n, 2), -1, dtype=np.int64)
        self.agent_dir = self.rng.integers(0, 4, n)
        self.t = 0
        return self._observe()

    def cell(self, actions: np.ndarray) -> np.ndarray:
        """(x, y) [N, 2] of the interior cells the actions name."""
        a = np.asarray(actions, dtype=np.int64).reshape(-1)
        if a.shape != (self.num_envs,):
            raise ValueError(f"got {a.size} actions for {self.num_envs} envs")
        if a.min() < 0 or a.max() >= self.num_actions:
            raise ValueError(f"actions must be in [0, {self.num_actions}), got {a.min()}..{a.max()}")
        return np.stack([a % self.inner + 1, a // self.inner + 1], axis=1)

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, bool]:
        """Apply one placement per env; returns (observation, reward 0 [N], done: the levels are complete)."""
        if self.done:
            raise ValueError(f"the levels are complete after {self.max_steps} steps; call reset()")
        xy = self.cell(actions)
        x, y = xy[:, 0], xy[:, 1]
        envs = np.arange(self.num_envs)
        if self.t == 0:
            self.goal[:] = xy
        elif self.t == 1:
            on_goal = (xy == self.goal).all(axis=1)
            self.agent[:] = xy
            for i in np.flatnonzero(on_goal):
                self.agent[i] = self._random_free_cell(i)
        else:
            free = (~self.walls[envs, y, x] & ~self.lava[envs, y, x] & ~(xy == self.goal).all(axis=1)
                    & ~(xy == self.agent).all(axis=1))
            tiles = self.lava if self.block == "lava" else self.walls
            tiles[envs[free], y[free], x[free]] = True
        self.t += 1
        return self._observe(), np.zeros(self.num_envs, dtype=np.float32), self.done

    @property
    def done(self) -> bool:
        return self.t >= self.max_steps

    def _random_free_cell(self, i: int) -> np.ndarray:
        free = ~self.walls[i]
        free[self.goal[i, 1], self.goal[i, 0]] = False
        ys, xs = np.nonzero(free)
        k = int(self.rng.integers(len(xs)))
        return np.array([xs[k], ys[k]])

    def levels(self) -> list[Level]:
        """The levels built so far (goal and agent must be placed: at least two steps taken)."""
        if self.t < 2:
            raise ValueError("the goal and the agent are placed in the first two steps; step at least twice")
        return [Level(self.walls[i].copy(), (int(self.goal[i, 0]), int(self.goal[i, 1])),
                      (int(self.agent[i, 0]), int(self.agent[i, 1])), int(self.agent_dir[i]), self.lava[i].copy())
                for i in range(self.num_envs)]

    def _observe(self) -> dict[str, np.ndarray]:
        n = self.num_envs
        return {"image": grid_image(self.walls, self.lava, self.goal, self.agent, self.agent_dir),
                "time_step": np.full(n, self.t, dtype=np.int64),
                "random_z": self.rng.random((n, self.z_dim), dtype=np.float32)}


def grid_image(walls: np.ndarray, lava: np.ndarray, goal: np.ndarray, agent: np.ndarray,
               agent_dir: np.ndarray) -> np.ndarray:
    """The whole grids as a level-building policy sees them: uint8 ``[N, W, H, 3]`` indexed
    ``[x, y, channel]`` in MiniGrid's encoding, from ``walls`` / ``lava`` ``[N, H, W]`` and the goal and
    agent cells ``[N, 2]`` (x, y; -1 for one not placed, or lost while editing)."""
    codes = np.where(walls, K.WALL, np.where(lava, K.LAVA, K.EMPTY))         # [N, y, x]
    placed = goal[:, 0] >= 0
    codes[np.flatnonzero(placed), goal[placed, 1], goal[placed, 0]] = K.GOAL
    image = K.ENCODING[codes].transpose(0, 2, 1, 3).copy()                  # [N, x, y, 3]
    placed = agent[:, 0] >= 0
    idx = np.flatnonzero(placed)
    image[idx, agent[placed, 0], agent[placed, 1]] = np.stack(
        [np.full(len(idx), K.AGENT_TYPE), np.zeros(len(idx)), agent_dir[placed]], axis=1)
    return image.astype(np.uint8)
