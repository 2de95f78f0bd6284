"""Numba kernels of the batched maze: dynamics, egocentric view (with MiniGrid's occlusion), full view,
and the agent-centred full view.

State layout (built by :mod:`evo_ued.envs.batched`): each env's grid is a flat uint8 array of cell codes
over a wall-padded copy of the level (``pad`` = view_size - 1 cells of wall on every side), so the
egocentric view is one gather through a per-direction table of flat offsets, with no bounds checks:
cells outside the level read as walls, as MiniGrid's ``Grid.slice`` does.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from evo_ued.envs.rewards import LAVA_PAPER_STEP

# Cell codes stored in the padded grid; UNSEEN only appears in views.
EMPTY, WALL, GOAL, LAVA, UNSEEN = 0, 1, 2, 3, 4
# MiniGrid (type, colour, state) per cell code: empty, wall grey, goal green, lava red, unseen.
ENCODING = np.array([[1, 0, 0], [2, 5, 0], [8, 1, 0], [9, 0, 0], [0, 0, 0]], dtype=np.uint8)
AGENT_TYPE = 10  # MiniGrid OBJECT_TO_IDX["agent"]; colour red = 0

NUM_ACTIONS = 7


def view_offsets(view_size: int, padded_width: int) -> np.ndarray:
    """int64 ``[4, V, V]``: flat offset from the agent's cell to the cell seen at ``[dir, view_x, view_y]``.

    Built by replaying MiniGrid's ``get_view_exts`` + ``Grid.slice`` + ``rotate_left`` (dir + 1 times)
    on coordinates, so the table is MiniGrid's view by construction.
    """
    v = view_size
    table = np.empty((4, v, v), dtype=np.int64)
    tops = ((0, -(v // 2)), (-(v // 2), 0), (-v + 1, -(v // 2)), (-(v // 2), -v + 1))
    for d in range(4):
        top_x, top_y = tops[d]
        # coords[i, j] = (x, y) of slice cell (i, j), relative to the agent
        coords = [[(top_x + i, top_y + j) for j in range(v)] for i in range(v)]
        for _ in range(d + 1):
            rotated = [[None] * v for _ in range(v)]
            for i in range(v):
                for j in range(v):
                    rotated[j][v - 1 - i] = coords[i][j]
            coords = rotated
        for i in range(v):
            for j in range(v):
                x, y = coords[i][j]
                table[d, i, j] = y * padded_width + x
    return table


def centred_offsets(size: int, padded_width: int) -> np.ndarray:
    """int64 ``[4, S, S]``: flat offset from the agent's cell to the cell at ``[dir, i, j]`` of the
    agent-centred view. The orientation is MiniGrid's egocentric one (forward is -j, right is +i),
    with the agent at the centre ``(S // 2, S // 2)`` instead of the bottom row."""
    forward = ((1, 0), (0, 1), (-1, 0), (0, -1))  # MiniGrid DIR_TO_VEC: east, south, west, north
    c = size // 2
    table = np.empty((4, size, size), dtype=np.int64)
    for d, (fx, fy) in enumerate(forward):
        rx, ry = -fy, fx  # right of the heading
        for i in range(size):
            for j in range(size):
                f, r = c - j, i - c
                table[d, i, j] = (f * fy + r * ry) * padded_width + f * fx + r * rx
    return table


# Rows of the int64 state array [5, N] and slots of the int64 params array; packing keeps the
# numba dispatch (a per-argument cost paid on every step call) small.
POS, DIR, STEPS, START_POS, START_DIR = 0, 1, 2, 3, 4
P_FWD, P_MAX_STEPS, P_LAVA_PAPER, P_SEE_THROUGH, P_PAD, P_WIDTH = 0, 4, 5, 6, 7, 8
NUM_PARAMS = 9


@njit(cache=True)
def _dynamics(cells, state, params, actions, reward, terminated, truncated):
    """Advance every env one step in place; auto-reset the finished ones. Returns the index of the
    first invalid action, or -1."""
    pos, dirs, steps, start_pos, start_dir = state[POS], state[DIR], state[STEPS], state[START_POS], state[START_DIR]
    fwd = params[P_FWD:P_FWD + 4]
    max_steps = params[P_MAX_STEPS]
    lava_paper = params[P_LAVA_PAPER] != 0
    n = pos.shape[0]
    for e in range(n):
        a = actions[e]
        if a < 0 or a >= NUM_ACTIONS:
            return e
    for e in range(n):
        steps[e] += 1
        a = actions[e]
        r = 0.0
        term = False
        goal = False
        if a == 0:
            dirs[e] = (dirs[e] + 3) % 4
        elif a == 1:
            dirs[e] = (dirs[e] + 1) % 4
        elif a == 2:
            nxt = pos[e] + fwd[dirs[e]]
            c = cells[e, nxt]
            if c == EMPTY:
                pos[e] = nxt
            elif c == GOAL:
                term = True
                goal = True
            elif c == LAVA:
                term = True
        # actions 3-6 (pickup, drop, toggle, done) do nothing in these mazes
        if lava_paper:
            r = 1.0 if goal else LAVA_PAPER_STEP
        elif goal:
            # same expression and order as MiniGrid's _reward, so the float32 values agree bit for bit
            r = 1.0 - 0.9 * (steps[e] / max_steps)
        trunc = (not term) and steps[e] >= max_steps
        reward[e] = r
        terminated[e] = term
        truncated[e] = trunc
        if term or trunc:
            pos[e] = start_pos[e]
            dirs[e] = start_dir[e]
            steps[e] = 0
    return -1


@njit(cache=True)
def _observe_view(cells, state, params, view_off, image, direction):
    """Egocentric ``[N, V, V, 3]`` view as MiniGrid's gen_obs (occlusion = Grid.process_vis)."""
    pos, dirs = state[POS], state[DIR]
    see_through = params[P_SEE_THROUGH] != 0
    n = pos.shape[0]
    v = view_off.shape[1]
    ax, ay = v // 2, v - 1
    codes = np.empty((v, v), dtype=np.uint8)
    mask = np.empty((v, v), dtype=np.bool_)
    for e in range(n):
        d = dirs[e]
        p = pos[e]
        direction[e] = d
        for i in range(v):
            for j in range(v):
                codes[i, j] = cells[e, p + view_off[d, i, j]]
        if see_through:
            mask[:, :] = True
        else:
            mask[:, :] = False
            mask[ax, ay] = True
            for j in range(v - 1, -1, -1):
                for i in range(0, v - 1):
                    if not mask[i, j] or codes[i, j] == WALL:
                        continue
                    mask[i + 1, j] = True
                    if j > 0:
                        mask[i + 1, j - 1] = True
                        mask[i, j - 1] = True
                for i in range(v - 1, 0, -1):
                    if not mask[i, j] or codes[i, j] == WALL:
                        continue
                    mask[i - 1, j] = True
                    if j > 0:
                        mask[i - 1, j - 1] = True
                        mask[i, j - 1] = True
        codes[ax, ay] = EMPTY  # the agent's own cell reads as empty (it carries nothing)
        for i in range(v):
            for j in range(v):
                c = codes[i, j] if mask[i, j] else UNSEEN
                image[e, i, j, 0] = ENCODING[c, 0]
                image[e, i, j, 1] = ENCODING[c, 1]
                image[e, i, j, 2] = ENCODING[c, 2]


@njit(cache=True)
def _observe_full(cells, state, params, image, direction):
    """Whole grid ``[N, W, H, 3]`` indexed [x, y] as MiniGrid's FullyObsWrapper; agent = (10, 0, dir)."""
    pos, dirs = state[POS], state[DIR]
    pad = params[P_PAD]
    padded_width = params[P_WIDTH]
    n = pos.shape[0]
    w = image.shape[1]
    h = image.shape[2]
    for e in range(n):
        direction[e] = dirs[e]
        for x in range(w):
            for y in range(h):
                c = cells[e, (y + pad) * padded_width + x + pad]
                image[e, x, y, 0] = ENCODING[c, 0]
                image[e, x, y, 1] = ENCODING[c, 1]
                image[e, x, y, 2] = ENCODING[c, 2]
        p = pos[e]
        x = p % padded_width - pad
        y = p // padded_width - pad
        image[e, x, y, 0] = AGENT_TYPE
        image[e, x, y, 1] = 0
        image[e, x, y, 2] = dirs[e]


@njit(cache=True)
def _observe_centred(cells, state, params, centred_off, image, direction):
    """The whole level ``[N, S, S, 3]`` centred on the agent and turned to its heading, nothing
    occluded; the agent's own cell reads as empty, as in the egocentric view."""
    pos, dirs = state[POS], state[DIR]
    n = pos.shape[0]
    s = centred_off.shape[1]
    for e in range(n):
        d = dirs[e]
        p = pos[e]
        direction[e] = d
        for i in range(s):
            for j in range(s):
                c = cells[e, p + centred_off[d, i, j]]
                image[e, i, j, 0] = ENCODING[c, 0]
                image[e, i, j, 1] = ENCODING[c, 1]
                image[e, i, j, 2] = ENCODING[c, 2]
        image[e, s // 2, s // 2, 0] = ENCODING[EMPTY, 0]
        image[e, s // 2, s // 2, 1] = ENCODING[EMPTY, 1]
        image[e, s // 2, s // 2, 2] = ENCODING[EMPTY, 2]


@njit(cache=True)
def step_gather(cells, state, params, offsets, centred, actions, image, direction, reward, terminated, truncated):
    """One batched step plus an offset-table observation, in one call (one dispatch per step): the
    egocentric view (``offsets`` from :func:`view_offsets`) or, if ``centred``, the agent-centred
    one (:func:`centred_offsets`)."""
    bad = _dynamics(cells, state, params, actions, reward, terminated, truncated)
    if bad < 0:
        if centred:
            _observe_centred(cells, state, params, offsets, image, direction)
        else:
            _observe_view(cells, state, params, offsets, image, direction)
    return bad


@njit(cache=True)
def step_full(cells, state, params, actions, image, direction, reward, terminated, truncated):
    """One batched step plus the full-grid observation."""
    bad = _dynamics(cells, state, params, actions, reward, terminated, truncated)
    if bad < 0:
        _observe_full(cells, state, params, image, direction)
    return bad


observe_view = _observe_view
observe_full = _observe_full
observe_centred = _observe_centred
