"""Unit tests of BatchedMaze on hand-built levels (expected values computed by hand)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from evo_ued.envs import ENV_ID, BatchedMaze, to_minigrid
from evo_ued.levels.level import Level, LevelError

LEFT, RIGHT, FORWARD, PICKUP, DROP, TOGGLE, DONE = range(7)
EAST, SOUTH, WEST, NORTH = range(4)
WALL, EMPTY, GOAL, LAVA = (2, 5, 0), (1, 0, 0), (8, 1, 0), (9, 0, 0)


def room(size=6, agent=(1, 1), agent_dir=EAST, goal=None, lava=(), walls=()) -> Level:
    lv = Level.empty(size, goal=goal, agent=agent, agent_dir=agent_dir)
    for x, y in lava:
        lv.lava[y, x] = True
    for x, y in walls:
        lv.walls[y, x] = True
    return lv.validate()


def step1(env: BatchedMaze, action: int):
    return env.step(np.full(env.num_envs, action))


def test_goal_reward_formula_and_auto_reset():
    env = BatchedMaze([room(agent=(1, 1), goal=(4, 1))], max_steps=250)
    first = env.reset()
    for k in (1, 2):
        obs, r, te, tr = step1(env, FORWARD)
        assert r[0] == 0.0 and not te[0] and not tr[0]
        assert tuple(env.agent_pos[0]) == (1 + k, 1)
    obs, r, te, tr = step1(env, FORWARD)
    assert r[0] == np.float32(1 - 0.9 * 3 / 250)  # 0.9892, step 3 counts
    assert te[0] and not tr[0]
    # auto-reset: back at the start, and the obs is the new episode's first
    assert tuple(env.agent_pos[0]) == (1, 1) and env.step_count[0] == 0
    np.testing.assert_array_equal(obs["image"], first["image"])
    assert obs["direction"][0] == EAST


def test_goal_on_the_last_step_is_terminated_not_truncated():
    env = BatchedMaze([room(agent=(1, 1), goal=(3, 1))], max_steps=2)
    step1(env, FORWARD)
    _, r, te, tr = step1(env, FORWARD)
    assert te[0] and not tr[0]
    assert r[0] == np.float32(1 - 0.9 * 2 / 2)


def test_lava_terminates_with_zero_reward():
    env = BatchedMaze([room(agent=(1, 1), goal=(4, 4), lava=[(2, 1)])])
    _, r, te, tr = step1(env, FORWARD)
    assert te[0] and not tr[0] and r[0] == 0.0
    assert tuple(env.agent_pos[0]) == (1, 1) and env.step_count[0] == 0


def test_truncation_at_max_steps():
    env = BatchedMaze([room()], max_steps=3)
    for k in (1, 2):
        _, r, te, tr = step1(env, LEFT)
        assert not te[0] and not tr[0] and env.step_count[0] == k
    _, r, te, tr = step1(env, LEFT)
    assert tr[0] and not te[0] and r[0] == 0.0
    assert env.step_count[0] == 0 and env.agent_dir[0] == EAST  # restarted at the start pose


def test_wall_bump_is_a_no_op():
    env = BatchedMaze([room(agent=(1, 1), agent_dir=NORTH)])
    before = env.reset()
    obs, r, te, tr = step1(env, FORWARD)
    assert tuple(env.agent_pos[0]) == (1, 1) and env.agent_dir[0] == NORTH
    assert env.step_count[0] == 1 and r[0] == 0 and not te[0] and not tr[0]
    np.testing.assert_array_equal(obs["image"], before["image"])


@pytest.mark.parametrize("action", [PICKUP, DROP, TOGGLE, DONE])
def test_actions_3_to_6_are_no_ops(action):
    env = BatchedMaze([room(agent=(2, 2), agent_dir=SOUTH, goal=(2, 3))])
    before = env.reset()
    obs, r, te, tr = step1(env, action)
    assert tuple(env.agent_pos[0]) == (2, 2) and env.agent_dir[0] == SOUTH and env.step_count[0] == 1
    assert r[0] == 0 and not te[0] and not tr[0]
    np.testing.assert_array_equal(obs["image"], before["image"])


def test_turns():
    env = BatchedMaze([room()])
    obs, *_ = step1(env, LEFT)
    assert obs["direction"][0] == NORTH
    obs, *_ = step1(env, RIGHT)
    obs, *_ = step1(env, RIGHT)
    assert obs["direction"][0] == SOUTH


def _types(obs, i=0):
    return [[tuple(int(c) for c in obs["image"][i, vx, vy]) for vy in range(obs["image"].shape[2])]
            for vx in range(obs["image"].shape[1])]


def test_view_at_the_grid_edge_reads_walls():
    # north-facing at (1,1), view 5: cell (vx, vy) is (x, y) = (1 + vx - 2, 1 + vy - 4); only the
    # interior cells x >= 1, y >= 1, i.e. vx >= 2 and vy == 4, are empty; beyond the grid reads wall.
    env = BatchedMaze([room(agent=(1, 1), agent_dir=NORTH)])
    view = _types(env.reset())
    for vx in range(5):
        for vy in range(5):
            assert view[vx][vy] == (EMPTY if (vx >= 2 and vy == 4) else WALL), (vx, vy)


def test_view_orientation_east():
    # east-facing: view_y counts down the cells ahead (x = ax + 4 - vy), view_x runs from the agent's
    # left (north, y - 1) to its right: y = ay + vx - 2. Goal (3, 2) -> (vx, vy) = (3, 2); lava (2, 1) -> (2, 3).
    env = BatchedMaze([room(agent=(1, 1), agent_dir=EAST, goal=(3, 2), lava=[(2, 1)])])
    img = env.reset()["image"]
    assert tuple(img[0, 3, 2]) == GOAL
    assert tuple(img[0, 2, 3]) == LAVA
    assert tuple(img[0, 2, 4]) == EMPTY  # the agent's own cell
    assert tuple(img[0, 1, 4]) == WALL  # north of the agent: the border


def test_occlusion_hides_cells_behind_walls():
    # south-facing at (1, 1) in a 9x9 room whose row y=2 is all wall: with occlusion the view rows
    # beyond it (vy 0..2) are unseen (0, 0, 0). Facing south, view x runs east to west: vx 0..2 are
    # x = 3..1, vx 3 the border x = 0, and vx 4 (x = -1, outside) lies behind the border: unseen too.
    lv = room(size=9, agent=(1, 1), agent_dir=SOUTH, walls=[(x, 2) for x in range(1, 8)], goal=(1, 4))
    clear = BatchedMaze([lv], see_through_walls=True).reset()["image"][0]
    occl = BatchedMaze([lv], see_through_walls=False).reset()["image"][0]
    assert tuple(clear[2, 1]) == GOAL  # the goal 3 cells ahead, seen through the wall
    assert (occl[:, :3] == 0).all()
    assert all(tuple(occl[vx, 3]) == WALL for vx in range(4))
    assert [tuple(occl[vx, 4]) for vx in range(4)] == [EMPTY, EMPTY, EMPTY, WALL]
    assert (occl[4, 3:] == 0).all()
    np.testing.assert_array_equal(occl, to_minigrid(lv, see_through_walls=False).reset()[0]["image"])


def test_set_levels_loads_and_restarts_only_those_envs():
    a, b = room(goal=(4, 4)), room(goal=(4, 1), agent=(1, 4), agent_dir=NORTH)
    env = BatchedMaze([a, a, a])
    step1(env, FORWARD)
    obs = env.set_levels([1], [b])
    assert env.levels[1] is b and env.levels[0] is a and env.levels[2] is a
    assert obs["image"].shape == (3, 5, 5, 3)
    assert list(env.step_count) == [1, 0, 1]
    assert tuple(env.agent_pos[1]) == (1, 4) and env.agent_dir[1] == NORTH
    np.testing.assert_array_equal(obs["image"][1], BatchedMaze([b]).reset()["image"][0])
    # contents are copied at load: editing the level object later does not change the env
    b.walls[3, 1] = True
    env.reset()
    _, r, *_ = env.step(np.array([LEFT, FORWARD, LEFT]))
    assert tuple(env.agent_pos[1]) == (1, 3)


def test_reset_restarts_every_env():
    env = BatchedMaze([room(), room(agent=(2, 2), agent_dir=WEST)])
    first = env.reset()
    env.step(np.array([FORWARD, RIGHT]))
    obs = env.reset()
    np.testing.assert_array_equal(obs["image"], first["image"])
    assert list(env.step_count) == [0, 0] and list(env.agent_dir) == [EAST, WEST]


def test_size_mismatch_raises_level_error():
    env = BatchedMaze([room(6)])
    with pytest.raises(LevelError, match="7x7 differs from this batch's 6x6"):
        env.set_levels([0], [room(7)])
    with pytest.raises(LevelError, match="one BatchedMaze holds one grid size"):
        BatchedMaze([room(6), room(7)])


def test_bad_arguments_raise_value_error():
    env = BatchedMaze([room(), room()])
    with pytest.raises(ValueError, match="allowed 0..6"):
        env.step(np.array([0, 7]))
    assert list(env.step_count) == [0, 0]  # a rejected step changes nothing
    with pytest.raises(ValueError, match=r"must be \(2,\)"):
        env.step(np.array([0, 1, 2]))
    with pytest.raises(ValueError, match="integers"):
        env.step(np.array([0.0, 1.0]))
    with pytest.raises(ValueError, match="odd integer"):
        BatchedMaze([room()], view_size=4)
    with pytest.raises(ValueError, match="allowed: view, full"):
        BatchedMaze([room()], observation="pixels")
    with pytest.raises(ValueError, match="allowed: minigrid, lava_paper"):
        BatchedMaze([room()], reward="dense")
    with pytest.raises(ValueError, match="must match"):
        env.set_levels([0, 1], [room()])


def test_outputs_are_fresh_arrays_each_step():
    env = BatchedMaze([room()])
    o1, r1, *_ = step1(env, RIGHT)
    o2, r2, *_ = step1(env, RIGHT)
    assert o1["direction"][0] == SOUTH and o2["direction"][0] == WEST
    assert not np.shares_memory(o1["image"], o2["image"])


def test_101x101_works():
    lv = room(size=101, agent=(97, 50), agent_dir=EAST, goal=(99, 50))
    env = BatchedMaze([lv] * 3, view_size=7)
    obs = env.reset()
    assert obs["image"].shape == (3, 7, 7, 3)
    # facing east from x=97: x=98 empty, 99 goal, 100 border wall, 101-103 outside the grid (walls)
    assert tuple(obs["image"][0, 3, 5]) == EMPTY and tuple(obs["image"][0, 3, 4]) == GOAL
    assert all(tuple(obs["image"][0, 3, vy]) == WALL for vy in range(4))
    step1(env, FORWARD)
    _, r, te, _ = step1(env, FORWARD)
    assert te.all() and r[0] == np.float32(1 - 0.9 * 2 / 250)
    # and it agrees with MiniGrid on a few steps
    mg = to_minigrid(lv, view_size=7)
    mg_obs, _ = mg.reset()
    obs = env.reset()
    for a in (LEFT, FORWARD, FORWARD, RIGHT, RIGHT, FORWARD):
        obs, *_ = step1(env, a)
        mg_obs, *_ = mg.step(a)
        np.testing.assert_array_equal(obs["image"][0], mg_obs["image"])


def test_full_observation_mode():
    # non-square 7 wide x 5 high, so an [x, y] / [y, x] mix-up shows
    lv = Level.empty(7, 5, goal=(5, 1), agent=(1, 3), agent_dir=NORTH)
    lv.lava[2, 3] = True
    env = BatchedMaze([lv, lv], observation="full")
    obs = env.reset()
    img = obs["image"]
    assert img.shape == (2, 7, 5, 3) and img.dtype == np.uint8
    assert tuple(img[0, 1, 3]) == (10, 0, NORTH)  # agent cell: MiniGrid's FullyObsWrapper encoding
    assert tuple(img[0, 5, 1]) == GOAL and tuple(img[0, 3, 2]) == LAVA
    assert tuple(img[0, 0, 0]) == WALL and tuple(img[0, 6, 4]) == WALL and tuple(img[0, 2, 2]) == EMPTY
    obs, *_ = env.step(np.array([FORWARD, RIGHT]))
    assert tuple(obs["image"][0, 1, 2]) == (10, 0, NORTH) and tuple(obs["image"][0, 1, 3]) == EMPTY
    assert tuple(obs["image"][1, 1, 3]) == (10, 0, EAST)
    assert list(obs["direction"]) == [NORTH, EAST]


def _random_levels(rng, n, width, height):
    out = []
    for _ in range(n):
        lv = Level.empty(width, height)
        cells = [(x, y) for x in range(1, width - 1) for y in range(1, height - 1)]
        pick = rng.choice(len(cells), 2 + 8, replace=False)
        (gx, gy), (ax, ay) = cells[pick[0]], cells[pick[1]]
        for k in pick[2:6]:
            lv.walls[cells[k][1], cells[k][0]] = True
        for k in pick[6:]:
            lv.lava[cells[k][1], cells[k][0]] = True
        out.append(Level(lv.walls, (gx, gy), (ax, ay), int(rng.integers(4)), lv.lava))
    return out


@pytest.mark.parametrize("width,height", [(9, 9), (7, 11)])
def test_centred_view_is_the_full_grid_turned_around_the_agent(width, height):
    """Reference: the full grid (FullyObsWrapper encoding, parity-tested against MiniGrid) read through
    forward / right vectors of the agent's heading, the agent's cell as empty, outside as wall."""
    from evo_ued.envs import centred_view_size

    rng = np.random.default_rng(width)
    levels = _random_levels(rng, 24, width, height)
    S = centred_view_size(width, height)
    full_env = BatchedMaze(levels, observation="full")
    env = BatchedMaze(levels, observation="centred")
    assert S == 2 * max(width, height) - 5
    forward = [(1, 0), (0, 1), (-1, 0), (0, -1)]
    actions = rng.integers(0, 3, (30, len(levels)))
    full, obs = full_env.reset(), env.reset()
    for t in range(31):
        assert obs["image"].shape == (len(levels), S, S, 3)
        for e in range(len(levels)):
            (ax, ay), d = env.agent_pos[e], int(env.agent_dir[e])
            fx, fy = forward[d]
            want = np.empty((S, S, 3), dtype=np.uint8)
            for i in range(S):
                for j in range(S):
                    f, r = S // 2 - j, i - S // 2
                    x, y = ax + f * fx - r * fy, ay + f * fy + r * fx
                    inside = 0 <= x < width and 0 <= y < height
                    want[i, j] = full["image"][e, x, y] if inside else WALL
            want[S // 2, S // 2] = EMPTY
            np.testing.assert_array_equal(obs["image"][e], want)
        if t < 30:
            full, *_ = full_env.step(actions[t])
            obs, *_ = env.step(actions[t])


def test_centred_view_holds_minigrids_egocentric_view():
    """With see-through walls MiniGrid's 5x5 view (agent at the bottom centre) is a window of the
    centred view: the two orientations agree."""
    rng = np.random.default_rng(5)
    levels = _random_levels(rng, 16, 9, 9)
    view = BatchedMaze(levels, view_size=5, see_through_walls=True)
    cen = BatchedMaze(levels, observation="centred")
    c = 13 // 2
    a, b = view.reset(), cen.reset()
    for t in range(20):
        np.testing.assert_array_equal(b["image"][:, c - 2:c + 3, c - 4:c + 1], a["image"])
        acts = rng.integers(0, 3, len(levels))
        a, *_ = view.step(acts)
        b, *_ = cen.step(acts)


def test_centred_view_hand_case():
    # Facing east with the goal right ahead: the goal is one row above the centre; lava to the
    # agent's right (south) is one column right of the centre.
    lv = room(9, agent=(3, 3), agent_dir=EAST, goal=(4, 3), lava=[(3, 4)])
    img = BatchedMaze([lv], observation="centred").reset()["image"][0]
    assert img.shape == (13, 13, 3)
    assert tuple(img[6, 5]) == GOAL and tuple(img[7, 6]) == LAVA and tuple(img[6, 6]) == EMPTY
    # The outer wall behind the agent (x = 0, three cells back) and padding beyond it read as wall.
    assert tuple(img[6, 9]) == WALL and tuple(img[6, 12]) == WALL and tuple(img[6, 8]) == EMPTY


def test_lava_paper_reward():
    lv = room(agent=(1, 1), goal=(3, 1), lava=[(1, 2)])
    env = BatchedMaze([lv, lv, lv], reward="lava_paper", max_steps=2)
    # env 0 walks to the goal, env 1 turns into lava, env 2 turns twice and times out
    _, r, te, tr = env.step(np.array([FORWARD, RIGHT, LEFT]))
    np.testing.assert_array_equal(r, np.float32([-0.01, -0.01, -0.01]))
    _, r, te, tr = env.step(np.array([FORWARD, FORWARD, LEFT]))
    np.testing.assert_array_equal(r, np.float32([1.0, -0.01, -0.01]))
    assert list(te) == [True, True, False] and list(tr) == [False, False, True]


def test_gymnasium_id_and_render():
    lv = room(size=9, agent=(2, 3), agent_dir=WEST, goal=(6, 6), lava=[(4, 4)])
    env = gymnasium.make(ENV_ID, level=lv, view_size=7, see_through_walls=False, max_steps=50,
                         render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    assert obs["image"].shape == (7, 7, 3) and obs["direction"] == WEST
    np.testing.assert_array_equal(
        obs["image"], BatchedMaze([lv], view_size=7, see_through_walls=False).reset()["image"][0])
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    u = env.unwrapped
    assert u.max_steps == 50 and tuple(u.agent_pos) == (2, 3)
    assert u.grid.get(6, 6).type == "goal" and u.grid.get(4, 4).type == "lava" and u.grid.get(0, 0).type == "wall"
    _, r, te, tr, _ = env.step(FORWARD)
    assert tuple(u.agent_pos) == (1, 3) and r == 0 and not te and not tr


def test_gymnasium_make_by_id_and_maze_name_right_after_import_gymnasium(tmp_path):
    # A fresh interpreter that imports only gymnasium: Gymnasium's "module:id" form loads evo_ued itself.
    import subprocess
    import sys

    lv = room(size=7, agent=(1, 1), goal=(5, 5))
    path = tmp_path / "mine.txt"
    path.write_text("max_steps: 77\n" + lv.to_text())
    code = (
        "import sys, warnings, gymnasium\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "warnings.simplefilter('ignore')\n"
        "for spec in ('SixteenRooms', sys.argv[1]):\n"
        "    env = gymnasium.make('evo_ued.envs:EvoUED-Level-v0', level=spec)\n"
        "    check_env(env.unwrapped)\n"
        "    obs, _ = env.reset(seed=0)\n"
        "    u = env.unwrapped\n"
        "    print(spec == sys.argv[1], u.width, u.max_steps, u.see_through_walls, obs['image'].shape)\n"
        "print('EvoUED-Level-v0' in gymnasium.registry)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split("\n")[:3] == ["False 15 450 True (5, 5, 3)", "True 7 77 True (5, 5, 3)", "True"]


def test_level_env_rejects_a_bad_level():
    from evo_ued.envs import LevelEnv

    with pytest.raises(ValueError, match="neither a held-out maze"):
        LevelEnv("Atlantis")
    with pytest.raises(ValueError, match="must be an evo_ued.levels.level.Level, a held-out maze name or a level file"):
        LevelEnv(42)
