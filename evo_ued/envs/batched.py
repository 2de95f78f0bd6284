"""BatchedMaze: N same-size MiniGrid mazes stepped together by numba kernels.

Semantics are MiniGrid 3.2's ``MiniGridEnv`` (checked step by step in tests/test_env_parity.py), with
two deliberate choices:

- ``truncated`` is only set when the episode did not terminate: MiniGrid flags both when the goal is
  reached exactly at ``max_steps``; here that step is ``terminated`` only.
- Episodes auto-reset: an env whose episode ends restarts the same level from its start pose; the
  returned observation is the next episode's first, reward and flags are the finishing step's.

``reward="lava_paper"`` is the ACCEL paper's lava reward (section 4.1): +1 on the step that reaches the
goal, -0.01 on every other step (lava and time-out steps included).
``observation="full"`` gives the whole grid ``[N, W, H, 3]`` indexed ``[n, x, y]`` as MiniGrid's
``FullyObsWrapper``: the agent's cell is encoded ``(10, 0, direction)``.
``observation="centred"`` gives the whole grid too, as ``[N, S, S, 3]`` centred on the agent and turned
to its heading (MiniGrid's egocentric orientation, agent at the centre, cells beyond the level read
as wall, nothing occluded), ``S = centred_view_size(W, H)`` so every interior cell is in view from
every interior cell.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from evo_ued.envs import kernels as K
from evo_ued.envs.rewards import REWARDS
from evo_ued.levels.level import Level, LevelError, stack_levels

OBSERVATIONS = ("view", "full", "centred")


def centred_view_size(width: int, height: int) -> int:
    """Side of the agent-centred view of a W x H level (outer wall included): 2 * max(W, H) - 5, the
    smallest odd square holding every interior cell around any interior agent cell."""
    return 2 * max(int(width), int(height)) - 5


class BatchedMaze:
    """N levels of one grid size, stepped together. See the module docstring for the semantics."""

    def __init__(
        self,
        levels: Sequence[Level],
        view_size: int = 5,
        see_through_walls: bool = True,
        max_steps: int = 250,
        seed: int | None = None,
        observation: str = "view",
        reward: str = "minigrid",
    ) -> None:
        levels = list(levels)
        if not levels:
            raise ValueError("levels is empty: BatchedMaze needs at least one Level")
        if not isinstance(view_size, (int, np.integer)) or view_size < 3 or view_size % 2 == 0:
            raise ValueError(f"view_size {view_size!r} must be an odd integer >= 3 (as in MiniGrid)")
        if not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
            raise ValueError(f"max_steps {max_steps!r} must be a positive integer")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation {observation!r} unknown; allowed: {', '.join(OBSERVATIONS)}")
        if reward not in REWARDS:
            raise ValueError(f"reward {reward!r} unknown; allowed: {', '.join(REWARDS)}")
        for lv in levels:
            if not isinstance(lv, Level):
                raise ValueError(f"levels must be evo_ued.levels.level.Level objects, got {type(lv).__name__}")
        self.view_size = int(view_size)
        self.see_through_walls = bool(see_through_walls)
        self.max_steps = int(max_steps)
        self.observation = observation
        self.reward = reward
        # The dynamics are deterministic; the seed is kept for Gymnasium-style symmetry only.
        self.seed = seed
        self.num_envs = len(levels)
        self.width, self.height = levels[0].size

        self.centred_size = centred_view_size(*levels[0].size)
        # Gathers never leave the padded grid: the egocentric view reaches view_size - 1 cells out,
        # the centred one S // 2.
        self._pad = max(self.view_size - 1, self.centred_size // 2 if observation == "centred" else 0)
        self._pw = self.width + 2 * self._pad
        self._ph = self.height + 2 * self._pad
        n = self.num_envs
        self._cells = np.full((n, self._ph * self._pw), K.WALL, dtype=np.uint8)
        self._state = np.zeros((5, n), dtype=np.int64)  # rows: kernels.POS, DIR, STEPS, START_POS, START_DIR
        self._pos, self._dir, self._steps = self._state[K.POS], self._state[K.DIR], self._state[K.STEPS]
        self._start_pos, self._start_dir = self._state[K.START_POS], self._state[K.START_DIR]
        self._params = np.zeros(K.NUM_PARAMS, dtype=np.int64)
        self._params[K.P_FWD:K.P_FWD + 4] = (1, self._pw, -1, -self._pw)
        self._params[K.P_MAX_STEPS] = self.max_steps
        self._params[K.P_LAVA_PAPER] = reward == "lava_paper"
        self._params[K.P_SEE_THROUGH] = self.see_through_walls
        self._params[K.P_PAD] = self._pad
        self._params[K.P_WIDTH] = self._pw
        self._view_off = K.view_offsets(self.view_size, self._pw)
        # Built only when used: a Python loop over 4 x S x S, ~0.1 s for a 101 x 101 maze.
        self._centred_off = K.centred_offsets(self.centred_size, self._pw) if observation == "centred" else None
        if observation == "view":
            self._img_shape = (n, self.view_size, self.view_size, 3)
        elif observation == "centred":
            self._img_shape = (n, self.centred_size, self.centred_size, 3)
        else:
            self._img_shape = (n, self.width, self.height, 3)
        self.levels: list[Level] = [None] * n  # type: ignore[list-item]
        # An integer tag per env, set with each load: a rollout indexes what it played by tag.
        self.tags = np.zeros(n, dtype=np.int64)
        self._next_tag = 0
        self._load(np.arange(n), levels)

    # ----------------------------------------------------------------- loading
    def _load(self, idx: np.ndarray, levels: list[Level], tags: Sequence[int] | np.ndarray | None = None) -> None:
        if tags is None:  # each load its own tag
            tags = np.arange(self._next_tag, self._next_tag + len(levels))
        tags = np.asarray(tags, dtype=np.int64).reshape(-1)
        if tags.shape != (len(levels),):
            raise ValueError(f"got {tags.size} tags for {len(levels)} levels; they must match")
        for lv in levels:
            if lv.size != (self.width, self.height):
                raise LevelError(f"level size {lv.width}x{lv.height} differs from this batch's "
                                 f"{self.width}x{self.height}: one BatchedMaze holds one grid size")
            lv.validate()
        walls, lava, goal, agent, dirs = stack_levels(levels)
        k = len(levels)
        inner = np.where(walls, K.WALL, np.where(lava, K.LAVA, K.EMPTY)).astype(np.uint8)
        inner[np.arange(k), goal[:, 1], goal[:, 0]] = K.GOAL
        p = self._pad
        padded = np.full((k, self._ph, self._pw), K.WALL, dtype=np.uint8)
        padded[:, p:p + self.height, p:p + self.width] = inner
        self._cells[idx] = padded.reshape(k, -1)
        start = (agent[:, 1] + p) * self._pw + agent[:, 0] + p  # level coords are (x, y)
        self._start_pos[idx] = start
        self._start_dir[idx] = dirs
        self._pos[idx] = start
        self._dir[idx] = dirs
        self._steps[idx] = 0
        for i, lv in zip(idx.tolist(), levels):
            self.levels[i] = lv
        self.tags[idx] = tags
        self._next_tag = max(self._next_tag, int(tags.max()) + 1)

    def set_levels(self, idx: Sequence[int] | np.ndarray, levels: Sequence[Level],
                   tags: Sequence[int] | np.ndarray | None = None) -> dict:
        """Load ``levels`` into envs ``idx`` (contents are copied at load) and restart them; returns the
        full obs (all envs). ``tags``: an integer per level, kept per env (``self.tags``) for whoever
        reads the rollout (the loop tags a level with its individual's position); default: a fresh tag
        per load."""
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        levels = list(levels)
        if len(idx) != len(levels):
            raise ValueError(f"set_levels got {len(idx)} env indices but {len(levels)} levels; they must match")
        if len(idx) and (idx.min() < 0 or idx.max() >= self.num_envs):
            raise ValueError(f"env index out of range: indices must be in [0, {self.num_envs})")
        if len(np.unique(idx)) != len(idx):
            raise ValueError("set_levels indices must be distinct")
        if len(idx):
            self._load(idx, levels, tags)
        return self._observe()

    def reset(self) -> dict:
        """Restart every env's current level (start pose, step count 0); returns the obs."""
        self._pos[:] = self._start_pos
        self._dir[:] = self._start_dir
        self._steps[:] = 0
        return self._observe()

    # ----------------------------------------------------------------- stepping
    def _observe(self) -> dict:
        image = np.empty(self._img_shape, dtype=np.uint8)
        direction = np.empty(self.num_envs, dtype=np.int64)
        if self.observation == "view":
            K.observe_view(self._cells, self._state, self._params, self._view_off, image, direction)
        elif self.observation == "centred":
            K.observe_centred(self._cells, self._state, self._params, self._centred_off, image, direction)
        else:
            K.observe_full(self._cells, self._state, self._params, image, direction)
        return {"image": image, "direction": direction}

    def step(self, actions) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
        """Step all envs with ``actions`` (ints in 0..6, shape [N]); returns obs, reward, terminated, truncated."""
        acts = np.asarray(actions)
        if acts.dtype != np.int64:
            if acts.dtype.kind not in "iu":
                raise ValueError(f"actions must be integers in 0..6, got dtype {acts.dtype}")
            acts = acts.astype(np.int64)
        if acts.shape != (self.num_envs,):
            raise ValueError(f"actions shape {acts.shape} must be ({self.num_envs},): one action per env")
        n = self.num_envs
        image = np.empty(self._img_shape, dtype=np.uint8)
        direction = np.empty(n, dtype=np.int64)
        reward = np.empty(n, dtype=np.float32)
        terminated = np.empty(n, dtype=np.bool_)
        truncated = np.empty(n, dtype=np.bool_)
        if self.observation in ("view", "centred"):
            centred = self.observation == "centred"
            bad = K.step_gather(self._cells, self._state, self._params,
                                self._centred_off if centred else self._view_off, centred, acts,
                                image, direction, reward, terminated, truncated)
        else:
            bad = K.step_full(self._cells, self._state, self._params, acts, image, direction, reward,
                              terminated, truncated)
        if bad >= 0:
            raise ValueError(f"action {int(acts[bad])} for env {bad} is not a MiniGrid action: allowed 0..6 "
                             "(left, right, forward, pickup, drop, toggle, done)")
        return {"image": image, "direction": direction}, reward, terminated, truncated

    # ----------------------------------------------------------------- state views
    @property
    def step_count(self) -> np.ndarray:
        """int64 [N]: steps taken in each env's current episode."""
        return self._steps.copy()

    @property
    def agent_pos(self) -> np.ndarray:
        """int64 [N, 2]: each agent's (x, y) in level coordinates."""
        x = self._pos % self._pw - self._pad
        y = self._pos // self._pw - self._pad
        return np.stack([x, y], axis=1)

    @property
    def agent_dir(self) -> np.ndarray:
        """int64 [N]: each agent's direction (0 east, 1 south, 2 west, 3 north)."""
        return self._dir.copy()

    def __repr__(self) -> str:
        return (f"<BatchedMaze {self.num_envs} envs {self.width}x{self.height} view={self.view_size} "
                f"see_through_walls={self.see_through_walls} max_steps={self.max_steps} "
                f"observation={self.observation} reward={self.reward}>")
